"""Renders the downward camera's view of a world from the vehicle pose.

``Renderer(world, camera).render(pos_enu, q_wxyz, frame_id=..., time_s=...)`` returns a
QVGA (by default) BGR uint8 image and the frame's ground truth: each conductor's visible
segment in pixels and each foreign object's box.

Per frame: one cv2.warpPerspective of the precomputed ground texture (mip level picked
from the ground footprint of the central pixel), the sky if the horizon is in view,
then pads and pylons (as shaded boxes), conductors (lit cylinders along 3D polylines,
pixel width f·diameter/depth, shaded across by the world's sun and sky with a specular
streak, area-weighted per pixel: thinner than a pixel they are fainter, not wider;
``sitl/render_conductor.py``), foreign objects, and finally glare, motion blur and
sensor noise. Exposure and gamma are baked into the texture and colours.

Deterministic: the same world, camera, seed, pose and frame id give a bit-identical
image (the noise of a frame is chosen by hashing seed and frame id; nothing depends on
the wall clock or on call order).

The camera never goes below the surface under it: its height is clamped to
``options.min_clearance_m`` above the ground or pad (a landed vehicle's centre of mass
can sit on the surface in the SITL); the truth reports the pose actually rendered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from missions.camera import CameraModel
from missions.frames import quat_from_euler, rotmat_to_quat
from missions.world import World, conductor_point_at
from sitl.render_effects import ImageEffects, tone_bgr, tone_lut
from sitl.render_ground import build_ground_texture, build_pyramid, ground_view, sky_polygon
from sitl.render_scene import ConductorTruth, ObjectTruth, Scene

__all__ = ["ConductorTruth", "FrameTruth", "ObjectTruth", "RenderOptions", "RenderedFrame",
           "Renderer"]

_FILTERS = ("auto", "linear", "nearest")


@dataclass(frozen=True)
class RenderOptions:
    """Quality/speed knobs of the renderer.

    ``ground_filter``: "auto" samples the ground texture bilinearly when magnifying
    (camera low over the ground) and nearest-texel from the mip level matching the
    pixel footprint otherwise (4x cheaper, visually equivalent for noise textures);
    "linear" or "nearest" force one.
    """

    ground_filter: str = "auto"
    min_clearance_m: float = 0.02
    conductor_points: int = 17

    def __post_init__(self) -> None:
        if self.ground_filter not in _FILTERS:
            raise ValueError(f"ground_filter must be one of {_FILTERS}, got "
                             f"{self.ground_filter!r}")
        if not self.conductor_points >= 2:
            raise ValueError("conductor_points must be >= 2")


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one rendered frame."""

    frame_id: int
    time_s: float
    camera_pos_enu: tuple[float, float, float]
    camera_q_wxyz: tuple[float, float, float, float]  # camera (OpenCV axes) -> ENU
    conductors: tuple[ConductorTruth, ...]
    objects: tuple[ObjectTruth, ...]

    def to_dict(self) -> dict:
        return {"frame_id": self.frame_id, "time_s": self.time_s,
                "camera_pos_enu": list(self.camera_pos_enu),
                "camera_q_wxyz": list(self.camera_q_wxyz),
                "conductors": [c.to_dict() for c in self.conductors],
                "objects": [o.to_dict() for o in self.objects]}


@dataclass(frozen=True)
class RenderedFrame:
    image: np.ndarray  # H x W x 3, uint8, BGR
    truth: FrameTruth | None


