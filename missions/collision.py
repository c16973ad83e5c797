"""The solid parts of a world and the vehicle's contact with them: the one geometry module.

The SITL's vehicle (``sitl.vehicle``, hence the lockstep runner, which flies the same
object), the campaign metrics (``lockstep.campaigns.flight``) and the companion's
clearance rule (``companion.clearance``) all measure with these functions.

Solids (world ENU, metres):

- a conductor: a capsule of radius diameter/2 around its sagged axis, as a polyline of
  ``CONDUCTOR_SEGMENTS`` chords (one for a straight conductor; the chord of a parabola
  over a fraction h of the span departs from it by at most sag·h², 0.02 mm for a 0.1 m
  sag in 64 chords);
- a pylon: its square column, from the ground to its top;
- a foreign object: a sphere of diameter size_m around its centre.

The vehicle is a sphere of radius ``body_radius_m`` around its centre of mass (the SITL's
SIM_COL_RADIUS: rotor tips at 0.1 m arm + 0.1 m prop radius). Contact: the sphere
touches a solid. The ground and the pads are not obstacles (the ground contact of
``sitl.dynamics`` holds the vehicle up).

Clearance to a conductor is the distance from the centre of mass to the conductor's axis
(what a minimum-clearance rule states and what the campaign rows report); contact with
it happens at clearance < body radius + conductor radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missions.world import World, conductor_points_enu

CONDUCTOR_SEGMENTS = 64  # chords of a sagged conductor (a straight one is one chord)


@dataclass(frozen=True)
class Contact:
    """The vehicle touched a solid: which one, where its centre was, the solid's point."""

    kind: str  # "conductor", "pylon", "object"
    index: int  # in the world's list of that kind
    what: str  # for words: "conductor 0", "pylon 1", "object 0 (vegetation)"
    position_enu_m: tuple[float, float, float]  # the vehicle's centre of mass
    point_enu_m: tuple[float, float, float]  # the nearest point of the solid's surface

    def describe(self) -> str:
        x, y, z = self.position_enu_m
        return f"{self.what} at ({x:.2f}, {y:.2f}, {z:.2f}) m ENU"


def conductor_axis_enu(world: World, index: int) -> np.ndarray:
    """The axis of conductor ``index`` as (n, 3) points, n = 2 when it does not sag."""
    conductor = world.conductors[index]
    return conductor_points_enu(conductor, 2 if conductor.sag_m == 0.0
                                else CONDUCTOR_SEGMENTS + 1)


def conductor_segments_enu(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every conductor's chords: start points (s, 3), end points (s, 3), owner index (s,)."""
    starts, ends, owners = [], [], []
    for i in range(len(world.conductors)):
        pts = conductor_axis_enu(world, i)
        starts.append(pts[:-1])
        ends.append(pts[1:])
        owners.append(np.full(len(pts) - 1, i))
    if not starts:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int)
    return np.concatenate(starts), np.concatenate(ends), np.concatenate(owners)


