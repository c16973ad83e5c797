"""The 3D view: the world (or a ground grid), the planned path with draggable
waypoints, the mission held by the vehicle, the vehicle with its camera frustum, the
actual and reference trails, detections and capture points.

Scene frame = world ENU (x East, y North, z Up, metres), the frame of the world files;
viser's up direction is +z. Everything here is drawing: positions arrive already in
ENU, and drags are reported back as ENU for ``gcs.mission_edit`` to turn into items.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import viser

from gcs.mission_edit import CorridorDrawing
from gcs.vehicle_state import Capture, Detection
from missions.camera import DOWNWARD_MOUNT_Q, CameraModel
from missions.world import World, conductor_points_enu

PLAN_RGB = (255, 140, 0)
CORRIDOR_RGB = (190, 60, 220)
VEHICLE_MISSION_RGB = (40, 110, 230)
TRAIL_RGB = (0, 90, 255)
REFERENCE_RGB = (30, 170, 60)
DETECTION_RGB = (230, 30, 30)
CAPTURE_RGB = (250, 250, 250)
TRAIL_CHUNK = 250  # points per trail node: only the newest node is re-sent


@dataclass(frozen=True)
class Waypoint:
    index: int  # mission item index
    label: str
    position_enu: np.ndarray
    editable: bool


def _segments(points: np.ndarray) -> np.ndarray:
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


def _yaw_quat(angle_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(angle_rad / 2), 0.0, 0.0, math.sin(angle_rad / 2))


class Scene:
    def __init__(self, server: viser.ViserServer, *, camera: CameraModel | None = None) -> None:
        self.server = server
        self.scene = server.scene
        self.camera = camera or CameraModel()
        self.scene.set_up_direction("+z")
        self._plan_nodes: list = []
        self._corridor_nodes: list = []
        self._controls: list = []
        self._path_node = None
        self._mission_node = None
        self._trail_nodes: list = []
        self._trail_key: tuple[int, int] = (-1, 0)  # (generation, points drawn)
        self._reference_node = None
        self._reference_len = 0
        self._detection_nodes: dict[str, tuple] = {}
        self._capture_nodes: dict[int, tuple] = {}
        self._vehicle_visible = False
        self._build_vehicle()

    # --- static content ---------------------------------------------------------------

    def draw_world(self, world: World) -> None:
        s = self.scene
        x0, y0, x1, y1 = world.ground.extent_m
        centre = ((x0 + x1) / 2, (y0 + y1) / 2)
        s.add_box("/world/ground", color=world.ground.colour_rgb,
                  dimensions=(x1 - x0, y1 - y0, 0.01), position=(*centre, -0.005))
        for i, d in enumerate(world.ground.distractors):
            (ax, ay), (bx, by) = d.start_xy_m, d.end_xy_m
            length = math.hypot(bx - ax, by - ay)
            s.add_box(f"/world/distractor_{i}", color=d.colour_rgb,
                      dimensions=(length, d.width_m, 0.002),
                      position=((ax + bx) / 2, (ay + by) / 2, 0.001),
                      wxyz=_yaw_quat(math.atan2(by - ay, bx - ax)))
        s.add_grid("/world/grid", width=x1 - x0, height=y1 - y0, cell_size=0.5,
                   section_size=1.0, position=(*centre, 0.003), cell_color=(90, 90, 90),
                   section_color=(60, 60, 60), shadow_opacity=0.0)
        for i, p in enumerate(world.pylons):
            s.add_box(f"/world/pylon_{i}", color=p.colour_rgb,
                      dimensions=(p.width_m, p.width_m, p.height_m),
                      position=(*p.position_xy_m, p.height_m / 2))
        for i, c in enumerate(world.conductors):
            pts = conductor_points_enu(c, 60)
            # Darker than the file's colour: a thin grey line vanishes over a gravel track.
            dark = tuple(int(v * 0.45) for v in c.colour_rgb)
            s.add_line_segments(f"/world/conductor_{i}", _segments(pts), dark,
                                thickness=max(c.diameter_m, 0.012), thickness_units="world")
        for i, o in enumerate(world.objects):
            s.add_icosphere(f"/world/object_{i}", radius=o.size_m / 2, color=o.colour_rgb,
                            position=o.position_m)
            s.add_label(f"/world/object_{i}/label", f"{o.kind} (world file)",
                        position=(0.0, 0.0, o.size_m), font_screen_scale=0.7,
                        anchor="bottom-center")
        for i, pad in enumerate(world.pads):
            s.add_box(f"/world/pad_{i}", color=pad.colour_rgb,
                      dimensions=(*pad.size_xy_m, pad.height_m),
                      position=(*pad.centre_xy_m, pad.height_m / 2))
        if world.conductors:  # the line is what an inspection looks at
            mids = [np.add(c.start_m, c.end_m) / 2 for c in world.conductors]
            target = np.mean(mids, axis=0) + np.array([0.0, 0.0, 0.3])
            self.look_at((float(target[0]), float(target[1]), float(target[2])))
        else:
            self.look_at((*centre, 0.5))

    def draw_grid(self, *, size_m: float = 10.0) -> None:
        self.scene.add_grid("/world/grid", width=size_m, height=size_m, cell_size=0.5,
                            section_size=1.0, plane_color=(225, 230, 220), plane_opacity=0.6)
        self.look_at((0.0, 0.5, 0.5))

    def look_at(self, target: tuple[float, float, float]) -> None:
        """Initial view: from the south-west, above, about 4 m from ``target``."""
        cam = self.server.initial_camera
        cam.look_at = target
        cam.position = (target[0] - 2.2, target[1] - 2.6, target[2] + 2.0)

    def draw_origin(self) -> None:
        self.scene.add_frame("/world/origin", axes_length=0.3, axes_radius=0.008)
        self.scene.add_label("/world/origin/label", "origin (E, N, U)",
                             position=(0.0, 0.0, -0.05), font_screen_scale=0.6)

    # --- the plan (editable) ------------------------------------------------------------

    def set_plan(self, waypoints: Sequence[Waypoint], line: np.ndarray, *,
                 on_drag: Callable[[int, np.ndarray, bool], None] | None) -> None:
        """Replace the planned path; ``on_drag(index, enu, finished)`` for each drag."""
        for node in self._plan_nodes + self._controls:
            node.remove()
        self._plan_nodes, self._controls = [], []
        s = self.scene
        self.preview_plan_line(line)
        for wp in waypoints:
            base = f"/plan/wp_{wp.index}"
            self._plan_nodes.append(s.add_icosphere(base, radius=0.025, color=PLAN_RGB,
                                                    position=wp.position_enu))
            if wp.label:
                self._plan_nodes.append(s.add_label(
                    f"{base}_label", wp.label, position=np.add(wp.position_enu, (0.05, 0, 0.04)),
                    font_screen_scale=0.7))
            if wp.editable and on_drag is not None:
                self._controls.append(self._control(wp, on_drag))

    def _control(self, wp: Waypoint, on_drag: Callable[[int, np.ndarray, bool], None]):
        control = self.scene.add_transform_controls(
            f"/plan/drag_{wp.index}", scale=0.22, disable_rotations=True,
            position=wp.position_enu, depth_test=False, opacity=0.8)

        @control.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            on_drag(wp.index, np.asarray(event.target.position, dtype=float),
                    event.phase == "end")
        return control

    def preview_plan_line(self, line: np.ndarray) -> None:
        """Redraw only the path line (also while a waypoint is being dragged)."""
        if self._path_node is not None:
            self._path_node.remove()
            self._path_node = None
        if len(line) >= 2:
            self._path_node = self.scene.add_line_segments(
                "/plan/path", _segments(line), PLAN_RGB, thickness=2.0,
                thickness_units="screen")

    def set_corridors(self, drawings: Sequence[CorridorDrawing], *,
                      on_vertex_drag: Callable[[int, int, np.ndarray], None] | None) -> None:
        """The mission's corridor scans: centre line, covered band, a label, and a handle
        on each vertex; ``on_vertex_drag(k, vertex, enu)`` when a handle is let go."""
        for node in self._corridor_nodes:
            node.remove()
        self._corridor_nodes = []
        s = self.scene
        for d in drawings:
            base = f"/plan/corridor_{d.k}"
            if len(d.line_enu) >= 2:
                self._corridor_nodes.append(s.add_line_segments(
                    f"{base}/line", _segments(d.line_enu), CORRIDOR_RGB, thickness=3.0,
                    thickness_units="screen"))
            if len(d.outline_enu) >= 2 and d.width_m > 0.0:
                self._corridor_nodes.append(s.add_line_segments(
                    f"{base}/band", _segments(d.outline_enu), CORRIDOR_RGB, thickness=1.5,
                    thickness_units="screen"))
            self._corridor_nodes.append(s.add_label(
                f"{base}/label", f"corridor scan {d.k}: {d.width_m:g} m wide",
                position=np.add(d.line_enu[0], (0.0, 0.0, 0.08)), font_screen_scale=0.7))
            for i, v in enumerate(d.line_enu):
                self._corridor_nodes.append(s.add_icosphere(
                    f"{base}/vertex_{i}", radius=0.03, color=CORRIDOR_RGB, position=v))
                if on_vertex_drag is not None:
                    self._corridor_nodes.append(self._vertex_control(
                        f"{base}/drag_{i}", d.k, i, v, on_vertex_drag))

    def _vertex_control(self, name: str, k: int, i: int, at: np.ndarray,
                        on_drag: Callable[[int, int, np.ndarray], None]):
        control = self.scene.add_transform_controls(
            name, scale=0.18, disable_rotations=True, active_axes=(True, True, False),
            position=at, depth_test=False, opacity=0.8)

        @control.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            if event.phase == "end":  # only horizontally: the corridor has one altitude
                on_drag(k, i, np.asarray(event.target.position, dtype=float))
        return control

    def set_vehicle_mission(self, line: np.ndarray | None) -> None:
        if self._mission_node is not None:
            self._mission_node.remove()
            self._mission_node = None
        if line is not None and len(line) >= 2:
            self._mission_node = self.scene.add_line_segments(
                "/vehicle_mission", _segments(np.add(line, (0.0, 0.0, 0.01))), VEHICLE_MISSION_RGB,
                thickness=1.5, thickness_units="screen")

    # --- live content -----------------------------------------------------------------

    def _build_vehicle(self) -> None:
        s = self.scene
        self.vehicle = s.add_frame("/vehicle", axes_length=0.12, axes_radius=0.006,
                                   visible=False)
        for i, yaw in enumerate((math.pi / 4, -math.pi / 4)):
            s.add_box(f"/vehicle/arm_{i}", color=(40, 40, 40), dimensions=(0.3, 0.02, 0.02),
                      wxyz=_yaw_quat(yaw))
        s.add_box("/vehicle/nose", color=(230, 40, 40), dimensions=(0.05, 0.03, 0.03),
                  position=(0.08, 0.0, 0.0))
        cam = self.camera
        self.frustum = s.add_camera_frustum(
            "/vehicle/camera", fov=math.radians(cam.vfov_deg),
            aspect=cam.width_px / cam.height_px, scale=0.3, color=(200, 30, 200),
            wxyz=DOWNWARD_MOUNT_Q, position=cam.mount_offset_m, thickness=2.0,
            thickness_units="screen")
        self.vehicle_label = s.add_label("/vehicle_label", "vehicle", visible=False,
                                         font_screen_scale=0.7, anchor="bottom-left")

    def set_vehicle(self, position: tuple[float, float, float] | None,
                    q_wxyz: tuple[float, float, float, float] | None, label: str) -> None:
        if position is None:
            if self._vehicle_visible:
                self.vehicle.visible = False
                self.vehicle_label.visible = False
                self._vehicle_visible = False
            return
        with self.server.atomic():
            self.vehicle.position = position
            if q_wxyz is not None:
                self.vehicle.wxyz = q_wxyz
            self.vehicle_label.position = (position[0] + 0.1, position[1], position[2] + 0.12)
            if self.vehicle_label.text != label:
                self.vehicle_label.text = label
            if not self._vehicle_visible:
                self.vehicle.visible = True
                self.vehicle_label.visible = True
                self._vehicle_visible = True

    def set_camera_image(self, thumb_rgb: np.ndarray | None) -> None:
        if thumb_rgb is not None:
            self.frustum.image = thumb_rgb

    def set_trail(self, generation: int, points: np.ndarray) -> None:
        """Draw the actual path in chunks, re-sending only the newest chunk."""
        drawn_gen, drawn = self._trail_key
        n = len(points)
        if generation != drawn_gen or n < drawn:
            for node in self._trail_nodes:
                node.remove()
            self._trail_nodes, drawn = [], 0
        if n == drawn or n < 2:
            self._trail_key = (generation, drawn if n >= 2 else 0)
            return
        first_dirty = max(0, (drawn - 1) // TRAIL_CHUNK) if drawn else 0
        last = (n - 2) // TRAIL_CHUNK
        for k in range(first_dirty, last + 1):
            chunk = points[k * TRAIL_CHUNK: min(n, (k + 1) * TRAIL_CHUNK + 1)]
            if len(chunk) < 2:
                continue
            node = self.scene.add_line_segments(f"/trail/chunk_{k}", _segments(chunk),
                                                TRAIL_RGB, thickness=4.0,
                                                thickness_units="screen")
            if k < len(self._trail_nodes):
                self._trail_nodes[k] = node
            else:
                self._trail_nodes.append(node)
        self._trail_key = (generation, n)

    def set_reference(self, points: np.ndarray) -> None:
        n = len(points)
        if n == self._reference_len:
            return
        self._reference_len = n
        if n < 2:
            if self._reference_node is not None:
                self._reference_node.remove()
                self._reference_node = None
            return
        if n > 4000:
            points = points[:: math.ceil(n / 4000)]
        self._reference_node = self.scene.add_line_segments(
            "/reference", _segments(points), REFERENCE_RGB, thickness=1.5,
            thickness_units="screen")

    def set_detections(self, detections: Sequence[Detection]) -> None:
        seen = set()
        for d in detections:
            if d.position_enu is None:
                continue
            seen.add(d.ident)
            key = (d.label, d.position_enu)
            old = self._detection_nodes.get(d.ident)
            if old is not None and old[0] == key:
                continue
            if old is not None:
                for node in old[1]:
                    node.remove()
            base = f"/detections/{d.ident}"
            nodes = (
                # A wireframe shell: the detected object itself stays visible inside.
                self.scene.add_icosphere(base, radius=0.12, color=DETECTION_RGB,
                                         position=d.position_enu, wireframe=True,
                                         subdivisions=2),
                self.scene.add_label(f"{base}_label", f"{d.ident}: {d.label}",
                                     position=np.add(d.position_enu, (0.0, 0.0, 0.1)),
                                     anchor="bottom-center", font_screen_scale=0.8),
            )
            self._detection_nodes[d.ident] = (key, nodes)
        for ident in list(self._detection_nodes):
            if ident not in seen:
                for node in self._detection_nodes.pop(ident)[1]:
                    node.remove()

    def set_captures(self, captures: Sequence[Capture],
                     thumbnail: Callable[[Capture], np.ndarray | None]) -> None:
        seen = set()
        for c in captures:
            seen.add(c.index)
            if c.index in self._capture_nodes:
                continue
            base = f"/captures/c{c.index}"
            nodes = [self.scene.add_box(base, color=CAPTURE_RGB, dimensions=(0.04,) * 3,
                                        position=c.position_enu),
                     self.scene.add_label(f"{base}_label", f"capture {c.index}",
                                          position=np.add(c.position_enu, (0.0, -0.05, 0.05)),
                                          font_screen_scale=0.6, anchor="top-right")]
            thumb = thumbnail(c)
            if thumb is not None:
                h, w = thumb.shape[:2]
                nodes.append(self.scene.add_image(
                    f"{base}_thumb", thumb, render_width=0.32, render_height=0.32 * h / w,
                    position=np.add(c.position_enu, (-0.3, 0.0, 0.12)), format="jpeg",
                    wxyz=_yaw_quat(0.0)))
            self._capture_nodes[c.index] = tuple(nodes)
        for index in list(self._capture_nodes):
            if index not in seen:
                for node in self._capture_nodes.pop(index):
                    node.remove()
