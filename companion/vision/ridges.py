"""Line candidates from thin ridges at several scales (real photographs).

The Canny + top-hat gate of ``lines.gated_edges`` works on the renderer's frames, whose
conductor is the only thin ridge in a quiet scene; on real photographs (foliage, road
texture, a wire of 1 px at 128 px or 12 px close to the camera) its global threshold
keeps either the clutter or nothing. Here a wire is what it is physically: a thin
ridge (brighter or darker than both sides) of roughly constant orientation along a long
straight support.

- Ridge strength (on the grey image, or the strongest of the colour planes') at
  scales sigma in ``ridge_sigmas_px`` (pixels of the image as
  processed, NOT scaled with its width: a wire is a few pixels wide in a 128 px frame
  and in a 640 px one alike): the Hessian's eigenvalues
  l1 (largest magnitude) and l2; a bright ridge has l1 << 0 and l2 ~ 0, a dark one
  l1 >> 0; the strength sigma^2 (|l1| - |l2|) (a blob or a corner has |l2| ~ |l1|),
  the maximum over the scales, per polarity, with the ridge's orientation.
- The strongest ``ridge_top_frac`` of the pixels of each polarity vote in a Hough
  accumulator for lines within ``ridge_vote_tol_deg`` of their own orientation only:
  foliage and gravel (ridges in every direction) spread their votes, a wire stacks
  them on one (rho, theta).
- Accumulator peaks (local maxima) with at least ``ridge_votes_frac`` of the image's
  shorter side are the candidates; the cross-profile fit of ``profiles`` then decides.
- Each ridge pixel explains one line: the peaks are taken greedily, the strongest
  first, and the pixels on a taken line (within ``_SUPPORT_PX``, of its orientation)
  withdraw their votes before the next (``_greedy_peaks``). A strong short structure
  (a forest edge, a kerb, a pole) votes for a fan of lines through it a few degrees
  apart, each a local maximum of the accumulator a few bins from the next: left alone
  the fan takes the whole ``ridge_max_peaks`` budget and the wires elsewhere in the
  frame never become candidates. A wire crossing a taken line loses only the few
  pixels at the crossing; converging conductors (a vanishing point in view) stay
  separate lines.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.params import VisionParams


@numba.njit(cache=True, nogil=True)
def _hessian_ridges(b: np.ndarray, k: float, best: np.ndarray) -> None:
    """Fold one scale's ridges into best (6, H, W): bright strength and the winning
    scale's (dxx - dyy, 2 dxy), then the same for dark ridges (b: the image blurred at
    that scale, k its sigma^2). Central second differences; the border stays 0."""
    h, w = b.shape
    for y in range(1, h - 1):
        for x in range(1, w - 1):
            c = b[y, x]
            dxx = b[y, x + 1] - 2.0 * c + b[y, x - 1]
            dyy = b[y + 1, x] - 2.0 * c + b[y - 1, x]
            dxy = 0.25 * (b[y + 1, x + 1] - b[y + 1, x - 1] - b[y - 1, x + 1]
                          + b[y - 1, x - 1])
            half_tr = 0.5 * (dxx + dyy)
            root = np.sqrt(0.25 * (dxx - dyy) ** 2 + dxy * dxy)
            hi = half_tr + root  # eigenvalues, hi >= lo
            lo = half_tr - root
            bright = k * (-lo - abs(hi))  # a bright ridge: lo << 0, hi ~ 0
            dark = k * (hi - abs(lo))
            if bright > best[0, y, x]:
                best[0, y, x], best[1, y, x], best[2, y, x] = bright, dxx - dyy, 2.0 * dxy
            if dark > best[3, y, x]:
                best[3, y, x], best[4, y, x], best[5, y, x] = dark, dxx - dyy, 2.0 * dxy


def ridge_strength(image: np.ndarray, sigmas: tuple[float, ...]) -> np.ndarray:
    """(6, H, W) float32: bright strength sigma^2 (|l1| - |l2|) >= 0 (the maximum over
    the scales, and over the planes of a colour image) and its scale's
    (dxx - dyy, 2 dxy), then the same for dark ridges. The normal of a dark ridge is at
    0.5 atan2(2 dxy, dxx - dyy) (the eigenvector of the larger eigenvalue), a bright
    ridge's at that plus pi/2."""
    planes = [image] if image.ndim == 2 else [image[:, :, c] for c in range(image.shape[2])]
    best = np.zeros((6, *image.shape[:2]), np.float32)
    for plane in planes:  # (one plane at a time: the 2-D kernel vectorises)
        g = plane.astype(np.float32)
        for s in sigmas:
            _hessian_ridges(cv2.GaussianBlur(g, (0, 0), s), float(s * s), best)
    return best


