"""The minimum-clearance rule: how close to the known line the companion agrees to fly.

The known line is the conductors of a world file (``--world``: what the operator knows
of the span, surveyed), the same geometry the SITL makes solid (``missions.collision``).
Clearance is the distance from the vehicle's centre of mass to the nearest conductor
axis: of the planned path before arming, of the estimate's position in flight.

Default 0.3 m (``--min-clearance``, 0.05..50 m): the vehicle's rotor tips reach 0.2 m
from its centre of mass (0.1 m arm + the 0.1 m radius of an 8-inch propeller, the SITL's
SIM_COL_RADIUS) and the conductor's surface 0.01 m from its axis, which leaves 0.09 m.
Beyond it the rule keeps the declared estimate's position error (``--estimate``,
``estimates.ESTIMATE_POSITION_ERROR_STD_M``: its largest axis, ``--clearance-coverage``
sigmas, default 3): the distance is the estimate's, the conductor is hit by the truth.
So the clearance required is 0.3 + 3 x 0.16 = 0.78 m on a GPS-grade estimate, 0.36 m on
RTK, 0.306 m on motion capture. Why, measured: on the outdoor profile's GPS-grade
estimate, two of the 50 flights of ``sweep-latency.toml`` (seeds 44 and 47) hit the
conductor from a path the bare 0.3 m accepted (0.62 m at its closest: the estimate off
by 0.36 m toward the line it does not see). The bundled paths (0.62 m) are refused on
gps with that reason; an operator lowers the coverage only for an estimate known to be
better than its kind (``--clearance-coverage 0`` is the bare minimum). The check in flight
holds at the same clearance, on the estimate: plan with room for the tracking error
(``lockstep/campaigns/examples/sweep-latency-gps-clear.toml``: a path 0.9 m from the line
on the gps profile, 0-150 ms of link delay, 50 flights: 43 completed, 7 held at 0.78 m,
none nearer than 0.46 m in truth).

Checked twice, as the flight envelope is: ``ClearanceRule.check_plan`` on every leg
before anything arms (``plan_flight``: a MissionError naming the leg), and
``ClearanceRule.violation`` on each new estimate in flight (``Pilot``: hold and say why).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.estimates import ESTIMATE_POSITION_ERROR_STD_M
from companion.trajectory import Leg
from missions.collision import (
    SegmentSet,
    conductor_segments_enu,
    point_segment_distances_m,
    segment_segment_distance_m,
)
from missions.mission import MissionError
from missions.world import World, resolve_world

DEFAULT_MIN_CLEARANCE_M = 0.3
MIN_CLEARANCE_RANGE_M = (0.05, 50.0)
# How many sigmas of the declared estimate's position error the rule keeps beyond the
# minimum (one-sided 3 sigma: 0.13 % of the time the truth is nearer than the minimum).
DEFAULT_CLEARANCE_COVERAGE = 3.0
CLEARANCE_COVERAGE_RANGE = (0.0, 6.0)


@dataclass(frozen=True)
class KnownLine:
    """The conductors' axes as straight chords: starts (s, 3), ends (s, 3), owner (s,)."""

    starts: np.ndarray
    ends: np.ndarray
    owners: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:  # for the check on every state in flight
        object.__setattr__(self, "chords", SegmentSet(self.starts, self.ends))
        pts = np.concatenate([self.starts, self.ends]) if len(self.starts) else np.zeros((1, 3))
        object.__setattr__(self, "box", (tuple(pts.min(axis=0).tolist()),
                                         tuple(pts.max(axis=0).tolist())))

    @classmethod
    def from_world(cls, world: World) -> KnownLine:
        starts, ends, owners = conductor_segments_enu(world)
        return cls(starts, ends, owners, world.name)

    @classmethod
    def load(cls, name_or_path: str | Path) -> KnownLine:
        """From a world file or a bundled world's name (``WorldError`` if it is not one)."""
        return cls.from_world(resolve_world(name_or_path))

    @property
    def empty(self) -> bool:
        return len(self.starts) == 0


def point_clearance_m(point_enu_m: Sequence[float] | np.ndarray, line: KnownLine) -> float:
    """Distance of a point (3,), or the nearest of points (n, 3), to the nearest conductor
    axis (inf without conductors)."""
    if line.empty:
        return math.inf
    p = np.asarray(point_enu_m, float)
    if p.shape == (3,):
        return line.chords.distance_m(p)  # type: ignore[attr-defined]
    return float(point_segment_distances_m(p, line.starts, line.ends).min())


@dataclass(frozen=True)
class PathClearance:
    """The closest approach of a path to the line: how far, on which of its segments
    (0: from the first point to the second), where on the path, to which conductor."""

    distance_m: float
    segment: int
    point_enu_m: tuple[float, float, float]
    conductor: int


