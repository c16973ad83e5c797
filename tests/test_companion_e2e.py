"""Scenario 1 end to end: a SITL process and a companion process talking MAVLink over UDP.

Also: the same mission through the lockstep runner, which must agree with the
multi-process run within a stated tolerance, and the run evidence the companion leaves.

Tolerance between the two engines (per axis, over the inspection leg): RMSE within
0.5 mm and maximum error within 1.5 mm. They run the same vehicle, attitude loop and
companion code; what differs is the link (setpoint latency set by when telemetry
arrives, 50 Hz position telemetry quantised to float32, time stamps in whole
milliseconds).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import PATH, TABLE2, scenario_path
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO

M = mavlink2
AIM_M = 0.005  # the aim on every axis; the paper's Table 2 is the floor


def mission_messages(name: str) -> list[mavlink2.MAVLink_mission_item_int_message]:
    wire = load_plan(scenario_path(name)).to_wire()
    return [M.MAVLink_mission_item_int_message(1, 1, *w) for w in wire]


def fly_companion(sitl, runs, run_id: str, *args: str) -> subprocess.CompletedProcess:
    """The companion's documented command line on the SITL's offboard link, flying the
    uploaded mission from start to disarm (``--start --arm``)."""
    return subprocess.run(
        [sys.executable, "-m", "companion", "--connect",
         f"udpin://127.0.0.1:{sitl.ports.offboard_remote}", "--start", "--arm",
         "--runs", str(runs), "--run-id", run_id, "--timeout", "30", *args],
        cwd=REPO, capture_output=True, text=True, timeout=240)


def check_tracking(metrics: dict) -> None:
    for axis in "xyz":
        paper = getattr(TABLE2, axis)
        m = metrics[axis]
        assert m["rmse_m"] <= paper.rmse_m, axis
        assert m["rmse_m"] <= AIM_M, axis
        assert m["max_abs_speed_m_s"] < PATH.axis_speed_limit_m_s["xyz".index(axis)], axis
    assert metrics["samples"] > 300  # 8 s of inspection at 50 Hz
    assert metrics["speed_limit_respected"]


@pytest.mark.integration
def test_scenario1_over_mavlink_matches_lockstep(start_sitl, tmp_path) -> None:
    # 2x, not 4x: a 50 ms wall-clock hiccup of either process is 0.2 s of flight at 4x,
    # and on a slow 2-core machine that alone broke the 0.5 mm agreement (one run in two).
    sitl = start_sitl("--world", "scenario1", "--speedup", "2", "--no-camera")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
    proc = fly_companion(sitl, tmp_path, "s1")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run = tmp_path / "s1"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["completed"] and summary["landed"] and summary["disarmed"]
    assert summary["autopilot"] == "PX4"
    check_tracking(summary["metrics"])

    # the evidence: telemetry, events with every phase, and a .tlog of both directions
    header = (run / "telemetry.csv").read_text().splitlines()[0]
    assert header.startswith("time_s,phase,mode,armed,ref_x")
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    phases = [e["phase"] for e in events if "phase" in e]
    # the autopilot may disarm during the thrust ramp, before the companion's "landed"
    assert phases[:4] == ["takeoff", "inspect", "descend", "touchdown"], phases
    assert phases[4:] in ([], ["landed"]), phases
    tlog = mavutil.mavlink_connection(str(run / "flight.tlog"))
    kinds = set()
    while (msg := tlog.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED", "HEARTBEAT"} <= kinds

    # the lockstep runner flies the same mission within the stated tolerance
    lockstep = fly_finite_time(load_plan(scenario_path("scenario1")),
                               bundled_scene("scenario1"))
    assert lockstep.landed and lockstep.disarmed
    check_tracking(lockstep.metrics)
    for axis in "xyz":
        a, b = summary["metrics"][axis], lockstep.metrics[axis]
        # One pilot core on both paths (companion.pilot): five runs at load 3-4 differed
        # by at most 0.15 mm of RMSE and 0.5 mm of maximum on any axis (the MAVLink
        # path's float32 positions and its 50 Hz telemetry's timing).
        assert abs(a["rmse_m"] - b["rmse_m"]) <= 0.0005, axis
        assert abs(a["max_abs_m"] - b["max_abs_m"]) <= 0.0015, axis


def test_lockstep_is_deterministic_and_flies_scenario1() -> None:
    mission = load_plan(scenario_path("scenario1"))
    scene = bundled_scene("scenario1")
    first = fly_finite_time(mission, scene, params={"SIM_GPS_NOISE": 0.002, "SIM_SEED": 7})
    second = fly_finite_time(mission, scene, params={"SIM_GPS_NOISE": 0.002, "SIM_SEED": 7})
    assert first.rows == second.rows
    clean = fly_finite_time(mission, scene)
    check_tracking(clean.metrics)
    assert [text for _, text in clean.events] == [
        "Phase: takeoff", "Phase: inspect", "Phase: descend", "Phase: touchdown", "Phase: landed"]


@pytest.mark.parametrize("max_time_s", [0.5, 3.0])  # before the law's first step; mid-take-off
def test_a_lockstep_run_cut_short_reports_no_tracking_and_no_completion(max_time_s) -> None:
    result = fly_finite_time(load_plan(scenario_path("scenario1")), bundled_scene("scenario1"),
                             max_time_s=max_time_s)
    assert not result.completed and not result.landed
    assert result.metrics["samples"] == 0
    assert all(result.metrics[a]["rmse_m"] is None for a in "xyz")