@numba.njit(cache=True, nogil=True)
def _oriented_hough(ys: np.ndarray, xs: np.ndarray, angles: np.ndarray, n_theta: int,
                    rho_max: int, tol_bins: int) -> np.ndarray:
    """Votes (n_theta, 2 rho_max + 1): each pixel for the lines through it whose normal
    is within tol_bins of its own (normal angle theta = i pi / n_theta)."""
    acc = np.zeros((n_theta, 2 * rho_max + 1), np.int32)
    cos_t = np.cos(np.arange(n_theta) * np.pi / n_theta)
    sin_t = np.sin(np.arange(n_theta) * np.pi / n_theta)
    for i in range(ys.size):
        _vote(acc, xs[i], ys[i], angles[i], rho_max, tol_bins, cos_t, sin_t, 1)
    return acc


@numba.njit(cache=True, nogil=True)
def _vote(acc: np.ndarray, x: float, y: float, angle: float, rho_max: int, tol_bins: int,
          cos_t: np.ndarray, sin_t: np.ndarray, delta: int) -> None:
    """Add delta to one pixel's votes in acc: the lines through (x, y) whose normal is
    within tol_bins of its own (``_oriented_hough`` casts them, ``_greedy_peaks`` takes
    them back)."""
    n_theta = cos_t.size
    c = int(round(angle / np.pi * n_theta))  # noqa: RUF046 (numba)
    for d in range(-tol_bins, tol_bins + 1):
        t = c + d
        if t < 0:
            t += n_theta
        elif t >= n_theta:
            t -= n_theta
        ri = int(round(x * cos_t[t] + y * sin_t[t])) + rho_max  # noqa: RUF046 (numba)
        if 0 <= ri < acc.shape[1]:
            acc[t, ri] += delta


#: A ridge pixel within this distance (px) of a taken line, of its orientation, supports
#: it (``_greedy_peaks``).
_SUPPORT_PX = 1.5


@numba.njit(cache=True, nogil=True)
def _greedy_peaks(acc: np.ndarray, ys: np.ndarray, xs: np.ndarray, angles: np.ndarray,
                  n_theta: int, rho_max: int, tol_bins: int, min_votes: int,
                  max_peaks: int) -> np.ndarray:
    """Up to max_peaks (theta index, rho index, votes) of acc (``_oriented_hough`` of the
    pixels ys, xs, angles), greedily: the maximum, then the pixels supporting its line
    (within _SUPPORT_PX of it and within tol_bins of its normal) withdraw all their votes,
    and so on while a maximum has min_votes. acc is modified."""
    cos_t = np.cos(np.arange(n_theta) * np.pi / n_theta)
    sin_t = np.sin(np.arange(n_theta) * np.pi / n_theta)
    used = np.zeros(ys.size, np.bool_)
    out = np.empty((max_peaks, 3), np.int64)
    n = 0
    while n < max_peaks:
        k = int(np.argmax(acc))
        t0, r0 = k // acc.shape[1], k % acc.shape[1]
        v0 = acc[t0, r0]
        if v0 < min_votes:
            break
        out[n, 0], out[n, 1], out[n, 2] = t0, r0, v0
        n += 1
        rho0 = float(r0 - rho_max)
        for i in range(ys.size):
            if used[i]:
                continue
            c = int(round(angles[i] / np.pi * n_theta))  # noqa: RUF046 (numba)
            d = abs(c - t0) % n_theta
            if min(d, n_theta - d) > tol_bins:
                continue
            if abs(xs[i] * cos_t[t0] + ys[i] * sin_t[t0] - rho0) > _SUPPORT_PX:
                continue
            used[i] = True
            _vote(acc, xs[i], ys[i], angles[i], rho_max, tol_bins, cos_t, sin_t, -1)
        acc[t0, r0] = min(acc[t0, r0], 0)  # (never taken twice)
    return out[:n].copy()


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, nogil=True)
def _ridge_centres(strength: np.ndarray, cx: np.ndarray, cy: np.ndarray, turn: float,
                   min_strength: float, border: int):
    """(``radon``) Every ridge centre pixel (ys, xs, normal angles) of at least
    min_strength inside ``border``: ``_strongest`` with frac 1, in one pass."""
    h, w = strength.shape
    n_max = h * w
    ys = np.empty(n_max)
    xs = np.empty(n_max)
    out = np.empty(n_max)
    bright = turn != 0.0
    i = 0
    for y in range(max(border, 1), h - max(border, 1)):
        for x in range(max(border, 1), w - max(border, 1)):
            v = strength[y, x]
            if v < min_strength or v <= 0.0:
                continue
            if _ridge_centre(strength, cx, cy, y, x, bright):
                ys[i], xs[i] = y, x
                out[i] = (0.5 * np.arctan2(cy[y, x], cx[y, x]) + turn) % np.pi
                i += 1
    return ys[:i].copy(), xs[:i].copy(), out[:i].copy()


