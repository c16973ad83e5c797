"""The per-step paths on Python floats (issue 13's speed) equal what they replaced.

The companion's control step, the feed-forward, the estimate corrections and the SITL's
ground height run on Python floats (numpy's small arrays between a few float operations
cost more than the operations). Each is checked here against the array formulation it
stands for, on random inputs: the public array functions (their checks and arrays kept),
``Trajectory.sample``, the documented formula, ``Pad.contains`` over every pad.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.attitude_setpoint import normalized_thrust, thrust_and_attitude
from companion.control_law import govern_speed, saturate_acceleration, virtual_control_terms
from companion.controller import ControllerConfig, VehicleState, control_step, step_floats
from companion.estimate_corrections import (
    CORRECTION_BLEED_M_S,
    CORRECTION_MIN_M_S,
    MAX_CORRECTION_DT_S,
    EstimateCorrections,
)
from companion.trajectory import Leg, Trajectory
from missions.collision import Obstacles
from missions.world import load_world, world_path

RNG_SEED = 20261217


def _array_step(state: VehicleState, trajectory: Trajectory, yaw_rad: float,
                config: ControllerConfig, predicted: VehicleState, d: np.ndarray,
                governed: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool, np.ndarray]:
    """control_step as the composition of the public array functions (module docstring
    of companion.controller): (u, q, thrust, saturated, error)."""
    ref = trajectory.sample(state.time_s)
    law_ref = trajectory.sample(predicted.time_s)
    lead_xy_s, _, lead_z_s = config.feedforward_lead_s.tolist()
    acc_ff = trajectory.sample(predicted.time_s + lead_xy_s).acc_m_s2
    acc_ff[2] = trajectory.sample(predicted.time_s + lead_z_s).acc_m_s2[2]
    terms = virtual_control_terms(law_ref.pos_m, law_ref.vel_m_s, acc_ff, predicted.pos_enu_m,
                                  predicted.vel_enu_m_s, config.gains)
    wanted = govern_speed(terms.u_m_s2, governed,
                          limit_m_s=config.governed_speed_m_s,
                          rate_1_s=config.speed_governor_rate_1_s, ref_acc_m_s2=acc_ff,
                          ref_vel_m_s=law_ref.vel_m_s) - d
    u = saturate_acceleration(wanted, max_tilt_rad=config.max_tilt_rad,
                              min_thrust_n=config.min_thrust_n,
                              max_thrust_n=config.max_thrust_n, mass_kg=config.mass_kg)
    sp = thrust_and_attitude(u, yaw_rad, mass_kg=config.mass_kg)
    thrust = normalized_thrust(sp.thrust_n, mass_kg=config.mass_kg,
                               hover_thrust=config.hover_thrust)
    return u, sp.q_wxyz, thrust, bool((u != wanted).any()), ref.pos_m - state.pos_enu_m


def test_control_step_on_floats_equals_the_array_functions() -> None:
    rng = np.random.default_rng(RNG_SEED)
    trajectory = Trajectory.from_waypoints(
        (1.2, 0.0, 0.5), [Leg((1.2, 0.0, 1.5), 0.2), Leg((1.2, 1.5, 1.5), 0.2, hold_s=1.0),
                          Leg((0.25, 1.5, 0.5), 0.3)], start_vel_m_s=(0.05, 0.0, 0.1))
    saturated = 0
    for _ in range(400):
        t = float(rng.uniform(-1.0, trajectory.end_time_s + 1.0))
        pos = trajectory.sample(t).pos_m + rng.normal(0.0, rng.choice([0.01, 0.3, 3.0]), 3)
        vel = rng.normal(0.0, 0.3, 3)
        state = VehicleState(t, pos, vel)
        predicted = VehicleState(t + float(rng.uniform(0.0, 0.1)), pos + 0.01 * vel, vel)
        d = rng.normal(0.0, 1.0, 3)
        governed = vel + rng.normal(0.0, 0.1, 3)  # (the predictor's v + tau a)
        yaw = float(rng.uniform(-math.pi, math.pi))
        config = ControllerConfig(hover_thrust=float(rng.uniform(0.3, 0.6)))
        out = control_step(state, trajectory, yaw, config, predicted=predicted,
                           disturbance_m_s2=d, governed_vel_m_s=governed)
        u, q, thrust, sat, error = _array_step(state, trajectory, yaw, config, predicted, d,
                                               governed)
        # (to the ulp: after a lockstep flight control_step runs the compiled twin, whose
        # math.hypot is the C library's)
        np.testing.assert_allclose(out.u_m_s2, u, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(out.setpoint.q_wxyz, q, rtol=1e-13, atol=1e-15)
        assert out.thrust == pytest.approx(thrust, rel=1e-13) and out.saturated == sat
        np.testing.assert_array_equal(out.error_m, error)
        saturated += sat
    assert 0 < saturated < 400  # both branches of the saturation were taken


def _random_step_arguments(rng: np.random.Generator) -> tuple:
    config = ControllerConfig(hover_thrust=float(rng.uniform(0.3, 0.6)))
    gains = config.gains
    m2, floor = gains._law_constants_floats
    min_n, max_n = config._thrust_limits_n
    scale = float(rng.choice([0.01, 0.3, 3.0]))
    ref = rng.uniform(-0.45, 0.45, 3) if rng.random() > 0.05 else np.array([0.6, 0.0, 0.0])
    floats = [*rng.normal(0.0, scale, 3), *ref, *rng.normal(0.0, 0.5, 3),
              *rng.normal(0.0, scale, 3), *rng.normal(0.0, 0.4, 3), *rng.normal(0.0, 1.0, 3),
              *rng.normal(0.0, 0.4, 3), float(rng.uniform(-4.0, 4.0))]
    if rng.random() < 0.05:
        floats[int(rng.integers(len(floats)))] = math.nan
    return (*(float(x) for x in floats), m2, floor, gains._law_scalars,
            config.governed_speed_m_s, config.speed_governor_rate_1_s, config.max_tilt_rad,
            min_n / config.mass_kg, max_n / config.mass_kg, 9.80665)


def test_the_compiled_step_is_its_python_source() -> None:
    from companion.control_kernel import compiled_step_floats

    kernel = compiled_step_floats()
    rng = np.random.default_rng(RNG_SEED)
    codes = set()
    for _ in range(2000):
        args = _random_step_arguments(rng)
        python, compiled = step_floats(*args), kernel(*args)
        assert python[0] == compiled[0] and python[-1] == compiled[-1]
        codes.add(python[0])
        flat = [np.concatenate([np.ravel(x) for x in out[1:-1]]) for out in (python, compiled)]
        np.testing.assert_allclose(flat[1], flat[0], rtol=1e-13, atol=1e-15)
    assert codes == {0, 1, 2, 3}  # done, and each check the checked functions repeat


def test_feedforward_acceleration_is_the_samples() -> None:
    trajectory = Trajectory.from_waypoints(
        (0.0, 0.0, 0.3), [Leg((0.0, 0.0, 1.0), 0.2), Leg((1.0, 0.5, 1.0), 0.25, hold_s=0.5)],
        start_vel_m_s=(0.1, -0.05, 0.0), start_acc_m_s2=(0.0, 0.2, 0.0), t0_s=2.0)
    for t in np.linspace(1.0, trajectory.end_time_s + 1.0, 2001).tolist():
        assert trajectory.acceleration_m_s2(t) == tuple(trajectory.sample(t).acc_m_s2.tolist())
    assert Trajectory.from_waypoints((1.0, 2.0, 3.0), []).acceleration_m_s2(5.0) == (0.0,) * 3
    with pytest.raises(ValueError, match="finite"):
        trajectory.acceleration_m_s2(math.nan)


class _ArrayCorrections:
    """The module docstring's formula on numpy arrays (what EstimateCorrections was)."""

    def __init__(self) -> None:
        self.offset_m, self.absorbed_m, self.largest_m = np.zeros(3), 0.0, 0.0
        self.last: VehicleState | None = None

    def view(self, state: VehicleState) -> np.ndarray:
        last, self.last = self.last, state
        if last is not None and 0.0 < state.time_s - last.time_s <= MAX_CORRECTION_DT_S:
            dt = state.time_s - last.time_s
            unexplained = state.pos_enu_m - last.pos_enu_m - \
                0.5 * (last.vel_enu_m_s + state.vel_enu_m_s) * dt
            excess = np.sign(unexplained) * np.maximum(
                np.abs(unexplained) - np.asarray(CORRECTION_MIN_M_S) * dt, 0.0)
            if np.all(np.isfinite(excess)):
                self.offset_m = self.offset_m + excess
                self.absorbed_m += float(np.linalg.norm(excess))
            bleed = CORRECTION_BLEED_M_S * dt
            self.offset_m = self.offset_m - np.clip(self.offset_m, -bleed, bleed)
            self.largest_m = max(self.largest_m, float(np.linalg.norm(self.offset_m)))
        return state.pos_enu_m - self.offset_m


