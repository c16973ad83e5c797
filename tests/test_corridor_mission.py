"""Corridor scans built here (missions.corridor), checked against QGC's own test expectations
(CorridorScanComplexItemTest) and flown geometry on the Scenario 2 conductor."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from missions.complex_items import CORRIDOR_SCAN, insert_complex, replace_complex
from missions.corridor import (
    beside_the_line_mission,
    build_corridor_scan,
    corridor_outline_xy,
    corridor_polyline_xy,
    corridor_scan_from_conductor,
    corridor_transects_xy,
    inspection_mission,
    offset_polyline_xy,
    regenerate_corridor,
)
from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Mission, MissionError, item_position_enu
from missions.mission_io import SKIP, check_mission, flown_items, validate_mission
from missions.plan_file import dump_plan, parse_plan
from missions.world import load_world, world_path

WP, CAM = int(Command.NAV_WAYPOINT), 206
ORIGIN = DEFAULT_ORIGIN
HOME_ALT_M = ORIGIN.alt_m


def latlon(enu_xy: tuple[float, float]) -> tuple[float, float]:
    lat, lon, _ = ORIGIN.enu_to_geodetic(np.array([enu_xy[0], enu_xy[1], 0.0]))
    return lat, lon


# QGC's test polyline: 3 vertices, segments of D metres, north then 20 deg east of north.
D = 200.0
QGC_LINE_XY = [(0.0, 0.0), (0.0, D), (D * math.sin(math.radians(20)), D + D * math.cos(
    math.radians(20)))]
QGC_LINE = [latlon(v) for v in QGC_LINE_XY]
WIDTH = 50.0  # QGC: adjustedFootprintSide = width / 2 + 1 gives 2 transects


@pytest.mark.parametrize(("turnaround_m", "per_transect"), [
    (0.0, [WP, CAM, WP, WP, CAM]),  # QGC _createExpectedCommands(hasTurnaround=False, gate=False)
    (50.0, [WP, WP, CAM, WP, WP, CAM, WP]),  # (hasTurnaround=True, gate=False)
])
def test_item_commands_as_qgc_expects(turnaround_m: float, per_transect: list[int]) -> None:
    corridor = build_corridor_scan(QGC_LINE, origin=ORIGIN, altitude_m=50.0, width_m=WIDTH,
                                   spacing_m=WIDTH / 2 + 1, trigger_distance_m=D / 4,
                                   turnaround_m=turnaround_m)
    assert [it.command for it in corridor.items] == per_transect * 2
    assert corridor.kind == CORRIDOR_SCAN and corridor.corridor_width_m == WIDTH
    assert corridor.transect["CameraShots"] == math.ceil(2 * D / (D / 4)) * 2


def test_transect_count_and_spacing_limits() -> None:
    line = np.array(QGC_LINE_XY)
    assert len(corridor_transects_xy(line, width_m=WIDTH, spacing_m=WIDTH / 2 + 1)) == 2
    assert len(corridor_transects_xy(line, width_m=WIDTH, spacing_m=0.4)) == 1  # QGC's 0.5 m
    assert len(corridor_transects_xy(line, width_m=0.0, spacing_m=10.0)) == 1
    assert len(corridor_transects_xy(line, width_m=WIDTH, spacing_m=10.0)) == 5
    with pytest.raises(MissionError, match="more than 100"):
        corridor_transects_xy(line, width_m=1000.0, spacing_m=0.5)


def test_offset_polyline_keeps_the_distance_on_every_edge() -> None:
    line = np.array(QGC_LINE_XY)
    moved = offset_polyline_xy(line, 12.0)
    for i in range(len(line) - 1):  # each moved edge lies 12 m left of the original one
        d = line[i + 1] - line[i]
        normal = np.array([-d[1], d[0]]) / np.hypot(*d)
        for p in (moved[i], moved[i + 1]):
            assert float(np.dot(p - line[i], normal)) == pytest.approx(12.0, abs=1e-9)
    np.testing.assert_allclose(moved[0], [-12.0, 0.0], atol=1e-12)  # left of north is west


def test_lawnmower_and_entry_points() -> None:
    line = np.array([(0.0, 0.0), (0.0, 100.0)])
    t = corridor_transects_xy(line, width_m=20.0, spacing_m=10.0)
    assert [[(round(v[0], 6), round(v[1], 6), kind) for v, kind in tr] for tr in t] == [
        [(-5.0, 0.0, "entry"), (-5.0, 100.0, "exit")],
        [(5.0, 100.0, "entry"), (5.0, 0.0, "exit")]]
    first = {e: corridor_transects_xy(line, width_m=20.0, spacing_m=10.0, entry_point=e)[0][0][0]
             for e in range(4)}
    np.testing.assert_allclose(first[1], [5.0, 0.0])  # other side, same end
    np.testing.assert_allclose(first[2], [-5.0, 100.0])  # same side, other end
    np.testing.assert_allclose(first[3], [5.0, 100.0])


def test_built_corridor_round_trips_through_a_plan() -> None:
    corridor = build_corridor_scan(QGC_LINE, origin=ORIGIN, altitude_m=30.0, width_m=WIDTH,
                                   spacing_m=WIDTH / 2 + 1, trigger_distance_m=20.0)
    mission = insert_complex(Mission(planned_home=(*QGC_LINE[0], HOME_ALT_M)), corridor)
    doc = json.loads(dump_plan(mission))
    (saved,) = doc["mission"]["items"]
    assert (saved["complexItemType"], saved["version"], saved["CorridorWidth"]) == (
        "CorridorScan", 2, WIDTH)
    assert saved["polyline"] == [list(v) for v in QGC_LINE]
    assert len(saved["TransectStyleComplexItem"]["Items"]) == len(corridor.items)
    assert [it["doJumpId"] for it in saved["TransectStyleComplexItem"]["Items"]] == list(
        range(1, len(corridor.items) + 1))
    again = parse_plan(dump_plan(mission))
    assert again.items == mission.items and again.complex_items == mission.complex_items


def test_regenerate_after_editing_width_and_polyline() -> None:
    corridor = build_corridor_scan(QGC_LINE, origin=ORIGIN, altitude_m=30.0, width_m=WIDTH,
                                   spacing_m=WIDTH / 2 + 1, trigger_distance_m=20.0,
                                   acceptance_radius_m=0.5)
    mission = insert_complex(Mission(), corridor)
    wider = regenerate_corridor(corridor, origin=ORIGIN, width_m=3 * WIDTH)
    assert len(wider.items) == 6 * 5 and wider.corridor_width_m == 3 * WIDTH  # ceil(150/26)
    assert all(it.param2 == 0.5 for it in wider.items if it.command == WP)
    shorter = regenerate_corridor(wider, origin=ORIGIN, polyline=QGC_LINE[:2])
    assert [it.command for it in shorter.items] == [WP, CAM, WP, CAM] * 6
    edited = replace_complex(mission, 0, shorter)
    assert edited.items == shorter.items and edited.complex_items[0].intact(edited.items)
    assert parse_plan(dump_plan(edited)).complex_items[0].polyline == tuple(QGC_LINE[:2])


def test_scenario2_conductor_corridor_flies_the_papers_segment() -> None:
    world = load_world(world_path("scenario2"))
    home = (1.2, 0.0, 0.3)  # a pad top under the line, as the paper's (the default pattern)
    corridor = corridor_scan_from_conductor(
        world, origin=ORIGIN, home_enu_m=home, clearance_m=0.9, start_distance_m=1.75,
        end_distance_m=3.25, trigger_distance_m=0.5, spacing_m=1.0)
    assert [it.command for it in corridor.items] == [WP, CAM, WP, CAM]
    assert corridor.distance_to_surface_m == pytest.approx(1.2)  # 0.6 + 0.9 - 0.3
    positions = [item_position_enu(it, ORIGIN, ORIGIN.alt_m + home[2])
                 for it in corridor.items if it.command == WP]
    np.testing.assert_allclose(positions, [(1.2, 0.0, 1.5), (1.2, 1.5, 1.5)], atol=1e-6)
    mission = inspection_mission(corridor, origin=ORIGIN, home_enu_m=home, speed_m_s=0.2)
    assert [it.command for it in mission.items] == [22, 178, WP, CAM, WP, CAM, 21]
    assert mission.complex_items[0].start == 2 and mission.complex_items[0].intact(mission.items)
    skips = validate_mission(mission, max_speed_m_s=0.5)
    assert [(f.index, f.severity) for f in skips] == [(3, SKIP), (5, SKIP)]
    land = item_position_enu(mission.items[-1], ORIGIN, ORIGIN.alt_m + home[2])
    np.testing.assert_allclose(land, (1.2, 1.5, 0.0), atol=1e-6)
    assert [i for i, _ in flown_items(mission, max_speed_m_s=0.5)] == [0, 1, 2, 4, 6]


def test_corridor_drawing_geometry() -> None:
    world = load_world(world_path("scenario2"))
    corridor = corridor_scan_from_conductor(world, origin=ORIGIN, home_enu_m=(1.2, 0.0, 0.3),
                                            clearance_m=0.9, width_m=2.0, spacing_m=1.0)
    np.testing.assert_allclose(corridor_polyline_xy(corridor, ORIGIN),
                               [(1.2, -1.75), (1.2, 3.25)], atol=1e-6)  # pylon to pylon
    np.testing.assert_allclose(corridor_outline_xy(corridor, ORIGIN),
                               [(0.2, -1.75), (0.2, 3.25), (2.2, 3.25), (2.2, -1.75)], atol=1e-6)
    xs = sorted({round(float(p[0]), 6) for p in (
        item_position_enu(it, ORIGIN, ORIGIN.alt_m + 0.3) for it in corridor.items
        if it.command == WP)})
    assert xs == [0.7, 1.7]  # two transects, half a spacing either side of the line
    one = corridor_scan_from_conductor(world, origin=ORIGIN, home_enu_m=(1.2, 0.0, 0.3),
                                       clearance_m=0.9, width_m=0.4, spacing_m=0.2)
    assert len(one.items) == 2  # QGC flies one transect below 0.5 m spacing


def test_bad_corridor_inputs_are_refused() -> None:
    world = load_world(world_path("scenario2"))
    with pytest.raises(MissionError, match="conductor 3: the world has 1"):
        corridor_scan_from_conductor(world, origin=ORIGIN, home_enu_m=(0, 0, 0), conductor=3,
                                     clearance_m=1.0)
    with pytest.raises(MissionError, match=r"segment \[4.0, 2.0\] m is not inside"):
        corridor_scan_from_conductor(world, origin=ORIGIN, home_enu_m=(0, 0, 0),
                                     clearance_m=1.0, start_distance_m=4.0, end_distance_m=2.0)
    with pytest.raises(MissionError, match="two consecutive vertices coincide"):
        build_corridor_scan([QGC_LINE[0], QGC_LINE[0]], origin=ORIGIN, altitude_m=10.0,
                            width_m=0.0, spacing_m=0.0, trigger_distance_m=0.0)
    with pytest.raises(MissionError, match="width_m: expected a finite number"):
        build_corridor_scan(QGC_LINE, origin=ORIGIN, altitude_m=10.0, width_m=math.nan,
                            spacing_m=1.0, trigger_distance_m=0.0)
    assert check_mission(insert_complex(Mission(), build_corridor_scan(
        QGC_LINE, origin=ORIGIN, altitude_m=10.0, width_m=0.0, spacing_m=0.0,
        trigger_distance_m=0.0))) == []  # no camera items, nothing skipped


def test_scenario2_corridor_flown_by_the_sitls_auto_mission() -> None:
    """The corridor plan, camera items included, flown by the SITL autopilot's AUTO.MISSION:
    every item reached in order (the camera items passed over), on the line, landed."""
    from sitl.autopilot import Autopilot, FlightMode
    from sitl.params import ParamStore

    world = load_world(world_path("scenario2"))
    home = world.spawn.position_m  # the pad beside the line
    corridor = corridor_scan_from_conductor(
        world, origin=ORIGIN, home_enu_m=home, clearance_m=0.9, start_distance_m=1.75,
        end_distance_m=3.25, trigger_distance_m=0.5, spacing_m=1.0)
    mission = beside_the_line_mission(corridor, world=world, origin=ORIGIN, speed_m_s=0.2)
    ap = Autopilot(ParamStore(), origin=ORIGIN, spawn_enu_m=home,
                   ground_height_m=world.ground_height_m)
    ap.set_mission(list(mission.items))
    assert ap.set_mode(FlightMode.MISSION).ok and ap.arm().ok
    track, reached = [], []
    for _ in range(250 * 45):
        ap.tick()
        track.append(ap.est.pos_enu_m.copy())
        reached += [seq for kind, seq in ap.mission_events if kind == "reached"]
        ap.mission_events.clear()
        if not ap.armed:
            break
    track = np.array(track)
    assert not ap.armed  # landed and disarmed by itself
    assert reached == list(range(len(mission.items)))
    np.testing.assert_allclose(track[-1], (home[0], 1.5, 0.0), atol=0.02)  # beside it
    # from 0.2 m on: the cascade settles for 0.1 m after the slanted climb's corner (its
    # waypoint is accepted 0.1 m early), as in tests/test_autopilot.py
    inspecting = (track[:, 1] > 0.2) & (track[:, 1] < 1.4)
    assert np.abs(track[inspecting, 0] - 1.2).max() < 0.01
    assert np.abs(track[inspecting, 2] - 1.5).max() < 0.02
