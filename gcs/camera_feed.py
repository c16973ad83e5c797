"""Camera frames for the page: the companion's annotated stream, or the raw one.

Listens on UDP (default 5601 + 100 N, the companion's annotated frames; the SITL's raw
stream on 5600 + 100 N is normally the companion's to read, and only one process can
bind a UDP port). Datagrams follow ``missions.camera_stream`` (header v1 + JPEG). When
the port is taken the feed is off and says so; the rest of the GCS works on.

Keeps the newest frame and a short history of thumbnails stamped with the frame's
simulated time, so that a CAMERA_IMAGE_CAPTURED can be shown with the frame nearest
to its time.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from missions.camera_stream import FrameReceiver

THUMB_WIDTH_PX = 160
HISTORY = 90  # thumbnails kept (3 s at 30 fps)


@dataclass(frozen=True)
class FeedFrame:
    rgb: np.ndarray
    sim_s: float
    frame_id: int
    wall_s: float


class CameraFeed:
    def __init__(self, port: int | None, *, host: str = "127.0.0.1") -> None:
        self.port = port
        self.status = "off" if port is None else f"waiting for frames on UDP {host}:{port}"
        self._receiver: FrameReceiver | None = None
        if port is not None:
            try:
                self._receiver = FrameReceiver(port, host=host)
            except OSError as exc:
                self.status = f"off: UDP {host}:{port} is busy ({exc.strerror or exc})"
        self._lock = threading.Lock()
        self._latest: FeedFrame | None = None
        self._thumbs: collections.deque[FeedFrame] = collections.deque(maxlen=HISTORY)
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-camera", daemon=True)

    @property
    def active(self) -> bool:
        return self._receiver is not None

    def start(self) -> CameraFeed:
        if self._receiver is not None:
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        if self._receiver is not None:
            self._receiver.close()

    def _run(self) -> None:
        assert self._receiver is not None
        while not self._stop.is_set():
            frame = self._receiver.poll()
            if frame is None or frame.image is None:
                self._stop.wait(0.01)
                continue
            rgb = cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB)
            h, w = rgb.shape[:2]
            thumb = cv2.resize(rgb, (THUMB_WIDTH_PX, max(1, round(h * THUMB_WIDTH_PX / w))),
                               interpolation=cv2.INTER_AREA)
            now = time.time()
            with self._lock:
                self._latest = FeedFrame(rgb, frame.sim_time_s, frame.frame_id, now)
                self._thumbs.append(FeedFrame(thumb, frame.sim_time_s, frame.frame_id, now))
                self.frames += 1
                self.status = f"{self.frames} frames from UDP {self.port}"

    def latest(self) -> FeedFrame | None:
        with self._lock:
            return self._latest

    def thumbnail_near(self, sim_s: float, *, max_gap_s: float = 2.0) -> np.ndarray | None:
        """Thumbnail of the frame nearest ``sim_s`` (simulated s), if one is close enough."""
        with self._lock:
            if not self._thumbs:
                return None
            best = min(self._thumbs, key=lambda f: abs(f.sim_s - sim_s))
        return best.rgb if abs(best.sim_s - sim_s) <= max_gap_s else None
