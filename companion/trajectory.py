"""Reference trajectory r(t), r_dot(t), r_ddot(t) through ENU waypoints.

Shape. Straight legs between waypoints, each flown rest to rest: the speed along the leg
ramps up from 0 to the leg's speed V, cruises, and ramps down to 0 at the corner, with
the "smootherstep" (minimum-jerk) velocity ramp V (10 s^3 - 15 s^4 + 6 s^5), s = t/T_r.
Position, velocity and acceleration are continuous everywhere (and so is jerk inside a
leg; at a corner velocity, acceleration and jerk are all zero, so the jerk is continuous
there too). The ramp time is T_r = 1.875 V / a_max (peak acceleration 30/16 V/T_r =
a_max, peak jerk (10/sqrt 3) V/T_r^2), so a leg of length L takes L/V + T_r. A leg
shorter than V T_r never reaches V: its peak speed drops to sqrt(L a_max / 1.875).

Why stop at corners rather than blend them: the inspection path is made of 90 degree
corners (climb, follow the line, descend) next to a conductor; a blended corner cuts
the corner, i.e. leaves the straight segment exactly where the clearance matters, and a
90 degree turn at constant speed cannot keep the velocity continuous anyway. Stopping
keeps the reference on the segments, makes every phase start and end at rest (clean
phase boundaries for the metrics) and keeps |r_dot_i| <= V |d_i| on every axis.

Speed limits. The velocity never exceeds V along the leg direction d, so a leg whose
per-axis speed V |d_i| reaches the axis limit M_i is rejected (ValueError): the control
law needs |r_dot_i| < M_i.

Detours and replanning. ``Trajectory.from_waypoints`` starts from any state: a non-zero
start velocity (and acceleration) is first brought to rest by a stop manoeuvre whose
velocity is the cubic Hermite blend v0 H0(s) + a0 T_b H1(s), continuous in acceleration
at both ends, with T_b the shortest duration (on a geometric grid) keeping the
acceleration within max(a_max, |a0|) and every |v_i| < M_i. Sample the running
trajectory at the switching time and pass its state: the new reference then continues
it with continuous position, velocity and acceleration. Hover points are legs with a
hold time.

Times are absolute (``t0_s`` is the start), so a replanned trajectory shares the clock
of the one it replaces.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from missions.fast_init import fast_frozen_init
from missions.frames import GeodeticOrigin
from missions.mission import Command, Mission, MissionError
from missions.route import (
    DEFAULT_SPEEDS,
    DEFAULT_TAKEOFF_ALT_M,
    FlightSpeeds,
    LegKind,
    mission_legs,
)

Phase = Literal["takeoff", "inspect", "descend", "done"]

DEFAULT_SPEED_LIMIT_M_S = (0.5, 0.5, 0.5)
DEFAULT_A_MAX_M_S2 = 0.5

_RAMP_ACCEL_PEAK = 30.0 / 16.0  # max of 30 s^2 (1 - s)^2
_RAMP_JERK_PEAK = 10.0 / math.sqrt(3.0)  # max of |60 s (1 - s)(1 - 2 s)|
_VERTICAL_TOL_M = 1e-6  # a leg with less horizontal extent is vertical
_MIN_LENGTH_M = 1e-6  # shorter legs (geodetic round-off) are skipped; their hold is kept
LAND_BELOW_GROUND_M = 0.5  # beyond the estimate's height error (mission_flight)
INSPECT_MAX_SLOPE = 0.2  # a leg steeper than this (11 deg) climbs or descends


@dataclass(frozen=True)
class Leg:
    """Fly straight to target_m (ENU) at speed_m_s, then hover there for hold_s."""

    target_m: tuple[float, float, float]
    speed_m_s: float
    hold_s: float = 0.0
    label: str = ""  # where the leg came from, for error messages
    # The mission item's meaning where it fixes the phase (a take-off is a take-off even
    # when it starts beside or above its target: PX4 SIH's EKF2 drifted 0.2 m up and 8 cm
    # aside on the pad, the short take-off leg left was level, and labelled "inspect" by
    # its geometry it started the protocol's line tracking at the pad); None: geometry.
    phase: Phase | None = None

    def __post_init__(self) -> None:
        target = tuple(float(v) for v in self.target_m)
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            raise ValueError(f"leg {self.label}: target_m must be 3 finite values, got {target}")
        object.__setattr__(self, "target_m", target)
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0.0):
            raise ValueError(f"leg {self.label}: speed_m_s must be > 0, got {self.speed_m_s}")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"leg {self.label}: hold_s must be >= 0, got {self.hold_s}")


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True, eq=False)
class RefSample:
    """The reference at one time."""

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    segment_index: int  # the last segment once the trajectory is done
    phase: Phase


@dataclass(frozen=True)
class PhaseInterval:
    phase: Phase
    start_s: float
    end_s: float


@dataclass(frozen=True, eq=False)
class Segment:
    """One piece of the trajectory on [t_start_s, t_start_s + duration_s]."""

    t_start_s: float
    duration_s: float
    phase: Phase

    def state(self, tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos, vel, acc) at tau_s seconds into the segment (clamped to it)."""
        raise NotImplementedError

    def acceleration(self, tau_s: float) -> tuple[float, float, float]:
        """``state(tau_s)``'s acceleration as floats."""
        return tuple(self.state(tau_s)[2].tolist())  # type: ignore[return-value]

    @property
    def end_pos_m(self) -> np.ndarray:
        return self.state(self.duration_s)[0]

    @property
    def max_jerk_m_s3(self) -> float:
        """Upper bound of the jerk norm on the segment."""
        raise NotImplementedError


