"""The geofence, as PX4 defines it: a maximum distance from home (GF_MAX_HOR_DIST), a
maximum height above home (GF_MAX_VER_DIST), and the fence plan (mission type FENCE:
inclusion/exclusion polygons and circles). Pure: a position in, a reason out.

The autopilot applies GF_ACTION on a breach; DO_REPOSITION targets and uploaded mission
items are refused when they lie outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from missions.frames import GeodeticOrigin
from missions.mission import WireItem

POLYGON_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = 5002
CIRCLE_INCLUSION = 5003
CIRCLE_EXCLUSION = 5004
FENCE_COMMANDS = (POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION)


class FenceError(ValueError):
    """A fence plan that cannot be used; ``seq`` and ``field`` name the bad item."""

    def __init__(self, message: str, *, seq: int, field: str) -> None:
        super().__init__(message)
        self.seq = seq
        self.field = field


@dataclass(frozen=True)
class Zone:
    inclusion: bool
    polygon_xy_m: np.ndarray | None = None  # (n, 2) ENU
    centre_xy_m: np.ndarray | None = None
    radius_m: float = 0.0

    def contains(self, x: float, y: float) -> bool:
        if self.polygon_xy_m is None:
            assert self.centre_xy_m is not None
            return math.hypot(x - self.centre_xy_m[0], y - self.centre_xy_m[1]) <= self.radius_m
        return _inside_polygon(self.polygon_xy_m, x, y)


def _inside_polygon(poly: np.ndarray, x: float, y: float) -> bool:
    """Even-odd ray casting."""
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def zones_from_plan(items: list[WireItem], origin: GeodeticOrigin) -> list[Zone]:
    """The fence plan's zones; FenceError names the first item that does not fit."""
    zones: list[Zone] = []
    i = 0
    while i < len(items):
        item = items[i]
        if item.command not in FENCE_COMMANDS:
            raise FenceError(f"fence item {i}: command {item.command} is not a fence item",
                             seq=i, field="command")
        lat, lon = item.x * 1e-7, item.y * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise FenceError(f"fence item {i}: latitude {lat}, longitude {lon} out of range",
                             seq=i, field="x" if abs(lat) > 90 else "y")
        if item.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            radius = item.param1
            if not (math.isfinite(radius) and 0.0 < radius <= 1e6):
                raise FenceError(f"fence item {i}: radius {radius} m", seq=i, field="param1")
            centre = origin.geodetic_to_enu(lat, lon, origin.alt_m)[:2]
            zones.append(Zone(item.command == CIRCLE_INCLUSION, centre_xy_m=centre,
                              radius_m=radius))
            i += 1
            continue
        count = item.param1
        if not (math.isfinite(count) and count == int(count) and 3 <= count <= 100
                and i + int(count) <= len(items)):
            raise FenceError(f"fence item {i}: polygon of {count} vertices", seq=i,
                             field="param1")
        vertices = items[i:i + int(count)]
        for j, v in enumerate(vertices, start=i):
            if v.command != item.command or v.param1 != count:
                raise FenceError(f"fence item {j}: not a vertex of polygon {i}", seq=j,
                                 field="param1")
            vlat, vlon = v.x * 1e-7, v.y * 1e-7
            if not (-90.0 <= vlat <= 90.0 and -180.0 <= vlon <= 180.0):
                raise FenceError(f"fence item {j}: vertex out of range", seq=j, field="x")
        poly = np.array([origin.geodetic_to_enu(v.x * 1e-7, v.y * 1e-7, origin.alt_m)[:2]
                         for v in vertices])
        zones.append(Zone(item.command == POLYGON_INCLUSION, polygon_xy_m=poly))
        i += int(count)
    return zones


@dataclass(frozen=True)
class Geofence:
    home_enu_m: np.ndarray
    max_hor_dist_m: float = 0.0  # 0: no limit (PX4)
    max_ver_dist_m: float = 0.0
    zones: list[Zone] = field(default_factory=list)

    def violation(self, pos_enu_m: np.ndarray) -> str | None:
        """Why pos_enu_m is outside the fence (None: inside, or no fence)."""
        # On Python floats (the autopilot asks at 10 Hz; numpy's scalars and generators
        # were most of it)
        x, y, z = map(float, pos_enu_m)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return "position not finite"
        home = self.home_enu_m
        dx, dy = x - float(home[0]), y - float(home[1])
        if self.max_hor_dist_m > 0 and math.hypot(dx, dy) > self.max_hor_dist_m:
            return f"{math.hypot(dx, dy):.0f} m from home > {self.max_hor_dist_m:g} m"
        height = z - float(home[2])
        if self.max_ver_dist_m > 0 and height > self.max_ver_dist_m:
            return f"{height:.0f} m above home > {self.max_ver_dist_m:g} m"
        if not self.zones:
            return None
        inclusions = [zone for zone in self.zones if zone.inclusion]
        if inclusions and not any(zone.contains(x, y) for zone in inclusions):
            return "outside the inclusion fence"
        if any(zone.contains(x, y) for zone in self.zones if not zone.inclusion):
            return "inside an exclusion fence"
        return None
