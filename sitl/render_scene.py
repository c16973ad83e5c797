"""The 3D scene above the ground: pads, pylons, conductors, foreign objects.

All world points of the scene are stacked into one array when a renderer is built, so
a frame transforms them into the camera with a single matrix product; each primitive
then draws from its slice. Painter's order: boxes (pads, pylons) far to near, objects
lying off the line, conductors, objects on the line (they straddle the conductor).

Ground truth per frame: each conductor's visible image segment and each object's
pixel box. An object's 3D extent is the axis-aligned cube of side ``size_m`` around
its centre; its drawn silhouette is a flat shape of diameter ``size_m`` in the
horizontal plane through the centre, so the box is a slightly conservative bound.
Occlusion between objects is not modelled in the visibility flags.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import cv2
import numba
import numpy as np

from missions.camera import CameraModel
from missions.world import ForeignObject, World, conductor_points_enu
from sitl import render_conductor
from sitl.render_effects import tone_bgr

NEAR_M = 0.01  # near clipping distance along the optical axis
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_SCALE = float(1 << _SHIFT)
_MAX_THICKNESS_PX = 1000


@dataclass(frozen=True)
class ConductorTruth:
    """Where a conductor is in the image.

    ``p0_px``/``p1_px`` are the ends of its visible part (inside the image), in the order
    start -> end of the conductor; ``angle_rad`` is the direction p0 -> p1 folded into
    [0, pi) (0 along +u to the right, pi/2 along +v downward); ``polyline_px`` is the
    visible part as a polyline (a curve for sagging conductors).
    """

    index: int
    visible: bool
    p0_px: tuple[float, float] | None = None
    p1_px: tuple[float, float] | None = None
    angle_rad: float | None = None
    width_px: float | None = None
    polyline_px: tuple[tuple[float, float], ...] = ()

    def to_dict(self) -> dict:
        return {"index": self.index, "visible": self.visible, "p0_px": self.p0_px,
                "p1_px": self.p1_px, "angle_deg": None if self.angle_rad is None
                else math.degrees(self.angle_rad), "width_px": self.width_px,
                "polyline_px": [list(p) for p in self.polyline_px]}


@dataclass(frozen=True)
class ObjectTruth:
    """Where a foreign object is.

    ``bbox_px`` (u_min, v_min, u_max, v_max) is the projection of the object's 3D extent
    (a cube of side size_m), ``silhouette_bbox_px`` the tight box of what is drawn (use it
    to score detectors); both clipped to the image. ``fully_in_image`` refers to bbox_px.
    """

    index: int
    kind: str
    on_line: bool
    visible: bool
    bbox_px: tuple[float, float, float, float] | None = None
    centre_px: tuple[float, float] | None = None
    fully_in_image: bool = False
    distance_m: float | None = None
    silhouette_bbox_px: tuple[float, float, float, float] | None = None

    def to_dict(self) -> dict:
        return {"index": self.index, "kind": self.kind, "on_line": self.on_line,
                "visible": self.visible, "bbox_px": self.bbox_px, "centre_px": self.centre_px,
                "fully_in_image": self.fully_in_image, "distance_m": self.distance_m,
                "silhouette_bbox_px": self.silhouette_bbox_px}


class Projection(NamedTuple):
    """The scene's points in one frame: camera frame, pixels, cv2 fixed-point pixels, per
    box / object group (z_min_m, u_min, u_max, v_min, v_max) in fixed point, and the
    rotation camera -> world (R_world_cam) they were taken with."""

    pc: np.ndarray
    uv: np.ndarray
    fixed: np.ndarray
    bounds: list[list[float]]
    r_wc: np.ndarray


@dataclass
class _Box:
    start: int  # 8 corners: index = ix + 2*iy + 4*iz
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    top_bgr: tuple[int, ...]
    side_x_bgr: tuple[int, ...]
    side_y_bgr: tuple[int, ...]


@dataclass
class _Part:
    sl: slice
    bgr: tuple[int, ...]
    line_m: float = 0.0  # > 0: an open polyline of this width instead of a filled polygon


@dataclass
class _Object:
    index: int
    obj: ForeignObject
    extent: slice
    centre: int
    parts: list[_Part] = field(default_factory=list)
    silhouette: slice = field(default_factory=lambda: slice(0, 0))  # points of all parts
    max_line_m: float = 0.0


@dataclass
class _Wire:
    index: int
    sl: slice
    diameter_m: float
    colour_bgr: np.ndarray  # its colour_rgb as BGR floats, before the tone curve


_BOX_FACES = {name: np.array(idx, np.intp) for name, idx in (
    ("top", (4, 5, 7, 6)), ("-x", (0, 2, 6, 4)), ("+x", (1, 3, 7, 5)), ("-y", (0, 1, 5, 4)),
    ("+y", (2, 3, 7, 6)))}


def _box_corners(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    return np.array([[(lo, hi)[i & 1][0], (lo, hi)[(i >> 1) & 1][1], (lo, hi)[(i >> 2) & 1][2]]
                     for i in range(8)])


def _blob(rng: np.random.Generator, n: int, r_min: float, r_max: float) -> np.ndarray:
    """Irregular closed outline (n, 2) with radii in [r_min, r_max] (units of size)."""
    ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    r = rng.uniform(r_min, r_max, n)
    r = 0.5 * r + 0.25 * (np.roll(r, 1) + np.roll(r, -1))  # smoother outline
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


def _object_shapes(obj: ForeignObject,
                   rng: np.random.Generator) -> list[tuple[np.ndarray, float, float]]:
    """Flat parts of an object's silhouette: (outline (n, 2) in units of size_m, shading
    gain, line width in units of size_m or 0 for a filled polygon). All within radius 0.5."""
    k = obj.kind
    if k == "vegetation":
        parts = [(_blob(rng, 18, 0.34, 0.5), 1.0, 0.0)]
        for gain in (0.75, 1.25, 0.85):
            centre = rng.uniform(-0.2, 0.2, 2)
            parts.append((centre + _blob(rng, 9, 0.08, 0.16), gain, 0.0))
        return parts
    if k == "debris":
        return [(_blob(rng, 8, 0.3, 0.5), 1.0, 0.0), (_blob(rng, 6, 0.12, 0.25), 0.7, 0.0)]
    if k == "plastic_bag":
        fold = np.array([[-0.3, -0.05], [0.0, 0.05], [0.28, -0.02]])
        return [(_blob(rng, 14, 0.4, 0.5), 1.0, 0.0), (fold, 0.82, 0.03)]
    if k == "kite":
        diamond = np.array([[0.0, 0.5], [0.3, 0.12], [0.0, -0.3], [-0.3, 0.12]])
        sticks_a = np.array([[0.0, 0.5], [0.0, -0.3]])
        sticks_b = np.array([[-0.3, 0.12], [0.3, 0.12]])
        tail = np.array([[0.0, -0.3], [0.08, -0.36], [0.0, -0.42], [0.08, -0.48]])
        return [(diamond, 1.0, 0.0), (sticks_a, 0.45, 0.02), (sticks_b, 0.45, 0.02),
                (tail, 0.8, 0.015)]
    # bird_nest: a disc of twigs with a dark cup
    parts = [(_blob(rng, 16, 0.44, 0.5), 1.0, 0.0), (_blob(rng, 12, 0.22, 0.28), 0.55, 0.0)]
    for _ in range(4):
        a = rng.uniform(0.0, math.pi)
        d = np.array([math.cos(a), math.sin(a)])
        parts.append((np.stack([-0.42 * d, 0.42 * d]), 1.3, 0.02))
    return parts


class Scene:
    """Static scene geometry of a world, drawn and measured per frame."""

    def __init__(self, world: World, camera: CameraModel, lut: np.ndarray, seed: int,
                 *, conductor_points: int = 17) -> None:
        self.camera = camera
        self.width, self.height = camera.width_px, camera.height_px
        self.f = camera.focal_px
        self.cx, self.cy = camera.principal_point_px
        chunks: list[np.ndarray] = []
        n = 0

        def add(pts: np.ndarray) -> slice:
            nonlocal n
            chunks.append(np.asarray(pts, dtype=float).reshape(-1, 3))
            sl = slice(n, n + len(chunks[-1]))
            n += len(chunks[-1])
            return sl

        self.boxes: list[_Box] = []
        for pad in world.pads:
            (cx, cy), (sx, sy) = pad.centre_xy_m, pad.size_xy_m
            lo, hi = (cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, pad.height_m)
            self._add_box(add, lo, hi, pad.colour_rgb, lut)
        for pylon in world.pylons:
            (px, py), w = pylon.position_xy_m, 0.5 * pylon.width_m
            self._add_box(add, (px - w, py - w, 0.0), (px + w, py + w, pylon.height_m),
                          pylon.colour_rgb, lut)
        # A straight conductor projects to a straight line: its two ends suffice.
        self.wires = [
            _Wire(i, add(conductor_points_enu(c, 2 if c.sag_m == 0.0 else conductor_points)),
                  c.diameter_m, np.array(c.colour_rgb[::-1], dtype=float))
            for i, c in enumerate(world.conductors)]
        self.lut = np.ascontiguousarray(lut, dtype=np.uint8)
        li = world.lighting
        self.sun_w = render_conductor.sun_vector(li.sun_direction_rad, li.sun_elevation_rad)
        self.up_w = np.array([0.0, 0.0, 1.0])
        # A shadow removes the sun's light: its darkness is the sun's share of the light a
        # horizontal surface gets, the rest the sky's (render_conductor).
        self.sun_share = float(li.conductor_shadow_darkness)
        self.objects: list[_Object] = []
        for i, obj in enumerate(world.objects):
            rng = np.random.default_rng([seed, 0x6F626A, i])  # "obj"
            c = np.asarray(obj.position_m, dtype=float)
            h = 0.5 * obj.size_m
            extent = add(_box_corners((c[0] - h, c[1] - h, c[2] - h), (c[0] + h, c[1] + h,
                                                                      c[2] + h)))
            entry = _Object(i, obj, extent, add(c).start)
            first_part = n
            yaw = rng.uniform(0.0, 2.0 * math.pi)
            rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
            for outline, gain, line in _object_shapes(obj, rng):
                xy = c[:2] + obj.size_m * outline @ rot.T
                pts = np.column_stack([xy, np.full(len(xy), c[2])])
                entry.parts.append(_Part(add(pts), tone_bgr(lut, obj.colour_rgb, gain),
                                         line * obj.size_m))
            entry.silhouette = slice(first_part, n)
            entry.max_line_m = max(p.line_m for p in entry.parts)
            self.objects.append(entry)
        self.points = np.concatenate(chunks) if chunks else np.zeros((0, 3))
        self.box_centres = [[0.5 * (lo + hi) for lo, hi in zip(b.lo, b.hi, strict=True)]
                            for b in self.boxes]
        # Groups of 8 points whose per-frame bounds cull boxes and objects cheaply: the
        # boxes' corners, then the objects' extent cubes.
        self.group_starts = np.array([b.start for b in self.boxes]
                                     + [o.extent.start for o in self.objects], np.intp)

    def _add_box(self, add, lo, hi, rgb, lut) -> None:
        start = add(_box_corners(lo, hi)).start
        self.boxes.append(_Box(start, lo, hi, tone_bgr(lut, rgb), tone_bgr(lut, rgb, 0.78),
                               tone_bgr(lut, rgb, 0.64)))

    # --- per frame ---------------------------------------------------------------------

    def to_camera(self, centre: np.ndarray, r_wc: np.ndarray) -> Projection:
        """Camera-frame points (N, 3), their pixels (N, 2) (garbage where z <= near), the
        pixels in cv2's fixed point and the bounds of the box and object groups."""
        pc = (self.points - centre) @ r_wc
        uv, fixed, bounds = _project(pc, self.f, self.cx, self.cy, self.group_starts)
        return Projection(pc, uv, fixed, bounds.tolist(), r_wc)

    def wire_views(self, pc: np.ndarray) -> list[list[tuple[float, ...]]]:
        """Per conductor, its projected sub-segments that reach into the image (plus a
        margin for the line width): (u0, v0, u1, v1, 1/z0, 1/z1) each."""
        out = []
        f, cx, cy = self.f, self.cx, self.cy
        for w in self.wires:
            segs: list[tuple[float, ...]] = []
            for piece in self._wire_pieces(pc[w.sl]):
                # Plain floats on a few points beat numpy's per-call overhead; the same
                # operations as the numpy form uv = xy * (f / z) + c, so the same values.
                pts = piece.tolist()
                inv_z = [1.0 / p[2] for p in pts]
                margin = 2.0 + self.f * w.diameter_m * max(inv_z)
                uv = [[x * (f / z) + cx, y * (f / z) + cy] for x, y, z in pts]
                segs += _clip_polyline(uv, inv_z, self.width, self.height, margin)
            out.append(segs)
        return out

    def draw(self, img: np.ndarray, proj: Projection, centre: np.ndarray,
             wires: list[list[tuple[float, ...]]]) -> None:
        fixed, bounds = proj.fixed, proj.bounds
        if self.boxes:
            self._draw_boxes(img, fixed, bounds, centre)
        nb = len(self.boxes)
        for k, o in enumerate(self.objects):
            if not o.obj.on_line:
                self._draw_object(img, o, proj.pc, fixed, bounds[nb + k])
        if self.wires:
            sun_c = self.sun_w @ proj.r_wc  # world -> camera frame
            up_c = self.up_w @ proj.r_wc
            for w, segs in zip(self.wires, wires, strict=True):
                if segs:
                    render_conductor.draw_cylinder(
                        img, np.array(segs), self.f, self.cx, self.cy, w.diameter_m,
                        w.colour_bgr, self.lut, sun_c, up_c, self.sun_share,
                        render_conductor.SPECULAR_REFLECTANCE,
                        render_conductor.SPECULAR_EXPONENT, render_conductor.GROUND_BOUNCE)
        for k, o in enumerate(self.objects):
            if o.obj.on_line:
                self._draw_object(img, o, proj.pc, fixed, bounds[nb + k])

    def _draw_boxes(self, img: np.ndarray, fixed: np.ndarray, bounds: list[list[float]],
                    centre: np.ndarray) -> None:
        cx, cy, cz = centre.tolist()
        w, h = self.width * _SCALE, self.height * _SCALE
        visible = []
        for i in range(len(self.boxes)):
            z_min, u_min, u_max, v_min, v_max = bounds[i]
            if z_min <= NEAR_M:
                continue  # (boxes reaching behind the camera are left out)
            if u_max < 0 or v_max < 0 or u_min >= w or v_min >= h:
                continue
            m = self.box_centres[i]
            visible.append(((m[0] - cx) ** 2 + (m[1] - cy) ** 2 + (m[2] - cz) ** 2, i))
        for _, i in sorted(visible, reverse=True):  # far first
            b = self.boxes[i]
            corners = fixed[b.start:b.start + 8]
            # Faces of a convex box that face the camera never overlap: no ordering needed.
            faces = []
            if cx < b.lo[0]:
                faces.append(("-x", b.side_x_bgr))
            elif cx > b.hi[0]:
                faces.append(("+x", b.side_x_bgr))
            if cy < b.lo[1]:
                faces.append(("-y", b.side_y_bgr))
            elif cy > b.hi[1]:
                faces.append(("+y", b.side_y_bgr))
            if cz > b.hi[2]:
                faces.append(("top", b.top_bgr))
            for name, bgr in faces:
                cv2.fillConvexPoly(img, corners[_BOX_FACES[name]], bgr, cv2.LINE_AA, _SHIFT)

    def _draw_object(self, img: np.ndarray, o: _Object, pc: np.ndarray, fixed: np.ndarray,
                     bounds: list[float]) -> None:
        z_min, u_min, u_max, v_min, v_max = bounds
        if z_min <= NEAR_M:
            return
        depth = float(pc[o.centre, 2])
        thick = [int(min(_MAX_THICKNESS_PX, max(1, round(self.f * part.line_m / depth))))
                 if part.line_m > 0.0 else 0 for part in o.parts]
        # Everything drawn lies inside the extent cube's projection, lines grown by their
        # width and anti-aliasing by a pixel: entirely off the image, nothing to draw.
        margin = (2 + max(thick)) * _SCALE
        if (u_max + margin < 0 or v_max + margin < 0 or u_min - margin >= self.width * _SCALE
                or v_min - margin >= self.height * _SCALE):
            return
        for part, t in zip(o.parts, thick, strict=True):
            pts = fixed[part.sl]
            if part.line_m > 0.0:
                cv2.polylines(img, [pts], False, part.bgr, t, cv2.LINE_AA, _SHIFT)
            else:
                cv2.fillPoly(img, [pts], part.bgr, cv2.LINE_AA, _SHIFT)

    def _wire_pieces(self, pc: np.ndarray) -> list[np.ndarray]:
        """The conductor polyline (camera frame) cut to the part in front of the camera."""
        z = pc[:, 2]
        if z.min() > NEAR_M:
            return [pc]
        pieces: list[np.ndarray] = []
        current: list[np.ndarray] = []
        for a, b in itertools.pairwise(pc):
            ina, inb = a[2] > NEAR_M, b[2] > NEAR_M
            if ina and not current:
                current.append(a)
            if ina != inb:
                cut = a + (NEAR_M - a[2]) / (b[2] - a[2]) * (b - a)
                current.append(cut)
                if ina:  # leaving the visible half-space
                    pieces.append(np.array(current))
                    current = []
            if inb:
                current.append(b)
        if len(current) >= 2:
            pieces.append(np.array(current))
        return [p for p in pieces if len(p) >= 2]

    # --- ground truth ------------------------------------------------------------------

    def conductor_truth(self, wires: list[list[tuple[float, ...]]]) -> list[ConductorTruth]:
        out = []
        for w, segs in zip(self.wires, wires, strict=True):
            vis: list[tuple[float, ...]] = []
            for u0, v0, u1, v1, iz0, iz1 in segs:
                vis += _clip_polyline([[u0, v0], [u1, v1]], [iz0, iz1], self.width,
                                      self.height, 0.0)
            if not vis:
                out.append(ConductorTruth(index=w.index, visible=False))
                continue
            p0, p1 = (vis[0][0], vis[0][1]), (vis[-1][2], vis[-1][3])
            angle = math.atan2(p1[1] - p0[1], p1[0] - p0[0]) % math.pi
            poly = [p0]
            for a_u, a_v, b_u, b_v, _, _ in vis:
                if abs(a_u - poly[-1][0]) > 1e-6 or abs(a_v - poly[-1][1]) > 1e-6:
                    poly.append((a_u, a_v))  # the visible part is broken
                poly.append((b_u, b_v))
            mean_inv_z = sum(v[4] + v[5] for v in vis) / (2 * len(vis))
            out.append(ConductorTruth(
                index=w.index, visible=True, p0_px=p0, p1_px=p1, angle_rad=angle,
                width_px=self.f * w.diameter_m * mean_inv_z, polyline_px=tuple(poly)))
        return out

    def object_truth(self, pc: np.ndarray, uv: np.ndarray) -> list[ObjectTruth]:
        out = []
        lo_u, lo_v, hi_u, hi_v = -0.5, -0.5, self.width - 0.5, self.height - 0.5
        for o in self.objects:
            kind, on_line = o.obj.kind, o.obj.on_line
            if pc[o.extent, 2].min() <= NEAR_M:
                out.append(ObjectTruth(o.index, kind, on_line, visible=False))
                continue
            corners = uv[o.extent]
            u0, v0 = corners.min(axis=0).tolist()
            u1, v1 = corners.max(axis=0).tolist()
            visible = u1 > lo_u and u0 < hi_u and v1 > lo_v and v0 < hi_v
            cu, cv = uv[o.centre].tolist()
            x, y, z = pc[o.centre].tolist()
            dist = math.sqrt(x * x + y * y + z * z)
            if not visible:
                out.append(ObjectTruth(o.index, kind, on_line, False, centre_px=(cu, cv),
                                       distance_m=dist))
                continue
            box = (max(u0, lo_u), max(v0, lo_v), min(u1, hi_u), min(v1, hi_v))
            inside = u0 >= lo_u and v0 >= lo_v and u1 <= hi_u and v1 <= hi_v
            sil = uv[o.silhouette]
            su0, sv0 = sil.min(axis=0).tolist()
            su1, sv1 = sil.max(axis=0).tolist()
            grow = 0.5 * self.f * o.max_line_m / z  # line parts are drawn with a width
            tight = (max(su0 - grow, lo_u), max(sv0 - grow, lo_v), min(su1 + grow, hi_u),
                     min(sv1 + grow, hi_v))
            out.append(ObjectTruth(o.index, kind, on_line, True, box, (cu, cv), inside, dist,
                                   tight))
        return out


