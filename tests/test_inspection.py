"""The interruption protocol's state machine, flown on the simulated vehicle in lockstep.

Perception here is the world's ground truth (lockstep.oracle), altered per test to
produce each edge: object on / off the line, object lost during the approach, line
lost and found, line lost for good, a line seen beside the planned path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.inspection import InspectionConfig, Perception
from lockstep.oracle import oracle_perception
from lockstep.runner import PERCEPTION_LEAD_S, PERCEPTION_RATE_HZ, RunResult, fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import PATH, scenario_path
from missions.world import load_world, world_path

MISSION = load_plan(scenario_path("scenario2"))
FAST = InspectionConfig(dwell_s=0.3, search_timeout_s=3.0, object_lost_timeout_s=1.0)


def fly(world_name: str, alter=None, protocol: InspectionConfig = FAST, *,
        solid: bool = True) -> RunResult:
    """``solid=False``: nothing to collide with and no clearance rule."""
    world = load_world(world_path(world_name))
    perceive = oracle_perception(world)

    def perception(ap):
        seen = perceive(ap)
        return alter(ap, seen) if alter else seen

    scene = bundled_scene(world_name)
    if not solid:
        scene = dataclasses.replace(scene, obstacles=None)
    return fly_finite_time(MISSION, scene, perception=perception,
                           protocol=protocol, max_time_s=90.0)


def states(result: RunResult) -> list[str]:
    return [text for _, text in result.events if not text.startswith("Phase:")]


def test_object_on_the_line_approach_inspect_resume_land() -> None:
    world = load_world(world_path("scenario2"))
    result = fly("scenario2")
    assert states(result) == [
        "State: TRACK", "Object 1 on the line: APPROACH", "State: INSPECT at the hover point",
        "State: RESUME past the object", "State: TRACK", "State: LANDED"]
    assert result.landed and result.disarmed
    inspection = result.inspection
    target = np.array(world.objects[0].position_m) + np.array(FAST.hover_offset_m)
    hover = np.array([p for _, p in inspection.hover_log])
    assert np.linalg.norm(hover.mean(axis=0) - target) < 0.01
    assert np.abs(hover - target).max() < 0.02
    yaws = [math.degrees(c.yaw_rad) for c in inspection.captures]
    assert yaws == pytest.approx([90.0, 50.0, 130.0, 90.0], abs=1e-6)
    assert {c.object_id for c in inspection.captures} == {1}
    # the velocity limit holds in every phase, the detours included
    for axis in "xyz":
        assert max(abs(r[f"vel_{axis}"]) for r in result.rows) < 0.5
    # the reference is continuous through the replanning (no jumps between samples)
    ref = np.array([[r["ref_x"], r["ref_y"], r["ref_z"]] for r in result.rows])
    assert np.abs(np.diff(ref, axis=0)).max() < 0.5 * 0.02  # < M * control period


def test_object_off_the_line_is_logged_and_flight_goes_on() -> None:
    result = fly("scenario2_off_line")
    assert "Object 1 off the line: logged" in states(result)
    assert not any("APPROACH" in s for s in states(result))
    assert result.landed
    assert not result.inspection.captures


def test_object_lost_during_approach_resumes_the_mission() -> None:
    def hide_after_first_sighting(ap, seen: Perception) -> Perception:
        if seen.objects and ap.time_s > hide_after_first_sighting.first + 0.5:
            return dataclasses.replace(seen, objects=())
        if seen.objects and hide_after_first_sighting.first == math.inf:
            hide_after_first_sighting.first = ap.time_s
        return seen
    hide_after_first_sighting.first = math.inf

    result = fly("scenario2", hide_after_first_sighting)
    assert "Object 1 lost during approach: resuming" in states(result)
    assert not any("INSPECT" in s for s in states(result))
    assert result.landed


def _wandering(amplitude_m: float, rate_rad_s: float):
    """The object's fix wandering as on a GPS-grade estimate (the estimate's error moves
    every fix it back-projects): each frame refines the hover point by more than 1 cm."""
    def alter(ap, seen: Perception) -> Perception:
        t = ap.time_s
        shift = amplitude_m * np.array([math.sin(rate_rad_s * t), math.cos(1.3 * rate_rad_s * t),
                                        0.0])
        return dataclasses.replace(seen, objects=tuple(
            dataclasses.replace(o, pos_enu_m=o.pos_enu_m + shift) for o in seen.objects))
    return alter


SETTLE = dataclasses.replace(FAST, settle_timeout_s=2.0, approach_timeout_s=6.0)


def test_a_wandering_fix_settles_within_the_looser_tolerance_and_is_inspected() -> None:
    # Before the settle timeout the approach waited for the end of the latest replan,
    # which a refinement every frame pushed out for ever (lockstep scenario2-outdoor
    # seed 6: APPROACH at 15.8 s, nothing more until the 120 s limit).
    result = fly("scenario2", _wandering(0.03, 2.0), SETTLE)
    assert "State: INSPECT at the hover point" in states(result), states(result)
    event = next(e for e in result.inspection.history if e.text.startswith("State: INSPECT"))
    assert event.data["hover_error_m"] < SETTLE.hover_tolerance_max_m
    assert event.data["settled_after_s"] <= SETTLE.settle_timeout_s + 0.1
    assert len(result.inspection.captures) == len(SETTLE.inspect_yaws_rad)
    assert result.landed


def test_the_same_object_confirmed_again_under_a_new_id_is_still_the_target() -> None:
    # On a GPS-grade estimate the debouncer may lose the object's track during the
    # approach and confirm it again under another id (lockstep scenario2-outdoor seed 3:
    # "Object 1 lost during approach", nothing inspected).
    def new_id_after_first_sighting(ap, seen: Perception) -> Perception:
        if seen.objects and new_id_after_first_sighting.first == math.inf:
            new_id_after_first_sighting.first = ap.time_s
        if ap.time_s > new_id_after_first_sighting.first + 0.5:
            return dataclasses.replace(seen, objects=tuple(
                dataclasses.replace(o, object_id=o.object_id + 100) for o in seen.objects))
        return seen
    new_id_after_first_sighting.first = math.inf

    result = fly("scenario2", new_id_after_first_sighting)
    assert "State: INSPECT at the hover point" in states(result), states(result)
    assert not any("lost during approach" in s for s in states(result))
    assert len(result.inspection.captures) == len(FAST.inspect_yaws_rad)
    assert result.landed


def test_a_hover_point_never_held_is_given_up_and_the_mission_resumes() -> None:
    result = fly("scenario2", _wandering(0.3, 3.0), SETTLE, solid=False)
    given_up = [s for s in states(result) if "not inspected: hover point not held" in s]
    assert given_up, states(result)
    assert not any("INSPECT" in s for s in states(result))
    assert not result.inspection.captures
    assert result.landed


def test_object_confirmed_behind_the_vehicle_is_approached_by_flying_back() -> None:
    # The vision may confirm an object only once the vehicle is over it or just past.
    world = load_world(world_path("scenario2"))
    object_y = world.objects[0].position_m[1]

    def confirm_late(ap, seen: Perception) -> Perception:
        if ap.vehicle.truth().pos_enu_m[1] < object_y + 0.15 and not confirm_late.shown:
            return dataclasses.replace(seen, objects=())
        confirm_late.shown = True
        return seen
    confirm_late.shown = False

    result = fly("scenario2", confirm_late)
    assert states(result)[:4] == [
        "State: TRACK", "Object 1 on the line: APPROACH", "State: INSPECT at the hover point",
        "State: RESUME past the object"]
    target = np.array(world.objects[0].position_m) + np.array(FAST.hover_offset_m)
    hover = np.array([p for _, p in result.inspection.hover_log])
    assert np.linalg.norm(hover.mean(axis=0) - target) < 0.01
    assert min(r["vel_y"] for r in result.rows) < -0.05  # it did fly back
    assert max(abs(r[f"vel_{a}"]) for r in result.rows for a in "xyz") < 0.5
    assert result.landed


def test_an_object_confirmed_again_under_a_new_id_is_not_inspected_twice() -> None:
    # Past the object after the inspection, its track is lost and confirmed anew (id 7)
    # a little behind the vehicle (back to TRACK 0.1 m past it, within behind_max_m):
    # the same object, not a new one to fly back to.
    world = load_world(world_path("scenario2"))
    object_y = world.objects[0].position_m[1]

    def new_id_once_past(ap, seen: Perception) -> Perception:
        if ap.vehicle.truth().pos_enu_m[1] > object_y + 0.2:
            return dataclasses.replace(seen, objects=tuple(
                dataclasses.replace(o, object_id=7) for o in seen.objects))
        return seen

    result = fly("scenario2", new_id_once_past, dataclasses.replace(FAST, resume_margin_m=0.1))
    assert sum("APPROACH" in s for s in states(result)) == 1
    assert {c.object_id for c in result.inspection.captures} == {1}
    assert result.landed


def line_hidden_between(t_from: float, t_to: float):
    def alter(ap, seen: Perception) -> Perception:
        if t_from <= ap.time_s < t_to:
            return dataclasses.replace(seen, line_visible=False, line_point_enu_m=None,
                                       objects=())
        return seen
    return alter


LOST_AT_S = 13.8  # 1.4 s into the inspection leg (it starts at 12.4 s, after the ramp)


def test_line_lost_then_found() -> None:
    result = fly("scenario1", line_hidden_between(LOST_AT_S, LOST_AT_S + 2.0))
    assert states(result)[:3] == ["State: TRACK", "Line lost: holding and searching",
                                  "Line found again: resuming"]
    assert result.landed
    end = result.rows[-1]
    assert (end["pos_x"], end["pos_y"]) == pytest.approx(PATH.landing_enu_m[:2], abs=0.02)


def test_line_lost_for_good_lands_where_it_is() -> None:
    # Where it is is over the line: the descent stops at the minimum clearance above the
    # conductor, where the companion holds and hands back (no crash), and lands without
    # it (the rule off, on a scene with nothing solid).
    result = fly("scenario1", line_hidden_between(LOST_AT_S, math.inf))
    assert "Line not found: landing here" in states(result)
    assert not result.landed and result.crash is None and result.final_mode == "HOLD"
    assert result.outcome is not None and "from the conductor" in result.outcome.reason
    end = result.rows[-1]
    assert 0.1 < end["pos_y"] < 1.0  # short of the end of the line
    assert end["pos_z"] == pytest.approx(0.6 + 0.3, abs=0.05)  # conductor + 0.3 m
    result = fly("scenario1", line_hidden_between(LOST_AT_S, math.inf), solid=False)
    assert result.landed and result.disarmed
    # Landed and disarmed, but the mission was abandoned: never "completed" (it was, for
    # a PX4 SIH Scenario 2 that searched for the line from the wrong height).
    assert not result.completed and "line not found" in result.outcome.reason
    end = result.rows[-1]
    assert 0.1 < end["pos_y"] < 1.0
    assert end["pos_z"] == pytest.approx(0.0, abs=0.02)


@pytest.mark.parametrize("shift_m, expected_m", [(0.05, 0.05), (0.5, 0.15)])
def test_vision_corrects_the_reference_within_limits(shift_m: float, expected_m: float) -> None:
    """A line seen beside the mission path pulls the reference toward it, clamped."""
    def shifted(ap, seen: Perception) -> Perception:
        if seen.line_point_enu_m is None:
            return seen
        return dataclasses.replace(seen, line_point_enu_m=seen.line_point_enu_m +
                                   np.array([shift_m, 0.0, 0.0]))

    result = fly("scenario1", shifted)
    # along the line the reference's x is 1.2; the flown x moves toward the seen line.
    # The line runs North (+y): its left-hand normal is -x, so a line seen at +x is a
    # negative correction along the normal; what matters is the flown position.
    late = [r for r in result.rows if r["phase"] == "inspect" and r["pos_y"] > 1.2]
    assert late
    assert np.mean([r["pos_x"] for r in late]) == pytest.approx(1.2 + expected_m, abs=0.01)


def test_the_runner_perceives_only_where_the_protocol_reads() -> None:
    """The lockstep renders and runs the vision only from PERCEPTION_LEAD_S before the
    inspection leg and in TRACK / APPROACH (never in INSPECT's hover turns nor on the
    descent), at the camera's rate there; with every_frame on every frame of the flight.
    The protocol decides the same either way."""
    world = load_world(world_path("scenario2"))
    scene = bundled_scene("scenario2")
    flown: dict[bool, tuple[RunResult, list[float]]] = {}
    for every_frame in (False, True):
        perceive, times = oracle_perception(world), []

        def perception(ap, perceive=perceive, times=times):
            times.append(ap.time_s)
            return perceive(ap)

        flown[every_frame] = (fly_finite_time(MISSION, scene, perception=perception,
                                              protocol=FAST, max_time_s=90.0,
                                              every_frame=every_frame), times)
    (scheduled, times), (everything, all_times) = flown[False], flown[True]
    assert states(scheduled) == states(everything)
    at: dict[str, float] = {}
    for t, text in scheduled.events:
        at.setdefault(text, t)  # the first time each was said
    inspect_from = at["Phase: inspect"]
    times = np.array(times)
    # the leg's planned start, which the phase event reports at the next control step
    assert times.min() >= inspect_from - PERCEPTION_LEAD_S - 0.02
    assert times.min() < inspect_from  # the lead-in: the trackers lock on before the leg
    hovering = (times > at["State: INSPECT at the hover point"] + 0.05) & \
        (times < at["State: RESUME past the object"] - 0.05)
    assert not hovering.any()
    approach = (times >= at["Object 1 on the line: APPROACH"]) & \
        (times < at["State: INSPECT at the hover point"])
    assert approach.sum() > 20
    assert times.max() < at["Phase: descend"] + 0.05
    all_times = np.array(all_times)
    frame_s = np.diff(all_times)  # the camera's period, in whole autopilot ticks
    assert frame_s.min() == pytest.approx(frame_s.max(), abs=1e-9)
    assert frame_s[0] == pytest.approx(1.0 / PERCEPTION_RATE_HZ, abs=0.004)
    assert np.diff(times).min() == pytest.approx(frame_s[0], abs=1e-9)
    assert all_times.min() < inspect_from - 5.0 and all_times.max() > at["Phase: descend"]
    assert len(all_times) > 3 * len(times)