def point_segment_distances_m(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point (p, 3) to each segment a[i]-b[i] (s, 3): shape (p, s)."""
    p = np.asarray(points, float).reshape(-1, 3)
    ab = b - a
    length2 = np.einsum("sk,sk->s", ab, ab)
    ap = p[:, None, :] - a[None]
    t = np.einsum("psk,sk->ps", ap, ab) / np.where(length2 > 0.0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab[None], axis=2)


def distance_to_conductors_m(points: np.ndarray, world: World, *,
                             chunk: int = 2000) -> np.ndarray:
    """Distance of each point (p, 3) to the nearest conductor axis: (p,); inf without any."""
    p = np.asarray(points, float).reshape(-1, 3)
    a, b, _ = conductor_segments_enu(world)
    if not len(a) or not len(p):
        return np.full(len(p), math.inf)
    return np.concatenate([point_segment_distances_m(c, a, b).min(axis=1)
                           for c in np.array_split(p, max(1, len(p) // chunk))])


def segment_segment_distance_m(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray,
                               q1: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Shortest distance between segments p0-p1 and q0-q1, and the closest points.

    Ericson, Real-Time Collision Detection (2005), 5.1.9: the closest points of the two
    lines, clamped to the segments in the right order.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    eps = 1e-18
    if a <= eps and e <= eps:
        s = t = 0.0
    elif a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e <= eps:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    cp, cq = p0 + s * d1, q0 + t * d2
    return float(np.linalg.norm(cp - cq)), cp, cq


def _point_segment(x: float, y: float, z: float, seg: tuple[float, ...]) -> tuple[float, float,
                                                                                   float, float]:
    """(distance, nearest point) of (x, y, z) to a segment (ax, ay, az, dx, dy, dz, |d|²)."""
    ax, ay, az, dx, dy, dz, length2 = seg
    t = ((x - ax) * dx + (y - ay) * dy + (z - az) * dz) / length2 if length2 > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    px, py, pz = ax + t * dx, ay + t * dy, az + t * dz
    return math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2), px, py, pz


class SegmentSet:
    """Chords prepared for the distance of one point at a time, as a control loop asks it:
    plain floats for a few chords (a straight conductor is one: about 1 us), numpy
    above ``_NUMPY_FROM`` (a sagged one's 64: about 20 us instead of 60)."""

    _NUMPY_FROM = 8

    def __init__(self, starts: np.ndarray, ends: np.ndarray) -> None:
        self.starts = np.asarray(starts, float).reshape(-1, 3)
        self.ends = np.asarray(ends, float).reshape(-1, 3)
        self._packed = [(*a.tolist(), *(b - a).tolist(), float((b - a) @ (b - a)))
                        for a, b in zip(self.starts, self.ends, strict=True)]
        ends = np.concatenate([self.starts, self.ends])
        self._box = tuple(v for lo, hi in zip(ends.min(axis=0).tolist(), ends.max(axis=0).tolist(),
                                              strict=True) for v in (lo, hi)) if len(ends) else ()

    def __len__(self) -> int:
        return len(self._packed)

    def box_distance_m(self, point: np.ndarray | tuple[float, float, float]) -> float:
        """Distance of ``point`` to the chords' bounding box: at most ``distance_m`` (to
        the rounding where the two are equal), and a few operations (inf without any
        chord; NaN for a point that is not finite)."""
        if not self._box:
            return math.inf
        x, y, z = point.tolist() if isinstance(point, np.ndarray) else point
        x0, x1, y0, y1, z0, z1 = self._box
        dx, dy, dz = max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1), \
            max(z0 - z, 0.0, z - z1)
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def distance_m(self, point: np.ndarray | tuple[float, float, float]) -> float:
        """Distance of ``point`` to the nearest chord (inf without any)."""
        if len(self._packed) >= self._NUMPY_FROM:
            return float(point_segment_distances_m(np.asarray(point, float), self.starts,
                                                   self.ends).min())
        x, y, z = point.tolist() if isinstance(point, np.ndarray) else point
        best = math.inf
        for seg in self._packed:
            best = min(best, _point_segment(x, y, z, seg)[0])
        return best


class Obstacles:
    """A world's solids, prepared for a contact test every control tick.

    Pure Python floats behind two bounding-box tests (all solids, then each one): in the
    inspection's cruise, 0.9 m above the line, a tick costs one comparison.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        # (owner conductor, conductor radius, (start xyz, direction xyz, |direction|²))
        self._segments: list[tuple[int, float, tuple[float, ...]]] = []
        a, b, owners = conductor_segments_enu(world)
        for start, end, owner in zip(a, b, owners, strict=True):
            d = end - start
            self._segments.append((int(owner), 0.5 * world.conductors[int(owner)].diameter_m,
                                   (*start.tolist(), *d.tolist(), float(d @ d))))
        self._boxes = []
        for i, pylon in enumerate(world.pylons):
            h = 0.5 * pylon.width_m
            x, y = pylon.position_xy_m
            self._boxes.append((i, (x - h, y - h, 0.0), (x + h, y + h, pylon.height_m)))
        self._spheres = [(i, o.position_m, 0.5 * o.size_m) for i, o in enumerate(world.objects)]
        self.conductor_chords = SegmentSet(a, b)
        lows, highs = [], []
        for _, radius, (ax, ay, az, dx, dy, dz, _) in self._segments:
            lows.append((min(ax, ax + dx) - radius, min(ay, ay + dy) - radius,
                         min(az, az + dz) - radius))
            highs.append((max(ax, ax + dx) + radius, max(ay, ay + dy) + radius,
                          max(az, az + dz) + radius))
        for _, lo, hi in self._boxes:
            lows.append(lo)
            highs.append(hi)
        for _, c, r in self._spheres:
            lows.append(tuple(v - r for v in c))
            highs.append(tuple(v + r for v in c))
        n = len(self._segments)
        self._seg_boxes = list(zip(lows[:n], highs[:n], strict=True))
        self.empty = not lows
        self.lo = tuple(min(v[i] for v in lows) for i in range(3)) if lows else (0.0,) * 3
        self.hi = tuple(max(v[i] for v in highs) for i in range(3)) if highs else (0.0,) * 3
        self._inflated: tuple[float, ...] = (math.nan,)

    def contact(self, pos_enu_m: np.ndarray | tuple[float, float, float],
                body_radius_m: float) -> Contact | None:
        """The first solid the vehicle's sphere (centre ``pos_enu_m``) touches, else None."""
        if self.empty or body_radius_m <= 0.0:
            return None
        x, y, z = pos_enu_m.tolist() if isinstance(pos_enu_m, np.ndarray) else pos_enu_m
        r = body_radius_m
        if self._inflated[0] != r:  # the all-solids box grown by the radius, kept
            lo, hi = self.lo, self.hi
            self._inflated = (r, lo[0] - r, hi[0] + r, lo[1] - r, hi[1] + r, lo[2] - r,
                              hi[2] + r)
        _, x0, x1, y0, y1, z0, z1 = self._inflated
        if x < x0 or x > x1 or y < y0 or y > y1 or z < z0 or z > z1:
            return None
        boxes = self._seg_boxes
        for k, (owner, radius, seg) in enumerate(self._segments):
            blo, bhi = boxes[k]
            if (x < blo[0] - r or x > bhi[0] + r or y < blo[1] - r or y > bhi[1] + r
                    or z < blo[2] - r or z > bhi[2] + r):
                continue
            d, px, py, pz = _point_segment(x, y, z, seg)
            if d < r + radius:
                return self._made(("conductor", owner, f"conductor {owner}"), (x, y, z),
                                  (px, py, pz), radius)
        for i, blo, bhi in self._boxes:
            px, py, pz = (min(max(v, lo_), hi_) for v, lo_, hi_ in zip((x, y, z), blo, bhi,
                                                                       strict=True))
            if (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2 < r * r:
                return Contact("pylon", i, f"pylon {i}", (x, y, z), (px, py, pz))
        for i, (cx, cy, cz), radius in self._spheres:
            d = math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
            if d < r + radius:
                return self._made(("object", i, f"object {i} ({self.world.objects[i].kind})"),
                                  (x, y, z), (cx, cy, cz), radius)
        return None

    @staticmethod
    def _made(who: tuple[str, int, str], pos: tuple[float, float, float],
              axis_point: tuple[float, float, float], radius: float) -> Contact:
        """A contact with a round solid: its surface point toward the vehicle."""
        d = math.dist(pos, axis_point)
        k = radius / d if d > 0.0 else 0.0
        point = tuple(a + k * (p - a) for p, a in zip(pos, axis_point, strict=True))
        return Contact(who[0], who[1], who[2], pos, point)  # type: ignore[arg-type]

    def conductor_clearance_m(self, pos_enu_m: np.ndarray | tuple[float, float, float]) -> float:
        """Distance of ``pos_enu_m`` to the nearest conductor axis (inf without any)."""
        return self.conductor_chords.distance_m(pos_enu_m)
