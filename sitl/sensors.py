"""The vehicle's state estimate: the true state plus GPS-like and attitude noise.

With every noise parameter at 0 (the default) the estimate is the truth. Two models:

- Sensor-like (SIM_GPS_NOISE, SIM_GPS_DRIFT, SIM_VEL_NOISE, SIM_ATT_NOISE): position
  noise with a white part and a slowly wandering part (Gauss-Markov, 10 s correlation),
  as a raw GNSS receiver shows; velocity and attitude noise are white.
- Estimator-like (SIM_EKF_*): what an EKF's output looks like on a GPS vehicle (PX4's
  EKF2 under SIH): a smooth velocity error e_v (first-order Gauss-Markov, std and
  correlation time per axis) that the estimate integrates into its position, pulled
  back by the GNSS fixes with time constant tau_c (SIM_EKF_POS_TC):
  e_p' = e_v - e_p / tau_c. The position error then has std
  sigma_v tau_c sqrt(tau_v / (tau_v + tau_c)) and the estimate stays self-consistent (its
  position moves as its velocity says), as an EKF's does. White noise at the physics
  rate is filtered away by any real estimator; a smooth error is what the companion
  cannot tell from motion. ``ESTIMATOR_PROFILES`` names sets of them.

Everything the autopilot reports over MAVLink and its own position controller uses
comes from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missions.frames import quat_from_axis_angle, quat_multiply
from sitl.dynamics import I_POS, I_QUAT, I_RATE, I_VEL
from sitl.params import ParamStore
from sitl.vehicle import Vehicle, VehicleTruth

_DRIFT_CORRELATION_S = 10.0
_NOISE_PARAMS = ("SIM_GPS_DRIFT", "SIM_GPS_NOISE", "SIM_VEL_NOISE", "SIM_ATT_NOISE",
                 "SIM_EKF_VEL_STD", "SIM_EKF_VZ_STD")

# Named estimator error sets (``python -m sitl --estimator NAME``; --param overrides).
# "gps" is PX4's EKF2 under SIH as measured against SIH's ground truth
# (bench/px4_estimate_error.py, two flights, 168 s and 198 s): velocity error std
# 0.13-0.18 m/s N / 0.26-0.35 E with ~3 s correlation (peaks 0.9 m/s), 0.09-0.10 m/s
# vertical with ~1.3 s; position error 0.09-0.14 / 0.17-0.25 / 0.06-0.075 m with 3-4 s
# (1.5 s vertical); red spectra (95 % of the variance below 0.2 Hz), no steps at GPS
# fusion. Here one std per horizontal axis (about the mean of N and E), tau_c = 0.8 s
# giving 0.16 m horizontally and 0.07 m vertically. "rtk" and "mocap" are an order and
# two orders of magnitude better (typical of RTK GNSS and of motion capture fused
# through EKF2_EV_*), for the accuracy table in docs/real-autopilot.md.
ESTIMATOR_PROFILES: dict[str, dict[str, float]] = {
    "perfect": {"SIM_EKF_VEL_STD": 0.0, "SIM_EKF_VZ_STD": 0.0},
    "mocap": {"SIM_EKF_VEL_STD": 0.005, "SIM_EKF_VZ_STD": 0.005, "SIM_EKF_VEL_TAU": 0.5,
              "SIM_EKF_VZ_TAU": 0.5, "SIM_EKF_POS_TC": 0.5},
    "rtk": {"SIM_EKF_VEL_STD": 0.03, "SIM_EKF_VZ_STD": 0.02},
    "gps": {"SIM_EKF_VEL_STD": 0.22, "SIM_EKF_VZ_STD": 0.10},
}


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
        self._ekf_pos = np.zeros(3)
        self._ekf_vel = np.zeros(3)
        self._noise_version = -1
        self._noiseless = True

    def estimate_vehicle(self, vehicle: Vehicle, time_s: float, dt_s: float) -> EstimatedState:
        """``estimate(vehicle.truth(), ...)``; noiseless, straight from one state copy."""
        if self._noise_version == self._params.version and self._noiseless:
            x = vehicle.state[:I_RATE + 3].copy()
            return EstimatedState(time_s, x[I_POS:I_POS + 3], x[I_VEL:I_VEL + 3],
                                  x[I_QUAT:I_QUAT + 4], x[I_RATE:I_RATE + 3])
        return self.estimate(vehicle.truth(), time_s, dt_s)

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
        if p["SIM_EKF_VEL_STD"] > 0.0 or p["SIM_EKF_VZ_STD"] > 0.0:
            self._ekf_vel = self._gauss_markov(
                self._ekf_vel, (p["SIM_EKF_VEL_STD"], p["SIM_EKF_VZ_STD"]),
                (p["SIM_EKF_VEL_TAU"], p["SIM_EKF_VZ_TAU"]), dt_s)
            # The position error integrates the velocity error, GNSS pulls it back.
            self._ekf_pos += (self._ekf_vel - self._ekf_pos / p["SIM_EKF_POS_TC"]) * dt_s
            pos = pos + self._ekf_pos
            vel = vel + self._ekf_vel
        if p["SIM_ATT_NOISE"] > 0.0:
            rot = p["SIM_ATT_NOISE"] * self._rng.standard_normal(3)
            q = quat_multiply(q, quat_from_axis_angle(rot, float(np.linalg.norm(rot))))
        return EstimatedState(time_s, pos, vel, q, truth.rate_flu_rad_s)

    def _gauss_markov(self, x: np.ndarray, std: tuple[float, float],
                      tau_s: tuple[float, float], dt_s: float) -> np.ndarray:
        """One step of first-order Gauss-Markov processes, (horizontal, vertical) std and
        correlation time, stationary from the start."""
        out = np.empty(3)
        noise = self._rng.standard_normal(3)
        for i in range(3):
            s, tau = (std[0], tau_s[0]) if i < 2 else (std[1], tau_s[1])
            a = math.exp(-dt_s / tau)
            out[i] = a * x[i] + s * math.sqrt(1.0 - a * a) * noise[i]
        return out
