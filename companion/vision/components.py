"""Binary morphology and connected components of small masks, compiled (numba).

The object band is a few thousand pixels: there, each OpenCV call (``morphologyEx``,
``connectedComponentsWithStats``) costs more in call overhead and array conversions
than in work, and the band needs five of them per scan. These kernels give exactly
OpenCV's results (tests/test_vision_components.py compares them on random masks),
so they are drop-in replacements inside one compiled scan:

- ``erode``/``dilate`` with a structuring element anchored at its centre and OpenCV's
  default border (outside the mask never erodes and never dilates);
- ``label8``: 8-connected components with OpenCV's label order, which is the order of
  each component's first 2x2 block in a raster scan of blocks (the block-based
  algorithm OpenCV uses), with the bounding box, area and centroid of each.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _element_rows(se: np.ndarray) -> np.ndarray:
    """Per row of a structuring element: (first, last) nonzero column offset from the
    anchor (the centre), (1, 0) for an empty row. Each row's nonzeros must be one run
    (true of OpenCV's rectangles, crosses and ellipses)."""
    kc = se.shape[1] // 2
    out = np.empty((se.shape[0], 2), np.int64)
    for i in range(se.shape[0]):
        lo, hi, n = 1, 0, 0
        for j in range(se.shape[1]):
            if se[i, j]:
                if n == 0:
                    lo = j - kc
                hi = j - kc
                n += 1
        if n != 0 and n != hi - lo + 1:
            raise ValueError("each row of the structuring element must be one run")
        out[i, 0], out[i, 1] = lo, hi
    return out


_BITS = 63  # columns a row can hold as one int64 bit set (the sign bit stays clear)


@numba.njit(cache=True)
def _pack(mask: np.ndarray) -> np.ndarray:
    """Each row of a mask (at most _BITS columns) as an int64 bit set: bit c is column c."""
    r_n, c_n = mask.shape
    rows = np.zeros(r_n, np.int64)
    for r in range(r_n):
        x = np.int64(0)
        for c in range(c_n):
            if mask[r, c]:
                x |= np.int64(1) << c
        rows[r] = x
    return rows


@numba.njit(cache=True)
def _unpack(rows: np.ndarray, c_n: int) -> np.ndarray:
    out = np.zeros((rows.shape[0], c_n), np.uint8)
    for r in range(rows.shape[0]):
        x = rows[r]
        for c in range(c_n):
            out[r, c] = (x >> c) & 1
    return out


@numba.njit(cache=True)
def _shifted(x: np.int64, j: int, c_n: int, fill: bool) -> np.int64:
    """Bit c of the result is bit c + j of x; bits from outside 0..c_n-1 are ``fill``."""
    full = (np.int64(1) << c_n) - 1
    if j == 0:
        return x
    if j > 0:
        if j >= c_n:
            return full if fill else np.int64(0)
        y = x >> j
        return y | (full & ~(full >> j)) if fill else y
    k = -j
    if k >= c_n:
        return full if fill else np.int64(0)
    y = (x << k) & full
    return y | ((np.int64(1) << k) - 1) if fill else y


@numba.njit(cache=True)
def _morph_bits(rows: np.ndarray, c_n: int, se_rows: np.ndarray, grow: bool) -> np.ndarray:
    """``_morph`` on bit-set rows: one shift per element offset and row, for all columns
    at once."""
    r_n = rows.shape[0]
    kr = se_rows.shape[0] // 2
    full = (np.int64(1) << c_n) - 1
    out = np.empty(r_n, np.int64)
    for r in range(r_n):
        acc = np.int64(0) if grow else full
        for i in range(se_rows.shape[0]):
            rr = r + i - kr
            lo, hi = se_rows[i, 0], se_rows[i, 1]
            if rr < 0 or rr >= r_n or lo > hi:
                continue
            for j in range(lo, hi + 1):
                if grow:
                    acc |= _shifted(rows[rr], j, c_n, False)
                else:
                    acc &= _shifted(rows[rr], j, c_n, True)
        out[r] = acc
    return out


@numba.njit(cache=True)
def _morph(mask: np.ndarray, se: np.ndarray, grow: bool) -> np.ndarray:
    """dst(r, c) = max (grow) or min over se of src(r + i, c + j), OpenCV's definition,
    with OpenCV's default border (outside pixels are ignored)."""
    r_n, c_n = mask.shape
    rows = _element_rows(se)
    if c_n <= _BITS:
        return _unpack(_morph_bits(_pack(mask), c_n, rows, grow), c_n)
    # Wider masks: each row window counted on per-row running sums.
    kr = se.shape[0] // 2
    counts = np.zeros((r_n, c_n + 1), np.int32)
    for r in range(r_n):
        for c in range(c_n):
            counts[r, c + 1] = counts[r, c] + (mask[r, c] != 0)
    out = np.zeros((r_n, c_n), np.uint8)
    for r in range(r_n):
        for c in range(c_n):
            hit = not grow  # dilation: any window has a pixel; erosion: all are full
            for i in range(se.shape[0]):
                rr = r + i - kr
                lo, hi = rows[i, 0], rows[i, 1]
                if rr < 0 or rr >= r_n or lo > hi:
                    continue
                a = min(max(c + lo, 0), c_n)
                b = min(max(c + hi + 1, 0), c_n)
                n = counts[rr, b] - counts[rr, a]
                if grow and n > 0:
                    hit = True
                    break
                if not grow and n < b - a:
                    hit = False
                    break
            out[r, c] = hit
    return out


@numba.njit(cache=True)
def erode(mask: np.ndarray, se: np.ndarray) -> np.ndarray:
    """Binary erosion (uint8 0/1) by ``se`` (odd-sized, anchored at its centre)."""
    return _morph(mask, se, False)


@numba.njit(cache=True)
def dilate(mask: np.ndarray, se: np.ndarray) -> np.ndarray:
    """Binary dilation (uint8 0/1) by ``se`` (odd-sized, anchored at its centre)."""
    return _morph(mask, se, True)


@numba.njit(cache=True)
def opening(mask: np.ndarray, se: np.ndarray) -> np.ndarray:
    return dilate(erode(mask, se), se)


@numba.njit(cache=True)
def closing(mask: np.ndarray, se: np.ndarray) -> np.ndarray:
    return erode(dilate(mask, se), se)


@numba.njit(cache=True)
def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@numba.njit(cache=True)
def _union(parent: np.ndarray, i: int, j: int) -> None:
    a = _root(parent, i)
    b = _root(parent, j)
    if a != b:
        parent[max(a, b)] = min(a, b)


@numba.njit(cache=True)
def label8(mask: np.ndarray):
    """8-connected components of a uint8 mask, as cv2.connectedComponentsWithStats.

    Returns (n labels including the background 0, labels int32 (R, C), stats int32
    (n, 5): left, top, width, height, area; centroids float64 (n, 2): x, y).
    Works on runs of pixels along rows: a band holds a few hundred, not thousands.
    """
    r_n, c_n = mask.shape
    cap = r_n * ((c_n + 1) // 2) + 1
    run_r = np.empty(cap, np.int64)
    run_a = np.empty(cap, np.int64)  # first column
    run_b = np.empty(cap, np.int64)  # last column
    parent = np.empty(cap, np.int64)
    n_runs = 0
    prev_lo, prev_hi = 0, 0  # the previous row's runs
    for r in range(r_n):
        row_lo = n_runs
        c = 0
        while c < c_n:
            if mask[r, c] == 0:
                c += 1
                continue
            a = c
            while c < c_n and mask[r, c]:
                c += 1
            k = n_runs
            run_r[k], run_a[k], run_b[k], parent[k] = r, a, c - 1, k
            n_runs += 1
            # 8-connected to a run of the previous row that reaches a - 1 .. c.
            for j in range(prev_lo, prev_hi):
                if run_b[j] >= a - 1 and run_a[j] <= c:
                    _union(parent, k, j)
        prev_lo, prev_hi = row_lo, n_runs
    # Final labels in the order of each component's first 2x2 block (OpenCV's order):
    # a run's first block is its first pixel's.
    blocks_per_row = (c_n + 1) // 2
    key = np.full(n_runs, 1 << 62, np.int64)
    for k in range(n_runs):
        root = _root(parent, k)
        key[root] = min(key[root], (run_r[k] // 2) * blocks_per_row + run_a[k] // 2)
    roots = np.empty(n_runs, np.int64)
    n_roots = 0
    for k in range(n_runs):
        if parent[k] == k:
            roots[n_roots] = k
            n_roots += 1
    order = np.argsort(key[roots[:n_roots]])
    final = np.zeros(n_runs, np.int32)
    for i in range(n_roots):
        final[roots[order[i]]] = i + 1
    n = n_roots + 1
    labels = np.zeros((r_n, c_n), np.int32)
    stats = np.zeros((n, 5), np.int32)
    sums = np.zeros((n, 2))
    lo = np.full((n, 2), 1 << 30, np.int64)
    hi = np.full((n, 2), -1, np.int64)
    for k in range(n_runs):
        lab = final[_root(parent, k)]
        r, a, b = run_r[k], run_a[k], run_b[k]
        for c in range(a, b + 1):
            labels[r, c] = lab
        length = b - a + 1
        stats[lab, 4] += length
        sums[lab, 0] += (a + b) * length // 2
        sums[lab, 1] += r * length
        lo[lab, 0], lo[lab, 1] = min(lo[lab, 0], a), min(lo[lab, 1], r)
        hi[lab, 0], hi[lab, 1] = max(hi[lab, 0], b), max(hi[lab, 1], r)
    # The background (label 0), row by row from the gaps between the runs.
    k = 0
    for r in range(r_n):
        first_zero, last_zero, ones, sum_ones = -1, -1, 0, 0
        c = 0
        while k < n_runs and run_r[k] == r:
            if run_a[k] > c and first_zero < 0:
                first_zero = c
            if run_a[k] > c:
                last_zero = run_a[k] - 1
            ones += run_b[k] - run_a[k] + 1
            sum_ones += (run_a[k] + run_b[k]) * (run_b[k] - run_a[k] + 1) // 2
            c = run_b[k] + 1
            k += 1
        if c < c_n:
            last_zero = c_n - 1
            if first_zero < 0:
                first_zero = c
        zeros = c_n - ones
        if zeros == 0:
            continue
        stats[0, 4] += zeros
        sums[0, 0] += (c_n - 1) * c_n // 2 - sum_ones
        sums[0, 1] += r * zeros
        lo[0, 0], lo[0, 1] = min(lo[0, 0], first_zero), min(lo[0, 1], r)
        hi[0, 0], hi[0, 1] = max(hi[0, 0], last_zero), max(hi[0, 1], r)
    cents = np.zeros((n, 2))
    for lab in range(n):
        if stats[lab, 4] == 0:
            continue
        stats[lab, 0], stats[lab, 1] = lo[lab, 0], lo[lab, 1]
        stats[lab, 2] = hi[lab, 0] - lo[lab, 0] + 1
        stats[lab, 3] = hi[lab, 1] - lo[lab, 1] + 1
        cents[lab, 0] = sums[lab, 0] / stats[lab, 4]
        cents[lab, 1] = sums[lab, 1] / stats[lab, 4]
    return n, labels, stats, cents


@numba.njit(cache=True)
def clean_and_label(mask: np.ndarray, marks: np.ndarray, open_se: np.ndarray,
                    close_se: np.ndarray, coarse_se: np.ndarray):
    """A raw mask opened, then closed, labelled; and a coarser grouping of it.

    ``marks`` (bool, the mask's shape): pixels counted per component. Returns (the
    cleaned mask, n, labels, stats, centroids, marks per label, coarse labels, coarse
    stats), the coarse grouping being the cleaned mask closed by ``coarse_se`` and
    labelled (see ``label8`` for the label arrays).
    """
    r_n, c_n = mask.shape
    if c_n <= _BITS:  # the same operations, on bit-set rows packed once
        o_rows, c_rows = _element_rows(open_se), _element_rows(close_se)
        g_rows = _element_rows(coarse_se)
        bits = _morph_bits(_morph_bits(_pack(mask), c_n, o_rows, False), c_n, o_rows, True)
        bits = _morph_bits(_morph_bits(bits, c_n, c_rows, True), c_n, c_rows, False)
        clean = _unpack(bits, c_n)
        grouped = _unpack(_morph_bits(_morph_bits(bits, c_n, g_rows, True), c_n, g_rows,
                                      False), c_n)
    else:
        clean = closing(opening(mask, open_se), close_se)
        grouped = closing(clean, coarse_se)
    n, labels, stats, cents = label8(clean)
    n_marks = np.zeros(n, np.int64)
    for r in range(r_n):
        for c in range(c_n):
            if marks[r, c]:
                n_marks[labels[r, c]] += 1
    _, coarse, coarse_stats, _ = label8(grouped)
    return clean, n, labels, stats, cents, n_marks, coarse, coarse_stats
