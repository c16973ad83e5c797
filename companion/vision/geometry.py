"""From image detections to the world: lateral offset, heading error, 3D line, objects.

Needs the camera model (``missions.camera.CameraModel``) and the vehicle pose (ENU
position of the centre of mass, body FLU -> ENU quaternion [w, x, y, z]), and the
surveyed conductor height above the ground datum (the companion knows its line: 0.6 m
in the bundled worlds).

Conventions (world ENU, metres, radians):

- ``direction_enu``: the line's horizontal direction, oriented within 90 deg of the
  vehicle's forward (body +x projected on the ground), so it points "ahead".
- ``lateral_offset_m``: signed horizontal distance of the vehicle from the line,
  perpendicular to it, POSITIVE when the vehicle is to the RIGHT of the line looking
  along ``direction_enu`` (for a line along +y, positive = east of it).
  ``correction_enu`` = the horizontal vector from the vehicle to its closest point on
  the line (= -lateral_offset_m * right normal): what to fly to be over the line.
- ``heading_error_rad``: vehicle yaw minus the line's yaw (of ``direction_enu``), in
  (-pi/2, pi/2], POSITIVE when the vehicle is turned counter-clockwise (left) of the
  line, as ENU yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.objects import DetectedObject
from missions.camera import CameraModel, back_project_from_pose, camera_pose_enu
from missions.frames import quat_to_rotmat

DEFAULT_LINE_HEIGHT_M = 0.6

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class LineEstimate:
    """The conductor in the world, from one image line and the pose."""

    lateral_offset_m: float
    heading_error_rad: float
    start_enu: Vec3  # the visible part, on the plane z = height_m
    end_enu: Vec3
    direction_enu: Vec3  # horizontal unit vector, "ahead"
    closest_point_enu: Vec3  # on the line, nearest the vehicle (horizontally)
    correction_enu: Vec3  # horizontal: vehicle -> closest point
    line_yaw_rad: float
    height_m: float
    depth_m: float  # camera height above the line's plane


@dataclass(frozen=True)
class ObjectEstimate:
    """A foreign object in the world, from one image box and the pose.

    ``plane_z_m`` is the plane it was back-projected onto (the conductor height when
    on the line, else ground + half its size); ``distance_to_line_m`` the horizontal
    distance of its centre from the 3D line (None without a line); ``clipped``: from a
    box cut by the image border, so position and size are of the visible part.
    """

    position_enu: Vec3
    size_m: float
    on_line: bool
    distance_to_line_m: float | None
    plane_z_m: float
    confidence: float
    clipped: bool = False


def _yaw_of(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _wrap_half_pi(a: float) -> float:
    """Fold an angle into (-pi/2, pi/2] (lines have no direction sign)."""
    a = math.fmod(a, math.pi)
    if a > 0.5 * math.pi:
        a -= math.pi
    elif a <= -0.5 * math.pi:
        a += math.pi
    return a


def line_geometry(line: ImageLine, camera: CameraModel, pos_enu: np.ndarray,
                  q_wxyz: np.ndarray, *,
                  line_height_m: float = DEFAULT_LINE_HEIGHT_M) -> LineEstimate | None:
    """Lateral offset, heading error and 3D segment of the conductor seen as ``line``.

    Both image ends are back-projected onto the horizontal plane z = line_height_m.
    None when that is impossible (a ray parallel to the plane or the plane behind or
    above the camera). The image must be the camera model's size (rescale the line
    otherwise).
    """
    pos = np.asarray(pos_enu, dtype=float).reshape(3)
    q = np.asarray(q_wxyz, dtype=float)
    centre, r_wc = camera_pose_enu(pos, q, camera)  # once: both ends share the pose
    if not centre[2] > line_height_m + 1e-3:
        return None
    ends = back_project_from_pose(np.array([[line.x1, line.y1], [line.x2, line.y2]]),
                                  centre, r_wc, camera, line_height_m)
    if not np.isfinite(ends).all():
        return None
    d = ends[1, :2] - ends[0, :2]
    n = math.sqrt(d.dot(d))  # np.linalg.norm's arithmetic (here and below)
    if n < 1e-6:
        return None
    d = d / n
    forward = quat_to_rotmat(q / math.sqrt(q.dot(q)))[:, 0][:2]
    if float(d.dot(forward)) < 0.0:
        d = -d
    right = np.array([d[1], -d[0]])  # d x z
    rel = pos[:2] - ends[0, :2]
    offset = float(rel.dot(right))
    closest = ends[0, :2] + float(rel.dot(d)) * d
    line_yaw = _yaw_of(d)
    heading = _wrap_half_pi(_yaw_of(forward) - line_yaw)
    corr = closest - pos[:2]
    h = float(line_height_m)
    return LineEstimate(
        lateral_offset_m=offset, heading_error_rad=heading,
        start_enu=(float(ends[0, 0]), float(ends[0, 1]), h),
        end_enu=(float(ends[1, 0]), float(ends[1, 1]), h),
        direction_enu=(float(d[0]), float(d[1]), 0.0),
        closest_point_enu=(float(closest[0]), float(closest[1]), h),
        correction_enu=(float(corr[0]), float(corr[1]), 0.0),
        line_yaw_rad=line_yaw, height_m=h, depth_m=float(centre[2] - h))


def _horizontal_distance(p: np.ndarray, line: LineEstimate) -> float:
    a = np.array(line.start_enu[:2])
    d = np.array(line.direction_enu[:2])
    rel = p[:2] - a
    return float(abs(rel[0] * d[1] - rel[1] * d[0]))


def _onto_line(p: np.ndarray, line: LineEstimate) -> np.ndarray:
    """p moved horizontally onto the line (its position along the line kept)."""
    a = np.array(line.start_enu[:2])
    d = np.array(line.direction_enu[:2])
    q = a + d * float((p[:2] - a) @ d)
    return np.array([q[0], q[1], p[2]])


def object_geometry(obj: DetectedObject, camera: CameraModel, pos_enu: np.ndarray,
                    q_wxyz: np.ndarray, *, line: LineEstimate | None = None,
                    line_height_m: float = DEFAULT_LINE_HEIGHT_M, ground_z_m: float = 0.0,
                    max_line_distance_m: float = 0.15) -> ObjectEstimate | None:
    """3D position and size of a detected object.

    On the line (the image test said so): back-projected onto the conductor's plane,
    and kept on the line only if within ``max_line_distance_m`` + half its size of the
    3D line (when ``line`` is given); then placed on that line (it hangs on the wire,
    which the vision locates to millimetres; a lopsided nest or a bag's shading moves
    its box centre sideways by centimetres). Off the line: onto the ground plane raised by
    half its size (a lying object's centre). Size = its larger image extent (along or
    across the line) times depth over focal length.
    """
    pos = np.asarray(pos_enu, dtype=float).reshape(3)
    q = np.asarray(q_wxyz, dtype=float)
    centre, r_wc = camera_pose_enu(pos, q, camera)
    px = np.array([[obj.centre_px[0], obj.centre_px[1]]])
    extent_px = max(obj.along_px, obj.across_px)
    f = camera.focal_px

    def on_plane(z: float) -> tuple[np.ndarray, float] | None:
        p = back_project_from_pose(px, centre, r_wc, camera, z)[0]  # the pose computed once
        if not np.isfinite(p).all():
            return None
        depth = float((p - centre) @ r_wc[:, 2])  # along the optical axis
        return p, extent_px * depth / f

    if obj.on_line:
        got = on_plane(line_height_m)
        if got is None:
            return None
        p, size = got
        dist = _horizontal_distance(p, line) if line is not None else None
        on = dist is None or dist <= max_line_distance_m + 0.5 * size
        if on:
            if line is not None:
                p = _onto_line(p, line)
            return ObjectEstimate(position_enu=(float(p[0]), float(p[1]), float(p[2])),
                                  size_m=size, on_line=True, distance_to_line_m=dist,
                                  plane_z_m=line_height_m, confidence=obj.confidence,
                                  clipped=obj.clipped)
    # On the ground: the centre of a lying object is half its size above the ground.
    z = ground_z_m
    got = on_plane(z)
    for _ in range(3):
        if got is None:
            return None
        z = ground_z_m + 0.5 * got[1]
        got = on_plane(z)
    if got is None:
        return None
    p, size = got
    dist = _horizontal_distance(p, line) if line is not None else None
    return ObjectEstimate(position_enu=(float(p[0]), float(p[1]), float(p[2])), size_m=size,
                          on_line=False, distance_to_line_m=dist, plane_z_m=z,
                          confidence=obj.confidence, clipped=obj.clipped)
