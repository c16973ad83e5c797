"""Compiled (numba) inner loops of the line detector's cross-profile fit (profiles.py).

The cross-profile fit is a loop over a few thousand samples with medians and small
sorts: as numpy it is a few hundred tiny array operations per frame, whose call overhead
dominates; compiled it is one call per frame (``station_maps`` places the stations,
``ridge_profiles`` measures and fits them). ``cache=True``: the machine code is kept in
``missions.numba_cache``'s directory. The numpy-level meaning of each output is
documented in ``profiles.py``.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _box(cs: np.ndarray, a: int, n: int) -> float:
    return (cs[a + n] - cs[a]) / n


@numba.njit(cache=True)
def _ridge(cs: np.ndarray, a: int, w: int, pol: int, gap: int, flank: int) -> float:
    """Ridge contrast of the core [a, a+w) against both flanks (a gap away), signed by
    the polarity: the smaller of the two differences."""
    core = _box(cs, a, w)
    return min(pol * (core - _box(cs, a - gap - flank, flank)),
               pol * (core - _box(cs, a + w + gap, flank)))


@numba.njit(cache=True)
def _wls(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    sw = 0.0
    mx = 0.0
    my = 0.0
    for i in range(x.size):
        sw += w[i]
        mx += w[i] * x[i]
        my += w[i] * y[i]
    if sw < 2.0:
        return np.nan, np.nan, sw
    mx /= sw
    my /= sw
    sxx = 0.0
    sxy = 0.0
    for i in range(x.size):
        sxx += w[i] * (x[i] - mx) ** 2
        sxy += w[i] * (x[i] - mx) * (y[i] - my)
    b = sxy / sxx if sxx > 1e-9 else 0.0
    return my - b * mx, b, sw


@numba.njit(cache=True)
def station_maps(lines: np.ndarray, m: int, t: int, margin: float, width: int, height: int):
    """Where the cross profiles of K lines are sampled (see profiles.measure_lines).

    lines (K, 6): ends x1, y1, x2, y2 and unit normal nx, ny. M stations spaced evenly along each
    line, ``margin`` in from its ends; at each, 2t + 1 samples along the normal.
    Returns x (K, M) station positions along each line about its middle, base
    (K, M, 2) station points, valid (K, M) profile inside the image, and
    the remap maps (K M, 2t + 1) float32 of x and y.
    """
    k_n = lines.shape[0]
    s_n = 2 * t + 1
    s = np.empty((k_n, m))
    x = np.empty((k_n, m))
    base = np.empty((k_n, m, 2))
    valid = np.empty((k_n, m), np.bool_)
    map_x = np.empty((k_n * m, s_n), np.float32)
    map_y = np.empty((k_n * m, s_n), np.float32)
    for k in range(k_n):
        dx, dy = lines[k, 2] - lines[k, 0], lines[k, 3] - lines[k, 1]
        length = np.sqrt(dx * dx + dy * dy)
        den = max(length, 1e-9)
        dx, dy = dx / den, dy / den
        pitch = max(length - 2.0 * margin, 1.0) / m
        nx, ny = lines[k, 4], lines[k, 5]
        for j in range(m):
            sj = margin + (j + 0.5) * pitch
            s[k, j] = sj
            bx, by = lines[k, 0] + sj * dx, lines[k, 1] + sj * dy
            base[k, j, 0], base[k, j, 1] = bx, by
            ok = True
            for e in (-t, t):
                ux, uy = bx + e * nx, by + e * ny
                ok = ok and 0.0 <= ux <= width - 1 and 0.0 <= uy <= height - 1
            valid[k, j] = ok
            for i in range(s_n):
                off = float(i - t)
                map_x[k * m + j, i] = bx + off * nx
                map_y[k * m + j, i] = by + off * ny
        mid = 0.5 * (s[k, 0] + s[k, m - 1])
        for j in range(m):
            x[k, j] = s[k, j] - mid
    return x, base, valid, map_x, map_y


@numba.njit(cache=True)
def _sort_columns(work: np.ndarray, n: int) -> None:
    """Sort the rows work[:n] column by column, in place.

    Batcher's odd-even merge sort: one fixed sequence of compare-exchanges serves every
    column (one pass sorts them all, vectorised across the columns, without the
    mispredicted branches of a comparison sort). The sorted values are those of any
    sort: the inputs here are finite and their zeros all of one sign.
    """
    c_n = work.shape[1]
    p = 1
    while p < n:
        block = ~(2 * p - 1)  # i // (2 p) == j // (2 p): same bits outside 2 p - 1
        k = p
        while k >= 1:
            j = k % p
            while j + k < n:
                for i in range(min(k, n - j - k)):
                    lo, hi = i + j, i + j + k
                    if lo & block == hi & block:
                        for c in range(c_n):
                            a, b = work[lo, c], work[hi, c]
                            work[lo, c] = a if a < b else b
                            work[hi, c] = b if a < b else a
                j += 2 * k
            k //= 2
        p *= 2


@numba.njit(cache=True)
def _column_medians(work: np.ndarray, n: int, out: np.ndarray) -> None:
    """out[c] = median of work[:n, c] for each column c (sorts work[:n]); NaN if n == 0."""
    if n == 0:
        out[:] = np.nan
        return
    _sort_columns(work, n)
    for c in range(work.shape[1]):
        out[c] = 0.5 * (work[(n - 1) // 2, c] + work[n // 2, c])


@numba.njit(cache=True)
def _window_mean(px: np.ndarray, ch: int, a: int, n: int) -> float:
    """Mean of channel ch of px[a:a + n] (integers: the sum is exact, as the difference
    of cumulative sums that ``_box`` takes)."""
    acc = 0.0
    for i in range(a, a + n):
        acc += px[i, ch]
    return acc / n


@numba.njit(cache=True)
def _ridge_colours(samples: np.ndarray, a_st: np.ndarray, w: int, good: np.ndarray, gap: int,
                   flank: int, work: np.ndarray, out: np.ndarray) -> None:
    """Median colour (BGR) of the ridge core (out[0:3]) and of its flanks (out[3:6]) over
    the good stations of one line (samples (M, S, 3) uint8), NaN x 3 where a colour
    cannot be measured."""
    n = 0
    for m in range(samples.shape[0]):
        if not good[m]:
            continue
        a, px = a_st[m], samples[m]
        for ch in range(3):
            work[n, ch] = _window_mean(px, ch, a, w)
            work[n, 3 + ch] = 0.5 * (_window_mean(px, ch, a - gap - flank, flank)
                                     + _window_mean(px, ch, a + w + gap, flank))
        n += 1
    _column_medians(work, n, out)
    # A colour with a channel missing is no colour.
    for side in (0, 3):
        if not (np.isfinite(out[side]) and np.isfinite(out[side + 1])
                and np.isfinite(out[side + 2])):
            out[side], out[side + 1], out[side + 2] = np.nan, np.nan, np.nan


@numba.njit(cache=True)
def _station_ridges(csm: np.ndarray, w: int, a0: int, a1: int, pol: int, gap: int, flank: int,
                    r_out: np.ndarray, a_out: np.ndarray, frac_out: np.ndarray) -> None:
    """At each station (csm (M, S + 1): the stations' cumulative profiles) the ridge of
    width w and polarity pol starting in a0..a1: its contrast, start and sub-pixel
    shift of the centre (parabola through the neighbours)."""
    for m in range(csm.shape[0]):
        cs = csm[m]
        rb = -np.inf
        ja = a0
        for a in range(a0, a1 + 1):
            r = _ridge(cs, a, w, pol, gap, flank)
            if r > rb:
                rb, ja = r, a
        frac = 0.0
        if a0 < ja < a1:
            r_lo = _ridge(cs, ja - 1, w, pol, gap, flank)
            r_hi = _ridge(cs, ja + 1, w, pol, gap, flank)
            den = r_lo - 2.0 * rb + r_hi
            if den < -1e-6:
                frac = min(0.5, max(-0.5, 0.5 * (r_lo - r_hi) / den))
        r_out[m], a_out[m], frac_out[m] = rb, ja, frac


@numba.njit(cache=True)
def _two_runs(r_a: np.ndarray, r_b: np.ndarray, valid: np.ndarray, cost: float,
              back: np.ndarray, state: np.ndarray) -> None:
    """state[m] 0 (polarity a) or 1 (b) along the stations: the sequence maximising the
    sum of the chosen polarity's positive ridge contrasts less ``cost`` per change (a
    two-state Viterbi; invalid stations score nothing)."""
    s0, s1 = 0.0, 0.0
    for m in range(r_a.size):
        g0 = max(r_a[m], 0.0) if valid[m] else 0.0
        g1 = max(r_b[m], 0.0) if valid[m] else 0.0
        back[m, 0] = 0 if s0 >= s1 - cost else 1
        back[m, 1] = 1 if s1 >= s0 - cost else 0
        s0, s1 = max(s0, s1 - cost) + g0, max(s1, s0 - cost) + g1
    st = 0 if s0 >= s1 else 1
    for m in range(r_a.size - 1, -1, -1):
        state[m] = st
        st = back[m, st]


@numba.njit(cache=True)
def _abs_median(grey: np.ndarray, valid: np.ndarray, csm: np.ndarray, work: np.ndarray,
                med: np.ndarray, cum: np.ndarray) -> None:
    """cum: the cumulative median over the valid stations of their absolute profiles
    (grey (M, S): each station's departure from its own mean, csm its cumulative
    profiles; work (M, S) and med (S) scratch)."""
    s_n = grey.shape[1]
    n = 0
    for m in range(grey.shape[0]):
        if valid[m]:
            mu = csm[m, s_n] / s_n
            for s in range(s_n):
                work[n, s] = abs(grey[m, s] - mu)
            n += 1
    _column_medians(work, n, med)
    for s in range(s_n):
        cum[s + 1] = cum[s] + med[s]


@numba.njit(cache=True)
def _one_shade_two_runs(csm: np.ndarray, r_two: np.ndarray, a_two: np.ndarray,
                        state: np.ndarray, valid: np.ndarray, w: int, thr: float,
                        min_run: int, core_frac: float, work: np.ndarray) -> bool:
    """Whether the stations (``_two_runs``' state: 0 bright, 1 dark) hold at least
    min_run ridges of at least thr of each polarity and the core is about one grey level
    along both runs (the medians of the two runs' cores differ by at most core_frac
    times the smaller run's median contrast): a conductor keeps its own shade where the
    ground behind it changes from darker to lighter; a line that runs from a conductor
    onto another structure (a shadow, a field edge) does not. work: (M, >= 2) scratch."""
    core = np.zeros(2)
    con = np.zeros(2)
    medians = np.empty(2)
    for j in range(2):
        n = 0
        for m in range(state.size):
            if valid[m] and state[m] == j and r_two[j, m] >= thr:
                work[n, 0] = _box(csm[m], a_two[j, m], w)
                work[n, 1] = r_two[j, m]
                n += 1
        if n < min_run:
            return False
        _column_medians(work[:, :2], n, medians)
        core[j], con[j] = medians[0], medians[1]
    return abs(core[0] - core[1]) <= core_frac * min(con[0], con[1])


@numba.njit(cache=True)
def _best_ridge(cum: np.ndarray, w_max: int, gap: int, flank: int,
                pol_in: int) -> tuple[float, int, int, int]:
    """(contrast, width, start, polarity) of the best ridge of a cumulative profile, of
    polarity pol_in (0: either); ties keep the first (bright, narrow, left)."""
    s_n = cum.size - 1
    best = -np.inf
    bw, ba, bp = 1, gap + flank, (pol_in if pol_in != 0 else 1)
    for pol in (1, -1):
        if pol_in != 0 and pol != pol_in:
            continue
        for w in range(1, w_max + 1):
            for a in range(gap + flank, s_n - w - gap - flank + 1):
                r = _ridge(cum, a, w, pol, gap, flank)
                if r > best:
                    best, bw, ba, bp = r, w, a, pol
    return best, bw, ba, bp


@numba.njit(cache=True)
def ridge_profiles(grey: np.ndarray, samples: np.ndarray, valid: np.ndarray, x: np.ndarray,
                   base: np.ndarray, lines: np.ndarray, both_polarities: bool, colour: bool,
                   w_max: int, gap: int, flank: int, rad: int, fit_tol: float,
                   min_valid: int, flip_min: int, flip_cost: float,
                   flip_core_frac: float) -> np.ndarray:
    """Cross-profile ridge fit of L lines (see profiles.measure_lines).

    grey (L, M, S) float32 and samples (L, M, S, 3) uint8 BGR across L lines at M
    stations; valid (L, M); x (L, M) station positions about the middle, base (L, M, 2)
    station points, lines (L, 6) as station_maps. Candidate k is line k measured with
    either polarity, or with ``both_polarities`` line k // 2 as a bright (k even) and
    as a dark (k odd) ridge (one line's samples serve both).

    Polarity along the line: the width, start and polarity of the ridge come from the
    median profile over the stations; where that shows no ridge at least half as strong
    as the median of the stations' absolute profiles (each station's departure from its
    own mean: a ridge of either sign), the latter's width and start are tried. Each
    station then measures the ridge of that width near that start with both
    polarities, and the polarity along the line is the sequence of the larger
    responses at ``flip_cost`` times the median's contrast per change (``_two_runs``).
    Where each polarity holds at least ``flip_min`` stations with a ridge 0.4 times the
    median's contrast and the core is of one shade along both (``_one_shade_two_runs``:
    a conductor whose contrast changes sign as it crosses from light ground to dark),
    the stations keep their own polarity and the fit is "mixed"; else (or ``flip_min``
    0) every station has the median profile's polarity. A mixed fit's polarity is the
    majority's of its good stations; with ``both_polarities``, the candidate
    forced to the other polarity is left unmeasured (it would be the same fit).

    Returns (K, 24) per candidate: measured (1.0, else 0.0: too few valid stations or
    fitted centres), polarity, width, contrast, noise, snr, coverage, rms residual, the
    fitted line's ends at the first and last station (u1, v1, u2, v2), core BGR, flank
    BGR (NaN x 3 without ``colour`` or where not measured), and the supported segment
    (u1, v1, u2, v2: the fitted line from the first to the last station in the fit,
    half a station pitch beyond each), the texture count: at each station the
    local maxima of the station's ridge response (same width and polarity) at least
    half the station's own, beyond the core and its gap, counted if there is one on
    either side (else 0), and the median of that over the good stations (shingles,
    furrows, crop rows: a ridge among its like; a wire over the ground: 0), and the
    mixed fraction: the good stations of the minority polarity over all good ones (0
    for a fit of one polarity).
    """
    l_n, m_n, s_n = grey.shape
    k_n = 2 * l_n if both_polarities else l_n
    t = (s_n - 1) // 2
    out = np.zeros((k_n, 24))
    out[:, 12:22] = np.nan
    profiles = np.empty((m_n, s_n))  # the valid stations' profiles, to take medians of
    per_station = np.empty((m_n, 6))  # the valid or good stations' values, likewise
    med = np.empty(s_n)
    cmed = np.zeros(s_n + 1)
    cabs = np.zeros(s_n + 1)
    csm = np.zeros((m_n, s_n + 1))  # each station's cumulative profile
    c_st = np.zeros(m_n)
    a_st = np.zeros(m_n, np.int64)
    f_st = np.zeros(m_n)
    p_st = np.zeros(m_n, np.int64)
    r_two = np.zeros((2, m_n))
    a_two = np.zeros((2, m_n), np.int64)
    f_two = np.zeros((2, m_n))
    back = np.zeros((m_n, 2), np.int64)
    state = np.zeros(m_n, np.int64)
    good = np.zeros(m_n, np.bool_)
    tex_st = np.zeros(m_n, np.int64)
    tex_hist = np.zeros(s_n + 1, np.int64)
    centre = np.zeros(m_n)
    dlr = np.zeros(m_n)
    wf = np.zeros(m_n)
    medians = np.empty(2)
    med_line = -1  # the line whose median profile cmed holds
    abs_line = False  # whether cabs holds its absolute one
    best_any, best_abs, w_abs, a_abs = 0.0, 0.0, 1, gap + flank
    for k in range(k_n):
        li = k // 2 if both_polarities else k
        pol_in = (1 if k % 2 == 0 else -1) if both_polarities else 0
        row = out[k]
        n_ok = 0
        for m in range(m_n):
            if valid[li, m]:
                n_ok += 1
        if n_ok < min_valid:
            continue
        if li != med_line:  # (a line measured once per polarity: its profiles are one)
            for m in range(m_n):
                for s in range(s_n):
                    csm[m, s + 1] = csm[m, s] + grey[li, m, s]
            # Median profile over the valid stations.
            n = 0
            for m in range(m_n):
                if valid[li, m]:
                    for s in range(s_n):
                        profiles[n, s] = grey[li, m, s]
                    n += 1
            _column_medians(profiles, n, med)
            for s in range(s_n):
                cmed[s + 1] = cmed[s] + med[s]
            med_line = li
            abs_line = False
        best, bw, ba, bp = _best_ridge(cmed, w_max, gap, flank, pol_in)
        lo_a = gap + flank
        hi_a = s_n - bw - gap - flank
        # Per station: the ridge of that width and polarity near the median's centre.
        a0, a1 = max(lo_a, ba - rad), min(hi_a, ba + rad)
        _station_ridges(csm, bw, a0, a1, bp, gap, flank, c_st, a_st, f_st)
        for m in range(m_n):
            p_st[m] = bp
        # Of either polarity along the line where it changes sign (see above); not
        # tried where too few stations lack a ridge for the other polarity's run.
        n_weak = 0
        for m in range(m_n):
            if valid[li, m] and c_st[m] < 0.4 * max(best, 1.0):
                n_weak += 1
        mixed = False
        if flip_min > 0 and n_weak >= flip_min:
            if not abs_line:
                _abs_median(grey[li], valid[li], csm, profiles, med, cabs)
                best_any = _best_ridge(cmed, w_max, gap, flank, 0)[0]
                best_abs, w_abs, a_abs, _ = _best_ridge(cabs, w_max, gap, flank, 1)
                abs_line = True
            use_abs = best_abs > 2.0 * max(best_any, 0.0)
            cw, ca = (w_abs, a_abs) if use_abs else (bw, ba)
            a0, a1 = max(lo_a, ca - rad), min(s_n - cw - gap - flank, ca + rad)
            _station_ridges(csm, cw, a0, a1, 1, gap, flank, r_two[0], a_two[0], f_two[0])
            _station_ridges(csm, cw, a0, a1, -1, gap, flank, r_two[1], a_two[1], f_two[1])
            ref = max(best_any, best_abs, 1.0)
            _two_runs(r_two[0], r_two[1], valid[li], flip_cost * ref, back, state)
            mixed = _one_shade_two_runs(csm, r_two, a_two, state, valid[li], cw, 0.4 * ref,
                                        flip_min, flip_core_frac, per_station)
            if mixed:
                bw = cw
                hi_a = s_n - bw - gap - flank
                for m in range(m_n):
                    j = state[m]
                    c_st[m], a_st[m], f_st[m] = r_two[j, m], a_two[j, m], f_two[j, m]
                    p_st[m] = 1 - 2 * j
        for m in range(m_n):
            cs = csm[m]
            rb, ja, pol = c_st[m], a_st[m], p_st[m]
            # Ridges like this one beside it at this station (texture, see above).
            n_left, n_right = 0, 0
            if rb > 0.0:
                for a in range(lo_a + 1, hi_a):
                    if abs(a - ja) <= bw + gap:
                        continue
                    r = _ridge(cs, a, bw, pol, gap, flank)
                    if (r >= 0.5 * rb and r >= _ridge(cs, a - 1, bw, pol, gap, flank)
                            and r > _ridge(cs, a + 1, bw, pol, gap, flank)):
                        if a < ja:
                            n_left += 1
                        else:
                            n_right += 1
            tex_st[m] = n_left + n_right if min(n_left, n_right) >= 1 else 0
            centre[m] = ja + f_st[m] + 0.5 * (bw - 1) - t
            dlr[m] = _box(cs, ja - gap - flank, flank) - _box(cs, ja + bw + gap, flank)
        # Medians over the valid stations: contrast, flank difference, then its spread.
        n = 0
        for m in range(m_n):
            if valid[li, m]:
                per_station[n, 0], per_station[n, 1] = c_st[m], dlr[m]
                n += 1
        _column_medians(per_station[:, :2], n, medians)
        con, mid = medians[0], medians[1]
        n = 0
        for m in range(m_n):
            if valid[li, m]:
                per_station[n, 0] = abs(dlr[m] - mid)
                n += 1
        _column_medians(per_station[:, :1], n, medians)
        mad = medians[0]
        nz = max(1.4826 * mad / np.sqrt(2.0), 0.5)
        thr = max(3.0 * nz, 0.4 * con, 1.5)
        n_good = 0
        n_bright = 0
        for m in range(m_n):
            good[m] = valid[li, m] and c_st[m] >= thr
            wf[m] = 1.0 if good[m] else 0.0
            if good[m]:
                n_good += 1
                if p_st[m] > 0:
                    n_bright += 1
        if mixed:  # (its polarity: the majority's of its good stations)
            bp = 1 if 2 * n_bright >= n_good else -1
            if pol_in != 0 and bp != pol_in:
                continue  # (the candidate of the majority's polarity is this fit)
        row[23] = (n_good - n_bright if bp > 0 else n_bright) / max(n_good, 1)
        # The texture count: the median over the good stations (the lower one).
        for v in range(s_n + 1):
            tex_hist[v] = 0
        for m in range(m_n):
            if good[m]:
                tex_hist[tex_st[m]] += 1
        seen = 0
        for v in range(s_n + 1):
            seen += tex_hist[v]
            if 2 * seen >= n_good:
                row[22] = v
                break
        # Robust line fit of the centres: t = alpha + beta * x, one outlier pass.
        al, be, sw = _wls(x[li], centre, wf)
        if np.isnan(al):
            continue
        tol = max(fit_tol, 0.5 * bw)
        for m in range(m_n):
            if abs(centre[m] - (al + be * x[li, m])) > tol:
                wf[m] = 0.0
        al, be, sw = _wls(x[li], centre, wf)
        if not (sw >= 3 and np.isfinite(al)):
            continue
        ss = 0.0
        for m in range(m_n):
            ss += wf[m] * (centre[m] - (al + be * x[li, m])) ** 2
        row[0], row[1], row[2] = 1.0, bp, bw
        row[3], row[4], row[5] = con, nz, con / nz
        row[6], row[7] = n_good / n_ok, np.sqrt(ss / max(sw, 1.0))
        # The fitted line: the centre offsets along the normal at the end stations.
        for j, col in ((0, 8), (m_n - 1, 10)):
            off = al + be * x[li, j]
            row[col] = base[li, j, 0] + off * lines[li, 4]
            row[col + 1] = base[li, j, 1] + off * lines[li, 5]
        # The supported segment: from the first to the last station whose ridge is in
        # the fit, on the fitted line, half a station pitch beyond each.
        j_lo, j_hi = -1, -1
        for m in range(m_n):
            if wf[m] > 0.0:
                if j_lo < 0:
                    j_lo = m
                j_hi = m
        half = 0.5 * (x[li, m_n - 1] - x[li, 0]) / max(m_n - 1, 1)
        ddx, ddy = lines[li, 2] - lines[li, 0], lines[li, 3] - lines[li, 1]
        dn = max(np.sqrt(ddx * ddx + ddy * ddy), 1e-9)
        ddx, ddy = ddx / dn, ddy / dn  # the direction stations advance in
        for j, col, ext in ((j_lo, 18, -half), (j_hi, 20, half)):
            off = al + be * (x[li, j] + ext)
            row[col] = base[li, j, 0] + ext * ddx + off * lines[li, 4]
            row[col + 1] = base[li, j, 1] + ext * ddy + off * lines[li, 5]
        if colour:
            _ridge_colours(samples[li], a_st, bw, good, gap, flank, per_station, row[12:18])
    return out
