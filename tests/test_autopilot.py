"""Autopilot behaviour without transport: modes, arming, failsafes, missions."""

from __future__ import annotations

import numpy as np
import pytest

from missions.frames import DEFAULT_ORIGIN
from missions.plan_file import load_plan
from missions.scenarios import PATH, scenario_path
from missions.wire.constants import LandedState, Result
from sitl.autopilot import AttitudeTarget, Autopilot, FlightMode
from sitl.params import ParamStore
from sitl.position_control import PositionSetpoint


def make(**params: float) -> Autopilot:
    return Autopilot(ParamStore(params), origin=DEFAULT_ORIGIN)


def fly(ap: Autopilot, seconds: float, until=None) -> None:
    for _ in range(round(seconds / ap.tick_s)):
        ap.tick()
        if until is not None and until(ap):
            return


def texts(ap: Autopilot) -> list[str]:
    return [t.text for t in ap.texts]


def test_takeoff_hold_land_disarm() -> None:
    ap = make()
    assert ap.arm().ok
    assert ap.takeoff().ok
    fly(ap, 12.0)
    assert ap.mode == FlightMode.HOLD  # PX4: take-off ends in loiter
    assert ap.landed_state == LandedState.IN_AIR
    assert ap.est.pos_enu_m[2] == pytest.approx(1.5, abs=0.01)  # MIS_TAKEOFF_ALT
    heights = []
    for _ in range(250 * 3):
        ap.tick()
        heights.append(ap.est.pos_enu_m.copy())
    assert np.abs(np.array(heights) - [0.0, 0.0, 1.5]).max() < 0.05
    assert ap.set_mode(FlightMode.LAND).ok
    fly(ap, 20.0, until=lambda a: not a.armed)
    assert not ap.armed
    assert ap.est.pos_enu_m[2] == pytest.approx(0.0, abs=1e-9)
    assert "Landing detected" in texts(ap)
    assert "Disarmed by auto disarm on land" in texts(ap)


def test_auto_disarm_on_land_waits_for_the_thrust_to_be_cut() -> None:
    # PX4: COM_DISARM_LAND counts from the land detector's "landed", which needs the thrust
    # at its minimum. An offboard vehicle on the ground at 0.94 x the hover thrust (a
    # companion still confirming its touchdown) was disarmed 2.0 s after contact.
    ap = make()
    assert ap.arm().ok and ap.takeoff().ok
    fly(ap, 12.0)
    hover = ap.params["MPC_THR_HOVER"]
    level = ap.est.q_wxyz.copy()

    def offboard(thrust: float, seconds: float, until=None) -> None:
        for _ in range(round(seconds / ap.tick_s)):
            ap.offboard_attitude(AttitudeTarget(level, thrust))
            ap.tick()
            if until is not None and until(ap):
                return

    offboard(0.9 * hover, 0.5)
    assert ap.set_mode(FlightMode.OFFBOARD).ok
    offboard(0.9 * hover, 20.0, until=lambda a: a.vehicle.on_ground)  # sinks onto it
    assert ap.vehicle.on_ground and ap.armed
    contact_s = ap.time_s
    offboard(0.94 * hover, 5.0)
    assert ap.armed and ap.on_ground  # landed, but the motors still carry most of it
    cut_s = ap.time_s
    offboard(0.0, 5.0, until=lambda a: not a.armed)
    assert not ap.armed and "Disarmed by auto disarm on land" in texts(ap)
    assert ap.time_s - cut_s == pytest.approx(ap.params["COM_DISARM_LAND"], abs=0.05)
    assert ap.time_s - contact_s > 5.0


def test_a_mission_landed_at_its_end_idles_the_motors() -> None:
    # The NAV_LAND's descent setpoint was held on the ground (0.33 thrust) until disarmed.
    ap = Autopilot(ParamStore(), origin=DEFAULT_ORIGIN, spawn_enu_m=PATH.takeoff_start_enu_m,
                   ground_height_m=pad_height)
    ap.set_mission(list(load_plan(scenario_path("scenario1")).items))
    assert ap.set_mode(FlightMode.MISSION).ok and ap.arm().ok
    fly(ap, 40.0, until=lambda a: a._took_off and a.on_ground)
    assert ap.on_ground and ap.armed
    landed_s = ap.time_s
    thrusts = []
    for _ in range(round(1.0 / ap.tick_s)):
        ap.tick()
        thrusts.append(ap.thrust_sp)
    assert max(thrusts[1:]) == 0.0
    fly(ap, 5.0, until=lambda a: not a.armed)
    assert not ap.armed
    assert ap.time_s - landed_s == pytest.approx(ap.params["COM_DISARM_LAND"], abs=0.05)


