"""Conductor lines: Hough candidates, cross-profile scoring, confidence and ranking.

Candidates (the paper's section 4.4 pipeline, on the work image, i.e. the frame
downscaled by an integer factor to about ``VisionParams.work_width_px``): grayscale,
Gaussian blur, Canny edges, standard Hough transform. Before the Hough, the Canny
edges are gated by a thin-ridge map (white and black morphological top-hat): only
edges with a thin ridge next to them survive, i.e. the two close parallel edges of a
wire. This discards most texture and every isolated step edge, and makes the Hough
cheap. Hough peaks are grouped (the two edges of one wire are one conductor).

Scoring: ``profiles.measure_lines`` refines each candidate on the full-resolution
image and measures its cross profile. The confidence in [0, 1] is a product of
saturating terms:

- ridge signal-to-noise (contrast against both sides over the flank noise),
- coverage (the ridge is present along the whole visible line: wires span the frame),
- straightness (RMS of the ridge centres about the fitted line),
- thinness (a core as wide as the widest width searched is a band, not a wire),
- not a texture: a ridge with at least ``texture_min_ridges`` ridges like it beside
  it, on both sides, in its cross profile (shingles, furrows, crop rows) is penalised;
  where several lines compete this is measured again along each fitted line,
- not a gap: a bright band between two parallel dark lines (the sky between two dark
  wires) is penalised, and is neither reported nor a shadow's caster,
- not a shadow: a DARK line whose colour is its background's darkened by the same
  factor in every channel (chromaticity kept) is a cast shadow; the conductor is
  grey metal whose colour differs from the ground's. The shadow stays in
  ``candidates`` with ``shadow_score`` near 1 and a low confidence; it is not reported
  as a line. On grayscale input this test is off (score 0).
- not paint (``paint``; at acquisition, no prior: a tracked line was judged when
  acquired): a line whose core is yellow and yellower than the ground beside it
  (yellow paint over tinted asphalt) is penalised, and a bright band whose cross
  profile is a plateau (two sharp edges a constant width apart, a flat top: a resolved
  road marking 10-15 cm wide, where a wire of 1-3 cm is an unresolved peak).
- not an edge (``edge_rim``; at acquisition): a wire lies over one surface, so the
  ground a few widths out on its two sides is alike; a line whose two sides differ by
  several times its own contrast (``rim_lo``..``rim_hi``) is the border of two
  surfaces (a roof's parapet, a kerb) that the ridge filters took for a ridge.
- parallel: lines not parallel to the best one are penalised (the conductors of one
  span are nearly parallel).
- shadow partner: a DARK line parallel to a confident BRIGHT one is penalised
  (``shadow_partner_factor``): a cast shadow is always dark, and the conductors of one
  span are the same cable, so they share their polarity. This catches the shadows the
  colour test misses (on a field edge, in low light, on grayscale input). Neither a
  caster nor such a bright line counts when under ``explain_min_ratio`` of the
  confidence of the line it would explain away (a faint bright band does not make
  strong dark wires against the sky its shadows).

- width: a line much narrower or wider than the best one (ratio outside
  ``width_ratio_lo``..1/``width_ratio_lo``) is penalised: the conductors of one span
  are one cable at about one distance from a downward camera. The widths compared are
  footprints (``footprint_px``: the whole cross-section that stands out of the ground,
  a lit cylinder's bright core and its shaded limb together), and a core much wider
  than the best's (a band, or a line a little off a conductor whose cross profiles
  smear it); a narrower core alone is not: a shaded conductor's core is its highlight,
  1-2 px of a 5 px wire, as narrow as a border's rim beside it.

Each Hough candidate is measured twice, as a bright and as a dark ridge, so that a
conductor and its shadow a few pixels apart are both measured.

Ranking: confidence (capped at ``rank_confidence_cap``: above it a line is a conductor
either way) minus ``centre_weight`` times the line's distance from the image centre
over the half diagonal. With two confident conductors the one under the vehicle
(nearest the image centre) ranks first; the tracker then keeps whichever it tracks.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from companion.vision.imageline import (
    ImageLine,
    angle_difference_rad,
    centred_form,
    from_centred,
    line_difference,
)
from companion.vision.paint import (
    band_width_frac,
    marking_score,
    measuring_image,
    plateau_ratios,
    yellow_score,
)
from companion.vision.params import VisionParams
from companion.vision.profiles import ProfileFit, measure_lines
from companion.vision.radon import chroma_plane


@dataclass(frozen=True)
class DetectedLine:
    """A conductor candidate in the image, with its measurements and confidence.

    Pixel coordinates as ``ImageLine``; ``width_px`` and ``contrast`` (grey levels)
    from the cross profile; ``polarity`` +1 brighter than the ground, -1 darker.
    """

    line: ImageLine
    confidence: float
    rank_score: float
    polarity: int
    width_px: float
    contrast: float
    snr: float
    coverage: float
    residual_px: float
    shadow_score: float
    votes: int
    fit: ProfileFit

    @property
    def x1(self) -> float:
        return self.line.x1

    @property
    def y1(self) -> float:
        return self.line.y1

    @property
    def x2(self) -> float:
        return self.line.x2

    @property
    def y2(self) -> float:
        return self.line.y2

    @property
    def rho_px(self) -> float:
        return self.line.rho_px

    @property
    def theta_rad(self) -> float:
        return self.line.theta_rad

    @property
    def angle_rad(self) -> float:
        return self.line.angle_rad

    @property
    def segment(self) -> tuple[float, float, float, float]:
        """The part of the line the ridge was found on (u1, v1, u2, v2)."""
        return self.fit.segment

    def shows(self, polarity: int) -> bool:
        """Whether the line is of that polarity (0: any): a ridge whose polarity changes
        along it (``ProfileFit.mixed``) is of both."""
        return polarity == 0 or self.polarity == polarity or self.fit.mixed > 0.0

    def to_dict(self) -> dict:
        """The CLI's JSON: the supported segment (a wire ending at a pole in view ends
        there) and the confidence."""
        x1, y1, x2, y2 = self.fit.segment
        return {"x1": x1, "y1": y1, "x2": x2, "y2": y2, "confidence": self.confidence}


@dataclass(frozen=True)
class WorkImage:
    """The frame prepared once: full-resolution BGR, the downscaled work image, and
    (on first use: a tracked frame whose prior is confirmed runs no Hough and never
    needs it) the grey, blurred work image."""

    bgr: np.ndarray
    small_bgr: np.ndarray  # work resolution
    factor: int
    colour: bool
    blur_ksize: int

    @functools.cached_property
    def grey_blur(self) -> np.ndarray:
        """Work resolution, grey, blurred (the Hough's input)."""
        grey = cv2.cvtColor(self.small_bgr, cv2.COLOR_BGR2GRAY)
        k = self.blur_ksize
        return cv2.GaussianBlur(grey, (k, k), 0) if k > 1 else grey


def prepare(image_bgr: np.ndarray, params: VisionParams) -> WorkImage:
    """Validate the frame and build the work image (downscale)."""
    img = np.asarray(image_bgr)
    if not isinstance(image_bgr, np.ndarray) or img.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 numpy array, got "
                         f"{getattr(img, 'dtype', type(image_bgr))}")
    colour = True
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        colour = False
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
        colour = False
    elif not (img.ndim == 3 and img.shape[2] == 3):
        raise ValueError(f"image must be H x W (grey) or H x W x 3 (BGR), got shape {img.shape}")
    h, w = img.shape[:2]
    if h < 16 or w < 16:
        raise ValueError(f"image must be at least 16 x 16 px, got {w} x {h}")
    f = params.downscale(w)
    small = img if f == 1 else cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA)
    return WorkImage(bgr=np.ascontiguousarray(img), small_bgr=small, factor=f, colour=colour,
                     blur_ksize=params.blur_ksize)