def path_clearance_m(points_enu_m: Sequence[Sequence[float]] | np.ndarray,
                     line: KnownLine) -> PathClearance | None:
    """The closest approach of the polyline through ``points_enu_m`` (n >= 1, ENU) to the
    line, exactly (segment against segment); None without conductors."""
    pts = np.asarray(points_enu_m, float).reshape(-1, 3)
    if line.empty or not len(pts):
        return None
    legs = list(itertools.pairwise(pts)) or [(pts[0], pts[0])]
    best: PathClearance | None = None
    for i, (p0, p1) in enumerate(legs):
        for a, b, owner in zip(line.starts, line.ends, line.owners, strict=True):
            d, on_path, _ = segment_segment_distance_m(p0, p1, a, b)
            if best is None or d < best.distance_m:
                best = PathClearance(d, i, (float(on_path[0]), float(on_path[1]),
                                            float(on_path[2])), int(owner))
    return best


@dataclass(frozen=True)
class ClearanceRule:
    """Never nearer than ``required_m`` to the known line (centre of mass to axis): the
    minimum (``min_clearance_m``) plus ``coverage`` x the declared estimate's position
    error (``position_error_std_m``, its largest axis; ``estimate`` names it)."""

    line: KnownLine
    min_clearance_m: float = DEFAULT_MIN_CLEARANCE_M
    position_error_std_m: float = 0.0
    coverage: float = DEFAULT_CLEARANCE_COVERAGE
    estimate: str = ""

    def __post_init__(self) -> None:
        lo, hi = MIN_CLEARANCE_RANGE_M
        value = self.min_clearance_m
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"min_clearance_m must be in [{lo:g}, {hi:g}] m, got {value}")
        std = self.position_error_std_m
        if not (math.isfinite(std) and 0.0 <= std <= 10.0):
            raise ValueError(f"position_error_std_m must be in [0, 10] m, got {std}")
        lo, hi = CLEARANCE_COVERAGE_RANGE
        if not (math.isfinite(self.coverage) and lo <= self.coverage <= hi):
            raise ValueError(f"coverage must be in [{lo:g}, {hi:g}], got {self.coverage}")

    @property
    def required_m(self) -> float:
        """The clearance kept (m): the minimum and the estimate's covered position error."""
        return self.min_clearance_m + self.coverage * self.position_error_std_m

    @classmethod
    def for_estimate(cls, line: KnownLine, estimate: str, *,
                     min_clearance_m: float = DEFAULT_MIN_CLEARANCE_M,
                     coverage: float = DEFAULT_CLEARANCE_COVERAGE) -> ClearanceRule:
        """The rule for a declared kind of estimate (``--estimate``: gps, rtk, mocap)."""
        if estimate not in ESTIMATE_POSITION_ERROR_STD_M:
            raise ValueError(f"estimate must be one of {', '.join(ESTIMATE_POSITION_ERROR_STD_M)}"
                             f", got {estimate!r}")
        return cls(line, min_clearance_m, max(ESTIMATE_POSITION_ERROR_STD_M[estimate]),
                   coverage, estimate)

    def describe(self) -> str:
        """The clearance kept, what it is made of and the options that set it."""
        if self.coverage == 0.0 or self.position_error_std_m == 0.0:
            return f"the minimum clearance of {self.min_clearance_m:g} m (--min-clearance)"
        kind = f"a {self.estimate}-grade estimate" if self.estimate else "the estimate"
        return (f"the clearance of {self.required_m:.3g} m: the minimum {self.min_clearance_m:g}"
                f" m (--min-clearance) and {self.coverage:g} x the "
                f"{self.position_error_std_m:g} m position error of {kind} (--estimate, "
                "--clearance-coverage)")

    def check_plan(self, start_enu_m: Sequence[float] | np.ndarray,
                   legs: Sequence[Leg]) -> None:
        """MissionError naming the first leg (in flight order) that comes too close."""
        points = [np.asarray(start_enu_m, float)] + [np.asarray(leg.target_m, float)
                                                     for leg in legs]
        for i, leg in enumerate(legs):
            near = path_clearance_m(points[i:i + 2], self.line)
            if near is not None and near.distance_m < self.required_m:
                x, y, z = near.point_enu_m
                raise MissionError(
                    f"{leg.label or f'leg {i}'}: passes {near.distance_m:.3f} m from "
                    f"conductor {near.conductor} at ({x:.2f}, {y:.2f}, {z:.2f}) m ENU, inside "
                    f"{self.describe()}")

    def violation(self, pos_enu_m: Sequence[float] | np.ndarray) -> str | None:
        """Why this position is too close to the line (None: clear)."""
        required_m = self.required_m
        if not self.line.empty:  # beyond the line's bounding box by the required: clear
            (x0, y0, z0), (x1, y1, z1) = self.line.box  # type: ignore[attr-defined]
            # as Python floats (numpy's scalars made this test a fiftieth of the lockstep)
            x, y, z = pos_enu_m.tolist() if isinstance(pos_enu_m, np.ndarray) and \
                pos_enu_m.shape == (3,) else (pos_enu_m[0], pos_enu_m[1], pos_enu_m[2])
            dx, dy, dz = max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1), \
                max(z0 - z, 0.0, z - z1)
            if dx * dx + dy * dy + dz * dz >= required_m ** 2:
                return None
        d = point_clearance_m(pos_enu_m, self.line)
        if d < required_m:  # NaN compares False: the finiteness check has it
            return f"{d:.3f} m from the conductor, inside {self.describe()}"
        return None