def test_climb_speed_respects_the_takeoff_speed() -> None:
    ap = make()
    ap.arm()
    ap.takeoff()
    vz = []
    for _ in range(250 * 8):
        ap.tick()
        vz.append(ap.vehicle.state[5])
    assert max(vz) < ap.params["MPC_TKO_SPEED"] * 1.1


def test_arming_refused_with_reasons() -> None:
    ap = make()
    assert ap.set_mode(FlightMode.MISSION).result == Result.DENIED  # no mission
    ap.set_mode(FlightMode.LAND)
    outcome = ap.arm()
    assert outcome.result == Result.DENIED
    assert "LAND" in outcome.reason
    assert ap.arm(force=True).ok  # 21196 skips the checks


def test_disarm_refused_in_flight_unless_forced() -> None:
    ap = make()
    ap.arm()
    ap.takeoff()
    fly(ap, 6.0)
    assert ap.disarm().result == Result.DENIED
    assert ap.armed
    assert ap.disarm(force=True).ok


def test_auto_disarm_without_takeoff() -> None:
    ap = make(COM_DISARM_PRFLT=2.0)
    ap.arm()
    fly(ap, 3.0)
    assert not ap.armed


def test_parameters_set_between_ticks_apply_at_the_next_tick() -> None:
    """The autopilot reads its per-tick parameters once per change (PARAM_SET ends in
    ParamStore.set): a value set between ticks must still be the one flown."""
    ap = make(COM_DISARM_PRFLT=10.0)
    ap.arm()
    fly(ap, 1.0)
    assert ap.armed
    ap.params.set("COM_DISARM_PRFLT", 0.5)  # already exceeded: disarms at the next tick
    ap.tick()
    assert not ap.armed
    ap = make(SIM_BAT_TIME=36000.0)
    ap.arm()
    ap.tick()
    ap.params.set("SIM_BAT_TIME", 10.0)
    ap.params.set("MPC_THR_HOVER", 0.5)
    before = ap.battery_remaining
    ap.tick()  # on the ground the thrust setpoint is the 0.05 floor of the load
    assert before - ap.battery_remaining == pytest.approx(0.05 / 0.5 * ap.tick_s / 10.0)
    assert "Low battery, return advised" not in texts(ap)
    ap.params.set("BAT_LOW_THR", 0.5)
    ap.params.set("BAT_CRIT_THR", 0.3)
    ap.battery_remaining = 0.4
    ap.tick()
    assert "Low battery, return advised" in texts(ap)


def test_noise_parameters_set_between_ticks_apply_at_the_next_tick() -> None:
    ap = make()
    ap.tick()
    assert np.array_equal(ap.est.pos_enu_m, ap.vehicle.state[0:3])
    ap.params.set("SIM_GPS_NOISE", 0.5)
    ap.tick()
    assert not np.array_equal(ap.est.pos_enu_m, ap.vehicle.state[0:3])
    ap.params.set("SIM_GPS_NOISE", 0.0)
    ap.tick()
    assert np.array_equal(ap.est.pos_enu_m, ap.vehicle.state[0:3])


def stream_hover(ap: Autopilot, seconds: float) -> None:
    target = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), ap.params["MPC_THR_HOVER"] * 1.05)
    for i in range(round(seconds / ap.tick_s)):
        if i % 5 == 0:  # 50 Hz
            ap.offboard_attitude(target)
        ap.tick()


def test_offboard_needs_a_stream_then_fails_safe_to_hold_then_land() -> None:
    ap = make(COM_OBL_LAND_T=2.0)
    assert ap.set_mode(FlightMode.OFFBOARD).result == Result.DENIED
    stream_hover(ap, 0.2)
    assert ap.set_mode(FlightMode.OFFBOARD).ok
    assert ap.arm().ok
    stream_hover(ap, 3.0)
    assert ap.est.pos_enu_m[2] > 0.1  # climbing on 105 % hover thrust
    fly(ap, 1.5)  # setpoints stop
    assert ap.mode == FlightMode.HOLD
    assert "Failsafe: offboard setpoints lost" in texts(ap)
    fly(ap, 2.0)
    assert ap.mode == FlightMode.LAND
    assert "Failsafe: hold timed out, landing" in texts(ap)