def ridge_map(grey: np.ndarray, kernel_px: int) -> np.ndarray:
    """Thin-ridge strength: max of the white and black top-hat (uint8)."""
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel_px, kernel_px))
    return cv2.max(cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, k),
                   cv2.morphologyEx(grey, cv2.MORPH_BLACKHAT, k))


def gated_edges(grey: np.ndarray, params: VisionParams) -> np.ndarray:
    """Canny edges next to a thin ridge (the two edges of a wire), uint8 0/255."""
    ridge = ridge_map(grey, params.ridge_kernel_px)
    mean, std = cv2.meanStdDev(ridge)
    thr = max(params.ridge_min_grey, float(mean[0, 0] + params.ridge_k_std * std[0, 0]))
    _, mask = cv2.threshold(ridge, thr, 255, cv2.THRESH_BINARY)
    # Canny's gradient on a 3x3 Sobel is about twice the step in grey levels once blurred.
    edges = cv2.Canny(grey, thr, 2.0 * thr, L2gradient=False)
    near = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
    return cv2.bitwise_and(edges, near)


def hough_candidates(edges: np.ndarray, factor: int, width: int, height: int,
                     params: VisionParams, *, theta_range: tuple[float, float] | None = None,
                     offset_uv: tuple[float, float] = (0.0, 0.0),
                     rotation_rad: float = 0.0,
                     votes: int | None = None) -> list[tuple[ImageLine, int]]:
    """Standard Hough on the work-image edges; peaks grouped; lines in full-res pixels.

    ``theta_range`` limits the Hough's normal angles (radians, within [0, pi]).
    ``offset_uv``/``rotation_rad`` map a rectified strip's coordinates back to the
    work image: p_work = R(rotation) @ p_strip + offset.
    """
    h_w, w_w = edges.shape[:2]
    if votes is None:
        votes = max(8, int(params.hough_votes_frac * min(h_w, w_w)))
    step = math.radians(params.hough_theta_deg)
    if theta_range is None:
        res = cv2.HoughLinesWithAccumulator(edges, 1, step, votes)
    else:
        res = cv2.HoughLinesWithAccumulator(edges, 1, step, votes, min_theta=theta_range[0],
                                            max_theta=theta_range[1])
    if res is None:
        return []
    peaks = res.reshape(-1, 3)[: params.max_hough_peaks]
    # Work pixel centre (i, j) covers full-res pixels [f i, f i + f): centre f i + (f-1)/2.
    f = float(factor)
    half = 0.5 * (f - 1.0)
    groups: list[list[float]] = []  # [sum_w, sum_w*rho_c, sum_w*theta, ref_rho, ref_theta, votes]
    for rho_s, theta_s, n in peaks.tolist():
        # Back to the work image: normal rotates, rho shifts by the offset.
        theta_w = theta_s + rotation_rad
        rho_w = rho_s + offset_uv[0] * math.cos(theta_w) + offset_uv[1] * math.sin(theta_w)
        # Work -> full resolution: u_full = f u_work + half.
        rho = f * rho_w + half * (math.cos(theta_w) + math.sin(theta_w))
        line = (rho, theta_w)
        for g in groups:
            dth, drho = line_difference((g[3], g[4]), line, width, height)
            if abs(dth) <= math.radians(3.0) and abs(drho) <= max(4.0 * f, 0.03 * width):
                rc, tc = centred_form(g[3], g[4], width, height)
                g[0] += n
                g[1] += n * (rc + drho)
                g[2] += n * (tc + dth)
                g[5] += n
                break
        else:
            rc, tc = centred_form(rho, theta_w, width, height)
            groups.append([float(n), n * rc, n * tc, rho, theta_w, float(n)])
        if len(groups) >= params.max_candidates:
            break
    out = []
    for g in groups:
        rho, theta = from_centred(g[1] / g[0], g[2] / g[0], width, height)
        ln = ImageLine.from_normal(rho, theta, width, height)
        if ln is not None:
            out.append((ln, int(g[5])))
    return out


def _ramp(x: float, lo: float, hi: float) -> float:
    if hi == lo:
        return 1.0 if x >= hi else 0.0
    return min(1.0, max(0.0, (x - lo) / (hi - lo)))


