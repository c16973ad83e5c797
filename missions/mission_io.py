"""Mission files by suffix, and the checks a mission must pass before it is flown."""

from __future__ import annotations

import math
import os
from pathlib import Path

from missions.mission import NAV_COMMANDS, Command, Frame, Mission, MissionError, MissionItem
from missions.plan_file import DEFAULT_MAX_BYTES, load_plan, save_plan
from missions.wpl_file import load_wpl, save_wpl

PLAN_SUFFIXES = frozenset({".plan"})
WPL_SUFFIXES = frozenset({".waypoints", ".txt"})

#: Frames accepted for items that fly to a position (x, y are latitude, longitude).
POSITION_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT,
                             Frame.GLOBAL_RELATIVE_ALT_INT})
#: Frames accepted for navigation commands without a position (return to launch).
NAV_FRAMES = POSITION_FRAMES | {Frame.MISSION}
#: Frames accepted for DO_ commands.
DO_FRAMES = frozenset({Frame.MISSION})
SPEED_TYPES = {0: "airspeed", 1: "ground speed", 2: "climb speed", 3: "descent speed"}


def load_mission(path: str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Read a .plan or a WPL (.waypoints, .txt) file, chosen by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_SUFFIXES:
        return load_plan(path, max_bytes=max_bytes)
    if suffix in WPL_SUFFIXES:
        return load_wpl(path, max_bytes=max_bytes)
    raise MissionError(f"{path}: unknown mission file type {suffix!r} "
                       "(expected .plan, .waypoints or .txt)")


def save_mission(mission: Mission, path: str | os.PathLike[str]) -> None:
    """Write a .plan or a WPL file, chosen by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_SUFFIXES:
        save_plan(mission, path)
    elif suffix in WPL_SUFFIXES:
        save_wpl(mission, path)
    else:
        raise MissionError(f"{path}: unknown mission file type {suffix!r} "
                           "(expected .plan, .waypoints or .txt)")


def validate_mission(mission: Mission, *, max_speed_m_s: float | None = None) -> None:
    """Raise MissionError (naming the item index and field) unless the mission can fly.

    ``max_speed_m_s``: speeds at or above it are refused (DO_CHANGE_SPEED and the
    mission's cruise and hover speeds).
    """
    if max_speed_m_s is not None and not (math.isfinite(max_speed_m_s) and max_speed_m_s > 0):
        raise ValueError(f"max_speed_m_s must be a positive number, got {max_speed_m_s}")
    if not mission.items:
        raise MissionError("mission has no items")
    if mission.planned_home is not None:
        _check_lat_lon_alt("planned_home", *mission.planned_home)
    for name, speed in (("cruise_speed_m_s", mission.cruise_speed_m_s),
                        ("hover_speed_m_s", mission.hover_speed_m_s)):
        if speed is not None:
            _check_speed(f"mission {name}", speed, max_speed_m_s)
    for index, item in enumerate(mission.items):
        validate_item(index, item, max_speed_m_s=max_speed_m_s)


def validate_item(index: int, item: MissionItem, *, max_speed_m_s: float | None = None) -> None:
    """Raise MissionError (with ``field`` set) unless this one item can fly."""
    try:
        command = Command(item.command)
    except ValueError:
        supported = ", ".join(f"{c.value} {c.name}" for c in Command)
        raise MissionError(f"item {index}: command: {item.command} is not supported "
                           f"(supported: {supported})", field="command") from None
    where = f"item {index} ({command.name})"
    if command in NAV_COMMANDS:
        allowed = POSITION_FRAMES
    elif command.name.startswith("NAV_"):
        allowed = NAV_FRAMES
    else:
        allowed = DO_FRAMES
    if item.frame not in allowed:
        names = ", ".join(f"{f} {Frame(f).name}" for f in sorted(allowed))
        raise MissionError(f"{where}: frame: {item.frame} is not supported for this command "
                           f"(supported: {names})", field="frame")
    if command in NAV_COMMANDS:
        _check_lat_lon_alt(where, item.x, item.y, item.z)
    if command == Command.NAV_LOITER_TIME and not (math.isfinite(item.param1)
                                                   and item.param1 >= 0):
        raise MissionError(f"{where}: param1 (hold time, s): expected >= 0, got {item.param1}",
                           field="param1")
    if command == Command.DO_CHANGE_SPEED:
        if item.param1 not in SPEED_TYPES:
            raise MissionError(f"{where}: param1 (speed type): expected one of "
                               f"{sorted(SPEED_TYPES)}, got {item.param1}", field="param1")
        _check_speed(f"{where}: param2 (speed, m/s)", item.param2, max_speed_m_s, field="param2")


def _check_lat_lon_alt(where: str, lat: float, lon: float, alt: float) -> None:
    for field, name, value in (("x", "x (latitude)", lat), ("y", "y (longitude)", lon),
                               ("z", "z (altitude)", alt)):
        if not math.isfinite(value):
            raise MissionError(f"{where}: {name}: not a finite number: {value}", field=field)
    if not -90.0 <= lat <= 90.0:
        raise MissionError(f"{where}: x (latitude): {lat} is out of range [-90, 90]", field="x")
    if not -180.0 <= lon <= 180.0:
        raise MissionError(f"{where}: y (longitude): {lon} is out of range [-180, 180]",
                           field="y")


def _check_speed(where: str, speed: float, max_speed_m_s: float | None,
                 field: str | None = None) -> None:
    if not (math.isfinite(speed) and speed > 0):
        raise MissionError(f"{where}: expected a positive speed, got {speed}", field=field)
    if max_speed_m_s is not None and speed >= max_speed_m_s:
        raise MissionError(f"{where}: {speed} m/s is at or above the limit "
                           f"of {max_speed_m_s} m/s", field=field)
