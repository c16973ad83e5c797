"""Touchdown of a mission flight: when the companion stops flying and cuts the thrust."""

from __future__ import annotations

import numpy as np
import pytest

from companion.controller import ControllerConfig, VehicleState
from companion.mission_flight import TOUCHDOWN_SETTLE_S, FlightPlan, MissionFlight
from companion.trajectory import LAND_BELOW_GROUND_M, Leg


def _descending_flight() -> MissionFlight:
    # From 0.5 m straight down to the planned ground at z = 0.
    plan = FlightPlan(legs=(Leg((0.0, 0.0, -LAND_BELOW_GROUND_M), 0.2),), ground_z_m=0.0,
                      lands=True)
    flight = MissionFlight(plan, ControllerConfig())
    flight.start(VehicleState(0.0, np.array([0.0, 0.0, 0.5]), np.zeros(3)))
    return flight


def _at(time_s: float, z_m: float, vz_m_s: float = 0.0, *,
        on_ground: bool = False) -> VehicleState:
    return VehicleState(time_s, np.array([0.0, 0.0, z_m]), np.array([0.0, 0.0, vz_m_s]),
                        on_ground=on_ground)


def test_the_descent_aims_under_the_ground() -> None:
    flight = _descending_flight()
    assert flight.trajectory is not None
    assert flight.trajectory.end_pos_m[2] == pytest.approx(-LAND_BELOW_GROUND_M)


def test_no_touchdown_on_height_alone_while_the_reference_descends() -> None:
    # 2 cm up (position noise, a ground a little lower than planned) and slow: cutting
    # the thrust here would drop the vehicle onto the ground.
    flight = _descending_flight()
    end = flight.trajectory.end_time_s
    out = flight.step(_at(end - 0.5, 0.02, -0.03))
    assert flight.phase == "descend" and out.thrust > 0.1
    out = flight.step(_at(end + 0.5 * TOUCHDOWN_SETTLE_S, 0.02, 0.0))
    assert flight.phase == "descend" and out.thrust > 0.1  # the reference rests, not long


def test_touchdown_when_the_autopilot_says_so_or_the_reference_has_settled() -> None:
    flight = _descending_flight()
    out = flight.step(_at(flight.trajectory.end_time_s - 0.5, 0.01, -0.03, on_ground=True))
    assert flight.landed and out.thrust == 0.0
    flight = _descending_flight()
    out = flight.step(_at(flight.trajectory.end_time_s + TOUCHDOWN_SETTLE_S, 0.02, 0.0))
    assert flight.landed and out.thrust == 0.0