def test_estimate_corrections_on_floats_follow_the_formula() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        floats, arrays = EstimateCorrections(), _ArrayCorrections()
        t, pos, vel = 0.0, rng.normal(size=3), 0.3 * rng.normal(size=3)
        for _ in range(150):
            t += float(rng.choice([0.02, 0.02, 0.01, 0.3, 0.0, -0.01]))
            vel = vel + 0.1 * rng.normal(size=3)
            pos = pos + 0.02 * vel + rng.normal(size=3) * rng.choice([0.0, 0.001, 0.05, 0.3])
            if rng.random() < 0.02:
                pos[rng.integers(3)] = np.nan
            state = VehicleState(t, pos.copy(), vel.copy())
            np.testing.assert_allclose(floats.view(state).pos_enu_m, arrays.view(state),
                                       rtol=0.0, atol=1e-12)
            pos = np.nan_to_num(pos)
        assert floats.absorbed_m == pytest.approx(arrays.absorbed_m, rel=1e-12, abs=1e-15)
        assert floats.largest_m == pytest.approx(arrays.largest_m, rel=1e-12, abs=1e-15)
        assert floats.absorbed_m > 0.0


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_ground_height_is_the_highest_pad_containing_the_point(name: str) -> None:
    world = load_world(world_path(name))
    rng = np.random.default_rng(RNG_SEED)
    points = rng.uniform(-3.0, 6.0, size=(5000, 2)).tolist()
    for pad in world.pads:  # on and just beyond every edge
        (cx, cy), (sx, sy) = pad.centre_xy_m, pad.size_xy_m
        for x in (cx - 0.5 * sx, cx + 0.5 * sx, math.nextafter(cx + 0.5 * sx, math.inf), cx):
            points += [[x, cy - 0.5 * sy], [x, math.nextafter(cy + 0.5 * sy, math.inf)],
                       [x, cy]]
    for x, y in points:
        expected = max([p.height_m for p in world.pads if p.contains(x, y)], default=0.0)
        assert world.ground_height_m(x, y) == expected
    assert any(world.ground_height_m(x, y) > 0.0 for x, y in points)


@pytest.mark.parametrize("name", ["scenario1", "sagging"])
def test_the_conductor_box_bounds_the_clearance_from_below(name: str) -> None:
    """The SITL skips the exact clearance where the box says it cannot be a new minimum."""
    chords = Obstacles(load_world(world_path(name))).conductor_chords
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = chords.starts.min(axis=0) - 1.0, chords.starts.max(axis=0) + 1.0
    points = rng.uniform(lo, hi, size=(3000, 3))
    points[:50] = chords.starts[rng.integers(len(chords), size=50)]  # on the conductor
    bounds = [chords.box_distance_m(p) for p in points]
    exact = [chords.distance_m(p) for p in points]
    # (equal where the nearest point is the box's: then to the rounding, which the
    # SITL's 1e-9 slack covers)
    assert all(b <= d + 1e-12 for b, d in zip(bounds, exact, strict=True))
    assert sum(b > 0.5 * d for b, d in zip(bounds, exact, strict=True)) > 1500  # not vacuous
    assert math.isnan(chords.box_distance_m((math.nan, 0.0, 0.0)))
