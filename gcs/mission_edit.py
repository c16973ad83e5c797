"""Missions in the ground station: reading an uploaded file, and scene <-> mission.

An uploaded file is refused as a whole, with the reason, unless it is at most
``max_bytes`` long, parses as a ``.plan`` (JSON) or a WPL 110 file (``.waypoints`` /
``.txt``) and passes ``missions.mission_io.validate_mission``; nothing reaches the
vehicle from a refused file.

Scene positions are world ENU metres (the frame of the world file); mission items are
latitude, longitude and altitude (relative to home for frames 3 and 6, AMSL for 0 and
5). ``home_alt_m`` (AMSL) resolves relative altitudes: the mission's planned home, else
the vehicle's home, else the origin's altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import PurePath

import numpy as np

from missions.complex_items import CORRIDOR_SCAN, replace_complex
from missions.corridor import (
    corridor_outline_xy,
    corridor_polyline_xy,
    corridor_scan_from_conductor,
    inspection_mission,
    regenerate_corridor,
)
from missions.frames import GeodeticOrigin
from missions.mission import (
    RELATIVE_ALT_FRAMES,
    Command,
    Frame,
    Mission,
    MissionError,
    MissionItem,
    item_position_enu,
)
from missions.mission_io import PLAN_SUFFIXES, WPL_SUFFIXES, validate_mission
from missions.plan_file import DEFAULT_MAX_BYTES, parse_plan
from missions.route import DEFAULT_TAKEOFF_ALT_M, GroundHeight, mission_legs, route_points
from missions.world import World
from missions.wpl_file import parse_wpl

#: Uploaded files above this size are refused before parsing.
UPLOAD_MAX_BYTES = DEFAULT_MAX_BYTES
#: QGC's float frames are what .plan files hold; a download returns their _INT twins.
_FILE_FRAME = {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT:
               Frame.GLOBAL_RELATIVE_ALT}


def speed_limit_m_s(mission: Mission) -> float | None:
    """The axis speed limit M recorded in a bundled plan (``powerline`` section), if any."""
    limits = mission.extra.get("powerline", {}).get("axis_speed_limit_m_s")
    if isinstance(limits, list) and limits and all(
            isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in limits):
        return float(min(limits))
    return None


def mission_from_upload(name: str, content: bytes, *,
                        max_bytes: int = UPLOAD_MAX_BYTES) -> Mission:
    """A validated mission from an uploaded file, or MissionError saying what is wrong."""
    label = PurePath(name).name or "uploaded file"
    suffix = PurePath(label).suffix.lower()
    if suffix not in PLAN_SUFFIXES | WPL_SUFFIXES:
        raise MissionError(f"{label}: unknown mission file type {suffix or '(none)'!r} "
                           "(expected .plan, .waypoints or .txt)")
    if len(content) > max_bytes:
        raise MissionError(f"{label}: {len(content)} bytes is larger than the {max_bytes} "
                           "byte limit")
    if not content:
        raise MissionError(f"{label}: the file is empty")
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{label}: not UTF-8 text (byte {exc.start})") from None
    if suffix in PLAN_SUFFIXES:
        mission = parse_plan(text, source=label, max_bytes=max_bytes)
    else:
        mission = parse_wpl(text, source=label, max_bytes=max_bytes)
    check(mission, source=label)
    return mission


def check(mission: Mission, *, source: str = "mission") -> None:
    """validate_mission with the plan's own speed limit; MissionError names the source."""
    try:
        validate_mission(mission, max_speed_m_s=speed_limit_m_s(mission))
    except MissionError as exc:
        raise MissionError(f"{source}: {exc}", field=exc.field) from None


def home_alt_m(mission: Mission, *, vehicle_home_alt_m: float | None,
               origin: GeodeticOrigin) -> float:
    """AMSL altitude that relative altitudes of this mission refer to."""
    if mission.planned_home is not None:
        return float(mission.planned_home[2])
    if vehicle_home_alt_m is not None:
        return vehicle_home_alt_m
    return origin.alt_m


def item_enu(item: MissionItem, origin: GeodeticOrigin, home_alt: float) -> np.ndarray | None:
    """World ENU of an item with a position (None for DO_ items and positionless RTL)."""
    return item_position_enu(item, origin, home_alt)