#: cos^2 of the 2 phi at which a normal's component crosses the 8-neighbour quantisation's
#: 0.3827 (sin 22.5 deg): c2 = cos 2 phi = +-(1 - 2 x 0.3827^2) there.
_SECTOR_C2_SQ = (1.0 - 2.0 * 0.3827 * 0.3827) ** 2


@numba.njit(cache=True, nogil=True, inline="always")
def _ridge_centre(strength: np.ndarray, cx: np.ndarray, cy: np.ndarray, y: int, x: int,
                  bright: bool) -> bool:
    """Is (y, x) at least as strong as its two neighbours along the ridge's normal? The
    normal (cos phi, sin phi) from (cos 2 phi, sin 2 phi) = (cx, cy) / r, quantised to
    the 8 neighbours (22.5 deg sectors: a component under 0.3827 is 0), turned by pi / 2
    for a bright ridge. Without a square root: cos phi >= 0, sin phi has cy's sign, and
    a component is under 0.3827 exactly where |cos 2 phi| > 1 - 2 x 0.3827^2 with cos
    2 phi's sign (negative: cos phi small; positive: sin phi small), compared squared."""
    a = float(cx[y, x])
    c = float(cy[y, x])
    rr = a * a + c * c
    far = a * a > _SECTOR_C2_SQ * rr
    small_cos = rr > 0.0 and far and a < 0.0
    small_sin = rr == 0.0 or (far and a > 0.0)  # (r = 0: phi = 0)
    negative = c < 0.0
    if bright:  # (cos, sin) -> (-sin, cos)
        dx = 0 if small_sin else (1 if negative else -1)
        dy = 0 if small_cos else 1
    else:
        dx = 0 if small_cos else 1
        dy = 0 if small_sin else (-1 if negative else 1)
    v = strength[y, x]
    return v >= strength[y + dy, x + dx] and v >= strength[y - dy, x - dx]


@numba.njit(cache=True, nogil=True)
def _strongest(strength: np.ndarray, cx: np.ndarray, cy: np.ndarray, turn: float,
               frac: float, min_strength: float, border: int):
    """The ridge centre pixels (ys, xs, normal angles) among the strongest ``frac`` of
    the image's pixels, inside ``border``, at least min_strength. A centre pixel is
    at least as strong as its two neighbours along its normal (non-maximum
    suppression): a wide band gives one line of pixels, not its whole area, so that
    the pixel budget goes to many ridges, thin or wide."""
    h, w = strength.shape
    keep = np.zeros((h, w), np.bool_)
    top = 0.0
    bright = turn != 0.0
    for y in range(max(border, 1), h - max(border, 1)):
        for x in range(max(border, 1), w - max(border, 1)):
            v = strength[y, x]
            if v < min_strength or v <= 0.0:
                continue  # (below the threshold whatever it is)
            if _ridge_centre(strength, cx, cy, y, x, bright):
                keep[y, x] = True
                top = max(top, v)
    n_bins = 1024
    hist = np.zeros(n_bins + 1, np.int64)
    scale = n_bins / top if top > 0.0 else 0.0
    for y in range(h):
        for x in range(w):
            if keep[y, x]:
                hist[int(strength[y, x] * scale)] += 1
    want = max(1, int(frac * h * w))
    acc = 0
    thr = 0.0
    for i in range(n_bins, -1, -1):
        acc += hist[i]
        if acc >= want:
            thr = i / scale if scale > 0.0 else 0.0
            break
    thr = max(thr, min_strength)
    count = 0
    for y in range(h):
        for x in range(w):
            if keep[y, x] and strength[y, x] >= thr:
                count += 1
    ys = np.empty(count)
    xs = np.empty(count)
    out = np.empty(count)
    i = 0
    for y in range(h):
        for x in range(w):
            if keep[y, x] and strength[y, x] >= thr:
                ys[i], xs[i] = y, x
                out[i] = (0.5 * np.arctan2(cy[y, x], cx[y, x]) + turn) % np.pi
                i += 1
    return ys, xs, out


