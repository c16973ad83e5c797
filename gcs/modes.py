"""Flight mode names and mode-change commands for PX4 and ArduPilot Copter.

PX4 packs its mode into HEARTBEAT.custom_mode as main << 16 | sub << 24 (main 4 AUTO
with sub modes 2 TAKEOFF, 3 LOITER (hold), 4 MISSION, 5 RTL, 6 LAND; main 6 OFFBOARD).
ArduPilot Copter sends the mode number itself (5 LOITER, 6 RTL, 9 LAND, 4 GUIDED).
A mode change is MAV_CMD_DO_SET_MODE with param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and
the custom mode in param2 (PX4: main) and param3 (PX4: sub).
"""

from __future__ import annotations

from dataclasses import dataclass

AUTOPILOT_ARDUPILOT = 3
AUTOPILOT_PX4 = 12
CUSTOM_MODE_ENABLED = 1
ARMED_FLAG = 128

PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
            7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                8: "FOLLOW_TARGET", 9: "PRECLAND"}
ARDUCOPTER = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
              6: "RTL", 7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}


def mode_name(autopilot: int, base_mode: int, custom_mode: int) -> str:
    """Human name of the mode in a HEARTBEAT ("AUTO.LOITER", "OFFBOARD", "LAND", ...)."""
    if not base_mode & CUSTOM_MODE_ENABLED:
        return f"base mode {base_mode}"
    if autopilot == AUTOPILOT_PX4:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = PX4_MAIN.get(main, f"main {main}")
        if main == 4:
            return f"AUTO.{PX4_AUTO_SUB.get(sub, f'sub {sub}')}"
        return name
    if autopilot == AUTOPILOT_ARDUPILOT:
        return ARDUCOPTER.get(custom_mode, f"mode {custom_mode}")
    return f"custom mode {custom_mode}"


@dataclass(frozen=True)
class ModeCommand:
    """DO_SET_MODE parameters for one mode of one autopilot."""

    name: str
    param1: float
    param2: float
    param3: float = 0.0


_PX4 = {"hold": ModeCommand("AUTO.LOITER", CUSTOM_MODE_ENABLED, 4, 3),
        "land": ModeCommand("AUTO.LAND", CUSTOM_MODE_ENABLED, 4, 6),
        "return": ModeCommand("AUTO.RTL", CUSTOM_MODE_ENABLED, 4, 5)}
_ARDUPILOT = {"hold": ModeCommand("LOITER", CUSTOM_MODE_ENABLED, 5),
              "land": ModeCommand("LAND", CUSTOM_MODE_ENABLED, 9),
              "return": ModeCommand("RTL", CUSTOM_MODE_ENABLED, 6)}


def mode_command(autopilot: int, action: str) -> ModeCommand:
    """DO_SET_MODE for "hold", "land" or "return" (PX4 unless the autopilot is ArduPilot)."""
    table = _ARDUPILOT if autopilot == AUTOPILOT_ARDUPILOT else _PX4
    return table[action]
