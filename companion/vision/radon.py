"""Line candidates from a line integral of the ridge map (faint, long wires).

``ridges.ridge_candidates`` lets only the strongest few per cent of ridge pixels vote:
in foliage, gravel or a furrowed field those are all clutter, and a wire one pixel wide
of a few grey levels (a 128 px aircraft-video frame) never becomes a candidate. Here
EVERY ridge centre pixel (non-maximum suppression across the ridge, above a low
strength floor) votes, each for the lines within ``ridge_vote_tol_deg`` of its own
orientation, and a line's votes are compared with what the clutter around it gives:

- ``L(theta, rho)``: the chord length of the line inside the image (less the filters'
  border);
- the clutter's vote rate per pixel of chord at each theta: the median over rho of
  votes / L (robust to the few wires, parallel or not, that a frame holds);
- the line's excess over it, ``z = (votes - rate L) / sqrt(rate L + 1)`` (a Poisson
  count's z-score): a wire faint per pixel but running through the frame stacks
  hundreds of aligned ridge pixels on one (rho, theta) where clutter of the same
  density gives a handful; a short, strong edge gives few votes whatever its contrast.

Peaks of z (local maxima) at least ``radon_min_z`` are the candidates, with a chord of
at least ``radon_min_chord_frac`` of the shorter side; the cross-profile fit decides.
Where the other searches found a line, ``diverse_lines`` picks the few of these lines
in directions their candidates left out (a quota per direction), to join them.

On a colour image the same search runs on its chroma (``chroma_plane``), for its DARK
lines only: a conductor is bare metal or black or grey insulation, so seen over any
coloured ground (grass, a crop field, soil, dust) its image is the ground's colour
blended towards grey, i.e. less saturated than the ground on both sides, whether it is
brighter or darker than it. Over a textured field a wire of a few grey levels in
luminance (lost among clods and plants of every brightness) is often a clear, even
groove in chroma, where the clutter (shadows between plants keep their chromaticity)
is much weaker. A painted line, more saturated than the ground, is a bright chroma line
and is not searched for.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.params import VisionParams
from companion.vision.ridges import (
    Centres,
    _chords,
    _excess,
    _oriented_hough,
    _peaks,
    _ridge_centres,
    centres_above,
    grey_ridge_strength,
    ridge_border,
    ridge_strength,
)

#: How many of a frame's best lines (local maxima of z) tell its clutter's level.
FRAME_PEAKS = 50


def radon_candidates(bgr: np.ndarray, params: VisionParams) -> list[tuple[ImageLine, int]]:
    """Line candidates (line, z rounded) of both polarities (module docstring), on the grey
    image."""
    return [(ln, round(z)) for ln, z, _, _ in radon_lines(bgr, params)]


def radon_lines(bgr: np.ndarray, params: VisionParams, *,
                grey_maps: np.ndarray | None = None, max_peaks: int | None = None,
                centres: tuple[Centres, Centres] | None = None,
                ) -> list[tuple[ImageLine, float, float, float]]:
    """``radon_candidates`` (line, z) with each line's anisotropy, its direction's
    clutter vote rate over the median of all directions' (a frame streaked by motion
    blur or furrows has many ridges along one direction: a line along it is less
    telling), and its standing: z over the median z of the frame's best
    ``FRAME_PEAKS`` lines of its polarity (pure noise's best line stands about 2 times
    above them, a wire typically 4).
    ``grey_maps``: the grey image's ``ridge_strength`` at ``ridge_sigmas_px`` if known;
    ``max_peaks``: lines per polarity (``radon_max_peaks`` if None); ``centres``: the
    grey maps' ``ridges.ridge_centres`` at ``ridges.ridge_border`` if known (of a floor at
    most ``radon_min_strength``)."""
    h, w = bgr.shape[:2]
    sigmas = params.ridge_sigmas_px
    maps = grey_maps if grey_maps is not None else grey_ridge_strength(bgr, sigmas)
    b = ridge_border(sigmas, w, h)
    n_theta = 180
    rho_max = math.ceil(math.hypot(w, h))
    tol = max(1, round(params.ridge_vote_tol_deg * n_theta / 180.0))
    chord = _chords_cached(n_theta, rho_max, b, w, h)
    min_chord = params.radon_min_chord_frac * min(w, h)
    out: list[tuple[ImageLine, float, float, float]] = []
    rate_t = np.zeros(n_theta)
    n_peaks = params.radon_max_peaks if max_peaks is None else max_peaks
    for i, (strength, cx, cy, turn) in enumerate(((maps[0], maps[1], maps[2], 0.5 * math.pi),
                                                  (maps[3], maps[4], maps[5], 0.0))):
        if centres is not None:
            ys, xs, angles = centres_above(strength, centres[i], params.radon_min_strength)
        else:
            ys, xs, angles = _ridge_centres(strength, cx, cy, turn, params.radon_min_strength,
                                            b)
        if ys.size < 8:
            continue
        acc = _oriented_hough(ys, xs, angles, n_theta, rho_max, tol)
        z = _excess(acc, chord, min_chord, rate_t)
        typical = max(float(np.median(rate_t)), 1e-6)
        # The frame's own best lines (z of 2 or more): what its clutter's luckiest
        # alignments reach, to tell a line that stands out from them.
        peaks = _peaks(z, 20, 2, 3, FRAME_PEAKS)
        if peaks.shape[0] == 0:
            continue
        frame_z = 0.1 * float(np.median(peaks[:, 2]))
        for t, r, v in peaks[: n_peaks].tolist():
            if v < 10 * params.radon_min_z:
                break
            ln = ImageLine.from_normal(float(r - rho_max), t * math.pi / n_theta, w, h)
            if ln is not None:
                out.append((ln, 0.1 * v, float(rate_t[t]) / typical, 0.1 * v / frame_z))
    return out


def chroma_plane(bgr: np.ndarray, floor: float) -> np.ndarray:
    """uint8 H x W: 255 (max - min) / max(max, floor) over the B, G, R of each pixel
    (HSV's saturation, with a floor on its brightness: a near-black pixel's noise is
    no colour). A cast shadow darkens every channel alike and keeps it."""
    b, g, r = cv2.split(bgr)  # (OpenCV's per-element max/min: numpy's over axis 2 is slow)
    hi = cv2.max(cv2.max(b, g), r)
    lo = cv2.min(cv2.min(b, g), r)
    den = cv2.max(hi.astype(np.float32), float(floor))
    return cv2.divide(cv2.subtract(hi, lo).astype(np.float32), den, scale=255.0,
                      dtype=cv2.CV_8U)


def chroma_lines(bgr: np.ndarray, params: VisionParams,
                 ) -> tuple[np.ndarray, list[tuple[ImageLine, float, float, float]]]:
    """The chroma plane of a BGR image (``chroma_plane``) and its DARK line-integral
    lines (``radon_lines`` on it: a grey conductor over coloured ground)."""
    plane = chroma_plane(bgr, params.radon_chroma_floor)
    maps = ridge_strength(plane, params.ridge_sigmas_px)
    maps[:3] = 0.0  # (a bright chroma line is more saturated than the ground: paint)
    return plane, radon_lines(plane, params, grey_maps=maps,
                              max_peaks=params.radon_chroma_max_peaks)


def diverse_lines(lines: list[tuple[ImageLine, float, float, float]],
                  taken: list[ImageLine], width: int, height: int, *, per_direction: int,
                  max_lines: int, direction_tol_deg: float, same_tol_px: float,
                  ) -> list[tuple[ImageLine, float, float, float]]:
    """Of ``radon_lines``' lines (any order), the strongest (z) that no line of
    ``taken`` already covers (within 1.5 deg and ``same_tol_px`` at both ends of the
    frame), at most ``per_direction`` within ``direction_tol_deg`` of one another and
    ``max_lines`` in all.

    The direction quota is what lets a faint wire through: a road's markings, kerbs and
    lane edges are several long parallel lines that outvote it in every search, and
    both its ridge pixels and its line integral rank below theirs (TTPLA 06_5355: the
    four wires over the verge are the radon's 7th, 11th and 12th lines of the frame,
    behind road lines, and no ridge candidate at all)."""
    tol = math.radians(direction_tol_deg)
    ordered = sorted(lines, key=lambda c: -c[1])
    if not ordered or max_lines <= 0:
        return []
    # Which lines a taken one covers, all pairs at once: the angle between them, and
    # the larger distance of the line's two ends from the taken one.
    covered = np.zeros(len(ordered), bool)
    if taken:
        th = np.array([c[0].theta_rad for c in ordered])
        p1 = np.array([(c[0].x1, c[0].y1) for c in ordered])
        p2 = np.array([(c[0].x2, c[0].y2) for c in ordered])
        t_th = np.array([t.theta_rad for t in taken])
        t_n = np.array([t.normal for t in taken])
        t_rho = np.array([t.rho_px for t in taken])
        d = np.abs(th[:, None] - t_th[None, :]) % math.pi
        ends = np.maximum(np.abs(p1 @ t_n.T - t_rho), np.abs(p2 @ t_n.T - t_rho))
        covered = ((np.minimum(d, math.pi - d) < _SAME_RAD) & (ends < same_tol_px)).any(axis=1)
    out: list[tuple[ImageLine, float, float, float]] = []
    for cand, cov in zip(ordered, covered.tolist(), strict=True):
        if len(out) >= max_lines:
            break
        if cov or sum(_angle_apart(cand[0], o[0]) < tol for o in out) >= per_direction:
            continue
        out.append(cand)
    return out


#: Lines within this angle (and same_tol_px at both ends) are one (``diverse_lines``).
_SAME_RAD = math.radians(1.5)


def _angle_apart(a: ImageLine, b: ImageLine) -> float:
    d = abs(a.theta_rad - b.theta_rad) % math.pi
    return min(d, math.pi - d)


@functools.lru_cache(maxsize=8)
def _chords_cached(n_theta: int, rho_max: int, border: int, width: int,
                   height: int) -> np.ndarray:
    """``_chords`` of an image (read-only: shared between frames of one size)."""
    out = _chords(n_theta, rho_max, float(border), float(width - 1 - border),
                  float(height - 1 - border))
    out.setflags(write=False)
    return out
