"""The inspection's inputs and outputs on the MAVLink side: camera frames in; detections,
captures and annotated frames out.

- Frames come from a ``companion.vision.sources.FrameSource`` (the SITL's UDP stream,
  a device, a network stream, a video file: ``companion.camera_source``) and are
  processed in a worker thread with the vehicle's latest estimate (LOCAL_POSITION_NED +
  ATTITUDE_QUATERNION), never with a pose from the simulator. A frame's time is vehicle
  time: the stream's own stamp, or a live frame's host clock through the companion's
  TIMESYNC-fitted clock (``vehicle_time_at``).
- Stale frames are never acted on: a frame older than ``MAX_FRAME_AGE_S`` of vehicle
  time when it is processed, or when its result is taken, is dropped and counted, and
  so is a frame from the future (another clock). ``camera_check`` says "Camera: no
  frames" once no frame has come for ``NO_FRAMES_S`` (a source that failed to open,
  stopped, or ended), and "Camera: frames again" when they are back; meanwhile the
  protocol sees no perception (the line is lost: it holds, searches, then lands).
- Detections go to the GCS as standard common-dialect messages, which any autopilot
  routes: DEBUG_VECT named ``obj<N>`` with the object's position in the autopilot's local
  NED frame, and a STATUSTEXT ``Detected obj<N>: <on line | off line>``, re-sent at 1 Hz
  while the object is tracked.
- Each capture of the INSPECT state is saved as ``captures/obj<N>_<k>.png`` with a JSON
  sidecar (pose, time, object id) and announced with CAMERA_IMAGE_CAPTURED.
- Annotated frames (lines, objects, protocol state) go to the GCS on UDP 5601 in the
  camera stream's format.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.connection import Connection
from companion.inspection import CaptureRequest, InspectionFlight, Perception
from companion.perception import FrameResult, PerceptionPipeline
from companion.vision.overlay import draw_overlay
from companion.vision.sources import FrameSource
from missions.camera_commands import MISSION_IMAGE_INDEX0, NADIR_PITCH_DEG, Capture
from missions.camera_stream import FrameSender, encode_frame
from missions.frames import (
    GeodeticOrigin,
    enu_to_ned,
    quat_enu_flu_to_ned_frd,
    quat_from_euler,
    quat_to_euler,
    quat_to_rotmat,
    rotmat_to_quat,
)
from missions.wire import companion_gcs as gcs

M = mavlink2
log = logging.getLogger("companion.vision")


PoseFn = Callable[[], "tuple[float, np.ndarray, np.ndarray] | None"]
ClockFn = Callable[[float], "float | None"]  # host monotonic (s) -> vehicle time (s)
MAX_FRAME_AGE_S = 0.5  # vehicle time between a frame's exposure and its use, at most
MAX_FRAME_AHEAD_S = 0.5  # a frame this far ahead of the vehicle's clock is not ours
NO_FRAMES_S = 1.0  # vehicle time without a frame: "Camera: no frames"


@dataclass
class InspectionIO:
    """Vision in a worker thread; MAVLink sends stay on the caller's (flight) thread.

    The worker takes the newest frame, the vehicle's newest estimate (``pose()``), runs
    the perception and keeps the newest result; ``take()`` hands it to the flight loop.
    A slow frame therefore delays only the next perception, never a setpoint. An error
    in the worker is counted and logged; the flight goes on without that frame.
    """

    conn: Connection
    run_dir: Path
    source: FrameSource | None
    pipeline: PerceptionPipeline
    origin: GeodeticOrigin
    pose: PoseFn
    annotated: FrameSender | None = None
    home_z_m: float = 0.0
    vehicle_time_at: ClockFn | None = None  # for live sources (host-clock stamps)
    state_text: str = ""
    frames: int = 0
    errors: int = 0
    stale: int = 0  # frames dropped as too old (or from the future)
    outages: int = 0  # times "Camera: no frames" was said
    last_frame_s: float | None = None  # vehicle time of the newest frame processed
    camera_ok: bool = True
    _latest: FrameResult | None = None
    _last_image: np.ndarray | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _announced: dict[int, float] = field(default_factory=dict)  # object id -> last sent
    _captures_done: int = 0
    _rest_mount: tuple[float, float, float, float] | None = None
    mission_captures: int = 0
    pitch_deg: float = NADIR_PITCH_DEG  # the gimbal, as the autopilot confirmed it

    def start(self) -> None:
        if self.source is not None:
            self._thread = threading.Thread(target=self._work, name="vision", daemon=True)
            self._thread.start()

    def _frame_time(self, stamp_s: float | None, now_s: float) -> float | None:
        """The frame's vehicle time; None for a live stamp the clock cannot map yet."""
        if self.vehicle_time_at is None:
            return stamp_s if stamp_s is not None else now_s
        return self.vehicle_time_at(stamp_s if stamp_s is not None else time.monotonic())

    def fresh(self, frame_s: float, now_s: float) -> bool:
        return now_s - MAX_FRAME_AGE_S <= frame_s <= now_s + MAX_FRAME_AHEAD_S

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                image, stamp = self.source.read(timeout_s=0.02) if self.source \
                    else (None, None)
            except Exception:  # a source must never end the vision
                image, stamp = None, None
            pose = self.pose()
            if image is None or pose is None:
                if image is None:
                    time.sleep(0.002)
                continue
            time_s, pos_enu_m, q_wxyz = pose
            t = self._frame_time(stamp, time_s)
            if t is None or not self.fresh(t, time_s):
                self.stale += 1
                continue
            try:
                result = self.pipeline.process(image, t, pos_enu_m, q_wxyz)
                if self.annotated is not None:
                    self._send_annotated(image, result, t)
            except Exception:  # a bad frame must not end the vision, let alone the flight
                self.errors += 1
                if self.errors == 1:
                    log.exception("vision failed on a frame (counting further ones)")
                continue
            with self._lock:
                self._latest, self._last_image = result, image
                self.frames += 1
                self.last_frame_s = t

    def take(self, time_s: float) -> Perception | None:
        """The newest perception not yet taken and not stale (None if none); announces
        detections."""
        with self._lock:
            result, self._latest = self._latest, None
        if result is None:
            return None
        if not self.fresh(result.perception.time_s, time_s):
            self.stale += 1
            return None
        self._announce(result, time_s)
        return result.perception

    def camera_check(self, time_s: float) -> str | None:
        """What to say about the camera at vehicle time ``time_s`` (None: nothing new).

        Called by the flight loop; "no frames" once none has come for NO_FRAMES_S (or
        the source says it failed or ended), "frames again" when one comes.
        """
        last = self.last_frame_s
        status = self.source.status if self.source is not None else None
        flowing = last is not None and time_s - last <= NO_FRAMES_S
        if self.camera_ok and not flowing and (last is not None or status is None or
                                               not status.open or status.error):
            self.camera_ok = False
            self.outages += 1
            why = (status.error if status is not None and status.error else
                   f"no frame for over {NO_FRAMES_S:.1f} s")
            name = status.name if status is not None else "no source"
            return f"Camera: no frames ({name}: {why})"
        if not self.camera_ok and flowing:
            self.camera_ok = True
            return "Camera: frames again"
        return None

    def _announce(self, result: FrameResult, time_s: float) -> None:
        for track in result.objects:
            if track.id is None:
                continue
            last = self._announced.get(track.id)
            if last is not None and time_s - last < 1.0:
                continue
            self._announced[track.id] = time_s
            where = "on line" if track.on_line else "off line"
            ned = enu_to_ned(np.array(track.position_enu))
            for message in (gcs.DetectionLabel(track.id, where),
                            gcs.Detection(track.id, (float(ned[0]), float(ned[1]),
                                                     float(ned[2])), int(time_s * 1e6))):
                for msg in message.encode():
                    self.conn.send(msg)

    def _send_annotated(self, image: np.ndarray, result: FrameResult, time_s: float) -> None:
        overlay = draw_overlay(image, result.detections, track_line=result.track.line)
        cv2.putText(overlay, self.state_text, (4, overlay.shape[0] - 6),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        with contextlib.suppress(ValueError):  # an unencodable frame is dropped, not fatal
            self.annotated.send(encode_frame(overlay, frame_id=self.frames,
                                             sim_time_us=int(time_s * 1e6)))

    def new_flight(self, run_dir: Path) -> None:
        """The next mission (service mode): its run folder, its captures from the first."""
        self.run_dir = run_dir
        self._captures_done = 0
        self.mission_captures = 0
        self._announced.clear()

    def captures(self, inspection: InspectionFlight, *, time_boot_ms: int) -> list[Path]:
        """Save and announce the captures the protocol asked for since the last call."""
        saved = []
        for request in inspection.captures[self._captures_done:]:
            saved.append(self._capture(request, time_boot_ms))
        self._captures_done = len(inspection.captures)
        return saved

    def _save_newest(self, stem: str, sidecar: dict) -> tuple[Path, bool]:
        """The newest frame as captures/<stem>.png, with its JSON sidecar (``image``
        null when there was no frame or it could not be written)."""
        folder = self.run_dir / "captures"
        folder.mkdir(exist_ok=True)
        path = folder / f"{stem}.png"
        with self._lock:
            image = self._last_image
        ok = image is not None and bool(cv2.imwrite(str(path), image))
        (folder / f"{stem}.json").write_text(json.dumps(
            {**sidecar, "image": path.name if ok else None}, indent=2))
        return path, ok

    def _capture(self, request: CaptureRequest, time_boot_ms: int) -> Path:
        path, ok = self._save_newest(f"obj{request.object_id}_{request.index}", {
            "object_id": request.object_id, "index": request.index,
            "time_s": request.time_s, "yaw_rad": request.yaw_rad,
            "pos_enu_m": request.pos_enu_m.tolist()})
        lat, lon, alt = self.origin.enu_to_geodetic(request.pos_enu_m)
        q = quat_enu_flu_to_ned_frd(np.array([math.cos(0.5 * request.yaw_rad), 0.0, 0.0,
                                              math.sin(0.5 * request.yaw_rad)]))
        index = request.object_id * 100 + request.index
        qw, qx, qy, qz = (float(v) for v in q)
        for msg in gcs.Capture(time_boot_ms, lat, lon, alt,
                               float(request.pos_enu_m[2] - self.home_z_m), (qw, qx, qy, qz),
                               index, ok, f"captures/{path.name}" if ok else "").encode():
            self.conn.send(msg)
        return path

    def mission_capture(self, capture: Capture, *, time_boot_ms: int) -> Path:
        """Save and announce an image a mission's camera item asked for (the newest
        frame), as ``captures/img<n>_item<k>.png`` with its JSON sidecar; its
        CAMERA_IMAGE_CAPTURED index is MISSION_IMAGE_INDEX0 + n (object captures use
        object id * 100 + k). Without a frame yet: announced as failed (result 0). The
        pitch is the gimbal's as the autopilot confirmed it (``point_camera``)."""
        pitch_deg = self.pitch_deg
        path, ok = self._save_newest(f"img{capture.sequence:04d}_item{capture.item_index}", {
            "sequence": capture.sequence, "item": capture.item_index, "time_s": capture.time_s,
            "pos_enu_m": capture.pos_enu_m.tolist(), "pitch_deg": pitch_deg})
        lat, lon, alt = self.origin.enu_to_geodetic(capture.pos_enu_m)
        pose = self.pose()
        q_ned = quat_enu_flu_to_ned_frd(pose[2]) if pose is not None else np.array(
            [1.0, 0.0, 0.0, 0.0])
        heading = quat_to_euler(q_ned)[2]
        q = quat_from_euler(0.0, math.radians(pitch_deg), heading)
        for msg in gcs.Capture(time_boot_ms, lat, lon, alt,
                               float(capture.pos_enu_m[2] - self.home_z_m),
                               tuple(float(v) for v in q), MISSION_IMAGE_INDEX0 + capture.sequence,
                               bool(ok), f"captures/{path.name}" if ok else "").encode():
            self.conn.send(msg)
        self.mission_captures += int(ok)
        return path

    def point_camera(self, pitch_deg: float) -> None:
        """The gimbal moved: the vision's geometry uses the camera's new mount."""
        self.pitch_deg = pitch_deg
        camera = self.pipeline.config.camera
        tilt = math.radians(pitch_deg - NADIR_PITCH_DEG)
        rest = self._rest_mount or camera.mount_q_wxyz
        self._rest_mount = rest
        c, s = math.cos(tilt), math.sin(tilt)
        r_y = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
        q = rotmat_to_quat(r_y @ quat_to_rotmat(np.asarray(rest, dtype=float)))
        mounted = replace(camera, mount_q_wxyz=tuple(float(v) for v in q))
        self.pipeline.config = replace(self.pipeline.config, camera=mounted)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.source is not None:
            self.source.close()
