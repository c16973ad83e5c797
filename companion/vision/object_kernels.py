"""Compiled (numba) inner loops of the object detector in the band along a line.

The band's per-column background, its object mask, the blob statistics and filters and
the conductor-occlusion test (objects.py, band_scan.py) are loops with medians and small
sorts: as numpy they are many tiny array operations per frame, whose call overhead
dominates; compiled they are one call each. ``cache=True``: the machine code is kept in
``missions.numba_cache``'s directory, keyed by every compiled source, since
``band_scan`` compiles these functions into its own (numba alone would only notice edits
to band_scan.py). The numpy-level meaning of each output is documented in ``objects.py``.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _insertion_sort(v: np.ndarray, n: int) -> None:
    """Sort v[:n] in place (n is a few tens: faster than np.sort and no allocation)."""
    for i in range(1, n):
        x = v[i]
        j = i - 1
        while j >= 0 and v[j] > x:
            v[j + 1] = v[j]
            j -= 1
        v[j + 1] = x


@numba.njit(cache=True)
def _median(buf: np.ndarray, n: int) -> float:
    """Median of buf[:n] (sorts it in place)."""
    if n == 0:
        return np.nan
    _insertion_sort(buf, n)
    return 0.5 * (buf[(n - 1) // 2] + buf[n // 2])


@numba.njit(cache=True)
def _usable(mode: int, excluded: bool, valid: bool) -> bool:
    return (mode == 0 and not excluded) or (mode == 1 and valid) or mode == 2


@numba.njit(cache=True)
def _keyed_counting_sort(vals: np.ndarray, n: int, lo: int, spread: int, hist: np.ndarray,
                         out: np.ndarray) -> None:
    """out[:n] = value * 256 + index of vals[:n] (in lo..lo + spread), sorted: by
    value, then index (a stable counting sort; n < 256)."""
    for v in range(spread + 1):
        hist[v] = 0
    for i in range(n):
        hist[vals[i] - lo] += 1
    acc = 0
    for v in range(spread + 1):
        cnt = hist[v]
        hist[v] = acc
        acc += cnt
    for i in range(n):
        v = vals[i] - lo
        out[hist[v]] = vals[i] * 256 + i
        hist[v] += 1


@numba.njit(cache=True)
def _kth_smallest(vals: np.ndarray, n: int, k: int, hist: np.ndarray) -> int:
    """The k-th smallest (from 0) of vals[:n], integers in 0..255, by counting."""
    lo, hi = 255, 0
    for i in range(n):
        lo, hi = min(lo, vals[i]), max(hi, vals[i])
    for v in range(hi - lo + 1):
        hist[v] = 0
    for i in range(n):
        hist[vals[i] - lo] += 1
    seen = 0
    for v in range(hi - lo + 1):
        seen += hist[v]
        if seen > k:
            return lo + v
    return hi


@numba.njit(cache=True)
def column_background(band: np.ndarray, exclude: np.ndarray, valid: np.ndarray, tol: int,
                      step: int, q: float, todo: np.ndarray, dist: np.ndarray,
                      level: np.ndarray, bg: np.ndarray) -> None:
    """Per-column background of a band (rows along the line), see objects.py; updates
    ``dist``, ``level`` and ``bg`` in place for the columns in ``todo`` (and the
    distances of their neighbours within tol).

    band (R, C, 3) uint8; exclude, valid (R, C) bool. On every step-th row, per column,
    the background is the middle of the tightest half of the non-excluded values (a
    shorth; the valid rows if fewer than a quarter remain, all sampled rows if fewer
    than a quarter are valid) in the channel with the largest range, and the medians of
    the other channels over that half. dist (R, C)
    uint8: distance of each pixel to the nearest background of the columns within
    +-tol (sum of channel differences, saturating); level (C,): the q-quantile of that
    distance per column over the sampled rows; bg (C, 3) int64.
    """
    r_n, c_n, _ = band.shape
    r_s = (r_n + step - 1) // step
    buf = np.empty(r_s, np.int64)
    rows = np.empty(r_s, np.int64)
    sel = np.empty(r_s, np.int64)
    vals = np.empty((3, r_s), np.int64)
    hist = np.empty(256, np.int64)
    key_lo = 0
    # Per column, which sampled rows it is modelled on: 0 the non-excluded, 1 the
    # valid, 2 all of them.
    mode = np.zeros(c_n, np.int64)
    enough = max(4, r_s // 4)
    for c in range(c_n):
        n_ok = 0
        n_valid = 0
        for i in range(r_s):
            n_ok += not exclude[i * step, c]
            n_valid += valid[i * step, c]
        mode[c] = 0 if n_ok >= enough else (1 if n_valid >= enough else 2)
        if not todo[c]:
            continue
        n = 0
        for i in range(r_s):
            r = i * step
            if _usable(mode[c], exclude[r, c], valid[r, c]):
                rows[n] = r
                n += 1
        # The shorth in the channel that varies most: the others are the medians over
        # the same rows, so that a column holding two colours (the pad and the ground,
        # half of it each) gets one of them, not a mix of channels from both.
        spread = -1
        key = 0
        for ch in range(3):
            lo, hi = 255, 0
            for i in range(n):
                v = np.int64(band[rows[i], c, ch])
                vals[ch, i] = v
                lo, hi = min(lo, v), max(hi, v)
            if hi - lo > spread:
                spread, key, key_lo = hi - lo, ch, lo
        # By value, then sample index (a counting sort: values are 0..255).
        _keyed_counting_sort(vals[key], n, key_lo, spread, hist, buf)
        half = n // 2 + 1
        best = 1 << 30
        i0 = 0
        for i in range(n - half + 1):
            d = (buf[i + half - 1] >> 8) - (buf[i] >> 8)
            if d < best:
                best, i0 = d, i
        bg[c, key] = buf[i0 + half // 2] >> 8
        for ch in range(3):
            if ch == key:
                continue
            for j in range(half):
                sel[j] = vals[ch, buf[i0 + j] & 255]
            bg[c, ch] = _kth_smallest(sel, half, half // 2, hist)
    near = np.zeros(c_n, np.bool_)
    for c in range(c_n):
        if todo[c]:
            for cc in range(max(c - tol, 0), min(c + tol, c_n - 1) + 1):
                near[cc] = True
    # Distances: per shift, one branch-free pass over a row (the background padded by
    # its edge columns, so that a shift past the band's edge repeats the edge's).
    bp = np.empty((3, c_n + 2 * tol), np.int32)
    for i in range(c_n + 2 * tol):
        for ch in range(3):
            bp[ch, i] = bg[min(max(i - tol, 0), c_n - 1), ch]
    px = np.empty((3, c_n), np.int32)
    best = np.empty(c_n, np.int32)
    for r in range(r_n):
        for c in range(c_n):
            px[0, c], px[1, c], px[2, c] = band[r, c, 0], band[r, c, 1], band[r, c, 2]
            best[c] = 255
        for sh in range(2 * tol + 1):
            for c in range(c_n):
                d = (abs(px[0, c] - bp[0, c + sh]) + abs(px[1, c] - bp[1, c + sh])
                     + abs(px[2, c] - bp[2, c + sh]))
                best[c] = min(best[c], d)
        for c in range(c_n):
            if near[c]:
                dist[r, c] = best[c]
    # Texture level: the k-th smallest sampled distance, k = int(q (n - 1)), counted
    # from a histogram (distances are 0..255).
    hist = np.zeros(256, np.int64)
    for c in range(c_n):
        if not near[c]:
            continue
        hist[:] = 0
        n = 0
        for i in range(r_s):
            r = i * step
            if _usable(mode[c], exclude[r, c], valid[r, c]):
                hist[dist[r, c]] += 1
                n += 1
        k = int(q * (n - 1))
        v = 0
        seen = hist[0]
        while seen <= k:
            v += 1
            seen += hist[v]
        level[c] = v


@numba.njit(cache=True)
def _dilate3(m: np.ndarray) -> np.ndarray:
    """3x3 dilation of a boolean image (outside counts as False): a row pass, then a
    column pass, both branch-free."""
    r_n, c_n = m.shape
    h = np.zeros((r_n, c_n), np.bool_)
    for r in range(r_n):
        for c in range(c_n):
            h[r, c] = (m[r, max(c - 1, 0)] or m[r, c] or m[r, min(c + 1, c_n - 1)])
    out = np.zeros((r_n, c_n), np.bool_)
    for r in range(r_n):
        for c in range(c_n):
            out[r, c] = (h[max(r - 1, 0), c] or h[r, c] or h[min(r + 1, r_n - 1), c])
    return out


@numba.njit(cache=True)
def object_mask(band: np.ndarray, valid: np.ndarray, tol: int, step: int, q: float,
                q_sigma: float, k_seed: float, k_low: float, min_diff: float, min_rel: float,
                c0: int, reach: int, win: int, explained: np.ndarray):
    """Anomaly mask of a band (see objects.detect_objects), before the morphology.

    Two passes of ``column_background`` (the second without what the first found
    strongly anomalous, dilated by one pixel, when that is over 1 % of the band);
    texture level floored by max(min_diff, min_rel * background brightness); seeds
    above k_seed levels, grown by one pixel into pixels above k_low levels; the
    conductor's columns c0 +- reach bridged where the mask lies within win columns on
    both sides. ``explained`` (R, C) uint8, if that shape: distances to another model
    of the band; a pixel is as far from the background as the nearer of the two.
    Returns (mask uint8 0/1, seeds bool, dist, level, background).
    """
    r_n, c_n, _ = band.shape
    exclude = np.empty((r_n, c_n), np.bool_)
    for r in range(r_n):
        for c in range(c_n):
            exclude[r, c] = not valid[r, c]
    dist = np.zeros((r_n, c_n), np.uint8)
    level = np.zeros(c_n, np.float32)
    bg = np.zeros((c_n, 3), np.int64)
    todo = np.ones(c_n, np.bool_)
    column_background(band, exclude, valid, tol, step, q, todo, dist, level, bg)
    scale = level * (0.674 / q_sigma)
    # The lower quartile of the texture levels, over the columns modelled on their own
    # valid pixels (a column without enough of them was modelled on all its rows).
    r_s = (r_n + step - 1) // step
    own = np.empty(c_n, np.float32)
    n_own = 0
    for c in range(c_n):
        n_ok = 0
        for i in range(r_s):
            if valid[i * step, c]:
                n_ok += 1
        if n_ok >= max(4, r_s // 4):
            own[n_own] = scale[c]
            n_own += 1
    if n_own == 0:
        return (np.zeros((r_n, c_n), np.uint8), np.zeros((r_n, c_n), np.bool_), dist,
                scale.astype(np.float32), bg.astype(np.uint8))
    q25 = np.sort(own[:n_own])[n_own // 4]
    strong = 0
    first = np.zeros((r_n, c_n), np.bool_)
    thr = np.empty(c_n)
    for c in range(c_n):
        thr[c] = k_seed * min(scale[c], q25)
    for r in range(r_n):
        for c in range(c_n):
            first[r, c] = valid[r, c] and dist[r, c] > thr[c]
            strong += first[r, c]
    if strong > 0.01 * r_n * c_n:
        # Second pass, only for the columns where enough rows are now excluded to
        # move their background (the others would come out the same).
        n_ex = np.zeros(c_n, np.int64)
        near_first = _dilate3(first)
        for r in range(r_n):
            for c in range(c_n):
                ex = not valid[r, c]
                if not ex and near_first[r, c]:
                    ex = True
                    n_ex[c] += 1
                exclude[r, c] = ex
        for c in range(c_n):
            todo[c] = n_ex[c] > 0.02 * r_n
        column_background(band, exclude, valid, tol, step, q, todo, dist, level, bg)
        scale = level * (0.674 / q_sigma)
    for c in range(c_n):
        bright = float(bg[c, 0]) + float(bg[c, 1]) + float(bg[c, 2])
        scale[c] = max(scale[c], max(min_diff, min_rel * bright) / k_seed)
    if explained.shape == dist.shape:
        for r in range(r_n):
            for c in range(c_n):
                dist[r, c] = min(dist[r, c], explained[r, c])
    seeds = np.zeros((r_n, c_n), np.bool_)
    thr_low = np.empty(c_n)
    for c in range(c_n):
        thr[c] = k_seed * scale[c]
        thr_low[c] = k_low * scale[c]
    for r in range(r_n):
        for c in range(c_n):
            seeds[r, c] = valid[r, c] and dist[r, c] > thr[c]
    near_seed = _dilate3(seeds)
    mask = np.zeros((r_n, c_n), np.uint8)
    for r in range(r_n):
        for c in range(c_n):
            mask[r, c] = seeds[r, c] or (valid[r, c] and dist[r, c] > thr_low[c]
                                         and near_seed[r, c])
    lo_c = max(0, c0 - reach)
    hi_c = min(c_n - 1, c0 + reach)
    for r in range(r_n):
        left = False
        for c in range(max(0, lo_c - win), lo_c + 1):
            left = left or mask[r, c] == 1
        right = False
        for c in range(hi_c, min(c_n, hi_c + win + 1)):
            right = right or mask[r, c] == 1
        if left and right:
            for c in range(lo_c, hi_c + 1):
                mask[r, c] = 1
    return mask, seeds, dist, scale.astype(np.float32), bg.astype(np.uint8)


@numba.njit(cache=True)
def blob_stats(labels: np.ndarray, box: np.ndarray, label: int, band: np.ndarray,
               dist: np.ndarray, scale: np.ndarray, coarse: np.ndarray):
    """Of one connected component (label, bounding box bx, by, bw, bh): mean colour
    distance, mean texture level of its pixels' columns, mean colour (BGR), and the
    coarse label of one of its pixels."""
    bx, by, bw, bh = box[0], box[1], box[2], box[3]
    n = 0
    sd = 0.0
    ss = 0.0
    col = np.zeros(3)
    cl = 0
    for r in range(by, by + bh):
        for c in range(bx, bx + bw):
            if labels[r, c] == label:
                if n == 0:
                    cl = coarse[r, c]
                n += 1
                sd += dist[r, c]
                ss += scale[c]
                for ch in range(3):
                    col[ch] += band[r, c, ch]
    if n == 0:
        return 0.0, 1.0, col, cl
    return sd / n, ss / n, col / n, cl


@numba.njit(cache=True)
def _grey(band: np.ndarray, r: int, c: int) -> float:
    return 0.114 * band[r, c, 0] + 0.587 * band[r, c, 1] + 0.299 * band[r, c, 2]


@numba.njit(cache=True)
def _run_end(flags: np.ndarray, r: int) -> int:
    """The last index of the run of True values of flags that starts at r."""
    r1 = r
    while r1 + 1 < flags.size and flags[r1 + 1]:
        r1 += 1
    return r1


@numba.njit(cache=True)
def _border_rows(g_c: np.ndarray, g_l: np.ndarray, g_r: np.ndarray, seen: np.ndarray,
                 med: float, reach: int, border: np.ndarray) -> None:
    """border[r]: row r is where the conductor crosses a border of two grounds (concrete
    onto grass): a run of rows whose flanks (grey g_l, g_r) differ by more than the
    wire's contrast med, the core (g_c) apart from both and between them, with the
    wire seen (``seen``: its ridge of either polarity at least half med) in rows within
    ``reach`` before and after the run and the ground under it there (the flanks' mean)
    differing by more than med (or the run reaching the band's end, the wire seen
    inward). Something beside the wire over one flank (an object caught on it, wider
    on one side) has the same ground before and after, and one over it hides it after
    the run."""
    r_n = g_c.size
    step = np.zeros(r_n, np.bool_)
    for r in range(r_n):
        lo, hi = min(g_l[r], g_r[r]), max(g_l[r], g_r[r])
        step[r] = hi - lo > med and lo + 0.25 * med <= g_c[r] <= hi - 0.25 * med
    r = 0
    while r < r_n:
        if not step[r]:
            r += 1
            continue
        r1 = _run_end(step, r)
        # (The nearest rows within reach beyond each end where the wire is seen.)
        jb, ja = -1, -1
        for j in range(r - 1, max(-1, r - 1 - reach), -1):
            if seen[j] >= 0.5 * med:
                jb = j
                break
        for j in range(r1 + 1, min(r_n, r1 + 1 + reach)):
            if seen[j] >= 0.5 * med:
                ja = j
                break
        crossed = False
        if jb >= 0 and ja >= 0:
            crossed = abs(0.5 * (g_l[ja] + g_r[ja]) - 0.5 * (g_l[jb] + g_r[jb])) > med
        elif (jb >= 0 and r1 == r_n - 1) or (ja >= 0 and r == 0):
            crossed = True  # (at the band's end: an object there is clipped, not confirmed)
        if crossed:
            for k in range(r, r1 + 1):
                border[k] = True
        r = r1 + 1


@numba.njit(cache=True)
def conductor_hidden(band: np.ndarray, c0: int, hw: int, polarity: int,
                     wire_bgr: np.ndarray, residual_frac: float) -> np.ndarray:
    """Per band row: is the conductor (centre column c0, half width hw, polarity; 0:
    either, the row's own: a conductor whose contrast changes sign along it) hidden?

    Hidden where its ridge contrast is below half its median along the band, or where
    the core's colour is not the wire's: the band's core column is a blend of the wire
    (``wire_bgr``, its colour at full resolution; NaN: test off) and what lies beside
    it, core = a * wire + (1 - a) * flanks, with the blend a measured along the band
    (median). A residual from that blend above ``residual_frac`` of the median ridge
    contrast (or far above its own median along the band) means something else covers
    the wire's column, e.g. a small bright object whose own blurred outline forms a
    ridge where the wire runs.

    Where the ground behind the wire changes, its ridge does too without anything over
    it: the rows where it crosses a border of two grounds (``_border_rows``) are never
    hidden, and rows where it is a ridge of the other polarity at half the median
    contrast (over the other ground, a tracked line of one polarity) are judged by their
    colour only. Before, each border crossing was an interruption of the wire's ridge:
    an object "on the line" at every crossing.
    """
    r_n = band.shape[0]
    fl = hw + 2
    ridge = np.empty(r_n)
    seen = np.empty(r_n)
    g_c = np.empty(r_n)
    g_l = np.empty(r_n)
    g_r = np.empty(r_n)
    border = np.zeros(r_n, np.bool_)
    core = np.zeros((r_n, 3))
    flank = np.zeros((r_n, 3))
    for r in range(r_n):
        for ch in range(3):
            s = 0.0
            for c in range(c0 - hw, c0 + hw + 1):
                s += band[r, c, ch]
            core[r, ch] = s / (2 * hw + 1)
            flank[r, ch] = 0.25 * (float(band[r, c0 - fl - 1, ch]) + band[r, c0 - fl, ch]
                                   + band[r, c0 + fl, ch] + band[r, c0 + fl + 1, ch])
        gc = 0.114 * core[r, 0] + 0.587 * core[r, 1] + 0.299 * core[r, 2]
        gl = 0.5 * (_grey(band, r, c0 - fl - 1) + _grey(band, r, c0 - fl))
        gr = 0.5 * (_grey(band, r, c0 + fl) + _grey(band, r, c0 + fl + 1))
        bright = min(gc - gl, gc - gr)
        dark = min(gl - gc, gr - gc)
        ridge[r] = bright if polarity > 0 else dark if polarity < 0 else max(bright, dark)
        seen[r] = max(bright, dark)
        g_c[r], g_l[r], g_r[r] = gc, gl, gr
    med = np.median(ridge)
    hidden = np.zeros(r_n, np.bool_)
    if not med > 0:
        return hidden
    _border_rows(g_c, g_l, g_r, seen, med, 3, border)
    for r in range(r_n):
        # (Rows where the wire is a ridge of the other polarity, over other ground, are
        # judged by their colour only.)
        other = seen[r] > ridge[r] and seen[r] >= 0.5 * med
        hidden[r] = ridge[r] < 0.5 * med and not border[r] and not other
    if not (np.isfinite(wire_bgr[0]) and np.isfinite(wire_bgr[1]) and np.isfinite(wire_bgr[2])):
        return hidden
    wg = 0.114 * wire_bgr[0] + 0.587 * wire_bgr[1] + 0.299 * wire_bgr[2]
    buf = np.empty(r_n)
    n = 0
    for r in range(r_n):
        fg = 0.114 * flank[r, 0] + 0.587 * flank[r, 1] + 0.299 * flank[r, 2]
        if abs(wg - fg) >= 0.5 * med:
            buf[n] = (0.114 * core[r, 0] + 0.587 * core[r, 1] + 0.299 * core[r, 2] - fg) / (wg - fg)
            n += 1
    if n < max(4, r_n // 4):
        return hidden
    a = min(1.0, max(0.05, _median(buf, n)))
    res = np.empty(r_n)
    for r in range(r_n):
        d = 0.0
        for ch in range(3):
            d += abs(core[r, ch] - (a * wire_bgr[ch] + (1.0 - a) * flank[r, ch]))
        res[r] = d / 3.0
    for r in range(r_n):
        buf[r] = res[r]
    mid = _median(buf, r_n)
    for r in range(r_n):
        buf[r] = abs(res[r] - mid)
    mad = _median(buf, r_n)
    thr = max(residual_frac * med, mid + 6.0 * 1.4826 * mad)
    for r in range(r_n):
        hidden[r] = hidden[r] or (res[r] > thr and not border[r])
    return hidden



@numba.njit(cache=True)
def blob_filter(stats: np.ndarray, n_seeds: np.ndarray, min_seed_frac: float,
                min_side: float, max_side: float, min_fill: float, max_elongation: float,
                cols: int) -> np.ndarray:
    """Which components (stats as label8's, background 0 excluded) could be objects:
    enough seeds, sides within limits, filled and compact enough, narrower than the
    band."""
    n = stats.shape[0]
    keep = np.zeros(n, np.bool_)
    for i in range(1, n):
        bw, bh, area = stats[i, 2], stats[i, 3], stats[i, 4]
        lo, hi = min(bw, bh), max(bw, bh)
        keep[i] = (n_seeds[i] >= min_seed_frac * area and lo >= min_side and hi <= max_side
                   and area >= min_fill * bw * bh and hi <= max_elongation * lo
                   and bw < cols)
    return keep


@numba.njit(cache=True)
def background_run(bg: np.ndarray, colour: np.ndarray, scale: np.ndarray, k: float,
                   max_gap: int) -> int:
    """The longest run of columns whose background (bg (C, 3)) is within k texture
    levels of ``colour`` (sum of channel differences over the column's level),
    bridging gaps of up to max_gap columns."""
    best = 0
    start = -1
    last = -1
    for c in range(bg.shape[0]):
        d = 0.0
        for ch in range(3):
            d += abs(np.float64(np.float32(bg[c, ch])) - colour[ch])
        if not d / scale[c] < k:
            continue
        if start < 0 or c - last > max_gap + 1:
            start = c
        last = c
        best = max(best, last - start + 1)
    return best


@numba.njit(cache=True)
def region_inside(region: np.ndarray, valid: np.ndarray, step: int, min_sampled: int,
                  min_rows: int) -> np.ndarray:
    """The inside of a region (bool (R, C)): eroded by a 3x3 square (the border
    replicated), valid, and only in the columns it holds over at least ``min_rows``
    rows and ``min_sampled`` of the step-th rows."""
    r_n, c_n = region.shape
    inner = np.zeros((r_n, c_n), np.bool_)
    for r in range(r_n):
        for c in range(c_n):
            if not valid[r, c]:
                continue
            ok = True
            for dr in range(-1, 2):
                rr = min(max(r + dr, 0), r_n - 1)
                for dc in range(-1, 2):
                    ok = ok and region[rr, min(max(c + dc, 0), c_n - 1)]
            inner[r, c] = ok
    for c in range(c_n):
        n_all = 0
        n_sampled = 0
        for r in range(r_n):
            if inner[r, c]:
                n_all += 1
                n_sampled += r % step == 0
        if n_sampled < min_sampled or n_all < min_rows:
            for r in range(r_n):
                inner[r, c] = False
    return inner


@numba.njit(cache=True)
def round_to_uint8(values: np.ndarray) -> np.ndarray:
    """float32 (..., 3) -> uint8: v + 0.5 clipped to 0..255, truncated (as numpy's
    np.clip(v + 0.5, 0, 255).astype(np.uint8) in float32)."""
    flat = values.reshape(-1)
    out = np.empty(flat.size, np.uint8)
    for i in range(flat.size):
        v = flat[i] + np.float32(0.5)
        out[i] = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))
    return out.reshape(values.shape)


@numba.njit(cache=True)
def _across_run(mask: np.ndarray, r0: int, r1: int, lo_core: int, hi_core: int) -> int:
    """The lower quartile over rows r0..r1 of the length of the anomaly mask's run
    through the core columns (lo_core..hi_core, included whatever the mask there): an
    object beside ground across the band (a road) has rows clear of it."""
    c_n = mask.shape[1]
    lengths = np.empty(r1 - r0 + 1)
    for rr in range(r0, r1 + 1):
        c_lo, c_hi = lo_core, hi_core
        while c_lo - 1 >= 0 and mask[rr, c_lo - 1] > 0:
            c_lo -= 1
        while c_hi + 1 < c_n and mask[rr, c_hi + 1] > 0:
            c_hi += 1
        lengths[rr - r0] = c_hi - c_lo + 1
    return int(np.quantile(lengths, 0.25))


@numba.njit(cache=True)
def wire_interruptions(mask: np.ndarray, dist: np.ndarray, thr: np.ndarray,
                       hidden: np.ndarray, c0: int, hw: int, min_rows: int, max_rows: int,
                       min_anomalous: float) -> np.ndarray:
    """Runs of band rows where something lies ON the conductor, judged on the wire itself.

    An object on the wire interrupts it: over its length the conductor's core is
    ``hidden`` (``conductor_hidden``: its ridge is gone, or its colour is no longer the
    wire's own blended with the ground seen beside it in that row) and its colour is
    anomalous against the wire's own run (``mask``, the band's anomaly mask before the
    morphology, in the core columns c0 +- hw). Where the object's colour is the
    ground's (a brown stain, dark asphalt) its outline beside the wire cannot be told
    from the ground, so the colour blobs miss it or merge it with the ground; its
    interruption of the wire does not depend on that. Something on the ground under
    the wire leaves the wire drawn over it (blended), so no interruption.

    A run counts when it is min_rows..max_rows long, the wire is seen on both sides of
    it (or it reaches the band's end: entering or leaving the view), the core is
    anomalous in at least ``min_anomalous`` of its rows, and the anomaly through the
    core is no wider than max_rows across (in a quarter of the run's rows): wider, it is
    ground across the band (a path or a road crossing under the line, where a light
    wire over light concrete fades), no object, which is at most that big (an object
    on ground that spans the band is left to the colour blobs). Returns (K, 5) int64
    rows (first row, rows, first column, columns, anomalous core rows): the across extent is
    the anomaly mask's (before the morphology), connected to the core in the run's
    rows, at most as wide as the run is long (an object is compact; wider is the
    ground it lies on).
    """
    r_n, c_n = mask.shape
    out = np.zeros((r_n // 2 + 1, 5), np.int64)
    k = 0
    lo_core, hi_core = max(0, c0 - hw), min(c_n - 1, c0 + hw)
    r = 0
    while r < r_n:
        if not hidden[r]:
            r += 1
            continue
        r1 = _run_end(hidden, r)
        n = r1 - r + 1
        start = r
        r = r1 + 1
        if n < min_rows or n > max_rows:
            continue
        n_anom = 0
        for rr in range(start, r1 + 1):
            hit = False
            for c in range(lo_core, hi_core + 1):
                hit = hit or dist[rr, c] > thr[c]
            n_anom += hit
        if n_anom < min_anomalous * n:
            continue
        if _across_run(mask, start, r1, lo_core, hi_core) > max_rows:
            continue  # (ground across the band: a path or a road under the line)
        reach = max(hw + 1, (n + 1) // 2)
        left, right = lo_core, hi_core
        for rr in range(start, r1 + 1):
            c = lo_core
            while c - 1 >= max(0, c0 - reach) and mask[rr, c - 1] > 0:
                c -= 1
            left = min(left, c)
            c = hi_core
            while c + 1 <= min(c_n - 1, c0 + reach) and mask[rr, c + 1] > 0:
                c += 1
            right = max(right, c)
        row = out[k]
        row[0], row[1], row[2], row[3], row[4] = start, n, left, right - left + 1, n_anom
        k += 1
    return out[:k]


@numba.njit(cache=True)
def hidden_run(hidden: np.ndarray, r0: int, r1: int, max_gap: int) -> tuple[int, int, int]:
    """The run of rows r0..r1 over which the conductor is hidden (``conductor_hidden``),
    gaps of up to ``max_gap`` visible rows bridged (a twig or fold of the object that
    forms a ridge of its own where the wire runs): (first row, last row, hidden rows)
    of the run with the most hidden rows (the first such), (-1, -1, 0) if none."""
    best0, best1, best_n = -1, -1, 0
    start, last, cnt = -1, -1, 0
    for r in range(r0, r1 + 1):
        if not hidden[r]:
            continue
        if start < 0 or r - last > max_gap + 1:
            start, cnt = r, 0
        last = r
        cnt += 1
        if cnt > best_n:
            best0, best1, best_n = start, last, cnt
    return best0, best1, best_n


@numba.njit(cache=True)
def rows_of_blob(labels: np.ndarray, label: int, box: np.ndarray, t0: int,
                 t1: int) -> tuple[np.ndarray, float, float]:
    """A connected component (label, its box bx, by, bw, bh, area) kept to rows t0..t1:
    its box and area there (int64 (5,)), and its centroid (col, row) there."""
    bx, by, bw, bh = box[0], box[1], box[2], box[3]
    c_lo, c_hi, r_lo, r_hi = bx + bw, bx - 1, t1 + 1, t0 - 1
    n = 0
    sc = 0.0
    sr = 0.0
    for r in range(max(by, t0), min(by + bh - 1, t1) + 1):
        for c in range(bx, bx + bw):
            if labels[r, c] == label:
                n += 1
                sc += c
                sr += r
                c_lo, c_hi = min(c_lo, c), max(c_hi, c)
                r_lo, r_hi = min(r_lo, r), max(r_hi, r)
    out = np.zeros(5, np.int64)
    if n == 0:
        return out, 0.0, 0.0
    out[0], out[1], out[2], out[3], out[4] = c_lo, r_lo, c_hi - c_lo + 1, r_hi - r_lo + 1, n
    return out, sc / n, sr / n


@numba.njit(cache=True)
def _row_width(labels: np.ndarray, label: int, box: np.ndarray, r: int) -> int:
    n = 0
    for c in range(box[0], box[0] + box[2]):
        n += labels[r, c] == label
    return n


@numba.njit(cache=True)
def object_rows(labels: np.ndarray, label: int, box: np.ndarray, h0: int, h1: int,
                max_extra: int) -> tuple[int, int]:
    """The rows of a component (label, box bx, by, bw, bh) that belong to an object on
    the conductor hidden over rows h0..h1: those, one more row either side (the blurred
    edge, where the wire's ridge is only partly gone), and up to ``max_extra`` - 1
    further rows while the component's outline narrows (an object's narrow end, beside
    which the wire's ridge survives; ground joined to the object there keeps its width
    or widens it)."""
    r_lo, r_hi = box[1], box[1] + box[3] - 1
    t0, t1 = max(h0 - 1, r_lo), min(h1 + 1, r_hi)
    w = _row_width(labels, label, box, t0)
    for _ in range(max_extra - 1):
        if t0 - 1 < r_lo:
            break
        w_next = _row_width(labels, label, box, t0 - 1)
        if w_next >= w:
            break
        t0, w = t0 - 1, w_next
    w = _row_width(labels, label, box, t1)
    for _ in range(max_extra - 1):
        if t1 + 1 > r_hi:
            break
        w_next = _row_width(labels, label, box, t1 + 1)
        if w_next >= w:
            break
        t1, w = t1 + 1, w_next
    return t0, t1
