"""PX4's custom-mode encoding on MAVLink: custom_mode = main << 16 | sub << 24.

Main modes 1 MANUAL, 2 ALTCTL, 3 POSCTL, 4 AUTO, 5 ACRO, 6 OFFBOARD, 7 STABILIZED;
AUTO sub modes 2 TAKEOFF, 3 LOITER (hold), 4 MISSION, 5 RTL, 6 LAND.
"""

from __future__ import annotations

from sitl.autopilot import FlightMode

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
MAIN_STABILIZED = 7
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6

# MAV_MODE_FLAG bits
FLAG_CUSTOM_MODE_ENABLED = 1
FLAG_AUTO_ENABLED = 4
FLAG_GUIDED_ENABLED = 8
FLAG_STABILIZE_ENABLED = 16
FLAG_MANUAL_INPUT_ENABLED = 64
FLAG_SAFETY_ARMED = 128

_TO_WIRE: dict[FlightMode, tuple[int, int]] = {
    FlightMode.POSCTL: (MAIN_POSCTL, 0),
    FlightMode.HOLD: (MAIN_AUTO, SUB_LOITER),
    FlightMode.TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    FlightMode.LAND: (MAIN_AUTO, SUB_LAND),
    FlightMode.RTL: (MAIN_AUTO, SUB_RTL),
    FlightMode.MISSION: (MAIN_AUTO, SUB_MISSION),
    FlightMode.OFFBOARD: (MAIN_OFFBOARD, 0),
}
_FROM_WIRE = {v: k for k, v in _TO_WIRE.items()}


def custom_mode(mode: FlightMode) -> int:
    main, sub = _TO_WIRE[mode]
    return (main << 16) | (sub << 24)


def base_mode(mode: FlightMode, *, armed: bool) -> int:
    flags = FLAG_CUSTOM_MODE_ENABLED | FLAG_STABILIZE_ENABLED | FLAG_GUIDED_ENABLED
    if mode in (FlightMode.POSCTL,):
        flags |= FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= FLAG_AUTO_ENABLED
    if armed:
        flags |= FLAG_SAFETY_ARMED
    return flags


def mode_from_wire(main: int, sub: int) -> FlightMode | None:
    """Our mode for a PX4 (main, sub) pair; None if the SITL cannot fly it.

    ALTCTL is flown as POSCTL (no sticks here); AUTO without a sub mode means LOITER.
    """
    if main == MAIN_ALTCTL:
        main = MAIN_POSCTL
    if main in (MAIN_POSCTL, MAIN_OFFBOARD):
        sub = 0
    if main == MAIN_AUTO and sub == 0:
        sub = SUB_LOITER
    return _FROM_WIRE.get((main, sub))
