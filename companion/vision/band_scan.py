"""One scan of the object band in one compiled call (numba).

What ``objects._scan`` does for one background model of the band: the anomaly mask
(``object_kernels.object_mask``), its morphology and labelling (``components.clean_and_label``),
the tests on each component and the confidence of the ones that pass, and the
interruptions of the wire (``object_kernels.wire_interruptions``, objects.py). In Python these
were a dozen calls per scan, each converting a handful of small arrays: at QVGA the
band is a few thousand pixels, and the calls cost more than the work. The arithmetic is
the Python code's, operation for operation (detections identical).
"""

from __future__ import annotations

import numba
import numpy as np

from companion.vision.components import clean_and_label
from companion.vision.object_kernels import (
    background_run,
    blob_filter,
    blob_stats,
    conductor_hidden,
    hidden_run,
    object_mask,
    object_rows,
    rows_of_blob,
    wire_interruptions,
)

# Columns of the candidate rows scan_band returns.
C_BX, C_BY, C_BW, C_BH, C_AREA, C_CX, C_CY, C_CONF, C_OCCL, C_CONTRAST, C_ON_LINE = range(11)
N_COLUMNS = 11
# An interruption of the wire needs its core anomalous in this fraction of its rows.
_MIN_ANOMALOUS = 0.4
# An on-line blob is kept to the conductor's hidden run (gaps of this many visible rows
# bridged) and at most this many band rows either side (_components).
_MAX_HIDDEN_GAP, _MAX_END_ROWS = 2, 2


@numba.njit(cache=True)
def _on_conductor(box: np.ndarray, hidden: np.ndarray, c0: int,
                  margin: float) -> tuple[bool, float]:
    """Does a blob (box bx, by, bw, bh) overlap the conductor's column (within
    ``margin``), and over which fraction of its rows is the conductor hidden (0 if not
    overlapping)."""
    bx, by, bw, bh = box[0], box[1], box[2], box[3]
    if bh <= 0 or not bx - margin <= c0 <= bx + bw - 1 + margin:
        return False, 0.0
    n_hidden = 0
    for r in range(by, by + bh):
        n_hidden += hidden[r]
    return True, n_hidden / bh


@numba.njit(cache=True)
def _ramp(x: float, lo: float, hi: float) -> float:
    return min(1.0, max(0.0, (x - lo) / (hi - lo)))


@numba.njit(cache=True)
def scan_band(band: np.ndarray, valid: np.ndarray, explained: np.ndarray,
              mask_args: tuple, morph: tuple, blob_args: tuple, conf_args: tuple,
              hidden_args: tuple, hidden: np.ndarray, hidden_done: np.ndarray):
    """The band scanned with its background modelled on the ``valid`` pixels.

    mask_args: (tol, step, q, q_sigma, k_seed, k_low, min_diff, min_rel, c0, reach, win)
    as ``object_mask``'s; morph: (open, close, coarse) structuring elements;
    blob_args: (min_seed_frac, min_side, max_side, min_fill, max_elongation,
    min_region_px); conf_args: (k_low, run_min, margin, wire_only, min_occlusion, k_mad,
    min_confidence); hidden_args: (bgr_band, hw, polarity, wire_bgr, residual_frac) for
    ``conductor_hidden``, computed into ``hidden`` the first time a component needs it
    (``hidden_done[0]`` says it is there).

    Returns (candidates (K, N_COLUMNS) float64 in label order, the region too big to be
    an object (bool, the band's shape), whether there is one, the distances).
    """
    tol, step, q, q_sigma, k_seed, k_low, min_diff, min_rel, c0, reach, win = mask_args
    mask, seeds, dist, scale, bg = object_mask(band, valid, tol, step, q, q_sigma, k_seed,
                                               k_low, min_diff, min_rel, c0, reach, win,
                                               explained)
    out, region, any_big = _components(band, mask, seeds, dist, scale, bg, c0, morph,
                                       blob_args, conf_args, hidden_args, hidden, hidden_done)
    if conf_args[3]:
        return out, region, any_big, dist  # wire_only: a rescan (its interruptions are known)
    thr_low = k_low * scale
    return _with_interruptions(out, mask, dist, thr_low, c0, blob_args, conf_args,
                               hidden_args, hidden, hidden_done), region, any_big, dist