def _rotmat(w: float, x: float, y: float, z: float) -> np.ndarray:
    """missions.frames.quat_to_rotmat in plain floats (the same operations, so the same
    matrix): on numpy scalars it costs several microseconds a frame."""
    return np.array([[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                     [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
                     [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)]])


class Renderer:
    """Renders one world through one camera model; build once, render many frames."""

    def __init__(self, world: World, camera: CameraModel | None = None, *,
                 seed: int | None = None, options: RenderOptions | None = None) -> None:
        self.world = world
        self.camera = camera if camera is not None else CameraModel()
        self.seed = world.seed if seed is None else int(seed)
        self.options = options if options is not None else RenderOptions()
        cam = self.camera
        self.size = (cam.width_px, cam.height_px)
        lut = tone_lut(world.lighting)
        texture = build_ground_texture(world, self.seed)
        if not np.array_equal(lut, np.arange(256)):
            texture = cv2.LUT(texture, lut)
        self.levels = build_pyramid(texture)
        # BGRA copies of the levels, made on first bilinear use: OpenCV's bilinear warp
        # is ~1.6x faster on 4 channels than on 3 and gives the same B, G, R values.
        self._levels_bgra: dict[int, np.ndarray] = {}
        self.scene = Scene(world, cam, lut, self.seed,
                           conductor_points=self.options.conductor_points)
        self.effects = ImageEffects(world.lighting, cam.width_px, cam.height_px, self.seed)
        self.sky_bgr = tone_bgr(lut, world.lighting.sky_rgb)
        self.k_inv = np.linalg.inv(cam.intrinsics())
        self.r_bc = cam.mount_rotmat()
        self.offset_b = np.asarray(cam.mount_offset_m, dtype=float)
        self.has_offset = bool(np.any(self.offset_b != 0.0))
        self._rest_r_bc = self.r_bc.copy()
        self._rest_camera = cam
        self.tilt_rad = 0.0

    def point_camera(self, tilt_rad: float) -> None:
        """The gimbal: pitch the camera forward from its mount's rest by ``tilt_rad``
        (about body y; pi/2 turns a downward camera to the horizon)."""
        if tilt_rad == self.tilt_rad:
            return
        c, s = math.cos(tilt_rad), math.sin(tilt_rad)
        r_y = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
        self.r_bc = r_y @ self._rest_r_bc
        q = rotmat_to_quat(self.r_bc)
        self.camera = replace(self._rest_camera, mount_q_wxyz=tuple(float(v) for v in q))
        self.tilt_rad = tilt_rad

    def warm_up(self) -> None:
        """Render a few frames now, so that every kernel a flight's frames call has
        compiled (or loaded from its cache) before the SITL says it is up: the camera
        renders in the physics loop, where a first compile (the conductor's, when a wire
        first comes into view) stops the simulation and its MAVLink for seconds
        (``FrameStreamer`` calls it). From a metre above each conductor's midpoint (and
        above each object), level, the camera at rest and pitched to the horizon; the
        gimbal is left exactly as it was."""
        gimbal = self.tilt_rad, self.r_bc, self.camera
        level_north = quat_from_euler(0.0, 0.0, 0.5 * math.pi)
        spots = [conductor_point_at(c, 0.5 * c.horizontal_length_m) for c in self.world.conductors]
        spots += [np.asarray(o.position_m, dtype=float) for o in self.world.objects]
        spots = spots or [np.asarray(self.world.spawn.position_m, dtype=float)]
        for i, spot in enumerate(spots):
            for t in (0.0, 0.5 * math.pi - 0.1):
                self.point_camera(t)
                self.render(spot + np.array([0.0, 0.0, 1.0]), level_north, frame_id=i,
                            with_truth=True)
        self.tilt_rad, self.r_bc, self.camera = gimbal  # (exactly: no quaternion round trip)

    def _level_bgra(self, level: int) -> np.ndarray:
        out = self._levels_bgra.get(level)
        if out is None:
            out = cv2.cvtColor(self.levels[level], cv2.COLOR_BGR2BGRA)
            self._levels_bgra[level] = out
        return out

    def camera_pose(self, pos_enu: np.ndarray,
                    q_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Optical centre and R_world_cam that a frame is rendered from (clamped)."""
        pos = np.asarray(pos_enu, dtype=float).reshape(3)
        q = np.asarray(q_wxyz, dtype=float).reshape(4)
        values = pos.tolist() + q.tolist()
        norm = math.sqrt(sum(v * v for v in values[3:]))
        if not (all(map(math.isfinite, values)) and norm > 1e-9):
            raise ValueError(f"pose must be finite with a non-zero quaternion, got "
                             f"{pos.tolist()} {q.tolist()}")
        r_wb = _rotmat(*(v / norm for v in values[3:]))
        centre = pos + r_wb @ self.offset_b if self.has_offset else pos.copy()
        cx, cy, cz = centre.tolist()
        floor = self.world.ground_height_m(cx, cy) + self.options.min_clearance_m
        if cz < floor:
            centre[2] = floor
        return centre, r_wb @ self.r_bc

    def render(self, pos_enu: np.ndarray, q_wxyz: np.ndarray, *, frame_id: int,
               time_s: float = 0.0, with_truth: bool = True) -> RenderedFrame:
        """Image (and ground truth) seen from the vehicle pose (body FLU -> ENU)."""
        centre, r_wc = self.camera_pose(pos_enu, q_wxyz)
        w, h = self.size
        view = ground_view(centre, r_wc, self.k_inv, self.world.ground, len(self.levels),
                           self.options.ground_filter, w, h)
        if view.linear:
            img = cv2.cvtColor(cv2.warpPerspective(
                self._level_bgra(view.level), view.matrix, (w, h),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REFLECT_101), cv2.COLOR_BGRA2BGR)
        else:
            img = cv2.warpPerspective(self.levels[view.level], view.matrix, (w, h),
                                      flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                      borderMode=cv2.BORDER_REFLECT_101)
        if view.sky_line is not None:
            poly = sky_polygon(view.sky_line, w, h)
            if poly is not None:
                cv2.fillConvexPoly(img, np.round(poly * 16).astype(np.int32), self.sky_bgr,
                                   cv2.LINE_AA, 4)
        proj = self.scene.to_camera(centre, r_wc)
        wires = self.scene.wire_views(proj.pc)
        self.scene.draw(img, proj, centre, wires)
        if self.effects.active:
            img = self.effects.apply(img, frame_id)
        truth = None
        if with_truth:
            q = rotmat_to_quat(r_wc)
            truth = FrameTruth(
                frame_id=frame_id, time_s=float(time_s),
                camera_pos_enu=(float(centre[0]), float(centre[1]), float(centre[2])),
                camera_q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                conductors=tuple(self.scene.conductor_truth(wires)),
                objects=tuple(self.scene.object_truth(proj.pc, proj.uv)))
        return RenderedFrame(image=img, truth=truth)