@numba.njit(cache=True)
def _project(pc: np.ndarray, f_px: float, cx_px: float, cy_px: float,
             group_starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of camera-frame points (depth floored at NEAR_M), the same in cv2's fixed
    point (rounded half to even, clipped to +-2^28), and the bounds of each group of 8
    points (z_min, u_min, u_max, v_min, v_max of the fixed point).

    One compiled pass instead of a dozen numpy calls on ~100 points; the arithmetic is
    the numpy expressions' own, operation for operation, so the values are identical.
    """
    n = pc.shape[0]
    uv = np.empty((n, 2))
    fixed = np.empty((n, 2), np.int32)
    lim = float(2 ** 28)
    for i in range(n):
        z = pc[i, 2]
        s = f_px / (z if z >= NEAR_M else NEAR_M)
        u = pc[i, 0] * s
        v = pc[i, 1] * s
        u += cx_px
        v += cy_px
        uv[i, 0] = u
        uv[i, 1] = v
        fixed[i, 0] = np.int32(min(max(np.rint(u * _SCALE), -lim), lim))
        fixed[i, 1] = np.int32(min(max(np.rint(v * _SCALE), -lim), lim))
    bounds = np.empty((group_starts.shape[0], 5))
    for k in range(group_starts.shape[0]):
        a = group_starts[k]
        bounds[k, 0] = pc[a, 2]
        bounds[k, 1] = bounds[k, 2] = fixed[a, 0]
        bounds[k, 3] = bounds[k, 4] = fixed[a, 1]
        for i in range(a + 1, a + 8):
            bounds[k, 0] = min(bounds[k, 0], pc[i, 2])
            bounds[k, 1] = min(bounds[k, 1], fixed[i, 0])
            bounds[k, 2] = max(bounds[k, 2], fixed[i, 0])
            bounds[k, 3] = min(bounds[k, 3], fixed[i, 1])
            bounds[k, 4] = max(bounds[k, 4], fixed[i, 1])
    return uv, fixed, bounds


def _clip_polyline(uv: list[list[float]], inv_z: list[float], width: int, height: int,
                   margin: float) -> list[tuple[float, ...]]:
    """Liang-Barsky clip of a polyline's segments to the image [-0.5, W-0.5] x [-0.5, H-0.5]
    grown by ``margin`` px.

    Returns the visible sub-segments as (u0, v0, u1, v1, 1/z0, 1/z1); 1/depth is affine
    along a projected segment, so its interpolation is exact.
    """
    lo_u, lo_v = -0.5 - margin, -0.5 - margin
    hi_u, hi_v = width - 0.5 + margin, height - 0.5 + margin
    out = []
    for i in range(len(uv) - 1):
        (u0, v0), (u1, v1) = uv[i], uv[i + 1]
        du, dv = u1 - u0, v1 - v0
        t0, t1 = 0.0, 1.0
        for p, q in ((-du, u0 - lo_u), (du, hi_u - u0), (-dv, v0 - lo_v), (dv, hi_v - v0)):
            if p == 0.0:
                if q < 0.0:
                    t0, t1 = 1.0, 0.0
                    break
            elif p < 0.0:
                t0 = max(t0, q / p)
            else:
                t1 = min(t1, q / p)
        if t1 - t0 <= 1e-12:
            continue
        iz0, iz1 = inv_z[i], inv_z[i + 1]
        out.append((u0 + t0 * du, v0 + t0 * dv, u0 + t1 * du, v0 + t1 * dv,
                    iz0 + t0 * (iz1 - iz0), iz0 + t1 * (iz1 - iz0)))
    return out
