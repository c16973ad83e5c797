"""What a mission's items mean when flown, decided once for the companion, the SITL and
the GCS's drawing.

- Speeds: DO_CHANGE_SPEED's param1 is MAVLink's SPEED_TYPE, read as PX4 names it
  (vehicle_command SPEED_TYPE_*): 0 airspeed and 1 ground speed set the horizontal
  speed (a multicopter here has no airspeed of its own), 2 the climb speed, 3 the
  descent speed. param2 is the speed (m/s); -1 or NaN: no change; -2: back to the
  flyer's default. ``MissionSpeeds.after(item)`` applies one item.
- "Here": a global item whose latitude / longitude are NaN or (0, 0) (as QGroundControl
  and MAVSDK write "current position") keeps the current horizontal position, a NaN
  altitude the current altitude; a local item's non-finite axis keeps that axis.
  ``target_enu`` applies it.
- Legs: ``mission_legs`` turns a mission into the straight legs a vehicle flies, for
  the companion's trajectory, the SITL's AUTO.MISSION and the GCS's drawing alike:
  NAV_TAKEOFF climbs vertically at the take-off speed; a waypoint (or loiter-time) leg
  flies straight at the mission's horizontal, climb and descent speeds, each axis held
  to its own (PX4's auto trajectory: a slanted leg runs as fast as the slower axis
  allows), then holds param1 seconds; NAV_LAND flies level to above its point, then
  descends vertically at the landing speed to the ground; NAV_RETURN_TO_LAUNCH flies
  level back above the start and lands there (as the GCS draws it; the SITL climbs to
  its RTL_RETURN_ALT first, the companion leaves RTL to the autopilot). ``item_legs``
  is one item's legs (the SITL's AUTO.MISSION asks it item by item, from where the
  previous item ended), ``mission_legs`` a whole mission's. Take-off and landing speeds
  are the vehicle's (PX4 MPC_TKO_SPEED, MPC_LAND_SPEED): no DO_CHANGE_SPEED changes them.
- From the ground without a take-off item (PX4's rule, decided here for all three): a
  vehicle standing on the ground (``in_air`` False, ``on_ground`` for one item) whose
  first item with a path is a NAV_WAYPOINT or NAV_LOITER_TIME first climbs vertically, at
  the take-off speed, to max(the item's altitude, where it stands + ``takeoff_alt_m``),
  then flies to the item from the top of the climb ("here" resolved there). PX4 inserts
  that take-off (navigator mission.cpp ``do_need_vertical_takeoff`` /
  ``calculate_takeoff_altitude``: landed, an item of the take-off, waypoint or loiter
  kinds, MIS_TAKEOFF_ALT above the current altitude); the climb is a leg of the item
  (its ``item``), which is reached only at its own position. No climb in the air (PX4
  inserts none there either) and none before NAV_LAND or NAV_RETURN_TO_LAUNCH (not in
  PX4's list: a landing from the ground climbs nowhere). ArduCopter instead refuses AUTO
  on the ground without a take-off item ("Auto: Missing Takeoff Cmd"); the companion,
  which flies ArduPilot in GUIDED with its own trajectory, still reads the mission
  as PX4 does, so that a mission means one path on either autopilot. ``takeoff_alt_m``:
  the SITL's MIS_TAKEOFF_ALT, the companion's ``--takeoff-alt``, the GCS's
  ``DEFAULT_TAKEOFF_ALT_M`` (all default to it). A NAV_TAKEOFF item climbs to its own
  altitude only (PX4 raises even that to MIS_TAKEOFF_ALT; the paper's take-off to 0.2 m
  above the pad is kept as written).
- Not here, each flyer's own: the SITL's land detector and the companion's aim below
  the ground when it lands.
- Default speeds: ``DEFAULT_SPEEDS`` (the paper's lab scale, 0.2 m/s) is the one source
  of the SITL's MPC_* defaults and the companion's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from missions.frames import GeodeticOrigin
from missions.mission import (
    GLOBAL_FRAMES,
    Command,
    Mission,
    MissionError,
    MissionItem,
    item_position_enu,
)
from missions.mission_io import SKIPPED_COMMANDS


class SpeedAxis(Enum):
    HORIZONTAL = "horizontal"
    CLIMB = "climb"
    DESCENT = "descent"


#: DO_CHANGE_SPEED param1 (SPEED_TYPE) -> the speed it sets.
SPEED_TYPE_AXIS = {0: SpeedAxis.HORIZONTAL, 1: SpeedAxis.HORIZONTAL, 2: SpeedAxis.CLIMB,
                   3: SpeedAxis.DESCENT}
NO_CHANGE = -1.0
BACK_TO_DEFAULT = -2.0


def speed_axis(speed_type: float) -> SpeedAxis:
    """The axis a SPEED_TYPE sets; MissionError for another value."""
    if not math.isfinite(speed_type) or speed_type not in SPEED_TYPE_AXIS:
        raise MissionError(f"DO_CHANGE_SPEED param1 (speed type) = {speed_type}: expected "
                           f"one of {sorted(SPEED_TYPE_AXIS)}", field="param1")
    return SPEED_TYPE_AXIS[int(speed_type)]


@dataclass(frozen=True)
class MissionSpeeds:
    """The speeds a mission asks for so far (m/s); None: the flyer's own default."""

    horizontal_m_s: float | None = None
    climb_m_s: float | None = None
    descent_m_s: float | None = None

    def after(self, item: MissionItem) -> MissionSpeeds:
        """The speeds after ``item`` (itself, unless it is a DO_CHANGE_SPEED).
        MissionError naming the field for a speed type or a speed that means nothing."""
        if item.command != Command.DO_CHANGE_SPEED:
            return self
        axis = speed_axis(item.param1)
        speed = item.param2
        if math.isnan(speed) or speed == NO_CHANGE:
            return self
        if speed == BACK_TO_DEFAULT:
            value: float | None = None
        elif math.isfinite(speed) and speed > 0.0:
            value = float(speed)
        else:
            raise MissionError(f"DO_CHANGE_SPEED param2 (speed) = {speed}", field="param2")
        return replace(self, **{f"{axis.value}_m_s": value})


