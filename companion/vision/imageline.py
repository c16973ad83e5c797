"""Straight lines in an image: normal form, clipping to the image, wrap-aware comparison.

Pixel coordinates (u, v) = (column, row) with the centre of the top-left pixel at
(0, 0), as in ``missions.camera``. A line is ``u cos(theta) + v sin(theta) = rho`` with
``theta`` in [0, pi) (the direction of the line's normal, 0 along +u, pi/2 along +v)
and ``rho`` signed, in pixels: OpenCV's ``HoughLines`` form. The line's direction
``angle_rad`` = theta + pi/2 folded into [0, pi) (0 along +u, pi/2 along +v), the same
convention as the renderer's ``ConductorTruth.angle_rad``.

Vertical lines sit at the wrap (theta near 0 or near pi with rho of the other sign), so
comparisons go through ``centred_form`` and ``line_difference``, which measure rho from
the image centre and align the two lines' normals first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def normal_form(rho_px: float, theta_rad: float) -> tuple[float, float]:
    """The same line with theta folded into [0, pi) (rho changes sign when theta does)."""
    k = math.floor(theta_rad / math.pi)
    theta = theta_rad - k * math.pi
    rho = rho_px if k % 2 == 0 else -rho_px
    if theta >= math.pi:  # rounding at the upper end
        theta, rho = theta - math.pi, -rho
    return rho, theta


def _clip(rho: float, theta: float, width: int,
          height: int) -> tuple[float, float, float, float] | None:
    """Ends of the line inside [-0.5, W - 0.5] x [-0.5, H - 0.5] (pixel edges)."""
    c, s = math.cos(theta), math.sin(theta)
    lo_u, hi_u, lo_v, hi_v = -0.5, width - 0.5, -0.5, height - 0.5
    # Parametrise by the point nearest the origin plus t along the direction (-s, c);
    # each axis bounds t to an interval (written out: this runs a few times per frame).
    u0, v0 = rho * c, rho * s
    t_lo, t_hi = -math.inf, math.inf
    d = -s
    if abs(d) < 1e-12:
        if not lo_u <= u0 <= hi_u:
            return None
    else:
        a, b = (lo_u - u0) / d, (hi_u - u0) / d
        t_lo, t_hi = (b if b < a else a), (b if b > a else a)
    if abs(c) < 1e-12:
        if not lo_v <= v0 <= hi_v:
            return None
    else:
        a, b = (lo_v - v0) / c, (hi_v - v0) / c
        t_lo = max(t_lo, b if b < a else a)
        t_hi = min(t_hi, b if b > a else a)
    if t_hi - t_lo <= 1e-9:
        return None
    return (u0 - s * t_lo, v0 + c * t_lo, u0 - s * t_hi, v0 + c * t_hi)


@dataclass(frozen=True)
class ImageLine:
    """An infinite image line and its visible part (ends clipped to the image).

    The ends are ordered so that (x1, y1) is the upper one (smaller v; for a horizontal
    line the left one).
    """

    rho_px: float
    theta_rad: float
    x1: float
    y1: float
    x2: float
    y2: float

    @staticmethod
    def from_normal(rho_px: float, theta_rad: float, width: int,
                    height: int) -> ImageLine | None:
        """The line in normal form, or None if it misses the image."""
        if not (math.isfinite(rho_px) and math.isfinite(theta_rad)):
            return None
        rho, theta = normal_form(rho_px, theta_rad)
        ends = _clip(rho, theta, width, height)
        if ends is None:
            return None
        a_u, a_v, b_u, b_v = ends
        # Upper end first; for a horizontal line (equal v up to rounding) the left one.
        if b_v < a_v - 1e-6 or (abs(b_v - a_v) <= 1e-6 and b_u < a_u):
            a_u, a_v, b_u, b_v = b_u, b_v, a_u, a_v
        return ImageLine(rho, theta, a_u, a_v, b_u, b_v)

    @staticmethod
    def from_points(p: tuple[float, float], q: tuple[float, float], width: int,
                    height: int) -> ImageLine | None:
        """The line through two distinct points, clipped to the image."""
        du, dv = q[0] - p[0], q[1] - p[1]
        n = math.hypot(du, dv)
        if not n > 1e-9:
            return None
        theta = math.atan2(du, -dv)  # normal (dv, -du)/n rotated into (cos, sin)
        rho = p[0] * math.cos(theta) + p[1] * math.sin(theta)
        return ImageLine.from_normal(rho, theta, width, height)

    @property
    def angle_rad(self) -> float:
        """Direction of the line in [0, pi): 0 along +u (right), pi/2 along +v (down)."""
        a = self.theta_rad + 0.5 * math.pi
        return a - math.pi if a >= math.pi else a

    @property
    def length_px(self) -> float:
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)

    @property
    def normal(self) -> tuple[float, float]:
        return math.cos(self.theta_rad), math.sin(self.theta_rad)

    def signed_distance_px(self, u: float, v: float) -> float:
        """Distance of a point from the line, positive on the side the normal points to."""
        c, s = self.normal
        return u * c + v * s - self.rho_px

    def distances_px(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of points (N, 2)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        c, s = self.normal
        return p[:, 0] * c + p[:, 1] * s - self.rho_px

    def to_dict(self) -> dict:
        return {"x1": self.x1, "y1": self.y1, "x2": self.x2, "y2": self.y2,
                "rho_px": self.rho_px, "theta_deg": math.degrees(self.theta_rad)}


def centred_form(rho_px: float, theta_rad: float, width: int,
                 height: int) -> tuple[float, float]:
    """(rho measured from the image centre ((W-1)/2, (H-1)/2), theta)."""
    cx, cy = 0.5 * (width - 1), 0.5 * (height - 1)
    return rho_px - (cx * math.cos(theta_rad) + cy * math.sin(theta_rad)), theta_rad


def from_centred(rho_c_px: float, theta_rad: float, width: int,
                 height: int) -> tuple[float, float]:
    """Inverse of ``centred_form``."""
    cx, cy = 0.5 * (width - 1), 0.5 * (height - 1)
    return rho_c_px + cx * math.cos(theta_rad) + cy * math.sin(theta_rad), theta_rad


def line_difference(a: tuple[float, float], b: tuple[float, float], width: int,
                    height: int) -> tuple[float, float]:
    """(angle difference in (-pi/2, pi/2], centred rho difference in px) of b from a.

    ``a`` and ``b`` are (rho, theta) in the image's normal form; b's normal is flipped
    onto a's side first, so that two near-vertical lines on either side of the wrap
    compare as close.
    """
    ra, ta = centred_form(a[0], a[1], width, height)
    rb, tb = centred_form(b[0], b[1], width, height)
    d = tb - ta
    if d > 0.5 * math.pi:
        d, rb = d - math.pi, -rb
    elif d <= -0.5 * math.pi:
        d, rb = d + math.pi, -rb
    return d, rb - ra


def aligned_centred(ref: tuple[float, float], other: tuple[float, float], width: int,
                    height: int) -> tuple[float, float]:
    """``other`` in centred form (rho_c, theta) with theta within pi/2 of ref's theta
    (theta may leave [0, pi) by up to pi/2), so that the two can be averaged."""
    d, drho = line_difference(ref, other, width, height)
    rr, tr = centred_form(ref[0], ref[1], width, height)
    return rr + drho, tr + d


def angle_difference_rad(a_rad: float, b_rad: float) -> float:
    """Difference b - a of two undirected line angles, folded into (-pi/2, pi/2]."""
    d = math.fmod(b_rad - a_rad, math.pi)
    if d > 0.5 * math.pi:
        d -= math.pi
    elif d <= -0.5 * math.pi:
        d += math.pi
    return d
