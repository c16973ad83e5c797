"""The companion's ``--camera``: one parser for every kind of source, and a real video
file (written by cv2.VideoWriter from our renderer's frames) through the same vision
and inspection I/O the flight uses: detections while it plays, "no frames" once it
ends, and stale frames never handed to the protocol.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.camera_source import CameraSpec, open_camera, parse_camera
from companion.connection import Connection
from companion.inspection_io import NO_FRAMES_S, InspectionIO
from companion.perception import PerceptionConfig, PerceptionPipeline
from missions.frames import DEFAULT_ORIGIN, quat_from_euler
from missions.world import load_world, world_path
from sitl.render import Renderer
from tests.sitl_process import REPO

M = mavlink2
OVER_OBJECT = np.array([1.2, 0.9, 1.5])  # Scenario 2: above the object on the line
FACING_NORTH = quat_from_euler(0.0, 0.0, 0.5 * math.pi)


def test_parse_camera_names_every_source(tmp_path: Path) -> None:
    video = tmp_path / "flight.avi"
    video.write_bytes(b"not checked here")
    assert parse_camera("5600") == CameraSpec("stream", port=5600)
    assert parse_camera(" udp:5700 ") == CameraSpec("stream", port=5700)
    assert parse_camera("/dev/video0") == CameraSpec("device", target="/dev/video0")
    assert parse_camera("device:2") == CameraSpec("device", target=2)
    assert parse_camera("rtsp://10.0.0.5:8554/cam") == \
        CameraSpec("url", target="rtsp://10.0.0.5:8554/cam")
    pipeline = "v4l2src device=/dev/video0 ! videoconvert ! appsink"
    assert parse_camera(pipeline) == CameraSpec("pipeline", target=pipeline)
    assert parse_camera(str(video)) == CameraSpec("file", target=str(video))
    assert not parse_camera("5600").live_clock and parse_camera(str(video)).live_clock
    for bad, why in (("", "empty"), ("0", "not a UDP port"), ("70000", "not a UDP port"),
                     ("udp:x", "not a UDP port"), ("device:cam", "device number"),
                     (str(tmp_path / "missing.avi"), "existing video file")):
        with pytest.raises(ValueError, match=why):
            parse_camera(bad)


def test_companion_refuses_a_camera_it_cannot_name(tmp_path: Path) -> None:
    for args, why in ((["--camera", str(tmp_path / "none.mp4")], "existing video file"),
                      (["--camera-info", str(tmp_path / "c.yaml")], "needs --camera")):
        proc = subprocess.run([sys.executable, "-m", "companion", *args], cwd=REPO,
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and why in proc.stderr, proc.stderr


def _write_video(path: Path, frames: int, fps: float = 30.0) -> None:
    """Our renderer's Scenario 2 frames above the object, as a camera would record them."""
    renderer = Renderer(load_world(world_path("scenario2")))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                             (renderer.camera.width_px, renderer.camera.height_px))
    assert writer.isOpened()
    for k in range(frames):
        writer.write(renderer.render(OVER_OBJECT, FACING_NORTH, frame_id=k,
                                     with_truth=False).image)
    writer.release()


