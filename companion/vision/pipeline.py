"""``detect``: one frame in, conductor lines and foreign objects out (pure, no camera).

With a ``prior`` line (the tracker's), the prior is first measured directly by its
cross-profile fit (which searches a few pixels either side and refits the line); if
that is a confident conductor (``prior_accept_confidence``) it is the frame's line and
no Hough is run; with ``prior_polarity`` (the tracker's) it must also be of that
polarity (or of both, ``ProfileFit.mixed``: a conductor crossing a ground border) and
not shadow-like (``lines.shadow_score``): measured alone, a cast shadow
has no caster beside it to be judged against (the tracked conductor's shadow passes
through its image seen from the sun's side, and a prior lagging the conductor lands on
it). A dark prior that grey does not confirm (and where grey shows no confident line
of the other polarity) is measured on the chroma plane, where the acquisition's chroma
search finds a grey conductor over coloured ground (``_chroma_prior``): such a line is
tracked there rather than lost every frame. Otherwise the Hough search runs in a strip
around the prior (``VisionParams.prior_half_width_frac`` either side, normal angles within
``prior_theta_deg``), and if that finds no conductor either, in the whole frame as
without a prior. Lines far from the prior (another conductor) are therefore only
reported when searching without one.

Without a prior (acquisition), the Hough's candidates are joined by the multi-scale
ridge candidates of ``ridges`` (real photographs: foliage, pavement, wires 1 to 12 px
wide), on the grey image, or on each colour plane where the Hough found no line (a
white wire over a yellow field); a tracked frame whose prior failed keeps to the Hough
(the ridge search costs several of them). Where they found a line, the line-integral
search's strongest thin lines in directions their candidates left out join them, judged
like them (``_cross_candidates``, ``radon.diverse_lines``: a road's parallel markings
and kerbs take every slot of both searches, and a faint wire crossing them none). Where
that still finds no line, the
line-integral candidates of ``radon`` (a wire faint per pixel but long: a 128 px
aircraft-video frame) join them, on the grey image and, for a colour image, the dark
lines of its chroma plane (a grey conductor over a coloured field: measured on that
plane, its luminance contrast may be nil), each judged by the learned ``scorer`` alone
(its probability is the candidate's confidence); frames whose line the Hough or the ridge
search finds (the renderer's) never pay for it.

Working resolution: 320 to 640 px wide. An image wider than ``VisionParams.max_width_px``
(640) is first downscaled to that width (INTER_AREA), one narrower than
``min_width_px`` (320) upscaled to it (INTER_LINEAR: a 128 px frame's 1 px wire is then
measured like a QVGA frame's), and everything reported is scaled back to the image's
pixels (a prior is scaled likewise); images in between are used as given. In
acquisition, an image wider than that whose best line at 640 px is wide (over
``fine_trigger_width_frac`` of the width: a pole, a painted band) is searched again at
up to ``fine_width_px`` (960), whose lines are taken if its best one is thin.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from companion.vision.imageline import ImageLine, line_difference
from companion.vision.judge import features, judge_lines, rank_key
from companion.vision.lines import (
    DetectedLine,
    WorkImage,
    edge_rim,
    gated_edges,
    grey_f32,
    hough_candidates,
    prepare,
    score_lines,
)
from companion.vision.objects import DetectedObject, LineRidge, detect_objects
from companion.vision.paint import measuring_image
from companion.vision.params import VisionParams
from companion.vision.profiles import ProfileFit, conductor_extent, measure_lines
from companion.vision.radon import (
    FRAME_PEAKS,
    chroma_lines,
    chroma_plane,
    diverse_lines,
    radon_lines,
)
from companion.vision.ridges import (
    Centres,
    grey_ridge_strength,
    ridge_border,
    ridge_candidates,
    ridge_centres,
)
from companion.vision.scorer import RadonMeasure, default_scorer, measure_radon

DEFAULT_PARAMS = VisionParams()


@dataclass(frozen=True)
class FrameDetections:
    """Result of one frame.

    ``lines``: conductors with confidence >= ``min_confidence``, best ranked first (at
    most ``max_lines``); ``objects``: foreign objects near the best line, most
    confident first; ``candidates``: every measured line candidate including the
    rejected ones (shadows, edges), for overlays and diagnostics. ``objects_checked``
    is False when no object search could be made (no line, or too short a piece of it
    in view): "no object" then means "not checked", not "clear". A region the
    background model cannot explain (the take-off pad) is searched with a model of its
    own (``objects.detect_objects``), so it no longer makes a frame unchecked.
    """

    width: int
    height: int
    lines: tuple[DetectedLine, ...]
    objects: tuple[DetectedObject, ...]
    candidates: tuple[DetectedLine, ...]
    used_prior: bool
    objects_checked: bool = False
    #: At acquisition with the judge on: each candidate's ``judge.FEATURES`` (same order).
    judge_features: tuple[tuple[float, ...], ...] = ()

    @property
    def best(self) -> DetectedLine | None:
        return self.lines[0] if self.lines else None

    def to_dict(self) -> dict:
        """The CLI's JSON object (pixels): width, height, lines, objects."""
        return {"width": self.width, "height": self.height,
                "lines": [ln.to_dict() for ln in self.lines],
                "objects": [o.to_dict() for o in self.objects]}


