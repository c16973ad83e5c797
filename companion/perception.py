"""From camera frames to what the interruption protocol needs: the line and the objects.

One frame at a time: ``detect`` (image only), the line tracker, the world geometry from
the vehicle's pose at the frame's time (its estimate, from telemetry: never the
simulator's truth), and the object debouncer. The result carries the protocol's
``Perception`` and everything an overlay or a log wants.

A real camera comes with its calibration (``camera_info``, ``companion.vision.
camera_info``): each frame is undistorted onto the ideal pinhole camera of the same
intrinsics first, and that camera is the one the geometry uses. A frame of another size
than the camera model but the same aspect ratio (a stream scaled down) is resized to it
(the focal length in pixels scales with the width); another aspect ratio is refused.

Where the operator's survey of the line is known (``known_line``: ``--world``), the
lines of a frame without a track are ranked with it too (``known_line_prior``): the
tracker starts on the line whose implied conductor is where the survey and the estimate
say, not on a brighter road marking beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from companion.clearance import KnownLine
from companion.inspection import ObjectFix, Perception
from companion.known_line_prior import KNOWN_LINE_SURVEY_STD_M, known_line_log_prior
from companion.vision import (
    DEFAULT_LINE_HEIGHT_M,
    DebounceParams,
    FrameDetections,
    LineEstimate,
    LineTrack,
    LineTracker,
    ObjectDebouncer,
    ObjectTrack,
    TrackerParams,
    VisionParams,
    detect,
    line_geometry,
    object_geometry,
)
from companion.vision.camera_info import CameraInfo, Undistorter, ideal_camera
from missions.camera import CameraModel


@dataclass(frozen=True)
class PerceptionConfig:
    camera: CameraModel = field(default_factory=CameraModel)
    line_height_m: float = DEFAULT_LINE_HEIGHT_M  # the surveyed conductor height
    ground_z_m: float = 0.0
    vision: VisionParams = field(default_factory=VisionParams)
    tracker: TrackerParams = field(default_factory=TrackerParams)
    debounce: DebounceParams = field(default_factory=DebounceParams)
    camera_info: CameraInfo | None = None  # a real camera: undistort, its intrinsics
    # The surveyed conductors and the prior's width (m, 1 sigma: known_line_prior.
    # acquisition_sigma_m): rank the lines at acquisition (None: the image alone).
    known_line: KnownLine | None = None
    known_line_sigma_m: float = KNOWN_LINE_SURVEY_STD_M


@dataclass(frozen=True)
class FrameResult:
    perception: Perception
    detections: FrameDetections
    track: LineTrack
    line: LineEstimate | None
    objects: tuple[ObjectTrack, ...]  # confirmed


class PerceptionPipeline:
    def __init__(self, config: PerceptionConfig | None = None) -> None:
        config = config or PerceptionConfig()
        self.undistort: Undistorter | None = None
        if config.camera_info is not None:
            cam = config.camera
            config = replace(config, camera=ideal_camera(
                config.camera_info, fps=cam.fps, mount_q_wxyz=cam.mount_q_wxyz,
                mount_offset_m=cam.mount_offset_m))
            self.undistort = Undistorter(config.camera_info)
        self.config = config
        self.tracker = LineTracker(self.config.tracker)
        self.debouncer = ObjectDebouncer(self.config.debounce)

    def warm_up(self) -> bool:
        """Run every code path once on a synthetic frame (a wire with a blob on it, over
        a region too big to be an object); True when its frames took them all (the line
        found and tracked, an object on it).

        The vision's numba kernels compile (or load from their cache) on first use; in
        flight that would stall the process for seconds, so the companion does it before
        it reports ready (tests/test_warm_up.py: nothing compiles in a flight after it).
        The trackers are reset afterwards.
        """
        c = self.config
        h, w = c.camera.height_px, c.camera.width_px
        k = w / 320.0  # the sizes below are a QVGA frame's
        rng = np.random.default_rng(0)
        # Grey noise, the same in the three channels (with colour noise the chroma
        # plane's search took the wire, and a line measured in chroma is not searched
        # for objects, so the object scan's kernels were left to compile in flight).
        ground = np.clip(rng.normal(110, 12, (h, w)), 0, 255).astype(np.float32)
        # A region too big to be an object across the wire (the take-off pad): the scan
        # of its inside (objects.region_inside) is a path of its own.
        pad = h // 2
        ground[h - pad:, (w - pad) // 2:(w + pad) // 2] = 60.0
        # The wire a few pixels wide and blurred, as a lens images it (a sharp 5 px band
        # is a resolved plateau: paint, not a wire, and the scan ran on another line).
        wire = np.zeros((h, w), np.float32)
        cv2.line(wire, (w // 2, 0), (w // 2, h - 1), 1.0, max(3, round(3 * k)), cv2.LINE_AA)
        wire = cv2.GaussianBlur(wire, (0, 0), 0.8 * max(k, 1.0))
        grey = ground * (1.0 - wire) + 200.0 * wire
        image = np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
        cv2.circle(image, (w // 2, h // 2 - h // 8), max(12, round(12 * k)), (40, 90, 30), -1)
        level_north = np.array([0.7071068, 0.0, 0.0, 0.7071068])
        took = []
        for i in range(3):
            r = self.process(image, 0.1 * i, np.array([0.0, 0.0, c.line_height_m + 0.9]),
                             level_north)
            took.append(bool(r.detections.lines) and
                        any(o.on_line for o in r.detections.objects))
        self.tracker = LineTracker(c.tracker)
        self.debouncer = ObjectDebouncer(c.debounce)
        return all(took)

    def process(self, image_bgr: np.ndarray, time_s: float, pos_enu_m: np.ndarray,
                q_wxyz: np.ndarray) -> FrameResult:
        c = self.config
        image_bgr = self._to_camera(image_bgr)
        prior, polarity = self.tracker.prior_at(time_s)
        log_prior = None
        if prior is None and c.known_line is not None:
            log_prior = known_line_log_prior(c.known_line, c.known_line_sigma_m, c.camera,
                                             pos_enu_m, q_wxyz, line_height_m=c.line_height_m)
        det = detect(image_bgr, c.vision, prior=prior, prior_polarity=polarity,
                     log_prior=log_prior)
        track = self.tracker.update(det, time_s=time_s)
        line = None
        if track.valid and track.line is not None:
            line = line_geometry(track.line, c.camera, pos_enu_m, q_wxyz,
                                 line_height_m=c.line_height_m)
        estimates = [e for e in (object_geometry(o, c.camera, pos_enu_m, q_wxyz, line=line,
                                                 line_height_m=c.line_height_m,
                                                 ground_z_m=c.ground_z_m)
                                 for o in det.objects) if e is not None]
        confirmed = tuple(t for t in self.debouncer.update(estimates) if t.confirmed)
        fixes = tuple(ObjectFix(t.id, np.array(t.position_enu), t.size_m, t.on_line,
                                t.confidence) for t in confirmed if t.id is not None)
        point = np.array(line.closest_point_enu) if line is not None else None
        perception = Perception(time_s, line is not None, point, fixes)
        return FrameResult(perception, det, track, line, confirmed)

    def _to_camera(self, image: np.ndarray) -> np.ndarray:
        """The frame as the camera model's image: undistorted, at the model's size."""
        if self.undistort is not None:
            image = self.undistort(image)
        cam = self.config.camera
        h, w = image.shape[:2]
        if (w, h) == (cam.width_px, cam.height_px):
            return image
        if abs(w * cam.height_px - h * cam.width_px) > 0.01 * w * cam.height_px:
            raise ValueError(f"frame is {w}x{h}, the camera is {cam.width_px}x"
                             f"{cam.height_px} (another aspect ratio): give --camera-info")
        return cv2.resize(image, (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA)
