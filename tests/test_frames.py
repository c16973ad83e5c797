"""Frames, rotations and geodesy of missions/frames.py."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from missions.frames import (
    DEFAULT_ORIGIN,
    ENU_TO_NED,
    FLU_TO_FRD,
    GeodeticOrigin,
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    ned_to_enu,
    quat_conjugate,
    quat_enu_flu_to_ned_frd,
    quat_from_axis_angle,
    quat_from_euler,
    quat_multiply,
    quat_ned_frd_to_enu_flu,
    quat_to_euler,
    quat_to_rotmat,
    rotmat_to_quat,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

ANGLES = [-3.0, -2.2, -1.3, -0.4, 0.0, 0.35, 1.1, 2.0, 2.9]
PITCHES = [-1.4, -0.8, -0.2, 0.0, 0.3, 0.9, 1.45]
EULERS = list(itertools.product(ANGLES[::2], PITCHES, ANGLES[1::2]))  # roll, pitch, yaw
WGS84_A = 6378137.0
WGS84_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


def same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    return bool(np.allclose(q1, q2, atol=1e-12) or np.allclose(q1, -q2, atol=1e-12))


# --- vectors -----------------------------------------------------------------------


def test_enu_to_ned_known_vector() -> None:
    np.testing.assert_array_equal(enu_to_ned(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(ned_to_enu(np.array([2.0, 1.0, -3.0])), [1.0, 2.0, 3.0])


def test_enu_ned_arrays_round_trip() -> None:
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(enu_to_ned(v), v @ ENU_TO_NED.T)


def test_flu_frd_known_vector_and_inverse() -> None:
    np.testing.assert_array_equal(flu_to_frd(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, -3.0])
    v = np.array([0.3, -0.7, 9.81])
    np.testing.assert_array_equal(frd_to_flu(flu_to_frd(v)), v)
    np.testing.assert_array_equal(flu_to_frd(v), FLU_TO_FRD @ v)


def test_north_is_north_in_both_frames() -> None:
    north_enu = np.array([0.0, 1.0, 0.0])
    np.testing.assert_array_equal(enu_to_ned(north_enu), [1.0, 0.0, 0.0])
    up_enu = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(enu_to_ned(up_enu), [0.0, 0.0, -1.0])


# --- quaternions -------------------------------------------------------------------


@pytest.mark.parametrize(("roll", "pitch", "yaw"), EULERS)
def test_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = quat_from_euler(roll, pitch, yaw)
    assert math.isclose(float(np.linalg.norm(q)), 1.0, abs_tol=1e-12)
    r2, p2, y2 = quat_to_euler(q)
    assert r2 == pytest.approx(roll, abs=1e-9)
    assert p2 == pytest.approx(pitch, abs=1e-9)
    assert y2 == pytest.approx(yaw, abs=1e-9)


@pytest.mark.parametrize(("roll", "pitch", "yaw"), EULERS)
def test_rotmat_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = quat_from_euler(roll, pitch, yaw)
    r = quat_to_rotmat(q)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    q2 = rotmat_to_quat(r)
    assert q2[0] >= 0.0
    assert same_rotation(q, q2)


@pytest.mark.parametrize(("roll", "pitch", "yaw"), EULERS)
def test_euler_is_intrinsic_zyx(roll: float, pitch: float, yaw: float) -> None:
    qz = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
    qy = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), pitch)
    qx = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), roll)
    composed = quat_multiply(qz, quat_multiply(qy, qx))
    assert same_rotation(composed, quat_from_euler(roll, pitch, yaw))


@pytest.mark.parametrize(("roll", "pitch", "yaw"), EULERS[::3])
def test_rotmat_of_product_and_conjugate(roll: float, pitch: float, yaw: float) -> None:
    a = quat_from_euler(roll, pitch, yaw)
    b = quat_from_euler(0.2 * yaw, -0.5 * pitch, roll)
    np.testing.assert_allclose(quat_to_rotmat(quat_multiply(a, b)),
                               quat_to_rotmat(a) @ quat_to_rotmat(b), atol=1e-12)
    np.testing.assert_allclose(quat_to_rotmat(quat_conjugate(a)), quat_to_rotmat(a).T,
                               atol=1e-12)


def test_rotmat_to_quat_near_180_degrees() -> None:
    # Shepperd's method branches on the largest diagonal term: exercise each.
    for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.5]):
        q = quat_from_axis_angle(np.array(axis), math.pi - 1e-3)
        assert same_rotation(rotmat_to_quat(quat_to_rotmat(q)), q)


def test_rotation_maps_body_to_world() -> None:
    q = quat_from_euler(0.0, 0.0, 0.5 * math.pi)  # yaw 90 deg: forward points North
    np.testing.assert_allclose(quat_to_rotmat(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                               atol=1e-12)


# --- ENU/FLU <-> NED/FRD attitude -----------------------------------------------------


def test_facing_north_has_ned_yaw_zero() -> None:
    q_ned = quat_enu_flu_to_ned_frd(quat_from_euler(0.0, 0.0, 0.5 * math.pi))
    roll, pitch, yaw = quat_to_euler(q_ned)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(0.0, abs=1e-12)


def test_facing_east_has_ned_yaw_half_pi() -> None:
    q_ned = quat_enu_flu_to_ned_frd(quat_from_euler(0.0, 0.0, 0.0))
    assert quat_to_euler(q_ned)[2] == pytest.approx(0.5 * math.pi, abs=1e-12)
    assert yaw_enu_to_ned(0.0) == pytest.approx(0.5 * math.pi)


@pytest.mark.parametrize("tilt", [0.1, 0.3, 0.7, 1.2])
def test_pitch_up_stays_pitch_up(tilt: float) -> None:
    # A right-handed rotation about FLU's left axis is nose-down, so nose-up is a
    # negative FLU pitch; about FRD's right axis it is a positive one.
    q_enu = quat_from_euler(0.0, -tilt, 0.3)
    nose_enu = quat_to_rotmat(q_enu) @ [1.0, 0.0, 0.0]
    assert nose_enu[2] > 0.0  # nose up in ENU
    q_ned = quat_enu_flu_to_ned_frd(q_enu)
    nose_ned = quat_to_rotmat(q_ned) @ [1.0, 0.0, 0.0]
    assert nose_ned[2] < 0.0  # and up (negative down) in NED
    np.testing.assert_allclose(nose_ned, enu_to_ned(nose_enu), atol=1e-12)
    assert quat_to_euler(q_ned)[1] == pytest.approx(tilt, abs=1e-12)


@pytest.mark.parametrize("roll", [0.2, 0.6, 1.3])
def test_roll_right_keeps_its_sign(roll: float) -> None:
    # Unlike pitch, roll keeps its sign: a positive roll lowers the right side in FLU
    # (left goes up) and in FRD (right goes down).
    q_enu = quat_from_euler(roll, 0.0, 0.0)
    right_enu = quat_to_rotmat(q_enu) @ [0.0, -1.0, 0.0]
    assert right_enu[2] < 0.0
    q_ned = quat_enu_flu_to_ned_frd(q_enu)
    assert quat_to_euler(q_ned)[0] == pytest.approx(roll, abs=1e-12)


@pytest.mark.parametrize(("roll", "pitch", "yaw"), EULERS)
def test_attitude_conversion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q_enu = quat_from_euler(roll, pitch, yaw)
    q_ned = quat_enu_flu_to_ned_frd(q_enu)
    assert same_rotation(quat_ned_frd_to_enu_flu(q_ned), q_enu)
    # The same body vector, seen in both conventions, is the same physical vector.
    v_flu = np.array([0.3, -1.2, 2.5])
    np.testing.assert_allclose(quat_to_rotmat(q_ned) @ flu_to_frd(v_flu),
                               enu_to_ned(quat_to_rotmat(q_enu) @ v_flu), atol=1e-12)


@pytest.mark.parametrize(("roll", "pitch", "yaw"), [e for e in EULERS if abs(e[1]) < 1.4])
def test_yaw_conversion_matches_quaternion_conversion(roll: float, pitch: float,
                                                      yaw: float) -> None:
    # (yaw is ill-conditioned near gimbal lock, hence the pitch filter)
    q_ned = quat_enu_flu_to_ned_frd(quat_from_euler(roll, pitch, yaw))
    yaw_ned = quat_to_euler(q_ned)[2]
    assert wrap_pi(yaw_ned - yaw_enu_to_ned(yaw)) == pytest.approx(0.0, abs=1e-9)
    assert wrap_pi(yaw_ned_to_enu(yaw_ned) - yaw) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("angle", [*ANGLES, math.pi, -math.pi, 7.0, -9.5])
def test_wrap_pi(angle: float) -> None:
    wrapped = wrap_pi(angle)
    assert -math.pi <= wrapped < math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle))
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-12)


# --- geodesy -------------------------------------------------------------------------


@pytest.mark.parametrize("enu", [(0.0, 0.0, 0.0), (1.2, 1.5, 1.5), (-350.0, 820.0, -12.0),
                                 (5000.0, -4000.0, 300.0)])
@pytest.mark.parametrize("origin", [DEFAULT_ORIGIN, GeodeticOrigin(-33.9, 151.2, 40.0),
                                    GeodeticOrigin(78.2, -15.6, 0.0)])
def test_geodetic_round_trip_below_1_mm(origin: GeodeticOrigin,
                                        enu: tuple[float, float, float]) -> None:
    lat, lon, alt = origin.enu_to_geodetic(np.array(enu))
    back = origin.geodetic_to_enu(lat, lon, alt)
    assert float(np.linalg.norm(back - np.array(enu))) < 1e-3


@pytest.mark.parametrize("origin", [DEFAULT_ORIGIN, GeodeticOrigin(0.0, 0.0, 0.0),
                                    GeodeticOrigin(60.0, 25.0, 100.0)])
def test_one_metre_east_moves_longitude(origin: GeodeticOrigin) -> None:
    lat, lon, _ = origin.enu_to_geodetic(np.array([1.0, 0.0, 0.0]))
    phi = math.radians(origin.lat_deg)
    prime_vertical_m = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    expected_deg = math.degrees(1.0 / ((prime_vertical_m + origin.alt_m) * math.cos(phi)))
    assert lon - origin.lon_deg == pytest.approx(expected_deg, rel=1e-6)
    assert abs(lat - origin.lat_deg) < 1e-9


def test_origin_itself_maps_to_zero() -> None:
    np.testing.assert_allclose(
        DEFAULT_ORIGIN.geodetic_to_enu(DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg,
                                       DEFAULT_ORIGIN.alt_m), [0.0, 0.0, 0.0], atol=1e-9)


def test_origin_parse_and_checks() -> None:
    assert GeodeticOrigin.parse("47.397742,8.545594,488") == DEFAULT_ORIGIN
    with pytest.raises(ValueError, match="lat,lon,alt"):
        GeodeticOrigin.parse("47.3,8.5")
    with pytest.raises(ValueError, match="out of range"):
        GeodeticOrigin(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        GeodeticOrigin(0.0, 0.0, float("nan"))
