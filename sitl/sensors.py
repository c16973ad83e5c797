"""The vehicle's state estimate: the true state plus GPS-like and attitude noise.

With every noise parameter at 0 (the default) the estimate is the truth. Two models:

- Sensor-like (SIM_GPS_NOISE, SIM_GPS_DRIFT, SIM_VEL_NOISE, SIM_ATT_NOISE): position
  noise with a white part and a slowly wandering part (Gauss-Markov, 10 s correlation),
  as a raw GNSS receiver shows; velocity and attitude noise are white.
- Estimator-like (SIM_EKF_*): what an EKF's output looks like on a GPS vehicle (PX4's
  EKF2 under SIH): smooth errors, the position's and the velocity's each a first-order
  Gauss-Markov process (std and correlation time) smoothed by a first-order lag
  (SIM_EKF_POS_SMTH, SIM_EKF_VEL_SMTH), its std kept as configured, 0.15 of it on the
  ground (zero-velocity fusion). The two are independent: on PX4 SIH the derivative of
  EKF2's position is a 2-3x better velocity than EKF2's own velocity output (0.07 / 0.10
  m/s std N / E against 0.15 / 0.29, peaks 0.3 against 0.9), its position correcting
  from GNSS while its velocity wanders. White noise at the physics rate is filtered away
  by any real estimator; a smooth error is what the companion cannot tell from motion.
  ``ESTIMATOR_PROFILES`` names sets of them.

Everything the autopilot reports over MAVLink and its own position controller uses
comes from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missions.fast_init import fast_frozen_init
from missions.frames import quat_from_axis_angle, quat_multiply
from sitl.dynamics import I_POS, I_QUAT, I_RATE, I_VEL, VehicleParams
from sitl.params import ParamStore
from sitl.vehicle import Vehicle, VehicleTruth

_DRIFT_CORRELATION_S = 10.0
_ON_GROUND_ERROR_SCALE = 0.15  # PX4 SIH on the ground: 0.03 m/s against 0.22 in flight
_NOISE_PARAMS = ("SIM_GPS_DRIFT", "SIM_GPS_NOISE", "SIM_VEL_NOISE", "SIM_ATT_NOISE",
                 "SIM_EKF_POS_STD", "SIM_EKF_HGT_STD", "SIM_EKF_VEL_STD", "SIM_EKF_VZ_STD",
                 "SIM_EKF_GND_VZ")
# SIM_EKF_GND_VZ: PX4 SIH, a clean-clone bench run: with the vehicle on the ground at
# 0.9 x the hover thrust (its land detector saying "in air"), EKF2's height rose 0.5 m at
# up to 0.25 m/s while SIH's truth stayed on the ground; a lift-off read on that rise
# handed over to the law with the vehicle still sitting, which then tilted it on its legs.
_GND_CLIMB_FROM_WEIGHT = 0.5

# Named estimator error sets (``python -m sitl --estimator NAME``; --param overrides).
# "gps" is PX4's EKF2 under SIH as measured against SIH's ground truth
# (bench/px4_estimate_error.py, two flights, 168 s and 198 s): position error std
# 0.09-0.14 m N / 0.17-0.25 m E with 3-4 s correlation, 0.06-0.075 m vertically with
# 1.5 s; velocity 0.13-0.18 / 0.26-0.35 m/s with ~3 s (peaks 0.9 m/s), 0.09-0.10 m/s
# vertically with ~1.3 s; red spectra (95 % of the variance below 0.2 Hz), no steps at
# GPS fusion; the position's derivative off the truth by 0.065 / 0.10 / 0.08 m/s (the
# smoothing times here give 0.08 / 0.08 / 0.07). One std per horizontal axis: about the
# mean of N and E. "rtk" and "mocap" are an order and two orders of magnitude better
# (typical of RTK GNSS and of motion capture fused through EKF2_EV_*).
ESTIMATOR_PROFILES: dict[str, dict[str, float]] = {
    "perfect": {"SIM_EKF_POS_STD": 0.0, "SIM_EKF_HGT_STD": 0.0, "SIM_EKF_VEL_STD": 0.0,
                "SIM_EKF_VZ_STD": 0.0},
    "mocap": {"SIM_EKF_POS_STD": 0.002, "SIM_EKF_HGT_STD": 0.002, "SIM_EKF_VEL_STD": 0.005,
              "SIM_EKF_VZ_STD": 0.005},
    "rtk": {"SIM_EKF_POS_STD": 0.02, "SIM_EKF_HGT_STD": 0.02, "SIM_EKF_VEL_STD": 0.03,
            "SIM_EKF_VZ_STD": 0.02},
    "gps": {"SIM_EKF_POS_STD": 0.16, "SIM_EKF_HGT_STD": 0.07, "SIM_EKF_VEL_STD": 0.22,
            "SIM_EKF_VZ_STD": 0.10},
}


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True)
class EstimatedState:
    time_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    q_wxyz: np.ndarray
    rate_flu_rad_s: np.ndarray


class StateEstimator:
    def __init__(self, params: ParamStore) -> None:
        self._params = params
        self._rng = np.random.default_rng(int(params["SIM_SEED"]) + 1)
        self._drift = np.zeros(3)
        # (Gauss-Markov process, its smoothed output) for the position and velocity errors
        self._ekf_pos = (np.zeros(3), np.zeros(3))
        self._ekf_vel = (np.zeros(3), np.zeros(3))
        self._ground_climb_m = 0.0
        self._noise_version = -1
        self._noiseless = True

    def estimate_vehicle(self, vehicle: Vehicle, time_s: float, dt_s: float) -> EstimatedState:
        """``estimate(vehicle.truth(), ...)``; noiseless, straight from one state copy."""
        if self.noiseless:
            return self.noiseless_estimate(vehicle, time_s)
        return self.estimate(vehicle.truth(), time_s, dt_s)

    @property
    def noiseless(self) -> bool:
        """The estimate is the truth (every noise parameter 0, as last checked, and no
        parameter changed since): it draws nothing, so it may be taken when read."""
        return self._noise_version == self._params.version and self._noiseless

    @staticmethod
    def noiseless_estimate(vehicle: Vehicle, time_s: float) -> EstimatedState:
        """The estimate when ``noiseless``: a copy of the vehicle's state now."""
        x = vehicle.state[:I_RATE + 3].copy()
        return EstimatedState(time_s, x[I_POS:I_POS + 3], x[I_VEL:I_VEL + 3],
                              x[I_QUAT:I_QUAT + 4], x[I_RATE:I_RATE + 3])

    def estimate(self, truth: VehicleTruth, time_s: float, dt_s: float) -> EstimatedState:
        p = self._params
        if self._noise_version != p.version:
            self._noiseless = all(p[name] <= 0.0 for name in _NOISE_PARAMS)
            self._noise_version = p.version
        if self._noiseless:  # the default: the estimate is the truth, once per tick
            return EstimatedState(time_s, truth.pos_enu_m, truth.vel_enu_m_s, truth.q_wxyz,
                                  truth.rate_flu_rad_s)
        pos, vel, q = truth.pos_enu_m, truth.vel_enu_m_s, truth.q_wxyz
        drift_std = p["SIM_GPS_DRIFT"]
        if drift_std > 0.0:
            a = math.exp(-dt_s / _DRIFT_CORRELATION_S)
            self._drift = a * self._drift + drift_std * math.sqrt(1 - a * a) * \
                self._rng.standard_normal(3)
            pos = pos + self._drift
        if p["SIM_GPS_NOISE"] > 0.0:
            pos = pos + p["SIM_GPS_NOISE"] * self._rng.standard_normal(3)
        if p["SIM_VEL_NOISE"] > 0.0:
            vel = vel + p["SIM_VEL_NOISE"] * self._rng.standard_normal(3)
        scale = _ON_GROUND_ERROR_SCALE if truth.on_ground else 1.0
        if p["SIM_EKF_POS_STD"] > 0.0 or p["SIM_EKF_HGT_STD"] > 0.0:
            self._ekf_pos = self._smooth_gauss_markov(
                self._ekf_pos, (scale * p["SIM_EKF_POS_STD"], scale * p["SIM_EKF_HGT_STD"]),
                (p["SIM_EKF_POS_TAU"], p["SIM_EKF_Z_TAU"]), p["SIM_EKF_POS_SMTH"], dt_s)
            pos = pos + self._ekf_pos[1]
        if p["SIM_EKF_VEL_STD"] > 0.0 or p["SIM_EKF_VZ_STD"] > 0.0:
            self._ekf_vel = self._smooth_gauss_markov(
                self._ekf_vel, (scale * p["SIM_EKF_VEL_STD"], scale * p["SIM_EKF_VZ_STD"]),
                (p["SIM_EKF_VEL_TAU"], p["SIM_EKF_Z_TAU"]), p["SIM_EKF_VEL_SMTH"], dt_s)
            vel = vel + self._ekf_vel[1]
        climb_m_s = p["SIM_EKF_GND_VZ"]
        climbing = climb_m_s > 0.0 and truth.on_ground and self._rotors_lift(truth)
        if climbing:
            self._ground_climb_m += climb_m_s * dt_s
            vel = vel + np.array([0.0, 0.0, climb_m_s])
        elif self._ground_climb_m:  # off the pad (or the rotors slowed), EKF2's baro and
            # GPS take the climb back: gone within seconds in the bench's logs
            decay_1_s = 1.0 / p["SIM_EKF_Z_TAU"]
            kept = math.exp(-decay_1_s * dt_s)
            vel = vel - np.array([0.0, 0.0, self._ground_climb_m * decay_1_s])
            self._ground_climb_m *= kept
            if self._ground_climb_m < 1e-4:
                self._ground_climb_m = 0.0
        if self._ground_climb_m:
            pos = pos + np.array([0.0, 0.0, self._ground_climb_m])
        if p["SIM_ATT_NOISE"] > 0.0:
            rot = p["SIM_ATT_NOISE"] * self._rng.standard_normal(3)
            q = quat_multiply(q, quat_from_axis_angle(rot, float(np.linalg.norm(rot))))
        return EstimatedState(time_s, pos, vel, q, truth.rate_flu_rad_s)

    def _rotors_lift(self, truth: VehicleTruth) -> bool:
        """The rotors carry at least _GND_CLIMB_FROM_WEIGHT of the weight."""
        vp = VehicleParams.from_params(self._params)
        thrust_n = vp.kf_n_s2 * float(np.sum(np.square(truth.rotor_rad_s)))
        return thrust_n >= _GND_CLIMB_FROM_WEIGHT * vp.weight_n

    def _smooth_gauss_markov(self, state: tuple[np.ndarray, np.ndarray],
                             std: tuple[float, float], tau_s: tuple[float, float],
                             smooth_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One step of first-order Gauss-Markov processes ((horizontal, vertical) std and
        correlation time) smoothed by a first-order lag, the output's std as given."""
        raw, out = state[0].copy(), state[1].copy()
        noise = self._rng.standard_normal(3)
        k = 1.0 - math.exp(-dt_s / smooth_s)
        for i in range(3):
            s, tau = (std[0], tau_s[0]) if i < 2 else (std[1], tau_s[1])
            a = math.exp(-dt_s / tau)
            s_raw = s * math.sqrt((tau + smooth_s) / tau)  # the lag takes the rest
            raw[i] = a * raw[i] + s_raw * math.sqrt(1.0 - a * a) * noise[i]
            out[i] += k * (raw[i] - out[i])
        return raw, out
