"""Pinhole camera model shared by the SITL renderer, the companion and the GCS.

Camera frame (OpenCV): x to the image right, y to the image bottom, z forward along
the optical axis. Pixel (u, v) = (column, row); the centre of the top-left pixel is
(0, 0), so the principal point of a W x H image is ((W - 1) / 2, (H - 1) / 2).
Distortion-free.

The mount rotates camera vectors into the body frame (FLU: x forward, y left, z up):
v_body = R_mount @ v_cam, and the optical centre sits at ``mount_offset_m`` (body FLU)
from the centre of mass. The default looks straight down with the top of the image
toward the vehicle's front: z_cam = -z_body, y_cam (image down) = -x_body and
x_cam (image right) = -y_body (the vehicle's right).

Field of view: OpenMV's datasheets describe the standard M12 lens of the OV7725 cameras
as "about a 70-degree FOV"; 70 deg horizontal is used, which gives 55.4 deg vertical at
4:3 and a focal length of 228.5 px at QVGA. At the inspection altitude (camera 0.9 m
above the conductor) the image spans 1.26 m across the line, and a 20 mm conductor is
about 5 px wide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from missions.frames import quat_to_rotmat, rotmat_to_quat

#: Rotation camera (OpenCV) -> body FLU for a camera looking straight down, image top
#: toward the front. Columns are the camera axes expressed in the body frame.
R_BODY_CAM_DOWN = np.array([[0.0, -1.0, 0.0],
                            [-1.0, 0.0, 0.0],
                            [0.0, 0.0, -1.0]])
DOWNWARD_MOUNT_Q: tuple[float, float, float, float] = tuple(  # type: ignore[assignment]
    float(v) for v in rotmat_to_quat(R_BODY_CAM_DOWN))

#: Points closer than this to the optical centre along z are "not in front".
NEAR_M = 1e-3


def mount_q_tilted_forward(tilt_rad: float) -> tuple[float, float, float, float]:
    """Mount quaternion of a camera pitched forward from straight down by ``tilt_rad``."""
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    # Rotate the downward mount about body y (left): the optical axis moves toward +x.
    r_y = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    q = rotmat_to_quat(r_y @ R_BODY_CAM_DOWN)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


@dataclass(frozen=True)
class CameraModel:
    """An ideal pinhole camera with square pixels, mounted on the vehicle."""

    width_px: int = 320
    height_px: int = 240
    hfov_deg: float = 70.0
    fps: float = 30.0
    mount_q_wxyz: tuple[float, float, float, float] = DOWNWARD_MOUNT_Q
    mount_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (isinstance(self.width_px, int) and isinstance(self.height_px, int)
                and 2 <= self.width_px <= 8192 and 2 <= self.height_px <= 8192):
            raise ValueError(f"image size must be 2..8192 px, got {self.width_px}x"
                             f"{self.height_px}")
        if not (math.isfinite(self.hfov_deg) and 1.0 <= self.hfov_deg <= 170.0):
            raise ValueError(f"hfov_deg must be in [1, 170], got {self.hfov_deg}")
        if not (math.isfinite(self.fps) and 0.0 < self.fps <= 1000.0):
            raise ValueError(f"fps must be in (0, 1000], got {self.fps}")
        q = np.asarray(self.mount_q_wxyz, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-6:
            raise ValueError(f"mount_q_wxyz must be a unit quaternion, got {self.mount_q_wxyz}")
        if len(self.mount_offset_m) != 3 or not all(map(math.isfinite, self.mount_offset_m)):
            raise ValueError(f"mount_offset_m must be 3 finite numbers, got "
                             f"{self.mount_offset_m}")

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width_px / math.tan(0.5 * math.radians(self.hfov_deg))

    @property
    def principal_point_px(self) -> tuple[float, float]:
        return 0.5 * (self.width_px - 1), 0.5 * (self.height_px - 1)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.height_px / self.focal_px))

    def intrinsics(self) -> np.ndarray:
        """3x3 camera matrix K."""
        f = self.focal_px
        cx, cy = self.principal_point_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def mount_rotmat(self) -> np.ndarray:
        """R_body_cam (v_body = R @ v_cam)."""
        return quat_to_rotmat(np.asarray(self.mount_q_wxyz, dtype=float))


@lru_cache(maxsize=16)
def _mount(mount_q_wxyz: tuple[float, float, float, float],
           mount_offset_m: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(R_body_cam, offset) of a mount, computed once per mount, not per projected frame.

    Read-only: the arrays are shared by every caller.
    """
    r_bc = quat_to_rotmat(np.asarray(mount_q_wxyz, dtype=float))
    offset = np.asarray(mount_offset_m, dtype=float)
    r_bc.setflags(write=False)
    offset.setflags(write=False)
    return r_bc, offset


def _unit_quat(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"vehicle quaternion must be 4 finite numbers, got {q_wxyz}")
    n = math.sqrt(q.dot(q))  # np.linalg.norm's arithmetic, without its overhead
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"vehicle quaternion must be 4 finite numbers, got {q_wxyz}")
    return q / n