def _ramp(tau: float, v: float, t_r: float) -> tuple[float, float, float]:
    """(s, s_dot, s_ddot) of the speed-up ramp 0 -> v over t_r, at tau in [0, t_r]."""
    x = tau / t_r
    x2 = x * x
    return (
        v * t_r * x2 * x2 * (2.5 - 3.0 * x + x2),
        v * x2 * x * (10.0 - 15.0 * x + 6.0 * x2),
        v / t_r * 30.0 * x2 * (1.0 - x) ** 2,
    )


@dataclass(frozen=True, eq=False)
class LineSegment(Segment):
    """Rest-to-rest straight flight of length_m along the unit vector direction."""

    start_m: np.ndarray
    direction: np.ndarray
    length_m: float
    speed_m_s: float  # cruise (peak) speed, below the requested one on short legs
    ramp_s: float

    def state(self, tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, s_dot, s_ddot = self._along(tau_s)
        # start + s d, s_dot d, s_ddot d per component, on floats (3 small arrays out).
        (p0, p1, p2), (d0, d1, d2) = self._start_and_direction
        return (np.array([p0 + s * d0, p1 + s * d1, p2 + s * d2]),
                np.array([s_dot * d0, s_dot * d1, s_dot * d2]),
                np.array([s_ddot * d0, s_ddot * d1, s_ddot * d2]))

    def acceleration(self, tau_s: float) -> tuple[float, float, float]:
        s_ddot = self._along(tau_s)[2]
        _, (d0, d1, d2) = self._start_and_direction
        return s_ddot * d0, s_ddot * d1, s_ddot * d2

    def _along(self, tau_s: float) -> tuple[float, float, float]:
        """(s, s_dot, s_ddot) along the line at tau_s (clamped to the segment)."""
        tau = min(max(tau_s, 0.0), self.duration_s)
        v, t_r = self.speed_m_s, self.ramp_s
        if tau < t_r:
            return _ramp(tau, v, t_r)
        if tau <= self.duration_s - t_r:
            return 0.5 * v * t_r + v * (tau - t_r), v, 0.0
        s, s_dot, s_ddot = _ramp(self.duration_s - tau, v, t_r)
        return self.length_m - s, s_dot, -s_ddot

    @cached_property
    def _start_and_direction(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(self.start_m.tolist()), tuple(self.direction.tolist())

    @property
    def max_jerk_m_s3(self) -> float:
        return _RAMP_JERK_PEAK * self.speed_m_s / self.ramp_s**2


@dataclass(frozen=True, eq=False)
class StopSegment(Segment):
    """Bring (vel0, acc0) to rest; with both zero, a hover of duration_s."""

    start_m: np.ndarray
    vel0_m_s: np.ndarray
    acc0_m_s2: np.ndarray

    def state(self, tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.duration_s <= 0.0:
            zero = np.zeros(3)
            return self.start_m.copy(), zero, zero.copy()
        t_b = self.duration_s
        x = min(max(tau_s, 0.0), t_b) / t_b
        v0, a0t = self.vel0_m_s, self.acc0_m_s2 * t_b
        # Hermite basis H0 = 1 - 3x^2 + 2x^3, H1 = x - 2x^2 + x^3, and their integrals.
        pos = self.start_m + t_b * (
            v0 * (x - x**3 + 0.5 * x**4) + a0t * (0.5 * x**2 - 2.0 / 3.0 * x**3 + 0.25 * x**4)
        )
        vel = v0 * (1.0 - 3.0 * x**2 + 2.0 * x**3) + a0t * (x - 2.0 * x**2 + x**3)
        acc = (v0 * (6.0 * x**2 - 6.0 * x) + a0t * (1.0 - 4.0 * x + 3.0 * x**2)) / t_b
        return pos, vel, acc

    @property
    def max_jerk_m_s3(self) -> float:
        t_b = self.duration_s
        if t_b <= 0.0:
            return 0.0
        return float(6.0 * np.linalg.norm(self.vel0_m_s) / t_b**2
                     + 4.0 * np.linalg.norm(self.acc0_m_s2) / t_b)


def _vector(name: str, value: ArrayLike) -> np.ndarray:
    x = np.array(value, dtype=float)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be 3 finite values, got {value}")
    return x


def _line_phase(delta: np.ndarray) -> Phase:
    """Level legs inspect; the others climb or descend.

    Level: rising or sinking by at most INSPECT_MAX_SLOPE of the horizontal distance. A
    slanted leg is a climb or a descent even when it goes further across than up (the
    move from a pad beside the line to the inspection height: labelled "inspect" it had
    the vision track a line not yet in view), and a climb started a few millimetres off
    the waypoint's vertical (position noise at the take-off) is still a take-off.
    """
    horizontal = math.hypot(delta[0], delta[1])
    if horizontal > _VERTICAL_TOL_M and abs(delta[2]) <= INSPECT_MAX_SLOPE * horizontal:
        return "inspect"
    return "takeoff" if delta[2] > 0.0 else "descend"


def _stop_duration(v0: np.ndarray, a0: np.ndarray, a_max: float, limit: np.ndarray) -> float:
    """Shortest stop time on a geometric grid meeting the acceleration and speed limits."""
    x = np.linspace(0.0, 1.0, 201)[:, None]
    a_bound = max(a_max, float(np.linalg.norm(a0))) * (1.0 + 1e-9)
    t_b = 0.05
    for _ in range(200):
        vel = v0 * (1.0 - 3.0 * x**2 + 2.0 * x**3) + a0 * t_b * (x - 2.0 * x**2 + x**3)
        acc = (v0 * (6.0 * x**2 - 6.0 * x)) / t_b + a0 * (1.0 - 4.0 * x + 3.0 * x**2)
        if (np.max(np.linalg.norm(acc, axis=1)) <= a_bound
                and np.all(np.abs(vel) < limit)):
            return t_b
        t_b *= 1.1
    raise ValueError(
        f"cannot bring start velocity {v0} m/s, acceleration {a0} m/s^2 to rest within "
        f"|v_i| < {limit} m/s"
    )


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-parameterised reference made of segments; build with ``from_waypoints``."""

    segments: tuple[Segment, ...]
    t0_s: float
    start_m: np.ndarray
    speed_limit_m_s: tuple[float, float, float]
    a_max_m_s2: float

    @classmethod
    def from_waypoints(
        cls,
        start_m: ArrayLike,
        legs: Sequence[Leg],
        *,
        start_vel_m_s: ArrayLike = (0.0, 0.0, 0.0),
        start_acc_m_s2: ArrayLike = (0.0, 0.0, 0.0),
        t0_s: float = 0.0,
        speed_limit_m_s: tuple[float, float, float] = DEFAULT_SPEED_LIMIT_M_S,
        a_max_m_s2: float = DEFAULT_A_MAX_M_S2,
        initial_phase: Phase | None = None,
    ) -> Trajectory:
        """Plan from a state (start_m, start_vel_m_s, start_acc_m_s2) at t0_s through legs.

        initial_phase labels the stop manoeuvre and holds before any leg moves (default:
        the phase of the first moving leg, else "inspect"). Raises ValueError when a leg
        asks for a per-axis speed >= the limit, or the start speed is >= the limit.
        """
        p = _vector("start_m", start_m)
        v0 = _vector("start_vel_m_s", start_vel_m_s)
        a0 = _vector("start_acc_m_s2", start_acc_m_s2)
        limit = _vector("speed_limit_m_s", speed_limit_m_s)
        if np.any(limit <= 0.0):
            raise ValueError(f"speed_limit_m_s must be > 0, got {limit}")
        if not (math.isfinite(a_max_m_s2) and a_max_m_s2 > 0.0):
            raise ValueError(f"a_max_m_s2 must be > 0, got {a_max_m_s2}")
        if not math.isfinite(t0_s):
            raise ValueError(f"t0_s must be finite, got {t0_s}")
        if np.any(np.abs(v0) >= limit):
            raise ValueError(f"start velocity {v0} m/s is not below the limit {limit} m/s")
        segments: list[Segment] = []
        t = t0_s
        phase = initial_phase or _first_phase(p, legs)
        if np.any(v0 != 0.0) or np.any(a0 != 0.0):
            t_b = _stop_duration(v0, a0, a_max_m_s2, limit)
            stop = StopSegment(t, t_b, phase, p, v0, a0)
            segments.append(stop)
            p, t = stop.end_pos_m, t + t_b
        for index, leg in enumerate(legs):
            name = f"{index}" + (f" ({leg.label})" if leg.label else "")
            target = np.array(leg.target_m)
            delta = target - p
            length = float(np.linalg.norm(delta))
            if length > _MIN_LENGTH_M:
                direction = delta / length
                axis_speed = leg.speed_m_s * np.abs(direction)
                if np.any(axis_speed >= limit):
                    i = int(np.argmax(axis_speed / limit))
                    raise ValueError(
                        f"leg {name}: speed {leg.speed_m_s} m/s gives {axis_speed[i]:.4g} m/s "
                        f"on axis {'xyz'[i]}, not below the limit {limit[i]} m/s"
                    )
                speed = leg.speed_m_s
                ramp = _RAMP_ACCEL_PEAK * speed / a_max_m_s2
                if speed * ramp > length:
                    speed = math.sqrt(length * a_max_m_s2 / _RAMP_ACCEL_PEAK)
                    ramp = _RAMP_ACCEL_PEAK * speed / a_max_m_s2
                phase = leg.phase or _line_phase(delta)
                line = LineSegment(t, length / speed + ramp, phase, p, direction, length,
                                   speed, ramp)
                segments.append(line)
                t += line.duration_s
                p = target
            if leg.hold_s > 0.0:
                zero = np.zeros(3)
                segments.append(StopSegment(t, leg.hold_s, phase, p, zero, zero.copy()))
                t += leg.hold_s
        return cls(tuple(segments), float(t0_s), _vector("start_m", start_m),
                   tuple(float(v) for v in limit), float(a_max_m_s2))

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)

    @cached_property
    def end_time_s(self) -> float:
        # Cached: the segments are an immutable tuple, and every control step asks.
        return self.t0_s + self.duration_s

    @cached_property
    def _starts_s(self) -> list[float]:
        """Segment start times, for the bisection in ``sample``."""
        return [s.t_start_s for s in self.segments]

    @property
    def end_pos_m(self) -> np.ndarray:
        return self.segments[-1].end_pos_m if self.segments else self.start_m.copy()

    @property
    def max_jerk_m_s3(self) -> float:
        """Largest jerk norm anywhere (an upper bound for stop segments)."""
        return max((s.max_jerk_m_s3 for s in self.segments), default=0.0)

    def sample(self, t_s: float) -> RefSample:
        """The reference at absolute time t_s; before t0_s it is the start state."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s}")
        if not self.segments:
            zero = np.zeros(3)
            return RefSample(self.start_m.copy(), zero, zero.copy(), 0, "done")
        if t_s >= self.end_time_s:
            last = self.segments[-1]
            zero = np.zeros(3)
            return RefSample(last.end_pos_m, zero, zero.copy(), len(self.segments) - 1, "done")
        index = max(bisect.bisect_right(self._starts_s, t_s) - 1, 0)
        segment = self.segments[index]
        pos, vel, acc = segment.state(t_s - segment.t_start_s)
        return RefSample(pos, vel, acc, index, segment.phase)

    def acceleration_m_s2(self, t_s: float) -> tuple[float, float, float]:
        """``sample(t_s).acc_m_s2`` as floats, without the rest of the sample (the
        controller's feed-forward reads it twice a step)."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s}")
        if not self.segments or t_s >= self.end_time_s:
            return 0.0, 0.0, 0.0
        segment = self.segments[max(bisect.bisect_right(self._starts_s, t_s) - 1, 0)]
        return segment.acceleration(t_s - segment.t_start_s)

    def delayed(self, by_s: float) -> Trajectory:
        """The same reference, every time later by by_s (>= 0): sample(t + by_s) of the
        result is sample(t) of this one. How the reference-time governor keeps a waiting
        reference on the vehicle's clock for everyone who samples it."""
        if not (math.isfinite(by_s) and by_s >= 0.0):
            raise ValueError(f"by_s must be finite and >= 0, got {by_s}")
        segments = tuple(replace(s, t_start_s=s.t_start_s + by_s) for s in self.segments)
        return replace(self, segments=segments, t0_s=self.t0_s + by_s)

    def along_track(self, ref: RefSample) -> tuple[float, float, float] | None:
        """The unit direction of travel along the path at ``ref`` (a sample of this
        trajectory): its straight segment's direction (defined at rest too, at a leg's
        start and end), else the reference's velocity; None at rest off a leg (a hold,
        the end)."""
        if ref.phase == "done" or not self.segments:
            return None
        segment = self.segments[ref.segment_index]
        if isinstance(segment, LineSegment):
            return segment._start_and_direction[1]  # type: ignore[return-value]
        v0, v1, v2 = ref.vel_m_s.tolist()
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if not speed > 1e-6:
            return None
        return v0 / speed, v1 / speed, v2 / speed

    def phase_intervals(self) -> tuple[PhaseInterval, ...]:
        """Consecutive segments of the same phase merged, in time order (absolute times)."""
        out: list[PhaseInterval] = []
        for s in self.segments:
            end = s.t_start_s + s.duration_s
            if out and out[-1].phase == s.phase:
                out[-1] = PhaseInterval(s.phase, out[-1].start_s, end)
            else:
                out.append(PhaseInterval(s.phase, s.t_start_s, end))
        return tuple(out)


@dataclass(frozen=True, eq=False)
class TimeScaledReference:
    """``trajectory`` flown at ``rate`` s of the vehicle's clock about ``time_s``: sampled
    at tau(t) = time_s + s (t - time_s), velocity s r_dot(tau), acceleration
    s^2 r_ddot(tau) + r_dot(tau) ds/dt (``rate_dot_1_s``): what the law is given while the
    reference-time governor (``companion.control_law.reference_rate``) slows the
    reference. ``trajectory`` carries the wait so far (``Trajectory.delayed``): at
    time_s, tau = time_s. The two calls ``controller.control_step`` makes."""

    trajectory: Trajectory
    time_s: float
    rate: float
    rate_dot_1_s: float

    def sample(self, t_s: float) -> RefSample:
        s, s_dot = self.rate, self.rate_dot_1_s
        ref = self.trajectory.sample(self.time_s + s * (t_s - self.time_s))
        return RefSample(ref.pos_m, s * ref.vel_m_s, s * s * ref.acc_m_s2 + s_dot * ref.vel_m_s,
                         ref.segment_index, ref.phase)

    def acceleration_m_s2(self, t_s: float) -> tuple[float, float, float]:
        return tuple(self.sample(t_s).acc_m_s2.tolist())  # type: ignore[return-value]


def _first_phase(start: np.ndarray, legs: Sequence[Leg]) -> Phase:
    p = start
    for leg in legs:
        delta = np.array(leg.target_m) - p
        if np.linalg.norm(delta) > _MIN_LENGTH_M:
            return leg.phase or _line_phase(delta)
        p = np.array(leg.target_m)
    return "inspect"


# --- from a mission ----------------------------------------------------------------------


def waypoints_from_mission(
    mission: Mission,
    origin: GeodeticOrigin,
    home_alt_m: float,
    start_enu: ArrayLike,
    *,
    ground_z_m: float = 0.0,
    speeds: FlightSpeeds = DEFAULT_SPEEDS,
    takeoff_alt_m: float = DEFAULT_TAKEOFF_ALT_M,
    in_air: bool = False,
) -> list[Leg]:
    """Legs flown by the companion for a mission, starting at start_enu (ENU, m).

    The legs, their speeds and the "here" rules are ``missions.route.mission_legs``'s,
    the same the SITL's AUTO.MISSION flies and the GCS draws (``speeds``: the vehicle's
    own, where the mission's DO_CHANGE_SPEED items ask for none). From the ground
    (``in_air`` False: the companion takes off from the pad) a mission without a
    take-off item climbs vertically first to ``takeoff_alt_m`` above start_enu (the
    companion's ``--takeoff-alt``), or to its first item's altitude if higher, on PX4
    and ArduPilot alike. One change of the
    companion's own: the landing descends to LAND_BELOW_GROUND_M under ``ground_z_m``
    (ENU z of the ground): as PX4's land phase descends until its land detector fires,
    the vehicle meets the ground (known to a few cm: survey, estimate) while still
    sinking slowly, instead of hovering just above it. Mission-level cruise/hover speeds
    are ignored: QGroundControl's defaults (15 and 5 m/s) are far above the inspection
    limits. NAV_RETURN_TO_LAUNCH is refused (the autopilot's job). Raises MissionError
    naming the item.
    """
    current = _vector("start_enu", start_enu)
    if not math.isfinite(ground_z_m):
        raise ValueError(f"ground_z_m must be finite, got {ground_z_m}")
    for index, item in enumerate(mission.items):
        if item.command == Command.NAV_RETURN_TO_LAUNCH:
            raise MissionError(f"item {index}: NAV_RETURN_TO_LAUNCH is the autopilot's job")
    legs = []
    for leg in mission_legs(mission, origin, home_alt_m, current, ground=ground_z_m,
                            speeds=speeds, takeoff_alt_m=takeoff_alt_m, in_air=in_air):
        x, y, z = leg.target_enu_m
        if leg.kind is LegKind.LAND:
            z = ground_z_m - LAND_BELOW_GROUND_M
        phase: Phase | None = "takeoff" if leg.kind is LegKind.TAKEOFF else None
        legs.append(Leg((x, y, z), leg.speed_m_s, leg.hold_s, label=leg.label, phase=phase))
    return legs
