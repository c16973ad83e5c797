"""The SITL's flight modes as PX4 custom modes (``missions.wire.modes`` has the encoding).

Main modes 3 POSCTL, 4 AUTO, 6 OFFBOARD; AUTO sub modes 2 TAKEOFF, 3 LOITER (hold),
4 MISSION, 5 RTL, 6 LAND.
"""

from __future__ import annotations

from missions.wire.constants import (
    MODE_FLAG_AUTO_ENABLED,
    MODE_FLAG_CUSTOM_MODE_ENABLED,
    MODE_FLAG_GUIDED_ENABLED,
    MODE_FLAG_MANUAL_INPUT_ENABLED,
    MODE_FLAG_SAFETY_ARMED,
    MODE_FLAG_STABILIZE_ENABLED,
)
from missions.wire.modes import Px4AutoSub, Px4Main, px4_custom_mode
from sitl.autopilot import FlightMode

_TO_WIRE: dict[FlightMode, tuple[int, int]] = {
    FlightMode.POSCTL: (Px4Main.POSCTL, 0),
    FlightMode.HOLD: (Px4Main.AUTO, Px4AutoSub.LOITER),
    FlightMode.TAKEOFF: (Px4Main.AUTO, Px4AutoSub.TAKEOFF),
    FlightMode.LAND: (Px4Main.AUTO, Px4AutoSub.LAND),
    FlightMode.RTL: (Px4Main.AUTO, Px4AutoSub.RTL),
    FlightMode.MISSION: (Px4Main.AUTO, Px4AutoSub.MISSION),
    FlightMode.OFFBOARD: (Px4Main.OFFBOARD, 0),
}
_FROM_WIRE = {v: k for k, v in _TO_WIRE.items()}


def custom_mode(mode: FlightMode) -> int:
    return px4_custom_mode(*_TO_WIRE[mode])


def base_mode(mode: FlightMode, *, armed: bool) -> int:
    flags = MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAG_STABILIZE_ENABLED | \
        MODE_FLAG_GUIDED_ENABLED
    if mode in (FlightMode.POSCTL,):
        flags |= MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= MODE_FLAG_AUTO_ENABLED
    if armed:
        flags |= MODE_FLAG_SAFETY_ARMED
    return flags


def mode_from_wire(main: int, sub: int) -> FlightMode | None:
    """Our mode for a PX4 (main, sub) pair; None if the SITL cannot fly it.

    ALTCTL is flown as POSCTL (no sticks here); AUTO without a sub mode means LOITER.
    """
    if main == Px4Main.ALTCTL:
        main = Px4Main.POSCTL
    if main in (Px4Main.POSCTL, Px4Main.OFFBOARD):
        sub = 0
    if main == Px4Main.AUTO and sub == 0:
        sub = Px4AutoSub.LOITER
    return _FROM_WIRE.get((main, sub))
