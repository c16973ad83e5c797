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
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from companion.vision.imageline import ImageLine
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


def _box(cs: np.ndarray, a: np.ndarray, w: np.ndarray | int) -> np.ndarray:
    """Mean of samples [a, a + w) from cumulative sums cs along the last axis."""
    return (np.take_along_axis(cs, a + w, axis=-1) - np.take_along_axis(cs, a, axis=-1)) / w


def measure_lines(image_bgr: np.ndarray, lines: list[ImageLine], params: VisionParams,
                  *, colour: bool = True) -> list[ProfileFit | None]:
    """Cross-profile fit of each candidate line (None where no ridge can be measured)."""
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
    n_valid = valid.sum(axis=1)
    zero = np.zeros((k, m, 1), dtype=np.float32)
    cs = np.concatenate([zero, np.cumsum(grey, axis=2)], axis=2)  # (K, M, S+1)

    # Width, polarity and centre from the median profile (robust to occlusions).
    masked = np.where(valid[:, :, None], grey, np.nan)
    with np.errstate(all="ignore"):
        med = np.nanmedian(masked, axis=1)  # (K, S)
    med = np.nan_to_num(med)
    cmed = np.concatenate([np.zeros((k, 1)), np.cumsum(med, axis=1)], axis=1)
    best = np.full(k, -np.inf)
    best_w = np.ones(k, dtype=np.int64)
    best_a = np.zeros(k, dtype=np.int64)
    best_p = np.ones(k, dtype=np.int64)
    for w in range(1, w_max + 1):
        a = np.arange(gap + flank, s_len - w - gap - flank + 1)
        if a.size == 0:
            break
        core = (cmed[:, a + w] - cmed[:, a]) / w
        left = (cmed[:, a - gap] - cmed[:, a - gap - flank]) / flank
        right = (cmed[:, a + w + gap + flank] - cmed[:, a + w + gap]) / flank
        for pol in (1, -1):
            r = np.minimum(pol * (core - left), pol * (core - right))
            i = np.argmax(r, axis=1)
            v = r[np.arange(k), i]
            better = v > best + 1e-6
            best = np.where(better, v, best)
            best_w = np.where(better, w, best_w)
            best_a = np.where(better, a[i], best_a)
            best_p = np.where(better, pol, best_p)

    # Per station: the ridge of that width and polarity near the median's centre.
    rad = max(2, round(3.0 * sc))
    lo_a = gap + flank
    hi_a = s_len - best_w - gap - flank  # (K,)
    da = np.arange(-rad, rad + 1)
    a_idx = np.clip(best_a[:, None] + da[None, :], lo_a, hi_a[:, None])  # (K, R)
    a_idx3 = np.broadcast_to(a_idx[:, None, :], (k, m, a_idx.shape[1]))
    w3 = best_w[:, None, None]
    core = _box(cs, a_idx3, w3)
    left = _box(cs, a_idx3 - gap - flank, flank)
    right = _box(cs, a_idx3 + w3 + gap, flank)
    pol3 = best_p[:, None, None]
    resp = np.minimum(pol3 * (core - left), pol3 * (core - right))  # (K, M, R)
    j = np.argmax(resp, axis=2)
    jj = j[..., None]
    c_st = np.take_along_axis(resp, jj, axis=2)[..., 0]
    r_lo = np.take_along_axis(resp, np.clip(jj - 1, 0, resp.shape[2] - 1), axis=2)[..., 0]
    r_hi = np.take_along_axis(resp, np.clip(jj + 1, 0, resp.shape[2] - 1), axis=2)[..., 0]
    denom = r_lo - 2.0 * c_st + r_hi
    with np.errstate(all="ignore"):
        frac = np.where((denom < -1e-6) & (j > 0) & (j < resp.shape[2] - 1),
                        0.5 * (r_lo - r_hi) / denom, 0.0)
    frac = np.clip(frac, -0.5, 0.5)
    a_st = np.take_along_axis(a_idx3, jj, axis=2)[..., 0]
    centre = a_st + frac + 0.5 * (best_w[:, None] - 1) - t  # offset along the normal, px
    l_st = np.take_along_axis(left, jj, axis=2)[..., 0]
    r_st = np.take_along_axis(right, jj, axis=2)[..., 0]

    with np.errstate(all="ignore"):
        c_valid = np.where(valid, c_st, np.nan)
        contrast = np.nanmedian(c_valid, axis=1)
        dlr = np.where(valid, l_st - r_st, np.nan)
        mad = np.nanmedian(np.abs(dlr - np.nanmedian(dlr, axis=1)[:, None]), axis=1)
    noise = np.maximum(np.nan_to_num(1.4826 * mad / math.sqrt(2.0)), 0.5)
    contrast = np.nan_to_num(contrast)
    thr = np.maximum(np.maximum(3.0 * noise, 0.4 * contrast), 1.5)
    good = valid & (c_st >= thr[:, None])

    # Robust line fit of the centres: t = alpha + beta * (s - s_mid), one outlier pass.
    s = geo.s
    s_mid = 0.5 * (s[:, :1] + s[:, -1:])
    x = s - s_mid
    w_fit = good.astype(float)
    alpha, beta = _wls(x, centre, w_fit)
    resid = centre - (alpha[:, None] + beta[:, None] * x)
    tol = np.maximum(1.5 * sc, 0.5 * best_w)
    w_fit = w_fit * (np.abs(resid) <= tol[:, None])
    alpha, beta = _wls(x, centre, w_fit)
    resid = centre - (alpha[:, None] + beta[:, None] * x)
    n_fit = w_fit.sum(axis=1)
    with np.errstate(all="ignore"):
        rms = np.sqrt((w_fit * resid ** 2).sum(axis=1) / np.maximum(n_fit, 1.0))

    # Colours of the ridge and its flanks, medians over the good stations.
    cs3 = np.concatenate([np.zeros((k, m, 1, 3), dtype=np.float32),
                          np.cumsum(samples, axis=2)], axis=2)
    a3 = a_st[:, :, None, None]
    w4 = best_w[:, None, None, None]

    def box3(a: np.ndarray, w: np.ndarray | int) -> np.ndarray:
        hi = np.take_along_axis(cs3, np.broadcast_to(a + w, (k, m, 1, 3)), axis=2)
        lo = np.take_along_axis(cs3, np.broadcast_to(a, (k, m, 1, 3)), axis=2)
        return ((hi - lo) / w)[:, :, 0, :]

    core3 = box3(a3, w4)
    flank3 = 0.5 * (box3(a3 - gap - flank, flank) + box3(a3 + w4 + gap, flank))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        core_bgr = np.nanmedian(np.where(good[..., None], core3, np.nan), axis=1)
        flank_bgr = np.nanmedian(np.where(good[..., None], flank3, np.nan), axis=1)

    out: list[ProfileFit | None] = []
    min_valid = max(4, m // 3)
    for i, _ln in enumerate(lines):
        if n_valid[i] < min_valid or n_fit[i] < 3 or not math.isfinite(float(alpha[i])):
            out.append(None)
            continue
        nx, ny = geo.normal[i]
        q = []
        for jx in (0, m - 1):
            off = float(alpha[i] + beta[i] * x[i, jx])
            q.append((float(geo.base[i, jx, 0] + off * nx), float(geo.base[i, jx, 1] + off * ny)))
        fitted = ImageLine.from_points(q[0], q[1], width, height)
        if fitted is None:
            out.append(None)
            continue
        # Station positions along the fitted line, measured from its (x1, y1).
        st = geo.base[i] - np.array([fitted.x1, fitted.y1])
        d = np.array([fitted.x2 - fitted.x1, fitted.y2 - fitted.y1]) / max(fitted.length_px, 1e-9)
        cov = float(good[i].sum() / max(n_valid[i], 1))
        cb = core_bgr[i] if colour and np.all(np.isfinite(core_bgr[i])) else np.full(3, np.nan)
        fb = flank_bgr[i] if colour and np.all(np.isfinite(flank_bgr[i])) else np.full(3, np.nan)
        out.append(ProfileFit(
            line=fitted, polarity=int(best_p[i]), width_px=float(best_w[i]),
            contrast=float(contrast[i]), noise=float(noise[i]),
            snr=float(contrast[i] / noise[i]), coverage=cov, residual_px=float(rms[i]),
            core_bgr=tuple(float(v) for v in cb), flank_bgr=tuple(float(v) for v in fb),
            station_s_px=tuple(float(v) for v in st @ d),
            station_ok=tuple(bool(v) for v in good[i])))
    return out


def _wls(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares y = a + b x per row; NaN where fewer than 2 points."""
    sw = w.sum(axis=1)
    with np.errstate(all="ignore"):
        mx = (w * x).sum(axis=1) / sw
        my = (w * y).sum(axis=1) / sw
        sxx = (w * (x - mx[:, None]) ** 2).sum(axis=1)
        sxy = (w * (x - mx[:, None]) * (y - my[:, None])).sum(axis=1)
        b = np.where(sxx > 1e-9, sxy / sxx, 0.0)
        a = my - b * mx
    bad = sw < 2
    return np.where(bad, np.nan, a), np.where(bad, np.nan, b)
