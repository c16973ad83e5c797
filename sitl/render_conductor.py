"""Conductors drawn as lit cylinders: the cross profile, its footprint in pixels, the blend.

A conductor is a stranded aluminium cylinder of diameter ``Conductor.diameter_m``. Seen
at depth z it is ``w = f·diameter/z`` px wide (``width_px``); 1/z is affine along a
projected segment, so the width is affine in the segment's image parameter and exact at
every pixel. Across it, the normalised coordinate xi in [-1, 1] (edge to edge, toward
the image normal of the segment) meets the surface normal
``n(xi) = xi·e1 + sqrt(1 - xi²)·e2``, e2 the normal facing the camera and e1 the one
across the line in the image. Its radiance (scene units, before the tone curve):

    colour·E(n) + 255·SPECULAR_REFLECTANCE·E_sun·max(0, n·h)^SPECULAR_EXPONENT

with E(n) the irradiance relative to a horizontal surface's (which is what the world's
colours describe: the ground's and the conductor's ``colour_rgb`` are as lit):
    sun  ``s·max(0, n·sun)/sun_z``, s = the lighting's ``conductor_shadow_darkness``
         (a shadow removes the sun's share of the light, so the same number is the sun's
         share of a horizontal surface's), E_sun = s/sun_z the sun's irradiance across
         its beam;
    sky  ``(1 - s)·(1 + n_z)/2`` (an isotropic sky seen by a tilted surface);
    ground bounce ``GROUND_BOUNCE·(1 - n_z)/2``.
So the top of the conductor has the world's colour, the sun-facing flank is a little
brighter, the limbs are darker (the far one most) and a narrow streak shines where n
bisects the sun and the camera in the cross section (h: the half vector projected on the
cross-section plane; helical strands spread the reflection along the conductor, so the
streak runs all along it rather than being one glint).

Pixels: each pixel's value is the profile integrated over the pixel's square (its
projection on the line's normal is a trapezoid, the convolution of two boxes of widths
|n_u| and |n_v|), so the coverage is exact area coverage and a conductor thinner than
a pixel lowers the contrast instead of widening: the pixel is
``(1 - c)·background + c·tone(mean radiance over the covered part)``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Specular reflectance of weathered stranded aluminium (dimensionless, 0..1): the
#: fraction of the sun's light the streak returns at its peak. New conductors are
#: shinier (~0.8), old ones dull (~0.2).
SPECULAR_REFLECTANCE = 0.45
#: Phong exponent of the streak across the conductor (dimensionless, >= 1): 40 makes it
#: about a fifth of the diameter wide, about a pixel at the inspection height.
SPECULAR_EXPONENT = 40.0
#: Light reflected up by the ground onto the conductor's underside, relative to a
#: horizontal surface's irradiance (0..1: the ground's reflectance, ~0.2 for asphalt or
#: grass).
GROUND_BOUNCE = 0.2
#: Samples of the cross profile (edge to edge), per segment.
PROFILE_SAMPLES = 64


def sun_vector(direction_rad: float, elevation_rad: float) -> np.ndarray:
    """Unit vector toward the sun, ENU, from the lighting's azimuth and elevation."""
    ce = math.cos(elevation_rad)
    return np.array([ce * math.cos(direction_rad), ce * math.sin(direction_rad),
                     math.sin(elevation_rad)])


def width_px(diameter_m: float, focal_px: float, depth_m: float) -> float:
    """Image width of a cylinder of ``diameter_m`` at ``depth_m`` along the optical axis."""
    return focal_px * diameter_m / depth_m


