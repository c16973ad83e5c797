"""Everything ArduPilot-specific (Copter), in one place.

- The companion flies in GUIDED (Copter mode 4); LAND is 9, LOITER 5, RTL 6.
- Attitude targets: SET_ATTITUDE_TARGET is read as thrust only when GUID_OPTIONS has
  bit 3 ("SetAttitudeTarget interprets Thrust As Thrust"); otherwise ArduPilot reads the
  thrust field as a climb rate, which would be dangerous. When the bit is not set the
  companion sends the law's acceleration instead, as SET_POSITION_TARGET_LOCAL_NED with
  type_mask 3135 (acceleration only), and ArduPilot's own attitude controller turns it
  into an attitude. Targets are re-sent far inside GUID_TIMEOUT (3 s).
- Thrust targets: ArduCopter multiplies the thrust it is sent by 1/cos(tilt) (its angle
  boost, ATC_ANGLE_BOOST, on by default; AC_AttitudeControl_Multi::get_throttle_boosted,
  cos clamped at 0.1); the law's thrust is already the full thrust along the body axis,
  so it is sent times cos(tilt of the setpoint) and arrives as asked.
- Take-off: while landed, GUIDED's acceleration submode stays in ground handling
  (motors at idle, ModeGuided: is_disarmed_or_landed) and acceleration targets never lift
  the vehicle; thrust targets do, but ArduCopter SITL then jumps (1.25 m/s up within
  0.3 s after a 2 s creep). A MAV_CMD_NAV_TAKEOFF after arming lifts it smoothly with
  either kind (``takeoff_command``), and the targets take over once it is airborne.
- Arming: ArduCopter holds the motors ARMING_DELAY_SEC (2 s) after arming, then spools
  up over MOT_SPOOL_TIME (0.5 s): ``motors_live`` says when thrust is what is asked.
- Hover thrust: MOT_THST_HOVER. Telemetry streams only when asked (SET_MESSAGE_INTERVAL),
  per serial port; a router (MAVProxy) re-sends REQUEST_DATA_STREAM and lowers them
  unless told not to (``--streamrate -1``).
- Modes (GUIDED, LOITER, LAND, names): ``missions.wire.modes``. A mission download has
  home at seq 0 and other frames than were uploaded: ``missions.wire.ardupilot_mission``
  (the GCS's uploads and downloads follow the same rules).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.controller import ControlOutput
from companion.dialect import Dialect
from missions.frames import enu_to_ned
from missions.mission import WireItem
from missions.wire import ardupilot_mission
from missions.wire.constants import AUTOPILOT_ARDUPILOT
from missions.wire.modes import COPTER_MODES, CopterMode, ModeCommand, copter_mode_name

M = mavlink2
GUIDED, LOITER, RTL, LAND = (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                             CopterMode.LAND)
GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3
TYPE_MASK_ACCELERATION = 3135  # ignore position, velocity, yaw, yaw rate
ARMING_DELAY_S = 2.0  # ARMING_DELAY_SEC default
SPOOL_TIME_S = 0.5  # MOT_SPOOL_TIME default
MIN_BOOST_COS = 0.1  # ArduCopter's clamp of cos(tilt) in the angle boost


class ArduPilot(Dialect):
    name = "ArduPilot"
    hover_thrust_param = "MOT_THST_HOVER"
    autopilot = AUTOPILOT_ARDUPILOT
    modes: ClassVar[dict[str, ModeCommand]] = COPTER_MODES

    config_params: ClassVar[dict[str, float | None]] = {
        "GUID_OPTIONS": None, "ATC_ANGLE_BOOST": 1.0, "ARMING_DELAY_SEC": ARMING_DELAY_S,
        "MOT_SPOOL_TIME": SPOOL_TIME_S}
    own_speed_params: ClassVar[dict[str, float]] = {  # cm/s
        "WPNAV_SPEED_UP": 0.01, "WPNAV_SPEED_DN": 0.01, "WPNAV_SPEED": 0.01,
        "PILOT_SPEED_UP": 0.01, "PILOT_SPEED_DN": 0.01, "LOIT_SPEED": 0.01}

    def __init__(self) -> None:
        self.thrust_as_thrust = False  # set from GUID_OPTIONS once read
        self.angle_boost = True  # ATC_ANGLE_BOOST (ArduCopter's default: on)
        self.arming_delay_s = ARMING_DELAY_S
        self.spool_time_s = SPOOL_TIME_S

    def configure(self, params: dict[str, float | None] | float | None = None) -> None:
        """From the ``config_params`` values read (None: could not be read, default used).

        A bare number is taken as GUID_OPTIONS (the older call).
        """
        if not isinstance(params, dict):
            params = {"GUID_OPTIONS": params}
        guid = params.get("GUID_OPTIONS")
        self.thrust_as_thrust = guid is not None and math.isfinite(guid) and \
            int(guid) & GUID_OPTIONS_THRUST_AS_THRUST != 0
        boost = params.get("ATC_ANGLE_BOOST")
        self.angle_boost = boost is None or not math.isfinite(boost) or boost != 0
        self.arming_delay_s = _non_negative(params.get("ARMING_DELAY_SEC"), ARMING_DELAY_S)
        self.spool_time_s = _non_negative(params.get("MOT_SPOOL_TIME"), SPOOL_TIME_S)

    def takeoff_command(self, alt_m: float) -> tuple[int, list[float]] | None:
        """NAV_TAKEOFF (param7: altitude above home, m), with either setpoint kind:
        acceleration targets never lift a landed ArduCopter, and thrust targets meet its
        lift-off jump on ArduCopter SITL (a creep, then 1.25 m/s in SIM_STATE within
        0.3 s, the thrust already falling). Its own take-off lifts it at up to 0.38 m/s;
        the companion takes over in the air."""
        return M.MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, float(alt_m)]

    def motors_live(self, view_time_s: float, armed_at_s: float) -> bool:
        return view_time_s >= armed_at_s + self.arming_delay_s + self.spool_time_s

    def boosted_thrust(self, thrust: float, q_wxyz: np.ndarray) -> float:
        """The thrust to send so that ArduCopter's angle boost turns it into ``thrust``."""
        if not self.angle_boost:
            return thrust
        x, y = float(q_wxyz[1]), float(q_wxyz[2])
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # body z against the vertical
        return thrust * min(max(cos_tilt, MIN_BOOST_COS), 1.0)

    def mode_name(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> str:
        return copter_mode_name(heartbeat.custom_mode)

    def setpoint(self, out: ControlOutput, *, time_boot_ms: int, target_system: int,
                 target_component: int) -> mavlink2.MAVLink_message:
        if self.thrust_as_thrust:
            msg = super().setpoint(out, time_boot_ms=time_boot_ms,
                                   target_system=target_system,
                                   target_component=target_component)
            msg.thrust = float(np.clip(self.boosted_thrust(out.thrust, out.setpoint.q_wxyz),
                                       0.0, 1.0))
            return msg
        acc = enu_to_ned(out.u_m_s2)
        nan = float("nan")
        return M.MAVLink_set_position_target_local_ned_message(
            time_boot_ms, target_system, target_component, M.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_ACCELERATION, nan, nan, nan, nan, nan, nan,
            *(float(a) for a in np.asarray(acc)), nan, nan)

    def mission_items(self, items: list[WireItem]) -> list[WireItem]:
        return ardupilot_mission.items_flown(items)


def _non_negative(value: float | None, default: float) -> float:
    if value is None or not math.isfinite(value) or value < 0:
        return default
    return float(value)