def item_at_enu(item: MissionItem, enu: np.ndarray | tuple[float, float, float],
                origin: GeodeticOrigin, home_alt: float) -> MissionItem:
    """The same item moved to a world ENU position (its frame and altitude mode kept)."""
    if not item.has_position:
        raise MissionError(f"{Command(item.command).name} has no position to move")
    p = np.asarray(enu, dtype=float).reshape(3)
    if not np.all(np.isfinite(p)):
        raise MissionError(f"position must be finite, got {p.tolist()}")
    if item.frame == Frame.LOCAL_ENU:
        return replace(item, x=float(p[0]), y=float(p[1]), z=float(p[2]))
    if item.frame == Frame.LOCAL_NED:
        return replace(item, x=float(p[1]), y=float(p[0]), z=float(-p[2]))
    lat, lon, alt_amsl = origin.enu_to_geodetic(p)
    alt = alt_amsl - home_alt if item.frame in RELATIVE_ALT_FRAMES else alt_amsl
    return replace(item, x=lat, y=lon, z=float(alt))


def path_enu(mission: Mission, origin: GeodeticOrigin, home_alt: float,
             *, start_enu: np.ndarray | None = None) -> list[tuple[int, np.ndarray]]:
    """(item index, ENU) of every positional item, in order, as the items say (the
    handles drawn in 3D; the path flown between them is ``polyline``). RTL is at
    ``start_enu`` (home) when given."""
    out: list[tuple[int, np.ndarray]] = []
    for index, item in enumerate(mission.items):
        p = item_enu(item, origin, home_alt)
        if p is None and item.command == Command.NAV_RETURN_TO_LAUNCH and start_enu is not None:
            p = np.asarray(start_enu, dtype=float)
        if p is not None and np.all(np.isfinite(p)):
            out.append((index, p))
    return out


def polyline(mission: Mission, origin: GeodeticOrigin, home_alt: float,
             *, start_enu: np.ndarray | None = None,
             ground: float | GroundHeight = 0.0,
             takeoff_alt_m: float = DEFAULT_TAKEOFF_ALT_M) -> np.ndarray:
    """N x 3 points of the path the vehicle will fly: the legs of ``missions.route``
    (take-off above the start, "here" items where the vehicle then is, DO_CHANGE_SPEED
    read as the flyers read it, landing down to ``ground``), from ``start_enu`` (the
    planned home) or, without one, from the first positioned item on the home's level.
    The vehicle starts on the ground: without a take-off item it climbs straight up to
    ``takeoff_alt_m`` above the start (or to the first item, if higher) before it goes.
    A mission the route cannot fly (a positional item after the landing, a terrain
    frame) is drawn through its raw item positions instead, so the page still shows it
    while the flight check says what is wrong."""
    start = None if start_enu is None else np.asarray(start_enu, dtype=float).reshape(3)
    if start is None or not np.all(np.isfinite(start)):
        first = next((p for _, p in path_enu(mission, origin, home_alt)), None)
        start = None if first is None else np.array([first[0], first[1],
                                                     home_alt - origin.alt_m])
    if start is not None:
        try:
            return route_points(start, mission_legs(mission, origin, home_alt, start,
                                                    ground=ground, takeoff_alt_m=takeoff_alt_m))
        except (MissionError, ValueError):
            pass
    points = [p for _, p in path_enu(mission, origin, home_alt, start_enu=start_enu)]
    if start_enu is not None:
        points.insert(0, np.asarray(start_enu, dtype=float))
    return np.array(points, dtype=float).reshape(-1, 3)


def with_item(mission: Mission, index: int, item: MissionItem) -> Mission:
    """Mission with item ``index`` replaced (after validating that one item)."""
    items = list(mission.items)
    items[index] = item
    return mission.with_items(items)


def set_speed(mission: Mission, index: int, speed_m_s: float) -> Mission:
    """DO_CHANGE_SPEED item ``index`` with a new speed (param2), or MissionError."""
    item = mission.items[index]
    if item.command != Command.DO_CHANGE_SPEED:
        raise MissionError(f"item {index}: not a DO_CHANGE_SPEED item")
    edited = with_item(mission, index, replace(item, param2=float(speed_m_s)))
    check(edited, source="edited mission")
    return edited


def move_item(mission: Mission, index: int, enu: np.ndarray | tuple[float, float, float],
              origin: GeodeticOrigin, home_alt: float) -> Mission:
    """Mission with item ``index`` at a new ENU position, validated."""
    edited = with_item(mission, index, item_at_enu(mission.items[index], enu, origin, home_alt))
    check(edited, source="edited mission")
    return edited


