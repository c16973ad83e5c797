"""What a mission's items mean when flown, decided once for the companion and the SITL.

- Speeds: DO_CHANGE_SPEED's param1 is MAVLink's SPEED_TYPE, read as PX4 names it
  (vehicle_command SPEED_TYPE_*): 0 airspeed and 1 ground speed set the horizontal
  speed (a multicopter here has no airspeed of its own), 2 the climb speed, 3 the
  descent speed. param2 is the speed (m/s); -1 or NaN: no change; -2: back to the
  flyer's default. ``MissionSpeeds.after(item)`` applies one item.
- "Here": a global item whose latitude / longitude are NaN or (0, 0) (as QGroundControl
  and MAVSDK write "current position") keeps the current horizontal position, a NaN
  altitude the current altitude; a local item's non-finite axis keeps that axis.
  ``target_enu`` applies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from missions.frames import GeodeticOrigin
from missions.mission import (
    GLOBAL_FRAMES,
    Command,
    MissionError,
    MissionItem,
    item_position_enu,
)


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
