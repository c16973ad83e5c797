"""The autopilot's own cascaded position controller, structured like PX4's.

    v_sp = K_p (p_sp − p) + v_ff                  (limited to the speed limits)
    a_sp = K_vp (v_sp − v) + K_vi ∫(v_sp − v) − K_vd v̇ + a_ff
    thrust vector = a_sp + g e3                    (tilt limited, vertical priority)
    normalised thrust = hover_thrust · |thrust vector| / g

It flies hold, take-off, land, return and mission modes, offboard position / velocity /
acceleration targets and the failsafes, and it is the baseline that the companion's
finite-time law is compared with. Gains are PX4's names and defaults (MPC_*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from missions.frames import quat_from_thrust_axis_and_yaw
from sitl.dynamics import GRAVITY_M_S2
from sitl.params import ParamStore

_D_FILTER_HZ = 5.0


@dataclass(frozen=True)
class PositionGains:
    xy_p: float
    z_p: float
    xy_vel_p: float
    xy_vel_i: float
    xy_vel_d: float
    z_vel_p: float
    z_vel_i: float
    z_vel_d: float
    xy_vel_max_m_s: float
    z_vel_max_up_m_s: float
    z_vel_max_dn_m_s: float
    tilt_max_rad: float
    hover_thrust: float
    thrust_min: float
    thrust_max: float

    @classmethod
    def from_params(cls, p: ParamStore) -> PositionGains:
        return cls(
            xy_p=p["MPC_XY_P"], z_p=p["MPC_Z_P"], xy_vel_p=p["MPC_XY_VEL_P_ACC"],
            xy_vel_i=p["MPC_XY_VEL_I_ACC"], xy_vel_d=p["MPC_XY_VEL_D_ACC"],
            z_vel_p=p["MPC_Z_VEL_P_ACC"], z_vel_i=p["MPC_Z_VEL_I_ACC"],
            z_vel_d=p["MPC_Z_VEL_D_ACC"], xy_vel_max_m_s=p["MPC_XY_VEL_MAX"],
            z_vel_max_up_m_s=p["MPC_Z_VEL_MAX_UP"], z_vel_max_dn_m_s=p["MPC_Z_VEL_MAX_DN"],
            tilt_max_rad=math.radians(p["MPC_TILTMAX_AIR"]), hover_thrust=p["MPC_THR_HOVER"],
            thrust_min=p["MPC_THR_MIN"], thrust_max=p["MPC_THR_MAX"],
        )


@dataclass
class PositionSetpoint:
    """What the navigator (or an offboard position target) asks for, world ENU.

    ``pos_enu_m`` None means velocity control; ``vel_enu_m_s`` None (with pos None)
    means acceleration only. As in PX4, a NaN component of the position leaves that
    axis to the velocity setpoint. Feedforward terms default to zero.
    """

    pos_enu_m: np.ndarray | None
    vel_enu_m_s: np.ndarray | None = None
    acc_enu_m_s2: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float = 0.0


def limit_velocity(vel_sp: np.ndarray, gains: PositionGains) -> np.ndarray:
    """Horizontal norm and vertical (up/down separately) speed limits."""
    out = vel_sp.copy()
    horizontal = math.hypot(out[0], out[1])
    if horizontal > gains.xy_vel_max_m_s:
        out[:2] *= gains.xy_vel_max_m_s / horizontal
    out[2] = min(max(out[2], -gains.z_vel_max_dn_m_s), gains.z_vel_max_up_m_s)
    return out


def thrust_from_acceleration(
    acc_sp_enu_m_s2: np.ndarray, yaw_rad: float, gains: PositionGains
) -> tuple[np.ndarray, float, bool]:
    """Attitude quaternion, normalised thrust and a saturation flag for an acceleration.

    Tilt is limited by shrinking the horizontal part (altitude keeps priority); the
    thrust magnitude is hover-thrust scaled, which is exact for a linear thrust curve.
    """
    thrust_vec = acc_sp_enu_m_s2 + np.array([0.0, 0.0, GRAVITY_M_S2])
    saturated = False
    if thrust_vec[2] < 0.1 * GRAVITY_M_S2:  # never ask to push downwards
        thrust_vec[2] = 0.1 * GRAVITY_M_S2
        saturated = True
    horizontal = math.hypot(thrust_vec[0], thrust_vec[1])
    horizontal_max = thrust_vec[2] * math.tan(gains.tilt_max_rad)
    if horizontal > horizontal_max:
        thrust_vec[:2] *= horizontal_max / horizontal
        saturated = True
    thrust = gains.hover_thrust * float(np.linalg.norm(thrust_vec)) / GRAVITY_M_S2
    if not gains.thrust_min <= thrust <= gains.thrust_max:
        thrust = min(max(thrust, gains.thrust_min), gains.thrust_max)
        saturated = True
    return quat_from_thrust_axis_and_yaw(thrust_vec, yaw_rad), thrust, saturated


@dataclass
class PositionController:
    """Stateful wrapper (integrator, derivative filter) around the pure pieces above."""

    gains: PositionGains
    integral: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _accel_estimate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _last_vel: np.ndarray | None = None

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._accel_estimate[:] = 0.0
        self._last_vel = None

    def update(
        self, sp: PositionSetpoint, pos_enu_m: np.ndarray, vel_enu_m_s: np.ndarray,
        yaw_now_rad: float, dt_s: float, *, integrate: bool = True,
    ) -> tuple[np.ndarray, float]:
        """Attitude setpoint quaternion and normalised thrust for this control period."""
        g = self.gains
        if self._last_vel is not None and dt_s > 0.0:
            alpha = 1.0 - math.exp(-2.0 * math.pi * _D_FILTER_HZ * dt_s)
            raw = (vel_enu_m_s - self._last_vel) / dt_s
            self._accel_estimate += alpha * (raw - self._accel_estimate)
        self._last_vel = vel_enu_m_s.copy()

        acc_ff = np.zeros(3) if sp.acc_enu_m_s2 is None else sp.acc_enu_m_s2
        if sp.pos_enu_m is None and sp.vel_enu_m_s is None:
            acc_sp = acc_ff.copy()
        else:
            vel_sp = np.zeros(3) if sp.vel_enu_m_s is None else sp.vel_enu_m_s.copy()
            if sp.pos_enu_m is not None:
                err = sp.pos_enu_m - pos_enu_m
                err[np.isnan(err)] = 0.0
                vel_sp += np.array([g.xy_p * err[0], g.xy_p * err[1], g.z_p * err[2]])
            vel_sp = limit_velocity(vel_sp, g)
            vel_err = vel_sp - vel_enu_m_s
            kp = np.array([g.xy_vel_p, g.xy_vel_p, g.z_vel_p])
            ki = np.array([g.xy_vel_i, g.xy_vel_i, g.z_vel_i])
            kd = np.array([g.xy_vel_d, g.xy_vel_d, g.z_vel_d])
            acc_sp = kp * vel_err + self.integral - kd * self._accel_estimate + acc_ff
        yaw = yaw_now_rad if sp.yaw_rad is None else sp.yaw_rad
        q_sp, thrust, saturated = thrust_from_acceleration(acc_sp, yaw, g)
        if integrate and not saturated and (sp.pos_enu_m is not None or sp.vel_enu_m_s is not None):
            self.integral += ki * vel_err * dt_s
            np.clip(self.integral, -3.0, 3.0, out=self.integral)
        return q_sp, thrust