def keeps_here(item: MissionItem) -> tuple[bool, bool]:
    """(keeps the horizontal position, keeps the altitude) for a global item."""
    horizontal = not (math.isfinite(item.x) and math.isfinite(item.y)) or \
        (item.x == 0.0 and item.y == 0.0)
    return horizontal, not math.isfinite(item.z)


def target_enu(item: MissionItem, origin: GeodeticOrigin, home_alt_m: float,
               current_enu_m: np.ndarray) -> np.ndarray | None:
    """World ENU target of a positional item from ``current_enu_m``, the "here" rules
    applied; None for an item without a position (or in a terrain frame)."""
    current = np.asarray(current_enu_m, dtype=float)
    if item.frame not in GLOBAL_FRAMES:
        pos = item_position_enu(item, origin, home_alt_m)
        if pos is None:
            return None
        return np.where(np.isfinite(pos), pos, current)
    keep_horizontal, keep_alt = keeps_here(item)
    lat, lon, _ = origin.enu_to_geodetic(current)
    resolved = replace(item, x=lat if keep_horizontal else item.x,
                       y=lon if keep_horizontal else item.y, z=0.0 if keep_alt else item.z)
    pos = item_position_enu(resolved, origin, home_alt_m)
    if pos is None:
        return None
    if keep_horizontal:
        pos[:2] = current[:2]
    if keep_alt:
        pos[2] = current[2]
    return pos


# --- the flyer's own speeds ----------------------------------------------------------------


@dataclass(frozen=True)
class FlightSpeeds:
    """A vehicle's own speeds (m/s): what flies where the mission asks for none. Their
    PX4 names: MPC_XY_CRUISE, MPC_Z_V_AUTO_UP, MPC_Z_V_AUTO_DN, MPC_TKO_SPEED,
    MPC_LAND_SPEED."""

    horizontal_m_s: float = 0.2
    climb_m_s: float = 0.2
    descent_m_s: float = 0.2
    takeoff_m_s: float = 0.2
    land_m_s: float = 0.2

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")