@numba.njit(cache=True)
def _ensure_hidden(c0: int, hidden_args: tuple, hidden: np.ndarray,
                   hidden_done: np.ndarray) -> None:
    if not hidden_done[0]:
        bgr_band, hw, polarity, wire_bgr, residual_frac = hidden_args
        hidden[:] = conductor_hidden(bgr_band, c0, hw, polarity, wire_bgr, residual_frac)
        hidden_done[0] = True


@numba.njit(cache=True)
def _with_interruptions(out: np.ndarray, mask: np.ndarray, dist: np.ndarray,
                        thr: np.ndarray, c0: int, blob_args: tuple,
                        conf_args: tuple, hidden_args: tuple, hidden: np.ndarray,
                        hidden_done: np.ndarray) -> np.ndarray:
    """``out`` and the objects seen as interruptions of the wire (object_kernels.
    wire_interruptions) that no on-line candidate of ``out`` already covers over half
    their length: on the line, their occlusion the run's (all of it)."""
    min_side, max_side, min_confidence = blob_args[1], blob_args[2], conf_args[6]
    hw = hidden_args[1]
    min_rows = max(2, int(np.ceil(min_side)))
    # Most frames: the wire's core is its own colour all along, nothing to look at.
    n_anom = 0
    for r in range(dist.shape[0]):
        for c in range(max(0, c0 - hw), min(dist.shape[1] - 1, c0 + hw) + 1):
            if dist[r, c] > thr[c]:
                n_anom += 1
                break
    if n_anom < _MIN_ANOMALOUS * min_rows:
        return out
    _ensure_hidden(c0, hidden_args, hidden, hidden_done)
    runs = wire_interruptions(mask, dist, thr, hidden, c0, hw, min_rows, int(max_side),
                              _MIN_ANOMALOUS)
    if runs.shape[0] == 0:
        return out
    extra = np.zeros((runs.shape[0], N_COLUMNS))
    n_extra = 0
    for j in range(runs.shape[0]):
        r0, n, bx, bw, n_anom = runs[j, 0], runs[j, 1], runs[j, 2], runs[j, 3], runs[j, 4]
        covered = False
        for i in range(out.shape[0]):
            if out[i, C_ON_LINE] > 0:
                lo = max(r0, out[i, C_BY])
                hi = min(r0 + n, out[i, C_BY] + out[i, C_BH])
                covered = covered or hi - lo >= 0.5 * n
        if covered:
            continue
        # Evidence: the wire gone over the run (occlusion 1) and its core's colour
        # anomalous against the wire's own run; the along extent is what is measured
        # (the across one may be the ground's), hence the size ramp on it alone.
        conf = _ramp(n_anom / n, _MIN_ANOMALOUS, 1.5 * _MIN_ANOMALOUS)
        conf *= _ramp(n, min_side, 2.0 * min_side)
        if conf < min_confidence:
            continue
        row = extra[n_extra]
        row[C_BX], row[C_BY], row[C_BW], row[C_BH] = bx, r0, bw, n
        row[C_AREA] = bw * n
        row[C_CX], row[C_CY] = bx + 0.5 * (bw - 1), r0 + 0.5 * (n - 1)
        row[C_CONF], row[C_OCCL], row[C_CONTRAST] = conf, 1.0, 0.0
        row[C_ON_LINE] = 1.0
        n_extra += 1
    if n_extra == 0:
        return out
    return np.concatenate((out, extra[:n_extra]))


