"""Scenario 2 end to end over MAVLink: SITL (with its camera stream) and companion processes.

The mission is Scenario 2's path as a corridor scan planned along the world's conductor
(``missions.corridor``, what the GCS's "Plan along this line" builds; the same items as
scenario2.plan plus the corridor's two camera-trigger items). The object must be
detected by the companion's vision on the SITL's JPEG frames, the hover point reached
(error against the world file's truth), the captures saved and announced, the images
the camera items ask for taken, tracking resumed beyond the object, and the vehicle
landed and disarmed.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from gcs.vehicle_state import StateView, VehicleState
from missions.camera_commands import MISSION_IMAGE_INDEX0
from missions.frames import DEFAULT_ORIGIN
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from missions.wire import companion_gcs
from missions.world import load_world, world_path
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO

M = mavlink2


def corridor_plan(world):
    from missions.corridor import beside_the_line_mission, corridor_scan_from_conductor
    from missions.frames import DEFAULT_ORIGIN

    home = world.spawn.position_m
    corridor = corridor_scan_from_conductor(
        world, origin=DEFAULT_ORIGIN, home_enu_m=home, clearance_m=0.9, start_distance_m=1.75,
        end_distance_m=3.25, trigger_distance_m=0.5, spacing_m=1.0)
    mission = beside_the_line_mission(corridor, world=world, origin=DEFAULT_ORIGIN,
                                      speed_m_s=0.2)
    bundled = load_plan(scenario_path("scenario2"))
    same_path = mission.with_items([it for it in mission.items if it.command != 206])
    # to the 1e-7 degree of the wire (repr: NaN, "unset", equals NaN)
    assert [repr(w) for w in same_path.to_wire()] == [repr(w) for w in bundled.to_wire()]
    return mission


def _changes(values: list[str]) -> list[str]:
    """Each value once per run of equal ones (a re-sent state is one change)."""
    return [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]


def as_the_gcs_sees(tlog_path) -> tuple[StateView, list[str], list[str], list[str]]:
    """The GCS's model fed with every message of the companion's tlog (what the vehicle
    sent the companion and what the companion sent), as the GCS would receive them;
    with what was decoded on the way, in order: the phases of the STATUSTEXTs, the
    periodic phase states and the protocol states (both re-sent)."""
    state = VehicleState(DEFAULT_ORIGIN)
    decoder = companion_gcs.Decoder()
    phases: list[str] = []
    phase_states: list[str] = []
    states: list[str] = []
    tlog = mavutil.mavlink_connection(str(tlog_path))
    while (msg := tlog.recv_match()) is not None:
        state.handle(msg)
        for got in decoder.feed(msg):
            if isinstance(got, companion_gcs.CompanionPhase):
                phases.append(got.phase)
            elif isinstance(got, companion_gcs.PhaseState):
                phase_states.append(got.phase)
            elif isinstance(got, companion_gcs.ProtocolState):
                states.append(got.state)
    assert not decoder.refused, decoder.refused
    return state.snapshot(), phases, phase_states, states


@pytest.mark.integration
def test_scenario2_over_mavlink(start_sitl, tmp_path, vision_compiled) -> None:
    world = load_world(world_path("scenario2"))
    sitl = start_sitl("--world", "scenario2", "--speedup", "1.5")
    wire = corridor_plan(world).to_wire()
    with gcs_peer(sitl.ports) as gcs:
        items = [M.MAVLink_mission_item_int_message(1, 1, *w) for w in wire]
        assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED
    proc = subprocess.run(
        [sys.executable, "-W", "ignore", "-m", "companion", "--connect",
         f"udpin://127.0.0.1:{sitl.ports.offboard_remote}", "--start", "--arm",
         "--camera", str(sitl.ports.camera), "--runs", str(tmp_path), "--run-id", "s2",
         "--timeout", "30"],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = tmp_path / "s2"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["completed"] and summary["landed"] and summary["disarmed"]
    inspection = summary["inspection"]
    approaches = [s for s in inspection["states"] if s.endswith(": APPROACH")]
    assert len(approaches) == 1  # detected once, on the line
    # hover error against the truth: object position from the world + the hover offset
    target = np.array(world.objects[0].position_m) + np.array([0.0, 0.0, 0.9])
    hover = np.array(inspection["hover_mean_enu_m"])
    assert np.linalg.norm(hover - target) <= 0.05  # the paper reaches 0.131 m
    # captures: four yaw angles, saved with their pose, announced on MAVLink
    assert len(inspection["captures"]) == 4
    for c in inspection["captures"]:
        stem = run / "captures" / f"obj{c['object_id']}_{c['index']}"
        assert stem.with_suffix(".png").stat().st_size > 1000
        assert json.loads(stem.with_suffix(".json").read_text())["object_id"] == c["object_id"]
    tlog = mavutil.mavlink_connection(str(run / "flight.tlog"))
    kinds: dict[str, int] = {}
    while (msg := tlog.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    assert kinds.get("CAMERA_IMAGE_CAPTURED", 0) == 4 + summary["mission_camera"]["saved"]
    # the corridor's camera items: an image every 0.5 m of the 1.5 m leg, from its start
    camera = summary["mission_camera"]
    assert camera["captures"] == camera["saved"] >= 3 and camera["not_done"] == []
    shots = sorted((run / "captures").glob("img*_item3.json"))
    assert len(shots) == camera["saved"]
    north = [json.loads(p.read_text())["pos_enu_m"][1] for p in shots]
    assert north[0] == pytest.approx(0.0, abs=0.02) and np.all(np.diff(north) >= 0.5 - 1e-9)
    assert kinds.get("DEBUG_VECT", 0) >= 1
    # what the GCS makes of what this companion process sent (missions.wire.companion_gcs)
    view, phases, phase_states, states = as_the_gcs_sees(run / "flight.tlog")
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    said = [e for e in events if e["event"] == "status"]
    assert phases == [e["phase"] for e in said if "phase" in e] and "inspect" in phases
    # the states: each change at once, then re-sent while it lasts (a lost one corrected)
    assert _changes(phase_states) == phases and len(phase_states) > 2 * len(phases)
    assert _changes(states) == _changes([e["state"] for e in said if "state" in e])
    assert "INSPECT" in states and len(states) > len(_changes(states))
    assert view.companion_phase == phases[-1] and view.companion_protocol == states[-1]
    (detection,) = view.detections
    assert detection.label == "on line"
    assert np.linalg.norm(np.array(detection.position_enu) - world.objects[0].position_m) < 0.2
    # the protocol's four (the corridor's camera items' are numbered from 100000)
    inspected = [c for c in view.captures if c.index < MISSION_IMAGE_INDEX0]
    assert len(inspected) == 4 and all(c.success for c in view.captures)
    for capture in inspected:
        assert np.linalg.norm(np.array(capture.position_enu) - target) < 0.1
    assert view.error_rows > 100
    # tracking resumed beyond the object
    after = inspection["after_object"]
    assert after["samples"] > 20
    for axis in "xyz":
        assert after[axis]["rmse_m"] < 0.01  # the paper: under 0.02 m
    assert summary["metrics"]["speed_limit_respected"]
