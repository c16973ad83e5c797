"""Perception for the lockstep runner: render the camera, run the companion's vision.

The frame is rendered from the vehicle's TRUE pose (the camera sees the world as it
is), the vision's geometry uses the autopilot's ESTIMATE (what telemetry would carry),
exactly as in the multi-process stack; only the JPEG and the sockets are left out. The
companion knows the world's line as the operator's survey (``--world``): it ranks the
lines at acquisition (``companion.known_line_prior``), with the declared estimate's error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from companion.clearance import KnownLine
from companion.inspection import Perception
from companion.known_line_prior import acquisition_sigma_m
from companion.perception import FrameResult, PerceptionConfig, PerceptionPipeline
from missions.camera import CameraModel
from missions.camera_commands import NADIR_PITCH_DEG, Capture
from missions.world import World
from sitl.autopilot import Autopilot
from sitl.mission_camera import SavedImage, take_pending
from sitl.render import Renderer


def perception_config(world: World, estimate: str | None = None) -> PerceptionConfig:
    """The companion's perception in lockstep: the world's line known (as ``--world``
    tells it), the prior as wide as the declared kind of ``estimate`` makes it
    (``companion.estimates``; None: the survey's alone)."""
    return PerceptionConfig(ground_z_m=0.0, known_line=KnownLine.from_world(world),
                            known_line_sigma_m=acquisition_sigma_m(estimate))


def camera_perception(world: World, *, config: PerceptionConfig | None = None,
                      on_frame: Callable[[int, FrameResult], None] | None = None,
                      estimate: str | None = None) -> Callable[[Autopilot], Perception]:
    """``config``: the companion's perception (default ``perception_config``)."""
    config = config or perception_config(world, estimate)
    renderer = Renderer(world, config.camera)
    pipeline = PerceptionPipeline(config)
    frame_id = 0

    def perceive(ap: Autopilot) -> Perception:
        nonlocal frame_id
        tilt = math.radians(ap.camera.pitch_deg - NADIR_PITCH_DEG)
        if tilt != renderer.tilt_rad:  # the gimbal moved: the frame and the geometry too
            renderer.point_camera(tilt)
            pipeline.config = replace(pipeline.config, camera=renderer.camera)
        truth = ap.vehicle.truth()
        frame = renderer.render(truth.pos_enu_m, truth.q_wxyz, frame_id=frame_id,
                                time_s=ap.time_s, with_truth=False)
        result = pipeline.process(frame.image, ap.time_s, ap.est.pos_enu_m, ap.est.q_wxyz)
        if on_frame is not None:
            on_frame(frame_id, result)
        frame_id += 1
        return result.perception

    return perceive


class LockstepCamera:
    """The SITL's camera for a companion flown in lockstep: the companion's mission
    captures (``companion.mission_camera``) rendered from the TRUE pose, with the gimbal's
    pitch, and saved in ``folder``: the frame the stream would have carried. ``saved``
    keeps every one (what CAMERA_IMAGE_CAPTURED would announce)."""

    def __init__(self, world: World, folder: Path, *,
                 camera: CameraModel | None = None) -> None:
        self.renderer = Renderer(world, camera)
        self.folder = folder
        self.saved: list[SavedImage] = []

    def take(self, ap: Autopilot, captures: list[Capture], pitches: list[float]) -> None:
        for pitch in pitches:  # what the companion's DO_MOUNT_CONTROL asks of the SITL
            ap.camera.point(pitch)
        if not captures:
            return
        ap.camera.pending.extend(captures)
        truth = ap.vehicle.truth()
        take_pending(ap.camera, self.renderer, self.folder, pos_enu_m=truth.pos_enu_m,
                     q_wxyz=truth.q_wxyz)
        while ap.camera.saved_images:
            self.saved.append(ap.camera.saved_images.popleft())
