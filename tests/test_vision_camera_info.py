"""``python -m companion.vision --camera-info FILE [--height-m H]``: a wire photographed
through a lens with strong barrel distortion (the image made by distorting an ideal
pinhole picture with OpenCV's model) is found straight, where the ideal camera saw
it, and its lateral offset follows from the calibration's intrinsics. Calibration
files in OpenCV's and ROS's YAML; bad files are refused with the field named."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import VisionParams, detect
from companion.vision.camera_info import Undistorter, load_camera_info

ROOT = Path(__file__).resolve().parents[1]
W, H = 640, 480
F = 430.0
K = np.array([[F, 0.0, 0.5 * (W - 1)], [0.0, F, 0.5 * (H - 1)], [0.0, 0.0, 1.0]])
DIST = np.array([-0.22, 0.05, 0.0, 0.0, 0.0])
WIRE_U = 420.0  # the wire's column in the ideal (undistorted) image

ROS = """image_width: {w}
image_height: {h}
camera_name: test
camera_matrix:
  rows: 3
  cols: 3
  data: [{k}]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [{d}]
"""

OCV = """%YAML:1.0
---
image_width: {w}
image_height: {h}
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ {k} ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ {d} ]
"""


def _write(path: Path, template: str, dist: np.ndarray = DIST) -> Path:
    path.write_text(template.format(w=W, h=H, k=", ".join(f"{v:.6f}" for v in K.ravel()),
                                    d=", ".join(f"{v:.6f}" for v in dist)))
    return path


def _distorted_photo() -> np.ndarray:
    """A bright 3 px wire along v at u = WIRE_U over textured ground, as the ideal
    camera sees it, then as the distorting lens does."""
    rng = np.random.default_rng(3)
    tex = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 2.0)
    ideal = np.clip(110 + 15 * tex / tex.std(), 0, 255).astype(np.uint8)
    ideal = cv2.cvtColor(ideal, cv2.COLOR_GRAY2BGR)
    cv2.line(ideal, (int(WIRE_U * 16), 0), (int(WIRE_U * 16), (H - 1) * 16), (200, 200, 200),
             3, cv2.LINE_AA, shift=4)
    # Each distorted pixel looks where undistortPoints says the ideal camera saw it.
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    pts = np.stack([uu.ravel(), vv.ravel()], 1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(pts, K, DIST, P=K).reshape(H, W, 2)
    return cv2.remap(ideal, und[..., 0], und[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.vision", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize("template", [ROS, OCV], ids=["ros", "opencv"])
def test_undistorted_wire_is_straight_and_its_offset_uses_the_intrinsics(
        tmp_path: Path, template: str) -> None:
    img = tmp_path / "photo.png"
    cv2.imwrite(str(img), _distorted_photo())
    calib = _write(tmp_path / "camera.yaml", template)
    height_m = 12.0
    res = _cli(str(img), "--json", "--camera-info", str(calib), "--height-m", str(height_m),
               "--no-objects")
    assert res.returncode == 0, res.stderr
    best = json.loads(res.stdout)["lines"][0]
    # Straight and where the ideal camera saw it, over the whole height.
    assert abs(best["x1"] - WIRE_U) < 1.0 and abs(best["x2"] - WIRE_U) < 1.0
    assert abs(best["y2"] - best["y1"]) > 0.8 * H
    expected = (WIRE_U - K[0, 2]) / F * height_m
    assert abs(abs(best["lateral_offset_m"]) - expected) < 0.02 * expected
    assert abs(best["heading_error_rad"]) < math.radians(0.5)
    # Without the calibration the same image's wire is bent: its straight fit is off.
    raw = json.loads(_cli(str(img), "--json", "--no-objects").stdout)["lines"]
    assert not raw or max(abs(raw[0]["x1"] - WIRE_U), abs(raw[0]["x2"] - WIRE_U)) > 3.0


def test_a_resized_stream_uses_the_calibration_scaled(tmp_path: Path) -> None:
    info = load_camera_info(_write(tmp_path / "c.yaml", ROS))
    half = Undistorter(info)(cv2.resize(_distorted_photo(), (W // 2, H // 2),
                                        interpolation=cv2.INTER_AREA))
    best = detect(half, replace(VisionParams(), objects=False)).lines[0]
    u_half = 0.5 * (WIRE_U + 0.5) - 0.5  # the same column at half size
    assert abs(best.x1 - u_half) < 1.0 and abs(best.x2 - u_half) < 1.0
    with pytest.raises(ValueError, match="another aspect ratio"):
        Undistorter(info)(np.zeros((300, 300, 3), np.uint8))


@pytest.mark.parametrize(("text", "field"), [
    ("image_width: 640\nimage_height: 480\n", "camera_matrix"),
    (ROS.replace("data: [{d}]", "data: [9, {d}]"), "distortion_coefficients"),
    (ROS.replace("plumb_bob", "equidistant"), "distortion_model"),
    (ROS.replace("image_width: {w}", "image_width: -3"), "image_width"),
])
def test_bad_calibration_files_are_refused_naming_the_field(tmp_path: Path, text: str,
                                                            field: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text.format(w=W, h=H, k=", ".join(map(str, K.ravel())),
                                d=", ".join(map(str, DIST))))
    with pytest.raises(ValueError, match=field):
        load_camera_info(path)
    res = _cli(str(tmp_path / "x.png"), "--camera-info", str(path))
    assert res.returncode == 2 and field in res.stderr