_MIN_LENGTH_M = 1e-6

#: The paper's lab scale: 0.2 m/s everywhere (Section 4.3). The SITL's parameter
#: defaults and the companion's come from here.
DEFAULT_SPEEDS = FlightSpeeds()

#: How far (m) above where it stands a vehicle on the ground climbs before a first item
#: that is not a take-off (module docstring): the SITL's MIS_TAKEOFF_ALT default (the
#: README's lab-scale take-off to 1.5 m), the companion's and the GCS's; and the range
#: both flyers accept for it (MIS_TAKEOFF_ALT's bounds).
DEFAULT_TAKEOFF_ALT_M = 1.5
TAKEOFF_ALT_RANGE_M = (0.2, 100.0)


def check_takeoff_alt(takeoff_alt_m: float) -> float:
    """``takeoff_alt_m`` if within ``TAKEOFF_ALT_RANGE_M``, else ValueError naming it."""
    lo, hi = TAKEOFF_ALT_RANGE_M
    if not (math.isfinite(takeoff_alt_m) and lo <= takeoff_alt_m <= hi):
        raise ValueError(f"takeoff_alt_m must be in [{lo:g}, {hi:g}] m, got {takeoff_alt_m}")
    return float(takeoff_alt_m)


def segment_speed_m_s(start_enu_m: np.ndarray, end_enu_m: np.ndarray, *,
                      horizontal_m_s: float, up_m_s: float, down_m_s: float) -> float:
    """Speed along a straight segment that keeps its horizontal speed within
    ``horizontal_m_s`` and its vertical speed within ``up_m_s`` (climbing) or
    ``down_m_s`` (descending), as PX4's auto trajectory limits each axis."""
    delta = np.asarray(end_enu_m, float) - np.asarray(start_enu_m, float)
    length = float(np.linalg.norm(delta))
    if length < _MIN_LENGTH_M:  # no direction (geodetic round-off): nothing to limit
        return horizontal_m_s
    horizontal_frac = math.hypot(delta[0], delta[1]) / length
    vertical_frac = abs(float(delta[2])) / length
    vertical_limit = up_m_s if delta[2] > 0 else down_m_s
    speed = math.inf
    if horizontal_frac > 1e-9:
        speed = min(speed, horizontal_m_s / horizontal_frac)
    if vertical_frac > 1e-9:
        speed = min(speed, vertical_limit / vertical_frac)
    return speed


# --- Mission -> legs ------------------------------------------------------------------------


class LegKind(Enum):
    TAKEOFF = "takeoff"  # vertical climb at the take-off speed (also before a first item)
    WAYPOINT = "waypoint"  # straight at the mission's speeds, then a hold
    APPROACH = "approach"  # level, to above the landing (or return) point
    LAND = "land"  # vertical descent at the landing speed to the ground


@dataclass(frozen=True)
class RouteLeg:
    """Fly straight from ``start_enu_m`` to ``target_enu_m`` (world ENU, m) at
    ``speed_m_s`` along the leg, then hold ``hold_s``. ``item`` is the mission item (its
    index) the leg flies."""

    kind: LegKind
    item: int
    start_enu_m: tuple[float, float, float]
    target_enu_m: tuple[float, float, float]
    speed_m_s: float
    hold_s: float = 0.0

    @property
    def label(self) -> str:
        return f"item {self.item}"

    @property
    def horizontal_speed_m_s(self) -> float:
        """The horizontal part of ``speed_m_s`` (0 on a vertical leg)."""
        d = np.subtract(self.target_enu_m, self.start_enu_m)
        length = float(np.linalg.norm(d))
        return 0.0 if length < 1e-9 else self.speed_m_s * math.hypot(d[0], d[1]) / length

    @property
    def vertical_speed_m_s(self) -> float:
        """The vertical part of ``speed_m_s`` (> 0 up, < 0 down)."""
        d = np.subtract(self.target_enu_m, self.start_enu_m)
        length = float(np.linalg.norm(d))
        return 0.0 if length < 1e-9 else self.speed_m_s * float(d[2]) / length


GroundHeight = Callable[[float, float], float]
_LAND_SNAP_M = 0.01  # a land point this close horizontally lands in place


