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
from companion.vision.line_kernels import ridge_profiles, station_maps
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
    #: The part of the line where the ridge was found (u1, v1, u2, v2): first to last
    #: station in the fit; a reported line's (at acquisition) then ends where the
    #: conductor's own evidence ends (``conductor_extent``): a wire ending at a pole in
    #: view ends there, not past its insulators.
    segment: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    #: Ridges like this one beside it in its cross profile, on both sides
    #: (``line_kernels.ridge_profiles``): 0 for a wire over the ground, several in a texture
    #: of parallel lines (shingles, furrows, crop rows).
    texture: int = 0
    #: The plane the fit was measured on: "grey" (luminance), or "chroma" for a
    #: line found and measured in the chroma plane (``radon.chroma_plane``): its
    #: polarity, width, contrast and noise are the chroma's (-1: less saturated than
    #: the ground), its core and flank colours the image's; the tests that measure the
    #: line again on a grey image (the edge rim) measure it there.
    plane: str = "grey"
    #: The fraction of the ridge's stations of the other polarity than ``polarity``
    #: (its majority's): a conductor whose contrast changes sign along it, as it
    #: crosses from light ground to dark (``line_kernels.ridge_profiles``); 0 for a
    #: ridge of one polarity. A mixed ridge is brighter than the ground somewhere, so
    #: it is no cast shadow, and it is of either polarity to the tracker.
    mixed: float = 0.0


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
    geometry = np.array([(ln.x1, ln.y1, ln.x2, ln.y2, *ln.normal) for ln in lines])
    x, base_pts, valid, map_x, map_y = station_maps(geometry, m, t, 2.0 * sc, width, height)
    samples = cv2.remap(image_bgr, map_x, map_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).reshape(len(lines), m, 2 * t + 1, 3)
    grey = samples.astype(np.float32) @ _BGR_TO_GREY  # (K, M, S); numpy's (BLAS) rounding
    fits = ridge_profiles(grey, samples, valid, x, base_pts, geometry, both_polarities, colour,
                          w_max, gap, flank, max(2, round(3.0 * sc)), 1.5 * sc,
                          max(4, m // 3), params.profile_flip_min_stations,
                          params.profile_flip_cost, params.profile_flip_core_frac)
    out: list[ProfileFit | None] = []
    for (measured, polarity, width_px, contrast, noise, snr, coverage, residual_px,
         u1, v1, u2, v2, *rest) in fits.tolist():
        bgr, seg, texture, mixed = rest[:6], rest[6:10], rest[10], rest[11]
        fitted = ImageLine.from_points((u1, v1), (u2, v2), width, height) if measured else None
        if fitted is None:
            out.append(None)
            continue
        out.append(ProfileFit(
            line=fitted, polarity=int(polarity), width_px=width_px, contrast=contrast,
            noise=noise, snr=snr, coverage=coverage, residual_px=residual_px,
            core_bgr=(bgr[0], bgr[1], bgr[2]), flank_bgr=(bgr[3], bgr[4], bgr[5]),
            segment=(min(max(seg[0], 0.0), width - 1.0), min(max(seg[1], 0.0), height - 1.0),
                     min(max(seg[2], 0.0), width - 1.0), min(max(seg[3], 0.0), height - 1.0)),
            texture=int(texture), mixed=mixed))
    return out


@dataclass(frozen=True)
class IntegralFit:
    """The line-integral evidence of a measured ridge (``integral_evidence``).

    ``t_stat``: the mean over the stations of the ridge contrast at the line's own
    position (no search per station) over its standard error; ``positive_frac``: the
    fraction of stations where it is positive (a wire runs through the frame, clutter
    lines up for a part of it); ``line`` and ``segment``: the best line of a small
    search around the fitted one, from its first to its last positive station.
    """

    t_stat: float
    positive_frac: float
    line: ImageLine
    segment: tuple[float, float, float, float]


def integral_evidence(image_bgr: np.ndarray, fits: list[ProfileFit], params: VisionParams,
                      ) -> list[IntegralFit | None]:
    """For each fit, the ridge of its width and polarity measured at FIXED offsets along
    the whole line (a station every ``integral_pitch_px``, at most
    ``integral_max_stations``), for the lines within +-1 px and +-0.3 deg of the fitted
    one; the best t-statistic's (None where fewer than 8 stations fit in the image). A
    faint wire (per-station contrast near the noise) is found by its sum over hundreds
    of pixels, not by each station."""
    if not fits:
        return []
    height, width = image_bgr.shape[:2]
    grey = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY) if image_bgr.ndim == 3 else image_bgr
    grey = grey.astype(np.float32)
    sc = params.scale(width)
    gap = max(1, round(params.profile_gap_px * sc))
    flank = max(2, round(params.profile_flank_px * sc))
    d_rho = np.arange(-1.0, 1.01, 0.5)
    d_th = np.radians(np.array([-0.3, 0.0, 0.3]))
    dth = np.repeat(d_th, d_rho.size)[:, None, None]  # (V, 1, 1)
    drh = np.tile(d_rho, d_th.size)[:, None, None]
    v_n = dth.shape[0]
    out: list[IntegralFit | None] = []
    for fit in fits:
        ln = fit.line
        w = max(1, round(fit.width_px))
        n = w + 2 * (gap + flank)
        offs = np.arange(n) - 0.5 * (n - 1)
        length = ln.length_px
        m = int(min(params.integral_max_stations, max(8, length // params.integral_pitch_px)))
        cx, cy = 0.5 * (ln.x1 + ln.x2), 0.5 * (ln.y1 + ln.y2)
        s = (np.arange(m) + 0.5) / m * length - 0.5 * length  # along, about the middle
        ux, uy = (ln.x2 - ln.x1) / max(length, 1e-9), (ln.y2 - ln.y1) / max(length, 1e-9)
        nx, ny = -uy, ux
        # (V, M, N): variant v turns the line by d_th about its middle and shifts it.
        across = drh + dth * s[None, :, None] + offs[None, None, :]
        along = s[None, :, None]
        mx = (cx + along * ux + across * nx).astype(np.float32)
        my = (cy + along * uy + across * ny).astype(np.float32)
        inside = ((mx >= 0) & (mx <= width - 1) & (my >= 0) & (my <= height - 1)).all(axis=2)
        smp = cv2.remap(grey, mx.reshape(v_n * m, n), my.reshape(v_n * m, n),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(v_n, m, n)
        core = smp[:, :, gap + flank:gap + flank + w].mean(axis=2)
        left = smp[:, :, :flank].mean(axis=2)
        right = smp[:, :, n - flank:].mean(axis=2)
        c = fit.polarity * np.minimum(core - left, core - right)  # (V, M)
        k = inside.sum(axis=1)
        cz = np.where(inside, c, 0.0)
        mean = cz.sum(axis=1) / np.maximum(k, 1)
        var = (np.where(inside, (c - mean[:, None]) ** 2, 0.0).sum(axis=1)
               / np.maximum(k - 1, 1))
        t_all = np.where(k >= 8, mean / np.maximum(np.sqrt(var), 0.5) * np.sqrt(k), -np.inf)
        v = int(np.argmax(t_all))
        if not np.isfinite(t_all[v]):
            out.append(None)
            continue
        t = float(t_all[v])
        ok = inside[v]
        pos = (c[v] > 0.0) & ok
        frac = float(pos[ok].mean())
        mid_off = float(drh[v, 0, 0])
        rot = float(dth[v, 0, 0])
        # The variant's line: through the shifted middle, turned by rot.
        px, py = cx + mid_off * nx, cy + mid_off * ny
        dx = ux * math.cos(rot) + nx * math.sin(rot)
        dy = uy * math.cos(rot) + ny * math.sin(rot)
        line = ImageLine.from_points((px - dx, py - dy), (px + dx, py + dy), width, height)
        if line is None:
            out.append(None)
            continue
        idx = np.flatnonzero(pos)
        seg = fit.segment
        if idx.size:
            a, b = s[idx[0]], s[idx[-1]]
            seg = (min(max(px + a * dx, 0.0), width - 1.0),
                   min(max(py + a * dy, 0.0), height - 1.0),
                   min(max(px + b * dx, 0.0), width - 1.0),
                   min(max(py + b * dy, 0.0), height - 1.0))
        out.append(IntegralFit(t_stat=t, positive_frac=frac, line=line, segment=seg))
    return out


def conductor_extent(grey: np.ndarray, fit: ProfileFit, params: VisionParams,
                     ) -> tuple[float, float, float, float]:
    """The fit's supported segment with its ends moved in to where the conductor's own
    evidence ends (``fit.segment`` unchanged where it holds to its ends).

    The segment of ``measure_lines`` runs from the first to the last of its stations in
    the fit, a station pitch (a few percent of the line) apart: past a wire's end at a
    pole, the insulator string and the pole line up with it and a station or two still
    finds a ridge there, so the segment runs on through them. Here the segment is walked
    at a fine pitch (``extent_pitch_px``) and each fine station is conductor-like when
    its ridge of the conductor's polarity and width (up to twice it, plus one pixel), at
    the fitted line (within a pixel at the reference width), has the fit's contrast
    threshold (``line_kernels.ridge_profiles``': 3 noise, 0.4 contrast) and is stronger
    than any wider one there (an insulator disc, a pole or a painted band is a wide
    ridge). An end is the outermost conductor-like station whose window of
    ``extent_window`` fine stations inward holds at least ``extent_min_frac`` of them
    conductor-like: a wire is a ridge at nearly every pixel along it, an insulator
    string one between its discs. Between the two ends, a run of ``extent_window`` or
    more stations none of which is conductor-like, where a wider ridge of the threshold's
    contrast dominates in at least half of them, is a structure in line with the wire (a
    dead-end insulator string with its clamp and the next span's hardware beyond it, a
    pole): the segment is the part on either side of such runs with the most
    conductor-like stations (a gap without a wider ridge, a wire occluded or faint over a
    bright patch, is not one). ``grey``: float32 of the image the fit was measured on (a
    fit measured on the chroma plane keeps its segment).
    """
    if fit.plane != "grey":  # (its contrast and noise are another plane's)
        return fit.segment
    x1, y1, x2, y2 = fit.segment
    length = math.hypot(x2 - x1, y2 - y1)
    width = grey.shape[1]
    sc = params.scale(width)
    pitch = max(1.0, params.extent_pitch_px * sc)
    n_win = params.extent_window
    n = int(length // pitch)
    if n < 2 * n_win:
        return fit.segment
    gap = max(1, round(params.profile_gap_px * sc))
    flank = max(2, round(params.profile_flank_px * sc))
    bw = max(1, round(fit.width_px))
    w_narrow = 2 * bw + 1
    w_max = max(w_narrow + 1, round(params.profile_max_width_px * sc))
    rad = max(1, round(sc))
    t = rad + w_max + gap + flank  # half range: every window below fits in it
    ux, uy = (x2 - x1) / length, (y2 - y1) / length
    nx, ny = -uy, ux
    s = (np.arange(n) + 0.5) * pitch
    offs = np.arange(-t, t + 1, dtype=np.float64)
    mx = (x1 + s[:, None] * ux + offs[None, :] * nx).astype(np.float32)
    my = (y1 + s[:, None] * uy + offs[None, :] * ny).astype(np.float32)
    prof = cv2.remap(grey, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    cs = np.zeros((n, 2 * t + 2), np.float64)
    np.cumsum(prof, axis=1, out=cs[:, 1:])
    # (A mixed fit, ``ProfileFit.mixed``: each station's own polarity, the larger ridge.)
    pols = (1.0, -1.0) if fit.mixed > 0.0 else (float(fit.polarity),)

    def best_ridge(w_lo: int, w_hi: int) -> np.ndarray:
        best = np.full(n, -np.inf)
        for w in range(w_lo, w_hi + 1):
            # Cores of width w whose centre lies within rad of the line (index t).
            a_lo = t - rad - (w - 1) // 2
            a = np.arange(a_lo, a_lo + 2 * rad + 1)
            core = (cs[:, a + w] - cs[:, a]) / w
            left = (cs[:, a - gap] - cs[:, a - gap - flank]) / flank
            right = (cs[:, a + w + gap + flank] - cs[:, a + w + gap]) / flank
            for pol in pols:
                r = np.minimum(pol * (core - left), pol * (core - right)).max(axis=1)
                np.maximum(best, r, out=best)
        return best

    narrow = best_ridge(1, w_narrow)
    wide = best_ridge(w_narrow + 1, w_max)
    thr = max(3.0 * fit.noise, 0.4 * fit.contrast, 1.5)
    ok = (narrow >= thr) & (narrow >= wide)
    need = params.extent_min_frac * n_win
    win = np.convolve(ok.astype(np.float64), np.ones(n_win), mode="valid")  # win[i]: ok[i:i+n_win]
    starts = np.flatnonzero(ok[: n - n_win + 1] & (win >= need))
    ends = np.flatnonzero(ok[n_win - 1:] & (win >= need)) + n_win - 1
    if starts.size == 0 or ends.size == 0 or ends[-1] - starts[0] < n_win:
        return fit.segment
    wider = (wide >= thr) & (wide > narrow)  # (a structure stands out as much as the wire)
    lo, hi = _beside_structures(ok, wider, int(starts[0]), int(ends[-1]), n_win)
    a, b = float(s[lo] - 0.5 * pitch), float(s[hi] + 0.5 * pitch)
    return (x1 + a * ux, y1 + a * uy, x1 + b * ux, y1 + b * uy)


def _beside_structures(ok: np.ndarray, wider: np.ndarray, lo: int, hi: int,
                       n_win: int) -> tuple[int, int]:
    """The run of stations lo..hi cut at the structures in line with the conductor
    (``conductor_extent``: n_win or more stations, none ``ok``, a ``wider`` ridge in at
    least half of them): the piece with the most ``ok`` stations (first and last index)."""
    pieces, start, i = [], lo, lo
    while i <= hi:
        if ok[i]:
            i += 1
            continue
        j = i
        while j <= hi and not ok[j]:
            j += 1
        if j - i >= n_win and wider[i:j].mean() >= 0.5:
            pieces.append((start, i - 1))
            start = j
        i = j
    pieces.append((start, hi))
    return max(pieces, key=lambda p: int(ok[p[0]:p[1] + 1].sum()))