def _strip_candidates(work: WorkImage, prior: ImageLine, width: int, height: int,
                      params: VisionParams) -> list[tuple[ImageLine, int]]:
    """Hough candidates in a strip of the work image around the prior line."""
    f = work.factor
    h_w, w_w = work.grey_blur.shape
    half = 0.5 * (f - 1.0)
    theta = prior.theta_rad
    # Strip axes: x along d = (sin, -cos) of the normal angle, y along the normal:
    # p_work = R(theta - pi/2) @ p_strip + origin (a rotation, so Hough angles shift).
    dx, dy = math.sin(theta), -math.cos(theta)
    nx, ny = math.cos(theta), math.sin(theta)
    ends = [((prior.x1 - half) / f, (prior.y1 - half) / f),
            ((prior.x2 - half) / f, (prior.y2 - half) / f)]
    start = min(ends, key=lambda p: p[0] * dx + p[1] * dy)
    length = math.ceil(prior.length_px / f) + 1
    r = max(4, round(params.prior_half_width_frac * width / f))
    origin = (start[0] - r * nx, start[1] - r * ny)
    m = np.array([[dx, nx, origin[0]], [dy, ny, origin[1]]], dtype=np.float64)
    strip = cv2.warpAffine(work.grey_blur, m, (length, 2 * r + 1),
                           flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_REPLICATE)
    edges = gated_edges(strip, params)
    # Keep only the part of the strip that lies inside the work image.
    inside = cv2.warpAffine(np.full((h_w, w_w), 255, np.uint8), m, (length, 2 * r + 1),
                            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    edges = cv2.bitwise_and(edges, inside)
    tr = math.radians(params.prior_theta_deg)
    votes = max(8, int(params.hough_votes_frac * min(h_w, w_w)))
    return hough_candidates(edges, f, width, height, params,
                            theta_range=(0.5 * math.pi - tr, 0.5 * math.pi + tr),
                            offset_uv=origin, rotation_rad=theta - 0.5 * math.pi, votes=votes)


def _close(a: ImageLine, b: ImageLine, width: int, height: int) -> bool:
    dth, drho = line_difference((a.rho_px, a.theta_rad), (b.rho_px, b.theta_rad), width, height)
    return abs(dth) < math.radians(1.0) and abs(drho) < 0.01 * width


def _scale_line(line: ImageLine, k: float, width: int, height: int) -> ImageLine:
    """A working-image line in the image's pixels (working pixel centre u covers image
    pixels [k u, k u + k): its centre is k u + (k - 1) / 2)."""
    half = 0.5 * (k - 1.0)
    c, s = line.normal
    out = ImageLine.from_normal(k * line.rho_px + half * (c + s), line.theta_rad, width, height)
    return out if out is not None else line


def _scale_point(u: float, v: float, k: float) -> tuple[float, float]:
    return k * u + 0.5 * (k - 1.0), k * v + 0.5 * (k - 1.0)


def _scale_detected(d: DetectedLine, k: float, width: int, height: int) -> DetectedLine:
    f = d.fit
    seg = (*_scale_point(f.segment[0], f.segment[1], k),
           *_scale_point(f.segment[2], f.segment[3], k))
    fit = replace(f, line=_scale_line(f.line, k, width, height), width_px=k * f.width_px,
                  residual_px=k * f.residual_px, segment=seg)
    return replace(d, line=_scale_line(d.line, k, width, height), width_px=k * d.width_px,
                   residual_px=k * d.residual_px, fit=fit)


def _scale_object(o: DetectedObject, k: float, width: int, height: int) -> DetectedObject:
    x0, y0 = round(k * o.x), round(k * o.y)
    x1, y1 = min(width, round(k * (o.x + o.w))), min(height, round(k * (o.y + o.h)))
    return replace(o, x=x0, y=y0, w=max(1, x1 - x0), h=max(1, y1 - y0),
                   centre_px=_scale_point(o.centre_px[0], o.centre_px[1], k),
                   along_px=k * o.along_px, across_px=k * o.across_px,
                   offset_px=k * o.offset_px, area_px=round(k * k * o.area_px))


def detect(image_bgr: np.ndarray, params: VisionParams = DEFAULT_PARAMS, *,
           prior: ImageLine | None = None, prior_polarity: int = 0,
           collect: list[RadonMeasure] | None = None,
           judge_features: bool = False,
           log_prior: LogPrior | None = None) -> FrameDetections:
    """Conductor lines and foreign objects in one BGR (or grey) uint8 frame.

    Raises ValueError on an image that is not uint8 H x W (x 3). Thresholds scale with
    the image size; no intrinsics are needed. Images wider than ``max_width_px`` are
    processed at that width (module docstring). ``collect``: a list that receives the
    line-integral candidates' measurements, unscored (in the processed image's pixels;
    for ``train_scorer``). ``prior_polarity`` (+1, -1; 0: any): the tracked line's, for
    the prior's acceptance and for the line the objects are searched along (the best
    of that polarity; none without one). ``judge_features``: at acquisition, the judge's
    features of each candidate even with the judge off (``VisionParams.judge``; for
    ``train_judge``: the confidences stay the hand-written ones). ``log_prior``: at
    acquisition (no ``prior``), what is known from outside the image about where the
    conductor is (``companion.known_line_prior``: the surveyed line seen from the
    estimated pose), as a log-likelihood of a line in this image's pixels; the lines
    above the cut-off are ordered by ``_acquisition_order`` (so the tracker starts on,
    and the objects are searched along, the first); none is dropped, no confidence
    changed. Ignored with a prior (the tracker's gate holds the line then).
    """
    img = np.asarray(image_bgr)
    if (isinstance(image_bgr, np.ndarray) and img.dtype == np.uint8 and img.ndim in (2, 3)
            and img.shape[0] >= 16 and (img.shape[1] > params.max_width_px
                                        or 16 <= img.shape[1] < params.min_width_px)):
        h, w = img.shape[:2]
        target = params.max_width_px if w > params.max_width_px else params.min_width_px
        k = w / target
        small = cv2.resize(img, (target, max(16, round(h / k))),
                           interpolation=cv2.INTER_AREA if k > 1.0 else cv2.INTER_LINEAR)
        if small.ndim == 2 and img.ndim == 3:
            small = small[:, :, None]
        kx = w / small.shape[1]
        small_prior = None
        if prior is not None:
            small_prior = _scale_line(prior, 1.0 / kx, small.shape[1], small.shape[0])
        fine = None
        if prior is None:  # (the painted-band test is for acquisition)
            grey, kf = measuring_image(img, params)
            fine = (grey, kf * kx)
        small_log_prior = None
        if log_prior is not None:
            def small_log_prior(d: DetectedLine) -> float:
                return log_prior(_scale_detected(d, kx, w, h))
        det = _detect(small, params, prior=small_prior, prior_polarity=prior_polarity,
                      collect=collect, fine=fine, judge_features=judge_features,
                      log_prior=small_log_prior)
        fine_w = min(w, params.fine_width_px)
        # A wide best line (a pole, a painted band) and a finer width available: search
        # again there, for a thin wire the downscaling blended into grass or brush.
        trigger = params.fine_trigger_width_frac
        best = _hand_best(det, params) if det.judge_features else (
            det.lines[0] if det.lines else None)
        if (prior is None and collect is None and fine_w > small.shape[1] and best is not None
                and best.width_px > trigger * small.shape[1]):
            finer = detect(img, replace(params, max_width_px=fine_w, fine_width_px=0),
                           judge_features=judge_features, log_prior=log_prior)
            if finer.lines and finer.lines[0].width_px <= trigger * finer.width:
                return finer
        return FrameDetections(
            width=w, height=h,
            lines=tuple(_scale_detected(d, kx, w, h) for d in det.lines),
            objects=tuple(_scale_object(o, kx, w, h) for o in det.objects),
            candidates=tuple(_scale_detected(d, kx, w, h) for d in det.candidates),
            used_prior=det.used_prior, objects_checked=det.objects_checked,
            judge_features=det.judge_features)
    return _detect(image_bgr, params, prior=prior, prior_polarity=prior_polarity,
                   collect=collect, judge_features=judge_features, log_prior=log_prior)


#: A line's log-likelihood from outside the image (``detect``'s ``log_prior``).
LogPrior = Callable[[DetectedLine], float]


def _acquisition_order(lines: list[DetectedLine], log_prior: LogPrior) -> list[DetectedLine]:
    """The lines ordered by log(rank score) + log prior, best first (a stable sort: equal
    keys, e.g. lines the prior cannot place (-inf), keep the image's own order). The
    rank score is the image's own evidence (``judge.rank_key``: confidence and the
    distance from the centre), so the prior re-weighs it as a likelihood would."""
    def key(d: DetectedLine) -> float:
        prior = log_prior(d)
        if not prior > -math.inf:  # -inf or nan: nothing known of it
            return -math.inf
        return math.log(max(d.rank_score, 1e-6)) + prior
    return sorted(lines, key=key, reverse=True)


def _hand_best(det: FrameDetections, params: VisionParams) -> DetectedLine | None:
    """The best line by the hand-written confidences (``judge_features``' first column):
    the one the finer search's trigger looks at, judge or not (the judge was trained
    on the frames that trigger gave)."""
    best, key = None, -math.inf
    for d, x in zip(det.candidates, det.judge_features, strict=True):
        if x[0] >= params.min_confidence:
            k = rank_key(replace(d, confidence=x[0]), det.width, det.height, params)
            if k > key:
                best, key = d, k
    return best


class _GreyRidges:
    """The grey image's ridge maps (``ridges.grey_ridge_strength``) and ridge centre
    pixels (``ridges.ridge_centres``) of one frame, made on first use and shared by the
    ridge search and the line-integral searches."""

    def __init__(self, bgr: np.ndarray, params: VisionParams) -> None:
        self._bgr, self._params = bgr, params

    @functools.cached_property
    def maps(self) -> np.ndarray:
        return grey_ridge_strength(self._bgr, self._params.ridge_sigmas_px)

    @functools.cached_property
    def centres(self) -> tuple[Centres, Centres]:
        p = self._params
        h, w = self._bgr.shape[:2]
        return ridge_centres(self.maps, min(p.ridge_min_strength, p.radon_min_strength),
                             ridge_border(p.ridge_sigmas_px, w, h))


def _radon_scored(work: WorkImage, params: VisionParams, collect: list[RadonMeasure] | None,
                  grey: _GreyRidges) -> list[tuple[float, int, ProfileFit]]:
    """The line-integral candidates (confidence, votes, fit): the learned scorer's
    probability, the fit moved onto its line-integral line. With ``collect`` the measurements
    are appended to it instead, unscored (the scorer's training makes the scorer)."""
    measured = measure_radon(work.bgr, radon_lines(work.bgr, params, grey_maps=grey.maps,
                                                   centres=grey.centres),
                             params, colour=work.colour)
    if params.radon_chroma and work.colour:
        measured += _chroma_measured(work.bgr, params)
    if collect is not None:
        collect.extend(measured)
        return []
    if not measured:
        return []
    p = default_scorer().probability(np.stack([m.features for m in measured]))
    # The scorer's probability alone (it weighs the per-station measurements too): the
    # per-station confidence of lines that neither the Hough nor the ridge search
    # proposed is what the scorer was trained to overrule.
    return [(p_wire, round(m.z), replace(m.fit, line=m.integral.line,
                                          segment=m.integral.segment))
            for m, p_wire in zip(measured, p.tolist(), strict=True)]


def _cross_candidates(work: WorkImage, params: VisionParams, grey: _GreyRidges,
                      taken: list[ImageLine]) -> list[tuple[ImageLine, int]]:
    """The line-integral lines (``radon.radon_lines``) that join a frame's Hough and
    ridge candidates (``radon.diverse_lines``: the strongest in directions those left
    out), as candidates (line, z) to be measured and judged like theirs. Only lines
    whose cross-profile fit is thin (at most ``radon_cross_max_width_px``, at the
    reference width), seen at most stations (``coverage_hi``), over one surface (its
    ``lines.edge_rim`` at most ``radon_cross_max_rim``: the TTPLA wires' are under 0.5,
    a kerb's or a ground seam's several) and supported over the line integral's own
    minimum chord (``radon_min_chord_frac`` of the shorter side) are taken: the search
    is for the faint, thin wire that crosses the frame; a wide band, a border or a short
    stroke (a painted stripe's end, a car's edge) is the other searches' to find or
    not."""
    h, w = work.bgr.shape[:2]
    lines = radon_lines(work.bgr, params, grey_maps=grey.maps, centres=grey.centres,
                        max_peaks=FRAME_PEAKS)
    opts = {"per_direction": params.radon_cross_per_direction,
            "direction_tol_deg": params.radon_cross_direction_tol_deg,
            "same_tol_px": 2.0 * params.scale(w)}
    pool = diverse_lines(lines, taken, w, h, max_lines=3 * params.radon_cross_lines, **opts)
    if not pool:
        return []
    fits = measure_lines(work.bgr, [c[0] for c in pool], params, colour=work.colour,
                         both_polarities=True)
    max_w = params.radon_cross_max_width_px * params.scale(w)
    min_len = params.radon_min_chord_frac * min(w, h)
    grey = grey_f32(work.bgr)
    ok = []
    for cand, pair in zip(pool, zip(fits[0::2], fits[1::2], strict=True), strict=True):
        if any(f is not None and f.width_px <= max_w and f.snr >= params.snr_lo
               and f.coverage >= params.coverage_hi
               and math.dist(f.segment[:2], f.segment[2:]) >= min_len
               and edge_rim(grey, f) <= params.radon_cross_max_rim for f in pair):
            ok.append(cand)
    more = diverse_lines(ok, taken, w, h, max_lines=params.radon_cross_lines, **opts)
    return [(ln, round(z)) for ln, z, _, _ in more]


def _chroma_measured(bgr: np.ndarray, params: VisionParams) -> list[RadonMeasure]:
    """The chroma plane's dark line-integral candidates (``radon.chroma_lines``),
    measured like the grey ones but on the chroma plane (where they were found: their
    luminance contrast may be nil), the dark ones only. Each fit then takes the core's
    and flanks' colours from the image itself (the shadow test's: a line found in chroma
    has not its ground's chromaticity, which that test confirms on the real colours)."""
    plane, lines = chroma_lines(bgr, params)
    if not lines:
        return []
    planes = cv2.merge([plane, plane, plane])
    measured = [m for m in measure_radon(planes, lines, params, colour=False)
                if m.fit.polarity < 0]
    if not measured:
        return []
    real = measure_lines(bgr, [m.fit.line for m in measured], params, both_polarities=True)
    out = []
    for m, bright, dark in zip(measured, real[0::2], real[1::2], strict=True):
        # A line that grey shows plainly as a bright ridge was the grey searches' to find
        # or reject (a painted band, a kerb's lip): the chroma plane is for a conductor
        # grey barely shows, not a second try at theirs.
        if (bright is not None and bright.snr >= params.snr_hi
                and bright.coverage >= params.coverage_hi):
            continue
        # The image's own colours of the line, in the polarity its luminance shows.
        grey_fit = max((f for f in (bright, dark) if f is not None),
                       key=lambda f: f.contrast, default=None)
        nan = (math.nan, math.nan, math.nan)
        fit = replace(m.fit, core_bgr=grey_fit.core_bgr if grey_fit else nan,
                      flank_bgr=grey_fit.flank_bgr if grey_fit else nan, plane="chroma")
        out.append(replace(m, fit=fit))
    return out


def _chroma_prior(work: WorkImage, prior: ImageLine, prior_polarity: int,
                  params: VisionParams) -> list[DetectedLine] | None:
    """A dark prior (or one of any polarity) that the grey image does not confirm,
    measured on the chroma plane (``radon.chroma_plane``) as a dark line: the line the
    acquisition found there (a grey conductor over coloured ground, whose luminance
    contrast may be nil) is tracked there, not lost on grey every frame and found again
    by the next acquisition. A cast shadow keeps the ground's chroma and is no such
    line. Taken at ``prior_accept_confidence`` before the strip's Hough search on
    grey, else at ``min_confidence`` where that finds nothing (as the grey prior itself
    is). None: not a colour image, off (``prior_chroma``), a bright prior, or no dark
    line there."""
    if not (params.prior_chroma and work.colour and prior_polarity <= 0):
        return None
    plane = chroma_plane(work.bgr, params.radon_chroma_floor)
    scored = score_lines(cv2.merge([plane, plane, plane]), [(prior, 0)], params,
                         colour=False, paint_test=False)
    best = next((d for d in scored if d.polarity < 0), None)
    if best is None:
        return None
    return [replace(best, fit=replace(best.fit, plane="chroma"))]


def _detect(image_bgr: np.ndarray, params: VisionParams, *, prior: ImageLine | None,
            prior_polarity: int = 0,
            collect: list[RadonMeasure] | None = None,
            fine: tuple[np.ndarray, float] | None = None,
            judge_features: bool = False,
            log_prior: LogPrior | None = None) -> FrameDetections:
    """``fine``: the painted-band test's grey image and its size over image_bgr's (the
    image as given when image_bgr is its downscaled copy; image_bgr's own if None). The
    test is for acquisition: a tracked line (a prior given) was judged when acquired."""
    work = prepare(image_bgr, params)
    h, w = work.bgr.shape[:2]
    scored: list[DetectedLine] = []
    used_prior = False
    radon_fits: set[int] = set()  # (the line-integral candidates' fits)
    if prior is not None:
        # First the prior alone: its cross-profile fit searches +-profile_half_range_px
        # around it and refits the line. A confident fit is the tracked conductor.
        scored = score_lines(work.bgr, [(prior, 0)], params, colour=work.colour,
                             paint_test=False, refit=True)
        used_prior = True
        if not scored or scored[0].confidence < params.prior_accept_confidence or (
                prior_polarity and (not scored[0].shows(prior_polarity)
                                    or scored[0].shadow_score > 0.5)):
            # (Not where grey shows a confident line of the other polarity on the
            # prior: a bright conductor is a dark chroma line too, and a dark track
            # must not take it there.)
            other = bool(scored) and scored[0].confidence >= params.prior_accept_confidence
            chroma = None if other else _chroma_prior(work, prior, prior_polarity, params)
            if chroma is not None and chroma[0].confidence >= params.prior_accept_confidence:
                scored = chroma
            else:
                cands = _strip_candidates(work, prior, w, h, params)
                # The prior itself too, unless a strip candidate already lies on it.
                if not any(_close(c, prior, w, h) for c, _ in cands):
                    cands.append((prior, 0))
                scored = score_lines(work.bgr, cands, params, colour=work.colour,
                                     paint_test=False, refit=True)
                # Nothing on grey: the chroma plane's fit, as the prior itself would be
                # taken on grey after the strip's search (at min_confidence).
                if chroma is not None and not any(
                        d.confidence >= params.min_confidence
                        and d.shows(prior_polarity) for d in scored):
                    scored = chroma
        if not any(d.confidence >= params.min_confidence and d.shows(prior_polarity)
                   for d in scored):
            scored, used_prior = [], False
    if not scored:
        edges = gated_edges(work.grey_blur, params)
        cands = hough_candidates(edges, work.factor, w, h, params)
        # (Where the ridge search follows, this scoring only decides whether it takes
        # the colour planes: the painted-band test waits for the final one.)
        scored = score_lines(work.bgr, cands, params, colour=work.colour, fine=fine,
                             paint_test=prior is None and not params.ridge_candidates)
        # The ridge search costs several Hough searches: it is for acquisition (no
        # prior). A tracker whose line failed this frame (a prior was given) keeps the
        # Hough's answer; once it declares the line lost it passes no prior.
        if params.ridge_candidates and prior is None:
            # The colour planes where the grey Hough found nothing: a white wire over a
            # yellow field barely differs from it in grey but stands out in blue.
            found = bool(scored) and scored[0].confidence >= params.min_confidence
            colour_planes = params.ridge_colour_planes and work.colour and not found
            grey = _GreyRidges(work.bgr, params)
            cands += ridge_candidates(work.bgr, params, colour_planes=colour_planes,
                                      grey_maps=None if colour_planes else grey.maps,
                                      centres=None if colour_planes else grey.centres)
            scored = score_lines(work.bgr, cands, params, colour=work.colour, fine=fine)
            found = bool(scored) and scored[0].confidence >= params.min_confidence
            # A line found: the line integral's strong thin lines in directions the
            # other searches' candidates left out join them (``_cross_candidates``).
            if found and params.radon_candidates and params.radon_cross_lines:
                more = _cross_candidates(work, params, grey,
                                         [c for c, _ in cands] + [d.line for d in scored])
                if more:
                    cands += more
                    scored = score_lines(work.bgr, cands, params, colour=work.colour,
                                         fine=fine)
            # Still nothing: a faint wire is found by its line integral (``radon``),
            # judged by the learned scorer (``scorer``).
            if params.radon_candidates and not found:
                extra = _radon_scored(work, params, collect, grey)
                radon_fits = {id(f) for _, _, f in extra}
                scored = score_lines(work.bgr, cands, params, colour=work.colour,
                                     extra=extra, fine=fine)
    judged: tuple[tuple[float, ...], ...] = ()
    if prior is None and (params.judge or judge_features):
        radon = [id(d.fit) in radon_fits for d in scored]
        if params.judge:
            # Acquisition: the learned judge vetoes candidates (``judge``).
            scored, x = judge_lines(work.bgr, scored, params, radon=radon, fine=fine)
        else:
            x = features(work.bgr, scored, params, radon=radon, fine=fine)
        judged = tuple(tuple(r) for r in x.tolist())
    above = [d for d in scored if d.confidence >= params.min_confidence]
    if prior is None and log_prior is not None:
        above = _acquisition_order(above, log_prior)
    lines = tuple(above[: params.max_lines])
    if prior is None and lines:
        # Acquisition: a reported conductor ends where its own evidence ends, not at the
        # last station that passed (``profiles.conductor_extent``; a tracked line's
        # segment is not looked at, and the judge's features were the fit's own).
        grey_f = grey_f32(work.bgr)
        ends = {id(d): replace(d, fit=replace(d.fit, segment=conductor_extent(
            grey_f, d.fit, params))) for d in lines}
        lines = tuple(ends[id(d)] for d in lines)
        scored = [ends.get(id(d), d) for d in scored]
    objects: tuple[DetectedObject, ...] = ()
    checked = False
    # Objects along the conductor: with a prior polarity, the best line of it (a line the
    # tracker will not take is not its conductor: none, and the frame is not checked).
    # A line measured in chroma has no luminance polarity to model the wire's columns
    # with: the frame is not checked rather than scanned with a wrong one. One whose
    # polarity changes along it (``ProfileFit.mixed``) is modelled with either (0).
    best = next((d for d in lines if d.shows(prior_polarity)), None)
    if best is not None and best.fit.plane != "grey":
        best = None
    if params.objects and best is not None:
        ridge = LineRidge(line=best.line, polarity=0 if best.fit.mixed > 0.0 else best.polarity,
                          width_px=best.width_px, core_bgr=best.fit.core_bgr)
        scan = detect_objects(work.small_bgr, work.factor, (w, h), ridge, params)
        objects, checked = scan.objects, scan.checked
    return FrameDetections(width=w, height=h, lines=lines, objects=objects,
                           candidates=tuple(scored), used_prior=used_prior,
                           objects_checked=checked, judge_features=judged)
