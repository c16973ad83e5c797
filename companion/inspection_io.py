"""The inspection's inputs and outputs on the MAVLink side: camera frames in; detections,
captures and annotated frames out.

- Frames come from a source with ``poll() -> (image, time_s | None) | None`` (the
  SITL's UDP stream, or a real camera) and are processed in a worker thread with the
  vehicle's latest estimate (LOCAL_POSITION_NED + ATTITUDE_QUATERNION), never with a
  pose from the simulator.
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
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.connection import Connection
from companion.inspection import CaptureRequest, InspectionFlight, Perception
from companion.perception import FrameResult, PerceptionPipeline
from companion.vision.overlay import draw_overlay
from missions.camera_stream import FrameReceiver, FrameSender, encode_frame
from missions.frames import GeodeticOrigin, enu_to_ned, quat_enu_flu_to_ned_frd
from missions.wire import companion_gcs as gcs

M = mavlink2
log = logging.getLogger("companion.vision")


class StreamSource:
    """The SITL's camera stream (UDP, ``missions.camera_stream``) as a frame source."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.receiver = FrameReceiver(port, host=host)

    def poll(self) -> tuple[np.ndarray, float | None] | None:
        frame = self.receiver.poll()
        if frame is None or frame.image is None:
            return None
        return frame.image, frame.sim_time_s

    def close(self) -> None:
        self.receiver.close()


PoseFn = Callable[[], "tuple[float, np.ndarray, np.ndarray] | None"]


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
    source: StreamSource | None
    pipeline: PerceptionPipeline
    origin: GeodeticOrigin
    pose: PoseFn
    annotated: FrameSender | None = None
    home_z_m: float = 0.0
    state_text: str = ""
    frames: int = 0
    errors: int = 0
    _latest: FrameResult | None = None
    _last_image: np.ndarray | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _announced: dict[int, float] = field(default_factory=dict)  # object id -> last sent
    _captures_done: int = 0

    def start(self) -> None:
        if self.source is not None:
            self._thread = threading.Thread(target=self._work, name="vision", daemon=True)
            self._thread.start()

    def _work(self) -> None:
        while not self._stop.is_set():
            got = self.source.poll() if self.source else None
            pose = self.pose()
            if got is None or pose is None:
                time.sleep(0.002)
                continue
            image, frame_time = got
            time_s, pos_enu_m, q_wxyz = pose
            t = frame_time if frame_time is not None else time_s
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

    def take(self, time_s: float) -> Perception | None:
        """The newest perception not yet taken (None if none); announces detections."""
        with self._lock:
            result, self._latest = self._latest, None
        if result is None:
            return None
        self._announce(result, time_s)
        return result.perception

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
        self._announced.clear()

    def captures(self, inspection: InspectionFlight, *, time_boot_ms: int) -> list[Path]:
        """Save and announce the captures the protocol asked for since the last call."""
        saved = []
        for request in inspection.captures[self._captures_done:]:
            saved.append(self._capture(request, time_boot_ms))
        self._captures_done = len(inspection.captures)
        return saved

    def _capture(self, request: CaptureRequest, time_boot_ms: int) -> Path:
        folder = self.run_dir / "captures"
        folder.mkdir(exist_ok=True)
        stem = f"obj{request.object_id}_{request.index}"
        path = folder / f"{stem}.png"
        with self._lock:
            image = self._last_image
        if image is not None:
            cv2.imwrite(str(path), image)
        (folder / f"{stem}.json").write_text(json.dumps({
            "object_id": request.object_id, "index": request.index,
            "time_s": request.time_s, "yaw_rad": request.yaw_rad,
            "pos_enu_m": request.pos_enu_m.tolist(), "image": path.name}, indent=2))
        lat, lon, alt = self.origin.enu_to_geodetic(request.pos_enu_m)
        q = quat_enu_flu_to_ned_frd(np.array([math.cos(0.5 * request.yaw_rad), 0.0, 0.0,
                                              math.sin(0.5 * request.yaw_rad)]))
        index = request.object_id * 100 + request.index
        qw, qx, qy, qz = (float(v) for v in q)
        for msg in gcs.Capture(time_boot_ms, lat, lon, alt,
                               float(request.pos_enu_m[2] - self.home_z_m), (qw, qx, qy, qz),
                               index, True, f"captures/{path.name}").encode():
            self.conn.send(msg)
        return path

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.source is not None:
            self.source.close()
