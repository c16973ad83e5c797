"""Ground-truth perception from the world file: what a perfect vision would report.

For exercising the interruption protocol on its own (state machine tests, and as the
reference the real vision is scored against). Objects are reported when their centre
projects inside the camera image; the line is visible when any conductor point does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from companion.inspection import ObjectFix, Perception
from missions.camera import NEAR_M, CameraModel, camera_pose_enu
from missions.world import World, conductor_points_enu
from sitl.autopilot import Autopilot
from sitl.dynamics import I_POS, I_QUAT


@numba.njit(cache=True)
def _in_image(points_cam_m: np.ndarray, focal_px: float, cx_px: float, cy_px: float,
              width_px: int, height_px: int) -> np.ndarray:
    """Mask of camera-frame points (N, 3) in front and inside the image.

    The arithmetic of ``missions.camera.project_points`` (u = f x / z + cx), in one
    pass instead of a dozen array operations on a frame's 200 points.
    """
    n = points_cam_m.shape[0]
    inside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        z = points_cam_m[i, 2]
        if z > NEAR_M:
            u = focal_px * points_cam_m[i, 0] / z + cx_px
            v = focal_px * points_cam_m[i, 1] / z + cy_px
            inside[i] = u >= 0 and u < width_px and v >= 0 and v < height_px
    return inside


@numba.njit(cache=True)
def _nearest_horizontally(points_enu_m: np.ndarray, x_m: float, y_m: float) -> int:
    """Index of the point (N, 3) horizontally closest to (x, y); the first of equals."""
    best, best_dist_m = 0, math.inf
    for i in range(points_enu_m.shape[0]):
        dx, dy = points_enu_m[i, 0] - x_m, points_enu_m[i, 1] - y_m
        dist_m = math.sqrt(dx * dx + dy * dy)
        if dist_m < best_dist_m:
            best, best_dist_m = i, dist_m
    return best


def oracle_perception(world: World, camera: CameraModel | None = None, *,
                      hide_objects: bool = False) -> Callable[[Autopilot], Perception]:
    camera = camera or CameraModel()
    line = conductor_points_enu(world.conductors[0], 200) if world.conductors else None
    objects = [(i, np.array(o.position_m, dtype=float)) for i, o in enumerate(world.objects)]
    object_points = np.array([pos for _, pos in objects]).reshape(-1, 3)
    image = (camera.focal_px, *camera.principal_point_px, camera.width_px, camera.height_px)

    def perceive(ap: Autopilot) -> Perception:
        # The true state itself, not a copy: it is only read, before the next tick.
        x = ap.vehicle.state
        vehicle_pos, vehicle_q = x[I_POS:I_POS + 3], x[I_QUAT:I_QUAT + 4]
        centre, r_wc = camera_pose_enu(vehicle_pos, vehicle_q, camera)  # once per frame
        fixes = []
        if not hide_objects and objects:
            seen = _in_image((object_points - centre) @ r_wc, *image)
            for (i, pos), in_view in zip(objects, seen, strict=True):
                if in_view:
                    obj = world.objects[i]
                    fixes.append(ObjectFix(i + 1, pos, obj.size_m, obj.on_line))
        visible, point = False, None
        if line is not None:
            visible = bool(_in_image((line - centre) @ r_wc, *image).any())
            if visible:
                point = line[_nearest_horizontally(line, x[I_POS], x[I_POS + 1])].copy()
                point[2] = vehicle_pos[2]  # the protocol corrects horizontally
        return Perception(ap.time_s, visible, point, tuple(fixes))

    return perceive