def shadow_score(fit: ProfileFit, params: VisionParams) -> float:
    """1 for a dark line with the background's chromaticity (a cast shadow), else ~0
    (0 for a ridge brighter than the ground over some of its length: ``fit.mixed``)."""
    if fit.polarity > 0 or fit.mixed > 0.0:
        return 0.0
    core, flank = fit.core_bgr, fit.flank_bgr  # (plain arithmetic: every tracked frame)
    if not all(math.isfinite(v) for v in (*core, *flank)):
        return 0.0
    # Channels near black carry little chromaticity (and sensor noise clipped at 0
    # biases them): judge on the channels at least 0.6 times as bright as the brightest.
    floor = max(8.0, 0.6 * max(flank))
    ratio = [(c + 0.5) / (f + 0.5) for c, f in zip(core, flank, strict=True) if f >= floor]
    if len(ratio) < 2:
        return 0.0
    mean = sum(ratio) / len(ratio)
    if mean > params.shadow_max_ratio:
        return 0.0
    spread = (max(ratio) - min(ratio)) / max(mean, 1e-6)
    return 1.0 - _ramp(spread, params.shadow_spread_lo, params.shadow_spread_hi)


def paint_score(fit: ProfileFit) -> float:
    """1 for a line more saturated in colour than the ground on both sides of it (a
    yellow road marking), else down to 0. A conductor is bare metal or black
    insulation: seen over any ground, its core is the ground's colour blended towards
    grey, never more saturated than it."""
    core, flank = fit.core_bgr, fit.flank_bgr  # (plain arithmetic: every tracked frame)
    if not all(math.isfinite(v) for v in (*core, *flank)):
        return 0.0

    def sat(c: tuple[float, float, float]) -> float:  # HSV saturation (max - min) / max
        hi = max(c)
        return float((hi - min(c)) / max(float(hi), 8.0))

    return _ramp(sat(core) - sat(flank), 0.08, 0.2)


def score_fit(fit: ProfileFit, width: int, params: VisionParams, *,
              yellow: bool = True) -> tuple[float, float]:
    """(confidence before the shadow, parallelism and width terms, shadow score) of a
    measured candidate."""
    sc = params.scale(width)
    snr = _ramp(fit.snr, params.snr_lo, params.snr_hi)
    cov = _ramp(fit.coverage, params.coverage_lo, params.coverage_hi)
    straight = 1.0 - _ramp(fit.residual_px, params.residual_hi_px * sc,
                           params.residual_lo_px * sc)
    max_w = max(3, round(params.profile_max_width_px * sc))
    thin = 1.0 if fit.width_px < max_w else 0.3
    shadow = shadow_score(fit, params)
    paint = paint_score(fit)
    if yellow:  # (acquisition: a tracked line was judged when acquired)
        paint = max(paint, yellow_score(fit.core_bgr, fit.flank_bgr, params))
    conf = snr * cov * (0.3 + 0.7 * straight) * thin * (1.0 - params.paint_penalty * paint)
    # A ridge among several like it on both sides is a texture of parallel lines
    # (shingles, furrows, crop rows), not a wire over the ground.
    if fit.texture >= params.texture_min_ridges:
        conf *= params.texture_factor
    return conf, shadow


def _is_gap(d: ProfileFit, kept: list[tuple[float, float, int, ProfileFit]],
            params: VisionParams, sc: float) -> bool:
    """Whether d lies between two lines of the other polarity, parallel to it, one on
    each side within its half width plus a few pixels, each with some confidence of
    its own (before the parallelism terms)."""
    x1, y1, x2, y2 = d.segment
    mx, my = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    reach = 0.5 * d.width_px + max(3.0 * sc, d.width_px)
    tol = math.radians(3.0)
    sides = set()
    for conf, _, _, o in kept:
        if (o is d or o.polarity == d.polarity or conf < 0.5 * params.min_confidence
                or abs(angle_difference_rad(o.line.angle_rad, d.line.angle_rad)) > tol):
            continue
        off = d.line.signed_distance_px(*_foot(o.line, mx, my))
        if 0.5 * d.width_px * 0.5 <= abs(off) <= reach:
            sides.add(off > 0)
    return len(sides) == 2


def _in_band(d: ProfileFit, kept: list[tuple[float, float, int, ProfileFit]],
             params: VisionParams) -> bool:
    """Whether d runs down the middle of a band of the other polarity at least three
    times its width, parallel to it and measured along most of the line (``coverage_lo``),
    whatever that band's own confidence: the asphalt between the two stripes of a double
    road marking is a thin dark ridge whose flanks are the paint, and the band (the
    double stripe, a painted test's reject) is what was there. A wire over such a band
    lies on it along its whole length only where it runs exactly down a marking."""
    x1, y1, x2, y2 = d.segment
    mx, my = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    tol = math.radians(3.0)
    for _, _, _, b in kept:
        if (b is d or b.polarity == d.polarity or b.width_px < 3.0 * d.width_px
                or b.coverage < params.coverage_lo
                or abs(angle_difference_rad(b.line.angle_rad, d.line.angle_rad)) > tol):
            continue
        if abs(b.line.signed_distance_px(mx, my)) <= 0.25 * b.width_px:
            return True
    return False


