"""Ground-truth perception from the world file: what a perfect vision would report.

For exercising the interruption protocol on its own (state machine tests, and as the
reference the real vision is scored against). Objects are reported when their centre
projects inside the camera image; the line is visible when any conductor point does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from companion.inspection import ObjectFix, Perception
from missions.camera import CameraModel, project_points
from missions.world import World, conductor_points_enu
from sitl.autopilot import Autopilot


def _in_image(pixels: np.ndarray, in_front: np.ndarray, camera: CameraModel) -> np.ndarray:
    return in_front & (pixels[:, 0] >= 0) & (pixels[:, 0] < camera.width_px) & \
        (pixels[:, 1] >= 0) & (pixels[:, 1] < camera.height_px)


def oracle_perception(world: World, camera: CameraModel | None = None, *,
                      hide_objects: bool = False) -> Callable[[Autopilot], Perception]:
    camera = camera or CameraModel()
    line = conductor_points_enu(world.conductors[0], 200) if world.conductors else None
    objects = [(i, np.array(o.position_m, dtype=float)) for i, o in enumerate(world.objects)]

    def perceive(ap: Autopilot) -> Perception:
        truth = ap.vehicle.truth()
        fixes = []
        if not hide_objects:
            for i, pos in objects:
                px, front = project_points(pos[None, :], truth.pos_enu_m, truth.q_wxyz, camera)
                if _in_image(px, front, camera)[0]:
                    obj = world.objects[i]
                    fixes.append(ObjectFix(i + 1, pos, obj.size_m, obj.on_line))
        visible, point = False, None
        if line is not None:
            px, front = project_points(line, truth.pos_enu_m, truth.q_wxyz, camera)
            inside = _in_image(px, front, camera)
            visible = bool(inside.any())
            if visible:
                horizontal = np.linalg.norm(line[:, :2] - truth.pos_enu_m[:2], axis=1)
                point = line[int(np.argmin(horizontal))].copy()
                point[2] = truth.pos_enu_m[2]  # the protocol corrects horizontally
        return Perception(ap.time_s, visible, point, tuple(fixes))

    return perceive
