"""The companion's report and the lockstep comparison command; operator takeover."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO

M = mavlink2


def test_report_regenerates_table2_and_plots_from_the_telemetry(tmp_path) -> None:
    run = tmp_path / "s1"
    result = fly_finite_time(load_plan(scenario_path("scenario1")), bundled_scene("scenario1"),
                             run_dir=run)
    out = subprocess.run([sys.executable, "-m", "companion.report", str(run)], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    rmse_y = result.metrics["y"]["rmse_m"]
    assert f"| y | {rmse_y:.4f} |" in out  # the same number, recomputed from the CSV
    for name in ("path3d.png", "errors.png", "velocity.png"):
        assert (run / name).stat().st_size > 10_000
    summary = json.loads((run / "summary.json").read_text())
    assert summary["landed"] and summary["disarmed"]
    bad = subprocess.run([sys.executable, "-m", "companion.report", str(tmp_path / "none")],
                         cwd=REPO, capture_output=True, text=True)
    assert bad.returncode == 2 and "none" in bad.stderr


def test_compare_prints_both_pilots_beside_the_paper() -> None:
    out = subprocess.run([sys.executable, "-m", "lockstep.compare"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    assert "Finite-time law (companion, OFFBOARD)" in out
    assert "PX4-style cascade (SITL, AUTO.MISSION)" in out
    assert out.count("paper RMSE") == 2
    assert "finite-time: landed True, disarmed True, speed limit respected True" in out
    assert "cascade: landed True, disarmed True, speed limit respected True" in out


@pytest.mark.integration
def test_companion_stops_commanding_when_the_operator_takes_over(start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "2", "--no-camera")
    wire = load_plan(scenario_path("scenario1")).to_wire()
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission([M.MAVLink_mission_item_int_message(1, 1, *w)
                                   for w in wire]) == M.MAV_MISSION_ACCEPTED
        companion = subprocess.Popen(
            [sys.executable, "-m", "companion", "--connect",
             f"udpin://127.0.0.1:{sitl.ports.offboard_remote}", "--start", "--arm",
             "--runs", str(tmp_path), "--run-id", "takeover"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            gcs.wait_text("Phase: inspect", timeout_s=90)
            ack = gcs.set_mode(4, 3)  # the operator switches to AUTO.LOITER (hold)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            gcs.wait_text("companion stops", timeout_s=20)
            out, _ = companion.communicate(timeout=60)
        finally:
            if companion.poll() is None:
                companion.kill()
        # the vehicle stays in the operator's mode: no setpoint pulled it back
        beat = gcs.heartbeat_of_autopilot(where=lambda m: True)
        assert (beat.custom_mode >> 16) & 0xFF == 4 and (beat.custom_mode >> 24) == 3
    assert companion.returncode == 3, out
    summary = json.loads((tmp_path / "takeover" / "summary.json").read_text())
    assert not summary["completed"]
