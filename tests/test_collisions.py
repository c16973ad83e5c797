"""Collisions (missions.collision) and the companion's clearance rule (companion.clearance).

A mission through the conductor (the paper's path, its pad under the line) crashes in
the SITL process and in lockstep; the companion refuses it before arming; a gust that
pushes the vehicle toward the line in flight makes the companion hold.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.clearance import ClearanceRule, KnownLine, path_clearance_m, point_clearance_m
from companion.inspection import InspectionConfig
from companion.mission_flight import plan_flight
from companion.trajectory import waypoints_from_mission
from lockstep.campaigns.flight import measure
from lockstep.runner import Scene, fly_auto_mission, fly_finite_time
from lockstep.scenes import scene_from_world
from missions.collision import Obstacles, segment_segment_distance_m
from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Frame, Mission, MissionError, MissionItem
from missions.plan_file import load_plan
from missions.scenarios import PATH, SCENARIOS, scenario_path
from missions.scenarios_build import build_mission
from missions.world import bundled_world_names, resolve_world
from tests.mavlink_peer import _text, gcs_peer
from tests.scripted_autopilot import ScriptedAutopilot
from tests.test_companion_dialects import companion_against, free_udp_port

M = mavlink2
UNDER_THE_LINE = (1.2, 0.0, 0.0)  # the paper's take-off point, on the ground
# The paper's path as it was: take-off and landing straight under the inspection leg.
THROUGH_PATH = dataclasses.replace(
    PATH, takeoff_start_enu_m=(1.2, 0.0, 0.0), climb_end_enu_m=(1.2, 0.0, 1.5),
    descent_start_enu_m=(1.2, 1.5, 1.5), landing_enu_m=(1.2, 1.5, 0.0))


def through_the_conductor() -> Mission:
    return build_mission(dataclasses.replace(SCENARIOS["scenario1"], path=THROUGH_PATH))


def scene_under_the_line() -> Scene:
    world = resolve_world("scenario1")
    return dataclasses.replace(scene_from_world(world), spawn_enu_m=UNDER_THE_LINE)


# --- geometry ----------------------------------------------------------------------------


def test_contact_with_each_kind_of_solid() -> None:
    world = resolve_world("scenario2")  # conductor at x = 1.2, z = 0.6; pylons; an object
    solids = Obstacles(world)
    r = 0.2
    assert solids.contact((1.2, 0.5, 1.5), r) is None  # the inspection pose: 0.9 m above
    hit = solids.contact((1.2, 0.0, 0.4), r)
    assert hit is not None and hit.kind == "conductor" and hit.what == "conductor 0"
    assert hit.point_enu_m == pytest.approx((1.2, 0.0, 0.59))  # the surface, not the axis
    assert solids.contact((1.2, 0.0, 0.6 - r - 0.01 - 1e-3), r) is None  # just clear
    pylon = world.pylons[0]
    hit = solids.contact((pylon.position_xy_m[0] + 0.2, pylon.position_xy_m[1], 0.3), r)
    assert hit is not None and hit.kind == "pylon"
    obj = world.objects[0]
    # 0.25 m beside the object: outside the conductor's 0.21 m, inside the object's 0.275 m
    hit = solids.contact((obj.position_m[0] + 0.25, obj.position_m[1], obj.position_m[2]), r)
    assert hit is not None and hit.kind == "object" and hit.what == "object 0 (vegetation)"
    assert solids.contact((0.25, 0.0, 0.3), r) is None  # on the pad beside the line
    assert solids.contact((1.2, 0.0, 0.4), 0.0) is None  # SIM_COL_RADIUS 0: no collisions


def test_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        p0, p1, q0, q1 = rng.uniform(-1.0, 1.0, (4, 3))
        d, cp, cq = segment_segment_distance_m(p0, p1, q0, q1)
        s = np.linspace(0.0, 1.0, 401)
        a, b = p0 + s[:, None] * (p1 - p0), q0 + s[:, None] * (q1 - q0)
        dense = np.linalg.norm(a[:, None] - b[None], axis=2).min()
        assert d <= dense + 1e-12 and dense - d < 0.01
        assert np.linalg.norm(cp - cq) == pytest.approx(d)


@pytest.mark.parametrize("name", bundled_world_names())
def test_the_bundled_path_keeps_clear_of_every_bundled_line(name: str) -> None:
    line = KnownLine.from_world(resolve_world(name))
    mission = load_plan(scenario_path("scenario1"))
    start = np.array(PATH.takeoff_start_enu_m)
    legs = waypoints_from_mission(mission, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m + 0.3, start,
                                  ground_z_m=0.3)
    near = path_clearance_m([start, *[leg.target_m for leg in legs]], line)
    assert near is not None and near.distance_m > 0.59, near  # 0.62 m (0.60 m sagging)
    assert point_clearance_m(PATH.inspection_start_enu_m, line) > 0.85
    old = path_clearance_m([THROUGH_PATH.takeoff_start_enu_m,
                            THROUGH_PATH.inspection_start_enu_m], line)
    assert old is not None and old.distance_m < 0.05  # the paper's climb meets the line


# --- crashes -------------------------------------------------------------------------------


def test_lockstep_crash_through_the_conductor_ends_the_flight(tmp_path) -> None:
    scene = scene_under_the_line()
    result = fly_finite_time(through_the_conductor(), scene, min_clearance_m=None,
                             max_time_s=30.0, run_dir=tmp_path / "ft")
    assert result.crash is not None and result.crash.contact.kind == "conductor"
    x, y, z = result.crash.contact.position_enu_m
    assert (x, y) == pytest.approx((1.2, 0.0), abs=0.01) and 0.35 < z < 0.45  # 0.21 m below
    assert not result.completed and result.outcome is not None
    assert result.outcome.reason.startswith("crashed: hit conductor 0 at (1.20, 0.00, 0.")
    assert result.rows[-1]["time_s"] < result.crash.time_s + 1.0  # the flight ends there
    summary = json.loads((tmp_path / "ft" / "summary.json").read_text())
    assert summary["crash"]["what"] == "conductor 0" and not summary["completed"]
    row = measure(result, resolve_world("scenario1"), InspectionConfig())
    assert row["status"] == "crashed" and row["crash"].startswith("conductor 0 at (1.20")
    assert row["crash_kind"] == "conductor" and row["crash_z_m"] == pytest.approx(z)
    assert row["min_clearance_true_m"] < 0.22

    cascade = fly_auto_mission(through_the_conductor(), scene, max_time_s=30.0)
    assert cascade.crash is not None and cascade.crash.contact.kind == "conductor"
    assert not cascade.completed and not cascade.landed and cascade.disarmed


def test_the_bundled_scenario_flies_clear_and_reports_its_clearance() -> None:
    world = resolve_world("scenario1")
    result = fly_finite_time(load_plan(scenario_path("scenario1")), scene_from_world(world))
    assert result.completed and result.crash is None
    row = measure(result, world, InspectionConfig())
    assert row["status"] == "completed"
    assert 0.59 < row["min_clearance_true_m"] < 0.65  # the slanting climb's 0.62 m
    assert result.min_clearance_true_m == pytest.approx(row["min_clearance_true_m"], abs=0.01)


@pytest.mark.integration
def test_sitl_process_crashes_on_a_mission_through_the_conductor(start_sitl) -> None:
    sitl = start_sitl("--world", "scenario1", "--no-camera", "--speedup", "4",
                      "--spawn", "1.2,0,0,90")
    wire = through_the_conductor().to_wire()
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission([M.MAVLink_mission_item_int_message(1, 1, *w)
                                   for w in wire]) == M.MAV_MISSION_ACCEPTED
        assert gcs.set_mode(4, 4).result == M.MAV_RESULT_ACCEPTED  # AUTO.MISSION
        mark = gcs.mark()
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        crash = gcs.wait("STATUSTEXT", since=mark, timeout_s=30.0, what="of the crash",
                         where=lambda m: "Crash: hit conductor 0" in _text(m.text))
        assert crash.severity == M.MAV_SEVERITY_CRITICAL
        assert "motors stopped" in _text(crash.text)
        where = gcs.wait_text("Crash at (1.20, 0.00, 0.", since=mark)  # centre of mass, ENU
        assert 0.35 < float(where.split(", ")[2].split(")")[0]) < 0.45
        # it stays down: disarmed, and arming is refused with the reason
        beat = gcs.heartbeat_of_autopilot(since=gcs.mark())
        assert not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert beat.system_status == M.MAV_STATE_EMERGENCY
        gcs.wait_sim(2.0)
        position = gcs.wait("LOCAL_POSITION_NED", since=gcs.mark())
        assert -position.z < 0.05  # fallen to the ground (NED down; home on the ground)
        mark = gcs.mark()
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
        gcs.wait_text("vehicle crashed", since=mark)


# --- the clearance rule ------------------------------------------------------------------


def test_the_companion_refuses_a_mission_through_the_conductor_before_arming() -> None:
    scene = scene_under_the_line()
    with pytest.raises(MissionError, match=r"item 0: passes 0\.000 m from conductor 0 .*"
                                           r"minimum clearance of 0\.3 m \(--min-clearance\)"):
        fly_finite_time(through_the_conductor(), scene)  # raises before anything arms
    line = KnownLine.from_world(resolve_world("scenario1"))
    mission = load_plan(scenario_path("scenario1"))
    kwargs = dict(origin=DEFAULT_ORIGIN, home_alt_amsl_m=DEFAULT_ORIGIN.alt_m + 0.3,
                  home_enu_m=np.array(PATH.takeoff_start_enu_m),
                  start_enu_m=np.array(PATH.takeoff_start_enu_m),
                  config=fly_config())
    plan_flight(mission, clearance=ClearanceRule(line, 0.3), **kwargs)  # 0.62 m: flown
    with pytest.raises(MissionError, match=r"item 2: passes 0\.620 m from conductor 0"):
        plan_flight(mission, clearance=ClearanceRule(line, 0.65), **kwargs)
    for bad in (0.0, -1.0, math.nan, 1e3):
        with pytest.raises(ValueError, match="min_clearance_m"):
            ClearanceRule(line, bad)


@pytest.mark.parametrize(("estimate", "coverage", "required_m", "flown"), [
    ("gps", 3.0, 0.78, False),   # 0.3 + 3 x 0.16: the bundled 0.62 m path refused
    ("rtk", 3.0, 0.36, True),
    ("mocap", 3.0, 0.306, True),
    ("gps", 0.0, 0.3, True),     # the bare minimum, by the operator's choice
])
def test_the_clearance_rule_keeps_the_declared_estimates_position_error(
        estimate: str, coverage: float, required_m: float, flown: bool) -> None:
    line = KnownLine.from_world(resolve_world("scenario1"))
    rule = ClearanceRule.for_estimate(line, estimate, coverage=coverage)
    assert rule.required_m == pytest.approx(required_m)
    mission = load_plan(scenario_path("scenario1"))
    kwargs = dict(origin=DEFAULT_ORIGIN, home_alt_amsl_m=DEFAULT_ORIGIN.alt_m + 0.3,
                  home_enu_m=np.array(PATH.takeoff_start_enu_m),
                  start_enu_m=np.array(PATH.takeoff_start_enu_m), config=fly_config())
    near = (1.2 - 0.7, 0.75, 0.6)  # 0.7 m west of the conductor, at its height
    if flown:
        plan_flight(mission, clearance=rule, **kwargs)
        assert rule.violation(near) is None
    else:
        with pytest.raises(MissionError, match=r"item 2: passes 0\.620 m from conductor 0 .*"
                           r"inside the clearance of 0\.78 m: the minimum 0\.3 m "
                           r"\(--min-clearance\) and 3 x the 0\.16 m position error of a "
                           r"gps-grade estimate \(--estimate, --clearance-coverage\)"):
            plan_flight(mission, clearance=rule, **kwargs)
        assert "0.700 m from the conductor, inside the clearance of 0.78 m" in \
            rule.violation(near)
        with pytest.raises(MissionError, match="gps-grade"):  # the lockstep's rule alike
            fly_finite_time(mission, scene_from_world(resolve_world("scenario1")),
                            clearance_estimate=estimate)
    for bad in (-0.1, math.nan, 7.0):
        with pytest.raises(ValueError, match="coverage"):
            ClearanceRule.for_estimate(line, estimate, coverage=bad)
    with pytest.raises(ValueError, match="estimate must be one of gps, rtk, mocap"):
        ClearanceRule.for_estimate(line, "baro")


def test_the_declared_position_errors_are_the_sitls_profiles_of_the_same_names() -> None:
    from companion.estimates import ESTIMATE_KINDS, ESTIMATE_POSITION_ERROR_STD_M
    from sitl.sensors import ESTIMATOR_PROFILES
    assert set(ESTIMATE_POSITION_ERROR_STD_M) == set(ESTIMATE_KINDS)
    for kind, std in ESTIMATE_POSITION_ERROR_STD_M.items():
        profile = ESTIMATOR_PROFILES[kind]
        assert std == (profile["SIM_EKF_POS_STD"], profile["SIM_EKF_POS_STD"],
                       profile["SIM_EKF_HGT_STD"]), kind


def fly_config():  # the lockstep's default controller configuration
    from companion.controller import ControllerConfig
    return ControllerConfig()


def alongside_the_line() -> Mission:
    """Inspection leg 0.4 m west of the conductor, at its height + 0.1 m: clear of 0.3 m."""
    def at(enu: tuple[float, float, float], command: Command, **params: float) -> MissionItem:
        lat, lon, _ = DEFAULT_ORIGIN.enu_to_geodetic(np.array(enu))
        return MissionItem(command=command, frame=Frame.GLOBAL_RELATIVE_ALT, x=lat, y=lon,
                           z=enu[2] - 0.3, **params)
    return Mission(items=(
        at((0.25, 0.0, 1.0), Command.NAV_TAKEOFF),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0,
                    param2=0.2, param3=-1.0, param4=0.0),
        at((0.8, 0.0, 0.7), Command.NAV_WAYPOINT, param2=0.1),
        at((0.8, 1.5, 0.7), Command.NAV_WAYPOINT, param2=0.1),
        at((0.25, 1.5, 0.0), Command.NAV_LAND)),
        planned_home=DEFAULT_ORIGIN.enu_to_geodetic(np.array(PATH.takeoff_start_enu_m)))


def test_a_gust_toward_the_line_makes_the_companion_hold() -> None:
    scene = scene_from_world(resolve_world("scenario1"))
    calm = fly_finite_time(alongside_the_line(), scene)
    assert calm.completed and calm.min_clearance_true_m > 0.38

    gust_at_s: list[float] = []

    def gust(ap) -> None:  # 6 m/s toward the line (East) from the middle of the leg on
        if float(ap.est.pos_enu_m[1]) > 0.75 and not gust_at_s:
            ap.params.set("SIM_WIND_E", 6.0)
            gust_at_s.append(ap.time_s)

    result = fly_finite_time(alongside_the_line(), scene, disturb=gust, max_time_s=40.0)
    holds = [e for e in result.pilot_events if e.kind.value == "hold"]
    assert len(holds) == 1 and result.crash is None and not result.completed
    assert gust_at_s and holds[0].time_s > gust_at_s[0]
    assert "from the conductor, inside the minimum clearance of 0.3 m" in holds[0].text
    assert result.final_mode == "HOLD"  # asked of the autopilot: it holds, the pilot's hands


@pytest.mark.integration
def test_the_companion_process_refuses_a_path_through_the_known_line(tmp_path) -> None:
    # A scripted PX4 at the origin serves the paper's mission: the climb beside the line,
    # the descent at (1.2, 1.5) straight through it. --world tells the companion the line.
    peer = ScriptedAutopilot(free_udp_port(), autopilot=M.MAV_AUTOPILOT_PX4,
                             mission=through_the_conductor().to_wire(), home_at_seq0=False,
                             params={"MPC_THR_HOVER": 0.36})
    with companion_against(peer, tmp_path, "--start", "--arm", "--world", "scenario1") as proc:
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert "mission refused: item 5: passes 0.000 m from conductor 0 at (1.20, 1.50, 0.60)" \
        in out
    assert not any(m.get_type() == "COMMAND_LONG" and
                   m.command == M.MAV_CMD_COMPONENT_ARM_DISARM for m in peer.received)
    assert not peer.sent("SET_ATTITUDE_TARGET")


@pytest.mark.integration
def test_the_companion_process_refuses_the_bundled_path_on_a_gps_grade_estimate(
        tmp_path) -> None:
    # Scenario 1's own plan passes 0.62 m from the conductor from its pad (0.46 m from
    # the scripted vehicle's origin): inside 0.78 m on the default --estimate gps,
    # refused before arming with the options that set it.
    peer = ScriptedAutopilot(free_udp_port(), autopilot=M.MAV_AUTOPILOT_PX4,
                             mission=load_plan(scenario_path("scenario1")).to_wire(),
                             home_at_seq0=False, params={"MPC_THR_HOVER": 0.36})
    with companion_against(peer, tmp_path, "--start", "--arm", "--world", "scenario1") as proc:
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert "mission refused: item 2: passes 0.461 m from conductor 0" in out
    assert "inside the clearance of 0.78 m" in out and "(--estimate, --clearance-coverage)" in out
    assert not any(m.get_type() == "COMMAND_LONG" and
                   m.command == M.MAV_CMD_COMPONENT_ARM_DISARM for m in peer.received)
