"""Telemetry messages built from the autopilot's state, and per-link stream schedules.

Every position, velocity and attitude leaves here converted to NED / FRD through
``missions.frames``; every timestamp is simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from missions.frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd, quat_to_euler
from sitl import px4_modes
from sitl.autopilot import Autopilot, FlightMode

M = mavlink2
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
            M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
            M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
            M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
            M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL |
            M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS |
            M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_AHRS)
_CELLS = 4
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 release, PX4's encoding
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT |
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
    M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE |
    M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET |
    M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE |
    M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)


@dataclass(frozen=True)
class Clock:
    """Simulated time as MAVLink wants it."""

    time_s: float
    unix_epoch_us: int  # simulated wall-clock at time 0

    @property
    def boot_ms(self) -> int:
        return int(self.time_s * 1e3) & 0xFFFFFFFF

    @property
    def usec(self) -> int:
        return int(self.time_s * 1e6)


# None: the message has nothing to say now (a sensor the vehicle does not have)
Builder = Callable[[Autopilot, Clock], mavlink2.MAVLink_message | None]


def heartbeat(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    if ap.crash is not None:  # it hit a solid and is down: mayday, until restarted
        status = M.MAV_STATE_EMERGENCY
    elif ap.armed:
        status = M.MAV_STATE_CRITICAL if ap.failsafe_active else M.MAV_STATE_ACTIVE
    else:
        status = M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, px4_modes.base_mode(ap.mode, armed=ap.armed),
        px4_modes.custom_mode(ap.mode), status, 3)


def sys_status(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    health = _SENSORS & ~int(ap.params["SIM_HEALTH_FAIL"])
    if not ap.prearm_failures() or ap.armed:
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
    return M.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, health, 150, _battery_voltage_mv(ap), _battery_current_ca(ap),
        round(100 * ap.battery_remaining), 0, 0, 0, 0, 0, 0)


def system_time(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    return M.MAVLink_system_time_message(clock.unix_epoch_us + clock.usec, clock.boot_ms)


def _global(ap: Autopilot) -> tuple[int, int, int]:
    lat, lon, alt = ap.origin.enu_to_geodetic(ap.est.pos_enu_m)
    return round(lat * 1e7), round(lon * 1e7), round(alt * 1e3)


def gps_raw_int(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    lat, lon, alt = _global(ap)
    v = ap.est.vel_enu_m_s
    ground = math.hypot(v[0], v[1])
    cog = round(math.degrees(math.atan2(v[0], v[1])) % 360 * 100) if ground > 0.05 else 65535
    return M.MAVLink_gps_raw_int_message(
        clock.usec, int(ap.params["SIM_GPS_FIX"]), lat, lon, alt, 70, 100, round(ground * 100),
        cog, 14)


def attitude(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    q = quat_enu_flu_to_ned_frd(ap.est.q_wxyz)
    roll, pitch, yaw = quat_to_euler(q)
    rate = flu_to_frd(ap.est.rate_flu_rad_s)
    return M.MAVLink_attitude_message(clock.boot_ms, roll, pitch, yaw, *rate)


def attitude_quaternion(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    q = quat_enu_flu_to_ned_frd(ap.est.q_wxyz)
    rate = flu_to_frd(ap.est.rate_flu_rad_s)
    return M.MAVLink_attitude_quaternion_message(clock.boot_ms, *q, *rate)


def local_position_ned(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    p = enu_to_ned(ap.est.pos_enu_m)
    v = enu_to_ned(ap.est.vel_enu_m_s)
    return M.MAVLink_local_position_ned_message(clock.boot_ms, *p, *v)


def global_position_int(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    lat, lon, alt = _global(ap)
    rel = round((ap.est.pos_enu_m[2] - ap.home_enu_m[2]) * 1e3)
    v = enu_to_ned(ap.est.vel_enu_m_s)
    heading = round(math.degrees(_heading_ned(ap)) % 360 * 100) % 36000
    return M.MAVLink_global_position_int_message(
        clock.boot_ms, lat, lon, alt, rel, *(round(c * 100) for c in v), heading)


def _heading_ned(ap: Autopilot) -> float:
    return quat_to_euler(quat_enu_flu_to_ned_frd(ap.est.q_wxyz))[2]


def vfr_hud(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    v = ap.est.vel_enu_m_s
    ground = math.hypot(v[0], v[1])
    heading = round(math.degrees(_heading_ned(ap))) % 360
    alt = ap.origin.alt_m + float(ap.est.pos_enu_m[2])
    return M.MAVLink_vfr_hud_message(ground, ground, heading, round(100 * ap.thrust_sp), alt,
                                     float(v[2]))


def attitude_target(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    q = quat_enu_flu_to_ned_frd(ap.attitude_sp_q)
    return M.MAVLink_attitude_target_message(clock.boot_ms, 0b00000111, q, 0, 0, 0,
                                             ap.thrust_sp)


def position_target_local_ned(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    sp = ap.position_sp
    nan3 = np.full(3, math.nan)
    pos = enu_to_ned(sp.pos_enu_m) if sp and sp.pos_enu_m is not None else nan3
    vel = enu_to_ned(sp.vel_enu_m_s) if sp and sp.vel_enu_m_s is not None else nan3
    acc = enu_to_ned(sp.acc_enu_m_s2) if sp and sp.acc_enu_m_s2 is not None else nan3
    yaw = math.nan if not sp or sp.yaw_rad is None else math.pi / 2 - sp.yaw_rad
    return M.MAVLink_position_target_local_ned_message(
        clock.boot_ms, M.MAV_FRAME_LOCAL_NED, 0, *pos, *vel, *acc, yaw, 0.0)


def _battery_voltage_mv(ap: Autopilot) -> int:
    return round(_CELLS * (3.5 + 0.7 * ap.battery_remaining) * 1000)


def _battery_current_ca(ap: Autopilot) -> int:
    return round(100 * 25.0 * ap.thrust_sp / ap.params["MPC_THR_HOVER"]) if ap.armed else 50


def battery_status(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    cell = round(_battery_voltage_mv(ap) / _CELLS)
    voltages = [cell] * _CELLS + [65535] * (10 - _CELLS)
    consumed = round(5000 * (1.0 - ap.battery_remaining))
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
        _battery_current_ca(ap), consumed, -1, round(100 * ap.battery_remaining))


def home_position(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    lat, lon, alt = ap.origin.enu_to_geodetic(ap.home_enu_m)
    x, y, z = enu_to_ned(ap.home_enu_m)
    return M.MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), x, y, z, [1.0, 0.0, 0.0, 0.0],
        0.0, 0.0, 0.0, clock.usec)


def extended_sys_state(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(ap.landed_state))


def distance_sensor(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message | None:
    """The downward rangefinder (SIM_RNG_MAX > 0, else None: nothing to send), as PX4
    SIH's: the true height above the ground along the body's down axis, clipped to its
    range, in cm. Independent of the estimate: it sees a lift-off an EKF drifting on the
    pad cannot tell from one."""
    max_m = float(ap.params["SIM_RNG_MAX"])
    if max_m <= 0.0:
        return None
    truth = ap.vehicle.truth()
    x, y, z = (float(c) for c in truth.pos_enu_m)
    qx, qy = float(truth.q_wxyz[1]), float(truth.q_wxyz[2])
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # the body z axis' vertical component
    height_m = max(z - float(ap.vehicle.ground_height_m(x, y)), 0.0)
    distance_m = min(height_m / cos_tilt, max_m) if cos_tilt > 0.1 else max_m
    return M.MAVLink_distance_sensor_message(
        clock.boot_ms, 0, round(max_m * 100), round(distance_m * 100),
        M.MAV_DISTANCE_SENSOR_LASER, 0, M.MAV_SENSOR_ROTATION_PITCH_270, 0)


def mission_current(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    total = len(ap.mission)
    if not total:
        state = M.MISSION_STATE_NO_MISSION
    elif ap.mode == FlightMode.MISSION and ap.armed:
        state = M.MISSION_STATE_ACTIVE
    else:
        state = M.MISSION_STATE_NOT_STARTED
    return M.MAVLink_mission_current_message(ap.mission_current, total, state,
                                             int(ap.mode == FlightMode.MISSION))


def autopilot_version(ap: Autopilot, clock: Clock) -> mavlink2.MAVLink_message:
    return M.MAVLink_autopilot_version_message(
        CAPABILITIES, PX4_VERSION, 0, 0, 1, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5049_4C4E_0001)


BUILDERS: dict[int, Builder] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_DISTANCE_SENSOR: distance_sensor,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}

# Default rates (Hz) per link kind, close to PX4's "normal" (GCS) and "onboard" modes.
_GCS_RATES = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0, M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 2.0, M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
_ONBOARD_RATES = {
    **_GCS_RATES,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
}
LINK_RATES = {"gcs": _GCS_RATES, "onboard": _ONBOARD_RATES}
MAX_RATE_HZ = 500.0


class StreamSchedule:
    """Which messages a link streams, at what interval, and when each is next due."""

    def __init__(self, kind: str) -> None:
        self.defaults = {mid: 1.0 / hz for mid, hz in LINK_RATES[kind].items()}
        self.interval_s: dict[int, float] = dict(self.defaults)
        self._next_s: dict[int, float] = {mid: 0.0 for mid in self.interval_s}

    def set_interval(self, msg_id: int, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stop, 0 default, else microseconds."""
        if msg_id not in BUILDERS or msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return False
        if interval_us == -1:
            self.interval_s.pop(msg_id, None)
            return True
        if interval_us == 0:
            if msg_id in self.defaults:
                self.interval_s[msg_id] = self.defaults[msg_id]
            else:
                self.interval_s.pop(msg_id, None)
        elif interval_us > 0:
            self.interval_s[msg_id] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        else:
            return False
        self._next_s[msg_id] = now_s
        return True

    def interval_us(self, msg_id: int) -> int:
        interval = self.interval_s.get(msg_id)
        return -1 if interval is None else round(interval * 1e6)

    def due(self, now_s: float) -> list[int]:
        out = []
        for mid, interval in self.interval_s.items():
            nxt = self._next_s.get(mid, 0.0)
            if now_s + 1e-9 >= nxt:
                out.append(mid)
                # keep the phase, but after a stall restart it rather than burst
                nxt += interval
                self._next_s[mid] = nxt if nxt > now_s else now_s + interval
        return out