def _between_stripes(grey: np.ndarray, d: ProfileFit, sc: float) -> bool:
    """Whether the dark ridge d is the ground between two bright stripes (a double road
    marking): its median cross profile rises, on each side, to a bright band that ends
    within five of d's widths (of at least 2 px at the 320 px reference, ``sc`` its
    scale: the fit's core is the gap's darkest part, narrower than the gap) and a
    pixel, beyond which the ground comes back to within a third of that rise of d's own
    level for twice the band's width (the asphalt between the stripes is the asphalt
    beyond them). A dark wire over one ground has that ground on both sides as far out
    as the profile reaches; one along a single stripe or kerb has it on one side at
    least; the middle one of a bundle of dark wires against the sky has its neighbours
    beyond the bright gaps, then the sky again."""
    if d.polarity >= 0 or d.mixed > 0.0:
        return False
    w = max(1.0, d.width_px)
    reach = 0.5 * w + 5.0 * max(w, 2.0 * sc) + 1.0
    offs = np.arange(-4.0 * reach, 4.0 * reach + 1e-9, 0.5)
    v = _across(grey, d, offs, 24)
    if v is None:
        return False
    p = np.median(v, axis=0)
    core = float(p[np.abs(offs) <= 0.5 * w + 0.25].mean())
    for side in (-1.0, 1.0):
        o = side * offs
        near = np.flatnonzero((o > 0.5 * w) & (o <= reach))
        peak = int(near[np.argmax(p[near])])
        rise = float(p[peak]) - core
        if rise < max(10.0, 0.5 * d.contrast):
            return False
        # The band's far edge (where it falls below half its rise), within the reach;
        # beyond it, for twice the band's width, the ground: d's own level for a
        # marking's gap, not the next conductor of a bundle of dark wires against the
        # sky (whose bright gaps would be the "stripes": the sky comes back after it).
        falls = np.flatnonzero((o > o[peak]) & (p < core + 0.5 * rise))
        if not falls.size:
            return False
        edge = float(o[falls].min())
        band = edge - 0.5 * w
        out = (o > edge + 1.0) & (o <= edge + 1.0 + 2.0 * band)
        if edge > reach or not out.any() or float(np.median(p[out])) - core > rise / 3.0:
            return False
    return True


def _foot(line: ImageLine, x: float, y: float) -> tuple[float, float]:
    """The point of line nearest (x, y)."""
    s = line.signed_distance_px(x, y)
    c, n = line.normal
    return x - s * c, y - s * n


def _texture_on_fitted_lines(bgr: np.ndarray, scored: list[tuple[float, float, int, ProfileFit]],
                             params: VisionParams,
                             colour: bool) -> list[tuple[float, float, int, ProfileFit]]:
    """Where several lines compete (at least two of min_confidence), the texture test
    again on each one's fitted line: a candidate a little off the direction of a
    texture of parallel lines (shingles) is fitted onto one of them, but its cross
    profiles, measured along the candidate, did not show the others beside it."""
    idx = [i for i, c in enumerate(scored) if c[0] >= params.min_confidence
           and c[3].texture < params.texture_min_ridges]
    if len([c for c in scored if c[0] >= params.min_confidence]) < 2 or not idx:
        return scored
    again = measure_lines(bgr, [scored[i][3].line for i in idx], params, colour=colour,
                          both_polarities=True)
    out = list(scored)
    for j, i in enumerate(idx):
        conf, shadow, votes, fit = scored[i]
        refit = again[2 * j + (0 if fit.polarity > 0 else 1)]
        if refit is not None and refit.texture >= params.texture_min_ridges:
            out[i] = (conf * params.texture_factor, shadow, votes, fit)
    out.sort(key=lambda c: -c[0])
    return out


def _paint_test(bgr: np.ndarray, scored: list[tuple[float, float, int, ProfileFit]],
                params: VisionParams, fine: tuple[np.ndarray, float] | None,
                ) -> list[tuple[float, float, int, ProfileFit]]:
    """The bright candidates that could matter (half min_confidence) judged for paint
    (``paint``): a plateau-topped band is a road marking, not a wire."""
    idx = [i for i, c in enumerate(scored) if c[3].polarity > 0 and c[0] > 0.0
           and c[0] >= 0.5 * params.min_confidence]
    if not idx or params.marking_penalty <= 0.0:
        return scored
    grey, k = fine if fine is not None else measuring_image(bgr, params)
    segs = np.array([scored[i][3].segment for i in idx], np.float64) * k
    half = max(8.0, params.marking_half_range_px * grey.shape[1] / params.marking_width_px)
    ratios = plateau_ratios(grey, segs, half_range_px=half)
    out = list(scored)
    w = bgr.shape[1]
    for i, (r, fwhm) in zip(idx, ratios.tolist(), strict=True):
        conf, shadow, votes, fit = out[i]
        paint = marking_score(r, band_width_frac(fwhm, grey.shape[1], fit.width_px, w),
                              params)
        if paint > 0.0:
            # Paint lies on one road: a band of one colour all along while the ground
            # on both its sides changes (asphalt, a kerb, a lawn, a tree) is above it.
            side, core = surface_changes(bgr, fit)
            paint *= 1.0 - (_ramp(side, params.marking_cross_side_lo,
                                  params.marking_cross_side_hi)
                            * _ramp(side / max(core, 2.0), params.marking_cross_ratio_lo,
                                    params.marking_cross_ratio_hi))
        out[i] = (conf * (1.0 - params.marking_penalty * paint), shadow, votes, fit)
    return out


def _lab(bgr: np.ndarray) -> np.ndarray:
    """CIELAB (float32) as OpenCV gives it for 0..1 BGR: L* 0..100, a* and b* about
    -127..127."""
    return cv2.cvtColor(bgr.astype(np.float32) * (1.0 / 255.0), cv2.COLOR_BGR2Lab)


def surface_changes(bgr: np.ndarray, fit: ProfileFit,
                    stations: int = 32) -> tuple[float, float]:
    """How much the ground beside a ridge changes along it, and how much its core does:
    (the smaller of its two sides', its core's) median, over ``stations`` along the
    fitted segment, of the CIELAB distance from the median station (``_lab`` of the
    samples, L* scaled by 2.55 to grey levels). A side: a band max(2, w) px wide from
    max(1, w/2) + 1 px beyond the ridge's edge; the core: its middle half. A marking
    on one road or a wire over one field: a few levels each; a cable over a car park's
    asphalt, kerbs and lawns: tens on both sides and a few in its core."""
    w = max(1.0, fit.width_px)
    d0 = 0.5 * w + max(1.0, 0.5 * w) + 1.0
    side = d0 + np.linspace(0.0, max(2.0, w), 4)
    core = np.linspace(-0.25 * w, 0.25 * w, 3)
    v = _across(bgr, fit, np.concatenate([-side, side, core]), stations)
    if v is None:
        return 0.0, 0.0
    v = _lab(v) * np.array([2.55, 1.0, 1.0], np.float32)  # (the samples only: cheap)

    def spread(c: np.ndarray) -> float:
        return float(np.median(np.linalg.norm(c - np.median(c, axis=0), axis=1)))

    return (min(spread(v[:, :4].mean(axis=1)), spread(v[:, 4:8].mean(axis=1))),
            spread(v[:, 8:].mean(axis=1)))


