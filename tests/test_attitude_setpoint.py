"""Thrust and attitude from a commanded acceleration, and back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.attitude_setpoint import (
    acceleration_from_attitude,
    normalized_thrust,
    thrust_and_attitude,
)
from companion.control_law import saturate_acceleration
from missions.frames import (
    STANDARD_GRAVITY_M_S2,
    quat_from_euler,
    quat_to_euler,
    quat_to_rotmat,
    rotation_from_thrust_axis_and_yaw,
    wrap_pi,
)

G = STANDARD_GRAVITY_M_S2
MASS = 1.5


def _random_feasible(rng: np.random.Generator, n: int, max_tilt_rad: float) -> np.ndarray:
    """Accelerations whose specific thrust points up within max_tilt_rad."""
    out = []
    while len(out) < n:
        u = rng.uniform(-8.0, 8.0, 3)
        f = u + np.array([0.0, 0.0, G])
        if f[2] > 0.5 and math.atan2(math.hypot(f[0], f[1]), f[2]) < max_tilt_rad:
            out.append(u)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_extraction_inverts_the_dynamics_and_respects_yaw(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for u in _random_feasible(rng, 100, math.radians(70.0)):
        yaw = rng.uniform(-math.pi, math.pi)
        sp = thrust_and_attitude(u, yaw, mass_kg=MASS, g=G)
        np.testing.assert_allclose(
            acceleration_from_attitude(sp.thrust_n, sp.q_wxyz, mass_kg=MASS, g=G), u,
            atol=1e-12,
        )
        assert sp.thrust_n == pytest.approx(MASS * np.linalg.norm(u + np.array([0.0, 0.0, G])))
        assert np.linalg.norm(sp.q_wxyz) == pytest.approx(1.0)
        roll, pitch, yaw_out = quat_to_euler(sp.q_wxyz)
        assert wrap_pi(yaw_out - yaw) == pytest.approx(0.0, abs=1e-9)
        assert (sp.roll_rad, sp.pitch_rad, sp.yaw_rad) == pytest.approx((roll, pitch, yaw_out))
        # Rebuilding the quaternion from the reported angles gives the same attitude.
        np.testing.assert_allclose(
            quat_to_rotmat(quat_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad)),
            quat_to_rotmat(sp.q_wxyz), atol=1e-9,
        )


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0, math.pi])
def test_hover_is_level_at_the_requested_yaw(yaw: float) -> None:
    sp = thrust_and_attitude(np.zeros(3), yaw, mass_kg=MASS, g=G)
    assert sp.thrust_n == pytest.approx(MASS * G)
    assert sp.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert sp.pitch_rad == pytest.approx(0.0, abs=1e-12)
    level = quat_to_rotmat(quat_from_euler(0.0, 0.0, yaw))
    np.testing.assert_allclose(quat_to_rotmat(sp.q_wxyz), level, atol=1e-12)


@pytest.mark.parametrize("a", [0.5, 2.0, -3.0])
def test_tilt_directions_in_flu_enu(a: float) -> None:
    # Nose East: accelerating East pitches the nose down (+pitch about FLU y = left).
    east = thrust_and_attitude(np.array([a, 0.0, 0.0]), 0.0, mass_kg=MASS, g=G)
    assert east.pitch_rad == pytest.approx(math.atan2(a, G))
    assert east.roll_rad == pytest.approx(0.0, abs=1e-12)
    # Accelerating North (to the left of an East-facing nose) rolls left side down.
    north = thrust_and_attitude(np.array([0.0, a, 0.0]), 0.0, mass_kg=MASS, g=G)
    assert north.roll_rad == pytest.approx(-math.atan2(a, G))
    assert north.pitch_rad == pytest.approx(0.0, abs=1e-12)


def test_free_fall_gives_zero_thrust_level_attitude() -> None:
    sp = thrust_and_attitude(np.array([0.0, 0.0, -G]), 1.0, mass_kg=MASS, g=G)
    assert sp.thrust_n == 0.0
    assert (sp.roll_rad, sp.pitch_rad, sp.yaw_rad) == pytest.approx((0.0, 0.0, 1.0))


@pytest.mark.parametrize("yaw", [0.0, 1.2])
def test_degenerate_and_inverted_thrust_directions(yaw: float) -> None:
    # Body z along the yaw's y_c axis: a 90 degree roll, still a proper rotation.
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    r = rotation_from_thrust_axis_and_yaw(y_c, yaw)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r[:, 2], y_c, atol=1e-12)
    # Inverted: the nose still points at the yaw.
    r = rotation_from_thrust_axis_and_yaw(np.array([0.0, 0.0, -1.0]), yaw)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r[:, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_saturated_command_is_realisable(seed: int) -> None:
    rng = np.random.default_rng(seed)
    tilt = math.radians(35.0)
    for u in rng.normal(0.0, 20.0, (100, 3)):
        u_sat = saturate_acceleration(u, max_tilt_rad=tilt, min_thrust_n=1.0,
                                      max_thrust_n=30.0, mass_kg=MASS, g=G)
        sp = thrust_and_attitude(u_sat, 0.3, mass_kg=MASS, g=G)
        assert 1.0 - 1e-9 <= sp.thrust_n <= 30.0 + 1e-9
        z_b = quat_to_rotmat(sp.q_wxyz)[:, 2]
        assert math.acos(min(1.0, z_b[2])) <= tilt + 1e-9
        np.testing.assert_allclose(
            acceleration_from_attitude(sp.thrust_n, sp.q_wxyz, mass_kg=MASS, g=G), u_sat,
            atol=1e-12,
        )


@pytest.mark.parametrize(
    ("thrust_n", "hover", "expected"),
    [(MASS * G, 0.5, 0.5), (MASS * G, 0.35, 0.35), (0.5 * MASS * G, 0.4, 0.2),
     (3.0 * MASS * G, 0.5, 1.0), (0.0, 0.5, 0.0), (-1.0, 0.5, 0.0)],
)
def test_normalized_thrust(thrust_n: float, hover: float, expected: float) -> None:
    assert normalized_thrust(thrust_n, mass_kg=MASS, hover_thrust=hover, g=G) == pytest.approx(
        expected)


@pytest.mark.parametrize("hover", [0.0, 1.5, math.nan])
def test_normalized_thrust_rejects_bad_hover(hover: float) -> None:
    with pytest.raises(ValueError, match="hover_thrust"):
        normalized_thrust(10.0, mass_kg=MASS, hover_thrust=hover)


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(ValueError):
        thrust_and_attitude(np.array([0.0, math.nan, 0.0]), 0.0, mass_kg=MASS)
    with pytest.raises(ValueError):
        thrust_and_attitude(np.zeros(3), 0.0, mass_kg=0.0)
    with pytest.raises(ValueError):
        acceleration_from_attitude(10.0, np.array([1.0, 0.0, 0.0]), mass_kg=MASS)
