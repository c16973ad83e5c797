"""Pinhole camera model: projection, back-projection, mount, and the inspection view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from missions.camera import (
    CameraModel,
    back_project_to_plane,
    camera_pose_enu,
    camera_q_wxyz,
    mount_q_tilted_forward,
    pixel_ray_enu,
    project_points,
    vehicle_pose_from_camera_pose,
)
from missions.frames import quat_from_euler, quat_to_rotmat
from missions.world import load_world, world_path
from sitl.render import Renderer

CAM = CameraModel()
LEVEL_NORTH = quat_from_euler(0.0, 0.0, math.pi / 2)  # yaw 90 deg ENU: facing +y


def test_intrinsics_follow_the_field_of_view() -> None:
    k = CAM.intrinsics()
    f = 160.0 / math.tan(math.radians(35.0))
    assert k == pytest.approx(np.array([[f, 0, 159.5], [0, f, 119.5], [0, 0, 1]]))
    assert CAM.vfov_deg == pytest.approx(2 * math.degrees(math.atan(120.0 / f)))


def test_known_points_land_on_expected_pixels() -> None:
    # Level, yaw 0 (nose East), camera 2 m above the ground: the image top is East
    # (the front) and the image right is South (the vehicle's right).
    pos, q = np.array([0.0, 0.0, 2.0]), quat_from_euler(0.0, 0.0, 0.0)
    f = CAM.focal_px
    pts = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.5, 0.0]])
    px, in_front = project_points(pts, pos, q, CAM)
    assert in_front.all()
    assert px[0] == pytest.approx([159.5, 119.5])
    assert px[1] == pytest.approx([159.5, 119.5 - 0.25 * f])  # ahead: up in the image
    assert px[2] == pytest.approx([159.5 + 0.25 * f, 119.5])  # to the right
    assert px[3] == pytest.approx([159.5 - 0.25 * f, 119.5])  # to the left


def test_points_behind_the_camera_are_not_in_front() -> None:
    px, in_front = project_points(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 1.0]]),
                                  np.array([0.0, 0.0, 2.0]), LEVEL_NORTH, CAM)
    assert list(in_front) == [False, True]
    assert np.isnan(px[0]).all() and np.isfinite(px[1]).all()


POSES = [
    (np.array([1.2, 0.75, 1.5]), LEVEL_NORTH, CAM),
    (np.array([0.3, -2.0, 4.0]), quat_from_euler(0.2, -0.15, 2.5), CAM),
    (np.array([5.0, 1.0, 0.7]), quat_from_euler(-0.3, 0.25, -1.0),
     CameraModel(mount_offset_m=(0.05, -0.02, -0.08))),
    (np.array([1.0, 1.0, 2.0]), quat_from_euler(0.05, 0.1, 0.3),
     CameraModel(width_px=640, height_px=480, hfov_deg=90.0,
                 mount_q_wxyz=mount_q_tilted_forward(math.radians(30.0)))),
]


@pytest.mark.parametrize(("pos", "q", "cam"), POSES)
def test_back_projection_inverts_projection(pos: np.ndarray, q: np.ndarray,
                                            cam: CameraModel) -> None:
    rng = np.random.default_rng(7)
    pixels = rng.uniform([0, 0], [cam.width_px - 1, cam.height_px - 1], size=(50, 2))
    for plane_z in (0.0, 0.6):
        pts = back_project_to_plane(pixels, pos, q, cam, plane_z)
        ok = np.isfinite(pts[:, 0])
        assert ok.sum() > 25
        assert pts[ok, 2] == pytest.approx(plane_z)
        again, in_front = project_points(pts[ok], pos, q, cam)
        assert in_front.all()
        assert again == pytest.approx(pixels[ok], abs=1e-6)


def test_ray_through_principal_point_is_the_optical_axis() -> None:
    q = quat_from_euler(0.1, -0.2, 0.7)
    centre, d = pixel_ray_enu(np.array([[159.5, 119.5]]), np.zeros(3), q, CAM)
    axis = quat_to_rotmat(q) @ CAM.mount_rotmat() @ np.array([0.0, 0.0, 1.0])
    assert d[0] == pytest.approx(axis)
    assert np.linalg.norm(d[0]) == pytest.approx(1.0)
    assert centre == pytest.approx(np.zeros(3))


def test_rays_pointing_up_do_not_meet_the_ground() -> None:
    q = quat_from_euler(0.0, -math.radians(80.0), 0.0)  # nose up 80 deg: sees the sky
    pts = back_project_to_plane(np.array([[159.5, 0.0]]), np.array([0, 0, 1.0]), q, CAM, 0.0)
    assert np.isnan(pts).all()


def test_default_mount_looks_down_with_image_top_forward() -> None:
    r = CAM.mount_rotmat()
    assert r @ np.array([0, 0, 1.0]) == pytest.approx([0, 0, -1.0])  # optical axis down
    assert r @ np.array([0, -1.0, 0]) == pytest.approx([1.0, 0, 0])  # image up = front
    assert r @ np.array([1.0, 0, 0]) == pytest.approx([0, -1.0, 0])  # image right = right


def test_camera_pose_round_trip_with_offset() -> None:
    cam = CameraModel(mount_offset_m=(0.1, 0.0, -0.05),
                      mount_q_wxyz=mount_q_tilted_forward(0.4))
    pos, q = np.array([1.0, 2.0, 3.0]), quat_from_euler(0.1, 0.2, 0.3)
    centre, r_wc = camera_pose_enu(pos, q, cam)
    assert quat_to_rotmat(camera_q_wxyz(q, cam)) == pytest.approx(r_wc)
    p2, q2 = vehicle_pose_from_camera_pose(centre, camera_q_wxyz(q, cam), cam)
    assert p2 == pytest.approx(pos)
    assert abs(float(np.dot(q2, q))) == pytest.approx(1.0)


@pytest.mark.parametrize("kwargs", [{"hfov_deg": 0.0}, {"hfov_deg": float("nan")},
                                    {"width_px": 1}, {"fps": 0.0},
                                    {"mount_q_wxyz": (1.0, 1.0, 0.0, 0.0)}])
def test_invalid_camera_is_rejected(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        CameraModel(**kwargs)


# --- the inspection view of Scenario 1 ----------------------------------------------------

WORLD1 = load_world(world_path("scenario1"))


def _line_column_and_angle(pos: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    c = WORLD1.conductors[0]
    px, _ = project_points(np.array([c.start_m, c.end_m]), pos, q, CAM)
    (u0, v0), (u1, v1) = px
    u_mid = u0 + (119.5 - v0) * (u1 - u0) / (v1 - v0)  # column at the central row
    return u_mid, math.atan2(v1 - v0, u1 - u0) % math.pi


@pytest.mark.parametrize(("dx_m", "dyaw_deg"), [(0.0, 0.0), (0.1, 0.0), (-0.2, 0.0),
                                                (0.0, 10.0), (0.05, -20.0)])
def test_inspection_pose_conductor_column_and_angle(dx_m: float, dyaw_deg: float) -> None:
    # Vehicle at (1.2 + dx, 0.75, 1.5), level, yaw 90 + dyaw deg; the conductor runs
    # along +y at x = 1.2, 0.9 m below the camera. Analytically: the line passes the
    # image centre row at u = cx - f·dx/(0.9·cos(dyaw)) (it is west of the camera,
    # and image right is east when facing north), and its image angle equals the yaw
    # (mod 180 deg): for a level camera, a world line along +y makes the angle psi.
    yaw = math.radians(90.0 + dyaw_deg)
    pos, q = np.array([1.2 + dx_m, 0.75, 1.5]), quat_from_euler(0.0, 0.0, yaw)
    u, angle = _line_column_and_angle(pos, q)
    f = CAM.focal_px
    assert u == pytest.approx(159.5 - f * dx_m / (0.9 * math.cos(math.radians(dyaw_deg))))
    assert angle == pytest.approx(yaw % math.pi)
    # The renderer's ground truth says the same.
    truth = Renderer(WORLD1, CAM).render(pos, q, frame_id=0).truth
    assert truth is not None
    ct = truth.conductors[0]
    assert ct.visible and ct.angle_rad == pytest.approx(yaw % math.pi)
    (u0, v0), (u1, v1) = ct.p0_px, ct.p1_px
    assert u0 + (119.5 - v0) * (u1 - u0) / (v1 - v0) == pytest.approx(u)
    assert ct.width_px == pytest.approx(f * 0.02 / 0.9)


def test_object_boxes_match_projection_of_3d_extent() -> None:
    world = load_world(world_path("scenario2"))
    renderer = Renderer(world, CAM)
    obj = world.objects[0]
    half = 0.5 * obj.size_m
    corners = np.array([[obj.position_m[0] + sx * half, obj.position_m[1] + sy * half,
                         obj.position_m[2] + sz * half]
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    poses = [(np.array([1.2, 0.9, 1.5]), LEVEL_NORTH),
             (np.array([1.3, 0.6, 1.4]), quat_from_euler(0.1, -0.05, 1.9)),
             (np.array([1.2, 0.5, 1.5]), LEVEL_NORTH)]  # box clipped by the image top
    for pos, q in poses:
        truth = renderer.render(pos, q, frame_id=0).truth
        assert truth is not None
        ot = truth.objects[0]
        px, in_front = project_points(corners, pos, q, CAM)
        assert in_front.all()
        lo, hi = px.min(axis=0), px.max(axis=0)
        assert ot.visible
        expected = (max(lo[0], -0.5), max(lo[1], -0.5), min(hi[0], 319.5), min(hi[1], 239.5))
        assert ot.bbox_px == pytest.approx(expected)
        centre, _ = project_points(np.array([obj.position_m]), pos, q, CAM)
        assert ot.centre_px == pytest.approx(tuple(centre[0]))
        assert ot.fully_in_image == bool(lo.min() >= -0.5 and hi[0] <= 319.5
                                         and hi[1] <= 239.5)
    assert not ot.fully_in_image  # the last pose clips the box at the image top
    # Out of view: behind the vehicle's field of view, the box is not visible.
    far = renderer.render(np.array([1.2, -1.0, 1.5]), LEVEL_NORTH, frame_id=0).truth
    assert far is not None and not far.objects[0].visible