def _position(item: MissionItem, index: int, current: np.ndarray, origin: GeodeticOrigin,
              home_alt_m: float) -> np.ndarray:
    """ENU position of a positional item with "here" applied (a local item must be
    complete: it names no current position); MissionError naming the item."""
    if item.frame not in GLOBAL_FRAMES and \
            not all(math.isfinite(v) for v in (item.x, item.y, item.z)):
        raise MissionError(f"item {index}: local-frame x, y, z must be finite")
    pos = target_enu(item, origin, home_alt_m, current)
    if pos is None:
        raise MissionError(f"item {index}: command {item.command} in frame {item.frame} "
                           "has no position")
    return pos


def item_legs(item: MissionItem, index: int, current_enu_m: np.ndarray, *,
              origin: GeodeticOrigin, home_alt_m: float, home_enu_m: np.ndarray,
              on_ground: bool, takeoff_alt_m: float,
              asked: MissionSpeeds = MissionSpeeds(), speeds: FlightSpeeds = DEFAULT_SPEEDS,
              ground: float | GroundHeight = 0.0) -> list[RouteLeg]:
    """The legs one item flies from ``current_enu_m`` with the speeds ``asked`` so far
    (module docstring); [] for an item without a path (DO_CHANGE_SPEED, which the caller
    applies; camera, gimbal, ROI, DO_JUMP...; a take-off already at its altitude). RTL
    lands at ``home_enu_m``. ``on_ground``: the vehicle stands on the ground at
    ``current_enu_m``, so a waypoint or loiter item climbs vertically first to at least
    ``takeoff_alt_m`` (m) above it. MissionError naming the item for an unknown command
    or a position that cannot be resolved; ValueError for a ``takeoff_alt_m`` outside
    ``TAKEOFF_ALT_RANGE_M``. The SITL's AUTO.MISSION asks this item by item,
    ``mission_legs`` for a whole mission."""
    current = np.asarray(current_enu_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(current)):
        raise ValueError(f"current_enu_m must be finite, got {current.tolist()}")
    check_takeoff_alt(takeoff_alt_m)
    horizontal = asked.horizontal_m_s or speeds.horizontal_m_s
    command = item.command

    def leg(kind: LegKind, start: np.ndarray, target: np.ndarray, speed_m_s: float,
            hold_s: float = 0.0) -> RouteLeg:
        return RouteLeg(kind, index, tuple(map(float, start)), tuple(map(float, target)),
                        float(speed_m_s), float(hold_s))

    def land(target_xy: np.ndarray) -> list[RouteLeg]:
        out = []
        here = current
        if math.hypot(*(target_xy[:2] - current[:2])) > _LAND_SNAP_M:
            here = np.array([target_xy[0], target_xy[1], current[2]])
            out.append(leg(LegKind.APPROACH, current, here, horizontal))
        ground_z = ground(float(here[0]), float(here[1])) if callable(ground) else float(ground)
        if not math.isfinite(ground_z):
            raise ValueError(f"ground height must be finite, got {ground_z}")
        out.append(leg(LegKind.LAND, here, np.array([here[0], here[1], ground_z]),
                       speeds.land_m_s))
        return out

    if command == Command.DO_CHANGE_SPEED or command in SKIPPED_COMMANDS:
        return []
    if command == Command.NAV_TAKEOFF:
        if not math.isfinite(item.z):
            raise MissionError(f"item {index}: NAV_TAKEOFF altitude (z) is not set")
        probe = replace(item, x=math.nan, y=math.nan) if item.is_global else item
        altitude = float(_position(probe, index, current, origin, home_alt_m)[2])
        if altitude <= current[2]:
            return []
        return [leg(LegKind.TAKEOFF, current, np.array([current[0], current[1], altitude]),
                    speeds.takeoff_m_s)]
    if command in (Command.NAV_WAYPOINT, Command.NAV_LOITER_TIME):
        target = _position(item, index, current, origin, home_alt_m)
        out = []
        start = current
        if on_ground:  # PX4's inserted take-off: straight up, never across the ground
            top = max(float(target[2]), float(current[2]) + takeoff_alt_m)
            start = np.array([current[0], current[1], top])
            out.append(leg(LegKind.TAKEOFF, current, start, speeds.takeoff_m_s))
            target = _position(item, index, start, origin, home_alt_m)  # "here": up there
        hold = item.param1 if math.isfinite(item.param1) and item.param1 > 0.0 else 0.0
        speed = segment_speed_m_s(start, target, horizontal_m_s=horizontal,
                                  up_m_s=asked.climb_m_s or speeds.climb_m_s,
                                  down_m_s=asked.descent_m_s or speeds.descent_m_s)
        return [*out, leg(LegKind.WAYPOINT, start, target, speed, hold)]
    if command == Command.NAV_LAND:
        probe = replace(item, z=math.nan) if item.is_global else item
        return land(_position(probe, index, current, origin, home_alt_m))
    if command == Command.NAV_RETURN_TO_LAUNCH:
        return land(np.asarray(home_enu_m, dtype=float).reshape(3))
    raise MissionError(f"item {index}: command {command} is not supported")


