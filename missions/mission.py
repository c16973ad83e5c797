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
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from missions.frames import GeodeticOrigin

if TYPE_CHECKING:
    from missions.complex_items import ComplexItem


class Frame(IntEnum):
    """The MAV_FRAME values a mission item may use here."""

    GLOBAL = 0  # WGS84, altitude AMSL
    LOCAL_NED = 1
    MISSION = 2  # no position (DO_ commands)
    GLOBAL_RELATIVE_ALT = 3  # WGS84, altitude above home
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10  # WGS84, altitude above terrain
    GLOBAL_TERRAIN_ALT_INT = 11


class Command(IntEnum):
    """The MAV_CMD values that a mission flown here understands."""

    NAV_WAYPOINT = 16
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178


#: MAV_CMD names of the commands that QGroundControl, Mission Planner and MAVSDK write
#: in the files read here (for messages and summaries; not a list of what flies).
COMMAND_NAMES: dict[int, str] = {
    16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 31: "NAV_LOITER_TO_ALT",
    82: "NAV_SPLINE_WAYPOINT", 84: "NAV_VTOL_TAKEOFF", 85: "NAV_VTOL_LAND", 93: "NAV_DELAY",
    112: "CONDITION_DELAY", 113: "CONDITION_CHANGE_ALT", 114: "CONDITION_DISTANCE",
    115: "CONDITION_YAW", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 179: "DO_SET_HOME",
    181: "DO_SET_RELAY", 183: "DO_SET_SERVO", 189: "DO_LAND_START", 195: "DO_SET_ROI_LOCATION",
    196: "DO_SET_ROI_WPNEXT_OFFSET", 197: "DO_SET_ROI_NONE", 201: "DO_SET_ROI",
    202: "DO_DIGICAM_CONFIGURE", 203: "DO_DIGICAM_CONTROL", 204: "DO_MOUNT_CONFIGURE",
    205: "DO_MOUNT_CONTROL", 206: "DO_SET_CAM_TRIGG_DIST", 214: "DO_SET_CAM_TRIGG_INTERVAL",
    530: "SET_CAMERA_MODE", 531: "SET_CAMERA_ZOOM", 532: "SET_CAMERA_FOCUS",
    1000: "DO_GIMBAL_MANAGER_PITCHYAW", 1001: "DO_GIMBAL_MANAGER_CONFIGURE",
    2000: "IMAGE_START_CAPTURE", 2001: "IMAGE_STOP_CAPTURE", 2500: "VIDEO_START_CAPTURE",
    2501: "VIDEO_STOP_CAPTURE", 3000: "DO_VTOL_TRANSITION", 4501: "CONDITION_GATE",
}


def command_name(command: int) -> str:
    """MAV_CMD name of a command number, or "command N" for one not in COMMAND_NAMES."""
    return COMMAND_NAMES.get(int(command), f"command {int(command)}")


#: Frames whose x, y are latitude and longitude (degrees, scaled by 1e7 on the wire).
#: Their altitude is AMSL or relative to home (not the terrain frames: see TERRAIN_FRAMES).
GLOBAL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT,
                           Frame.GLOBAL_RELATIVE_ALT_INT})
#: Frames with latitude/longitude whose altitude is above the terrain under the item: no
#: ENU position can be given without a terrain model, so none is (item_position_enu).
TERRAIN_FRAMES = frozenset({Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT})
#: Frames whose x, y are latitude and longitude.
LAT_LON_FRAMES = GLOBAL_FRAMES | TERRAIN_FRAMES
#: Frames whose altitude is relative to home.
RELATIVE_ALT_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
#: Navigation commands that carry a position.
NAV_COMMANDS = frozenset({Command.NAV_WAYPOINT, Command.NAV_LOITER_TIME, Command.NAV_LAND,
                          Command.NAV_TAKEOFF})
