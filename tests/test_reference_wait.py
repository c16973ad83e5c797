"""The reference-time governor (control_law.reference_rate): the mission's reference
waits for a vehicle that lags it along the path, at a rate s in [0, 1] of the vehicle's
clock, with its velocity and acceleration scaled as the shape flown at that rate."""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
import pytest

from companion.control_law import ReferenceWait, reference_rate
from companion.controller import ControllerConfig
from companion.trajectory import Leg, TimeScaledReference, Trajectory
from lockstep.runner import RunResult, fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

WAIT = ReferenceWait()
DT_S = 0.02


def _run(rate: float, lag_m: float, steps: int, wait: ReferenceWait = WAIT) -> list[tuple]:
    out = []
    for _ in range(steps):
        rate, rate_dot = reference_rate(rate, along_track_lag_m=lag_m, dt_s=DT_S, wait=wait)
        out.append((rate, rate_dot))
    return out


@pytest.mark.parametrize("lag_m", [-1.0, -0.05, 0.0, 0.05, WAIT.dead_band_m])
def test_no_lag_beyond_the_dead_band_keeps_the_plans_clock_exactly(lag_m: float) -> None:
    # A lead, a small lag (the estimate's noise, the law's ordinary error): s = 1 and
    # ds/dt = 0 exactly, so the law's reference is the plan's bit for bit.
    assert all(step == (1.0, 0.0) for step in _run(1.0, lag_m, 100))


@pytest.mark.parametrize("lag_m", [0.12, 0.175, WAIT.stop_lag_m, 0.4, 5.0])
def test_a_lag_slows_the_reference_at_a_bounded_rate_to_its_target(lag_m: float) -> None:
    steps = _run(1.0, lag_m, 1000)
    rates = [1.0] + [s for s, _ in steps]
    target = min(max(1.0 - (lag_m - WAIT.dead_band_m) /
                     (WAIT.stop_lag_m - WAIT.dead_band_m), 0.0), 1.0)
    assert all(0.0 <= s <= 1.0 for s in rates)
    assert all(b <= a for a, b in itertools.pairwise(rates))  # only down
    assert all(abs(d) <= WAIT.max_rate_change_1_s + 1e-12 for _, d in steps)
    # the first step at most the rate limit's worth, then on to the target (never past)
    assert 1.0 - rates[1] <= WAIT.max_rate_change_1_s * DT_S + 1e-12
    assert rates[-1] == pytest.approx(target, abs=1e-6) and rates[-1] >= target
    # ds/dt itself moves gradually (the feed-forward's r_dot ds/dt does not jump)
    jumps = [abs(b - a) for (_, a), (_, b) in itertools.pairwise(steps)]
    assert max(jumps) <= DT_S / WAIT.time_constant_s * WAIT.max_rate_change_1_s + 1e-9


def test_recovery_returns_to_exactly_one_smoothly() -> None:
    stopped = _run(1.0, 1.0, 500)[-1][0]
    assert stopped == 0.0
    steps = _run(stopped, 0.0, 1000)  # caught up
    rates = [s for s, _ in steps]
    assert all(b >= a for a, b in itertools.pairwise(rates))
    assert all(0.0 <= d <= WAIT.max_rate_change_1_s + 1e-12 for _, d in steps)
    # from 0 at the rate limit first (about 1 s), then the first-order tail; and then 1
    # exactly, with ds/dt = 0: the plan's clock again
    assert rates[int(0.5 / DT_S)] == pytest.approx(0.5 * WAIT.max_rate_change_1_s, abs=0.05)
    assert steps[-1] == (1.0, 0.0)


def test_disabled_never_slows() -> None:
    off = ReferenceWait(enabled=False)
    assert all(step == (1.0, 0.0) for step in _run(1.0, 3.0, 50, off))


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"dead_band_m": -0.1}, "dead_band_m"), ({"stop_lag_m": 0.05}, "stop_lag_m"),
    ({"time_constant_s": 0.0}, "time_constant_s"),
    ({"max_rate_change_1_s": math.nan}, "max_rate_change_1_s")])
