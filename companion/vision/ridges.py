"""Line candidates from thin ridges at several scales (real photographs).

The Canny + top-hat gate of ``lines.gated_edges`` works on the renderer's frames, whose
conductor is the only thin ridge in a quiet scene; on real photographs (foliage, road
texture, a wire of 1 px at 128 px or 12 px close to the camera) its global threshold
keeps either the clutter or nothing. Here a wire is what it is physically: a thin
ridge (brighter or darker than both sides) of roughly constant orientation along a long
straight support.

- Ridge strength at scales sigma in ``ridge_sigmas_px`` (pixels of the image as given,
  scaled with its width like every size in VisionParams): the Hessian's eigenvalues
  l1 (largest magnitude) and l2; a bright ridge has l1 << 0 and l2 ~ 0, a dark one
  l1 >> 0; the strength sigma^2 (|l1| - |l2|) (a blob or a corner has |l2| ~ |l1|),
  the maximum over the scales, per polarity, with the ridge's orientation.
- The strongest ``ridge_top_frac`` of the pixels of each polarity vote in a Hough
  accumulator for lines within ``ridge_vote_tol_deg`` of their own orientation only:
  foliage and gravel (ridges in every direction) spread their votes, a wire stacks
  them on one (rho, theta).
- Accumulator peaks (local maxima) with at least ``ridge_votes_frac`` of the image's
  shorter side are the candidates; the cross-profile fit of ``profiles`` then decides.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.params import VisionParams


def ridge_strength(grey: np.ndarray, sigmas: tuple[float, ...]) -> tuple[np.ndarray, ...]:
    """(bright strength, bright normal angle, dark strength, dark normal angle), float32
    maps; the angle is the ridge's normal in [0, pi)."""
    g = grey.astype(np.float32)
    best = [np.zeros_like(g), np.zeros_like(g), np.zeros_like(g), np.zeros_like(g)]
    for s in sigmas:
        b = cv2.GaussianBlur(g, (0, 0), s)
        # Sobel's second derivatives at ksize 3 are 4x the unit kernel's.
        dxx = cv2.Sobel(b, cv2.CV_32F, 2, 0, ksize=3) * 0.25
        dyy = cv2.Sobel(b, cv2.CV_32F, 0, 2, ksize=3) * 0.25
        dxy = cv2.Sobel(b, cv2.CV_32F, 1, 1, ksize=3) * 0.25
        half_tr = 0.5 * (dxx + dyy)
        root = np.sqrt(0.25 * (dxx - dyy) ** 2 + dxy * dxy)
        hi, lo = half_tr + root, half_tr - root  # eigenvalues, hi >= lo
        # Eigenvector of hi: angle 0.5 atan2(2 dxy, dxx - dyy).
        phi = 0.5 * np.arctan2(2.0 * dxy, dxx - dyy)
        k = s * s
        bright = k * np.maximum(-lo - np.abs(hi), 0.0)  # normal along lo's eigenvector
        dark = k * np.maximum(hi - np.abs(lo), 0.0)  # normal along hi's eigenvector
        for strength, angle, si, ai in ((bright, phi + 0.5 * math.pi, 0, 1), (dark, phi, 2, 3)):
            take = strength > best[si]
            best[si] = np.where(take, strength, best[si])
            best[ai] = np.where(take, np.mod(angle, math.pi), best[ai])
    return tuple(best)


@numba.njit(cache=True)
def _oriented_hough(ys: np.ndarray, xs: np.ndarray, angles: np.ndarray, n_theta: int,
                    rho_max: int, tol_bins: int) -> np.ndarray:
    """Votes (n_theta, 2 rho_max + 1): each pixel for the lines through it whose normal
    is within tol_bins of its own (normal angle theta = i pi / n_theta)."""
    acc = np.zeros((n_theta, 2 * rho_max + 1), np.int32)
    cos_t = np.cos(np.arange(n_theta) * np.pi / n_theta)
    sin_t = np.sin(np.arange(n_theta) * np.pi / n_theta)
    for i in range(ys.size):
        c = int(round(angles[i] / np.pi * n_theta))  # noqa: RUF046 (numba)
        for d in range(-tol_bins, tol_bins + 1):
            t = c + d
            if t < 0:
                t += n_theta
            elif t >= n_theta:
                t -= n_theta
            r = xs[i] * cos_t[t] + ys[i] * sin_t[t]
            ri = int(round(r)) + rho_max  # noqa: RUF046 (numba)
            if 0 <= ri < acc.shape[1]:
                acc[t, ri] += 1
    return acc


@numba.njit(cache=True)
def _peaks(acc: np.ndarray, min_votes: int, win_t: int, win_r: int,
           max_peaks: int) -> np.ndarray:
    """Local maxima (theta index, rho index, votes) of acc, most votes first."""
    n_t, n_r = acc.shape
    found = []
    for t in range(n_t):
        for r in range(n_r):
            v = acc[t, r]
            if v < min_votes:
                continue
            ok = True
            for dt in range(-win_t, win_t + 1):
                tt = (t + dt) % n_t
                for dr in range(-win_r, win_r + 1):
                    rr = r + dr
                    if 0 <= rr < n_r and (dt != 0 or dr != 0):
                        w = acc[tt, rr]
                        # Ties: the first in scan order is the peak.
                        if w > v or (w == v and (tt * n_r + rr) < (t * n_r + r)):
                            ok = False
                            break
                if not ok:
                    break
            if ok:
                found.append((v, t, r))
    found.sort(reverse=True)
    n = min(max_peaks, len(found))
    out = np.empty((n, 3), np.int64)
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = found[i][1], found[i][2], found[i][0]
    return out


def ridge_candidates(bgr: np.ndarray, params: VisionParams) -> list[tuple[ImageLine, int]]:
    """Line candidates (line, votes) from the ridges of both polarities (module doc)."""
    h, w = bgr.shape[:2]
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if bgr.ndim == 3 else bgr
    sc = params.scale(w)
    sigmas = tuple(max(0.7, s * sc) for s in params.ridge_sigmas_px)
    maps = ridge_strength(grey, sigmas)
    # The image border is a step to the filters' reflected padding: no ridge there.
    b = min(math.ceil(2.0 * max(sigmas)) + 1, min(w, h) // 4)
    for m in (maps[0], maps[2]):
        m[:b, :] = 0.0
        m[-b:, :] = 0.0
        m[:, :b] = 0.0
        m[:, -b:] = 0.0
    n_theta = 180
    rho_max = math.ceil(math.hypot(w, h))
    tol = max(1, round(params.ridge_vote_tol_deg * n_theta / 180.0))
    min_votes = max(8, round(params.ridge_votes_frac * min(w, h)))
    out: list[tuple[ImageLine, int]] = []
    for strength, angle in ((maps[0], maps[1]), (maps[2], maps[3])):
        flat = strength.reshape(-1)
        k = max(1, int(params.ridge_top_frac * flat.size))
        thr = float(np.partition(flat, flat.size - k)[flat.size - k])
        thr = max(thr, params.ridge_min_strength)
        ys, xs = np.nonzero(strength >= thr)
        if ys.size < min_votes:
            continue
        acc = _oriented_hough(ys.astype(np.float64), xs.astype(np.float64),
                              angle[ys, xs].astype(np.float64), n_theta, rho_max, tol)
        for t, r, v in _peaks(acc, min_votes, 2, 3, params.ridge_max_peaks).tolist():
            ln = ImageLine.from_normal(float(r - rho_max), t * math.pi / n_theta, w, h)
            if ln is not None:
                out.append((ln, int(v)))
    return out
