"""QGroundControl corridor scans built here: along a polyline, or along a world's conductor.

A corridor scan (QGC's pattern for linear infrastructure) covers a band of ``width_m``
centred on a polyline with parallel transects ``spacing_m`` apart, flown as a lawnmower,
the camera triggering every ``trigger_distance_m`` along each transect. The transects
and the items follow QGC's CorridorScanComplexItem::_rebuildTransectsPhase1 and
TransectStyleComplexItem::_buildAndAppendMissionItems (no camera gate, no hover and
capture, altitude relative to home):

- transect count ceil(width / spacing) (1 for width 0; a spacing under 0.5 m gives one),
  each the polyline offset sideways (QGCMapPolyline::offsetPolyline: every edge moved
  along its left normal, interior vertices where neighbouring moved edges meet), the
  first at width/2 - spacing/2 to the left of the line, a single one on the line;
- ``entry_point`` 0..3: 1 reverses the transect order (other side first), 2 the
  direction (other end first), 3 both; then every other transect is reversed;
- ``turnaround_m`` > 0 extends each transect at both ends;
- items per transect: NAV_WAYPOINT at entry + DO_SET_CAM_TRIGG_DIST (start), a waypoint
  at each interior vertex, NAV_WAYPOINT at exit + DO_SET_CAM_TRIGG_DIST 0 (stop); with
  ``trigger_in_turnaround`` the camera starts at the very first point and stops at the
  very last instead (start items at each entry are kept, as QGC keeps them); without a
  trigger distance no camera items.

Geometry is done in the world ENU frame (``missions.frames.GeodeticOrigin``), so the
waypoints can differ from QGC's (which uses its own tangent-plane conversion) by a few
millimetres over tens of metres; the saved fields are those QGC writes, so QGC shows and
edits the corridor, and uploads these waypoints until the user changes it.

One deviation from QGC's items: waypoints carry ``acceptance_radius_m`` in param2 (QGC
writes 0, "vehicle default", which at lab scale would accept every waypoint at once).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from missions.complex_items import CORRIDOR_SCAN, TRANSECT_KEY, ComplexItem
from missions.frames import GeodeticOrigin
from missions.mission import Command, Frame, Mission, MissionError, MissionItem
from missions.world import Conductor, World

MANUAL_CAMERA = "Manual (no camera specs)"
#: QGC: "We can't let spacing get too small otherwise we will end up with too many
#: transects" (below 0.5 m a single transect is flown).
MIN_SPACING_M = 0.5
MAX_TRANSECTS = 100
_ENTRY, _INTERIOR, _EXIT, _TURNAROUND = "entry", "interior", "exit", "turnaround"

Xy = tuple[float, float]


def offset_polyline_xy(points_xy: np.ndarray, distance_m: float) -> np.ndarray:
    """The polyline (n, 2) moved ``distance_m`` to its left (negative: right), as QGC does."""
    p = np.asarray(points_xy, dtype=float)
    d = p[1:] - p[:-1]
    length = np.hypot(d[:, 0], d[:, 1])
    if np.any(length <= 0.0):
        raise MissionError("corridor polyline: two consecutive vertices coincide")
    left = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
    starts = p[:-1] + distance_m * left
    ends = p[1:] + distance_m * left
    out = [starts[0]]
    for i in range(len(d) - 1):
        out.append(_intersect(starts[i], d[i], starts[i + 1], d[i + 1], fallback=ends[i]))
    out.append(ends[-1])
    return np.array(out)


def _intersect(a: np.ndarray, da: np.ndarray, b: np.ndarray, db: np.ndarray, *,
               fallback: np.ndarray) -> np.ndarray:
    cross = da[0] * db[1] - da[1] * db[0]
    if abs(cross) < 1e-12 * float(np.dot(da, da) * np.dot(db, db)) ** 0.5:
        return fallback  # parallel edges (a straight vertex): the moved vertex itself
    t = ((b[0] - a[0]) * db[1] - (b[1] - a[1]) * db[0]) / cross
    return a + t * da


def corridor_transects_xy(polyline_xy: np.ndarray, *, width_m: float, spacing_m: float,
                          entry_point: int = 0, turnaround_m: float = 0.0,
                          ) -> list[list[tuple[np.ndarray, str]]]:
    """QGC's transects: each a list of (xy, kind) with kind entry/interior/exit/turnaround."""
    p = np.asarray(polyline_xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2 or not np.all(np.isfinite(p)):
        raise MissionError("corridor polyline: need at least 2 finite vertices")
    for name, value in (("width_m", width_m), ("spacing_m", spacing_m),
                        ("turnaround_m", turnaround_m)):
        if not (math.isfinite(value) and value >= 0.0):
            raise MissionError(f"corridor {name}: expected a finite number >= 0, got {value}")
    if entry_point not in (0, 1, 2, 3):
        raise MissionError(f"corridor entry_point: expected 0..3, got {entry_point}")
    spacing = spacing_m if spacing_m >= MIN_SPACING_M else 100000.0
    count = math.ceil(width_m / spacing) if width_m > 0.0 else 1
    if count > MAX_TRANSECTS:
        raise MissionError(f"corridor: {count} transects (width {width_m} m / spacing "
                           f"{spacing_m} m) is more than {MAX_TRANSECTS}")
    transects: list[list[tuple[np.ndarray, str]]] = []
    position = spacing / 2.0
    for _ in range(count):
        offset = 0.0 if count == 1 else width_m / 2.0 - position
        q = offset_polyline_xy(p, offset)
        transect = [(q[0], _ENTRY), *((v, _INTERIOR) for v in q[1:-1]), (q[-1], _EXIT)]
        if turnaround_m > 0.0:
            first = q[0] - turnaround_m * _unit(q[1] - q[0])
            last = q[-1] + turnaround_m * _unit(q[-1] - q[-2])
            transect = [(first, _TURNAROUND), *transect, (last, _TURNAROUND)]
        transects.append(transect)
        position += spacing
    if entry_point in (1, 3):
        transects.reverse()
    if entry_point in (2, 3):
        transects = [t[::-1] for t in transects]
    swap = {_ENTRY: _EXIT, _EXIT: _ENTRY}
    return [t if k % 2 == 0 else [(v, swap.get(kind, kind)) for v, kind in t[::-1]]
            for k, t in enumerate(transects)]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / float(np.hypot(v[0], v[1]))


def build_corridor_scan(polyline: Sequence[Xy], *, origin: GeodeticOrigin, altitude_m: float,
                        width_m: float, spacing_m: float, trigger_distance_m: float,
                        entry_point: int = 0, turnaround_m: float = 0.0,
                        trigger_in_turnaround: bool = False, acceptance_radius_m: float = 0.0,
                        start: int = 0, template: ComplexItem | None = None) -> ComplexItem:
    """A QGC CorridorScan along ``polyline`` ((lat_deg, lon_deg) vertices).

    ``altitude_m``: relative to home (QGC's DistanceToSurface, relative). ``spacing_m``:
    distance between transects (CameraCalc.AdjustedFootprintSide); ``trigger_distance_m``
    (AdjustedFootprintFrontal) 0 for no camera items. ``start``: index in the mission of
    the first generated item. ``template``: an existing corridor whose other fields
    (camera, unknown keys) are kept, e.g. when the GCS edits the polyline or the width.
    """
    if not (math.isfinite(altitude_m) and math.isfinite(trigger_distance_m)
            and trigger_distance_m >= 0.0 and math.isfinite(acceptance_radius_m)
            and acceptance_radius_m >= 0.0):
        raise MissionError("corridor: altitude, trigger distance and acceptance radius must "
                           "be finite (and the last two >= 0)")
    vertices = [(float(lat), float(lon)) for lat, lon in polyline]
    if len(vertices) < 2:
        raise MissionError("corridor polyline: need at least 2 vertices")
    for lat, lon in vertices:
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise MissionError(f"corridor polyline: ({lat}, {lon}) is not a latitude, longitude")
    xy = np.array([origin.geodetic_to_enu(lat, lon, origin.alt_m)[:2] for lat, lon in vertices])
    transects = corridor_transects_xy(xy, width_m=width_m, spacing_m=spacing_m,
                                      entry_point=entry_point, turnaround_m=turnaround_m)
    path = [(v, kind) for t in transects for v, kind in t]

    def waypoint(v: np.ndarray) -> MissionItem:
        lat, lon, _ = origin.enu_to_geodetic(np.array([v[0], v[1], 0.0]))
        return MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL_RELATIVE_ALT,
                           param1=0.0, param2=acceptance_radius_m, param3=0.0, x=lat, y=lon,
                           z=float(altitude_m))

    def trigger(distance: float) -> MissionItem:
        return MissionItem(command=206, frame=Frame.MISSION, param1=distance, param2=0.0,
                           param3=1.0, param4=0.0, x=0.0, y=0.0, z=0.0)

    camera = trigger_distance_m > 0.0
    at_ends = camera and trigger_in_turnaround
    has_turnarounds = turnaround_m > 0.0
    items: list[MissionItem] = []
    for k, (v, kind) in enumerate(path):
        first, last = k == 0, k == len(path) - 1
        items.append(waypoint(v))
        if not camera:
            continue
        if kind == _TURNAROUND and at_ends and (first or last):
            items.append(trigger(trigger_distance_m if first else 0.0))
        elif kind == _ENTRY:
            items.append(trigger(trigger_distance_m))
        elif kind == _EXIT and (not trigger_in_turnaround or (at_ends and not has_turnarounds
                                                             and last)):
            items.append(trigger(0.0))

    visual = [[float(it.x), float(it.y)] for it in items if it.command == Command.NAV_WAYPOINT]
    length_m = sum(float(np.hypot(*(xy[i + 1] - xy[i]))) for i in range(len(xy) - 1))
    if not camera:
        shots = 0
    elif trigger_in_turnaround:
        pts = [v for v, _ in path]
        flown = sum(float(np.hypot(*(pts[i + 1] - pts[i]))) for i in range(len(pts) - 1))
        shots = math.ceil(flown / trigger_distance_m)
    else:
        shots = math.ceil(length_m / trigger_distance_m) * len(transects)
    fields = _fields(template, vertices=vertices, width_m=width_m, entry_point=entry_point,
                     altitude_m=altitude_m, spacing_m=spacing_m,
                     trigger_distance_m=trigger_distance_m, turnaround_m=turnaround_m,
                     trigger_in_turnaround=trigger_in_turnaround, shots=shots, visual=visual)
    return ComplexItem(kind=CORRIDOR_SCAN, start=start, items=tuple(items), fields=fields)


