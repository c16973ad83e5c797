"""Flight modes of PX4 and ArduPilot Copter on MAVLink: names, encoding, mode commands.

PX4 packs its mode into HEARTBEAT.custom_mode as main << 16 | sub << 24 (main 4 AUTO
with sub modes 2 TAKEOFF, 3 LOITER (hold), 4 MISSION, 5 RTL, 6 LAND; main 6 OFFBOARD).
ArduPilot Copter sends the mode number itself (4 GUIDED, 5 LOITER, 6 RTL, 9 LAND).
A mode change is MAV_CMD_DO_SET_MODE with param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and
the custom mode in param2 (PX4: main) and param3 (PX4: sub).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from missions.wire.constants import (
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    MODE_FLAG_CUSTOM_MODE_ENABLED,
)


class Px4Main(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSub(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


class CopterMode(IntEnum):
    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    POSHOLD = 16
    BRAKE = 17
    GUIDED_NOGPS = 20
    SMART_RTL = 21


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (int(main) << 16) | (int(sub) << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def px4_mode_name(custom_mode: int) -> str:
    """"AUTO.LOITER", "OFFBOARD", ... ("main N" / "AUTO.sub N" when unknown)."""
    main, sub = px4_main_sub(custom_mode)
    if main == Px4Main.AUTO:
        return f"AUTO.{_name(Px4AutoSub, sub, 'sub')}"
    return _name(Px4Main, main, "main")


def copter_mode_name(custom_mode: int) -> str:
    return _name(CopterMode, custom_mode, "mode")


def _name(enum: type[IntEnum], value: int, what: str) -> str:
    try:
        return enum(value).name
    except ValueError:
        return f"{what} {value}"


def mode_name(autopilot: int, base_mode: int, custom_mode: int) -> str:
    """Human name of the mode in a HEARTBEAT ("AUTO.LOITER", "OFFBOARD", "LAND", ...)."""
    if not base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base mode {base_mode}"
    if autopilot == AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if autopilot == AUTOPILOT_ARDUPILOT:
        return copter_mode_name(custom_mode)
    return f"custom mode {custom_mode}"


@dataclass(frozen=True)
class ModeCommand:
    """MAV_CMD_DO_SET_MODE parameters for one mode of one autopilot."""

    name: str
    custom_main: int  # param2: PX4's main mode, ArduPilot's mode number
    custom_sub: int = 0  # param3: PX4's sub mode
    base_mode: int = MODE_FLAG_CUSTOM_MODE_ENABLED  # param1

    @property
    def params(self) -> tuple[float, float, float]:
        """param1..3 of MAV_CMD_DO_SET_MODE."""
        return float(self.base_mode), float(self.custom_main), float(self.custom_sub)

    def shown_by(self, autopilot: int, custom_mode: int) -> bool:
        """A heartbeat's custom_mode is this mode (a PX4 main mode without a sub mode
        matches any of its sub modes)."""
        if autopilot == AUTOPILOT_ARDUPILOT:
            return custom_mode == self.custom_main
        main, sub = px4_main_sub(custom_mode)
        return main == self.custom_main and (self.custom_sub == 0 or sub == self.custom_sub)


# What the processes ask of an autopilot: "offboard" is the companion's mode.
PX4_MODES = {
    "offboard": ModeCommand("OFFBOARD", Px4Main.OFFBOARD),
    "hold": ModeCommand("AUTO.LOITER", Px4Main.AUTO, Px4AutoSub.LOITER),
    "land": ModeCommand("AUTO.LAND", Px4Main.AUTO, Px4AutoSub.LAND),
    "return": ModeCommand("AUTO.RTL", Px4Main.AUTO, Px4AutoSub.RTL),
}
COPTER_MODES = {
    "offboard": ModeCommand("GUIDED", CopterMode.GUIDED),
    "hold": ModeCommand("LOITER", CopterMode.LOITER),
    "land": ModeCommand("LAND", CopterMode.LAND),
    "return": ModeCommand("RTL", CopterMode.RTL),
}


def mode_command(autopilot: int, action: str) -> ModeCommand:
    """DO_SET_MODE for "offboard", "hold", "land" or "return" (PX4 unless the autopilot
    is ArduPilot); KeyError for another action."""
    table = COPTER_MODES if autopilot == AUTOPILOT_ARDUPILOT else PX4_MODES
    return table[action]
