"""Painted bands (road markings, kerb paint) against bright wires: the plateau test.

A road marking is 10 to 15 cm of paint, a distribution conductor 1 to 3 cm of metal:
seen from the same height the marking is about five times wider. Where the marking is
resolved its cross profile is a plateau: two sharp edges of opposite sign a constant
width apart with a flat top between them, so its width at half height (FWHM) is
several times the width of one edge's rise (10 % to 90 %). A wire a pixel or two wide
is unresolved: its profile is the camera's blur, a peak whose FWHM is about 1.4 times
its edge rise (a Gaussian's 2.35 sigma against 1.7 sigma), whatever the wire's
contrast. The ratio FWHM / rise is therefore measured along bright candidates
(``plateau_ratios``) and a bright band with a high ratio is taken for paint
(``marking_score``). Paint is bright (white or yellow over dark asphalt): dark lines
are not tested (a dark wire close to the camera is resolved into a plateau too).

The ratio depends on the resolution the marking is seen at: it is measured on the
image as given, downscaled to at most ``VisionParams.marking_width_px`` wide (the
resolution its thresholds were set at; a coarser image resolves markings less and so
penalises them less, never wires more).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from companion.vision.params import VisionParams

# Stations along a candidate, cross-profile step (px of the measuring image).
_STATIONS = 32
_STEP_PX = 0.25


def measuring_image(image_bgr: np.ndarray, params: VisionParams) -> tuple[np.ndarray, float]:
    """The grey image the plateau is measured on (float32) and its size over the image's
    (of a grey, one-channel, BGR or BGRA uint8 image)."""
    img = np.asarray(image_bgr)
    if img.ndim == 2:
        grey = img
    elif img.shape[2] == 1:
        grey = img[:, :, 0]
    else:
        grey = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4
                            else cv2.COLOR_BGR2GRAY)
    w = grey.shape[1]
    if w <= params.marking_width_px:
        return grey.astype(np.float32), 1.0
    k = params.marking_width_px / w
    small = cv2.resize(grey, (params.marking_width_px, max(16, round(grey.shape[0] * k))),
                       interpolation=cv2.INTER_AREA)
    return small.astype(np.float32), small.shape[1] / w


def _crossing(above: np.ndarray, j: np.ndarray, direction: int) -> np.ndarray:
    """Distance (samples) from j to the first sample, going in direction, that is not
    above (the profile's end if none), per row."""
    s = above.shape[1]
    idx = np.arange(s)[None, :]
    beyond = (idx > j[:, None]) if direction > 0 else (idx < j[:, None])
    below = beyond & ~above
    if direction > 0:
        first = np.where(below.any(axis=1), np.argmax(below, axis=1), s - 1)
    else:
        first = np.where(below.any(axis=1), s - 1 - np.argmax(below[:, ::-1], axis=1), 0)
    return np.abs(first - j)


def _row_medians(a: np.ndarray) -> np.ndarray:
    """Median of each row's finite values (each row has some; np.nanmedian along an
    axis goes through masked arrays, ten times slower)."""
    srt = np.sort(a, axis=1)  # NaN last
    n = np.isfinite(a).sum(axis=1)
    i = np.arange(len(a))
    return 0.5 * (srt[i, (n - 1) // 2] + srt[i, n // 2])


def _width(pr: np.ndarray, j: np.ndarray, peak: np.ndarray, level: float) -> np.ndarray:
    """Width (px) of each row's peak at j at level times its height."""
    above = pr > level * peak
    return (_crossing(above, j, 1) + _crossing(above, j, -1)) * _STEP_PX


def plateau_ratios(grey: np.ndarray, segments: np.ndarray, *,
                   half_range_px: float) -> np.ndarray:
    """(FWHM over edge rise (10-90 %), FWHM px) of the BRIGHT ridge along each segment
    (N, 4: x1, y1, x2, y2 in grey's pixels), medians over the stations where the ridge
    stands out; NaN where fewer than 5 stations show it. Shape (N, 2). All segments'
    stations are sampled with one remap."""
    seg = np.asarray(segments, np.float64).reshape(-1, 4)
    n = len(seg)
    out = np.full((n, 2), np.nan)
    if n == 0:
        return out
    offs = np.arange(-half_range_px, half_range_px + 1e-9, _STEP_PX)
    n_off = offs.size
    centre = n_off // 2
    win = round(3.0 / _STEP_PX)  # the peak within +-3 px of the fitted line
    n_q = max(2, n_off // 5)
    t = (np.arange(_STATIONS) + 0.5) / _STATIONS
    dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    length = np.hypot(dx, dy)
    ok_seg = length >= 8.0
    ln = np.maximum(length, 1e-9)
    ux, uy = dx / ln, dy / ln
    # (N, M, S): station m of segment i, offset s across it.
    px = seg[:, 0, None] + t[None, :] * dx[:, None]
    py = seg[:, 1, None] + t[None, :] * dy[:, None]
    mx = (px[:, :, None] - uy[:, None, None] * offs[None, None, :]).astype(np.float32)
    my = (py[:, :, None] + ux[:, None, None] * offs[None, None, :]).astype(np.float32)
    rows = n * _STATIONS
    prof = cv2.remap(grey, mx.reshape(rows, n_off), my.reshape(rows, n_off), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    sides = np.median(np.stack([prof[:, :n_q], prof[:, -n_q:]]), axis=2)
    base = np.minimum(sides[0], sides[1])
    pr = prof - base[:, None]
    j = centre - win + np.argmax(pr[:, centre - win:centre + win + 1], axis=1)
    peak = pr[np.arange(rows), j][:, None]
    fwhm = _width(pr, j, peak, 0.5)
    rise = 0.5 * (_width(pr, j, peak, 0.1) - _width(pr, j, peak, 0.9))
    # Stations where the ridge stands out of the sensor noise (grey levels).
    good = (peak[:, 0] > 4.0).reshape(n, _STATIONS)
    fwhm = np.where(good, fwhm.reshape(n, _STATIONS), np.nan)
    rise = np.where(good, rise.reshape(n, _STATIONS), np.nan)
    use = ok_seg & (good.sum(axis=1) >= 5)
    if use.any():
        f = _row_medians(fwhm[use])
        r = _row_medians(rise[use])
        out[use] = np.stack([f / np.maximum(r, _STEP_PX), f], axis=1)
    return out


def band_width_frac(fwhm_px: float, measuring_width_px: int, core_px: float,
                    image_width_px: int) -> float:
    """The band's width as a fraction of the image width, as ``marking_score`` gates it:
    its FWHM (on the measuring image), or its ridge core's (the line's fit, on the image
    it was fitted on) if thinner: a marking's edges rolled off by blur or compression
    widen its FWHM past the gate while its core, what was fitted as the line, is that
    of a band that a conductor seen from that far never is."""
    return min(fwhm_px / max(measuring_width_px, 1), core_px / max(image_width_px, 1))


def marking_score(ratio: float, fwhm_frac: float, params: VisionParams) -> float:
    """0 for a wire-like peak, rising to 1 for a resolved plateau (paint); 0 if unmeasured
    or wider than ``marking_max_fwhm_frac`` of the image width (``fwhm_frac``): a marking
    10-15 cm wide seen that wide means a camera a few metres over it, from where a wire
    is a pixel or two; a flat band that wide is a kerb or path (not paint), or a wire
    seen from very close whose highlight is clipped flat (a conductor seen from close up
    is otherwise a shaded cylinder, a peak: the renderer draws it so)."""
    if not (math.isfinite(ratio) and math.isfinite(fwhm_frac)):
        return 0.0
    if fwhm_frac > params.marking_max_fwhm_frac:
        return 0.0
    lo, hi = params.marking_plateau_lo, params.marking_plateau_hi
    return min(1.0, max(0.0, (ratio - lo) / (hi - lo)))


def _lab_b(bgr: tuple[float, float, float]) -> float:
    """CIELAB b* (D65) of a BGR colour of 0..255 (as OpenCV's float conversion; plain
    floats: a line is judged by two colours, an array conversion costs more)."""
    def linear(c: float) -> float:
        c = min(max(c / 255.0, 0.0), 1.0)
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    def f(t: float) -> float:
        return t ** (1.0 / 3.0) if t > 0.008856 else 7.787 * t + 16.0 / 116.0

    b, g, r = (linear(c) for c in bgr)
    y = 0.212671 * r + 0.715160 * g + 0.072169 * b
    z = (0.019334 * r + 0.119193 * g + 0.950227 * b) / 1.088754
    return 200.0 * (f(y) - f(z))


def yellow_score(core_bgr: tuple[float, float, float],
                 flank_bgr: tuple[float, float, float], params: VisionParams) -> float:
    """0 to 1 as the line's core is yellow (CIELAB b* of marking_yellow_core_lo ..
    _hi) and yellower than the ground beside it (b* above the flanks' by
    marking_yellow_lo .. _hi), the smaller of the two: yellow paint. A conductor is
    grey metal or black insulation, its core a blend of grey and the ground behind it,
    never yellower than that ground (over dark asphalt the saturation test,
    ``lines.paint_score``, does not see the difference: the asphalt's own tint, bluish
    in shade or brown, makes it as saturated as the blended paint)."""
    if not all(math.isfinite(v) for v in (*core_bgr, *flank_bgr)):
        return 0.0
    core_b = _lab_b(core_bgr)
    d_b = core_b - _lab_b(flank_bgr)
    lo, hi = params.marking_yellow_lo, params.marking_yellow_hi
    c_lo, c_hi = params.marking_yellow_core_lo, params.marking_yellow_core_hi
    # (Grey metal over bluish ground is yellower than the ground, but not yellow.)
    return min(1.0, max(0.0, (d_b - lo) / (hi - lo)), max(0.0, (core_b - c_lo) / (c_hi - c_lo)))
