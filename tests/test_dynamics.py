"""The paper's rigid-body model, mixer and ground contact, as pure functions."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from missions.frames import quat_from_euler, quat_to_euler
from sitl.dynamics import (
    ALLOCATION_UNIT,
    ALLOCATION_UNIT_INV,
    I_POS,
    I_QUAT,
    I_RATE,
    I_ROTOR,
    I_VEL,
    ROTOR_ARM_FLU,
    ROTOR_SPIN_CCW,
    VehicleParams,
    _scale_into_box,
    apply_ground_contact,
    initial_state,
    mix,
    mixer_matrix,
    rk4_step,
    state_derivative,
    thrust_torque,
)

PARAMS = VehicleParams.default()
P = PARAMS.as_array()
NO_WIND = np.zeros(3)
FULL = np.ones(4)


def without_drag(params: VehicleParams) -> VehicleParams:
    return dataclasses.replace(params, drag_lin_n_s_m=0.0, drag_quad_n_s2_m2=0.0,
                               drag_rot_n_m_s=0.0)


def test_table1_parameters() -> None:
    assert PARAMS.mass_kg == 1.5
    assert PARAMS.arm_length_m == 0.1
    assert PARAMS.inertia_kg_m2 == (0.03, 0.03, 0.05)


def test_hover_equilibrium() -> None:
    """At the hover rotor speed, thrust equals weight and nothing accelerates."""
    x = initial_state((0.0, 0.0, 5.0))
    w_hover = PARAMS.hover_rotor_rad_s
    x[I_ROTOR:I_ROTOR + 4] = w_hover
    ft = thrust_torque(x[I_ROTOR:I_ROTOR + 4], FULL, P)
    assert ft[0] == pytest.approx(PARAMS.mass_kg * PARAMS.gravity_m_s2, rel=1e-12)
    assert np.allclose(ft[1:], 0.0)
    dx = state_derivative(x, np.full(4, w_hover), NO_WIND, FULL, P)
    assert np.allclose(dx, 0.0, atol=1e-12)
    assert 550 < w_hover < 750  # a realistic hover speed for a 1.5 kg quad (rad/s)


def test_free_fall_follows_gravity() -> None:
    p = without_drag(PARAMS).as_array()
    x = initial_state((0.0, 0.0, 100.0))
    for _ in range(1000):
        x = rk4_step(x, np.zeros(4), NO_WIND, FULL, p, 1e-3)
    g = PARAMS.gravity_m_s2
    assert x[I_POS + 2] == pytest.approx(100.0 - 0.5 * g, abs=1e-9)
    assert x[I_VEL + 2] == pytest.approx(-g, abs=1e-9)


def test_drag_opposes_air_relative_velocity() -> None:
    x = initial_state((0.0, 0.0, 10.0))
    x[I_VEL] = 2.0
    dx = state_derivative(x, np.zeros(4), np.array([2.0, 0.0, 0.0]), FULL, P)
    assert dx[I_VEL] == pytest.approx(0.0)  # moving with the wind: no drag
    dx = state_derivative(x, np.zeros(4), NO_WIND, FULL, P)
    assert dx[I_VEL] < 0.0


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_torque_to_angular_acceleration_through_inertia(axis: int) -> None:
    """ω̇ = J⁻¹ τ from rest, for rotor speeds that make a pure torque about one axis."""
    p = without_drag(PARAMS).as_array()
    torque = np.zeros(3)
    torque[axis] = 0.05 if axis < 2 else 0.01
    cmd = mix(PARAMS.mass_kg * PARAMS.gravity_m_s2, torque, p)
    x = initial_state((0.0, 0.0, 10.0))
    x[I_ROTOR:I_ROTOR + 4] = cmd
    produced = thrust_torque(cmd, FULL, p)
    assert np.allclose(produced[1:], torque, atol=1e-12)
    dx = state_derivative(x, cmd, NO_WIND, FULL, p)
    expected = torque / np.array(PARAMS.inertia_kg_m2)
    assert np.allclose(dx[I_RATE:I_RATE + 3], expected, rtol=1e-9, atol=1e-12)


def test_gyroscopic_coupling() -> None:
    """With ω about x and y, J ω̇ = −ω × J ω drives z (Jxx = Jyy makes it zero) ."""
    p = without_drag(PARAMS).as_array()
    x = initial_state((0.0, 0.0, 10.0))
    x[I_RATE:I_RATE + 3] = [1.0, 0.0, 2.0]
    dx = state_derivative(x, np.zeros(4), NO_WIND, FULL, p)
    jxx, jyy, jzz = PARAMS.inertia_kg_m2
    # ω̇_y = −(ω_z ω_x (Jxx − Jzz)) / Jyy
    assert dx[I_RATE + 1] == pytest.approx(-(2.0 * 1.0 * (jxx - jzz)) / jyy)


def test_quaternion_norm_is_kept() -> None:
    x = initial_state((0.0, 0.0, 50.0))
    x[I_RATE:I_RATE + 3] = [3.0, -2.0, 5.0]
    for _ in range(5000):
        x = rk4_step(x, np.zeros(4), NO_WIND, FULL, P, 1e-3)
    assert np.linalg.norm(x[I_QUAT:I_QUAT + 4]) == pytest.approx(1.0, abs=1e-12)


def test_motor_lag_is_first_order() -> None:
    x = initial_state((0.0, 0.0, 50.0))
    cmd = np.full(4, 800.0)
    tau = PARAMS.motor_tau_s
    steps = round(tau / 1e-4)
    for _ in range(steps):
        x = rk4_step(x, cmd, NO_WIND, FULL, P, 1e-4)
    # after one time constant: 1 - 1/e of the step
    assert x[I_ROTOR] == pytest.approx(800.0 * (1 - math.exp(-1)), rel=1e-3)


def test_rotor_commands_are_clamped_to_the_limits() -> None:
    x = initial_state((0.0, 0.0, 50.0))
    dx = state_derivative(x, np.full(4, 1e6), NO_WIND, FULL, P)
    assert dx[I_ROTOR] == pytest.approx(PARAMS.rotor_max_rad_s / PARAMS.motor_tau_s)


def test_motor_efficiency_fault_reduces_that_rotor() -> None:
    rotors = np.full(4, 700.0)
    eff = np.array([0.5, 1.0, 1.0, 1.0])
    ft = thrust_torque(rotors, eff, P)
    assert ft[0] == pytest.approx(3.5 * PARAMS.kf_n_s2 * 700.0**2)
    assert ft[2] < 0.0  # rotor 1 (rear, -x) weaker: nose-up pitch torque lost


class TestMixer:
    @pytest.mark.parametrize("torque", [(0.0, 0.0, 0.0), (0.05, -0.03, 0.01),
                                        (-0.1, 0.1, -0.02), (0.0, 0.0, 0.05)])
    def test_inverse_of_the_paper_matrix(self, torque: tuple[float, float, float]) -> None:
        thrust = 16.0
        cmd = mix(thrust, np.array(torque), P)
        produced = thrust_torque(cmd, FULL, P)
        assert produced[0] == pytest.approx(thrust, rel=1e-9)
        assert np.allclose(produced[1:], torque, atol=1e-9)

    def test_matrix_is_the_papers(self) -> None:
        m = PARAMS.mixer_matrix()
        kf, km, arm = PARAMS.kf_n_s2, PARAMS.km_n_m_s2, PARAMS.arm_length_m
        expected = np.array([[kf, kf, kf, kf], [0, -kf * arm, 0, kf * arm],
                             [kf * arm, 0, -kf * arm, 0], [-km, km, -km, km]])
        assert np.allclose(m, expected)
        w = np.array([600.0, 650.0, 700.0, 750.0])
        assert np.allclose(m @ w**2, thrust_torque(w, FULL, P))

    def test_saturation_keeps_thrust(self) -> None:
        """An impossible roll torque is scaled down; the thrust is delivered exactly."""
        thrust = 20.0
        cmd = mix(thrust, np.array([5.0, 0.0, 0.0]), P)
        produced = thrust_torque(cmd, FULL, P)
        assert produced[0] == pytest.approx(thrust, rel=1e-9)
        assert 0.0 < produced[1] < 5.0
        assert np.all(cmd <= PARAMS.rotor_max_rad_s + 1e-9)
        assert np.all(cmd >= PARAMS.rotor_min_rad_s - 1e-9)

    def test_roll_pitch_before_yaw(self) -> None:
        """When the margin runs out, yaw torque gives way before roll and pitch do."""
        thrust = 35.0  # close to full thrust: little margin
        wanted = np.array([0.05, 0.05, 0.2])
        produced = thrust_torque(mix(thrust, wanted, P), FULL, P)
        assert np.allclose(produced[1:3], wanted[:2], rtol=1e-6)
        assert abs(produced[3]) < wanted[2]

    def test_thrust_is_clamped_to_what_rotors_give(self) -> None:
        produced = thrust_torque(mix(1e3, np.zeros(3), P), FULL, P)
        assert produced[0] == pytest.approx(PARAMS.max_thrust_n)


class TestGroundContact:
    def test_never_sinks_and_knows_it_is_landed(self) -> None:
        x = initial_state((0.0, 0.0, 0.5))
        contact = False
        for _ in range(2000):
            x = rk4_step(x, np.zeros(4), NO_WIND, FULL, P, 1e-3)
            contact = apply_ground_contact(x, 0.3)  # a 0.3 m pad
            assert x[I_POS + 2] >= 0.3
        assert contact
        assert x[I_POS + 2] == 0.3
        assert np.allclose(x[I_VEL:I_VEL + 3], 0.0)

    def test_rests_level_keeping_heading(self) -> None:
        x = initial_state((0.0, 0.0, -0.01))
        x[I_QUAT:I_QUAT + 4] = quat_from_euler(0.2, -0.1, 1.0)
        assert apply_ground_contact(x, 0.0)
        roll, pitch, yaw = quat_to_euler(x[I_QUAT:I_QUAT + 4])
        assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
        assert yaw == pytest.approx(1.0)

    def test_lifts_off_when_thrust_exceeds_weight(self) -> None:
        x = initial_state((0.0, 0.0, 0.0))
        cmd = np.full(4, 1.1 * PARAMS.hover_rotor_rad_s)
        x[I_ROTOR:I_ROTOR + 4] = cmd
        for _ in range(500):
            x = rk4_step(x, cmd, NO_WIND, FULL, P, 1e-3)
            contact = apply_ground_contact(x, 0.0)
        assert not contact
        assert x[I_POS + 2] > 0.1


# --- the allocation matrix against the per-rotor formulas it replaced ----------------------


def _old_thrust_torque(s: np.ndarray, kf: float, km: float, arm: float) -> np.ndarray:
    """The per-rotor formulas dynamics.py wrote out by hand before ALLOCATION_UNIT, for
    the rotors' efficiency-scaled ω² ``s``."""
    return np.array([kf * (s[0] + s[1] + s[2] + s[3]), kf * arm * (s[3] - s[1]),
                     kf * arm * (s[0] - s[2]), km * (-s[0] + s[1] - s[2] + s[3])])