def for_file(mission: Mission) -> Mission:
    """A mission as .plan files hold it: frames 5/6 from a download back to 0/3."""
    items = [replace(it, frame=int(_FILE_FRAME.get(it.frame, it.frame))) for it in mission.items]
    return mission.with_items(items)


def describe(index: int, item: MissionItem) -> str:
    """One line for the item list: "2 NAV_WAYPOINT"."""
    try:
        name = Command(item.command).name
    except ValueError:
        name = f"command {item.command}"
    return f"{index} {name}"


# --- corridor scans (QGC complex items) ----------------------------------------------------


@dataclass(frozen=True)
class CorridorDrawing:
    """A corridor scan as the 3D view draws it (world ENU, at the corridor's altitude)."""

    k: int  # index in mission.complex_items
    line_enu: np.ndarray  # (n, 3) the centre line's vertices
    outline_enu: np.ndarray  # (m + 1, 3) the covered band, closed
    width_m: float
    altitude_m: float  # above home


def corridor_indices(mission: Mission) -> list[int]:
    """Indices (in ``mission.complex_items``) of the corridor scans that can be edited as
    a whole: their waypoints are still those they generated."""
    return [k for k, c in enumerate(mission.complex_items)
            if c.kind == CORRIDOR_SCAN and c.intact(mission.items) and len(c.polyline) >= 2]


def corridor_drawings(mission: Mission, origin: GeodeticOrigin,
                      home_alt: float) -> list[CorridorDrawing]:
    out = []
    home_z = home_alt - origin.alt_m
    for k in corridor_indices(mission):
        c = mission.complex_items[k]
        altitude = c.distance_to_surface_m or 0.0
        z = home_z + altitude
        line = corridor_polyline_xy(c, origin)
        band = corridor_outline_xy(c, origin)
        band = np.vstack([band, band[:1]])
        out.append(CorridorDrawing(
            k, np.column_stack([line, np.full(len(line), z)]),
            np.column_stack([band, np.full(len(band), z)]), c.corridor_width_m or 0.0,
            altitude))
    return out


def edit_corridor(mission: Mission, k: int, origin: GeodeticOrigin, *,
                  polyline_enu: np.ndarray | None = None,
                  width_m: float | None = None) -> Mission:
    """The mission with corridor ``k``'s centre line (ENU vertices; only x, y count) or
    width changed and its waypoints generated again, as QGC does; validated."""
    if k not in corridor_indices(mission):
        raise MissionError(f"complex item {k} is not a corridor scan that can be edited as a "
                           "whole (its waypoints were edited one by one)")
    corridor = mission.complex_items[k]
    line = None
    if polyline_enu is not None:
        p = np.asarray(polyline_enu, dtype=float)
        if p.ndim != 2 or p.shape[1] < 2 or len(p) < 2 or not np.all(np.isfinite(p[:, :2])):
            raise MissionError("corridor line: need at least 2 finite vertices")
        line = [tuple(origin.enu_to_geodetic(np.array([x, y, 0.0]))[:2]) for x, y in p[:, :2]]
    if width_m is not None and not (math.isfinite(width_m) and 0.0 <= width_m <= 100.0):
        raise MissionError(f"corridor width: expected 0..100 m, got {width_m}")
    new = regenerate_corridor(corridor, origin=origin, polyline=line, width_m=width_m)
    edited = replace_complex(mission, k, new)
    check(edited, source="edited corridor")
    return edited


def plan_along_conductor(world: World, origin: GeodeticOrigin, *, conductor: int = 0,
                         clearance_m: float, trigger_distance_m: float,
                         start_distance_m: float = 0.0, end_distance_m: float | None = None,
                         width_m: float = 0.0, spacing_m: float = 1.0,
                         speed_m_s: float = 0.2) -> Mission:
    """"Plan an inspection along this line": take off from the world's spawn point, a
    corridor scan ``clearance_m`` above the conductor (between the two distances along
    it), then back to the spawn point and land there; validated. Back, not down where
    the scan ends: by default the scan ends over a pylon."""
    home = world.spawn.position_m
    corridor = corridor_scan_from_conductor(
        world, origin=origin, home_enu_m=home, conductor=conductor, clearance_m=clearance_m,
        width_m=width_m, spacing_m=spacing_m, trigger_distance_m=trigger_distance_m,
        start_distance_m=start_distance_m, end_distance_m=end_distance_m)
    mission = inspection_mission(corridor, origin=origin, home_enu_m=home, speed_m_s=speed_m_s,
                                 land_enu_m=home)
    check(mission, source="planned corridor")
    return mission