class _Autopilot:
    """A UDP socket standing for the autopilot: what the inspection I/O sends it."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = M.MAVLink(None)
        self.texts: list[str] = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def drain(self) -> list[str]:
        while True:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                return self.texts
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "STATUSTEXT":
                    self.texts.append(m.text)


def _io(source, autopilot: _Autopilot, tmp_path: Path, clock_offset_s: list[float],
        camera_lag_s: list[float] | None = None):
    conn = Connection(f"udpout://127.0.0.1:{autopilot.port}")
    pipeline = PerceptionPipeline(PerceptionConfig(ground_z_m=0.0))
    pipeline.warm_up()  # as the companion does before it says ready

    def pose():  # the vehicle's estimate, its clock the host's plus an offset
        return time.monotonic() + clock_offset_s[0], OVER_OBJECT, FACING_NORTH

    lag = camera_lag_s or [0.0]  # how old the frames' stamps make them
    io = InspectionIO(conn, tmp_path, source, pipeline, DEFAULT_ORIGIN, pose,
                      vehicle_time_at=lambda wall_s: wall_s + clock_offset_s[0] - lag[0])
    return io, conn


def test_a_video_file_as_the_camera(tmp_path: Path, vision_compiled) -> None:
    video = tmp_path / "flight.avi"
    _write_video(video, frames=45)  # 1.5 s at 30 fps
    spec = parse_camera(str(video))
    autopilot = _Autopilot()
    offset = [100.0]  # vehicle time = host clock + 100 s
    io, conn = _io(open_camera(spec), autopilot, tmp_path, offset)
    seen = []
    io.start()
    try:
        deadline = time.monotonic() + 20.0
        said = []
        while time.monotonic() < deadline:
            now = time.monotonic() + offset[0]
            p = io.take(now)
            if p is not None:
                seen.append(p)
                assert abs(p.time_s - now) <= 0.5  # stamped in vehicle time, fresh
            if (text := io.camera_check(now)) is not None:
                said.append(text)
            if said:
                break
            time.sleep(0.01)
        # Played at its own rate (not decoded as fast as possible), seen by the vision.
        assert io.frames >= 10, io.frames
        assert sum(p.line_visible for p in seen) >= 0.8 * len(seen)
        assert any(o.on_line for p in seen for o in p.objects), "the object never confirmed"
        # The file ended: the camera stopped, and the vision says so once.
        assert len(said) == 1 and said[0].startswith("Camera: no frames") and \
            "end of file" in said[0], said
        last = io.last_frame_s
        assert last is not None and time.monotonic() + offset[0] - last > NO_FRAMES_S
        assert io.take(time.monotonic() + offset[0]) is None
        assert any(t.startswith("Detected obj") and "on line" in t
                   for t in autopilot.drain())
    finally:
        io.close()
        conn.close()


def test_stale_frames_are_not_acted_on(tmp_path: Path, vision_compiled) -> None:
    video = tmp_path / "flight.avi"
    _write_video(video, frames=150)
    autopilot = _Autopilot()
    offset, lag = [0.0], [0.0]
    io, conn = _io(open_camera(parse_camera(str(video))), autopilot, tmp_path, offset, lag)
    io.start()
    try:
        deadline = time.monotonic() + 10.0
        while io.frames < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert io.frames >= 3
        # The frames now arrive 2 s old (a camera delivering a backlog): every frame is
        # stale, none reaches the protocol, and it says "no frames".
        lag[0] = 2.0
        stale_before = io.stale
        time.sleep(0.2)
        io.take(time.monotonic())  # what was processed before
        said = None
        deadline = time.monotonic() + 5.0
        while said is None and time.monotonic() < deadline:
            assert io.take(time.monotonic()) is None
            said = io.camera_check(time.monotonic())
            time.sleep(0.01)
        assert io.stale > stale_before + 10
        assert said is not None and said.startswith("Camera: no frames"), said
        lag[0] = 0.0  # fresh again: the vision uses them, and says so
        deadline = time.monotonic() + 5.0
        while said != "Camera: frames again" and time.monotonic() < deadline:
            said = io.camera_check(time.monotonic()) or said
            time.sleep(0.01)
        assert said == "Camera: frames again"
    finally:
        io.close()
        conn.close()


def test_a_device_that_does_not_open_is_reported(tmp_path: Path) -> None:
    source = open_camera(parse_camera("/dev/video99"))
    autopilot = _Autopilot()
    io, conn = _io(source, autopilot, tmp_path, [0.0])
    io.start()
    try:
        said = None
        deadline = time.monotonic() + 10.0
        while said is None and time.monotonic() < deadline:
            said = io.camera_check(time.monotonic())
            time.sleep(0.02)
        assert said is not None and said.startswith("Camera: no frames") and \
            "cannot open 99" in said, said  # /dev/video99, by its V4L2 index
        assert io.frames == 0 and io.take(time.monotonic()) is None
    finally:
        io.close()
        conn.close()


ROS_CAMERA_INFO = """image_width: 320
image_height: 240
camera_name: test
camera_matrix:
  rows: 3
  cols: 3
  data: [{f}, 0, 159.5, 0, {f}, 119.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
"""


def test_calibrated_camera_of_another_size(tmp_path: Path, vision_compiled) -> None:
    """A calibration (ROS camera_info) for 320x240 and a stream at 640x480: frames
    undistorted with the calibration scaled to them, then brought to its size; the
    conductor found where the world puts it (1.2 m east), 0.9 m below the camera."""
    from companion.vision.camera_info import load_camera_info
    from missions.camera import CameraModel

    calib = tmp_path / "camera.yaml"
    calib.write_text(ROS_CAMERA_INFO.format(f=CameraModel().focal_px))
    pipeline = PerceptionPipeline(PerceptionConfig(ground_z_m=0.0,
                                                   camera_info=load_camera_info(calib)))
    pipeline.warm_up()
    renderer = Renderer(load_world(world_path("scenario2")))
    pos = np.array([1.25, 0.4, 1.5])  # 5 cm east of the line, before the object
    lines = []
    for k in range(5):
        image = renderer.render(pos, FACING_NORTH, frame_id=k, with_truth=False).image
        big = cv2.resize(image, (640, 480), interpolation=cv2.INTER_LINEAR)
        result = pipeline.process(big, 0.1 * k, pos, FACING_NORTH)
        if result.line is not None:
            lines.append(result.line)
    assert len(lines) >= 3
    for line in lines:
        assert abs(line.closest_point_enu[0] - 1.2) < 0.01, line
        assert abs(line.depth_m - 0.9) < 1e-6
    with pytest.raises(ValueError, match="aspect ratio"):
        pipeline.process(np.zeros((480, 480, 3), np.uint8), 1.0, pos, FACING_NORTH)
