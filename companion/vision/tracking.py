"""Temporal filtering: the tracked conductor line and debounced foreign objects.

Both are pure step functions on frozen states (``update_line_track``,
``debounce_step``) with thin stateful wrappers for a flight loop (``LineTracker``,
``ObjectDebouncer``).

Line track: the first good detection (confidence >= ``min_confidence``, best ranked)
starts a track; afterwards the detection nearest the track (inside a gate on the
centred rho and the angle) updates it by exponential smoothing, whatever its rank,
so a second conductor or a shadow never steals the track. The track keeps the
polarity of the detection that started it (bright or dark against the ground) and
takes no detection of the other polarity: a cast shadow is always dark, and seen from
the side of the sun it passes through the image of a bright conductor (camera 0.45 m
west of Scenario 2's line at 1.5 m): inside the gate, nearest the smoothed track, it
stole it and was tracked for seconds after (lockstep scenario2-outdoor, 7 of 20
flights). A conductor crossing from dark ground onto light changes sign along it
(``ProfileFit.mixed``): such a detection is of both polarities (``DetectedLine.shows``),
so it updates the track, which takes its majority's polarity: the track follows the
conductor across the border instead of coasting until lost. Without a good associated
detection the track coasts (its confidence decays) and after ``lost_after`` frames it
is declared lost; the next good detection starts a new one.

Objects: an estimate joins the nearest track within a 3D gate; a track is confirmed
(and given an id) once seen in ``k`` of the last ``n`` frames at consistent positions
(the spread of its recent positions stays within the gate) and in one of them whole
(not cut by the image border); it is dropped when not seen for ``n`` frames. Reported
values are medians of the recent positions and sizes (of the whole views, when there
are any: a box cut by the border is the visible part's, its centre lags the object's
as it enters the view) and the majority of the on-line votes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from companion.vision.geometry import ObjectEstimate, Vec3
from companion.vision.imageline import ImageLine, aligned_centred, from_centred
from companion.vision.lines import DetectedLine
from companion.vision.pipeline import FrameDetections

SEARCHING, TRACKING, COASTING, LOST = "searching", "tracking", "coasting", "lost"


@dataclass(frozen=True)
class TrackerParams:
    gain: float = 0.6  # weight of a new measurement (rho and theta)
    gate_frac: float = 0.08  # |centred rho difference| / image width
    gate_angle_deg: float = 10.0
    min_confidence: float = 0.4
    lost_after: int = 10  # consecutive frames without a good detection
    confidence_decay: float = 0.8  # per missed frame
    # A track older than this (no frame in between: a stream that stalled, or frames not
    # looked at while hovering) is no prior: the vehicle moved and turned meanwhile, and
    # coasting on the old image line put the objects beside it "off the line".
    max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"TrackerParams.gain must be in (0, 1], got {self.gain}")
        if not (isinstance(self.lost_after, int) and self.lost_after >= 1):
            raise ValueError(f"TrackerParams.lost_after must be an integer >= 1, got "
                             f"{self.lost_after}")
        if not self.max_gap_s > 0.0:
            raise ValueError(f"TrackerParams.max_gap_s must be > 0, got {self.max_gap_s}")


@dataclass(frozen=True)
class LineTrack:
    """State of the tracked line after a frame.

    ``status``: "searching" (no track yet), "tracking" (updated this frame),
    "coasting" (kept without a measurement), "lost" (``lost_after`` misses; no line).
    """

    status: str = SEARCHING
    line: ImageLine | None = None
    confidence: float = 0.0
    misses: int = 0
    hits: int = 0
    frames: int = 0
    width: int = 0
    height: int = 0
    measurement: DetectedLine | None = None
    #: The tracked line's polarity (+1 brighter than the ground, -1 darker; 0 no track).
    polarity: int = 0

    @property
    def lost(self) -> bool:
        return self.status == LOST

    @property
    def valid(self) -> bool:
        return self.status in (TRACKING, COASTING)


Centred = tuple[float, float]  # (rho_c, theta) aligned on the track, see aligned_centred


def _associate(track: LineTrack, det: FrameDetections,
               params: TrackerParams) -> tuple[DetectedLine, Centred, Centred] | None:
    """The detection that updates the track, with the track's and the detection's
    centred forms aligned on the track (which the update reuses; (nan, nan) for a track
    without a line yet)."""
    good = [d for d in det.lines if d.confidence >= params.min_confidence
            and (track.line is None or d.shows(track.polarity))]
    if not good:
        return None
    if track.line is None:
        return good[0], (math.nan, math.nan), (math.nan, math.nan)
    gate_px = params.gate_frac * det.width
    gate_th = math.radians(params.gate_angle_deg)
    ref = (track.line.rho_px, track.line.theta_rad)
    best, best_cost, best_centred = None, math.inf, (math.nan, math.nan)
    rc, tc = aligned_centred(ref, ref, det.width, det.height)
    for d in good:
        r, t = aligned_centred(ref, (d.rho_px, d.theta_rad), det.width, det.height)
        dr, dt = abs(r - rc), abs(t - tc)
        if dr > gate_px or dt > gate_th:
            continue
        cost = dr / gate_px + dt / gate_th
        if cost < best_cost:
            best, best_cost, best_centred = d, cost, (r, t)
    return None if best is None else (best, (rc, tc), best_centred)


def update_line_track(track: LineTrack, det: FrameDetections,
                      params: TrackerParams = TrackerParams()) -> LineTrack:
    """One frame of the line tracker (pure)."""
    if track.line is not None and (det.width, det.height) != (track.width, track.height):
        track = LineTrack(frames=track.frames)  # the image size changed: start over
    assoc = _associate(track, det, params)
    frames = track.frames + 1
    if assoc is not None:
        meas, (rc, tc), (rm, tm) = assoc
        if track.line is None:
            return LineTrack(status=TRACKING, line=meas.line, confidence=meas.confidence,
                             hits=1, frames=frames, width=det.width, height=det.height,
                             measurement=meas, polarity=meas.polarity)
        g = params.gain
        rho, theta = from_centred(rc + g * (rm - rc), tc + g * (tm - tc), det.width, det.height)
        line = ImageLine.from_normal(rho, theta, det.width, det.height) or meas.line
        conf = (1.0 - g) * track.confidence + g * meas.confidence
        return LineTrack(status=TRACKING, line=line, confidence=conf, misses=0,
                         hits=track.hits + 1, frames=frames, width=det.width,
                         height=det.height, measurement=meas, polarity=meas.polarity)
    if track.line is None:
        status = LOST if track.status == LOST else SEARCHING
        return LineTrack(status=status, frames=frames, width=det.width, height=det.height)
    misses = track.misses + 1
    if misses >= params.lost_after:
        return LineTrack(status=LOST, misses=misses, frames=frames, width=det.width,
                         height=det.height)
    return replace(track, status=COASTING, confidence=track.confidence * params.confidence_decay,
                   misses=misses, frames=frames, measurement=None)


class LineTracker:
    """Stateful wrapper: ``update(detections) -> LineTrack``; ``prior`` for ``detect``."""

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params if params is not None else TrackerParams()
        self.track = LineTrack()
        self.time_s: float | None = None  # of the last frame, when given

    def update(self, det: FrameDetections, *, time_s: float | None = None) -> LineTrack:
        """One frame; with ``time_s``, a track older than ``max_gap_s`` starts over."""
        if time_s is not None:
            if self.time_s is not None and time_s - self.time_s > self.params.max_gap_s:
                self.track = LineTrack(frames=self.track.frames)
            self.time_s = time_s
        self.track = update_line_track(self.track, det, self.params)
        return self.track

    def prior_at(self, time_s: float) -> tuple[ImageLine | None, int]:
        """(prior, prior_polarity) for a frame at ``time_s``: none after a gap longer
        than ``max_gap_s`` (``update`` then starts over)."""
        if self.time_s is not None and time_s - self.time_s > self.params.max_gap_s:
            return None, 0
        return self.prior, self.prior_polarity

    @property
    def prior(self) -> ImageLine | None:
        """The line to search around in the next frame (None: search the whole frame)."""
        return self.track.line if self.track.valid else None

    @property
    def prior_polarity(self) -> int:
        """The polarity ``detect`` should find along ``prior`` (0: any, no prior)."""
        return self.track.polarity if self.track.valid else 0

    def reset(self) -> None:
        self.track = LineTrack()
        self.time_s = None


# --- objects ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DebounceParams:
    k: int = 3  # seen in k ...
    n: int = 5  # ... of the last n frames
    gate_m: float = 0.15  # association and consistency gate (3D distance)
    min_confidence: float = 0.3

    def __post_init__(self) -> None:
        if not (isinstance(self.k, int) and isinstance(self.n, int) and 1 <= self.k <= self.n):
            raise ValueError(f"DebounceParams needs integers 1 <= k <= n, got k={self.k} "
                             f"n={self.n}")
        if not self.gate_m > 0.0:
            raise ValueError(f"DebounceParams.gate_m must be > 0, got {self.gate_m}")


@dataclass(frozen=True)
class ObjectTrack:
    """A foreign object followed across frames (confirmed once it has an id)."""

    id: int | None
    position_enu: Vec3  # median of the recent positions
    size_m: float
    on_line: bool
    confidence: float
    seen: tuple[bool, ...]  # the last n frames, newest last
    positions: tuple[Vec3, ...]  # recent measured positions (at most n)
    sizes: tuple[float, ...]
    on_line_votes: tuple[bool, ...]
    first_frame: int
    last_seen_frame: int
    #: Per recent position: from a box cut by the image border (see ObjectEstimate).
    clipped: tuple[bool, ...] = ()

    @property
    def confirmed(self) -> bool:
        return self.id is not None


@dataclass(frozen=True)
class DebounceState:
    tracks: tuple[ObjectTrack, ...] = ()
    next_id: int = 1
    frame: int = 0

    @property
    def confirmed(self) -> tuple[ObjectTrack, ...]:
        return tuple(t for t in self.tracks if t.confirmed)


def _whole(track: ObjectTrack) -> list[int]:
    """Indices of the recent sightings with the whole object in view."""
    return [i for i, c in enumerate(track.clipped) if not c]


def _median(values: Sequence[float]) -> float:
    """np.median of a few floats (at most DebounceParams.n), without numpy's overhead:
    the middle value, or the mean of the two middle ones; NaN if any is NaN."""
    ordered = sorted(values)
    n = len(ordered)
    if n == 0 or any(math.isnan(v) for v in ordered):
        return math.nan
    mid = n // 2
    return ordered[mid] if n % 2 else (ordered[mid - 1] + ordered[mid]) / 2.0


def _median_position(positions: Sequence[Vec3]) -> Vec3:
    """Per-axis median, as np.median(positions, axis=0)."""
    return (_median([p[0] for p in positions]), _median([p[1] for p in positions]),
            _median([p[2] for p in positions]))


def _summarise(track: ObjectTrack) -> ObjectTrack:
    # A box cut by the image border has the centre and size of the visible part (behind
    # the object's centre as it enters the view): the whole views decide, when any.
    use = _whole(track) or list(range(len(track.positions)))
    p = _median_position([track.positions[i] for i in use])
    votes = track.on_line_votes
    return replace(track, position_enu=(float(p[0]), float(p[1]), float(p[2])),
                   size_m=float(_median([track.sizes[i] for i in use])),
                   on_line=sum(votes) * 2 > len(votes))


def _consistent(positions: Sequence[Vec3], gate_m: float) -> bool:
    mx, my, mz = _median_position(positions)
    # |p - median| per position, summed as np.linalg.norm(..., axis=1) does.
    return all(math.sqrt((x - mx) * (x - mx) + (y - my) * (y - my) + (z - mz) * (z - mz))
               <= gate_m for x, y, z in positions)


def debounce_step(state: DebounceState, estimates: Sequence[ObjectEstimate],
                  params: DebounceParams = DebounceParams()) -> DebounceState:
    """One frame of the object debouncer (pure)."""
    frame = state.frame + 1
    ests = [e for e in estimates if e.confidence >= params.min_confidence
            and all(map(math.isfinite, e.position_enu))]
    tracks = list(state.tracks)
    taken: set[int] = set()
    matched: dict[int, ObjectEstimate] = {}
    # Greedy nearest-first association.
    pairs = []
    for ti, t in enumerate(tracks):
        for ei, e in enumerate(ests):
            d = float(np.linalg.norm(np.subtract(e.position_enu, t.position_enu)))
            if d <= max(params.gate_m, 0.5 * t.size_m):
                pairs.append((d, ti, ei))
    for _d, ti, ei in sorted(pairs):
        if ti in matched or ei in taken:
            continue
        matched[ti] = ests[ei]
        taken.add(ei)
    next_id = state.next_id
    out: list[ObjectTrack] = []
    for ti, t in enumerate(tracks):
        e = matched.get(ti)
        seen = (*t.seen, e is not None)[-params.n:]
        if e is None:
            if not any(seen):
                continue  # not seen for n frames
            if t.id is None and sum(seen) + (params.n - len(seen)) < params.k:
                continue
            out.append(replace(t, seen=seen))
            continue
        t2 = replace(t, seen=seen, positions=(*t.positions, e.position_enu)[-params.n:],
                     sizes=(*t.sizes, e.size_m)[-params.n:],
                     clipped=(*t.clipped, e.clipped)[-params.n:],
                     on_line_votes=(*t.on_line_votes, e.on_line)[-params.n:],
                     confidence=max(t.confidence * 0.5 + e.confidence * 0.5, 0.0),
                     last_seen_frame=frame)
        t2 = _summarise(t2)
        if not _consistent(t2.positions, max(params.gate_m, 0.5 * t2.size_m)):
            # Inconsistent history: keep only the newest sighting.
            t2 = _summarise(replace(t2, positions=t2.positions[-1:], sizes=t2.sizes[-1:],
                                    clipped=t2.clipped[-1:],
                                    on_line_votes=t2.on_line_votes[-1:],
                                    seen=(True,) if t2.id is None else t2.seen))
        # Confirmed once seen k times of n, one of them whole (a first position that is
        # not the visible part's).
        if t2.id is None and sum(t2.seen) >= params.k and _whole(t2):
            t2 = replace(t2, id=next_id)
            next_id += 1
        out.append(t2)
    for ei, e in enumerate(ests):
        if ei in taken:
            continue
        t = ObjectTrack(id=None, position_enu=e.position_enu, size_m=e.size_m,
                        on_line=e.on_line, confidence=e.confidence, seen=(True,),
                        positions=(e.position_enu,), sizes=(e.size_m,),
                        on_line_votes=(e.on_line,), first_frame=frame, last_seen_frame=frame,
                        clipped=(e.clipped,))
        if params.k == 1 and not e.clipped:
            t = replace(t, id=next_id)
            next_id += 1
        out.append(t)
    return DebounceState(tracks=tuple(out), next_id=next_id, frame=frame)


@dataclass
class ObjectDebouncer:
    """Stateful wrapper: ``update(estimates)`` returns the confirmed objects."""

    params: DebounceParams = field(default_factory=DebounceParams)
    state: DebounceState = field(default_factory=DebounceState)

    def update(self, estimates: Sequence[ObjectEstimate]) -> tuple[ObjectTrack, ...]:
        self.state = debounce_step(self.state, estimates, self.params)
        return self.state.confirmed

    @property
    def tracks(self) -> tuple[ObjectTrack, ...]:
        return self.state.tracks

    def reset(self) -> None:
        self.state = DebounceState()
