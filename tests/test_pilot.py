"""The pilot core's supervision, landing and finishing, flown in lockstep (simulated time).

Each fault is made on the real vehicle model in one process (``lockstep.runner``): the
state the pilot reads is delayed, thinned, frozen or falsified, the mode is changed
under it, the vehicle is disarmed in flight. The pilot must hold and hand back (the
autopilot's HOLD) with its reason, never report such a flight as completed, and still
complete a flight whose landing needs its own LAND and disarm requests.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from companion.controller import ControllerConfig, VehicleState
from companion.pilot import EventKind, Landing, Supervision
from companion.vehicle_link import VehicleClock
from lockstep.link_model import LinkQuality
from lockstep.runner import Link, RunResult, _state, fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from sitl.autopilot import Autopilot, FlightMode

MISSION = load_plan(scenario_path("scenario1"))
SCENE = bundled_scene("scenario1")
INSPECTING_S = 13.6  # Scenario 1: on the inspection leg (12.4 s to 20.6 s; lift-off 4.2 s)


def fly(*, max_time_s: float = 60.0, **kwargs) -> RunResult:
    return fly_finite_time(MISSION, SCENE, max_time_s=max_time_s, **kwargs)


def kinds(result: RunResult) -> list[EventKind]:
    return [e.kind for e in result.pilot_events]


def max_speed_m_s(result: RunResult) -> float:
    return float(max(np.nanmax(np.abs(result.column(f"vel_{a}"))) for a in "xyz"))


def delayed(delay_s: float) -> Callable[[Autopilot], VehicleState]:
    """The state as a link with a constant one-way delay carries it (stamped when taken)."""
    queue: collections.deque[VehicleState] = collections.deque()

    def read(ap: Autopilot) -> VehicleState:
        queue.append(_state(ap))
        while queue[0].time_s < ap.time_s - delay_s - 1e-9:
            queue.popleft()
        return queue[0]
    return read


def assert_held(result: RunResult, reason: str) -> None:
    holds = [e for e in result.pilot_events if e.kind is EventKind.HOLD]
    assert len(holds) == 1, kinds(result)
    assert reason in holds[0].text and holds[0].text.startswith("Companion holds: ")
    assert result.final_mode == FlightMode.HOLD.value  # asked of the autopilot
    assert result.outcome is not None and not result.outcome.completed
    assert not result.completed
    assert EventKind.TAKEOVER not in kinds(result)  # its own hold is not a takeover


def test_a_clean_flight_completes_with_its_events() -> None:
    result = fly()
    assert result.completed and result.outcome.reason == "landed and disarmed"
    assert kinds(result)[0] is EventKind.IN_CONTROL
    assert kinds(result)[-1] is EventKind.DISARMED
    assert result.pilot_events[-1].text == "Disarmed: mission complete"
    assert {EventKind.HOLD, EventKind.TAKEOVER, EventKind.LAND_REQUEST}.isdisjoint(
        kinds(result))


def test_a_delay_the_law_cannot_fly_holds_before_it_diverges() -> None:
    # 0.6 s of uplink delay the companion does not know of (its prediction covers only
    # the state's age): without supervision the loop swings past 2 m/s (6 m/s: the same
    # run, bounds lifted, in open air: nothing solid, no clearance rule, as its swings
    # reach the line); supervised it holds on the way. A delay it is told of is flown:
    # tests/test_safe_law.py. (0.4 s swung past 2 m/s too while the speed governor held
    # M - 0.1 m/s; held at M - 3 sigma of the estimate's velocity error it now flies 0.4 s
    # to the end at 0.92 m/s at most, and 0.5 s swings to 2.1 m/s.)
    unknown = Link(up=LinkQuality(delay_s=0.6), uplink_known=False)
    unbounded = Supervision(max_error_m=1e9, speed_margin_m_s=1e9)
    open_air = dataclasses.replace(SCENE, obstacles=None)
    wild = fly_finite_time(MISSION, open_air, link=unknown, supervision=unbounded,
                           max_time_s=40.0)
    assert max_speed_m_s(wild) > 1.5
    result = fly(link=unknown, max_time_s=40.0)
    hold = next(e for e in result.pilot_events if e.kind is EventKind.HOLD)
    assert_held(result, "m/s on" if "speed" in hold.text else "m on")  # whichever first
    assert max_speed_m_s(result) < 1.2  # 0.76 m/s: the swing grows on the slanting climb
    assert not result.outcome.touched_down


def _after(t_s: float, change: Callable[[Autopilot, VehicleState], VehicleState | None]):
    def read(ap: Autopilot) -> VehicleState | None:
        state = _state(ap)
        return change(ap, state) if ap.time_s > t_s else state
    return read


def _thinned(rate_hz: float):
    last = [-1.0]

    def change(ap: Autopilot, state: VehicleState) -> VehicleState | None:
        if state.time_s - last[0] < 1.0 / rate_hz - 1e-9:
            return None  # nothing new on the link
        last[0] = state.time_s
        return state
    return change


_frozen: dict[str, VehicleState] = {}


@pytest.mark.parametrize("change, reason", [
    (_thinned(4.0), "Hz (needs 10 Hz)"),  # ArduPilot through MAVProxy's stream reset
    (lambda ap, s: _frozen.setdefault("s", s), "s old"),  # the link froze
    (lambda ap, s: dataclasses.replace(s, time_s=s.time_s + 1.0), "in the future"),
    (lambda ap, s: dataclasses.replace(s, time_s=s.time_s - 0.3), "went back"),
    (lambda ap, s: dataclasses.replace(s, pos_enu_m=s.pos_enu_m + np.array([1.0, 0.0, 0.0])),
     "position jumped"),
], ids=["rate-4hz", "stale", "future", "back", "position-jump"])
def test_bad_state_holds_and_hands_back(change, reason: str) -> None:
    _frozen.clear()
    result = fly(state_of=_after(INSPECTING_S, change))
    assert_held(result, reason)
    hold = next(e for e in result.pilot_events if e.kind is EventKind.HOLD)
    assert INSPECTING_S < hold.time_s < INSPECTING_S + 2.0  # at once, not at the end


def test_an_operator_mode_change_stops_the_companion() -> None:
    def operator(ap: Autopilot) -> None:
        if ap.time_s > INSPECTING_S and ap.mode == FlightMode.OFFBOARD:
            ap.set_mode(FlightMode.POSCTL)
    result = fly(disturb=operator)
    takeovers = [e for e in result.pilot_events if e.kind is EventKind.TAKEOVER]
    assert [e.text for e in takeovers] == ["Mode changed to POSCTL: companion stops"]
    assert not result.completed and result.final_mode == FlightMode.POSCTL.value


def test_its_own_land_and_disarm_requests_finish_the_flight() -> None:
    # An autopilot that never disarms by itself (COM_DISARM_LAND 0): after touchdown
    # the pilot asks for LAND, then to disarm; its LAND is not an operator takeover.
    result = fly(params={"COM_DISARM_LAND": 0.0},
                 landing=Landing(land_fallback_s=2.0, disarm_fallback_s=2.0))
    order = [k for k in kinds(result) if k in (EventKind.LAND_REQUEST,
                                               EventKind.DISARM_REQUEST, EventKind.DISARMED,
                                               EventKind.TAKEOVER)]
    assert order == [EventKind.LAND_REQUEST, EventKind.DISARM_REQUEST, EventKind.DISARMED]
    assert result.completed and result.disarmed


def test_disarmed_in_flight_is_not_a_completed_mission() -> None:
    def kill(ap: Autopilot) -> None:
        if ap.time_s > INSPECTING_S and ap.armed:
            ap.terminate()
    result = fly(disturb=kill)
    last = result.pilot_events[-1]
    assert last.kind is EventKind.DISARMED and not last.data["completed"]
    assert last.text == "Disarmed before touchdown: mission not completed"
    assert not result.completed


def test_default_landing_waits_longer_than_the_autopilot() -> None:
    # PX4: land detector (~3 s) + COM_DISARM_LAND; ArduPilot: DISARM_DELAY 10 s.
    assert Landing.after_autopilot_disarm(2.0).land_fallback_s > 3.0 + 2.0
    assert Landing.after_autopilot_disarm(10.0).land_fallback_s > 10.0


def test_vehicle_clock_maps_wall_time_to_vehicle_time() -> None:
    # A vehicle at 4x, its answers' round trips 2 ms, one in three delayed by 40 ms:
    # the fit keeps to the fast ones.
    clock = VehicleClock()
    assert clock.now(0.0) is None
    rng = np.random.default_rng(1)
    for i in range(40):
        wall = 0.1 * i
        slow = 0.04 if i % 3 == 0 else 0.0
        rtt = 0.002 + slow + 0.0005 * rng.random()
        # stamped at the true mid-point for fast answers, late for delayed ones
        clock.add(wall, 10.0 + 4.0 * (wall + slow / 2), rtt)
    assert clock.now(4.0) == pytest.approx(10.0 + 16.0, abs=0.005)
    clock.add(4.1, 0.5, 0.002)  # the autopilot rebooted: its clock starts again
    assert clock.now(4.2) is None


def test_the_flight_step_gets_the_state_age_and_the_uplink_as_its_command_delay() -> None:
    # The law's latency compensation: the flight's step is given now_s - state.time_s
    # plus the uplink's delay, the time until its setpoint takes effect.
    from companion.controller import ControllerConfig
    from companion.mission_flight import FlightPlan, MissionFlight
    from companion.pilot import Pilot, PilotState, VehicleStatus
    from companion.trajectory import LAND_BELOW_GROUND_M, Leg

    ages: list[float | None] = []

    class Compensating(MissionFlight):
        def step(self, state, *, command_delay_s: float = 0.0):
            ages.append(command_delay_s)
            return super().step(state, command_delay_s=command_delay_s)

    plan = FlightPlan(legs=(Leg((0.0, 0.0, -LAND_BELOW_GROUND_M), 0.2),), ground_z_m=0.0,
                      lands=True)
    pilot = Pilot(Compensating(plan, ControllerConfig()))
    flying = VehicleStatus(armed=True, in_companion_mode=True, mode="OFFBOARD")

    def at(t_s: float) -> VehicleState:
        return VehicleState(t_s, np.array([0.0, 0.0, 0.5]), np.zeros(3))
    idle = pilot.step(at(0.0), None, 0.0, VehicleStatus(False, True, "OFFBOARD"))
    assert idle.setpoint is not None and idle.phase is None and not ages  # preflight
    first = pilot.step(at(0.02), None, 0.03, flying)
    assert pilot.state is PilotState.FLYING and first.phase == "descend"
    assert first.events[0].kind is EventKind.IN_CONTROL
    pilot.uplink_s = 0.05
    pilot.step(at(0.04), None, 0.11, flying)
    assert ages == pytest.approx([0.01, 0.07 + 0.05])
    assert pilot.step(at(0.04), None, 0.12, flying).setpoint is None  # nothing new


def test_a_vehicle_that_cannot_lift_off_is_handed_back_not_completed() -> None:
    # A hover thrust configured at half the true one: the take-off ramp's ceiling (1.4 x)
    # stays under what lifts the vehicle, so the thrust goes to zero and the pilot holds.
    config = ControllerConfig(hover_thrust=0.3576 * 0.5)
    result = fly(config=config, max_time_s=30.0)
    assert_held(result, "no lift-off")
    assert result.column("true_z").max() - result.column("true_z").min() < 0.01


def test_the_autopilot_reporting_its_estimate_sensors_failing_holds_the_flight() -> None:
    # PX4 SIH on a loaded machine: baro and magnetometer unhealthy in SYS_STATUS from
    # 1.5 s after arming, the vehicle on the pad; the flight went on, lifted off and EKF2
    # drove it to 1.2 m/s true. Reported for sensor_fault_s, the pilot holds; a fault that
    # clears sooner does not.
    from companion.controller import ControllerConfig
    from companion.mission_flight import FlightPlan, MissionFlight
    from companion.pilot import Pilot, PilotState, VehicleStatus
    from companion.trajectory import LAND_BELOW_GROUND_M, Leg

    plan = FlightPlan(legs=(Leg((0.0, 0.0, -LAND_BELOW_GROUND_M), 0.2),), ground_z_m=0.0,
                      lands=True)
    pilot = Pilot(MissionFlight(plan, ControllerConfig()))
    ok = VehicleStatus(armed=True, in_companion_mode=True, mode="OFFBOARD")
    failing = VehicleStatus(armed=True, in_companion_mode=True, mode="OFFBOARD",
                            sensor_faults=("barometer", "magnetometer"))

    def at(t_s: float) -> VehicleState:
        return VehicleState(t_s, np.array([0.0, 0.0, 0.5]), np.zeros(3))
    pilot.step(at(0.0), None, 0.0, VehicleStatus(False, True, "OFFBOARD"))
    t = 0.02
    for status, duration_s in ((ok, 0.2), (failing, 0.4), (ok, 0.1), (failing, 0.4)):
        end = t + duration_s
        while t < end:
            step = pilot.step(at(t), None, t, status)
            assert step.setpoint is not None, (t, step.events)
            t += 0.02
    assert pilot.state is PilotState.FLYING  # never 0.5 s in a row
    held = []
    while t < 3.0 and not held:
        held = [e for e in pilot.step(at(t), None, t, failing).events
                if e.kind is EventKind.HOLD]
        t += 0.02
    assert held and "the autopilot reports barometer, magnetometer failing" in held[0].text
    assert not pilot.outcome.completed
