"""Foreign objects near the conductor: colour anomalies in a band along the line.

The band (``VisionParams.object_band_frac`` of the image width either side of the best
line) is resampled from the work image so that the line is its centre column. Along a
power line everything else under the camera runs parallel to it: the conductor, its
shadow, tracks, field edges, crop rows. So each column of the band has one background
colour, its median along the line, and an object is a compact blob whose colour
differs from its column's background by more than ``object_k_mad`` times that column's
median deviation (texture level). Blobs are cleaned (opening, closing), labelled and
kept if their size is within limits relative to the image, compact (fill ratio,
elongation) and not a structure across the whole band (a pad, a crossing track). The
colours are compared with the band's saturation raised (``saturated_band``: a brown
nest on grass differs mostly in hue), and a region too big to be an object (the
take-off pad) is searched again with a background model of its own, for objects on
the wire over it. A box reaching the image border is marked ``clipped``.

On the line: the blob overlaps the conductor's column AND the conductor is hidden
under it over at least ``min_occlusion`` of the blob's length: its ridge contrast
drops below half its median along the line, or the core's colour is no longer the
blend of the wire's and its flanks' colours seen elsewhere along the line (a small
white bag over a light wire: its blurred outline is a ridge of its own, but of the
bag's colour). Something lying on the ground under the conductor does not hide it
(the wire is drawn over it, blended with it as with the ground), so it is reported
off the line. For the same reason an object on the line ends where the wire is seen
again: the colour mask may join ground beside the object to it (a lighter patch of
grass below a nest, its shadow), and the wire runs visible over that part, so an
on-line blob's box, centre (the hover point), area and occlusion are those of its
rows over the conductor's hidden run and the object's blurred or narrowing ends
(``band_scan._components``, ``object_kernels.object_rows``); whether it is an object
is judged on the blob as found.

An object whose colour is the ground's (dark-brown debris over a brown stain or dark
asphalt) is seen ON the wire only: beside it the colour blobs miss it, or merge it
with the stain into a long, weak blob whose occlusion is diluted, while over its
length the wire itself is interrupted. So the conductor's own run is judged too
(``object_kernels.wire_interruptions``): a run of band rows where the conductor is
hidden and its core's colour is anomalous against the wire's own run (its column's
background) is an object on the line, its along extent the run's (its across extent
the anomaly's next to the core, at most as wide as it is long), unless an on-line
blob already covers it. Only the conductor's columns are judged so: a road marking's
dashes beside the line stay ground off the line.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.vision.band_scan import (
    C_AREA,
    C_BX,
    C_CONF,
    C_CONTRAST,
    C_CX,
    C_CY,
    C_OCCL,
    C_ON_LINE,
    scan_band,
)
from companion.vision.imageline import ImageLine
from companion.vision.object_kernels import region_inside, round_to_uint8
from companion.vision.params import VisionParams


@dataclass(frozen=True)
class DetectedObject:
    """A foreign-object candidate in image pixels (full resolution).

    ``x, y, w, h``: axis-aligned box (top-left corner, size); ``along_px``/``across_px``
    its extent along and across the line (independent of the line's image angle);
    ``occlusion`` the fraction of its length over which the conductor is hidden;
    ``contrast`` its mean colour distance over the detection threshold; ``clipped``: the
    box reaches the image border (entering or leaving the view), so its centre and size
    are those of the visible part only.
    """

    x: int
    y: int
    w: int
    h: int
    on_line: bool
    confidence: float
    centre_px: tuple[float, float]
    along_px: float
    across_px: float
    offset_px: float  # signed distance of the centre from the line (along its normal)
    occlusion: float
    contrast: float
    area_px: int
    clipped: bool = False

    def to_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "w": self.w, "h": self.h, "on_line": self.on_line,
                "confidence": self.confidence}


@dataclass(frozen=True)
class LineRidge:
    """What the object test needs to know of the conductor: where and how it looks."""

    line: ImageLine
    #: +1 brighter than the ground, -1 darker, 0 either (its sign changes along it).
    polarity: int
    width_px: float
    #: The wire's colour at full resolution (NaN: unknown, e.g. a grey image).
    core_bgr: tuple[float, float, float] = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class ObjectScan:
    """Objects found in the band, and whether the band could be checked at all
    (False: the visible line is too short for a band of its own; no object is
    reported then)."""

    objects: tuple[DetectedObject, ...]
    checked: bool


def _band_transform(line: ImageLine, factor: int, half_cols: int) -> np.ndarray:
    """2x3 map band (col, row) -> work image (u, v): rows along the line from (x1, y1)."""
    f = float(factor)
    half = 0.5 * (f - 1.0)
    length = max(line.length_px, 1e-9)
    dx, dy = (line.x2 - line.x1) / length, (line.y2 - line.y1) / length
    nx, ny = line.normal
    p1 = ((line.x1 - half) / f, (line.y1 - half) / f)
    return np.array([[nx, dx, p1[0] - half_cols * nx],
                     [ny, dy, p1[1] - half_cols * ny]], dtype=np.float64)


def detect_objects(small_bgr: np.ndarray, factor: int, full_size: tuple[int, int],
                   ridge: LineRidge, params: VisionParams) -> ObjectScan:
    """Objects in the band along ``ridge.line``; ``small_bgr`` is the work image.

    The band is sampled at about ``object_band_rows`` pixels across the image's
    shorter side (the work image is downscaled further by an integer factor): objects
    are tens of pixels wide, and the per-pixel cost of the background model is what
    matters here.
    """
    width, height = full_size
    d = max(1, int(min(width, height) / params.object_band_rows / factor))
    if d > 1:
        small_bgr = cv2.resize(small_bgr, (small_bgr.shape[1] // d, small_bgr.shape[0] // d),
                               interpolation=cv2.INTER_AREA)
    f = factor * d
    half_cols = max(4, round(params.object_band_frac * width / f))
    rows = int(ridge.line.length_px / f)
    cols = 2 * half_cols + 1
    if rows < 8:
        return ObjectScan(objects=(), checked=False)
    m = _band_transform(ridge.line, f, half_cols)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    band = cv2.warpAffine(small_bgr, m, (cols, rows), flags=flags,
                          borderMode=cv2.BORDER_REPLICATE)
    band = cv2.GaussianBlur(band, (3, 3), 0)
    h_w, w_w = small_bgr.shape[:2]
    (m00, m01, m02), (m10, m11, m12) = m.tolist()
    corner_uv = [(m00 * x + m01 * y + m02, m10 * x + m11 * y + m12)
                 for x, y in ((0.0, 0.0), (cols - 1.0, 0.0), (0.0, rows - 1.0),
                              (cols - 1.0, rows - 1.0))]
    if all(0.0 <= u <= w_w - 1 and 0.0 <= v <= h_w - 1 for u, v in corner_uv):
        valid = np.ones((rows, cols), bool)  # the whole band lies inside the image
    else:
        inside = cv2.warpAffine(_opaque(h_w, w_w), m, (cols, rows),
                                flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        valid = inside > 0
    # Background model, seeds and mask in one compiled pass (object_kernels.object_mask): two
    # passes of the per-column background (the second without what the first found
    # anomalous: a pad or an object covering much of a column would bias it), a floor
    # on the texture level (a difference under object_min_rel of the background's
    # brightness, Weber contrast, or object_min_diff grey levels is never an object),
    # seeds above k levels grown by a pixel into what is above a lower threshold, and
    # the conductor's own columns bridged where a blob covers both sides of it.
    bgr_band = band
    band = saturated_band(band)
    g = _BandGeometry(band=band, m=m, f=f, c0=half_cols,
                      hw=max(0, round(0.5 * ridge.width_px / f - 0.5)),
                      tol=max(0, round(params.object_column_tol_px * factor / f)),
                      step=max(1, rows // _STAT_ROWS), width=width, height=height)
    hidden = _Hidden(args=(bgr_band, g.hw, int(ridge.polarity),
                           np.array(ridge.core_bgr, np.float64),
                           float(params.occlusion_residual_frac)),
                     rows=np.zeros(rows, np.bool_), done=np.zeros(1, np.bool_))
    out, region, dist = _scan(g, valid, ridge, params, hidden, _NOTHING_EXPLAINED)
    if region is not None:
        # A region too big to be an object (the take-off pad) breaks the one-background-
        # per-column model where it covers a column's rows: in the columns it covers
        # most, its colour is the background and the ground beside it is anomalous, so
        # an object on the wire over that ground merges with the region. The region's
        # inside (away from its outline, and only in the columns it covers over enough
        # rows for a background of its own) is searched again with its own model; what
        # the band's model explains (ground in the region's gaps) stays explained. Only
        # for objects across the conductor: what the protocol needs from such frames
        # (the region's own edges and shading are the risk elsewhere).
        # (As many sampled rows as the background model needs: object_kernels.column_background.)
        sampled = max(4, -(-rows // g.step) // 4)
        min_rows = max(_MIN_REGION_ROWS, round(_MIN_REGION_FRAC * rows))
        inner = region_inside(region, valid, g.step, sampled, min_rows)
        if inner.any():
            out += _scan(g, inner, ridge, params, hidden, dist, wire_only=True)[0]
    out.sort(key=lambda o: -o.confidence)
    return ObjectScan(objects=tuple(out), checked=True)


@dataclass(frozen=True)
class _BandGeometry:
    band: np.ndarray
    m: np.ndarray  # band (col, row) -> work image
    f: int  # band pixel in image pixels
    c0: int  # the conductor's column
    hw: int  # its half width in band pixels
    tol: int
    step: int
    width: int
    height: int


def _scan(g: _BandGeometry, valid: np.ndarray, ridge: LineRidge, params: VisionParams,
          hidden: _Hidden, explained: np.ndarray, *,
          wire_only: bool = False) -> tuple[list[DetectedObject], np.ndarray | None,
                                            np.ndarray]:
    """Objects among the ``valid`` band pixels, with the background modelled on those
    pixels (and ``explained``, distances to another model, see object_kernels.object_mask;
    ``wire_only``: only blobs across the conductor's column); the regions too big to be
    an object (a mask, None if none); the distances.

    The mask is opened (speckle and thin lines along the band, a shadow or wire that
    breaks its column's model somewhere, narrower than the smallest object go) and
    closed (pinholes); a coarse grouping, for the size test, makes the pieces of one big
    region cut apart by thin structures (the conductor and its shadow over a pad) one
    region. Components are tested for seeds, size, fill and elongation, then (the few
    that pass) for being ground the column model missed: a blob whose colour is the
    background of a run of columns elsewhere in the band (where a big region, the pad,
    holds most of a column, that column's background is the region and the ground beside
    it turns "anomalous"; runs of a few columns, so that a thin shadow's background does
    not count, gaps of 2 bridged for the conductor and its shadow). Confidence: the
    colour anomaly and the conductor's disappearance under the blob, two independent
    pieces of evidence. All of it in one compiled call (band_scan.scan_band).
    """
    cols = g.band.shape[1]
    f, width, height = g.f, g.width, g.height
    short = min(width, height)
    k_big = 2 * max(2, round(params.object_merge_frac * short / f)) + 1
    min_side = params.object_min_frac * short / f
    max_side = params.object_max_frac * short / f
    margin = params.on_line_margin_frac * width / f + 0.5 * ridge.width_px / f
    cands, region, has_region, dist = scan_band(
        g.band, valid, explained,
        (g.tol, g.step, _Q, _Q_SIGMA, float(params.object_k_mad),
         float(params.object_k_mad_low), float(params.object_min_diff),
         float(params.object_min_rel), g.c0, g.hw + 2 + g.tol, 2),
        (_OPEN_SE, _CLOSE_SE, _ellipse(k_big)),
        (float(params.object_min_seed_frac), min_side, max_side,
         float(params.object_min_fill), float(params.object_max_elongation),
         3 * _MIN_REGION_ROWS),
        (float(params.object_k_mad_low), max(3, round(0.15 * cols)), margin, wire_only,
         float(params.min_occlusion), float(params.object_k_mad),
         float(params.object_min_confidence)),
        hidden.args, hidden.rows, hidden.done)
    m = g.m
    out: list[DetectedObject] = []
    for row in cands.tolist():
        bx, by, bw, bh, area = (int(v) for v in row[C_BX:C_AREA + 1])
        # Band box corners -> full-resolution image box.
        corners = np.array([[bx - 0.5, by - 0.5], [bx + bw - 0.5, by - 0.5],
                            [bx - 0.5, by + bh - 0.5], [bx + bw - 0.5, by + bh - 0.5]])
        uv_w = corners @ m[:, :2].T + m[:, 2]
        uv = (uv_w + 0.5) * f - 0.5
        u0 = max(0.0, float(uv[:, 0].min()))
        v0 = max(0.0, float(uv[:, 1].min()))
        u1 = min(width - 1.0, float(uv[:, 0].max()))
        v1 = min(height - 1.0, float(uv[:, 1].max()))
        cx, cy = row[C_CX], row[C_CY]
        cw = np.array([cx, cy]) @ m[:, :2].T + m[:, 2]
        cu, cv = (float(cw[0]) + 0.5) * f - 0.5, (float(cw[1]) + 0.5) * f - 0.5
        x0, y0 = math.floor(u0 + 0.5), math.floor(v0 + 0.5)
        # Within a band pixel of the border: the blob may continue outside the image.
        clipped = min(u0, v0) <= f or u1 >= width - 1.0 - f or v1 >= height - 1.0 - f
        out.append(DetectedObject(
            x=x0, y=y0, w=max(1, math.floor(u1 + 0.5) - x0 + 1),
            h=max(1, math.floor(v1 + 0.5) - y0 + 1), on_line=bool(row[C_ON_LINE]),
            confidence=row[C_CONF], centre_px=(cu, cv), along_px=float(bh * f),
            across_px=float(bw * f), offset_px=float((cx - g.c0) * f),
            occlusion=row[C_OCCL], contrast=row[C_CONTRAST], area_px=int(area * f * f),
            clipped=bool(clipped)))
    return out, (region if has_region else None), dist


@dataclass(frozen=True)
class _Hidden:
    """Per band row, is the conductor hidden: computed by the first scan that needs it
    (``rows``, valid once ``done[0]``), from ``args`` (object_kernels.conductor_hidden's)."""

    args: tuple
    rows: np.ndarray
    done: np.ndarray


_Q, _Q_SIGMA = 0.2, 0.253  # quantile of |x| and its value for a unit normal
_SATURATION_GAIN = 1.5
# Each channel's difference from the pixel's mean brightness times the gain: B' = L +
# g (B - L) with L = (B + G + R) / 3, so the sum of the channels is kept.
_SATURATE = (_SATURATION_GAIN * np.eye(3) + (1.0 - _SATURATION_GAIN) / 3.0).astype(np.float32)


def saturated_band(band_bgr: np.ndarray) -> np.ndarray:
    """The band with its colour saturation raised (uint8, saturating).

    Ground texture and shading vary mostly in brightness, while a brown nest or debris
    on grass differs mostly in hue: in a sum of BGR differences that hue drowns in the
    grass's texture. Raising the saturation by _SATURATION_GAIN multiplies every hue
    difference by it and leaves brightness differences (and the brightness the Weber
    floor refers to) as they were.
    """
    return round_to_uint8(cv2.transform(band_bgr.astype(np.float32), _SATURATE))
_STAT_ROWS = 24  # rows sampled for the per-column statistics
# A column needs this many rows (and this fraction of the band's) of a region to model
# the region on its own: objects must be a minority of them.
_MIN_REGION_ROWS, _MIN_REGION_FRAC = 12, 1.0 / 3.0
_NOTHING_EXPLAINED = np.zeros((0, 0), np.uint8)
_OPEN_SE = np.ones((1, 3), np.uint8)
_CLOSE_SE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


@functools.cache
def _opaque(height: int, width: int) -> np.ndarray:
    """An all-255 image (read-only): warped with the band, its zeros are outside."""
    img = np.full((height, width), 255, np.uint8)
    img.setflags(write=False)
    return img


@functools.cache
def _ellipse(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