def camera_pose_enu(vehicle_pos_enu: np.ndarray, vehicle_q_wxyz: np.ndarray,
                    camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre (3,) in ENU and R_world_cam (v_world = R @ v_cam)."""
    r_wb = quat_to_rotmat(_unit_quat(vehicle_q_wxyz))
    pos = np.asarray(vehicle_pos_enu, dtype=float).reshape(3)
    if not np.isfinite(pos).all():
        raise ValueError(f"vehicle position must be finite, got {vehicle_pos_enu}")
    r_bc, offset = _mount(camera.mount_q_wxyz, camera.mount_offset_m)
    centre = pos + r_wb @ offset
    return centre, r_wb @ r_bc


def camera_q_wxyz(vehicle_q_wxyz: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Quaternion of the camera frame in the world (camera OpenCV -> ENU)."""
    r_wb = quat_to_rotmat(_unit_quat(vehicle_q_wxyz))
    return rotmat_to_quat(r_wb @ camera.mount_rotmat())


def vehicle_pose_from_camera_pose(camera_pos_enu: np.ndarray, camera_q: np.ndarray,
                                  camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``camera_pose_enu``: (vehicle position, vehicle quaternion wxyz)."""
    r_wc = quat_to_rotmat(_unit_quat(camera_q))
    r_wb = r_wc @ camera.mount_rotmat().T
    pos = np.asarray(camera_pos_enu, dtype=float) - r_wb @ np.asarray(camera.mount_offset_m)
    return pos, rotmat_to_quat(r_wb)


def world_to_camera(points_enu: np.ndarray, vehicle_pos_enu: np.ndarray,
                    vehicle_q_wxyz: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Points (N, 3) from ENU into the camera frame (OpenCV axes), metres."""
    centre, r_wc = camera_pose_enu(vehicle_pos_enu, vehicle_q_wxyz, camera)
    pts = np.asarray(points_enu, dtype=float).reshape(-1, 3)
    return (pts - centre) @ r_wc  # row-wise R_cw @ (p - c)


def project_points(points_enu: np.ndarray, vehicle_pos_enu: np.ndarray,
                   vehicle_q_wxyz: np.ndarray,
                   camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of world points and a mask of the points in front of the camera.

    Pixels of points not in front (depth <= NEAR_M) are NaN. Points in front but
    outside the image still get their (out-of-range) pixel coordinates.
    """
    centre, r_wc = camera_pose_enu(vehicle_pos_enu, vehicle_q_wxyz, camera)
    return project_points_from_pose(points_enu, centre, r_wc, camera)


def project_points_from_pose(points_enu: np.ndarray, centre_enu_m: np.ndarray,
                             r_world_cam: np.ndarray,
                             camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """``project_points`` for a camera pose already computed (``camera_pose_enu``).

    For callers that project several point sets from the same pose in one frame.
    """
    pts = np.asarray(points_enu, dtype=float).reshape(-1, 3)
    pc = (pts - centre_enu_m) @ r_world_cam  # row-wise R_cw @ (p - c)
    depth = pc[:, 2]
    in_front = depth > NEAR_M
    f = camera.focal_px
    cx, cy = camera.principal_point_px
    pixels = np.empty((len(pc), 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(in_front, depth, np.nan)
        pixels[:, 0] = f * pc[:, 0] / z + cx
        pixels[:, 1] = f * pc[:, 1] / z + cy
    return pixels, in_front


def pixel_ray_enu(pixels: np.ndarray, vehicle_pos_enu: np.ndarray, vehicle_q_wxyz: np.ndarray,
                  camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays of pixels (N, 2): (optical centre (3,), unit directions (N, 3))."""
    centre, r_wc = camera_pose_enu(vehicle_pos_enu, vehicle_q_wxyz, camera)
    return centre, pixel_rays_from_pose(pixels, r_wc, camera)


def pixel_rays_from_pose(pixels: np.ndarray, r_world_cam: np.ndarray,
                         camera: CameraModel) -> np.ndarray:
    """Unit viewing directions (N, 3) of pixels (N, 2), for a pose already computed."""
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    f = camera.focal_px
    cx, cy = camera.principal_point_px
    d_cam = np.empty((len(px), 3))
    d_cam[:, 0] = (px[:, 0] - cx) / f
    d_cam[:, 1] = (px[:, 1] - cy) / f
    d_cam[:, 2] = 1.0
    d = d_cam @ r_world_cam.T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def back_project_to_plane(pixels: np.ndarray, vehicle_pos_enu: np.ndarray,
                          vehicle_q_wxyz: np.ndarray, camera: CameraModel,
                          plane_z_m: float) -> np.ndarray:
    """World points (N, 3) where the pixels' rays meet the horizontal plane z = plane_z_m.

    Rows are NaN where the ray is parallel to the plane or meets it behind the camera.
    """
    centre, r_wc = camera_pose_enu(vehicle_pos_enu, vehicle_q_wxyz, camera)
    return back_project_from_pose(pixels, centre, r_wc, camera, plane_z_m)


def back_project_from_pose(pixels: np.ndarray, centre_enu_m: np.ndarray,
                           r_world_cam: np.ndarray, camera: CameraModel,
                           plane_z_m: float) -> np.ndarray:
    """``back_project_to_plane`` for a camera pose already computed (``camera_pose_enu``):
    for callers that back-project several times from one frame's pose."""
    centre = centre_enu_m
    d = pixel_rays_from_pose(pixels, r_world_cam, camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_z_m - centre[2]) / d[:, 2]
    t = np.where(np.isfinite(t) & (t > 0.0), t, np.nan)
    return centre[None, :] + t[:, None] * d