@numba.njit(cache=True, fastmath=True)
def _unit(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-300:
        return 0.0, 0.0, 0.0
    return x / n, y / n, z / n


@numba.njit(cache=True, fastmath=True)
def _profile_tables(axis: np.ndarray, view: np.ndarray, mid: np.ndarray, nu: float,
                    nv: float, sun_c: np.ndarray, up_c: np.ndarray, sun_share: float,
                    specular: float, exponent: float, bounce: float, diffuse: np.ndarray,
                    spec: np.ndarray) -> None:
    """The cross profile of one segment, sampled at xi = -1 + 2(k + 0.5)/N into
    ``diffuse`` (E(n), multiplies the colour) and ``spec`` (grey levels added).

    ``axis``: the conductor's direction, ``view``: toward the camera, ``mid``: the
    segment's midpoint, all in the camera frame like ``sun_c`` and ``up_c``; (nu, nv):
    the segment's image normal, toward which xi grows.
    """
    ax, ay, az = axis[0], axis[1], axis[2]
    vd = view[0] * ax + view[1] * ay + view[2] * az
    e2x, e2y, e2z = _unit(view[0] - vd * ax, view[1] - vd * ay, view[2] - vd * az)
    if e2x == 0.0 and e2y == 0.0 and e2z == 0.0:  # looking along it: any perpendicular
        e2x, e2y, e2z = _unit(-ay, ax, 0.0) if abs(az) < 0.9 else _unit(0.0, -az, ay)
    # e1 = axis x e2, turned so that its image displacement at the midpoint (the
    # projection's derivative, up to the positive f/z^2) points along the image normal.
    e1x, e1y, e1z = ay * e2z - az * e2y, az * e2x - ax * e2z, ax * e2y - ay * e2x
    xm, ym, zm = mid[0], mid[1], mid[2]
    if (e1x * zm - xm * e1z) * nu + (e1y * zm - ym * e1z) * nv < 0.0:
        e1x, e1y, e1z = -e1x, -e1y, -e1z
    sx, sy, sz = sun_c[0], sun_c[1], sun_c[2]
    sun_z = sx * up_c[0] + sy * up_c[1] + sz * up_c[2]
    # The sun's irradiance across its beam, relative to a horizontal surface's total.
    e_sun = sun_share / sun_z if sun_z > 1e-3 else 0.0
    # Half vector projected on the cross-section plane (strands spread it along the axis).
    hx, hy, hz = _unit(sx + view[0], sy + view[1], sz + view[2])
    hd = hx * ax + hy * ay + hz * az
    hx, hy, hz = _unit(hx - hd * ax, hy - hd * ay, hz - hd * az)
    n_s = diffuse.shape[0]
    for k in range(n_s):
        xi = -1.0 + 2.0 * (k + 0.5) / n_s
        c = math.sqrt(max(0.0, 1.0 - xi * xi))
        nx, ny, nz = xi * e1x + c * e2x, xi * e1y + c * e2y, xi * e1z + c * e2z
        ns = nx * sx + ny * sy + nz * sz
        nu = nx * up_c[0] + ny * up_c[1] + nz * up_c[2]
        lit = e_sun * ns if ns > 0.0 else 0.0
        diffuse[k] = lit + (1.0 - sun_share) * 0.5 * (1.0 + nu) + bounce * 0.5 * (1.0 - nu)
        nh = nx * hx + ny * hy + nz * hz
        spec[k] = (255.0 * specular * e_sun * nh ** exponent) if (ns > 0.0 and nh > 0.0) \
            else 0.0


@numba.njit(cache=True, fastmath=True)
def _cumulate(table: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> None:
    """First and second integrals (in xi, from -1) of a piecewise-constant profile, at the
    N + 1 sample edges: p1[k] = ∫ table, p2[k] = ∫∫ table (trapezoid rule on p1, which is
    exact for piecewise-linear p1)."""
    n_s = table.shape[0]
    h = 2.0 / n_s
    p1[0] = 0.0
    p2[0] = 0.0
    for k in range(n_s):
        p1[k + 1] = p1[k] + h * table[k]
        p2[k + 1] = p2[k] + h * p1[k] + 0.5 * h * h * table[k]


@numba.njit(cache=True, fastmath=True)
def _prim2(x: float, r: float, p1: np.ndarray, p2: np.ndarray) -> float:
    """∫∫ of the profile (in px, from the left edge -r) at x px from the axis: the
    second primitive of L(x/r) on [-r, r], zero to the left, linear to the right."""
    if x <= -r:
        return 0.0
    n_s = p1.shape[0] - 1
    if x >= r:
        return r * r * p2[n_s] + r * p1[n_s] * (x - r)
    xi = x / r + 1.0  # 0..2
    h = 2.0 / n_s
    k = min(int(xi / h), n_s - 1)
    t = xi - k * h
    slope = (p1[k + 1] - p1[k]) / h  # the profile's value on the sample
    return r * r * (p2[k] + p1[k] * t + 0.5 * slope * t * t)


@numba.njit(cache=True, fastmath=True)
def _cover2(x: float, r: float) -> float:
    """∫∫ of the indicator of [-r, r] (the coverage's second primitive), in px."""
    if x <= -r:
        return 0.0
    if x >= r:
        return 2.0 * r * r + 2.0 * r * (x - r)
    return 0.5 * (x + r) * (x + r)


@numba.njit(cache=True, fastmath=True)
def _footprint(d: float, b1: float, b2: float, a: float, bb: float, r: float,
               p1: np.ndarray, p2: np.ndarray, cover: bool) -> float:
    """A profile (or the coverage) averaged over a pixel's footprint across the line: two
    boxes of widths b1 >= b2 (a single box when b2 is negligible)."""
    if b2 < 1e-3:
        hb = 0.5 * b1
        if cover:
            lo, hi = max(d - hb, -r), min(d + hb, r)
            return max(0.0, hi - lo) / b1
        # First primitive from the second by differencing would lose precision; the box
        # average is (P1(d+hb) - P1(d-hb))/b1 with P1 read from the tables.
        return (_prim1(d + hb, r, p1) - _prim1(d - hb, r, p1)) / b1
    if cover:
        return (_cover2(d + a, r) - _cover2(d + bb, r) - _cover2(d - bb, r)
                + _cover2(d - a, r)) / (b1 * b2)
    return (_prim2(d + a, r, p1, p2) - _prim2(d + bb, r, p1, p2) - _prim2(d - bb, r, p1, p2)
            + _prim2(d - a, r, p1, p2)) / (b1 * b2)


@numba.njit(cache=True, fastmath=True)
def _prim1(x: float, r: float, p1: np.ndarray) -> float:
    """∫ of the profile (in px, from the left edge) at x px from the axis."""
    if x <= -r:
        return 0.0
    n_s = p1.shape[0] - 1
    if x >= r:
        return r * p1[n_s]
    xi = x / r + 1.0
    h = 2.0 / n_s
    k = min(int(xi / h), n_s - 1)
    t = xi - k * h
    return r * (p1[k] + (p1[k + 1] - p1[k]) * t / h)


@numba.njit(cache=True, fastmath=True)
def _pixel_table(r: float, b1: float, b2: float, colour_bgr: np.ndarray, lut: np.ndarray,
                 d1: np.ndarray, d2: np.ndarray, s1: np.ndarray, s2: np.ndarray,
                 per_px: float, out: np.ndarray) -> None:
    """What a pixel gets at distance d = -reach + j/per_px px from the axis, for
    j = 0..len(out)-1: out[j] = (coverage, toned B, G, R of the covered part)."""
    fa, fb = 0.5 * (b1 + b2), 0.5 * (b1 - b2)
    reach = r + fa
    for j in range(out.shape[0]):
        d = -reach + j / per_px
        c = _footprint(d, b1, b2, fa, fb, r, d1, d2, True)
        out[j, 0] = min(c, 1.0)
        if c <= 1e-6:
            out[j, 1] = out[j, 2] = out[j, 3] = 0.0
            continue
        e = _footprint(d, b1, b2, fa, fb, r, d1, d2, False) / c
        g = _footprint(d, b1, b2, fa, fb, r, s1, s2, False) / c
        for ch in range(3):
            val = colour_bgr[ch] * e + g
            # The tone curve between integer levels, linearly (the LUT is the curve's
            # rounding; a conductor's levels are the ground's own).
            val = min(255.0, max(0.0, val))
            k = min(254, int(val))
            out[j, 1 + ch] = lut[k] + (val - k) * (float(lut[k + 1]) - float(lut[k]))


#: Table entries per pixel of distance from the axis (linear interpolation between them:
#: coverage and shade are smooth at this scale), or per 1/TABLE_ACROSS of the radius if
#: that is coarser (a conductor tens of pixels wide: its shading is smooth on that scale).
TABLE_STEPS = 8
TABLE_ACROSS = 32
#: A segment whose width changes by less than this fraction is drawn from one table, at
#: its middle's width.
WIDTH_TOLERANCE = 0.02
#: A segment that recedes gets tables at widths evenly spaced in
#: phi = ln(radius_px + WIDTH_SOFT_PX), PHI_STEP apart (at most _MAX_NODES of them), and
#: each pixel the blend of the two around its own width (so the width follows 1/z
#: continuously; the blend's error is second order in the step: ~0.1 % of the width).
PHI_STEP = 0.1
WIDTH_SOFT_PX = 0.5
_MAX_NODES = 33
#: Image normals closer than this (|du| + |dv|, ~1 deg) share a table.
_SAME_DIRECTION = 0.02


@numba.njit(cache=True, fastmath=True)
def draw_cylinder(img: np.ndarray, segs: np.ndarray, focal_px: float, cx_px: float,
                  cy_px: float, diameter_m: float, colour_bgr: np.ndarray, lut: np.ndarray,
                  sun_c: np.ndarray, up_c: np.ndarray, sun_share: float, specular: float,
                  exponent: float, bounce: float) -> None:
    """Blend a conductor into ``img`` (H, W, 3 uint8, in place).

    ``segs`` (K, 6): its visible image segments (u0, v0, u1, v1, 1/z0, 1/z1), as
    ``Scene.wire_views`` gives them; ``colour_bgr`` its colour (scene units, before the
    tone curve ``lut``); ``sun_c`` / ``up_c`` the unit vectors toward the sun and up in
    the camera frame; the rest as the module's constants. Each pixel belongs to the
    segment it projects inside (0 <= t < 1), so joined segments do not draw twice.

    Per segment the profile is tabulated against the distance from the axis (one table,
    or tables at widths along a receding segment, PHI_STEP apart), so a pixel costs a
    lookup or two: the exact footprint integrals run on the tables' entries only.
    """
    h_img, w_img = img.shape[0], img.shape[1]
    n_s = PROFILE_SAMPLES
    diffuse = np.empty(n_s)
    spec = np.empty(n_s)
    d1, d2 = np.empty(n_s + 1), np.empty(n_s + 1)
    s1, s2 = np.empty(n_s + 1), np.empty(n_s + 1)
    axis = np.empty(3)
    view = np.empty(3)
    mid = np.empty(3)
    # The last segment's table, kept for the next if it is alike (a sagging conductor's
    # pieces): (radius, normal u, normal v) it was made for.
    table = np.empty((0, 4))
    starts = np.zeros(2, np.int64)
    reaches = np.zeros(1)
    per_px = np.zeros(1)
    last = (-1.0, 0.0, 0.0)
    for i in range(segs.shape[0]):
        u0, v0, u1, v1, iz0, iz1 = (segs[i, 0], segs[i, 1], segs[i, 2], segs[i, 3],
                                    segs[i, 4], segs[i, 5])
        du, dv = u1 - u0, v1 - v0
        len2 = du * du + dv * dv
        if len2 < 1e-12 or iz0 <= 0.0 or iz1 <= 0.0:
            continue
        seg_len = math.sqrt(len2)
        nu, nv = -dv / seg_len, du / seg_len  # the image normal: +d across the line
        # The segment's ends in the camera frame, back from pixels and depth.
        z0, z1 = 1.0 / iz0, 1.0 / iz1
        x0, y0 = (u0 - cx_px) * z0 / focal_px, (v0 - cy_px) * z0 / focal_px
        x1, y1 = (u1 - cx_px) * z1 / focal_px, (v1 - cy_px) * z1 / focal_px
        axis[0], axis[1], axis[2] = _unit(x1 - x0, y1 - y0, z1 - z0)
        mid[0], mid[1], mid[2] = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)
        view[0], view[1], view[2] = _unit(-mid[0], -mid[1], -mid[2])
        r0 = 0.5 * focal_px * diameter_m * iz0
        r1 = 0.5 * focal_px * diameter_m * iz1
        b1, b2 = max(abs(nu), abs(nv)), min(abs(nu), abs(nv))
        fa = 0.5 * (b1 + b2)
        # One table at the middle's width, or nodes evenly spaced in phi = ln(r + soft).
        r_mid = 0.5 * (r0 + r1)
        phi0 = math.log(r0 + WIDTH_SOFT_PX)
        span = math.log(r1 + WIDTH_SOFT_PX) - phi0
        n_ch = 1
        if abs(r1 - r0) > WIDTH_TOLERANCE * r_mid:
            n_ch = max(2, min(_MAX_NODES, math.ceil(abs(span) / PHI_STEP) + 1))
        dphi = span / (n_ch - 1) if n_ch > 1 else 1.0
        if not (n_ch == 1 and abs(r_mid - last[0]) <= WIDTH_TOLERANCE * r_mid
                and abs(nu - last[1]) + abs(nv - last[2]) < _SAME_DIRECTION):
            _profile_tables(axis, view, mid, nu, nv, sun_c, up_c, sun_share, specular,
                            exponent, bounce, diffuse, spec)
            _cumulate(diffuse, d1, d2)
            _cumulate(spec, s1, s2)
            starts = np.empty(n_ch + 1, np.int64)
            reaches = np.empty(n_ch)
            per_px = np.empty(n_ch)
            starts[0] = 0
            for k in range(n_ch):
                r_k = r_mid if n_ch == 1 else math.exp(phi0 + k * dphi) - WIDTH_SOFT_PX
                reaches[k] = r_k + fa
                per_px[k] = min(float(TABLE_STEPS), TABLE_ACROSS / r_k)
                starts[k + 1] = starts[k] + math.ceil(2.0 * reaches[k] * per_px[k]) + 2
            table = np.empty((starts[n_ch], 4))
            for k in range(n_ch):
                _pixel_table(reaches[k] - fa, b1, b2, colour_bgr, lut, d1, d2, s1, s2,
                             per_px[k], table[starts[k]:starts[k + 1]])
            last = (r_mid if n_ch == 1 else -1.0, nu, nv)
        reach = max(r0, r1) + fa + 1e-9  # farther than this from the axis: no coverage
        x_major = abs(du) >= abs(dv)
        if x_major:  # walk the columns, each through the band's rows
            lo_i, hi_i = max(0, math.ceil(min(u0, u1) - reach)), min(
                w_img - 1, math.floor(max(u0, u1) + reach))
            slope = dv / du
            half = reach * seg_len / abs(du)  # the band's extent along v at one u
        else:
            lo_i, hi_i = max(0, math.ceil(min(v0, v1) - reach)), min(
                h_img - 1, math.floor(max(v0, v1) + reach))
            slope = du / dv
            half = reach * seg_len / abs(dv)
        for a in range(lo_i, hi_i + 1):
            if x_major:
                centre = v0 + (a - u0) * slope
                n_lo = max(0, math.ceil(centre - half))
                n_hi = min(h_img - 1, math.floor(centre + half))
            else:
                centre = u0 + (a - v0) * slope
                n_lo = max(0, math.ceil(centre - half))
                n_hi = min(w_img - 1, math.floor(centre + half))
            for b in range(n_lo, n_hi + 1):
                pu, pv = (a, b) if x_major else (b, a)
                ru, rv = pu - u0, pv - v0
                t = (ru * du + rv * dv) / len2
                if t < 0.0 or t >= 1.0:
                    continue
                d = ru * nu + rv * nv
                k, lam = 0, 0.0
                if n_ch > 1:
                    pos = (math.log(r0 + t * (r1 - r0) + WIDTH_SOFT_PX) - phi0) / dphi
                    k = min(n_ch - 2, max(0, int(pos)))
                    lam = min(1.0, max(0.0, pos - k))
                # Table k at d (and k + 1, blended by lam), linearly between entries.
                c = q0 = q1 = q2 = 0.0
                for kk in range(k, k + 1 + (n_ch > 1)):
                    wk = (1.0 - lam) if kk == k else lam
                    x = (d + reaches[kk]) * per_px[kk]
                    j0 = starts[kk] + int(x)
                    if x <= 0.0 or j0 + 1 >= starts[kk + 1]:
                        continue
                    f = x - int(x)
                    c += wk * (table[j0, 0] + f * (table[j0 + 1, 0] - table[j0, 0]))
                    q0 += wk * (table[j0, 1] + f * (table[j0 + 1, 1] - table[j0, 1]))
                    q1 += wk * (table[j0, 2] + f * (table[j0 + 1, 2] - table[j0, 2]))
                    q2 += wk * (table[j0, 3] + f * (table[j0 + 1, 3] - table[j0, 3]))
                if c <= 1e-4:
                    continue
                keep = 1.0 - c
                img[pv, pu, 0] = np.uint8(int(c * q0 + keep * img[pv, pu, 0] + 0.5))
                img[pv, pu, 1] = np.uint8(int(c * q1 + keep * img[pv, pu, 1] + 0.5))
                img[pv, pu, 2] = np.uint8(int(c * q2 + keep * img[pv, pu, 2] + 0.5))
