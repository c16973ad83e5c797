"""Cross-profile test of line candidates: is there a thin ridge along the line?

A wire seen from above is a thin band with two close parallel edges, brighter or
darker than BOTH sides, along the whole visible line. A road, kerb, field edge or roof
line is a step (one side differs from the other) or a band wider than a wire. So for
each candidate the image is sampled across the line at ``stations`` points along it
(one ``cv2.remap`` for all candidates), and at each station the best thin ridge is
measured: mean of a core of width w minus the mean of each flank (a gap away), the
smaller of the two differences (a step gives ~0 on one side). The width and polarity
come from the median profile over the stations; each station then finds the ridge
centre near the median's (sub-pixel), and a robust least-squares fit of those centres
refines the line (the "line fit" of the pipeline).

Everything is vectorised over candidates and stations; pixel sizes are scaled with
the image width (``VisionParams.scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.kernels import ridge_colours, ridge_fit
from companion.vision.params import VisionParams

_BGR_TO_GREY = np.array([0.114, 0.587, 0.299], dtype=np.float32)


@dataclass(frozen=True)
class ProfileFit:
    """Cross-profile measurements of one candidate, after the line fit.

    ``contrast`` is the median over stations of the ridge contrast (grey levels),
    ``noise`` the robust spread of the flank difference between stations, ``coverage``
    the fraction of stations where the ridge is present, ``residual_px`` the RMS
    distance of the ridge centres from the fitted line, ``core_bgr``/``flank_bgr`` the
    median colours of the ridge and of its two sides (for the shadow test).
    ``station_s_px`` are the stations' positions along ``line`` from (x1, y1) and
    ``station_ok`` which of them saw the ridge.
    """

    line: ImageLine
    polarity: int  # +1: brighter than both sides, -1: darker
    width_px: float
    contrast: float
    noise: float
    snr: float
    coverage: float
    residual_px: float
    core_bgr: tuple[float, float, float]
    flank_bgr: tuple[float, float, float]
    station_s_px: tuple[float, ...]
    station_ok: tuple[bool, ...]


@dataclass(frozen=True)
class _Geometry:
    s: np.ndarray  # (K, M) station positions along the line from (x1, y1)
    base: np.ndarray  # (K, M, 2) station points on the line
    normal: np.ndarray  # (K, 2)
    valid: np.ndarray  # (K, M) station profile fully inside the image


def _stations(lines: list[ImageLine], m: int, t: int, margin: float, width: int,
              height: int) -> _Geometry:
    k = len(lines)
    p1 = np.array([[ln.x1, ln.y1] for ln in lines])
    p2 = np.array([[ln.x2, ln.y2] for ln in lines])
    length = np.linalg.norm(p2 - p1, axis=1)
    d = (p2 - p1) / np.maximum(length, 1e-9)[:, None]
    normal = np.array([ln.normal for ln in lines])
    usable = np.maximum(length - 2.0 * margin, 1.0)
    s = margin + (np.arange(m)[None, :] + 0.5) * (usable / m)[:, None]
    base = p1[:, None, :] + s[:, :, None] * d[:, None, :]
    ends = base[:, :, None, :] + np.array([-t, t])[None, None, :, None] * normal[:, None, None, :]
    inside = ((ends[..., 0] >= 0.0) & (ends[..., 0] <= width - 1)
              & (ends[..., 1] >= 0.0) & (ends[..., 1] <= height - 1))
    return _Geometry(s=s, base=base, normal=normal, valid=inside.all(axis=2).reshape(k, m))


def measure_lines(image_bgr: np.ndarray, lines: list[ImageLine], params: VisionParams,
                  *, colour: bool = True,
                  both_polarities: bool = False) -> list[ProfileFit | None]:
    """Cross-profile fit of each candidate line (None where no ridge can be measured).

    With ``both_polarities`` each line is measured twice from the same samples, as a
    bright and as a dark ridge (results [line0 bright, line0 dark, line1 bright, ...]):
    a conductor and its shadow a few pixels apart (parallax over a field edge) would
    otherwise give one candidate whose fit takes the stronger of the two.
    """
    if not lines:
        return []
    height, width = image_bgr.shape[:2]
    sc = params.scale(width)
    m = params.profile_stations
    t = max(6, round(params.profile_half_range_px * sc))
    gap = max(1, round(params.profile_gap_px * sc))
    flank = max(2, round(params.profile_flank_px * sc))
    w_max = max(3, min(round(params.profile_max_width_px * sc), 2 * t + 1 - 2 * (gap + flank)))
    s_len = 2 * t + 1
    k = len(lines)
    geo = _stations(lines, m, t, 2.0 * sc, width, height)
    offs = np.arange(-t, t + 1, dtype=float)
    pts = geo.base[:, :, None, :] + offs[None, None, :, None] * geo.normal[:, None, None, :]
    map_x = pts[..., 0].reshape(k * m, s_len).astype(np.float32)
    map_y = pts[..., 1].reshape(k * m, s_len).astype(np.float32)
    samples = cv2.remap(image_bgr, map_x, map_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    samples = samples.reshape(k, m, s_len, 3)
    grey = samples @ _BGR_TO_GREY  # (K, M, S)
    valid = geo.valid
    x = geo.s - 0.5 * (geo.s[:, :1] + geo.s[:, -1:])
    base_pts, normals = geo.base, geo.normal
    if both_polarities:
        grey, samples, valid, x = (np.repeat(a, 2, axis=0) for a in (grey, samples, valid, x))
        base_pts, normals = np.repeat(base_pts, 2, axis=0), np.repeat(normals, 2, axis=0)
        pol_in = np.tile(np.array([1, -1], np.int64), k)
        k = 2 * k
    else:
        pol_in = np.zeros(k, np.int64)
    n_valid = valid.sum(axis=1)
    rad = max(2, round(3.0 * sc))
    (best_w, best_p, contrast, noise, alpha, beta, rms, n_fit, good,
     a_st) = ridge_fit(np.ascontiguousarray(grey), valid, x, pol_in, w_max, gap, flank, rad,
                       1.5 * sc)
    if colour:
        core_bgr, flank_bgr = ridge_colours(samples, a_st, best_w, good, gap, flank)
    else:
        core_bgr = flank_bgr = np.full((k, 3), np.nan)

    out: list[ProfileFit | None] = []
    min_valid = max(4, m // 3)
    for i in range(k):
        if n_valid[i] < min_valid or n_fit[i] < 3 or not math.isfinite(float(alpha[i])):
            out.append(None)
            continue
        nx, ny = normals[i]
        q = []
        for jx in (0, m - 1):
            off = float(alpha[i] + beta[i] * x[i, jx])
            q.append((float(base_pts[i, jx, 0] + off * nx), float(base_pts[i, jx, 1] + off * ny)))
        fitted = ImageLine.from_points(q[0], q[1], width, height)
        if fitted is None:
            out.append(None)
            continue
        # Station positions along the fitted line, measured from its (x1, y1).
        st = base_pts[i] - np.array([fitted.x1, fitted.y1])
        d = np.array([fitted.x2 - fitted.x1, fitted.y2 - fitted.y1]) / max(fitted.length_px, 1e-9)
        cov = float(good[i].sum() / max(n_valid[i], 1))
        cb = core_bgr[i] if np.all(np.isfinite(core_bgr[i])) else np.full(3, np.nan)
        fb = flank_bgr[i] if np.all(np.isfinite(flank_bgr[i])) else np.full(3, np.nan)
        out.append(ProfileFit(
            line=fitted, polarity=int(best_p[i]), width_px=float(best_w[i]),
            contrast=float(contrast[i]), noise=float(noise[i]),
            snr=float(contrast[i] / noise[i]), coverage=cov, residual_px=float(rms[i]),
            core_bgr=(float(cb[0]), float(cb[1]), float(cb[2])),
            flank_bgr=(float(fb[0]), float(fb[1]), float(fb[2])),
            station_s_px=tuple((st @ d).tolist()),
            station_ok=tuple(good[i].tolist())))
    return out