def _old_mix(thrust: float, torque: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The hand-written inverse mixer before ALLOCATION_UNIT_INV, in plain Python."""
    kf, km, arm = p[5], p[6], p[1]
    s_lo, s_hi = p[8] ** 2, p[9] ** 2
    base = np.full(4, min(max(thrust / (4.0 * kf), s_lo), s_hi))
    b, c, d = torque[0] / (kf * arm), torque[1] / (kf * arm), torque[2] / km
    for delta in (np.array([0.5 * c, -0.5 * b, -0.5 * c, 0.5 * b]),
                  np.array([-0.25 * d, 0.25 * d, -0.25 * d, 0.25 * d])):
        base = base + _scale_into_box(base, delta, s_lo, s_hi) * delta
    return np.sqrt(np.maximum(base, 0.0))


def test_allocation_rows_are_r_cross_f_and_the_drag_torques() -> None:
    """Derived independently: rotor at l (x, y, 0) pushing kF ω² along body z gives
    τ = r × F; a counter-clockwise rotor's drag torque on the body is -kM ω² about z."""
    for i in range(4):
        r = np.array([*ROTOR_ARM_FLU[i], 0.0])
        torque = np.cross(r, [0.0, 0.0, 1.0])
        assert ALLOCATION_UNIT[0, i] == 1.0
        assert ALLOCATION_UNIT[1:3, i].tolist() == torque[:2].tolist() and torque[2] == 0.0
        assert ALLOCATION_UNIT[3, i] == -ROTOR_SPIN_CCW[i]
    np.testing.assert_array_equal(ALLOCATION_UNIT @ ALLOCATION_UNIT_INV, np.eye(4))
    # a "+" frame: the rotors on the four half-axes, neighbours spinning opposite ways
    assert sorted(map(tuple, np.abs(ROTOR_ARM_FLU).tolist())) == [(0, 1), (0, 1), (1, 0), (1, 0)]
    assert all(ROTOR_SPIN_CCW[i] == -ROTOR_SPIN_CCW[(i + 1) % 4] for i in range(4))


@pytest.mark.parametrize("seed", range(5))
def test_allocation_reproduces_the_per_rotor_formulas(seed: int) -> None:
    """The matrix, the wrench (thrust_torque, derivative_into) and the inverse (mix) give
    the hand-written formulas' values, bit for bit, on random rotors and airframes."""
    rng = np.random.default_rng(seed)
    params = dataclasses.replace(
        PARAMS, kf_n_s2=PARAMS.kf_n_s2 * rng.uniform(0.5, 2.0),
        km_n_m_s2=PARAMS.km_n_m_s2 * rng.uniform(0.5, 2.0),
        arm_length_m=rng.uniform(0.05, 0.5))
    p = params.as_array()
    kf, km, arm = params.kf_n_s2, params.km_n_m_s2, params.arm_length_m
    old_matrix = np.array([[kf, kf, kf, kf], [0, -kf * arm, 0, kf * arm],
                           [kf * arm, 0, -kf * arm, 0], [-km, km, -km, km]])
    np.testing.assert_array_equal(mixer_matrix(kf, km, arm), old_matrix)
    for _ in range(50):
        w = rng.uniform(0.0, params.rotor_max_rad_s, 4)
        eff = rng.uniform(0.5, 1.0, 4)
        old = _old_thrust_torque(eff * w * w, kf, km, arm)
        np.testing.assert_array_equal(thrust_torque(w, eff, p), old)
        # the rigid body's rates see the same wrench (at zero rate, no drag: τ / J;
        # derivative_into squares first, eff (w²), as it always did)
        old = _old_thrust_torque(eff * w**2, kf, km, arm)
        x = initial_state()
        x[I_ROTOR:I_ROTOR + 4] = w
        no_drag = without_drag(params).as_array()
        dx = state_derivative(x, w, NO_WIND, eff, no_drag)
        np.testing.assert_array_equal(dx[I_RATE:I_RATE + 3],
                                      old[1:] / np.array(params.inertia_kg_m2))
        assert dx[I_VEL + 2] == (old[0] - 0.0) / params.mass_kg - params.gravity_m_s2
        thrust = rng.uniform(0.0, 1.2 * params.max_thrust_n)
        torque = rng.normal(0.0, 0.3, 3) * np.array([1.0, 1.0, 0.2])
        np.testing.assert_array_equal(mix(thrust, torque, p), _old_mix(thrust, torque, p))
