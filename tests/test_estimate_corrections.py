"""An estimator's sudden corrections are absorbed and bled out, not flown at once
(companion/estimate_corrections.py; PX4 SIH's EKF2 near the ground, issue 15)."""

from __future__ import annotations

import numpy as np
import pytest

from companion.controller import ControllerConfig, VehicleState
from companion.estimate_corrections import (
    CORRECTION_BLEED_M_S,
    CORRECTION_MIN_M_S,
    EstimateCorrections,
)
from companion.mission_flight import FlightPlan, MissionFlight
from companion.trajectory import Leg

DT_S = 0.02  # PX4's LOCAL_POSITION_NED at 50 Hz


@pytest.mark.parametrize("acc_m_s2", [0.0, 1.0, -2.0])
def test_a_motion_the_velocity_explains_is_never_absorbed(acc_m_s2: float) -> None:
    corrections = EstimateCorrections()
    for i in range(200):
        t = i * DT_S
        vel = np.array([0.3, -0.2, 0.1 + acc_m_s2 * t])
        pos = np.array([0.3 * t, -0.2 * t, 0.1 * t + 0.5 * acc_m_s2 * t * t])
        view = corrections.view(VehicleState(t, pos, vel))
        np.testing.assert_array_equal(view.pos_enu_m, pos)
    assert corrections.absorbed_m == 0.0


def test_a_step_the_velocity_does_not_explain_is_absorbed_then_bled_out() -> None:
    """EKF2 on PX4 SIH: the height fell 0.3 m in 0.15 s; here 0.3 m in 8 samples."""
    corrections = EstimateCorrections()
    z, views = 1.0, []
    for i in range(300):
        t = i * DT_S
        if 100 <= i < 108:
            z -= 0.3 / 8  # the velocity says nothing of it
        views.append(corrections.view(VehicleState(t, np.array([0.0, 0.0, z]),
                                                   np.zeros(3))).pos_enu_m[2])
    views = np.array(views)
    # each sample's 0.0375 m less the floor's 0.016 m, less the bleed meanwhile
    per_sample_m = 0.3 / 8 - CORRECTION_MIN_M_S[2] * DT_S
    assert corrections.largest_m == pytest.approx(
        8 * (per_sample_m - CORRECTION_BLEED_M_S * DT_S), abs=1e-6)
    assert views[99] - views[107] == pytest.approx(0.3 - corrections.largest_m, abs=0.002)
    # then the view follows the estimate at the bleed rate, and meets it
    rate_m_s = np.diff(views[108:150]) / DT_S
    np.testing.assert_allclose(rate_m_s, -CORRECTION_BLEED_M_S, atol=1e-9)
    assert views[-1] == pytest.approx(z, abs=1e-9)


def _hover_flight() -> MissionFlight:
    plan = FlightPlan(legs=(Leg((0.0, 0.0, 1.0), 0.2),), ground_z_m=0.0, lands=False)
    flight = MissionFlight(plan, ControllerConfig())
    flight.start(VehicleState(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3)))
    return flight


class _Believed(EstimateCorrections):
    """The estimate as it is (what the law flew on before)."""

    def view(self, state: VehicleState) -> VehicleState:
        return state


def _peak_thrust_after_a_step(flight: MissionFlight) -> float:
    """The highest thrust (x hover) while the estimate falls 0.3 m in 0.1 s (3 m/s: the
    corrections on PX4 SIH ran at 1.3-2.7 m/s) and after, the vehicle hovering where it
    was."""
    hover = ControllerConfig().hover_thrust
    peak = 0.0
    for i in range(150):
        t = i * DT_S
        drop = min(max(i - 100, 0), 5) * 0.3 / 5
        out = flight.step(VehicleState(t, np.array([0.0, 0.0, 1.0 - drop]), np.zeros(3)))
        if i >= 100:
            peak = max(peak, out.thrust / hover)
    return peak


def test_a_hovering_law_answers_an_estimate_step_by_half_as_much() -> None:
    believed = _hover_flight()
    believed.corrections = _Believed()
    before = _peak_thrust_after_a_step(believed) - 1.0  # what the law did before
    now = _peak_thrust_after_a_step(_hover_flight()) - 1.0
    assert before > 0.2, before
    assert now <= 0.5 * before, (now, before)