def _fields(template: ComplexItem | None, *, vertices: list[Xy], width_m: float,
            entry_point: int, altitude_m: float, spacing_m: float, trigger_distance_m: float,
            turnaround_m: float, trigger_in_turnaround: bool, shots: int,
            visual: list[list[float]]) -> dict[str, Any]:
    """QGC's saved CorridorScan fields (CorridorScan 2, TransectStyle 1, CameraCalc 1)."""
    fields: dict[str, Any] = copy.deepcopy(template.fields) if template is not None else {}
    transect = fields.setdefault(TRANSECT_KEY, {})
    calc = transect.setdefault("CameraCalc", {})
    calc.setdefault("CameraName", MANUAL_CAMERA)
    calc.setdefault("version", 1)
    calc.update({"AdjustedFootprintFrontal": trigger_distance_m,
                 "AdjustedFootprintSide": spacing_m, "DistanceToSurface": altitude_m,
                 "DistanceToSurfaceRelative": True})
    for key, default in (("FollowTerrain", False), ("HoverAndCapture", False),
                         ("Refly90Degrees", False), ("version", 1)):
        transect.setdefault(key, default)
    transect.update({"CameraShots": shots, "CameraTriggerInTurnAround": trigger_in_turnaround,
                     "TurnAroundDistance": turnaround_m, "VisualTransectPoints": visual})
    fields.update({"CorridorWidth": width_m, "EntryPoint": entry_point,
                   "complexItemType": CORRIDOR_SCAN, "polyline": [list(v) for v in vertices],
                   "type": "ComplexItem", "version": 2})
    return fields


