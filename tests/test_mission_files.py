"""Mission files (.plan, QGC WPL 110), validation, conversion and bundled scenarios."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Frame, Mission, MissionError, MissionItem, item_position_enu
from missions.mission_io import load_mission, save_mission, validate_mission
from missions.plan_file import dump_plan, load_plan, parse_legacy_mission, parse_plan, save_plan
from missions.scenarios import PATH, SCENARIOS, TABLE2, TABLE3, scenario_path
from missions.scenarios_build import build_plan_text
from missions.scenarios_build import main as build_main
from missions.wpl_file import dump_wpl, load_wpl, parse_wpl, save_wpl

REPO = Path(__file__).resolve().parents[1]
NAN = float("nan")


def qgc_plan() -> dict[str, Any]:
    """A plan as QGroundControl writes it, with fence, rally points and unknown keys."""
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "x-vendor": {"anything": [1, 2, {"nested": True}]},
        "geoFence": {
            "circles": [{"circle": {"center": [47.3978, 8.5456], "radius": 40.0},
                         "inclusion": True, "version": 1}],
            "polygons": [{"inclusion": False, "polygon": [[47.39, 8.54], [47.39, 8.55],
                                                          [47.40, 8.55]], "version": 1}],
            "version": 2,
        },
        "rallyPoints": {"points": [[47.3979, 8.5457, 20.0]], "version": 2},
        "mission": {
            "cruiseSpeed": 15, "hoverSpeed": 5, "firmwareType": 12, "vehicleType": 2,
            "globalPlanAltitudeMode": 1, "x-mission-key": "kept", "version": 2,
            "plannedHomePosition": [47.3977419, 8.5455938, 488.05],
            "items": [
                {"AMSLAltAboveTerrain": None, "Altitude": 10, "AltitudeMode": 1,
                 "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
                 "params": [0, 0, 0, None, 47.3977419, 8.5455938, 10], "type": "SimpleItem"},
                {"autoContinue": True, "command": 178, "doJumpId": 2, "frame": 2,
                 "params": [1, 2.5, -1, 0, 0, 0, 0], "type": "SimpleItem",
                 "x-item-key": [1, "two"]},
                {"AMSLAltAboveTerrain": 518.05, "Altitude": 30, "AltitudeMode": 3,
                 "autoContinue": True, "command": 16, "doJumpId": 3, "frame": 0,
                 "params": [0, 0, 0, None, 47.3980563, 8.5461112, 518.05],
                 "type": "SimpleItem"},
                {"AMSLAltAboveTerrain": None, "Altitude": 12.5, "AltitudeMode": 1,
                 "autoContinue": False, "command": 19, "doJumpId": 4, "frame": 3,
                 "params": [5, 0, 0, 90, 47.3981, 8.5462, 12.5], "type": "SimpleItem"},
                {"autoContinue": True, "command": 20, "doJumpId": 5, "frame": 2,
                 "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"},
            ],
        },
        "powerline": {"notes": ["first note", "second note"], "world_enu_m": {"a": [1, 2, 3]}},
    }


def random_mission(seed: int) -> Mission:
    rng = np.random.default_rng(seed)
    items = []
    for _ in range(int(rng.integers(1, 12))):
        command = Command(rng.choice([c.value for c in Command]))
        params = [float(v) for v in rng.normal(scale=50.0, size=4)]
        params = [NAN if rng.random() < 0.2 else v for v in params]
        if command == Command.DO_CHANGE_SPEED:
            items.append(MissionItem(command=command, frame=Frame.MISSION, param1=1.0,
                                     param2=float(rng.uniform(0.1, 5)), param3=-1.0))
            continue
        frame = Frame(rng.choice([0, 3, 5, 6]))
        items.append(MissionItem(
            command=command, frame=frame, param1=params[0], param2=params[1],
            param3=params[2], param4=params[3], x=float(rng.uniform(-90, 90)),
            y=float(rng.uniform(-180, 180)), z=float(rng.normal(scale=100)),
            autocontinue=bool(rng.random() < 0.8)))
    home = (float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180)),
            float(rng.normal(scale=300)))
    return Mission(items=tuple(items), planned_home=home)


def assert_missions_equal(a: Mission, b: Mission) -> None:
    """Field by field with NaN == NaN, so a failure shows which field differs."""
    assert len(a.items) == len(b.items)
    for i, (x, y) in enumerate(zip(a.items, b.items, strict=True)):
        for name in ("command", "frame", "param1", "param2", "param3", "param4", "x", "y", "z",
                     "autocontinue"):
            u, v = getattr(x, name), getattr(y, name)
            assert u == v or (math.isnan(u) and math.isnan(v)), f"item {i} {name}: {u} != {v}"
    assert a.planned_home == b.planned_home
    assert (a.cruise_speed_m_s, a.hover_speed_m_s, a.notes) == (
        b.cruise_speed_m_s, b.hover_speed_m_s, b.notes)


def test_parsed_nan_params_equal_the_model_defaults() -> None:
    # The readers reuse MissionItem's own NaN default, so == holds for unset params.
    mission = Mission(items=(MissionItem(command=16, frame=3, x=1.0, y=2.0, z=3.0),
                             MissionItem(command=178, frame=2, param1=1.0, param2=0.5)))
    assert parse_plan(dump_plan(mission)) == mission
    assert parse_wpl(dump_wpl(mission)) == mission


def test_model_equality_with_other_nan_objects() -> None:
    a = MissionItem(command=16, param2=float("nan"))
    assert a == MissionItem(command=16, param2=float("nan"))
    assert hash(a) == hash(MissionItem(command=16, param2=float("nan")))
    assert a != MissionItem(command=16, param2=1.0)


# --- .plan ---------------------------------------------------------------------------


def test_plan_round_trip_keeps_everything() -> None:
    doc = qgc_plan()
    mission = parse_plan(json.dumps(doc))
    assert len(mission) == 5
    assert mission.planned_home == (47.3977419, 8.5455938, 488.05)
    assert (mission.cruise_speed_m_s, mission.hover_speed_m_s) == (15.0, 5.0)
    assert mission.notes == "first note\nsecond note"
    assert mission.items[0] == MissionItem(command=22, frame=3, x=47.3977419, y=8.5455938,
                                           z=10.0)
    assert mission.items[3].autocontinue is False
    assert mission.extra["plan"]["geoFence"] == doc["geoFence"]
    assert mission.extra["plan"]["rallyPoints"] == doc["rallyPoints"]
    assert mission.extra["powerline"] == {"world_enu_m": {"a": [1, 2, 3]}}

    text = dump_plan(mission)
    assert json.loads(text) == doc  # every key, known or not, written back
    again = parse_plan(text)
    assert_missions_equal(again, mission)
    assert again.extra == mission.extra
    assert dump_plan(again) == text


@pytest.mark.parametrize("seed", range(20))
def test_plan_round_trip_random_missions(seed: int) -> None:
    mission = random_mission(seed)
    assert_missions_equal(parse_plan(dump_plan(mission)), mission)


def test_plan_nan_params_written_as_null() -> None:
    mission = Mission(items=(MissionItem(command=16, frame=3, x=1.0, y=2.0, z=3.0),))
    item = json.loads(dump_plan(mission))["mission"]["items"][0]
    assert item["params"] == [0.0, 0.0, 0.0, None, 1.0, 2.0, 3.0]
    assert item["AltitudeMode"] == 1 and item["Altitude"] == 3.0


def test_plan_without_home_or_speeds() -> None:
    mission = Mission(items=(MissionItem(command=20, frame=2),))
    doc = json.loads(dump_plan(mission))
    assert "plannedHomePosition" not in doc["mission"]
    assert doc["mission"]["firmwareType"] == 12 and doc["mission"]["vehicleType"] == 2
    assert_missions_equal(parse_plan(dump_plan(mission)), mission)


def test_plan_rewrites_stale_altitude_keys() -> None:
    mission = parse_plan(json.dumps(qgc_plan()))
    moved = mission.with_items([replace(mission.items[0], z=25.0), *mission.items[1:]])
    item = json.loads(dump_plan(moved))["mission"]["items"][0]
    assert (item["Altitude"], item["AltitudeMode"], item["params"][6]) == (25.0, 1, 25.0)


def test_plan_drops_item_extras_when_items_change() -> None:
    mission = parse_plan(json.dumps(qgc_plan()))
    shorter = mission.with_items(mission.items[1:])
    items = json.loads(dump_plan(shorter))["mission"]["items"]
    assert [it["doJumpId"] for it in items] == [1, 2, 3, 4]
    assert all("x-item-key" not in it for it in items)


def test_plan_files_on_disk(tmp_path: Path) -> None:
    mission = parse_plan(json.dumps(qgc_plan()))
    path = tmp_path / "m.plan"
    save_plan(mission, path)
    assert_missions_equal(load_plan(path), mission)
    assert not list(tmp_path.glob(".*tmp*"))  # the atomic write left nothing behind


def plan_with(change: Callable[[dict[str, Any]], Any]) -> str:
    doc = qgc_plan()
    change(doc)
    return json.dumps(doc, indent=4)


def _items(doc: dict[str, Any]) -> list[dict[str, Any]]:
    return doc["mission"]["items"]


BAD_PLANS: list[tuple[str, Callable[[dict[str, Any]], Any], str]] = [
    ("param text", lambda d: _items(d)[3]["params"].__setitem__(4, "abc"),
     'scenario.plan: mission.items[3].params[4]: expected a number or null, got "abc"'),
    ("param bool", lambda d: _items(d)[1]["params"].__setitem__(0, True),
     "mission.items[1].params[0]: expected a number or null, got true"),
    ("six params", lambda d: _items(d)[2]["params"].pop(),
     "mission.items[2].params: expected an array of 7 numbers or null"),
    ("file type", lambda d: d.__setitem__("fileType", "Mission"),
     'fileType: expected "Plan", got "Mission"'),
    ("plan version", lambda d: d.__setitem__("version", 2), "version: expected 1, got 2"),
    ("mission version", lambda d: d["mission"].__setitem__("version", 1),
     "mission.version: expected 2, got 1"),
    ("no mission", lambda d: d.pop("mission"), "scenario.plan: mission: missing"),
    ("items object", lambda d: d["mission"].__setitem__("items", {}),
     "mission.items: expected an array"),
    ("survey", lambda d: _items(d).__setitem__(2, {"type": "ComplexItem",
                                                    "complexItemType": "survey"}),
     "mission.items[2].TransectStyleComplexItem: missing: QGC saves a survey's settings"),
    ("item type", lambda d: _items(d)[0].__setitem__("type", "Waypoint"),
     'mission.items[0].type: expected "SimpleItem" or "ComplexItem", got "Waypoint"'),
    ("command text", lambda d: _items(d)[0].__setitem__("command", "16"),
     'mission.items[0].command: expected an integer, got "16"'),
    ("command fraction", lambda d: _items(d)[0].__setitem__("command", 16.5),
     "mission.items[0].command: expected an integer, got 16.5"),
    ("frame range", lambda d: _items(d)[0].__setitem__("frame", 300),
     "mission.items[0].frame: 300 is out of range [0, 255]"),
    ("no params", lambda d: _items(d)[4].pop("params"), "mission.items[4].params: missing"),
    ("autocontinue int", lambda d: _items(d)[0].__setitem__("autoContinue", 1),
     "mission.items[0].autoContinue: expected true or false, got 1"),
    ("null latitude", lambda d: _items(d)[0]["params"].__setitem__(4, None),
     "mission.items[0].params[4] (latitude): expected a finite number for a positional item"),
    ("null altitude", lambda d: _items(d)[3]["params"].__setitem__(6, None),
     "mission.items[3].params[6] (altitude): expected a finite number"),
    ("latitude range", lambda d: _items(d)[2]["params"].__setitem__(4, 95.0),
     "mission.items[2].params[4] (latitude): 95.0 is out of range [-90, 90]"),
    ("longitude range", lambda d: _items(d)[2]["params"].__setitem__(5, -180.5),
     "mission.items[2].params[5] (longitude): -180.5 is out of range [-180, 180]"),
    ("home short", lambda d: d["mission"].__setitem__("plannedHomePosition", [47.0, 8.0]),
     "mission.plannedHomePosition: expected [latitude, longitude, altitude]"),
    ("home null", lambda d: d["mission"]["plannedHomePosition"].__setitem__(2, None),
     "mission.plannedHomePosition[2]: expected a finite number, got null"),
    ("home latitude", lambda d: d["mission"]["plannedHomePosition"].__setitem__(0, -91),
     "mission.plannedHomePosition[0] (latitude): -91.0 is out of range"),
    ("cruise text", lambda d: d["mission"].__setitem__("cruiseSpeed", "fast"),
     'mission.cruiseSpeed: expected a finite number, got "fast"'),
    ("fence type", lambda d: d.__setitem__("geoFence", []), "geoFence: expected an object"),
    ("notes type", lambda d: d["powerline"]["notes"].__setitem__(1, 7),
     "powerline.notes[1]: expected a string, got 7"),
]


def test_plan_number_overflowing_to_infinity() -> None:
    text = plan_with(lambda d: _items(d)[1]["params"].__setitem__(2, "HUGE"))
    with pytest.raises(MissionError, match=r"items\[1\]\.params\[2\]: expected a number or "
                       "null, got Infinity"):
        parse_plan(text.replace('"HUGE"', "1e400"))


@pytest.mark.parametrize(("change", "message"), [c[1:] for c in BAD_PLANS],
                         ids=[c[0] for c in BAD_PLANS])
def test_bad_plan_names_the_field(change: Callable[[dict[str, Any]], Any],
                                  message: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_plan(plan_with(change), source="scenario.plan")
    assert message in str(info.value)
    assert str(info.value).startswith("scenario.plan: ")


@pytest.mark.parametrize(("text", "message"), [
    ('{\n    "fileType": "Plan",\n    oops\n}', "bad.plan: line 3 column 5: invalid JSON"),
    ('{"fileType": "Plan", "version": 1,', "bad.plan: line 1 column 35: invalid JSON"),
    ("", "bad.plan: line 1 column 1: invalid JSON"),
    ('{"a": NaN}', "bad.plan: invalid JSON: NaN is not a JSON value"),
    ("[" * 100_000, "bad.plan: invalid JSON: nested too deeply"),
    ("[1, 2]", "bad.plan: (top level): expected an object"),
])
def test_malformed_plan_json(text: str, message: str) -> None:
    with pytest.raises(MissionError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        parse_plan(text, source="bad.plan")


def test_plan_size_limit(tmp_path: Path) -> None:
    text = plan_with(lambda d: None)
    with pytest.raises(MissionError, match="byte limit"):
        parse_plan(text, max_bytes=len(text) - 1)
    path = tmp_path / "big.plan"
    path.write_text(text + " " * 2_000_000)
    with pytest.raises(MissionError, match=r"big\.plan: file larger than the 1000000 byte"):
        load_plan(path)
    assert len(load_plan(path, max_bytes=3_000_000)) == 5


def test_plan_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match=r"missing\.plan: cannot read"):
        load_plan(tmp_path / "missing.plan")
    path = tmp_path / "latin1.plan"
    path.write_bytes(b'{"fileType": "Pl\xe4n"}')
    with pytest.raises(MissionError, match="not UTF-8"):
        load_plan(path)


def test_plan_refuses_to_write_unreadable_values() -> None:
    with pytest.raises(MissionError, match="item 0: position is not finite"):
        dump_plan(Mission(items=(MissionItem(command=16, frame=3, x=NAN),)))
    with pytest.raises(MissionError, match=r"item 0: params\[1\] is inf"):
        dump_plan(Mission(items=(MissionItem(command=178, frame=2, param2=math.inf),)))


# --- QGC WPL 110 -----------------------------------------------------------------------


WPL = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0\t0\t0\t0\t47.3977419\t8.5455938\t488.05\t1\n"
    "1\t0\t3\t22\t0.0\t0.0\t0.0\tnan\t47.3977419\t8.5455938\t10.0\t1\n"
    "2\t0\t2\t178\t1.0\t2.5\t-1.0\t0.0\t0.0\t0.0\t0.0\t1\n"
    "3\t0\t3\t16\t0.0\t0.1\t0.0\tnan\t47.3980563\t8.5461112\t12.5\t0\n"
)


def test_wpl_parse() -> None:
    mission = parse_wpl(WPL)
    assert mission.planned_home == (47.3977419, 8.5455938, 488.05)
    assert [it.command for it in mission.items] == [22, 178, 16]
    assert mission.items[0] == MissionItem(command=22, frame=3, x=47.3977419, y=8.5455938,
                                           z=10.0)
    assert mission.items[2].autocontinue is False
    assert dump_wpl(mission) == WPL.replace("\t0\t0\t0\t0\t47", "\t0.0\t0.0\t0.0\t0.0\t47")


def test_wpl_spaces_crlf_and_blank_lines() -> None:
    spaced = WPL.replace("\t", "   ").replace("\n", "\r\n") + "\r\n\r\n"
    assert_missions_equal(parse_wpl(spaced), parse_wpl(WPL))


@pytest.mark.parametrize("seed", range(20))
def test_wpl_round_trip_random_missions(seed: int) -> None:
    mission = random_mission(seed)
    text = dump_wpl(mission)
    assert_missions_equal(parse_wpl(text), mission)
    assert dump_wpl(parse_wpl(text)) == text


def test_wpl_unknown_home_written_as_zeros(tmp_path: Path) -> None:
    mission = Mission(items=(MissionItem(command=20, frame=2),))
    text = dump_wpl(mission)
    assert text.splitlines()[1] == "0\t1\t0\t16\t0.0\t0.0\t0.0\t0.0\t0.0\t0.0\t0.0\t1"
    path = tmp_path / "m.waypoints"
    save_wpl(mission, path)
    assert load_wpl(path).planned_home is None


def wpl_with(lineno: int, column: int, value: str) -> str:
    lines = WPL.splitlines()
    fields = lines[lineno - 1].split("\t")
    fields[column - 1] = value
    lines[lineno - 1] = "\t".join(fields)
    return "\n".join(lines) + "\n"


BAD_WPLS: list[tuple[str, str, str]] = [
    ("bad latitude", wpl_with(4, 9, "foo"),
     "mission.waypoints:4: column 9 (X/latitude): not a number: 'foo'"),
    ("header", WPL.replace("QGC WPL 110", "QGC WPL 100"),
     "mission.waypoints:1: expected header 'QGC WPL 110' or 'QGC WPL 120', got 'QGC WPL 100'"),
    ("empty", "", "mission.waypoints:1: expected header 'QGC WPL 110' or 'QGC WPL 120', got ''"),
    ("columns", WPL.replace("\t1\n2", "\n2"),
     "mission.waypoints:3: expected 12 columns (INDEX CURRENT_WP"),
    ("skipped index", wpl_with(4, 1, "4"),
     "mission.waypoints:4: column 1 (INDEX): expected 2 (indices count up from 0), got 4"),
    ("no home", wpl_with(2, 1, "1"), "mission.waypoints:2: column 1 (INDEX): expected 0"),
    ("frame fraction", wpl_with(3, 3, "3.5"),
     "mission.waypoints:3: column 3 (COORD_FRAME): not an integer: '3.5'"),
    ("command text", wpl_with(5, 4, "WAYPOINT"),
     "mission.waypoints:5: column 4 (COMMAND): not an integer: 'WAYPOINT'"),
    ("param text", wpl_with(4, 6, "2,5"),
     "mission.waypoints:4: column 6 (PARAM2): not a number: '2,5'"),
    ("underscore", wpl_with(4, 5, "1_0"), "column 5 (PARAM1): not a number: '1_0'"),
    ("autocontinue", wpl_with(5, 12, "2"),
     "mission.waypoints:5: column 12 (AUTOCONTINUE): 2 is out of range [0, 1]"),
    ("nan latitude", wpl_with(5, 9, "nan"),
     "mission.waypoints:5: column 9 (X/latitude): a positional item needs a finite value"),
    ("inf altitude", wpl_with(3, 11, "inf"),
     "mission.waypoints:3: column 11 (Z/altitude): a positional item needs a finite value"),
    ("nan home", wpl_with(2, 10, "nan"),
     "mission.waypoints:2: column 10 (Y/longitude): a positional item needs a finite"),
    ("latitude range", wpl_with(3, 9, "90.5"),
     "mission.waypoints:3: column 9 (X/latitude): 90.5 is out of range [-90, 90]"),
    ("longitude range", wpl_with(5, 10, "181"),
     "mission.waypoints:5: column 10 (Y/longitude): 181.0 is out of range [-180, 180]"),
]


@pytest.mark.parametrize(("text", "message"), [c[1:] for c in BAD_WPLS],
                         ids=[c[0] for c in BAD_WPLS])
def test_bad_wpl_names_line_and_column(text: str, message: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_wpl(text, source="mission.waypoints")
    assert message in str(info.value)


# Parrot's flight plans (ARMAVLINK, FreeFlight) and QGC's older files: no home row.
WPL_120 = (
    "QGC WPL 120\n"
    "0\t0\t3\t16\t0.000000\t5.000000\t0.000000\t45.000000\t48.800000\t2.300000\t3.000000\t1\n"
    "1\t0\t3\t178\t1.000000\t2.000000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
    "2\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t48.800100\t2.300000\t0.000000\t1\n"
)


def test_wpl_120_has_no_home_row() -> None:
    mission = parse_wpl(WPL_120)
    assert [it.command for it in mission.items] == [16, 178, 21]
    assert mission.items[0] == MissionItem(command=16, frame=3, param2=5.0, param4=45.0,
                                           x=48.8, y=2.3, z=3.0)
    assert mission.planned_home is None and mission.warnings == ()
    again = parse_wpl(dump_wpl(mission))  # written as 110 with an unknown home row
    assert dump_wpl(mission).startswith("QGC WPL 110\n0\t1\t0\t16\t0.0")
    assert again.items == mission.items and again.planned_home is None


def test_wpl_110_row_0_takeoff_is_kept_with_a_warning() -> None:
    text = WPL.replace("0\t1\t0\t16\t0\t0\t0\t0", "0\t1\t3\t22\t0\t0\t0\t0")
    mission = parse_wpl(text, source="mp.waypoints")
    assert [it.command for it in mission.items] == [22, 22, 178, 16]
    assert mission.planned_home is None
    assert mission.warnings == ("mp.waypoints:2: row 0 is NAV_TAKEOFF, not a home waypoint: "
                                "kept as mission item 0 (as MAVSDK reads it); the planned home "
                                "is unknown",)


def test_wpl_positionless_item_may_have_nan_position() -> None:
    mission = parse_wpl(wpl_with(4, 9, "nan"))
    assert math.isnan(mission.items[1].x)


def test_wpl_size_limit(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="byte limit"):
        parse_wpl(WPL, max_bytes=20)
    path = tmp_path / "big.waypoints"
    path.write_text(WPL + "\n" * 1_100_000)
    with pytest.raises(MissionError, match="byte limit"):
        load_wpl(path)


# --- QGC legacy .mission ----------------------------------------------------------------


def test_legacy_mission_variants() -> None:
    old = REPO / "tests" / "data" / "peer_missions" / "qgroundcontrol" / "OldFileFormat.mission"
    doc = json.loads(old.read_text(encoding="utf-8"))
    doc["plannedHomePosition"] = {"coordinate": [47.0, 8.0, 400.0]}  # older QGC layout
    assert parse_legacy_mission(json.dumps(doc)).planned_home == (47.0, 8.0, 400.0)
    doc["items"][1]["coordinate"] = [47.0, 8.0]
    with pytest.raises(MissionError, match=r"items\[1\]\.coordinate: expected \[latitude, "):
        parse_legacy_mission(json.dumps(doc))
    doc["complexItems"] = [{"type": "ComplexItem"}]
    with pytest.raises(MissionError, match="complexItems: QGC's separate complex item list"):
        parse_legacy_mission(json.dumps(doc))
    with pytest.raises(MissionError, match=r"m\.mission: items: missing \(neither a \.plan"):
        parse_legacy_mission('{"version": 2}', source="m.mission")
    plan = parse_legacy_mission(json.dumps(qgc_plan()))  # a .plan saved as .mission
    assert_missions_equal(plan, parse_plan(json.dumps(qgc_plan())))


# --- conversion and dispatch -------------------------------------------------------------


def test_plan_to_wpl_and_back_keeps_the_mission(tmp_path: Path) -> None:
    mission = parse_plan(json.dumps(qgc_plan()))
    save_mission(mission, tmp_path / "m.waypoints")
    via_wpl = load_mission(tmp_path / "m.waypoints")
    assert via_wpl.items == mission.items
    assert via_wpl.planned_home == mission.planned_home
    save_mission(via_wpl, tmp_path / "m.plan")
    via_plan = load_mission(tmp_path / "m.plan")
    assert_missions_equal(via_plan, via_wpl)
    save_mission(via_plan, tmp_path / "again.txt")
    assert (tmp_path / "again.txt").read_text() == (tmp_path / "m.waypoints").read_text()


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match=r"unknown mission file type '\.kml'"):
        load_mission(tmp_path / "m.kml")
    with pytest.raises(MissionError, match=r"unknown mission file type '\.json'"):
        save_mission(Mission(), tmp_path / "m.json")


# --- validation ------------------------------------------------------------------------


GOOD = parse_plan(json.dumps(qgc_plan()))


def with_item(index: int, **changes: Any) -> Mission:
    items = list(GOOD.items)
    items[index] = replace(items[index], **changes)
    return GOOD.with_items(items)


def test_good_mission_validates() -> None:
    validate_mission(GOOD)
    validate_mission(GOOD, max_speed_m_s=20.0)


@pytest.mark.parametrize(("mission", "limit", "message"), [
    (Mission(), None, "mission has no items"),
    (with_item(0, x=NAN), None, "item 0 (NAV_TAKEOFF): x (latitude): not a finite number"),
    (with_item(2, z=math.inf), None, "item 2 (NAV_WAYPOINT): z (altitude): not a finite"),
    (with_item(3, y=math.nan), None, "item 3 (NAV_LOITER_TIME): y (longitude): not a finite"),
    (with_item(2, x=-90.01), None, "item 2 (NAV_WAYPOINT): x (latitude): -90.01 is out of"),
    (with_item(0, y=180.5), None, "item 0 (NAV_TAKEOFF): y (longitude): 180.5 is out of"),
    (with_item(2, frame=Frame.LOCAL_NED), None, "item 2 (NAV_WAYPOINT): frame: 1 is not"),
    (with_item(2, frame=Frame.MISSION), None, "item 2 (NAV_WAYPOINT): frame: 2 is not"),
    (with_item(1, frame=Frame.GLOBAL_RELATIVE_ALT), None,
     "item 1 (DO_CHANGE_SPEED): frame: 3 is not supported for this command"),
    (with_item(4, frame=Frame.LOCAL_ENU), None, "item 4 (NAV_RETURN_TO_LAUNCH): frame: 4"),
    (with_item(2, command=17), None, "item 2: command: 17 is not supported"),
    (with_item(1, param2=0.0), None,
     "item 1 (DO_CHANGE_SPEED): param2 (speed, m/s): expected a positive speed, got 0.0"),
    (with_item(1, param2=-1.0), None, "item 1 (DO_CHANGE_SPEED): param2 (speed, m/s)"),
    (with_item(1, param2=NAN), None, "param2 (speed, m/s): expected a positive speed, got nan"),
    (with_item(1, param1=7.0), None, "item 1 (DO_CHANGE_SPEED): param1 (speed type)"),
    (with_item(3, param1=-5.0), None, "item 3 (NAV_LOITER_TIME): param1 (hold time, s)"),
    (replace(GOOD, cruise_speed_m_s=None, hover_speed_m_s=None), 2.5,
     "item 1 (DO_CHANGE_SPEED): param2 (speed, m/s): 2.5 m/s is at or above the limit of "
     "2.5 m/s"),
    (replace(GOOD, cruise_speed_m_s=0.0), None, "mission cruise_speed_m_s: expected a positive"),
    (replace(GOOD, planned_home=(47.0, 200.0, 0.0)), None,
     "planned_home: y (longitude): 200.0 is out of range"),
])
def test_validate_names_item_and_field(mission: Mission, limit: float | None,
                                       message: str) -> None:
    with pytest.raises(MissionError) as info:
        validate_mission(mission, max_speed_m_s=limit)
    assert message in str(info.value)


def test_a_files_fast_cruise_speed_is_reported_not_refused() -> None:
    """QGC writes its defaults (15 m/s cruise, 5 m/s hover) in every plan; neither pilot
    flies them (speeds come from DO_CHANGE_SPEED), so they are skip findings, not errors."""
    mission = replace(GOOD, items=GOOD.items[:1])
    findings = validate_mission(mission, max_speed_m_s=0.5)
    speed = [f for f in findings if f.index is None]
    assert [f.severity for f in speed] == ["skip", "skip"]
    assert "mission cruise_speed_m_s: 15 m/s is at or above the limit of 0.5 m/s; not flown" \
        in speed[0].reason


def test_validate_rejects_a_bad_limit() -> None:
    with pytest.raises(ValueError, match="max_speed_m_s"):
        validate_mission(GOOD, max_speed_m_s=-1.0)


# --- bundled scenarios -------------------------------------------------------------------


PAPER_PATH_ENU = {  # section 4.3, world ENU metres, the pad 0.95 m beside the line
    "home": (0.25, 0.0, 0.3),
    "climb_end": (0.25, 0.0, 0.5),
    "inspection_start": (1.2, 0.0, 1.5),
    "inspection_end": (1.2, 1.5, 1.5),
    "descent_start": (0.25, 1.5, 0.5),
    "landing": (0.25, 1.5, 0.0),
}


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_scenario_follows_the_paper_path(name: str) -> None:
    mission = load_plan(scenario_path(name))
    validate_mission(mission, max_speed_m_s=0.5)  # the paper's axis limit M
    assert [Command(it.command) for it in mission.items] == [
        Command.NAV_TAKEOFF, Command.DO_CHANGE_SPEED, Command.NAV_WAYPOINT,
        Command.NAV_WAYPOINT, Command.NAV_WAYPOINT, Command.NAV_LAND]
    assert all(it.frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.MISSION) for it in mission.items)
    assert mission.planned_home is not None
    home_enu = DEFAULT_ORIGIN.geodetic_to_enu(*mission.planned_home)
    np.testing.assert_allclose(home_enu, PAPER_PATH_ENU["home"], atol=1e-3)

    home_alt_m = DEFAULT_ORIGIN.alt_m + 0.3  # the pad top
    positions = [item_position_enu(it, DEFAULT_ORIGIN, home_alt_m) for it in mission.items]
    assert positions[1] is None
    expected = [PAPER_PATH_ENU[k] for k in ("climb_end", "inspection_start",
                                            "inspection_end", "descent_start", "landing")]
    for got, want in zip([positions[0], *positions[2:]], expected, strict=True):
        assert got is not None
        np.testing.assert_allclose(got, want, atol=1e-3)

    speed = mission.items[1]
    assert (speed.param1, speed.param2, speed.param3) == (1.0, 0.2, -1.0)
    assert mission.items[0].z == pytest.approx(0.2)
    powerline = mission.extra["powerline"]
    assert powerline["world_enu_m"]["home_pad_top"] == [0.25, 0.0, 0.3]
    assert powerline["axis_speed_limit_m_s"] == [0.5, 0.5, 0.5]
    assert "0.3 m high take-off pad" in mission.notes


def test_scenario2_says_it_flies_the_same_path() -> None:
    one, two = load_plan(scenario_path("scenario1")), load_plan(scenario_path("scenario2"))
    assert one.items == two.items and one.planned_home == two.planned_home
    assert "Same flight path as scenario 1" in two.notes
    assert "world file" in two.notes


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_committed_scenario_files_are_generated(name: str) -> None:
    assert scenario_path(name).read_text(encoding="utf-8") == build_plan_text(name), (
        "regenerate with: python -m missions.scenarios_build")


def test_scenarios_build_check_passes() -> None:
    assert build_main(["--check"]) == 0


def test_unknown_scenario() -> None:
    with pytest.raises(KeyError, match="scenario1, scenario2"):
        scenario_path("scenario3")


def test_paper_numbers() -> None:
    assert (PATH.takeoff_start_enu_m, PATH.climb_end_enu_m, PATH.inspection_start_enu_m,
            PATH.inspection_end_enu_m, PATH.descent_start_enu_m,
            PATH.landing_enu_m) == tuple(PAPER_PATH_ENU.values())
    assert (PATH.climb_speed_m_s, PATH.inspection_speed_m_s, PATH.descent_speed_m_s) == (
        0.2, 0.2, 0.2)
    assert PATH.axis_speed_limit_m_s == (0.5, 0.5, 0.5)
    assert [(a.rmse_m, a.max_abs_m, a.mean_abs_m) for a in (TABLE2.x, TABLE2.y, TABLE2.z)] == [
        (0.012, 0.025, 0.009), (0.015, 0.032, 0.011), (0.008, 0.018, 0.006)]
    detected = [r for r in TABLE3.rows if r.detected]
    assert (TABLE3.detections, TABLE3.runs) == (len(detected), len(TABLE3.rows)) == (9, 10)
    errors = [r.hover_error_m for r in detected if r.hover_error_m is not None]
    assert sum(errors) / len(errors) == pytest.approx(TABLE3.mean_hover_error_m, abs=5e-4)
    assert TABLE3.mean_hover_error_m == 0.131


# --- command line ------------------------------------------------------------------------


def run_convert(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "missions.convert", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60, check=False)


def test_cli_converts_a_scenario(tmp_path: Path) -> None:
    out = tmp_path / "s1.waypoints"
    done = run_convert(str(scenario_path("scenario1")), str(out))
    assert done.returncode == 0, done.stderr
    first, *rest = done.stdout.strip().splitlines()
    assert "6 items (NAV_TAKEOFF 1, DO_CHANGE_SPEED 1, NAV_WAYPOINT 3, NAV_LAND 1)" in first
    assert rest == ["lost: notes: WPL has no place for them",
                    "lost: cruise speed 0.2 m/s: WPL has no place for it",
                    "lost: hover speed 0.2 m/s: WPL has no place for it",
                    "lost: the powerline section (world coordinates, limits): WPL has no place "
                    "for it"]
    assert load_wpl(out).items == load_plan(scenario_path("scenario1")).items


def test_cli_exits_2_on_a_bad_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.plan"
    bad.write_text(plan_with(lambda d: _items(d)[3]["params"].__setitem__(4, "abc")))
    out = tmp_path / "out.waypoints"
    done = run_convert(str(bad), str(out))
    assert done.returncode == 2
    assert f"error: {bad}: mission.items[3].params[4]: expected a number or null" in done.stderr
    assert not out.exists()


def test_cli_exits_2_on_an_invalid_mission(tmp_path: Path) -> None:
    bad = tmp_path / "bad.waypoints"
    bad.write_text(wpl_with(3, 6, "0"))  # DO_CHANGE_SPEED to 0 m/s
    done = run_convert(str(bad), str(tmp_path / "out.plan"), "--max-speed", "0.5")
    assert done.returncode == 2
    assert "item 1 (DO_CHANGE_SPEED): param2 (speed, m/s)" in done.stderr


def test_cli_speed_limit(tmp_path: Path) -> None:
    done = run_convert(str(scenario_path("scenario1")), str(tmp_path / "o.plan"),
                       "--max-speed", "0.2")
    assert done.returncode == 2
    assert "at or above the limit of 0.2 m/s" in done.stderr


def test_deepcopy_of_extra_is_independent() -> None:
    mission = parse_plan(json.dumps(qgc_plan()))
    before = copy.deepcopy(mission.extra)
    dump_plan(mission)
    assert mission.extra == before  # writing never changes the mission