@numba.njit(cache=True)
def _components(band: np.ndarray, mask: np.ndarray, seeds: np.ndarray, dist: np.ndarray,
                scale: np.ndarray, bg: np.ndarray, c0: int, morph: tuple, blob_args: tuple,
                conf_args: tuple, hidden_args: tuple, hidden: np.ndarray,
                hidden_done: np.ndarray):
    """The colour blobs of the mask that pass the tests (candidate rows), the region too
    big to be an object, whether there is one."""
    r_n, c_n = mask.shape
    none = np.zeros((0, N_COLUMNS))
    no_region = np.zeros((0, 0), np.bool_)
    (mask, n, labels, stats, cents, n_seeds, coarse_lab,
     coarse_stats) = clean_and_label(mask, seeds, morph[0], morph[1], morph[2])
    if n <= 1:
        return none, no_region, False
    min_seed_frac, min_side, max_side, min_fill, max_elongation, min_region_px = blob_args
    keep = blob_filter(stats, n_seeds, min_seed_frac, min_side, max_side, min_fill,
                       max_elongation, c_n)
    n_todo = 0
    area_sum = 0
    for i in range(1, n):
        n_todo += keep[i]
        area_sum += stats[i, 4]
    if n_todo == 0 and area_sum < min_region_px:
        return none, no_region, False  # too little for a region worth a model
    big = np.zeros(coarse_stats.shape[0], np.bool_)
    any_big = False
    for j in range(1, coarse_stats.shape[0]):
        big[j] = max(coarse_stats[j, 2], coarse_stats[j, 3]) > max_side
        any_big = any_big or big[j]
    # (The region's own pixels: not what the closing bridged between them.)
    region = np.zeros((r_n, c_n), np.bool_) if any_big else no_region
    if any_big:
        for r in range(r_n):
            for c in range(c_n):
                region[r, c] = big[coarse_lab[r, c]] and mask[r, c] > 0
    if n_todo == 0:
        return none, region, any_big
    _ensure_hidden(c0, hidden_args, hidden, hidden_done)
    k_bg, run_min, margin, wire_only, min_occlusion, k, min_confidence = conf_args
    out = np.zeros((n_todo, N_COLUMNS))
    n_out = 0
    for i in range(1, n):
        if not keep[i]:
            continue
        by, bw, bh, area = stats[i, 1], stats[i, 2], stats[i, 3], stats[i, 4]
        mean_dist, mean_scale, blob_bgr, cl = blob_stats(labels, stats[i], i, band, dist,
                                                         scale, coarse_lab)
        if big[cl]:
            continue  # part of a region too big to be a foreign object
        # Colour distance over the texture level of its columns (a z-score of sorts).
        contrast = mean_dist / max(mean_scale, 1e-6)
        # Ground seen where the column model picked something else (objects._scan).
        if background_run(bg, blob_bgr, scale, k_bg, 2) >= run_min:
            continue
        box = stats[i].astype(np.int64)
        overlaps, occl = _on_conductor(box, hidden, c0, margin)
        if wire_only and not overlaps:
            continue
        on_line = overlaps and occl >= min_occlusion
        # Two independent pieces of evidence: the colour anomaly, and the conductor
        # disappearing under the blob (something on the line interrupts it).
        colour_conf = _ramp(contrast, k, 1.5 * k)
        occl_conf = _ramp(occl, min_occlusion, 0.8) if on_line else 0.0
        conf = 1.0 - (1.0 - colour_conf) * (1.0 - occl_conf)
        conf *= _ramp(area / (bw * bh), min_fill, 0.6)
        conf *= _ramp(min(bw, bh), min_side, 2.0 * min_side)
        if conf < min_confidence:
            continue
        cx, cy = cents[i, 0], cents[i, 1]
        if on_line:
            # An object on the conductor ends where the wire is seen again: the blob's
            # rows past the wire's hidden run (but for its ends, object_kernels.
            # object_rows) are ground the colour mask joined to it (a lighter patch of
            # grass beside a nest), the wire drawn over it, whatever its colour. The
            # blob was judged as found (the decision is the same); its box, centre
            # (the hover point), area and occlusion are the object's rows'.
            h0, h1, _ = hidden_run(hidden, by, by + bh - 1, _MAX_HIDDEN_GAP)
            t0, t1 = object_rows(labels, i, box, h0, h1, _MAX_END_ROWS)
            if t0 > by or t1 < by + bh - 1:
                box, cx, cy = rows_of_blob(labels, i, box, t0, t1)
                occl = _on_conductor(box, hidden, c0, margin)[1]
        row = out[n_out]
        row[C_BX], row[C_BY], row[C_BW], row[C_BH] = box[0], box[1], box[2], box[3]
        row[C_AREA] = box[4]
        row[C_CX], row[C_CY] = cx, cy
        row[C_CONF], row[C_OCCL], row[C_CONTRAST] = conf, occl, contrast
        row[C_ON_LINE] = on_line
        n_out += 1
    return out[:n_out], region, any_big
