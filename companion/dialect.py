"""What differs between autopilots, behind one interface; PX4 here, ArduPilot in ardupilot.py.

The companion detects the dialect from HEARTBEAT.autopilot (12 PX4, 3 ArduPilot):
``companion.vehicle_link.dialect_for``.

What a pilot asks of its dialect, in the order of a flight:

1. ``streams`` / ``stream_rates_hz(control_rate_hz)``: SET_MESSAGE_INTERVAL requests to
   send on connecting (per link: ArduPilot keeps rates per serial port). The same rates,
   ``required_rates_hz``, are the floor below which the pilot must hold and say so
   (a router's REQUEST_DATA_STREAM can lower them afterwards).
2. ``config_params``: parameters to read before flying, passed to ``configure(params)``.
3. ``takeoff_command(alt_m)``: a COMMAND_LONG to send right after arming, or None.
4. ``motors_live(view_time_s, armed_at_s)``: False until the autopilot applies the thrust
   asked (ArduCopter holds its motors ARMING_DELAY_SEC + MOT_SPOOL_TIME after arming);
   ``ready_to_fly(view_time_s, armed_at_s, landed_state)`` adds "airborne" where a
   take-off command was needed: the reference trajectory must start only once True.
5. ``setpoint(out, ...)``: the message carrying one ControlOutput.
6. ``mission_items(items)``: the downloaded items normalised to the mission as flown
   (the mission client, ``missions.wire.mission_client``, applies the same rules by the
   autopilot's type on every download: ``missions.wire.ardupilot_mission``).
7. ``modes``: the modes the companion asks for, from ``missions.wire.modes``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.controller import ControlOutput
from missions.frames import quat_enu_flu_to_ned_frd
from missions.mission import WireItem
from missions.wire.constants import AUTOPILOT_PX4
from missions.wire.modes import PX4_MODES, ModeCommand, px4_mode_name

M = mavlink2
_IGNORE_RATES = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE |
                 M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE |
                 M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)


class Dialect:
    name = "generic"
    hover_thrust_param = ""
    autopilot = 0  # MAV_AUTOPILOT
    #: The modes the companion asks for ("offboard", "hold", "land"): missions.wire.modes
    modes: ClassVar[dict[str, ModeCommand]] = {}
    # Messages the companion needs, with rates (Hz); the control-rate one is overridden.
    streams: ClassVar[dict[int, float]] = {
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
        M.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
        M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        # A downward rangefinder where there is one (its lift-off: companion.rangefinder);
        # not required: without one, nothing comes and the estimate is read instead.
        M.MAVLINK_MSG_ID_DISTANCE_SENSOR: 50.0,
    }

    #: Parameters the dialect reads before flight (name -> value if unreadable, or None).
    config_params: ClassVar[dict[str, float | None]] = {}
    #: The speed limits of the autopilot's own modes (its hold after a hand-back, return,
    #: land, its own take-off): parameter -> factor to m/s. Above the mission's limit they
    #: are warned of before flight (docs/real-autopilot.md, "parameters").
    own_speed_params: ClassVar[dict[str, float]] = {}

    def configure(self, params: dict[str, float | None]) -> None:
        """Take the values of ``config_params`` read from the autopilot (None: unread)."""

    def stream_rates_hz(self, control_rate_hz: float) -> dict[int, float]:
        """Message id -> rate to request; LOCAL_POSITION_NED at the control rate."""
        rates = dict(self.streams)
        rates[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] = control_rate_hz
        return rates

    def required_rates_hz(self, control_rate_hz: float) -> dict[int, float]:
        """Message id -> the lowest rate (Hz of vehicle time) the flight may go on with:
        80 % of what was asked for the state the law runs on; below it, hold."""
        return {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.8 * control_rate_hz,
                M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                    0.8 * self.streams[M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION]}

    def takeoff_command(self, alt_m: float) -> tuple[int, list[float]] | None:
        """(MAV_CMD, 7 params) to send once armed so that the setpoints can lift the
        vehicle, or None when the setpoints alone do (PX4, ArduPilot thrust targets)."""
        return None

    def motors_live(self, view_time_s: float, armed_at_s: float) -> bool:
        """Do the motors make the thrust asked, at vehicle time view_time_s, when the
        vehicle armed at armed_at_s (vehicle time of the accepted arm command)?"""
        return view_time_s >= armed_at_s

    def ready_to_fly(self, view_time_s: float, armed_at_s: float, landed_state: int) -> bool:
        """May the mission's reference start now? (The pilot's "motors are live" hook.)

        The motors are live and, where the dialect needed a take-off command, the vehicle
        is airborne (EXTENDED_SYS_STATE). Until then the pilot sends what it sends before
        the flight (and nothing while an autopilot's own take-off runs).
        """
        if not self.motors_live(view_time_s, armed_at_s):
            return False
        return self.takeoff_command(0.0) is None or \
            landed_state == M.MAV_LANDED_STATE_IN_AIR

    def mode_name(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> str:
        raise NotImplementedError

    def shows(self, heartbeat: mavlink2.MAVLink_heartbeat_message | None,
              mode: ModeCommand) -> bool:
        """The heartbeat shows the mode that ``mode`` asks for."""
        return heartbeat is not None and mode.shown_by(self.autopilot, heartbeat.custom_mode)

    def is_offboard(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> bool:
        return self.shows(heartbeat, self.offboard_mode())

    def offboard_mode(self) -> ModeCommand:
        return self.modes["offboard"]

    def land_mode(self) -> ModeCommand:
        return self.modes["land"]

    def hold_mode(self) -> ModeCommand:
        """The autopilot's position hold: PX4 AUTO.LOITER, ArduPilot LOITER."""
        return self.modes["hold"]

    def setpoint(self, out: ControlOutput, *, time_boot_ms: int, target_system: int,
                 target_component: int) -> mavlink2.MAVLink_message:
        """Attitude + normalised thrust as SET_ATTITUDE_TARGET (quaternion FRD -> NED)."""
        q = quat_enu_flu_to_ned_frd(out.setpoint.q_wxyz)
        return M.MAVLink_set_attitude_target_message(
            time_boot_ms, target_system, target_component, _IGNORE_RATES,
            [float(v) for v in q], 0.0, 0.0, 0.0, float(np.clip(out.thrust, 0.0, 1.0)))

    def mission_items(self, items: list[WireItem]) -> list[WireItem]:
        """The mission as flown, from the items the autopilot returns on download."""
        return items


class Px4(Dialect):
    """PX4: OFFBOARD (main mode 6) entered while setpoints already stream."""

    name = "PX4"
    hover_thrust_param = "MPC_THR_HOVER"
    own_speed_params: ClassVar[dict[str, float]] = {
        "MPC_Z_VEL_MAX_UP": 1.0, "MPC_Z_VEL_MAX_DN": 1.0, "MPC_XY_VEL_MAX": 1.0,
        "MPC_TKO_SPEED": 1.0}
    autopilot = AUTOPILOT_PX4
    modes: ClassVar[dict[str, ModeCommand]] = PX4_MODES

    def mode_name(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> str:
        return px4_mode_name(heartbeat.custom_mode)