def test_offboard_position_target() -> None:
    ap = make()
    target = PositionSetpoint(np.array([0.5, -0.5, 1.0]), yaw_rad=0.3)
    for _ in range(3):
        ap.offboard_position(target)
        ap.tick()
    assert ap.set_mode(FlightMode.OFFBOARD).ok
    ap.arm()
    for i in range(250 * 15):
        if i % 5 == 0:
            ap.offboard_position(target)
        ap.tick()
    assert np.allclose(ap.est.pos_enu_m, target.pos_enu_m, atol=0.01)


def pad_height(x: float, y: float) -> float:
    pad_x, pad_y, _ = PATH.takeoff_start_enu_m
    return PATH.pad_height_m if abs(x - pad_x) < 0.3 and abs(y - pad_y) < 0.3 else 0.0


def test_scenario1_flown_by_auto_mission() -> None:
    """The paper's Scenario 1 flown by the autopilot's own cascade (the baseline)."""
    ap = Autopilot(ParamStore(), origin=DEFAULT_ORIGIN, spawn_enu_m=PATH.takeoff_start_enu_m,
                   ground_height_m=pad_height)
    ap.set_mission(list(load_plan(scenario_path("scenario1")).items))
    assert ap.set_mode(FlightMode.MISSION).ok
    assert ap.arm().ok
    track = []
    reached = []
    for _ in range(250 * 40):
        ap.tick()
        track.append(ap.est.pos_enu_m.copy())
        reached += [seq for kind, seq in ap.mission_events if kind == "reached"]
        ap.mission_events.clear()
        if not ap.armed:
            break
    track = np.array(track)
    assert not ap.armed  # landed and disarmed by itself
    assert reached == [0, 1, 2, 3, 4, 5]
    assert np.allclose(track[-1], PATH.landing_enu_m, atol=0.02)
    # while inspecting, the vehicle stays on the line x = 1.2 at z = 1.5
    # from 0.2 m on: the waypoint is accepted 0.1 m before the slanting climb's end, and the
    # cascade turns in and settles x within the next 0.1 m (1 cm at y = 0.1, 4 mm at 0.2)
    inspecting = (track[:, 1] > 0.2) & (track[:, 1] < 1.4)
    assert np.abs(track[inspecting, 0] - 1.2).max() < 0.01
    assert np.abs(track[inspecting, 2] - 1.5).max() < 0.02
    assert track[:, 2].min() >= 0.0


@pytest.mark.parametrize("above_home_m", [0.1, 150.0, 1e30])
def test_takeoff_altitude_out_of_range_is_denied(above_home_m: float) -> None:
    ap = make()
    ap.arm()
    outcome = ap.takeoff(ap.home_alt_amsl_m + above_home_m)
    assert outcome.result == Result.DENIED
    assert "outside" in outcome.reason
    assert ap.mode != FlightMode.TAKEOFF


@pytest.mark.parametrize("action, mode", [(1, FlightMode.HOLD), (2, FlightMode.RTL)])
def test_gcs_link_loss_failsafe(action: int, mode: FlightMode) -> None:
    ap = make(NAV_DLL_ACT=action, COM_DL_LOSS_T=2.0)
    ap.arm()
    ap.takeoff()
    for _ in range(250 * 10):  # the GCS talks through the take-off and a second of hold...
        ap.note_gcs_heartbeat()
        ap.tick()
    assert ap.mode == FlightMode.HOLD and not ap.failsafe_active
    fly(ap, 2.5)  # ...then goes silent
    assert ap.mode == mode
    assert "Failsafe: GCS link lost" in texts(ap)


def test_gcs_link_loss_is_ignored_when_disabled() -> None:
    ap = make(COM_DL_LOSS_T=1.0)  # NAV_DLL_ACT 0, PX4's default
    ap.note_gcs_heartbeat()
    ap.arm()
    ap.takeoff()
    fly(ap, 12.0)
    assert ap.mode == FlightMode.HOLD and not ap.failsafe_active
