"""The SITL's camera as a mission (or a gimbal command) drives it.

AUTO.MISSION hands every camera and gimbal item it reaches to ``MissionCamera.on_item``
and the vehicle's estimate to ``update`` every tick; the shared
``missions.camera_commands.CameraScheduler`` decides when an image is due. A due image
waits in ``pending`` until the process's camera (``sitl.__main__``, which has the
renderer) renders the frame from the true pose, saves it and calls ``saved``; the
endpoint then announces it with CAMERA_IMAGE_CAPTURED. The gimbal pitches the rendered
camera between SIM_CAM_PTCH_MIN and SIM_CAM_PTCH_MAX (deg, -90 straight down, the
camera's rest, 0 the horizon): a mission item or a COMMAND_LONG (DO_MOUNT_CONTROL,
DO_GIMBAL_MANAGER_PITCHYAW, as a companion flying OFFBOARD sends them).

Without a renderer (no world, or --no-camera) no image can be taken: the mission's
camera items are then listed when it is uploaded, as everything the camera leaves undone
(and every item AUTO.MISSION passes over: regions of interest, DO_JUMP, ...).
"""

from __future__ import annotations

import json
import logging
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from missions.camera_commands import (
    NADIR_PITCH_DEG,
    CameraCapability,
    CameraScheduler,
    Capture,
)
from missions.mission import Mission, MissionItem, command_name
from missions.mission_io import CAMERA_ITEMS, SKIP, check_mission
from sitl.params import ParamStore

if TYPE_CHECKING:
    from sitl.render import Renderer

log = logging.getLogger("sitl.camera")
SHOWN = 5  # findings said one by one at upload; the rest are counted
NO_CAMERA = "the SITL runs without a world's camera (no --world, or --no-camera)"


@dataclass(frozen=True)
class SavedImage:
    """A capture rendered and saved: what CAMERA_IMAGE_CAPTURED announces."""

    capture: Capture
    file_url: str
    ok: bool  # False: rendering or saving failed (announced with capture_result 0)


class MissionCamera:
    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.available = False  # set by the process that renders the frames
        self.pitch_deg = NADIR_PITCH_DEG
        self.pending: deque[Capture] = deque(maxlen=64)
        self.saved_images: deque[SavedImage] = deque(maxlen=64)
        self.dropped = 0  # captures that found the queue full
        self._scheduler: CameraScheduler | None = None

    def capability(self) -> CameraCapability:
        lo, hi = self.params["SIM_CAM_PTCH_MIN"], self.params["SIM_CAM_PTCH_MAX"]
        return CameraCapability(captures=self.available,
                                pitch_range_deg=(min(lo, hi), max(lo, hi)),
                                capture_reason="" if self.available else NO_CAMERA)

    def short_texts(self, items: list[MissionItem]) -> list[str]:
        """STATUSTEXT-sized lines (50 characters), at upload, for every item AUTO.MISSION
        will not fully carry out: camera and gimbal items the camera cannot do ("not all
        done"), and the items it passes over (ROI, DO_JUMP, ...: "passed over"); the full
        reasons go to the log."""
        findings = [f for f in check_mission(Mission(items=tuple(items)),
                                             camera=self.capability())
                    if f.severity == SKIP and f.index is not None]
        for f in findings:
            log.warning("mission %s", f.reason)
        out = []
        for f in findings[:SHOWN]:
            command = items[f.index].command
            what = "not all done" if command in CAMERA_ITEMS else "passed over"
            out.append(f"Item {f.index} {command_name(command)}: {what}")
        if len(findings) > SHOWN:
            out.append(f"and {len(findings) - SHOWN} more items not carried out")
        return out

    def start(self) -> None:
        """A mission flight starts (AUTO.MISSION entered armed): the camera's state anew."""
        self._scheduler = CameraScheduler(self.capability(), pitch_deg=self.pitch_deg)

    def stop(self) -> None:
        self._scheduler = None

    def on_item(self, index: int, item: MissionItem, time_s: float,
                pos_enu_m: np.ndarray) -> None:
        if self._scheduler is None:
            self.start()
        assert self._scheduler is not None
        self._queue(self._scheduler.command(index, item, time_s, pos_enu_m))
        self.pitch_deg = self._scheduler.pitch_deg

    def update(self, time_s: float, pos_enu_m: np.ndarray) -> None:
        if self._scheduler is not None:
            self._queue(self._scheduler.update(time_s, pos_enu_m))

    def point(self, pitch_deg: float) -> float:
        """A gimbal command outside a mission: the pitch now (clipped to the range)."""
        self.pitch_deg = self.capability().clip_pitch_deg(pitch_deg)
        if self._scheduler is not None:
            self._scheduler.pitch_deg = self.pitch_deg
        return self.pitch_deg

    def _queue(self, captures: list[Capture]) -> None:
        for c in captures:
            if len(self.pending) == self.pending.maxlen:
                self.dropped += 1
                continue
            self.pending.append(c)

    def saved(self, capture: Capture, file_url: str, *, ok: bool = True) -> None:
        self.saved_images.append(SavedImage(capture, file_url, ok))


def take_pending(camera: MissionCamera, renderer: Renderer, folder: Path, *,
                 pos_enu_m: np.ndarray, q_wxyz: np.ndarray, frame_id: int = 0) -> int:
    """Render, save and hand over every pending capture, from the TRUE pose (the camera
    sees the world as it is; the capture's position is the estimate, as announced).
    Returns how many were taken. A failure is announced (capture_result 0), never raised:
    a camera fault must not stop the vehicle."""
    taken = 0
    renderer.point_camera(math.radians(camera.pitch_deg - NADIR_PITCH_DEG))
    while camera.pending:
        capture = camera.pending.popleft()
        stem = f"img{capture.sequence:04d}_item{capture.item_index}"
        path = folder / f"{stem}.png"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            frame = renderer.render(pos_enu_m, q_wxyz, frame_id=frame_id + capture.sequence,
                                    time_s=capture.time_s, with_truth=False)
            if not cv2.imwrite(str(path), frame.image):
                raise OSError(f"cannot write {path}")
            (folder / f"{stem}.json").write_text(json.dumps({
                "sequence": capture.sequence, "item": capture.item_index,
                "time_s": capture.time_s, "pos_enu_m": capture.pos_enu_m.tolist(),
                "pitch_deg": camera.pitch_deg, "image": path.name}, indent=2))
        except Exception as exc:  # announced as a failed capture, never raised
            log.error("capture %d failed: %s", capture.sequence, exc)
            camera.saved(capture, "", ok=False)
            continue
        camera.saved(capture, path.resolve().as_uri())
        taken += 1
    return taken