def test_parameters_out_of_range_are_named(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ReferenceWait(**kwargs)


@pytest.mark.parametrize(("rate", "lag", "dt"), [
    (1.5, 0.0, 0.02), (-0.1, 0.0, 0.02), (1.0, math.nan, 0.02), (1.0, 0.0, -1.0)])
def test_bad_inputs_are_refused(rate: float, lag: float, dt: float) -> None:
    with pytest.raises(ValueError):
        reference_rate(rate, along_track_lag_m=lag, dt_s=dt, wait=WAIT)


def test_the_scaled_reference_is_the_plans_shape_flown_at_rate_s() -> None:
    # Position, velocity and acceleration consistent: the scaled velocity is the
    # derivative of the positions along tau(t) (here s(t) = 0.6 + 0.2 t, so ds/dt = 0.2),
    # the scaled acceleration that of the velocity.
    plan = Trajectory.from_waypoints((0.0, 0.0, 1.0), [Leg((0.0, 2.0, 1.0), 0.2)])
    s_of = lambda t: 0.6 + 0.2 * t  # noqa: E731
    tau_of = lambda t: 0.6 * t + 0.1 * t * t  # noqa: E731
    h = 1e-4
    for t in (0.3, 1.0, 2.0):
        view = TimeScaledReference(plan.delayed(t - tau_of(t)), t, s_of(t), 0.2)
        ref = view.sample(t)
        assert np.allclose(ref.pos_m, plan.sample(tau_of(t)).pos_m, atol=1e-12)
        pos = [plan.sample(tau_of(t + d)).pos_m for d in (-h, h)]
        vel = [s_of(t + d) * plan.sample(tau_of(t + d)).vel_m_s for d in (-h, h)]
        assert np.allclose(ref.vel_m_s, (pos[1] - pos[0]) / (2 * h), atol=1e-6)
        assert np.allclose(ref.acc_m_s2, (vel[1] - vel[0]) / (2 * h), atol=1e-5)
        assert view.acceleration_m_s2(t) == pytest.approx(tuple(ref.acc_m_s2.tolist()))


def test_a_delayed_trajectory_is_the_same_reference_later() -> None:
    plan = Trajectory.from_waypoints((0.0, 0.0, 0.0), [Leg((0.0, 0.0, 1.5), 0.2, hold_s=1.0),
                                                       Leg((0.0, 3.0, 1.5), 0.2)])
    later = plan.delayed(1.25)
    assert later.end_time_s == pytest.approx(plan.end_time_s + 1.25)
    for t in np.linspace(-1.0, plan.end_time_s + 1.0, 57):
        a, b = plan.sample(float(t)), later.sample(float(t) + 1.25)
        assert np.allclose(a.pos_m, b.pos_m) and np.allclose(a.vel_m_s, b.vel_m_s)
        assert a.phase == b.phase and a.segment_index == b.segment_index
    with pytest.raises(ValueError):
        plan.delayed(-0.1)


# --- in lockstep: a headwind on the inspection leg -------------------------------------

MISSION = load_plan(scenario_path("scenario1"))
SCENE = bundled_scene("scenario1")
HEADWIND_M_S = 5.0  # toward South, against the leg (+y), from 0.3 m along it


@functools.cache
def _headwind_flight(wait: bool) -> tuple[RunResult, float]:
    at_s: list[float] = []

    def headwind(ap) -> None:
        if not at_s and float(ap.est.pos_enu_m[1]) > 0.3:
            ap.params.set("SIM_WIND_N", -HEADWIND_M_S)
            at_s.append(ap.time_s)

    config = ControllerConfig(hover_thrust=0.3576, reference_wait=ReferenceWait(enabled=wait))
    result = fly_finite_time(MISSION, SCENE, config=config, disturb=headwind, max_time_s=90.0)
    assert at_s, "the headwind never came"
    return result, at_s[0]


def test_without_the_wait_a_headwind_leaves_the_vehicle_behind_and_the_guard_holds() -> None:
    result, _ = _headwind_flight(False)
    holds = [e.text for e in result.pilot_events if e.kind.value == "hold"]
    assert not result.completed and len(holds) == 1
    assert "tracking error" in holds[0] and "on y" in holds[0], holds


def test_with_the_wait_the_reference_waits_and_the_flight_completes_under_m() -> None:
    # The same 5 m/s headwind: the reference slows while the vehicle is blown back
    # (the speed governor lets it gain only 0.045 m/s on a 0.2 m/s reference), then runs
    # at the plan's speed again; the true speed stays under M = 0.5 m/s on every axis.
    result, at_s = _headwind_flight(True)
    assert result.completed and result.crash is None
    flying = result.column("armed") > 0.5
    for axis in "xyz":
        assert np.abs(result.column(f"true_v{axis}")[flying]).max() < 0.5, axis
    t, ref_vy = result.column("time_s"), result.column("ref_vy")
    inspect = np.array([row.get("phase") == "inspect" for row in result.rows])
    gust = inspect & (t > at_s)
    early = gust & (t < at_s + 5.0)
    assert ref_vy[early].min() < 0.5 * 0.2  # it waited
    assert np.abs(result.column("err_y")[inspect]).max() < 0.45
    # and ran at the plan's 0.2 m/s again, before the leg's end (not slowed for good)
    slowest_s = t[early][np.argmin(ref_vy[early])]
    # (s within 1e-3 of 1: the first-order tail; exactly 1 some seconds later)
    assert ref_vy[gust & (t > slowest_s)].max() == pytest.approx(0.2, abs=2e-4)


def test_without_a_lag_the_flight_is_the_plans_exactly() -> None:
    calm = [fly_finite_time(MISSION, SCENE, config=ControllerConfig(
        hover_thrust=0.3576, reference_wait=ReferenceWait(enabled=on)), max_time_s=90.0)
        for on in (True, False)]
    assert calm[0].completed and calm[1].completed
    for name in ("ref_y", "ref_vy", "u_y", "pos_y", "true_y", "thrust"):
        assert np.array_equal(calm[0].column(name), calm[1].column(name)), name