def regenerate_corridor(corridor: ComplexItem, *, origin: GeodeticOrigin,
                        polyline: Sequence[Xy] | None = None, width_m: float | None = None,
                        altitude_m: float | None = None, entry_point: int | None = None,
                        acceptance_radius_m: float | None = None) -> ComplexItem:
    """The corridor with a new polyline, width, altitude or entry point, its waypoints
    generated again from its own settings (what QGC does when the user edits it)."""
    if corridor.kind != CORRIDOR_SCAN:
        raise MissionError(f"not a corridor scan: {corridor.kind}")
    calc = corridor.camera_calc
    if calc.get("DistanceToSurfaceRelative") is False or calc.get("DistanceMode") not in (
            None, 1):
        raise MissionError("corridor: only altitudes relative to home are generated here")
    old_radius = next((it.param2 for it in corridor.items
                       if it.command == Command.NAV_WAYPOINT), 0.0)

    def number(key: str, source: dict[str, Any], default: float) -> float:
        value = source.get(key, default)
        return float(value) if isinstance(value, int | float) and not isinstance(
            value, bool) else default

    return build_corridor_scan(
        polyline if polyline is not None else corridor.polyline, origin=origin,
        altitude_m=altitude_m if altitude_m is not None else number(
            "DistanceToSurface", calc, 0.0),
        width_m=width_m if width_m is not None else (corridor.corridor_width_m or 0.0),
        spacing_m=number("AdjustedFootprintSide", calc, 0.0),
        trigger_distance_m=number("AdjustedFootprintFrontal", calc, 0.0),
        entry_point=entry_point if entry_point is not None else (corridor.entry_point or 0),
        turnaround_m=corridor.turnaround_m or 0.0,
        trigger_in_turnaround=bool(corridor.transect.get("CameraTriggerInTurnAround", False)),
        acceptance_radius_m=acceptance_radius_m if acceptance_radius_m is not None else (
            old_radius if math.isfinite(old_radius) else 0.0),
        start=corridor.start, template=corridor)