#: Commands whose param5/param6 (x, y) are plain parameters, never a position: they travel
#: as plain integers in MISSION_ITEM_INT whatever the frame. ArduPilot decides by command
#: (it sends these with frame 0, GLOBAL) and MAVSDK by MAV_FRAME_MISSION; with both rules
#: DO_DIGICAM_CONTROL's param5 = 1 goes out as x = 1, as MAVSDK sends it. (Not
#: DO_MOUNT_CONTROL: its param5/6 may be a latitude/longitude, so the frame decides.)
NO_POSITION_COMMANDS = frozenset({
    93, 112, 113, 114, 115, 177, 178, 181, 183, 202, 203, 204, 206, 214, 530, 531, 532,
    1000, 1001, 2000, 2001, 2500, 2501, 3000})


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
              Frame.GLOBAL_RELATIVE_ALT: Frame.GLOBAL_RELATIVE_ALT_INT,
              Frame.GLOBAL_TERRAIN_ALT: Frame.GLOBAL_TERRAIN_ALT_INT}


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
        """MISSION_ITEM_INT fields for this item at position ``seq``.

        x, y are latitude/longitude * 1e7 in global frames and metres * 1e4 in local ones;
        for MAV_FRAME_MISSION and for commands without a position (NO_POSITION_COMMANDS)
        they are param5/param6 rounded to integers, unscaled.
        """
        scale = wire_xy_scale(self.frame, self.command)
        return WireItem(
            seq=seq, frame=int(_INT_FRAME.get(self.frame, self.frame)), command=int(self.command),
            current=int(current),
            autocontinue=int(self.autocontinue), param1=self.param1, param2=self.param2,
            param3=self.param3, param4=self.param4, x=_scaled_int(self.x, scale, "x"),
            y=_scaled_int(self.y, scale, "y"), z=self.z, mission_type=mission_type,
        )

    @classmethod
    def from_wire(cls, w: WireItem) -> MissionItem:
        """Natural-units item from MISSION_ITEM_INT fields."""
        scale = wire_xy_scale(w.frame, w.command)
        return cls(
            command=w.command, frame=w.frame, param1=w.param1, param2=w.param2,
            param3=w.param3, param4=w.param4, x=w.x / scale, y=w.y / scale, z=w.z,
            autocontinue=bool(w.autocontinue),
        )


def wire_xy_scale(frame: int, command: int) -> float:
    """Factor between x, y in natural units and MISSION_ITEM_INT's integers (1 = unscaled)."""
    if frame == Frame.MISSION or command in NO_POSITION_COMMANDS:
        return 1.0
    return 1e7 if frame in LAT_LON_FRAMES else 1e4


INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def wire_int_fits(value: float, scale: float) -> bool:
    """Whether ``value`` travels in MISSION_ITEM_INT's int32 x or y at ``scale``."""
    return not math.isfinite(value) or INT32_MIN <= value * scale <= INT32_MAX


def _scaled_int(value: float, scale: float, field: str) -> int:
    if not math.isfinite(value):
        return 0  # MAVLink has no NaN integer; positionless items send 0
    if not INT32_MIN <= value * scale <= INT32_MAX:  # also keeps round() off infinity
        raise MissionError(f"{field}: {value} does not fit MISSION_ITEM_INT's int32 "
                           f"(scaled by {scale:g})", field=field)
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
    #: QGC complex items (survey, corridor scan, structure scan) with their own fields; the
    #: waypoints each generated are also in ``items`` (``ComplexItem.start`` onwards).
    complex_items: tuple[ComplexItem, ...] = ()
    #: What reading the file noticed but did not refuse (e.g. a take-off in WPL row 0).
    warnings: tuple[str, ...] = field(default=(), compare=False)

    def __len__(self) -> int:
        return len(self.items)

    def with_items(self, items: list[MissionItem] | tuple[MissionItem, ...]) -> Mission:
        """The same mission with other items. Complex items stay; one whose waypoints no
        longer match ``items`` is written as plain waypoints (see ``ComplexItem.intact``)."""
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
    a NaN-like meaning ("current position") are not resolved here. Terrain-frame items
    give None: their altitude is above ground that no terrain model here knows.
    """
    if not item.has_position or item.frame in TERRAIN_FRAMES:
        return None
    if item.is_global:
        alt_amsl = item.z + home_alt_m if item.frame in RELATIVE_ALT_FRAMES else item.z
        return origin.geodetic_to_enu(item.x, item.y, alt_amsl)
    if item.frame == Frame.LOCAL_NED:
        return np.array([item.y, item.x, -item.z])
    if item.frame == Frame.LOCAL_ENU:
        return np.array([item.x, item.y, item.z])
    return None
