"""Camera frame sources, interchangeable in the flight loop.

Every source has the ``FrameSource`` interface:

- ``read(timeout_s=0.0) -> (image_bgr, time_s)``: the newest frame not returned yet,
  waiting at most ``timeout_s`` (0: never blocks); ``(None, None)`` when there is
  none (yet, or any more). ``time_s`` is the frame's time when the source knows it
  (the simulated exposure time of the SITL stream, a video file's position), else
  None for files without timing; live devices and URLs give the host's monotonic
  clock at capture.
- ``status``: a ``SourceStatus`` (open, frames delivered, error, ended). A source
  that fails or closes says so here; ``read`` never raises (a camera fault must not
  stop the flight loop).
- ``close()``.

Implementations: ``SitlStreamSource`` (the SITL's UDP camera stream, port 5600 + 100 x
instance, via ``missions.camera_stream.FrameReceiver``; it also keeps the header's
camera pose) and ``VideoCaptureSource`` (``cv2.VideoCapture``: a device index, an
RTSP/HTTP URL, a video file, or a still image). ``open_source(spec)`` builds one from
a string: ``sitl``, ``sitl:N``, ``udp:PORT``, a device number, a URL or a path.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from missions.camera_stream import FrameHeader, FrameReceiver
from missions.wire.ports import Ports

_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}


@dataclass(frozen=True)
class SourceStatus:
    """What a source can say about itself."""

    name: str
    open: bool  # may still deliver frames
    frames: int  # delivered by read()
    error: str | None = None  # why it failed or closed, if it did
    ended: bool = False  # a file (or a still image) has no more frames


@runtime_checkable
class FrameSource(Protocol):
    def read(self, timeout_s: float = 0.0) -> tuple[np.ndarray | None, float | None]: ...

    @property
    def status(self) -> SourceStatus: ...

    def close(self) -> None: ...


class SitlStreamSource:
    """Frames from the SITL camera stream (UDP, JPEG datagrams with the camera pose).

    ``instance`` N listens on 5600 + 100 N (the SITL's port layout); ``port`` overrides
    it (0: a free port, see ``.port``). A port that cannot be bound gives a failed
    status, not an exception.
    """

    def __init__(self, *, instance: int = 0, port: int | None = None,
                 host: str = "127.0.0.1") -> None:
        self.port_requested = Ports.for_instance(instance).camera if port is None else port
        self.name = f"sitl udp://{host}:{self.port_requested}"
        self._frames = 0
        self._error: str | None = None
        self._closed = False
        self.last_header: FrameHeader | None = None
        self._rx: FrameReceiver | None = None
        try:
            self._rx = FrameReceiver(self.port_requested, host=host)
        except OSError as e:
            self._error = f"cannot listen on {host}:{self.port_requested}: {e.strerror or e}"

    @property
    def port(self) -> int | None:
        return self._rx.port if self._rx is not None else None

    @property
    def status(self) -> SourceStatus:
        ok = self._rx is not None and not self._closed
        return SourceStatus(self.name, ok, self._frames, self._error,
                            ended=False)

    def read(self, timeout_s: float = 0.0) -> tuple[np.ndarray | None, float | None]:
        if self._rx is None or self._closed:
            return None, None
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            try:
                frame = self._rx.poll()
            except Exception as e:  # the receiver counts bad input; anything else is a fault
                self._error = f"receiver failed: {e}"
                return None, None
            if frame is not None and frame.image is not None:
                self._frames += 1
                self.last_header = frame.header
                return frame.image, frame.sim_time_s
            if time.monotonic() >= deadline:
                return None, None
            time.sleep(0.001)

    @property
    def camera_pose(self) -> tuple[tuple[float, float, float],
                                   tuple[float, float, float, float]] | None:
        """Camera optical centre (ENU) and orientation (camera -> ENU) of the last frame,
        when the sender set them."""
        h = self.last_header
        if h is None or not h.pose_valid:
            return None
        return h.camera_pos_enu, h.camera_q_wxyz

    def close(self) -> None:
        self._closed = True
        if self._rx is not None:
            self._rx.close()


class VideoCaptureSource:
    """Frames from ``cv2.VideoCapture``: a device index, a URL, a video file or an image.

    Devices and URLs are read by a background thread that keeps only the newest frame
    (a slow consumer gets the latest view, never a backlog), and are opened in that
    thread too (an RTSP open can take seconds). Files are decoded on demand, one frame
    per ``read``; ``loop`` rewinds a video at its end (or repeats a still image,
    which otherwise is delivered once). ``threaded`` overrides the choice.
    """

    def __init__(self, spec: int | str, *, threaded: bool | None = None, loop: bool = False,
                 api_preference: int = cv2.CAP_ANY) -> None:
        self.spec = spec
        self.name = f"capture {spec!r}"
        self.loop = loop
        self._api = api_preference
        self._frames = 0
        self._error: str | None = None
        self._ended = False
        self._closed = False
        self._cap: cv2.VideoCapture | None = None
        self._still: np.ndarray | None = None
        self._lock = threading.Condition()
        self._latest: tuple[np.ndarray, float] | None = None
        self._seq = 0
        self._taken = 0
        self._thread: threading.Thread | None = None
        is_file = isinstance(spec, str) and "://" not in spec
        self._threaded = (not is_file) if threaded is None else threaded
        if is_file:
            path = Path(spec)
            if not path.is_file():
                self._error = f"no such file: {spec}"
                return
            if path.suffix.lower() in _IMAGE_SUFFIXES:
                img = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if img is None:
                    self._error = f"cannot read image {spec}"
                else:
                    self._still = img
                return
        if self._threaded:
            self._thread = threading.Thread(target=self._run, name=f"capture-{spec}",
                                            daemon=True)
            self._thread.start()
        else:
            self._open()

    def _open(self) -> bool:
        try:
            cap = cv2.VideoCapture(self.spec, self._api)
            if not cap.isOpened():
                cap.release()
                self._error = f"cannot open {self.spec!r}"
                return False
            self._cap = cap
            return True
        except Exception as e:  # a backend may throw on odd specs
            self._error = f"cannot open {self.spec!r}: {e}"
            return False

    def _run(self) -> None:
        if not self._open():
            with self._lock:
                self._lock.notify_all()
            return
        assert self._cap is not None
        while not self._closed:
            try:
                ok, img = self._cap.read()
            except Exception as e:
                ok, img = False, None
                self._error = f"read failed: {e}"
            if not ok or img is None:
                with self._lock:
                    if self._error is None:
                        self._error = "stream ended"
                    self._ended = True
                    self._lock.notify_all()
                break
            with self._lock:
                self._latest = (img, time.monotonic())
                self._seq += 1
                self._lock.notify_all()
        if self._cap is not None:
            self._cap.release()

    @property
    def status(self) -> SourceStatus:
        failed = self._error is not None and not self._ended
        is_open = not (self._closed or failed or self._ended)
        if self._still is not None:
            is_open = not self._closed and (self.loop or self._frames == 0)
        return SourceStatus(self.name, is_open, self._frames, self._error,
                            ended=self._ended or (self._still is not None and not is_open
                                                  and not self._closed))

    def read(self, timeout_s: float = 0.0) -> tuple[np.ndarray | None, float | None]:
        if self._closed:
            return None, None
        try:
            if self._still is not None:
                if self._frames > 0 and not self.loop:
                    return None, None
                self._frames += 1
                return self._still.copy(), None
            if self._threaded:
                return self._read_threaded(timeout_s)
            return self._read_file()
        except Exception as e:  # never into the flight loop
            self._error = f"read failed: {e}"
            return None, None

    def _read_threaded(self, timeout_s: float) -> tuple[np.ndarray | None, float | None]:
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._lock:
            while self._seq == self._taken:
                left = deadline - time.monotonic()
                if left <= 0 or self._ended or (self._error is not None and self._cap is None):
                    return None, None
                self._lock.wait(left)
            assert self._latest is not None
            self._taken = self._seq
            img, t = self._latest
        self._frames += 1
        return img, t

    def _read_file(self) -> tuple[np.ndarray | None, float | None]:
        cap = self._cap
        if cap is None or self._ended:
            return None, None
        ok, img = cap.read()
        if (not ok or img is None) and self.loop and self._frames > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = cap.read()
        if not ok or img is None:
            self._ended = True
            self._error = "end of file"
            return None, None
        self._frames += 1
        ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        return img, (float(ms) / 1000.0 if ms == ms and ms >= 0 else None)

    def close(self) -> None:
        self._closed = True
        with self._lock:
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        elif self._cap is not None:
            self._cap.release()


def open_source(spec: str) -> FrameSource:
    """A source from a string: ``sitl`` or ``sitl:N`` (SITL instance N's stream),
    ``udp:PORT``, a device number (``0``), a URL (``rtsp://...``) or a file path."""
    s = spec.strip()
    if s == "sitl" or s.startswith("sitl:"):
        n = s.partition(":")[2]
        return SitlStreamSource(instance=int(n) if n else 0)
    if s.startswith("udp:"):
        return SitlStreamSource(port=int(s[4:]))
    if s.isdigit():
        return VideoCaptureSource(int(s))
    return VideoCaptureSource(s)
