"""Mission model shared by the SITL, the companion and the GCS.

A mission is an ordered list of MAVLink mission items, the same vocabulary that
QGroundControl's ``.plan`` files, ``QGC WPL 110`` files and the MAVLink mission
protocol use. Items keep natural units (degrees, metres); ``WireItem`` is the exact
content of a MISSION_ITEM_INT message, and the two convert into one another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from missions.frames import GeodeticOrigin


class Frame(IntEnum):
    """The MAV_FRAME values a mission item may use here."""

    GLOBAL = 0  # WGS84, altitude AMSL
    LOCAL_NED = 1
    MISSION = 2  # no position (DO_ commands)
    GLOBAL_RELATIVE_ALT = 3  # WGS84, altitude above home
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


class Command(IntEnum):
    """The MAV_CMD values that a mission flown here understands."""

    NAV_WAYPOINT = 16
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178


#: Frames whose x, y are latitude and longitude (degrees, scaled by 1e7 on the wire).
GLOBAL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT,
                           Frame.GLOBAL_RELATIVE_ALT_INT})
#: Frames whose altitude is relative to home.
RELATIVE_ALT_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
#: Navigation commands that carry a position.
NAV_COMMANDS = frozenset({Command.NAV_WAYPOINT, Command.NAV_LOITER_TIME, Command.NAV_LAND,
                          Command.NAV_TAKEOFF})


class MissionError(ValueError):
    """An invalid mission; the message names the item and field.

    ``field`` is the item field at fault ("command", "frame", "param1".."param4", "x",
    "y", "z"), when there is one, so that the mission protocol can answer with the
    matching MAV_MISSION_RESULT.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class WireItem(NamedTuple):
    """The fields of MISSION_ITEM_INT exactly as they travel (x, y scaled integers)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


#: MISSION_ITEM_INT carries x, y as integers; QGC's float frames map to their _INT twins.
_INT_FRAME = {Frame.GLOBAL: Frame.GLOBAL_INT,
              Frame.GLOBAL_RELATIVE_ALT: Frame.GLOBAL_RELATIVE_ALT_INT}


def _same(a: object, b: object) -> bool:
    """Equality where NaN equals NaN ("unset" parameters compare equal)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item in natural units.

    For global frames ``x`` is latitude (deg), ``y`` longitude (deg) and ``z`` altitude
    (m, AMSL or relative to home by frame). For local frames x, y, z are metres.
    ``param1..4`` keep MAVLink's meaning for the command (NaN means "unset").
    """

    command: int
    frame: int = Frame.GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = float("nan")
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def __hash__(self) -> int:
        return hash(tuple(None if isinstance(v, float) and math.isnan(v) else v
                          for v in (getattr(self, f.name) for f in fields(self))))

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    @property
    def has_position(self) -> bool:
        return self.command in NAV_COMMANDS

    def to_wire(self, seq: int, *, current: bool = False, mission_type: int = 0) -> WireItem:
        """MISSION_ITEM_INT fields for this item at position ``seq``."""
        scale = 1e7 if self.is_global else 1e4
        return WireItem(
            seq=seq, frame=int(_INT_FRAME.get(self.frame, self.frame)), command=int(self.command),
            current=int(current),
            autocontinue=int(self.autocontinue), param1=self.param1, param2=self.param2,
            param3=self.param3, param4=self.param4, x=_scaled_int(self.x, scale),
            y=_scaled_int(self.y, scale), z=self.z, mission_type=mission_type,
        )

    @classmethod
    def from_wire(cls, w: WireItem) -> MissionItem:
        """Natural-units item from MISSION_ITEM_INT fields."""
        scale = 1e7 if w.frame in GLOBAL_FRAMES else 1e4
        return cls(
            command=w.command, frame=w.frame, param1=w.param1, param2=w.param2,
            param3=w.param3, param4=w.param4, x=w.x / scale, y=w.y / scale, z=w.z,
            autocontinue=bool(w.autocontinue),
        )


def _scaled_int(value: float, scale: float) -> int:
    if not math.isfinite(value):
        return 0  # MAVLink has no NaN integer; positionless items send 0
    return round(value * scale)


@dataclass(frozen=True)
class Mission:
    """An ordered list of items plus the planned home position (may be unknown)."""

    items: tuple[MissionItem, ...] = ()
    planned_home: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m AMSL
    cruise_speed_m_s: float | None = None
    hover_speed_m_s: float | None = None
    notes: str = ""
    extra: dict = field(default_factory=dict, compare=False)  # unknown file content, kept

    def __len__(self) -> int:
        return len(self.items)

    def with_items(self, items: list[MissionItem] | tuple[MissionItem, ...]) -> Mission:
        return replace(self, items=tuple(items))

    def to_wire(self, mission_type: int = 0) -> list[WireItem]:
        return [it.to_wire(i, current=(i == 0), mission_type=mission_type)
                for i, it in enumerate(self.items)]

    @classmethod
    def from_wire(cls, items: list[WireItem], **kwargs) -> Mission:
        return cls(items=tuple(MissionItem.from_wire(w) for w in items), **kwargs)


def item_position_enu(
    item: MissionItem, origin: GeodeticOrigin, home_alt_m: float
) -> np.ndarray | None:
    """World ENU position (m) of a positional item, or None for items without one.

    ``home_alt_m`` (AMSL) resolves relative altitudes. Latitude/longitude of 0/0 with
    a NaN-like meaning ("current position") are not resolved here.
    """
    if not item.has_position:
        return None
    if item.is_global:
        alt_amsl = item.z + home_alt_m if item.frame in RELATIVE_ALT_FRAMES else item.z
        return origin.geodetic_to_enu(item.x, item.y, alt_amsl)
    if item.frame == Frame.LOCAL_NED:
        return np.array([item.y, item.x, -item.z])
    if item.frame == Frame.LOCAL_ENU:
        return np.array([item.x, item.y, item.z])
    return None
