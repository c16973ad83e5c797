"""Offboard setpoint messages -> autopilot targets, validated before anything flies them.

SET_ATTITUDE_TARGET (quaternion FRD->NED, body rates FRD, thrust 0..1) and
SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (position, velocity, acceleration, yaw by
type_mask). Only the fields the type_mask uses are checked: MAVSDK, for one, fills
ignored fields with NaN. A used field that is NaN or infinite, a non-unit quaternion or
a thrust outside [0, 1] rejects the whole message with a reason (``SetpointError``), so
a bad setpoint never reaches the motors and never counts as a live offboard stream.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from missions.frames import (
    GeodeticOrigin,
    enu_to_ned,
    frd_to_flu,
    ned_to_enu,
    quat_ned_frd_to_enu_flu,
)
from sitl.autopilot import AttitudeTarget
from sitl.position_control import PositionSetpoint

M = mavlink2
_ATT_RATE_IGNORE = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                    M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                    M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
_POS_IGNORE = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_IGNORE = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_IGNORE = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
               M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)


class SetpointError(ValueError):
    """A setpoint that must not be flown; the message says which field and why."""


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise SetpointError(f"{name} is {value}")
    return float(value)


def attitude_target(msg: mavlink2.MAVLink_set_attitude_target_message,
                    last_thrust: float) -> AttitudeTarget:
    mask = msg.type_mask
    q = None
    if not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        q_ned = np.array([_finite(f"q[{i}]", v) for i, v in enumerate(msg.q)])
        norm = float(np.linalg.norm(q_ned))
        if not 0.9 < norm < 1.1:
            raise SetpointError(f"quaternion norm {norm:.3f} is not 1")
        q = quat_ned_frd_to_enu_flu(q_ned / norm)
    rates_frd = [0.0, 0.0, 0.0]
    any_rate = False
    for i, (bit, value) in enumerate(zip(_ATT_RATE_IGNORE,
                                         (msg.body_roll_rate, msg.body_pitch_rate,
                                          msg.body_yaw_rate), strict=True)):
        if not mask & bit:
            rates_frd[i] = _finite("body rate", value)
            any_rate = True
    if q is None and not any_rate:
        raise SetpointError("neither attitude nor body rates given")
    if mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        thrust = last_thrust
    else:
        thrust = _finite("thrust", msg.thrust)
        if not -1e-3 <= thrust <= 1.0 + 1e-3:
            raise SetpointError(f"thrust {thrust} outside [0, 1]")
    rates = frd_to_flu(np.array(rates_frd)) if any_rate else None
    return AttitudeTarget(q, min(max(thrust, 0.0), 1.0), rates)


def _masked_ned(values: tuple[float, float, float], bits: tuple[int, int, int], mask: int,
                name: str) -> np.ndarray | None:
    """NED vector with NaN for ignored components; None if all are ignored."""
    out = np.full(3, math.nan)
    used = False
    for i, (bit, value) in enumerate(zip(bits, values, strict=True)):
        if not mask & bit:
            out[i] = _finite(f"{name}[{i}]", value)
            used = True
    return out if used else None


def _yaw(msg: mavlink2.MAVLink_message) -> tuple[float | None, float]:
    yaw = None
    yaw_rate = 0.0
    if not msg.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
        yaw = math.pi / 2 - _finite("yaw", msg.yaw)  # NED heading -> ENU yaw
    if not msg.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE:
        yaw_rate = -_finite("yaw_rate", msg.yaw_rate)  # NED (down axis) -> ENU (up axis)
    return yaw, yaw_rate


def _position_setpoint(pos_ned: np.ndarray | None, msg: mavlink2.MAVLink_message,
                       ) -> PositionSetpoint:
    mask = msg.type_mask
    vel = _masked_ned((msg.vx, msg.vy, msg.vz), _VEL_IGNORE, mask, "velocity")
    acc = _masked_ned((msg.afx, msg.afy, msg.afz), _ACC_IGNORE, mask, "acceleration")
    if mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
        raise SetpointError("force setpoints are not supported")
    if pos_ned is None and vel is None and acc is None:
        raise SetpointError("type_mask ignores position, velocity and acceleration")
    yaw, yaw_rate = _yaw(msg)
    # Ignored velocity / acceleration components are zero feed-forward.
    vel_enu = None if vel is None else np.nan_to_num(ned_to_enu(vel), nan=0.0)
    acc_enu = None if acc is None else np.nan_to_num(ned_to_enu(acc), nan=0.0)
    pos_enu = None if pos_ned is None else ned_to_enu(pos_ned)
    return PositionSetpoint(pos_enu, vel_enu, acc_enu, yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)


def local_position_target(msg: mavlink2.MAVLink_set_position_target_local_ned_message,
                          ) -> PositionSetpoint:
    if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
        raise SetpointError(f"frame {msg.coordinate_frame} unsupported (use LOCAL_NED, 1)")
    pos = _masked_ned((msg.x, msg.y, msg.z), _POS_IGNORE, msg.type_mask, "position")
    return _position_setpoint(pos, msg)


def global_position_target(msg: mavlink2.MAVLink_set_position_target_global_int_message,
                           origin: GeodeticOrigin, home_alt_amsl_m: float) -> PositionSetpoint:
    frames = {M.MAV_FRAME_GLOBAL_INT: 0.0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: home_alt_amsl_m,
              M.MAV_FRAME_GLOBAL: 0.0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT: home_alt_amsl_m}
    if msg.coordinate_frame not in frames:
        raise SetpointError(f"frame {msg.coordinate_frame} unsupported")
    pos = None
    if not msg.type_mask & (_POS_IGNORE[0] | _POS_IGNORE[1] | _POS_IGNORE[2]):
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise SetpointError(f"position {lat}, {lon} out of range")
        alt = _finite("alt", msg.alt) + frames[msg.coordinate_frame]
        pos = enu_to_ned(origin.geodetic_to_enu(lat, lon, alt))
    return _position_setpoint(pos, msg)