# --- for drawing ------------------------------------------------------------------------


def corridor_polyline_xy(corridor: ComplexItem, origin: GeodeticOrigin) -> np.ndarray:
    """(n, 2) world ENU x, y of the corridor's centre line."""
    if len(corridor.polyline) < 2:
        raise MissionError(f"{corridor.kind}: no polyline of 2 or more vertices")
    return np.array([origin.geodetic_to_enu(lat, lon, origin.alt_m)[:2]
                     for lat, lon in corridor.polyline])


def corridor_outline_xy(corridor: ComplexItem, origin: GeodeticOrigin) -> np.ndarray:
    """(m, 2) world ENU x, y of the covered band, as QGC draws it
    (CorridorScanComplexItem::_rebuildCorridorPolygon): the line moved half the width to
    the left, then to the right walked backwards; not closed (repeat row 0 to close)."""
    line = corridor_polyline_xy(corridor, origin)
    half = 0.5 * (corridor.corridor_width_m or 0.0)
    return np.vstack([offset_polyline_xy(line, half), offset_polyline_xy(line, -half)[::-1]])


# --- from a world ------------------------------------------------------------------------


def conductor_polyline_enu(conductor: Conductor, *, start_distance_m: float = 0.0,
                           end_distance_m: float | None = None) -> np.ndarray:
    """(2, 2) ENU ends of the conductor's horizontal projection between two distances
    (m, horizontal, from its start)."""
    length = conductor.horizontal_length_m
    end = length if end_distance_m is None else end_distance_m
    if not (0.0 <= start_distance_m < end <= length):
        raise MissionError(f"conductor segment [{start_distance_m}, {end}] m is not inside "
                           f"[0, {length:.3f}] m")
    a = np.array(conductor.start_m[:2], dtype=float)
    b = np.array(conductor.end_m[:2], dtype=float)
    u = (b - a) / length
    return np.array([a + start_distance_m * u, a + end * u])


def corridor_scan_from_conductor(world: World, *, origin: GeodeticOrigin, home_enu_m: Sequence[
        float], conductor: int = 0, clearance_m: float, width_m: float = 0.0,
        spacing_m: float = 0.0, trigger_distance_m: float = 0.0,
        start_distance_m: float = 0.0, end_distance_m: float | None = None,
        entry_point: int = 0, acceptance_radius_m: float = 0.1,
        start: int = 0) -> ComplexItem:
    """A corridor scan along one of the world's conductors, ``clearance_m`` above it.

    The polyline is the conductor's horizontal projection between ``start_distance_m``
    and ``end_distance_m`` (default: pylon to pylon); the altitude, relative to home
    (``home_enu_m``, the vehicle's position at arming), puts the transects
    ``clearance_m`` above the conductor's highest point in that segment (its ends: sag
    only lowers the middle). Width 0 flies one transect straight over the line.
    """
    if not 0 <= conductor < len(world.conductors):
        raise MissionError(f"conductor {conductor}: the world has {len(world.conductors)}")
    if not (math.isfinite(clearance_m) and clearance_m > 0.0):
        raise MissionError(f"clearance_m must be > 0, got {clearance_m}")
    line = world.conductors[conductor]
    ends = conductor_polyline_enu(line, start_distance_m=start_distance_m,
                                  end_distance_m=end_distance_m)
    top_m = _highest_z(line, start_distance_m, end_distance_m)
    altitude_m = top_m + clearance_m - float(home_enu_m[2])
    polyline = [origin.enu_to_geodetic(np.array([x, y, 0.0]))[:2] for x, y in ends]
    return build_corridor_scan(polyline, origin=origin, altitude_m=altitude_m, width_m=width_m,
                               spacing_m=spacing_m, trigger_distance_m=trigger_distance_m,
                               entry_point=entry_point, acceptance_radius_m=acceptance_radius_m,
                               start=start)


