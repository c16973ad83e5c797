"""``QGC WPL 110`` and ``QGC WPL 120`` waypoint files (QGroundControl, Mission Planner,
MAVProxy, Parrot).

A header line ``QGC WPL 110`` (or ``120``), then one line per item with 12 tab-separated
columns::

    INDEX CURRENT_WP COORD_FRAME COMMAND PARAM1 PARAM2 PARAM3 PARAM4 X Y Z AUTOCONTINUE

``QGC WPL 110``: by QGroundControl's and Mission Planner's convention the line with index
0 is the home position (a NAV_WAYPOINT, frame 0, altitude AMSL); it maps to
``Mission.planned_home``, and the mission items follow from index 1. A home line of
latitude 0 and longitude 0 means "unknown" (that is what is written for a mission without
a planned home). Row 0 with another command (files written for MAVSDK, e.g. a
NAV_TAKEOFF) is no home line: it is kept as the first mission item, as MAVSDK keeps it,
the planned home is unknown, and ``Mission.warnings`` says so.

``QGC WPL 120`` (QGroundControl's older files, Parrot's flight plans) has no home line:
every line from index 0 is a mission item. Files are always written as ``QGC WPL 110``.

Floats are written with ``repr`` so that a file read back gives exactly the same numbers.
Columns may be separated by tabs or by runs of spaces when reading.

The format has no place for notes, speeds or the extra content of a .plan file; those
are not written.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from missions.mission import (
    LAT_LON_FRAMES,
    Command,
    Frame,
    Mission,
    MissionError,
    MissionItem,
    command_name,
)
from missions.plan_file import NAN
from missions.textfile import DEFAULT_MAX_BYTES, atomic_write_text, read_limited_text

HEADER = "QGC WPL 110"
HEADER_NO_HOME = "QGC WPL 120"
COLUMNS = ("INDEX", "CURRENT_WP", "COORD_FRAME", "COMMAND", "PARAM1", "PARAM2", "PARAM3",
           "PARAM4", "X/latitude", "Y/longitude", "Z/altitude", "AUTOCONTINUE")
_INT_RANGES = {0: (0, 2**31 - 1), 1: (0, 1), 2: (0, 255), 3: (0, 65535), 11: (0, 1)}


class WplFileError(MissionError):
    """A WPL file that cannot be read; the message names the line and column."""


def load_wpl(path: str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Read a ``QGC WPL 110`` file."""
    text = read_limited_text(path, max_bytes=max_bytes, error=WplFileError)
    return parse_wpl(text, source=str(path), max_bytes=max_bytes)


def parse_wpl(text: str, *, source: str = "<string>",
              max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Mission from the text of a WPL file; ``source`` names it in error messages."""
    if len(text.encode("utf-8", "surrogatepass")) > max_bytes:
        raise WplFileError(f"{source}: larger than the {max_bytes} byte limit")
    lines = text.lstrip("\ufeff").splitlines()
    header = " ".join(lines[0].split()) if lines else ""
    if header not in (HEADER, HEADER_NO_HOME):
        raise WplFileError(f"{source}:1: expected header {HEADER!r} or {HEADER_NO_HOME!r}, "
                           f"got {header[:40]!r}")
    home_row = header == HEADER
    home: tuple[float, float, float] | None = None
    items: list[MissionItem] = []
    warnings: list[str] = []
    expected_index = 0
    for lineno, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields:
            continue
        where = f"{source}:{lineno}"
        if len(fields) != len(COLUMNS):
            raise WplFileError(f"{where}: expected {len(COLUMNS)} columns "
                               f"({' '.join(COLUMNS)}), got {len(fields)}")
        ints = {k: _integer(fields[k], where, k) for k in _INT_RANGES}
        floats = [_number(fields[k], where, k) for k in range(4, 11)]
        if ints[0] != expected_index:
            raise WplFileError(f"{where}: column 1 (INDEX): expected {expected_index} "
                               f"(indices count up from 0), got {ints[0]}")
        expected_index += 1
        item = MissionItem(command=ints[3], frame=ints[2], param1=floats[0], param2=floats[1],
                           param3=floats[2], param4=floats[3], x=floats[4], y=floats[5],
                           z=floats[6], autocontinue=bool(ints[11]))
        if ints[0] == 0 and home_row and item.command == Command.NAV_WAYPOINT:
            _check_position(item, where, is_global=True)
            home = None if item.x == 0.0 and item.y == 0.0 else (item.x, item.y, item.z)
            continue
        if ints[0] == 0 and home_row:
            warnings.append(f"{where}: row 0 is {command_name(item.command)}, not a home "
                            "waypoint: kept as mission item 0 (as MAVSDK reads it); the "
                            "planned home is unknown")
        if item.has_position and item.frame != Frame.MISSION:
            _check_position(item, where, is_global=item.frame in LAT_LON_FRAMES)
        items.append(item)
    return Mission(items=tuple(items), planned_home=home, warnings=tuple(warnings))


def dump_wpl(mission: Mission) -> str:
    """Text of a ``QGC WPL 110`` file: home as index 0, then the items."""
    lat, lon, alt = mission.planned_home if mission.planned_home is not None else (0.0,) * 3
    home = MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL, param4=0.0,
                       x=lat, y=lon, z=alt)
    rows = [HEADER, _row(0, home, current=True)]
    for i, item in enumerate(mission.items):
        if item.has_position and item.frame != Frame.MISSION and not all(
                math.isfinite(v) for v in (item.x, item.y, item.z)):
            raise WplFileError(f"cannot write WPL: item {i}: position is not finite "
                               f"({item.x}, {item.y}, {item.z})")
        rows.append(_row(i + 1, item, current=False))
    return "\n".join(rows) + "\n"


def save_wpl(mission: Mission, path: str | os.PathLike[str]) -> None:
    """Write ``mission`` to a WPL file (atomically)."""
    atomic_write_text(Path(path), dump_wpl(mission))


def _row(index: int, item: MissionItem, *, current: bool) -> str:
    values = (item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z)
    return "\t".join([str(index), str(int(current)), str(int(item.frame)),
                      str(int(item.command)), *(repr(float(v)) for v in values),
                      str(int(item.autocontinue))])


def _column(k: int) -> str:
    return f"column {k + 1} ({COLUMNS[k]})"


def _integer(token: str, where: str, k: int) -> int:
    try:
        if "_" in token:
            raise ValueError(token)
        value = int(token)
    except ValueError:
        raise WplFileError(f"{where}: {_column(k)}: not an integer: {token[:40]!r}") from None
    lo, hi = _INT_RANGES[k]
    if not lo <= value <= hi:
        raise WplFileError(f"{where}: {_column(k)}: {value} is out of range [{lo}, {hi}]")
    return value


def _number(token: str, where: str, k: int) -> float:
    try:
        if "_" in token:
            raise ValueError(token)
        value = float(token)
    except ValueError:
        raise WplFileError(f"{where}: {_column(k)}: not a number: {token[:40]!r}") from None
    return NAN if math.isnan(value) else value


def _check_position(item: MissionItem, where: str, *, is_global: bool) -> None:
    for k, value in ((8, item.x), (9, item.y), (10, item.z)):
        if not math.isfinite(value):
            raise WplFileError(f"{where}: {_column(k)}: a positional item needs a finite "
                               f"value, got {value}")
    if is_global and not -90.0 <= item.x <= 90.0:
        raise WplFileError(f"{where}: {_column(8)}: {item.x} is out of range [-90, 90]")
    if is_global and not -180.0 <= item.y <= 180.0:
        raise WplFileError(f"{where}: {_column(9)}: {item.y} is out of range [-180, 180]")
