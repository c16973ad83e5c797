"""The companion's ``--camera``: which source a string names, and opening it.

``parse_camera(text)`` is the one place a ``--camera`` value is read:

- ``5600`` (a bare port) or ``udp:5600``: the camera stream of ``python -m sitl`` or
  ``python -m sitl.autopilot_camera`` (``missions.camera_stream``, UDP on 127.0.0.1);
  frames carry their exposure time in vehicle time.
- ``/dev/video0`` (or ``device:0``): a V4L2 device through ``cv2.VideoCapture``.
- ``rtsp://...``, ``http://...`` (any URL): a network stream through cv2.VideoCapture.
- a GStreamer pipeline (``... ! appsink``): cv2.VideoCapture with CAP_GSTREAMER (the
  OpenCV build must have GStreamer; otherwise it fails to open, and says so).
- a video file (``flight.avi``, ``.mp4``, ...): decoded at its own frame rate, as if
  live (a replay; its end is the camera stopping).

Live frames (device, URL, pipeline, file) carry the host's monotonic clock at capture;
the companion maps that to vehicle time with its TIMESYNC-fitted clock.
"""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from companion.vision.sources import (
    FrameSource,
    SitlStreamSource,
    SourceStatus,
    VideoCaptureSource,
)


@dataclass(frozen=True)
class CameraSpec:
    """A parsed ``--camera``: ``kind`` is "stream" (``port``), "device", "url",
    "pipeline" or "file" (``target``)."""

    kind: str
    port: int | None = None
    target: str | int | None = None

    @property
    def live_clock(self) -> bool:
        """Frames stamped with the host's monotonic clock (not vehicle time)."""
        return self.kind != "stream"

    def describe(self) -> str:
        if self.kind == "stream":
            return f"UDP {self.port}"
        return f"{self.kind} {self.target}"


def _port(text: str, original: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise ValueError(f"--camera {original!r}: {text!r} is not a UDP port (1..65535)")
    return int(text)


def parse_camera(text: str) -> CameraSpec:
    """The source a ``--camera`` value names (ValueError saying why it names none)."""
    s = text.strip()
    if not s:
        raise ValueError("--camera: empty")
    if s.isdigit():
        return CameraSpec("stream", port=_port(s, text))
    if s.startswith("udp:") and "//" not in s:
        return CameraSpec("stream", port=_port(s[4:], text))
    if s.startswith("device:"):
        n = s[7:]
        if not n.isdigit():
            raise ValueError(f"--camera {text!r}: device:N takes a device number")
        return CameraSpec("device", target=int(n))
    if s.startswith("/dev/"):
        return CameraSpec("device", target=s)
    if "!" in s:
        return CameraSpec("pipeline", target=s)
    if "://" in s:
        return CameraSpec("url", target=s)
    path = Path(s)
    if not path.is_file():
        raise ValueError(f"--camera {text!r}: not a port, device, URL, pipeline or "
                         "existing video file")
    return CameraSpec("file", target=str(path))


class PacedFile:
    """A video file played at its own frame rate (``cv2.CAP_PROP_FPS``; 30 if it has
    none), frames stamped with the wall clock when they are due: a file as a camera.
    A reader that falls behind gets the frame due now (those in between are skipped),
    as from a live camera."""

    def __init__(self, path: str, *, fps: float | None = None) -> None:
        self.inner = VideoCaptureSource(path, threaded=False)
        rate = fps
        if rate is None:
            probe = cv2.VideoCapture(path)
            rate = float(probe.get(cv2.CAP_PROP_FPS)) if probe.isOpened() else None
            probe.release()
        self.fps = rate if rate and math.isfinite(rate) and 0 < rate <= 1000 else 30.0
        self._t0: float | None = None
        self._k = 0

    @property
    def status(self) -> SourceStatus:
        return self.inner.status

    def read(self, timeout_s: float = 0.0) -> tuple[np.ndarray | None, float | None]:
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self._k / self.fps
        if now < due:
            wait = due - now
            if wait > timeout_s:
                return None, None
            time.sleep(wait)
        behind = math.floor((time.monotonic() - self._t0) * self.fps) - self._k
        for _ in range(max(0, behind)):  # decoded and dropped: the file's time goes on
            if self.inner.read()[0] is None:
                return None, None
            self._k += 1
        image, _ = self.inner.read()
        if image is None:
            return None, None
        stamp = self._t0 + self._k / self.fps
        self._k += 1
        return image, stamp

    def close(self) -> None:
        self.inner.close()


def open_camera(spec: CameraSpec) -> FrameSource:
    """Open the source (never raises: a failure is in its ``status``)."""
    if spec.kind == "stream":
        return SitlStreamSource(port=spec.port)
    if spec.kind == "file":
        return PacedFile(str(spec.target))
    if spec.kind == "pipeline":
        return VideoCaptureSource(str(spec.target), threaded=True,
                                  api_preference=cv2.CAP_GSTREAMER)
    assert spec.target is not None
    target = spec.target
    if spec.kind == "device" and isinstance(target, str):
        # A V4L2 node is not a regular file: opened by its index (by-id links resolved).
        m = re.fullmatch(r"/dev/video(\d+)", os.path.realpath(target))
        if m is not None:
            target = int(m.group(1))
    return VideoCaptureSource(target, threaded=True)