@numba.njit(cache=True, nogil=True)
def _chords(n_theta: int, rho_max: int, lo: float, hi_u: float, hi_v: float) -> np.ndarray:
    """(``radon``) Chord length (n_theta, 2 rho_max + 1) of each line u cos + v sin = rho (theta =
    i pi / n_theta, rho = j - rho_max) inside [lo, hi_u] x [lo, hi_v]."""
    out = np.zeros((n_theta, 2 * rho_max + 1))
    for i in range(n_theta):
        th = i * np.pi / n_theta
        c, s = np.cos(th), np.sin(th)
        for j in range(2 * rho_max + 1):
            rho = j - rho_max
            u0, v0 = rho * c, rho * s
            t_lo, t_hi = -1e18, 1e18
            if abs(s) < 1e-12:
                if not lo <= u0 <= hi_u:
                    continue
            else:
                a, b = (lo - u0) / -s, (hi_u - u0) / -s
                t_lo, t_hi = min(a, b), max(a, b)
            if abs(c) < 1e-12:
                if not lo <= v0 <= hi_v:
                    continue
            else:
                a, b = (lo - v0) / c, (hi_v - v0) / c
                t_lo, t_hi = max(t_lo, min(a, b)), min(t_hi, max(a, b))
            if t_hi > t_lo:
                out[i, j] = t_hi - t_lo
    return out


@numba.njit(cache=True, nogil=True)
def _excess(acc: np.ndarray, chord: np.ndarray, min_chord: float,
            rate_t: np.ndarray) -> np.ndarray:
    """(``radon``) z-score x 10 (int32) of each accumulator cell against its theta's median vote
    rate (cells with a chord under min_chord: 0); rate_t (n_theta) receives the rates."""
    n_t, n_r = acc.shape
    z = np.zeros((n_t, n_r), np.int32)
    rates = np.empty(n_r)
    rate_t[:] = 0.0
    for t in range(n_t):
        n = 0
        for r in range(n_r):
            if chord[t, r] >= min_chord:
                rates[n] = acc[t, r] / chord[t, r]
                n += 1
        if n == 0:
            continue
        rate = np.median(rates[:n])
        rate_t[t] = rate
        for r in range(n_r):
            ln = chord[t, r]
            if ln >= min_chord:
                mu = rate * ln
                z[t, r] = int(10.0 * (acc[t, r] - mu) / np.sqrt(mu + 1.0))
    return z


#: Ridge centre pixels of one polarity: ys, xs (float) and normal angles, raster order.
Centres = tuple[np.ndarray, np.ndarray, np.ndarray]