def mission_legs(mission: Mission, origin: GeodeticOrigin, home_alt_m: float,
                 start_enu_m: np.ndarray, *, takeoff_alt_m: float, in_air: bool = False,
                 ground: float | GroundHeight = 0.0,
                 speeds: FlightSpeeds = DEFAULT_SPEEDS) -> list[RouteLeg]:
    """The legs a vehicle flies for ``mission`` from ``start_enu_m`` (module docstring),
    item after item (``item_legs``); RTL returns to ``start_enu_m``.

    ``takeoff_alt_m``: how far (m) above ``start_enu_m`` a vehicle on the ground climbs
    before a first item that is not a take-off; ``in_air``: it starts in the air (no
    such climb). It stands on the ground until a leg has climbed above the start.
    ``ground``: the ENU z a landing descends to, or a function of (x, y) giving it;
    ``speeds``: the vehicle's own. A zero-length leg is kept (with its hold).
    MissionError naming the item for an unknown command, a positional item after the
    landing or a DO_CHANGE_SPEED that means nothing; ValueError for a non-finite start
    or a ``takeoff_alt_m`` outside ``TAKEOFF_ALT_RANGE_M``.
    """
    current = np.asarray(start_enu_m, dtype=float).reshape(3).copy()
    if not np.all(np.isfinite(current)):
        raise ValueError(f"start_enu_m must be finite, got {current.tolist()}")
    check_takeoff_alt(takeoff_alt_m)
    start = current.copy()
    asked = MissionSpeeds()
    legs: list[RouteLeg] = []
    landed = False
    on_ground = not in_air
    for index, item in enumerate(mission.items):
        if landed and item.has_position:
            raise MissionError(f"item {index}: positional item after NAV_LAND")
        if item.command == Command.DO_CHANGE_SPEED:
            try:
                asked = asked.after(item)
            except MissionError as exc:
                raise MissionError(f"item {index}: {exc}", field=exc.field) from None
            continue
        flown = item_legs(item, index, current, origin=origin, home_alt_m=home_alt_m,
                          home_enu_m=start, on_ground=on_ground, takeoff_alt_m=takeoff_alt_m,
                          asked=asked, speeds=speeds, ground=ground)
        if flown:
            legs += flown
            current = np.array(flown[-1].target_enu_m)
            on_ground = on_ground and \
                max(leg.target_enu_m[2] for leg in flown) <= start[2] + _MIN_LENGTH_M
        landed = landed or item.command in (Command.NAV_LAND, Command.NAV_RETURN_TO_LAUNCH)
    return legs


def route_points(start_enu_m: np.ndarray, legs: list[RouteLeg]) -> np.ndarray:
    """N x 3: the start, then every leg's end (a zero-length leg adds no point)."""
    points = [np.asarray(start_enu_m, dtype=float).reshape(3)]
    for leg in legs:
        end = np.array(leg.target_enu_m)
        if np.linalg.norm(end - points[-1]) > 1e-9:
            points.append(end)
    return np.array(points, dtype=float).reshape(-1, 3)
