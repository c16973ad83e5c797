"""Mission files written by QGroundControl, MAVSDK and Mission Planner (tests/data/peer_missions).

Each test asserts what the peer's own test asserts on the same file (MAVSDK's
mission_import_test.cpp, QGC's PlanMasterControllerTest), then what this project adds:
round trips through .plan and .waypoints, and the flight check's findings.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import random
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from missions.complex_items import (
    CORRIDOR_SCAN,
    STRUCTURE_SCAN,
    SURVEY,
    delete_item,
    insert_item,
)
from missions.mission import Frame, Mission, MissionError, MissionItem, WireItem
from missions.mission_io import (
    ERROR,
    SKIP,
    check_mission,
    load_mission,
    losses,
    save_mission,
    validate_item,
    validate_mission,
    wire_losses,
)
from missions.plan_file import dump_plan, parse_legacy_mission, parse_plan
from missions.wpl_file import dump_wpl, parse_wpl

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data" / "peer_missions"
MAVSDK = DATA / "mavsdk"
QGC = DATA / "qgroundcontrol"
NAN = float("nan")


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def f32(value: float) -> float:
    """MAVSDK compares float fields as float32."""
    return float(np.float32(value))


def assert_items_equal(a: tuple[MissionItem, ...], b: tuple[MissionItem, ...]) -> None:
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        for name in ("command", "frame", "param1", "param2", "param3", "param4", "x", "y", "z",
                     "autocontinue"):
            assert same(getattr(x, name), getattr(y, name)), f"item {i} {name}"


def as_json(path: Path) -> object:
    return json.loads(path.read_text(encoding="utf-8"))


# --- MAVSDK: mission_import_test.cpp ---------------------------------------------------

# ImportSamplePlanWithComplexMissionSurvey: frame, command, param1..4, x, y, z (degE7).
MAVSDK_SURVEY = [
    (2, 530, 0, 2, NAN, NAN, 0, 0, NAN),
    (3, 16, 0, 0, 0, NAN, 473977060, 85463397, 50),
    (2, 206, 25, 0, 1, 0, 0, 0, 0),
    (3, 16, 0, 0, 0, NAN, 473977060, 85462068, 50),
    (2, 206, 25, 0, 1, 0, 0, 0, 0),
    (3, 16, 0, 0, 0, NAN, 473977060, 85457443, 50),
    (3, 16, 0, 0, 0, NAN, 473977060, 85456115, 50),
    (3, 16, 0, 0, 0, NAN, 473974811, 85456316, 50),
    (3, 16, 0, 0, 0, NAN, 473974811, 85457645, 50),
    (2, 206, 25, 0, 1, 0, 0, 0, 0),
    (3, 16, 0, 0, 0, NAN, 473974811, 85462092, 50),
    (3, 16, 0, 0, 0, NAN, 473974811, 85463421, 50),
    (2, 206, 0, 0, 1, 0, 0, 0, 0),
]


def test_mavsdk_survey_items_as_mavsdk_reads_them() -> None:
    mission = load_mission(MAVSDK / "qgroundcontrol_sample_with_survey.plan")
    wire = mission.to_wire()
    assert len(mission.items) == len(wire) == len(MAVSDK_SURVEY)
    for i, (item, w, ref) in enumerate(zip(mission.items, wire, MAVSDK_SURVEY, strict=True)):
        frame, command, *params, x, y, z = ref
        assert (item.frame, item.command, w.command) == (frame, command, command), i
        assert w.current == (i == 0) and w.autocontinue == 1
        for got, want in zip((w.param1, w.param2, w.param3, w.param4, w.z), (*params, z),
                             strict=True):
            assert same(f32(got), f32(want)), i
        assert (w.x, w.y) == (x, y), i
    assert mission.planned_home == (47.39801775617688, 8.545149580000002, 483.4261075265049)


def test_mavsdk_survey_keeps_the_complex_item() -> None:
    mission = load_mission(MAVSDK / "qgroundcontrol_sample_with_survey.plan")
    (survey,) = mission.complex_items
    assert (survey.kind, survey.start, len(survey.items), survey.end) == (SURVEY, 1, 12, 13)
    assert survey.intact(mission.items)
    assert survey.items == mission.items[1:13]
    assert survey.polygon[0] == (47.397924966150924, 8.545724712437675)
    assert len(survey.polygon) == 4
    assert survey.distance_to_surface_m == 50.0 and survey.turnaround_m == 10.0
    assert survey.camera_calc["CameraName"] == "Manual (no camera specs)"
    assert survey.fields["angle"] == 90 and "Items" not in survey.transect


def test_mavsdk_survey_round_trips_through_plan_and_waypoints(tmp_path: Path) -> None:
    path = MAVSDK / "qgroundcontrol_sample_with_survey.plan"
    mission = load_mission(path)
    assert json.loads(dump_plan(mission)) == as_json(path)  # the survey written back whole
    save_mission(mission, tmp_path / "s.waypoints")
    via_wpl = load_mission(tmp_path / "s.waypoints")
    assert_items_equal(via_wpl.items, mission.items)
    assert via_wpl.planned_home == mission.planned_home
    assert "survey (complex item at item 1): written as its waypoints; WPL has no place for " \
        "its own settings" in losses(mission, ".waypoints")


def test_survey_without_its_items_is_refused_as_mavsdk_does() -> None:
    # MAVSDK's qgroundcontrol_sample_with_survey_missing_items.plan is this file without Items.
    doc = as_json(MAVSDK / "qgroundcontrol_sample_with_survey.plan")
    del doc["mission"]["items"][1]["TransectStyleComplexItem"]["Items"]
    with pytest.raises(MissionError, match=r"s\.plan: mission\.items\[1\]\."
                       r"TransectStyleComplexItem\.Items: expected the survey's waypoints"):
        parse_plan(json.dumps(doc), source="s.plan")


def test_survey_item_errors_name_the_inner_path() -> None:
    doc = as_json(MAVSDK / "qgroundcontrol_sample_with_survey.plan")
    doc["mission"]["items"][1]["TransectStyleComplexItem"]["Items"][2]["params"][4] = "north"
    with pytest.raises(MissionError, match=r"mission\.items\[1\]\.TransectStyleComplexItem\."
                       r"Items\[2\]\.params\[4\]: expected a number or null, got \"north\""):
        parse_plan(json.dumps(doc))


def test_mavsdk_digicam_param5_is_not_scaled() -> None:
    mission = load_mission(MAVSDK / "qgroundcontrol_sample_with_digicam_control.plan")
    (item,) = mission.items
    assert (item.command, item.frame, item.param1, item.x) == (203, Frame.MISSION, 1.0, 1.0)
    w = item.to_wire(0, current=True)
    # ImportSamplePlanWithDigicamControl: {0, MISSION, DIGICAM, 1, 1, 1, 0, 0, 0, 1, 0, 0}
    assert (w.frame, w.command, w.current, w.autocontinue) == (2, 203, 1, 1)
    assert (w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z) == (1, 0, 0, 0, 1, 0, 0)
    assert MissionItem.from_wire(w) == item


@pytest.mark.parametrize(("frame", "command", "x", "wire_x"), [
    (Frame.GLOBAL, 203, 1.0, 1),  # ArduPilot returns DO_ items with frame 0: still unscaled
    (Frame.MISSION, 177, 3.0, 3),  # DO_JUMP's param5 is not a position either
    (Frame.GLOBAL_RELATIVE_ALT, 16, 47.3977419, 473977419),
    (Frame.GLOBAL_TERRAIN_ALT, 16, -35.3902103, -353902103),
    (Frame.GLOBAL_RELATIVE_ALT, 4501, 47.5, 475000000),  # CONDITION_GATE has a position
    (Frame.LOCAL_NED, 16, 1.25, 12500),
])
def test_wire_scaling_by_frame_and_command(frame: int, command: int, x: float,
                                           wire_x: int) -> None:
    item = MissionItem(command=command, frame=frame, x=x, y=x / 2)
    w = item.to_wire(0)
    assert w.x == wire_x
    back = MissionItem.from_wire(w)
    assert back.x == pytest.approx(x, abs=1e-7)


def test_values_that_do_not_fit_int32_are_refused_not_sent() -> None:
    jump = MissionItem(command=177, frame=Frame.MISSION, x=3e9)  # DO_JUMP, param5 = 3e9
    with pytest.raises(MissionError, match=r"x: 3000000000\.0 does not fit") as info:
        jump.to_wire(0)
    assert info.value.field == "x"
    (finding,) = check_mission(Mission(items=(jump,)))
    assert (finding.index, finding.severity, finding.field) == (0, ERROR, "x")


def test_ardupilot_do_items_in_frame_0_pass_the_flight_check() -> None:
    # A real ArduCopter download: "item 1 (DO_CHANGE_SPEED): frame: 0 is not supported".
    wire = WireItem(seq=1, frame=0, command=178, current=0, autocontinue=1, param1=1.0,
                    param2=0.2, param3=-1.0, param4=0.0, x=0, y=0, z=0.0)
    assert validate_item(1, MissionItem.from_wire(wire)) == []


def test_mavsdk_structure_scan_loads_but_is_not_flown() -> None:
    mission = load_mission(MAVSDK / "qgroundcontrol_sample_with_structured_scan.plan")
    assert [it.command for it in mission.items] == [530]
    (scan,) = mission.complex_items
    assert (scan.kind, scan.start, scan.items) == (STRUCTURE_SCAN, 1, ())
    assert scan.fields["Layers"] == 2 and scan.fields["StructureHeight"] == 100
    assert len(scan.polygon) == 4
    findings = check_mission(mission)
    assert [(f.index, f.severity) for f in findings] == [(0, SKIP), (1, ERROR)]
    assert "StructureScan (QGC complex item): the file has no waypoints" in findings[1].reason
    with pytest.raises(MissionError, match="StructureScan"):
        validate_mission(mission)
    assert json.loads(dump_plan(mission)) == as_json(
        MAVSDK / "qgroundcontrol_sample_with_structured_scan.plan")


MAVSDK_MP = [(22, 473978101, 85455380, 15.0), (16, 473977992, 85454669, 15.0),
             (16, 473977883, 85453958, 15.0), (20, 473977774, 85453247, 0.0)]


def test_mission_planner_sample_with_takeoff_in_row_0(tmp_path: Path) -> None:
    mission = load_mission(MAVSDK / "mission_planner_sample.txt")
    # ImportMissionPlannerSuccessfully: 4 items, row 0 (the take-off) among them.
    assert [(w.command, w.x, w.y, w.z) for w in mission.to_wire()] == MAVSDK_MP
    assert all(it.frame == Frame.GLOBAL_INT for it in mission.items)
    assert mission.planned_home is None
    (warning,) = mission.warnings
    assert "row 0 is NAV_TAKEOFF, not a home waypoint: kept as mission item 0" in warning
    save_mission(mission, tmp_path / "again.waypoints")  # home row of zeros, then the items
    assert_items_equal(load_mission(tmp_path / "again.waypoints").items, mission.items)
    save_mission(mission, tmp_path / "again.plan")
    assert_items_equal(load_mission(tmp_path / "again.plan").items, mission.items)


# --- QGroundControl ----------------------------------------------------------------------


def test_qgc_mission_planner_waypoints() -> None:
    mission = load_mission(QGC / "MissionPlanner.waypoints")
    # PlanMasterControllerTest::_testMissionPlannerFileLoad: 6 visual items (home + 5).
    assert len(mission.items) + 1 == 6
    assert mission.planned_home == (47.660459, -122.103167, 5.21)
    assert all((it.command, it.frame, it.z) == (16, 3, 100.0) for it in mission.items)
    assert (mission.items[0].x, mission.items[0].y) == (47.661298, -122.103274)
    assert mission.warnings == ()
    again = parse_wpl(dump_wpl(mission))
    assert_items_equal(again.items, mission.items)
    assert again.planned_home == mission.planned_home


def test_qgc_legacy_mission_file(tmp_path: Path) -> None:
    mission = load_mission(QGC / "OldFileFormat.mission")
    # PlanMasterControllerTest::_testMissionFileLoad: 7 visual items (home + 6).
    assert len(mission.items) + 1 == 7
    assert [it.command for it in mission.items] == [22, 18, 18, 16, 16, 21]
    assert [it.frame for it in mission.items] == [2, 3, 3, 3, 3, 3]
    assert [it.param1 for it in mission.items] == [0, 1, 3, 0, 0, 0]
    w = mission.to_wire()
    assert (w[1].x, w[1].y, w[1].z) == (476603166, -1222942387, 10.0)
    assert mission.planned_home == (47.660137763851573, -122.29411931627152, 0.0)
    save_mission(mission, tmp_path / "old.plan")
    plan = json.loads((tmp_path / "old.plan").read_text())
    assert plan["mission"]["firmwareType"] == 3 and plan["fileType"] == "Plan"
    assert all(len(it["params"]) == 7 and "coordinate" not in it
               for it in plan["mission"]["items"])
    assert_items_equal(load_mission(tmp_path / "old.plan").items, mission.items)
    findings = check_mission(mission)
    assert [(f.index, f.field) for f in findings if f.severity == ERROR] == [
        (0, "frame"), (1, "command"), (2, "command")]


def test_qgc_legacy_mission_version_1_is_refused() -> None:
    doc = as_json(QGC / "OldFileFormat.mission")
    doc["version"] = 1
    with pytest.raises(MissionError, match=r"m\.mission: version: expected 2, got 1"):
        parse_legacy_mission(json.dumps(doc), source="m.mission")


def test_qgc_px4_sitl_plan_with_uncalculated_terrain_altitudes(tmp_path: Path) -> None:
    path = QGC / "PX4SITL-PX4-MultiRotor.plan"
    mission = load_mission(path)
    assert len(mission.items) == 11
    assert [it.command for it in mission.items] == [22, 16, 178, 16, 195, 16, 19, 16, 16, 16,
                                                    21]
    uncalculated = [i for i, it in enumerate(mission.items) if math.isnan(it.z)]
    assert uncalculated == [5, 7]
    assert (mission.items[5].x, mission.items[5].y) == (47.3700507, 8.585312)
    assert mission.extra["plan"]["items"][5]["AltitudeMode"] == 3
    assert json.loads(dump_plan(mission)) == as_json(path)  # null written back as null

    findings = check_mission(mission)
    assert [(f.index, f.severity, f.field) for f in findings] == [
        (4, SKIP, None), (5, ERROR, "z"), (7, ERROR, "z")]
    assert "calculated above terrain" in findings[1].reason
    with pytest.raises(MissionError,
                       match=r"item 5 \(NAV_WAYPOINT\): z \(altitude\): not a finite"):
        validate_mission(mission)
    with pytest.raises(MissionError, match="cannot write WPL: item 5: position is not finite"):
        save_mission(mission, tmp_path / "px4.waypoints")


def test_qgc_ardupilot_plan_with_terrain_frame_and_spline() -> None:
    path = QGC / "ArduPilotSITL-ArduCopter.plan"
    mission = load_mission(path)
    assert mission.items[7].frame == Frame.GLOBAL_TERRAIN_ALT
    assert mission.items[7].to_wire(7).x == -353902103
    assert json.loads(dump_plan(mission)) == as_json(path)
    findings = check_mission(mission)
    assert [(f.index, f.severity, f.field) for f in findings] == [
        (4, SKIP, None), (5, ERROR, "z"), (7, ERROR, "frame"), (8, ERROR, "command")]
    assert "altitude above terrain: this vehicle has no terrain data" in findings[2].reason
    assert "NAV_SPLINE_WAYPOINT" in findings[3].reason
    with pytest.raises(MissionError) as info:  # every error named, the first one's field
        validate_mission(mission)
    assert str(info.value) == "; ".join(f.reason for f in findings if f.severity == ERROR)
    assert info.value.field == "z" and len(info.value.findings) == 4


def test_qgc_older_plan_with_coordinates_and_a_gimbal_item() -> None:
    mission = load_mission(QGC / "SectionTest.plan")
    assert [it.command for it in mission.items] == [22, 16, 16, 205, 16]
    gimbal = mission.items[3]
    assert (gimbal.frame, gimbal.x, gimbal.y, gimbal.z) == (2, 0.0, 0.0, 2.0)  # mount mode 2
    assert (mission.items[1].x, mission.items[1].y, mission.items[1].z) == (
        47.63369112, -122.08925023, 20.0)
    skips = validate_mission(mission)
    assert [(f.index, f.severity) for f in skips] == [(3, SKIP)]
    assert "gimbal command" in skips[0].reason
    again = parse_plan(dump_plan(mission))  # written in the current 7-param form
    assert_items_equal(again.items, mission.items)


# --- corridor scan (constructed in QGC's layout) -----------------------------------------


def test_corridor_scan_is_read_with_its_fields() -> None:
    path = DATA / "constructed" / "corridor_scan.plan"
    mission = load_mission(path)
    assert [it.command for it in mission.items] == [22, 530, 16, 206, 16, 16, 206, 21]
    (corridor,) = mission.complex_items
    assert (corridor.kind, corridor.start, corridor.end) == (CORRIDOR_SCAN, 2, 7)
    assert corridor.polyline == ((47.3977419, 8.5455938), (47.3986402, 8.5455938),
                                 (47.3994844, 8.5460246))
    assert (corridor.corridor_width_m, corridor.entry_point, corridor.distance_to_surface_m) == (
        10.0, 0, 15.0)
    assert [(w.param1, w.x) for w in mission.to_wire()[2:7]] == [
        (0, 473977419), (5, 0), (0, 473986402), (0, 473994844), (0, 0)]
    assert json.loads(dump_plan(mission)) == as_json(path)
    assert [(f.index, f.severity) for f in validate_mission(mission)] == [
        (1, SKIP), (3, SKIP), (6, SKIP)]


def test_corridor_waypoints_edited_one_by_one_are_written_plain() -> None:
    mission = load_mission(DATA / "constructed" / "corridor_scan.plan")
    items = list(mission.items)
    items[4] = replace(items[4], z=20.0)
    edited = mission.with_items(items)
    assert not edited.complex_items[0].intact(edited.items)
    assert "CorridorScan (complex item at item 2): its waypoints were edited one by one" in \
        losses(edited, ".plan")[0]
    doc = json.loads(dump_plan(edited))
    assert [it["type"] for it in doc["mission"]["items"]] == ["SimpleItem"] * 8
    assert_items_equal(parse_plan(dump_plan(edited)).items, edited.items)


def test_items_inserted_or_deleted_around_a_corridor_keep_it() -> None:
    mission = load_mission(DATA / "constructed" / "corridor_scan.plan")
    shorter = delete_item(mission, 1)  # the SET_CAMERA_MODE before the corridor
    (corridor,) = shorter.complex_items
    assert corridor.start == 1 and corridor.intact(shorter.items)
    assert shorter.extra["plan"]["items"][0]["AltitudeMode"] == 1  # the take-off's keys kept
    hold = MissionItem(command=19, frame=3, param1=5.0, x=47.3977, y=8.5456, z=15.0)
    longer = insert_item(shorter, 0, hold)
    assert longer.complex_items[0].start == 2 and longer.complex_items[0].intact(longer.items)
    doc = json.loads(dump_plan(longer))
    assert [it.get("complexItemType") or it["command"] for it in doc["mission"]["items"]] == [
        19, 22, "CorridorScan", 21]
    broken = delete_item(mission, 4)  # one of the corridor's own waypoints
    assert not broken.complex_items[0].intact(broken.items)


def test_bad_corridor_fields_name_the_path() -> None:
    doc = as_json(DATA / "constructed" / "corridor_scan.plan")
    bad = copy.deepcopy(doc)
    bad["mission"]["items"][2]["polyline"][1] = [95.0, 8.5]
    with pytest.raises(MissionError, match=r"mission\.items\[2\]\.polyline\[1\]\[0\] "
                       r"\(latitude\): 95\.0 is out of range"):
        parse_plan(json.dumps(bad))
    bad = copy.deepcopy(doc)
    bad["mission"]["items"][2]["CorridorWidth"] = "wide"
    with pytest.raises(MissionError, match=r"items\[2\]\.CorridorWidth: expected a finite"):
        parse_plan(json.dumps(bad))


# --- round trips over every file ---------------------------------------------------------

PEER_FILES = sorted(p for p in DATA.rglob("*") if p.suffix in (".plan", ".waypoints", ".mission")
                    or p.name == "mission_planner_sample.txt")
NOT_WPL = {"PX4SITL-PX4-MultiRotor.plan": "item 5: position is not finite",
           "ArduPilotSITL-ArduCopter.plan": "item 5: position is not finite"}


def test_every_peer_file_is_here() -> None:
    assert len(PEER_FILES) == 10  # 4 from MAVSDK, 5 from QGC, 1 constructed


@pytest.mark.parametrize("path", PEER_FILES, ids=[p.name for p in PEER_FILES])
def test_round_trip_through_plan_and_waypoints(path: Path) -> None:
    mission = load_mission(path)
    via_plan = parse_plan(dump_plan(mission))
    assert_items_equal(via_plan.items, mission.items)
    assert via_plan.complex_items == mission.complex_items
    assert via_plan.planned_home == mission.planned_home
    assert dump_plan(via_plan) == dump_plan(mission)  # stable after one pass
    if path.name in NOT_WPL:
        with pytest.raises(MissionError, match=NOT_WPL[path.name]):
            dump_wpl(mission)
        return
    via_wpl = parse_wpl(dump_wpl(mission))
    assert_items_equal(via_wpl.items, mission.items)
    home = mission.planned_home
    assert via_wpl.planned_home == (None if home is not None and home[:2] == (0.0, 0.0)
                                    else home)  # WPL says "unknown" with 0, 0
    wire = [MissionItem.from_wire(w) for w in mission.to_wire()]
    for got, sent in zip(wire, mission.items, strict=True):  # the upload: 1e-7 deg, float32
        if sent.frame in (Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT,
                          Frame.GLOBAL_RELATIVE_ALT_INT) and sent.has_position:
            assert abs(got.x - sent.x) <= 5e-8 and abs(got.y - sent.y) <= 5e-8


def test_wire_losses_name_what_an_upload_changes() -> None:
    survey = load_mission(MAVSDK / "qgroundcontrol_sample_with_survey.plan")
    assert wire_losses(survey) == ["survey (complex item at item 1): only its waypoints are "
                                   "uploaded"]
    odd = Mission(items=(MissionItem(command=203, frame=Frame.MISSION, x=1.5),
                         MissionItem(command=178, frame=Frame.GLOBAL, param2=1.0, y=NAN),
                         MissionItem(command=530, frame=Frame.MISSION, x=NAN)))
    assert wire_losses(odd) == [
        "item 0 (DO_DIGICAM_CONTROL): x = 1.5 travels as the integer 2",
        "item 1 (DO_CHANGE_SPEED): y = nan travels as the integer 0"]


# --- untrusted input ---------------------------------------------------------------------

_ODD_VALUES = [None, True, 0, -1, 1e308, "x", [], {}, [1, 2], [[1, 2]], {"a": 1}, 3.5, 2**40,
               [None] * 7]


def _json_paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _json_paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _json_paths(v, (*prefix, i))
    return out


@pytest.mark.parametrize("path", [p for p in PEER_FILES if p.suffix in (".plan", ".mission")],
                         ids=lambda p: p.name)
def test_mutated_peer_files_give_mission_errors_only(path: Path) -> None:
    """Any value anywhere replaced by an odd one: a MissionError or a mission, never a
    crash, and whatever loads can be checked, converted and sent (or refused in kind)."""
    rng = random.Random(path.name)
    base = as_json(path)
    spots = [p for p in _json_paths(base) if p]
    parse = parse_legacy_mission if path.suffix == ".mission" else parse_plan
    for _ in range(150):
        doc = copy.deepcopy(base)
        for _ in range(rng.randint(1, 3)):
            spot = rng.choice(spots)
            try:
                parent = doc
                for key in spot[:-1]:
                    parent = parent[key]
                parent[spot[-1]] = copy.deepcopy(rng.choice(_ODD_VALUES))
            except (KeyError, IndexError, TypeError):
                pass  # an earlier change removed that spot
        try:
            mission = parse(json.dumps(doc))
        except MissionError:
            continue
        check_mission(mission)
        losses(mission, ".waypoints")
        wire_losses(mission)
        for write in (dump_plan, dump_wpl, Mission.to_wire):
            with contextlib.suppress(MissionError):
                write(mission)


# --- the command line --------------------------------------------------------------------


def run_convert(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "missions.convert", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60, check=False)


def test_cli_converts_without_flying_rules_and_validates_on_request(tmp_path: Path) -> None:
    scan = MAVSDK / "qgroundcontrol_sample_with_structured_scan.plan"
    done = run_convert(str(scan), str(tmp_path / "scan.plan"))
    assert done.returncode == 0, done.stderr
    assert "1 items (SET_CAMERA_MODE 1); complex items: StructureScan 1" in done.stdout
    assert json.loads((tmp_path / "scan.plan").read_text()) == as_json(scan)

    done = run_convert(str(scan), str(tmp_path / "v.plan"), "--validate")
    assert done.returncode == 2 and not (tmp_path / "v.plan").exists()
    assert "error: before item 1: StructureScan" in done.stderr
    assert "skip: item 0 (SET_CAMERA_MODE): camera command" in done.stderr

    done = run_convert(str(MAVSDK / "mission_planner_sample.txt"), str(tmp_path / "mp.plan"),
                       "--validate")
    assert done.returncode == 0, done.stderr
    assert "warning: " in done.stdout and "row 0 is NAV_TAKEOFF" in done.stdout
    assert "lost: planned home unknown: written without plannedHomePosition" in done.stdout
    assert isinstance(load_mission(tmp_path / "mp.plan"), Mission)
