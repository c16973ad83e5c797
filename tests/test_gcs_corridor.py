"""The ground station's corridor scans at the viser-handle level (the browser test,
tests/test_gcs_browser.py, loads one in a real page): the QGC corridor plan drawn (centre
line, band, vertex handles), its width and a vertex edited and the waypoints generated
again, written back as QGC writes it, and "plan along this line" on Scenario 2."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs.app import GroundStation, Options
from gcs.mission_client import UploadEnvelope
from missions.complex_items import CORRIDOR_SCAN
from missions.frames import DEFAULT_ORIGIN as ORIGIN
from missions.mission import Command, item_position_enu
from missions.plan_file import dump_plan, parse_plan
from missions.wire.urls import parse_url
from missions.world import load_world, world_path

PLAN = Path(__file__).parent / "data" / "peer_missions" / "constructed" / "corridor_scan.plan"
WORLD = load_world(world_path("scenario2"))


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def station() -> Iterator[GroundStation]:
    gs = GroundStation(Options(endpoint=parse_url(f"udpin://127.0.0.1:{free_port(2)}"),
                               origin=ORIGIN, port=free_port(), world=WORLD))
    try:
        yield gs
    finally:
        gs.server.stop()


def nodes(gs: GroundStation, prefix: str) -> dict[str, object]:
    return {n.name: n for n in gs.scene._corridor_nodes if n.name.startswith(prefix)}


def test_a_qgc_corridor_plan_is_drawn_edited_and_written_back(station: GroundStation) -> None:
    gs = station
    view = gs.editor.load_upload(PLAN.name, PLAN.read_bytes())
    assert not view.error, view.message
    gs.draw(0)
    drawn = nodes(gs, "/plan/corridor_0/")
    assert {"/plan/corridor_0/line", "/plan/corridor_0/band", "/plan/corridor_0/label"} <= set(
        drawn)
    vertices = [drawn[f"/plan/corridor_0/vertex_{i}"] for i in range(3)]
    assert len([n for n in drawn if "/drag_" in n]) == 3  # one handle per vertex
    corridor = view.mission.complex_items[0]
    home_z = view.mission.planned_home[2] - ORIGIN.alt_m
    for (lat, lon), v in zip(corridor.polyline, vertices, strict=True):
        expected = ORIGIN.geodetic_to_enu(lat, lon, ORIGIN.alt_m)
        np.testing.assert_allclose(v.position[:2], expected[:2], atol=1e-3)
        assert v.position[2] == pytest.approx(home_z + 15.0, abs=1e-3)  # DistanceToSurface
    band = np.asarray(drawn["/plan/corridor_0/band"].points).reshape(-1, 3)
    line = np.asarray(drawn["/plan/corridor_0/line"].points).reshape(-1, 3)
    first = line[0]
    assert min(np.hypot(*(band[:, :2] - first[:2]).T)) == pytest.approx(5.0, abs=0.01)
    assert "Corridor scan 0: width 10 m, 3 vertices, 5 items" in gs.panels.corridor_md.content

    gs.corridor_width(45.0)  # the panel's "Apply width": three transects of 20 m
    gs.draw(0)
    edited = gs.editor.view.mission
    assert not gs.editor.view.error, gs.editor.view.message
    c = edited.complex_items[0]
    assert c.corridor_width_m == 45.0 and len(c.items) == 3 * 5 and c.intact(edited.items)
    assert "width 45 m" in gs.panels.corridor_md.content

    moved = np.array(vertices[2].position) + np.array([10.0, 0.0, 0.0])
    gs.on_corridor_drag(0, 2, moved)  # the last vertex's handle let go 10 m east
    gs.draw(0)
    edited = gs.editor.view.mission
    c = edited.complex_items[0]
    end = ORIGIN.geodetic_to_enu(*c.polyline[2], ORIGIN.alt_m)
    np.testing.assert_allclose(end[:2], moved[:2], atol=1e-6)
    assert c.intact(edited.items) and c.corridor_width_m == 45.0

    saved = json.loads(dump_plan(edited))  # what "Save .plan" writes
    simple_before = [i for i in json.loads(PLAN.read_text())["mission"]["items"]
                     if i["type"] == "SimpleItem"]
    items = saved["mission"]["items"]
    (scan,) = [i for i in items if i["type"] == "ComplexItem"]
    assert (scan["complexItemType"], scan["version"], scan["CorridorWidth"]) == (
        CORRIDOR_SCAN, 2, 45.0)
    assert scan["polyline"][2] == list(c.polyline[2])
    assert len(scan["TransectStyleComplexItem"]["Items"]) == 15
    assert [i["command"] for i in items if i["type"] == "SimpleItem"] == [
        i["command"] for i in simple_before]
    assert parse_plan(dump_plan(edited)).complex_items == edited.complex_items


def test_a_bad_corridor_edit_is_refused_and_the_mission_kept(station: GroundStation) -> None:
    gs = station
    gs.editor.load_upload(PLAN.name, PLAN.read_bytes())
    before = gs.editor.view.mission
    gs.corridor_width(500.0)
    assert gs.editor.view.error and "corridor width" in gs.editor.view.message
    first = gs.editor.corridors(before)[0].line_enu
    gs.on_corridor_drag(0, 1, first[0])  # onto its neighbour: two vertices coincide
    assert gs.editor.view.error and "coincide" in gs.editor.view.message
    assert gs.editor.view.mission is before


def test_plan_along_the_scenario2_conductor(station: GroundStation) -> None:
    gs = station
    gs.plan_corridor(0.9, 0.5, 1.75, 3.25)  # the panel's "Plan along this line"
    view = gs.editor.view
    assert not view.error, view.message
    mission = view.mission
    assert [it.command for it in mission.items] == [22, 178, 16, 206, 16, 206, 21]
    home_alt = mission.planned_home[2]
    wps = [item_position_enu(it, ORIGIN, home_alt) for it in mission.items
           if it.command == Command.NAV_WAYPOINT]
    np.testing.assert_allclose(wps, [(1.2, 0.0, 1.5), (1.2, 1.5, 1.5)], atol=1e-6)
    land = item_position_enu(mission.items[-1], ORIGIN, home_alt)
    np.testing.assert_allclose(land[:2], WORLD.spawn.position_m[:2], atol=1e-6)  # the pad
    UploadEnvelope().check(mission)  # what "Upload to vehicle" lets through
    gs.draw(0)
    line = np.asarray(nodes(gs, "/plan/corridor_0/line")["/plan/corridor_0/line"].points)
    np.testing.assert_allclose(line.reshape(-1, 3), [(1.2, 0.0, 1.5), (1.2, 1.5, 1.5)],
                               atol=1e-6)  # over the conductor, 0.9 m above it
    assert nodes(gs, "/plan/corridor_0/band") == {}  # width 0: one transect on the line
    gs.plan_corridor(0.9, 0.5, 4.0, 2.0)
    assert gs.editor.view.error and "is not inside" in gs.editor.view.message