def _highest_z(line: Conductor, start_m: float, end_m: float | None) -> float:
    length = line.horizontal_length_m
    end = length if end_m is None else end_m
    s = np.linspace(start_m / length, end / length, 65)
    z = line.start_m[2] + s * (line.end_m[2] - line.start_m[2]) - 4.0 * line.sag_m * s * (1 - s)
    return float(np.max(z))


def inspection_mission(corridor: ComplexItem, *, origin: GeodeticOrigin,
                       home_enu_m: Sequence[float], speed_m_s: float,
                       land_enu_m: Sequence[float] | None = None,
                       takeoff_alt_m: float | None = None,
                       approach_alt_m: float | None = None) -> Mission:
    """Take off above home (to ``takeoff_alt_m`` above it, default the corridor's
    altitude), set the speed, fly the corridor, land (at ``land_enu_m``, default below the
    corridor's last waypoint; with ``approach_alt_m``, first to a waypoint that high above
    home over the landing point). A pad beside the line takes off low and comes back low
    beside it: the bundled scenarios' pattern (the climb to the corridor and the return
    are flown slanting, clear of the conductor)."""
    if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
        raise MissionError(f"speed_m_s must be > 0, got {speed_m_s}")
    home = np.asarray(home_enu_m, dtype=float)
    altitude = corridor.distance_to_surface_m
    if altitude is None or not corridor.items:
        raise MissionError("corridor has no altitude or no waypoints")
    for name, value in (("takeoff_alt_m", takeoff_alt_m), ("approach_alt_m", approach_alt_m)):
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise MissionError(f"{name} must be > 0, got {value}")
    lat0, lon0, home_alt = origin.enu_to_geodetic(home)
    takeoff = MissionItem(command=Command.NAV_TAKEOFF, frame=Frame.GLOBAL_RELATIVE_ALT,
                          x=lat0, y=lon0,
                          z=altitude if takeoff_alt_m is None else takeoff_alt_m)
    speed = MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0,
                        param2=speed_m_s, param3=-1.0, param4=0.0)
    last = [it for it in corridor.items if it.command == Command.NAV_WAYPOINT][-1]
    if land_enu_m is None:
        land_lat, land_lon, land_z = last.x, last.y, -float(home[2])
    else:
        land = np.asarray(land_enu_m, float)
        land_lat, land_lon, _ = origin.enu_to_geodetic(land)
        land_z = float(land[2] - home[2])  # above home, exact (not through the geodetic alt)
    land = MissionItem(command=Command.NAV_LAND, frame=Frame.GLOBAL_RELATIVE_ALT, x=land_lat,
                       y=land_lon, z=land_z)
    approach = () if approach_alt_m is None else (MissionItem(
        command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL_RELATIVE_ALT, x=land_lat, y=land_lon,
        z=approach_alt_m, param2=last.param2),)
    head = (takeoff, speed)
    placed = ComplexItem(kind=corridor.kind, start=len(head), items=corridor.items,
                         fields=corridor.fields)
    return Mission(items=(*head, *corridor.items, *approach, land),
                   planned_home=(lat0, lon0, home_alt),
                   cruise_speed_m_s=speed_m_s, hover_speed_m_s=speed_m_s,
                   complex_items=(placed,))


def beside_the_line_mission(corridor: ComplexItem, *, world: World, origin: GeodeticOrigin,
                            speed_m_s: float, low_alt_m: float = 0.2) -> Mission:
    """The bundled scenarios' pattern around a corridor, from the world's pad beside the
    line (its spawn): take off ``low_alt_m`` above it, climb slanting to the corridor, fly
    it, come down slanting to ``low_alt_m`` beside its end (offset from its last waypoint
    as the pad is from its first), land there on the ground."""
    waypoints = [it for it in corridor.items if it.command == Command.NAV_WAYPOINT]
    if not waypoints:
        raise MissionError("corridor has no waypoints")
    first, last = (origin.geodetic_to_enu(w.x, w.y, 0.0) for w in (waypoints[0], waypoints[-1]))
    home = np.asarray(world.spawn.position_m, dtype=float)
    x, y = float(last[0] + home[0] - first[0]), float(last[1] + home[1] - first[1])
    return inspection_mission(corridor, origin=origin, home_enu_m=home, speed_m_s=speed_m_s,
                              land_enu_m=(x, y, world.ground_height_m(x, y)),
                              takeoff_alt_m=low_alt_m, approach_alt_m=low_alt_m)
