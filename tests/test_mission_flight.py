"""Touchdown of a mission flight: when the companion stops flying and how it cuts the thrust."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from companion.controller import ControllerConfig, ControlOutput, VehicleState
from companion.mission_flight import (
    EXTRA_DESCENT_M,
    TOUCHDOWN_CONFIRM_S,
    TOUCHDOWN_RAMP_S,
    FlightEnvelope,
    FlightPlan,
    MissionFlight,
    plan_flight,
)
from companion.trajectory import LAND_BELOW_GROUND_M, Leg
from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Frame, Mission, MissionError, MissionItem

DT_S = 0.02


def _descending_flight() -> MissionFlight:
    # From 0.5 m straight down to under the expected ground at z = 0.
    plan = FlightPlan(legs=(Leg((0.0, 0.0, -LAND_BELOW_GROUND_M), 0.2),), ground_z_m=0.0,
                      lands=True)
    flight = MissionFlight(plan, ControllerConfig())
    flight.start(VehicleState(0.0, np.array([0.0, 0.0, 0.5]), np.zeros(3)))
    return flight


def _level(out: ControlOutput) -> bool:
    return abs(out.setpoint.roll_rad) < 1e-9 and abs(out.setpoint.pitch_rad) < 1e-9


def _fly_onto(flight: MissionFlight, ground_z_m: float, *, until_s: float,
              from_s: float = 0.0, on_ground_after_s: float = math.inf,
              vel_xy_m_s: tuple[float, float] = (0.0, 0.0),
              estimate_sinks_m_s: float = 0.0) -> list[tuple[float, str, float]]:
    """A vehicle that follows the reference exactly until the ground at ground_z_m holds
    it, its estimate then sinking on at ``estimate_sinks_m_s``; returns (time, phase,
    thrust) per step."""
    assert flight.trajectory is not None
    seen = []
    t = from_s
    held_s = None
    while t < until_s:
        ref = flight.trajectory.sample(t)
        z, vz = float(ref.pos_m[2]), float(ref.vel_m_s[2])
        if held_s is not None or z <= ground_z_m:
            held_s = t if held_s is None else held_s
            z, vz = ground_z_m - estimate_sinks_m_s * (t - held_s), -estimate_sinks_m_s
        # on the reference's xy, and moving as it says beside it (a reference that waits
        # for a lagging vehicle, control_law.reference_rate, would wait for one left behind)
        xy = (float(ref.pos_m[0]) + vel_xy_m_s[0] * t, float(ref.pos_m[1]) + vel_xy_m_s[1] * t)
        state = VehicleState(t, np.array([*xy, z]), np.array([*vel_xy_m_s, vz]),
                             on_ground=t >= on_ground_after_s)
        out = flight.step(state)
        seen.append((t, flight.phase, out.thrust))
        if flight.phase in ("touchdown", "landed"):
            assert _level(out), "on the ground the attitude must be level"
        t = round(t + DT_S, 9)
    return seen


def test_the_descent_aims_well_under_the_expected_ground() -> None:
    flight = _descending_flight()
    assert flight.trajectory is not None
    assert flight.trajectory.end_pos_m[2] == pytest.approx(-LAND_BELOW_GROUND_M)
    assert LAND_BELOW_GROUND_M >= 0.3  # more than a GPS-grade estimate's height error


def test_no_touchdown_while_the_vehicle_follows_the_descent() -> None:
    # Close to the expected ground and still sinking as asked: cutting the thrust here
    # would drop the vehicle.
    flight = _descending_flight()
    seen = _fly_onto(flight, -10.0, until_s=3.0)
    assert all(phase == "descend" for _, phase, _ in seen[1:])
    assert min(thrust for _, _, thrust in seen[1:]) > 0.2


def test_an_early_descent_in_the_plan_is_no_landing() -> None:
    # Airborne at 0.4 m (ArduCopter's own take-off) above a first waypoint at 0.2 m, then
    # out and down to land: the first leg descends, and the vehicle held up above it, not
    # sinking, is no touchdown (it was: Scenario 1 on ArduCopter "touched down"
    # 0.2 s into the mission, at 0.4 m).
    plan = FlightPlan(legs=(Leg((0.0, 0.0, 0.2), 0.2), Leg((0.0, 1.0, 0.2), 0.2),
                            Leg((0.0, 1.0, -LAND_BELOW_GROUND_M), 0.2)),
                      ground_z_m=0.0, lands=True)
    flight = MissionFlight(plan, ControllerConfig())
    flight.start(VehicleState(0.0, np.array([0.0, 0.0, 0.4]), np.zeros(3)))
    assert flight.phase == "descend"
    t = 0.0
    while t < 2.0:  # slow to follow: still at 0.4 m while the reference sinks below
        flight.step(VehicleState(t, np.array([0.0, 0.0, 0.4]), np.zeros(3)))
        assert flight.phase not in ("touchdown", "landed"), t
        t = round(t + DT_S, 9)
    seen = _fly_onto(flight, 0.0, from_s=t, until_s=30.0)
    assert "touchdown" in {phase for _, phase, _ in seen}  # the final descent still lands


def test_own_touchdown_detection_then_a_level_ramp_to_zero_thrust() -> None:
    # The ground is 0.2 m higher than expected (the estimate drifted): no land detector.
    flight = _descending_flight()
    seen = _fly_onto(flight, 0.2, until_s=6.0)
    phases = [phase for _, phase, _ in seen]
    assert "touchdown" in phases and phases[-1] == "landed"
    t_ground = next(t for t, _, _ in seen if flight.trajectory.sample(t).pos_m[2] <= 0.2)
    t_touch = next(t for t, phase, _ in seen if phase == "touchdown")
    assert t_ground + TOUCHDOWN_CONFIRM_S <= t_touch < t_ground + 1.5
    ramp = [thrust for _, phase, thrust in seen if phase == "touchdown"]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(ramp))  # only decreasing
    assert len(ramp) * DT_S == pytest.approx(TOUCHDOWN_RAMP_S, abs=3 * DT_S)
    assert all(thrust == 0.0 for _, phase, thrust in seen if phase == "landed")


def test_touchdown_while_the_estimate_sinks_on_more_slowly_than_the_reference() -> None:
    # PX4 SIH: after a touchdown EKF2's height went on sinking at 0.1-0.2 m/s (0.37 m under
    # the ground) and the autopilot's land detector said nothing; "not sinking" never
    # came and the supervision held at 0.51 m of error. Far above a sinking reference and
    # sinking no faster than it, the vehicle is held up.
    flight = _descending_flight()
    seen = _fly_onto(flight, 0.0, until_s=12.0, estimate_sinks_m_s=0.1)
    hit_s = next(t for t, _, _ in seen if t >= 2.5 - 1e-9)  # 0.5 m at 0.2 m/s
    touchdown_s = next(t for t, phase, _ in seen if phase == "touchdown")
    assert touchdown_s < hit_s + 5.0  # (the reference rests under the ground, then steps on)
    assert seen[-1][1] == "landed"


def test_touchdown_from_the_land_detector_once_the_vehicle_has_stopped() -> None:
    # The land detector says "on ground" as the vehicle meets the ground 0.2 m early
    # (before the own test could: the reference is not yet 8 cm under it).
    flight = _descending_flight()
    seen = _fly_onto(flight, 0.2, until_s=4.0, on_ground_after_s=1.6)
    t_touch = next(t for t, phase, _ in seen if phase == "touchdown")
    t_ground = next(t for t, _, _ in seen if flight.trajectory.sample(t).pos_m[2] <= 0.2)
    # Not before the vehicle has stood still for most of the confirmation: the slopes over
    # its halves pass with the first few steps of the window still sinking at 0.2 m/s.
    assert t_ground + 0.8 * TOUCHDOWN_CONFIRM_S <= t_touch < \
        t_ground + TOUCHDOWN_CONFIRM_S + 0.3


def test_one_on_ground_message_in_the_air_is_not_a_touchdown() -> None:
    # A spoofed (or stale) EXTENDED_SYS_STATE "on ground" while the vehicle still sinks
    # at 0.2 m/s: the flight goes on (it cut the thrust at 1.25 m, impact 4.8 m/s).
    flight = _descending_flight()
    seen = _fly_onto(flight, -10.0, until_s=2.5, on_ground_after_s=0.5)
    assert all(phase == "descend" for _, phase, _ in seen[1:])
    assert min(thrust for _, _, thrust in seen[1:]) > 0.2


def test_the_ramp_waits_while_the_vehicle_slides() -> None:
    flight = _descending_flight()
    seen = _fly_onto(flight, 0.2, until_s=6.0, vel_xy_m_s=(0.5, 0.0))
    ramp = [thrust for _, phase, thrust in seen if phase == "touchdown"]
    assert ramp and "landed" not in [p for _, p, _ in seen]
    assert max(ramp) - min(ramp) < 1e-9  # thrust held, attitude level (checked in _fly_onto)


def test_a_false_touchdown_resumes_the_descent_when_the_vehicle_sinks() -> None:
    flight = _descending_flight()
    _fly_onto(flight, 0.2, until_s=3.0)
    assert flight.phase == "touchdown"
    t = 3.0
    for _ in range(10):  # it was a ledge: the vehicle falls off it
        flight.step(VehicleState(t, np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, -0.6])))
        t += DT_S
    assert flight.phase == "descend"


def test_the_descent_goes_on_when_the_ground_is_lower_than_expected() -> None:
    flight = _descending_flight()
    assert flight.trajectory is not None
    first_end = float(flight.trajectory.end_pos_m[2])
    seen = _fly_onto(flight, -0.8, until_s=12.0)
    assert float(flight.trajectory.end_pos_m[2]) == pytest.approx(first_end - EXTRA_DESCENT_M)
    assert seen[-1][1] == "landed"


def test_nav_land_altitude_is_not_the_ground() -> None:
    # PX4 and ArduPilot ignore NAV_LAND's altitude; a +1 m there must not end the flight
    # 1 m up (it cut the thrust at 1.25 m and hit the ground at 4.8 m/s).
    mission = Mission((
        MissionItem(Command.NAV_TAKEOFF, Frame.GLOBAL_RELATIVE_ALT, x=DEFAULT_ORIGIN.lat_deg,
                    y=DEFAULT_ORIGIN.lon_deg, z=1.5),
        MissionItem(Command.NAV_LAND, Frame.GLOBAL_RELATIVE_ALT, x=DEFAULT_ORIGIN.lat_deg,
                    y=DEFAULT_ORIGIN.lon_deg, z=1.0),
    ))
    home = np.array([0.0, 0.0, 0.0])
    plan = plan_flight(mission, origin=DEFAULT_ORIGIN, home_alt_amsl_m=DEFAULT_ORIGIN.alt_m,
                       home_enu_m=home, start_enu_m=home, config=ControllerConfig())
    assert plan.ground_z_m == 0.0 and plan.lands
    assert plan.legs[-1].target_m[2] == pytest.approx(-LAND_BELOW_GROUND_M)


@pytest.mark.parametrize(("z_m", "north_m", "match"), [
    (1e30, 1.0, "above home"), (35.0, 1.0, "above home"), (1.5, 150.0, "from home")])
def test_a_mission_outside_the_envelope_is_refused_before_arming(z_m: float, north_m: float,
                                                                 match: str) -> None:
    # A waypoint at z = 1e30 was accepted, and the vehicle climbed until stopped.
    lat, lon, _ = DEFAULT_ORIGIN.enu_to_geodetic(np.array([0.0, north_m, 0.0]))
    mission = Mission((
        MissionItem(Command.NAV_TAKEOFF, Frame.GLOBAL_RELATIVE_ALT, x=DEFAULT_ORIGIN.lat_deg,
                    y=DEFAULT_ORIGIN.lon_deg, z=1.5),
        MissionItem(Command.NAV_WAYPOINT, Frame.GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=z_m),
    ))
    home = np.zeros(3)
    with pytest.raises(MissionError, match=match):
        plan_flight(mission, origin=DEFAULT_ORIGIN, home_alt_amsl_m=DEFAULT_ORIGIN.alt_m,
                    home_enu_m=home, start_enu_m=home, config=ControllerConfig())
    relaxed = FlightEnvelope(max_altitude_m=40.0, max_distance_m=200.0)
    if z_m < 1e3:  # within a wider envelope the same mission plans
        plan_flight(mission, origin=DEFAULT_ORIGIN, home_alt_amsl_m=DEFAULT_ORIGIN.alt_m,
                    home_enu_m=home, start_enu_m=home, config=ControllerConfig(),
                    envelope=relaxed)
