"""A real camera's calibration (OpenCV or ROS ``camera_info`` YAML) and undistortion.

The rest of the companion assumes an ideal pinhole camera (``missions.camera.
CameraModel``: square pixels, principal point at the image centre, no distortion). A
real camera is brought to that model once per frame: its image is remapped
(``cv2.initUndistortRectifyMap`` + ``cv2.remap``) onto the ideal camera of the same
size whose focal length is the calibration's mean of fx and fy. Lines found in the
undistorted image are then straight (a wire is straight only without lens
distortion) and ``line_geometry`` with ``ideal_camera(info)`` uses the real
intrinsics for the lateral offset.

Both files are read with ``cv2.FileStorage``: OpenCV's (``camera_matrix`` and
``distortion_coefficients`` as ``!!opencv-matrix``) and ROS's ``camera_info`` YAML
(``camera_matrix: {rows, cols, data}``, ``distortion_coefficients: {data}``,
``image_width``, ``image_height``, ``distortion_model``: plumb_bob or
rational_polynomial). Fisheye (equidistant) models are refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from missions.camera import CameraModel

_MODELS = ("plumb_bob", "rational_polynomial", "")


@dataclass(frozen=True)
class CameraInfo:
    """Image size (px), camera matrix K (3x3) and distortion coefficients (OpenCV order
    k1, k2, p1, p2[, k3[, k4, k5, k6]])."""

    width_px: int
    height_px: int
    k: np.ndarray = field(repr=False)
    dist: np.ndarray = field(repr=False)

    @property
    def focal_px(self) -> float:
        return 0.5 * (float(self.k[0, 0]) + float(self.k[1, 1]))


def _numbers(fs: cv2.FileStorage, name: str, path: Path) -> np.ndarray:
    node = fs.getNode(name)
    if node.empty():
        raise ValueError(f"{path}: no {name}")
    data = node.getNode("data") if node.isMap() else node
    if not data.isSeq():
        raise ValueError(f"{path}: {name} has no data list")
    vals = np.array([data.at(i).real() for i in range(data.size())], dtype=np.float64)
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{path}: {name} has a value that is not a finite number")
    return vals


def load_camera_info(path: Path | str) -> CameraInfo:
    """Read an OpenCV or ROS calibration YAML (ValueError naming the field at fault)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        raise ValueError(f"{path}: not a YAML calibration file ({e.err})") from e
    if not fs.isOpened():
        raise ValueError(f"{path}: cannot read as YAML")
    try:
        model = fs.getNode("distortion_model")
        if not model.empty() and model.string() not in _MODELS:
            raise ValueError(f"{path}: distortion_model {model.string()!r} is not supported "
                             f"(plumb_bob or rational_polynomial)")
        size = []
        for name in ("image_width", "image_height"):
            node = fs.getNode(name)
            v = node.real() if not node.empty() else math.nan
            if not (math.isfinite(v) and v == int(v) and 2 <= v <= 16384):
                raise ValueError(f"{path}: {name} must be an integer in 2..16384")
            size.append(int(v))
        k = _numbers(fs, "camera_matrix", path)
        if k.size != 9:
            raise ValueError(f"{path}: camera_matrix must have 9 values, got {k.size}")
        k = k.reshape(3, 3)
        if not (k[0, 0] > 0 and k[1, 1] > 0 and abs(k[2, 2] - 1.0) < 1e-9
                and k[1, 0] == 0 and k[2, 0] == 0 and k[2, 1] == 0):
            raise ValueError(f"{path}: camera_matrix must be [[fx, s, cx], [0, fy, cy], "
                             f"[0, 0, 1]] with fx, fy > 0")
        dist = _numbers(fs, "distortion_coefficients", path)
        if dist.size not in (0, 4, 5, 8):
            raise ValueError(f"{path}: distortion_coefficients must have 4, 5 or 8 values, "
                             f"got {dist.size}")
    finally:
        fs.release()
    return CameraInfo(width_px=size[0], height_px=size[1], k=k, dist=dist)


def ideal_camera(info: CameraInfo, **mount: object) -> CameraModel:
    """The ideal pinhole camera the undistorted images belong to (``mount``: the
    CameraModel's mounting fields)."""
    hfov = math.degrees(2.0 * math.atan(0.5 * info.width_px / info.focal_px))
    return CameraModel(width_px=info.width_px, height_px=info.height_px, hfov_deg=hfov,
                       **mount)  # type: ignore[arg-type]


class Undistorter:
    """Remaps images of the calibrated camera onto ``ideal_camera(info)``; an image of
    another size with the same aspect ratio (binning, a resized stream) uses the
    calibration scaled to it."""

    def __init__(self, info: CameraInfo) -> None:
        self.info = info
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def _maps_for(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        got = self._maps.get((width, height))
        if got is not None:
            return got
        i = self.info
        if abs(width / height - i.width_px / i.height_px) > 0.01 * i.width_px / i.height_px:
            raise ValueError(f"image is {width}x{height}, the calibration is for "
                             f"{i.width_px}x{i.height_px} (another aspect ratio)")
        s = width / i.width_px
        k = i.k.copy()
        k[:2] *= s
        f = s * i.focal_px
        ideal = np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)],
                          [0.0, 0.0, 1.0]])
        maps = cv2.initUndistortRectifyMap(k, i.dist if i.dist.size else None, None, ideal,
                                           (width, height), cv2.CV_32FC1)
        self._maps[(width, height)] = maps
        return maps

    def __call__(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        mx, my = self._maps_for(w, h)
        return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
