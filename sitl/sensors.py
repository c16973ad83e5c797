"""The vehicle's state estimate: the true state plus GPS-like and attitude noise.

With every noise parameter at 0 (the default) the estimate is the truth. Two models:

- Sensor-like (SIM_GPS_NOISE, SIM_GPS_DRIFT, SIM_VEL_NOISE, SIM_ATT_NOISE): position
  noise with a white part and a slowly wandering part (Gauss-Markov, 10 s correlation),
  as a raw GNSS receiver shows; velocity and attitude noise are white.
- Estimator-like (SIM_EKF_*): what an EKF's output looks like on a GPS vehicle (PX4's
  EKF2 under SIH): smooth errors, position and velocity each a first-order
  Gauss-Markov process with its own standard deviation and correlation time. White
  noise at the physics rate is filtered away by any real estimator; a smooth error is
  what the companion cannot tell from motion. ``ESTIMATOR_PROFILES`` names sets of them.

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
                 "SIM_EKF_POS_STD", "SIM_EKF_VEL_STD")

# Named estimator error sets (``--param`` each, or ``python -m sitl --estimator NAME``).
# "gps": a GPS-grade EKF as PX4 SIH's EKF2 shows it (0.15-0.25 m position error RMS,
# velocity errors up to ~0.7 m/s at the extremes); "rtk": a few centimetres;
# "mocap": motion capture / vision fused through EKF2_EV_*, millimetres.
ESTIMATOR_PROFILES: dict[str, dict[str, float]] = {
    "perfect": {"SIM_EKF_POS_STD": 0.0, "SIM_EKF_VEL_STD": 0.0},
    "mocap": {"SIM_EKF_POS_STD": 0.002, "SIM_EKF_POS_TAU": 5.0, "SIM_EKF_VEL_STD": 0.01,
              "SIM_EKF_VEL_TAU": 0.2},
    "rtk": {"SIM_EKF_POS_STD": 0.02, "SIM_EKF_POS_TAU": 10.0, "SIM_EKF_VEL_STD": 0.03,
            "SIM_EKF_VEL_TAU": 0.5},
    "gps": {"SIM_EKF_POS_STD": 0.2, "SIM_EKF_POS_TAU": 20.0, "SIM_EKF_VEL_STD": 0.15,
            "SIM_EKF_VEL_TAU": 1.0},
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
        pos_std, vel_std = p["SIM_EKF_POS_STD"], p["SIM_EKF_VEL_STD"]
        if pos_std > 0.0:
            self._ekf_pos = self._gauss_markov(self._ekf_pos, pos_std, p["SIM_EKF_POS_TAU"],
                                               dt_s)
            pos = pos + self._ekf_pos
        if vel_std > 0.0:
            self._ekf_vel = self._gauss_markov(self._ekf_vel, vel_std, p["SIM_EKF_VEL_TAU"],
                                               dt_s)
            vel = vel + self._ekf_vel
        if p["SIM_ATT_NOISE"] > 0.0:
            rot = p["SIM_ATT_NOISE"] * self._rng.standard_normal(3)
            q = quat_multiply(q, quat_from_axis_angle(rot, float(np.linalg.norm(rot))))
        return EstimatedState(time_s, pos, vel, q, truth.rate_flu_rad_s)

    def _gauss_markov(self, x: np.ndarray, std: float, tau_s: float, dt_s: float) -> np.ndarray:
        """One step of a first-order Gauss-Markov process of stationary std ``std``."""
        a = math.exp(-dt_s / tau_s)
        return a * x + std * math.sqrt(1.0 - a * a) * self._rng.standard_normal(3)