def grey_f32(bgr: np.ndarray) -> np.ndarray:
    """The luminance of a BGR (or one-channel) image as float32 grey levels."""
    return (cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if bgr.ndim == 3 and bgr.shape[2] == 3
            else bgr.reshape(bgr.shape[:2])).astype(np.float32)


def _across(plane: np.ndarray, fit: ProfileFit, offsets_px: np.ndarray,
            stations: int) -> np.ndarray | None:
    """``plane`` sampled at ``stations`` points along the fitted segment (5 %..95 % of
    it) and ``offsets_px`` across it (along its normal): (stations, offsets[, channels]);
    None for a segment under 2 px."""
    x1, y1, x2, y2 = fit.segment
    length = math.hypot(x2 - x1, y2 - y1)
    if length < 2.0:
        return None
    nx, ny = -(y2 - y1) / length, (x2 - x1) / length
    t = np.linspace(0.05, 0.95, stations)[:, None]
    xs = (x1 + t * (x2 - x1) + offsets_px[None, :] * nx).astype(np.float32)
    ys = (y1 + t * (y2 - y1) + offsets_px[None, :] * ny).astype(np.float32)
    return cv2.remap(plane, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def edge_rim(grey: np.ndarray, fit: ProfileFit, stations: int = 24) -> float:
    """|left - right| flank difference over the ridge contrast (medians over stations
    along the fitted segment), the flanks 0.5 w + max(2, w) .. + max(3, w) px out from
    the centre (w the ridge width): ~0 for a wire over one surface, several for a line
    along the border of two (a roof's parapet, a kerb, a painted band's edge)."""
    w = max(1.0, fit.width_px)
    flank = 0.5 * w + max(2.0, w) + np.arange(1, 1 + max(3, round(w)), dtype=np.float64)
    core = np.linspace(-0.25 * w, 0.25 * w, 3)
    v = _across(grey, fit, np.concatenate([core, -flank, flank]), stations)
    if v is None:
        return 0.0
    nf = len(flank)
    c, left, right = v[:, :3].mean(1), v[:, 3:3 + nf].mean(1), v[:, 3 + nf:].mean(1)
    bright, dark = np.minimum(c - left, c - right), np.minimum(left - c, right - c)
    # (A mixed ridge, ``fit.mixed``: each station's own polarity.)
    ridge = (np.maximum(bright, dark) if fit.mixed > 0.0
             else bright if fit.polarity > 0 else dark)
    return float(np.median(np.abs(left - right)) / max(float(np.median(ridge)), 1.0))


def footprint_px(plane: np.ndarray, fit: ProfileFit, params: VisionParams,
                 stations: int = 24) -> float:
    """Width of the line's whole cross-section (px): on the median cross profile along
    the fitted segment (half-pixel steps out to the profile fit's half range), the run
    of samples about the centre that differ from the ground (the median of the outer
    quarter of the range on each side) by at least ``footprint_frac`` of the centre's
    contrast, of either sign: a lit cylinder's highlight and its shaded limb are one
    conductor. 0 where the centre does not stand out with the fit's polarity."""
    half = max(6.0, params.profile_half_range_px * params.scale(plane.shape[1]))
    off = np.arange(-2.0 * round(half), 2.0 * round(half) + 1.0) * 0.5
    v = _across(plane, fit, off, stations)
    if v is None:
        return 0.0
    p = np.median(v, axis=0)
    c_i = len(off) // 2
    outer = np.abs(off) >= 0.75 * off[-1]
    ground = float(np.median(p[outer]))
    contrast = fit.polarity * (float(p[c_i]) - ground)
    if contrast <= 0.0:
        return 0.0
    dev = p - ground
    out = np.abs(dev) >= params.footprint_frac * contrast
    # (The highlight's edge to the shaded limb crosses the ground level within a
    # pixel: such a crossing, a sign change, does not end the run.)
    lo = c_i
    while lo > 0 and (out[lo - 1] or _crossing(dev, out, lo, -1)):
        lo -= 1
    hi = c_i
    while hi < len(off) - 1 and (out[hi + 1] or _crossing(dev, out, hi, 1)):
        hi += 1
    return 0.5 * (hi - lo + 1)


def _crossing(dev: np.ndarray, out: np.ndarray, i: int, step: int) -> bool:
    """Whether the run ending at sample i (half-pixel steps) goes on across a sign
    change: within two samples beyond it a sample out of the ground of the other sign."""
    for j in (i + 2 * step, i + 3 * step):
        if 0 <= j < len(dev) and out[j] and dev[j] * dev[i] < 0.0:
            return True
    return False


def side_steadiness(lab: np.ndarray, fit: ProfileFit, stations: int = 24) -> float:
    """How steadily the ground on one side of the line differs from the other's: for
    each CIELAB channel (``lab``: float32, L* a* b* as OpenCV gives them for 0..1 BGR,
    each scaled by 2.55 here: grey levels), the mean over the stations of the
    difference between bands on the two sides (from 0.5 w + max(3 w, 1.5 % of the
    image width) out, 1 % of the width wide) over its standard error plus one level;
    the largest. A border of two surfaces (grass and asphalt, a roof and its wall)
    differs the same way all along, so tens; a wire over one ground, or over
    textured ground (rocks, crops), a few at most: its sides differ at random from
    station to station, or by turns as it crosses a border."""
    w_img = lab.shape[1]
    w = max(1.0, fit.width_px)
    d0 = 0.5 * w + max(3.0 * w, 0.015 * w_img)
    band = d0 + np.linspace(0.0, max(3.0, 0.01 * w_img), 5)
    v = _across(lab, fit, np.concatenate([-band, band]), stations)
    if v is None:
        return 0.0
    d = 2.55 * (v[:, :5].mean(axis=1) - v[:, 5:].mean(axis=1))  # (stations, 3)
    z = np.abs(d.mean(axis=0)) / (d.std(axis=0) / math.sqrt(stations) + 1.0)
    return float(z.max())


#: ``centre_wiggle_px``: stations along the line, cross-profile step (px, for a ridge up
#: to 4 px wide), how far the centre may move from one station to the next (px, beyond
#: half the ridge's width).
_WIGGLE_STATIONS = 64
_WIGGLE_STEP_PX = 0.25
_WIGGLE_TRACK_PX = 1.0


def centre_wiggle_px(grey: np.ndarray, fit: ProfileFit, scale: float = 1.0) -> float:
    """How far the ridge's centre strays from a smooth curve along the fitted segment, in
    pixels of ``grey`` (the fit's image times ``scale``): at 64 stations the centre of
    the ridge (the cross profile smoothed at the ridge's width, its extremum of the
    fit's polarity, sampled every quarter pixel or sixteenth of its width, and a
    parabola's vertex), followed from the station where it is strongest near the fitted
    line to each next one within half its width and a pixel of the last (a catenary's
    sag is followed; a bundle's sub-conductors, two to four wires a few pixels apart,
    are not jumped between); then the robust spread (1.4826 MAD) of the centres of the
    stations where the ridge stands out (half the median strength) about the best
    parabola through them. A conductor is straight or a catenary to within its pixel
    noise across the frame (the TTPLA crops at 640 px: their cables' candidates median
    0.12-0.15 px, their other lines' 0.4, the wire-free crops' 0.8); a branch, a crack,
    a field's edge or a row of crops wanders by a pixel or more at the resolution they
    were taken at. ``math.inf`` where fewer than 8 stations show the ridge."""
    seg = tuple(v * scale for v in fit.segment)
    w = max(1.0, fit.width_px * scale)
    if math.hypot(seg[2] - seg[0], seg[3] - seg[1]) < 16.0:
        return math.inf
    half = max(4.0, 2.5 * w) + _WIGGLE_TRACK_PX
    # (A quarter pixel across a thin ridge, a sixteenth of its width across a wide one.)
    step = _WIGGLE_STEP_PX * max(1.0, w / 4.0)
    offs = np.arange(-half, half + 1e-9, step)
    v = _across(grey, replace(fit, segment=seg), offs, _WIGGLE_STATIONS).astype(np.float64)
    # (A ridge whose polarity changes along it, ``fit.mixed``: its departure either way.)
    v = np.abs(v - np.median(v, axis=1, keepdims=True)) if fit.mixed > 0.0 else fit.polarity * v
    k = max(1, round(0.5 * w / step))
    cs = np.concatenate([np.zeros((v.shape[0], 1)), np.cumsum(v, axis=1)], axis=1)
    sm = (cs[:, 2 * k + 1:] - cs[:, :-2 * k - 1]) / (2 * k + 1)
    pos = offs[k:k + sm.shape[1]]  # the offset each smoothed sample is centred at
    sm = sm - np.median(sm, axis=1, keepdims=True)
    reach = round((0.5 * w + _WIGGLE_TRACK_PX) / step)  # (samples)
    n, m_n = sm.shape
    centre = np.full(n, np.nan)
    strength = np.zeros(n)

    def peak(m: int, at: int) -> tuple[float, float, int]:
        """(centre, strength, index) of station m's interior maximum within reach of
        sample ``at``; strength 0 where the largest value there is at the window's edge
        (no ridge)."""
        a, b = max(at - reach, 0), min(at + reach + 1, m_n)
        row = sm[m]
        j = a + int(np.argmax(row[a:b])) if b - a >= 3 else a
        if j in (a, b - 1):
            return math.nan, 0.0, at
        lo, mid, hi = row[j - 1], row[j], row[j + 1]
        den = lo - 2.0 * mid + hi
        frac = min(0.5, max(-0.5, 0.5 * (lo - hi) / den)) if den < -1e-9 else 0.0
        return float(pos[j] + frac * step), float(mid), j

    # The start: the station whose ridge near the fitted line is the strongest.
    on_line = int(np.argmin(np.abs(pos)))
    lo_w, hi_w = max(on_line - reach, 0), min(on_line + reach + 1, m_n)
    best = np.argmax(sm[:, lo_w:hi_w], axis=1)
    top = np.where((best > 0) & (best < hi_w - lo_w - 1), sm[np.arange(n), lo_w + best],
                   -np.inf)
    m0 = int(np.argmax(top))
    if not top[m0] > 0.0:
        return math.inf
    centre[m0], strength[m0], j0 = peak(m0, on_line)
    for direction in (1, -1):
        last = j0
        for m in range(m0 + direction, n if direction > 0 else -1, direction):
            c, st, j = peak(m, last)
            if st > 0.0:
                centre[m], strength[m], last = c, st, j
    found = strength > 0.0
    good = found & (strength > 0.5 * float(np.median(strength[found])))
    if int(good.sum()) < 8:
        return math.inf
    s = np.linspace(-0.9, 0.9, _WIGGLE_STATIONS)  # (the stations of _across, about the middle)
    a = np.stack([np.ones_like(s), s, s * s], axis=1)[good]
    coef, *_ = np.linalg.lstsq(a, centre[good], rcond=None)
    res = centre[good] - a @ coef
    return float(1.4826 * np.median(np.abs(res - np.median(res))))


def _rim_test(bgr: np.ndarray, grey: np.ndarray,
              scored: list[tuple[float, float, int, ProfileFit]],
              params: VisionParams) -> list[tuple[float, float, int, ProfileFit]]:
    """The candidates that could matter (half min_confidence) judged for an edge rim
    (``edge_rim``, on ``grey``: bgr's ``grey_f32``): a line along the border of two
    surfaces is not a wire over one."""
    if params.rim_penalty <= 0.0:
        return scored
    idx = [i for i, c in enumerate(scored) if c[0] >= 0.5 * params.min_confidence]
    if not idx:
        return scored
    chroma = lab = None
    out = list(scored)
    for i in idx:
        conf, shadow, votes, fit = out[i]
        plane = grey
        if fit.plane == "chroma":  # (measured where it was found: its grey contrast may be nil)
            if chroma is None:
                chroma = chroma_plane(bgr, params.radon_chroma_floor).astype(np.float32)
            plane = chroma
        rim = edge_rim(plane, fit)
        border = _ramp(rim, params.rim_lo, params.rim_hi)
        conf *= 1.0 - params.rim_penalty * border
        # (The steady test's rim in luminance whatever the plane: a line found in chroma
        # along a border of two surfaces differs from both in chroma, and its sides
        # differ from each other in luminance far more than its own luminance contrast.)
        if (params.rim_steady_penalty > 0.0 and params.rim_steady_min > 0.0
                and plane is not grey and border < 1.0):
            rim = edge_rim(grey, fit)
        if params.rim_steady_penalty > 0.0 and rim >= params.rim_steady_min and border < 1.0:
            if lab is None:
                lab = _lab(bgr)
            steady = _ramp(side_steadiness(lab, fit), params.rim_steady_z_lo,
                           params.rim_steady_z_hi)
            conf *= 1.0 - params.rim_steady_penalty * steady
        out[i] = (conf, shadow, votes, fit)
    return out


#: Measure-and-refit passes at most (``_refit_moved``): from a prior 2-3 deg off, the
#: first fit halves the error and the next two converge (0.6 px of the truth).
_REFIT_PASSES = 3


def _refit_moved(bgr: np.ndarray, lines: list[ImageLine], fits: list[ProfileFit | None],
                 params: VisionParams, colour: bool) -> list[ProfileFit | None]:
    """The fits (``measure_lines``' both-polarity order) whose line turned from the line
    measured by more than ``profile_refit_px`` (one end moved that much more than the
    other, across the line), measured again along their own fitted line (up to
    ``_REFIT_PASSES`` times, until none turns): a candidate a degree or two off the
    ridge sees it drift across its cross profiles, so their median (which sets the
    width and the search window) is the ridge smeared, the core too wide and the
    centres off by pixels; measured along the fitted line the profiles line up (the fit
    is a fixed point of measure-and-refit). A candidate merely beside the ridge sees it
    at one offset in every profile: its fit is right at once. Only fits that could matter
    (``score_fit`` at least half min_confidence). For the tracked path, whose prior (the
    tracker's prediction) can be degrees off: at acquisition it cost real-photo
    precision (TTPLA 0.95 -> 0.89) and the judge and the learned scorer were trained on
    single-pass fits."""
    if params.profile_refit_px <= 0.0:
        return fits
    tol = params.profile_refit_px * params.scale(bgr.shape[1])
    out = list(fits)
    measured = [lines[k // 2] for k in range(len(fits))]
    for _ in range(_REFIT_PASSES):
        moved = []
        for k, fit in enumerate(out):
            if fit is None:
                continue
            ln, fl = measured[k], fit.line
            # (The measured line's ends' distances from the fitted line: their difference
            # is how far the fit turned across the measured stretch.)
            drift = abs(fl.signed_distance_px(ln.x1, ln.y1) - fl.signed_distance_px(ln.x2, ln.y2))
            if (drift > tol
                    and score_fit(fit, bgr.shape[1], params, yellow=False)[0]
                    >= 0.5 * params.min_confidence):
                moved.append(k)
        if not moved:
            break
        again = measure_lines(bgr, [out[k].line for k in moved], params, colour=colour,
                              both_polarities=True)
        for j, k in enumerate(moved):
            refit = again[2 * j + k % 2]
            measured[k] = out[k].line
            if refit is not None:
                out[k] = refit
    return out


def _widths_agree(a_px: float | None, ref_px: float | None, params: VisionParams) -> bool:
    """Whether a width is within ``width_ratio_lo`` of a reference width (True where
    either is not measured, or the reference is 0: a reference that does not stand out
    of the ground farther out, e.g. the asphalt between two stripes, is no reference)."""
    if a_px is None or ref_px is None or ref_px <= 0.0:
        return True
    ratio = a_px / ref_px
    return params.width_ratio_lo <= ratio <= 1.0 / params.width_ratio_lo


def _footprints(bgr: np.ndarray, fits: list[ProfileFit],
                params: VisionParams) -> dict[int, float]:
    """``footprint_px`` of each fit (by id), on the plane it was measured on; none of a
    mixed fit (``ProfileFit.mixed``: its median profile is of neither polarity)."""
    if len(fits) < 2:
        return {}
    grey = grey_f32(bgr)
    chroma = None
    out = {}
    for fit in fits:
        if fit.mixed > 0.0:
            continue
        plane = grey
        if fit.plane == "chroma":
            if chroma is None:
                chroma = chroma_plane(bgr, params.radon_chroma_floor).astype(np.float32)
            plane = chroma
        out[id(fit)] = footprint_px(plane, fit, params)
    return out


def score_lines(bgr: np.ndarray, candidates: list[tuple[ImageLine, int]], params: VisionParams,
                *, colour: bool = True,
                extra: list[tuple[float, int, ProfileFit]] | None = None,
                fine: tuple[np.ndarray, float] | None = None,
                paint_test: bool = True, refit: bool = False) -> list[DetectedLine]:
    """Measure, score, de-duplicate and rank candidates (all of them, best first).
    ``extra``: candidates measured and scored elsewhere (confidence before the
    parallelism terms, votes, fit: the learned scorer's), ranked with them.
    ``fine``: the grey image the painted-band test measures on and its size over bgr's
    (``paint.measuring_image`` of the image as given; of bgr itself if None);
    ``paint_test``: whether to run the painted-band tests (plateau and yellow) at all;
    ``refit``: whether fits that turned are measured again along their own line
    (``_refit_moved``; the tracked path's)."""
    h, w = bgr.shape[:2]
    fits = measure_lines(bgr, [c[0] for c in candidates], params, colour=colour,
                         both_polarities=True)
    if refit:
        fits = _refit_moved(bgr, [c[0] for c in candidates], fits, params, colour)
    votes_each = [v for _, v in candidates for _ in (0, 1)]
    # (confidence before the parallelism terms, shadow score, votes, fit) per measured
    # candidate: the DetectedLine is built once, with its final scores.
    scored: list[tuple[float, float, int, ProfileFit]] = []
    for votes, fit in zip(votes_each, fits, strict=True):
        if fit is not None:
            conf, shadow = score_fit(fit, w, params, yellow=paint_test)
            scored.append((conf, shadow, votes, fit))
    for conf, votes, fit in extra or ():
        scored.append((conf, shadow_score(fit, params), votes, fit))
    grey = grey_f32(bgr) if paint_test else None  # (the rim and stripe-gap tests')
    if grey is not None:
        scored = _paint_test(bgr, scored, params, fine)
        scored = _rim_test(bgr, grey, scored, params)
    scored.sort(key=lambda c: -c[0])
    scored = _texture_on_fitted_lines(bgr, scored, params, colour)
    # Candidates that converged onto the same ridge: keep the most confident.
    sc = params.scale(w)
    kept: list[tuple[float, float, int, ProfileFit]] = []
    for cand in scored:
        d = cand[3]
        dup = False
        for other in kept:
            k = other[3]
            if k.polarity != d.polarity and not (k.mixed > 0.0 or d.mixed > 0.0):
                continue
            # Within the kept ridge's width of it over the whole visible part.
            gap = max(abs(k.line.signed_distance_px(d.line.x1, d.line.y1)),
                      abs(k.line.signed_distance_px(d.line.x2, d.line.y2)))
            if gap < max(2.0 * sc, k.width_px, d.width_px):
                dup = True
                break
        if not dup:
            kept.append(cand)
    if not kept:
        return []
    half_diag = 0.5 * math.hypot(w, h)
    cx, cy = 0.5 * (w - 1), 0.5 * (h - 1)
    par = math.radians(params.parallel_tol_deg)
    # A cast shadow needs its caster: a confident line, parallel to it, that is not
    # shadow-like itself. Without one, a dark line the ground's colour is a dark wire
    # over grey pavement, not a shadow (real wires metres up cast none that stays
    # thin: the sun's 0.5 deg blurs it out below about 100 wire diameters of height).
    # The sky or ground between two close dark wires is a bright band whose both
    # edges are wires of the other polarity: a gap, not a conductor (nor a caster).
    # A line is never explained away (as a shadow, a marking, a mismatch) by one much
    # weaker than itself: a faint bright band does not make four strong dark wires
    # against the sky its shadows. "Much weaker": below explain_min_ratio of it.
    # At acquisition, also the gap of a double marking that no candidate outlines (the
    # paint test rejected its stripes): its profile tells (``_between_stripes``).
    gaps = {id(c[3]) for c in kept
            if _is_gap(c[3], kept, params, sc) or _in_band(c[3], kept, params)
            or (grey is not None and c[0] >= 0.5 * params.min_confidence
                and _between_stripes(grey, c[3], sc))}
    top = kept[0][0]
    k_exp = params.explain_min_ratio
    casters = [(c[0], c[3]) for c in kept if c[1] < 0.5 and c[0] >= params.min_confidence
               and id(c[3]) not in gaps]
    bright = [c[3] for c in kept if c[3].polarity > 0 and c[0] >= params.min_confidence
              and id(c[3]) not in gaps and c[0] >= k_exp * top]
    # The reference conductor (direction, width): the best bright line if there is one
    # (a dark line next to it is taken for its shadow below), else the best line.
    best = bright[0] if bright else kept[0][3]
    ref = best.line.angle_rad
    footprint = _footprints(bgr, [c[3] for c in kept if c[0] >= 0.5 * params.min_confidence
                                  or c[3] is best], params)
    out = []
    for conf, shadow, votes, d in kept:
        angle = d.line.angle_rad
        if id(d) in gaps:
            conf *= params.gap_factor
        if shadow > 0.0 and any(
                c is not d and c_conf >= k_exp * conf
                and abs(angle_difference_rad(c.line.angle_rad, angle)) <= par
                for c_conf, c in casters):
            conf *= 1.0 - params.shadow_penalty * shadow
        if abs(angle_difference_rad(ref, angle)) > par:
            conf *= params.nonparallel_factor
        # Shadows are dark, conductors of one span share their material: a dark line
        # parallel to a bright conductor is taken for a shadow (or a marking).
        if d.polarity < 0 and d.mixed == 0.0 and any(
                abs(angle_difference_rad(b.line.angle_rad, angle)) <= par for b in bright):
            conf *= params.shadow_partner_factor
        # The conductors of one span are one cable at about one distance from a
        # downward camera: their cores and their footprints agree.
        # (A core much wider than the best's is a band, or a line a little off a
        # conductor whose profiles smear it; a narrower core alone is no evidence: a
        # shaded conductor's core is its highlight.)
        if d is not best and (d.width_px > best.width_px / params.width_ratio_lo
                              or (d.plane == best.plane and not _widths_agree(
                                  footprint.get(id(d)), footprint.get(id(best)), params))):
            conf *= params.width_mismatch_factor
        dist = abs(d.line.signed_distance_px(cx, cy)) / half_diag
        rank = min(conf, params.rank_confidence_cap) - params.centre_weight * dist
        out.append(DetectedLine(
            line=d.line, confidence=float(min(1.0, max(0.0, conf))), rank_score=float(rank),
            polarity=d.polarity, width_px=d.width_px, contrast=d.contrast, snr=d.snr,
            coverage=d.coverage, residual_px=d.residual_px, shadow_score=shadow, votes=votes,
            fit=d))
    out.sort(key=lambda d: -d.rank_score)
    return out
