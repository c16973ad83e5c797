"""Everything ArduPilot-specific (Copter), in one place.

- The companion flies in GUIDED (Copter mode 4); LAND is 9, LOITER 5, RTL 6.
- Attitude targets: SET_ATTITUDE_TARGET is read as thrust only when GUID_OPTIONS has
  bit 3 ("SetAttitudeTarget interprets Thrust As Thrust"); otherwise ArduPilot reads the
  thrust field as a climb rate, which would be dangerous. When the bit is not set the
  companion sends the law's acceleration instead, as SET_POSITION_TARGET_LOCAL_NED with
  type_mask 3135 (acceleration only), and ArduPilot's own attitude controller turns it
  into an attitude. Targets are re-sent far inside GUID_TIMEOUT (3 s).
- Hover thrust: MOT_THST_HOVER. Telemetry streams only when asked (SET_MESSAGE_INTERVAL).
- A mission download has home at seq 0 and returns frame 6 items as frame 3.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.controller import ControlOutput
from companion.dialect import Dialect, ModeCommand
from missions.frames import enu_to_ned
from missions.mission import Frame, WireItem

M = mavlink2
GUIDED, LOITER, RTL, LAND = 4, 5, 6, 9
GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3
TYPE_MASK_ACCELERATION = 3135  # ignore position, velocity, yaw, yaw rate
_NAMES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
          6: "RTL", 7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS"}


class ArduPilot(Dialect):
    name = "ArduPilot"
    hover_thrust_param = "MOT_THST_HOVER"

    def __init__(self) -> None:
        self.thrust_as_thrust = False  # set from GUID_OPTIONS once read

    def configure(self, guid_options: float | None) -> None:
        self.thrust_as_thrust = guid_options is not None and \
            int(guid_options) & GUID_OPTIONS_THRUST_AS_THRUST != 0

    def mode_name(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> str:
        return _NAMES.get(heartbeat.custom_mode, f"MODE{heartbeat.custom_mode}")

    def is_offboard(self, heartbeat: mavlink2.MAVLink_heartbeat_message) -> bool:
        return heartbeat.custom_mode == GUIDED

    def offboard_mode(self) -> ModeCommand:
        return ModeCommand(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)

    def land_mode(self) -> ModeCommand:
        return ModeCommand(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND)

    def setpoint(self, out: ControlOutput, *, time_boot_ms: int, target_system: int,
                 target_component: int) -> mavlink2.MAVLink_message:
        if self.thrust_as_thrust:
            return super().setpoint(out, time_boot_ms=time_boot_ms,
                                    target_system=target_system,
                                    target_component=target_component)
        acc = enu_to_ned(out.u_m_s2)
        nan = float("nan")
        return M.MAVLink_set_position_target_local_ned_message(
            time_boot_ms, target_system, target_component, M.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_ACCELERATION, nan, nan, nan, nan, nan, nan,
            *(float(a) for a in np.asarray(acc)), nan, nan)

    def mission_items(self, items: list[WireItem]) -> list[WireItem]:
        flown = items[1:] if items and items[0].seq == 0 else items  # seq 0 is home
        out = []
        for seq, w in enumerate(flown):
            frame = Frame.GLOBAL_RELATIVE_ALT_INT if w.frame == Frame.GLOBAL_RELATIVE_ALT \
                else w.frame
            out.append(w._replace(seq=seq, frame=int(frame)))
        return out