def ridge_border(sigmas: tuple[float, ...], width: int, height: int) -> int:
    """The image border where no ridge is taken: a step to the filters' reflected
    padding."""
    return min(math.ceil(2.0 * max(sigmas)) + 1, min(width, height) // 4)


def ridge_centres(maps: np.ndarray, min_strength: float, border: int,
                  ) -> tuple[Centres, Centres]:
    """Every ridge centre pixel of ``maps`` (``ridge_strength``) of at least
    min_strength inside border, bright then dark: found once for a frame, for both the
    ridge search (``ridge_candidates``, its strongest) and the line integral
    (``radon.radon_lines``, all of them above its own floor)."""
    return (_ridge_centres(maps[0], maps[1], maps[2], 0.5 * math.pi, min_strength, border),
            _ridge_centres(maps[3], maps[4], maps[5], 0.0, min_strength, border))


def centres_above(strength: np.ndarray, centres: Centres, min_strength: float) -> Centres:
    """The centres of at least min_strength."""
    ys, xs, angles = centres
    keep = strength[ys.astype(np.intp), xs.astype(np.intp)] >= min_strength
    return ys[keep], xs[keep], angles[keep]


def _top_centres(strength: np.ndarray, centres: Centres, frac: float,
                 min_strength: float) -> Centres:
    """``_strongest`` from the frame's centres (the same pixels, in the same order): a
    1024-bin histogram of their strength from 0 to the top, the threshold the bin where
    the count from the top reaches frac of the image's pixels (at least min_strength)."""
    ys, xs, angles = centres
    v = strength[ys.astype(np.intp), xs.astype(np.intp)].astype(np.float64)
    sel = (v >= min_strength) & (v > 0.0)
    if not sel.any():
        return ys[:0], xs[:0], angles[:0]
    n_bins = 1024
    scale = n_bins / float(v[sel].max())
    hist = np.bincount((v[sel] * scale).astype(np.int64), minlength=n_bins + 1)
    want = max(1, int(frac * strength.size))
    reached = np.cumsum(hist[::-1]) >= want
    thr = (n_bins - int(np.argmax(reached))) / scale if reached.any() else 0.0
    keep = sel & (v >= max(thr, min_strength))
    return ys[keep], xs[keep], angles[keep]


def grey_ridge_strength(bgr: np.ndarray, sigmas: tuple[float, ...]) -> np.ndarray:
    """``ridge_strength`` of the grey image of bgr."""
    return ridge_strength(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if bgr.ndim == 3 else bgr,
                          sigmas)


def ridge_candidates(bgr: np.ndarray, params: VisionParams, *, colour_planes: bool = False,
                     grey_maps: np.ndarray | None = None,
                     centres: tuple[Centres, Centres] | None = None,
                     ) -> list[tuple[ImageLine, int]]:
    """Line candidates (line, votes) from the ridges of both polarities (module doc);
    with ``colour_planes`` the strength is the strongest of the B, G and R planes'
    (three times the cost) instead of the grey image's (``grey_maps`` if given: the
    ``grey_ridge_strength`` at ``ridge_sigmas_px``, computed once for this and ``radon``;
    ``centres``: its ``ridge_centres`` at ``ridge_border``, of a floor at most
    ``ridge_min_strength``)."""
    h, w = bgr.shape[:2]
    sigmas = params.ridge_sigmas_px
    if colour_planes and bgr.ndim == 3:
        # Each colour plane: a white wire over a yellow field barely differs from it in
        # grey but stands out in blue.
        maps = ridge_strength(bgr, sigmas)
        centres = None
    elif grey_maps is not None:
        maps = grey_maps
    else:
        maps = grey_ridge_strength(bgr, sigmas)
        centres = None
    b = ridge_border(sigmas, w, h)
    n_theta = 180
    rho_max = math.ceil(math.hypot(w, h))
    tol = max(1, round(params.ridge_vote_tol_deg * n_theta / 180.0))
    min_votes = max(8, round(params.ridge_votes_frac * min(w, h)))
    out: list[tuple[ImageLine, int]] = []
    for i, (strength, cx, cy, turn) in enumerate(((maps[0], maps[1], maps[2], 0.5 * math.pi),
                                                  (maps[3], maps[4], maps[5], 0.0))):
        if centres is not None:
            ys, xs, angles = _top_centres(strength, centres[i], params.ridge_top_frac,
                                          params.ridge_min_strength)
        else:
            ys, xs, angles = _strongest(strength, cx, cy, turn, params.ridge_top_frac,
                                        params.ridge_min_strength, b)
        if ys.size < min_votes:
            continue
        acc = _oriented_hough(ys, xs, angles, n_theta, rho_max, tol)
        for t, r, v in _greedy_peaks(acc, ys, xs, angles, n_theta, rho_max, tol, min_votes,
                                     params.ridge_max_peaks).tolist():
            ln = ImageLine.from_normal(float(r - rho_max), t * math.pi / n_theta, w, h)
            if ln is not None:
                out.append((ln, int(v)))
    return out
