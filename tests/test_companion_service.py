"""The companion as a service against our SITL: mission after mission from one process
start, each on the operator's start, through a reboot of the autopilot; restarted
mid-flight it never flies the mission from the start nor arms without a new start; on
an autopilot that does not disarm by itself it finishes the landing with its own LAND
and disarm requests, and does not take its own LAND for a takeover."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO, SitlProcess, stop_process
from tests.test_companion_e2e import mission_messages

M = mavlink2
COMPANION = (1, M.MAV_COMP_ID_ONBOARD_COMPUTER)


def companion(sitl, tmp_path, run_id: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "companion", "--connect",
         f"udpin://127.0.0.1:{sitl.ports.offboard_remote}", "--runs", str(tmp_path),
         "--run-id", run_id, "--timeout", "30", *args],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def start(gcs) -> None:
    ack = gcs.command(M.MAV_CMD_MISSION_START, 0, 0, target=COMPANION)
    assert ack.result == M.MAV_RESULT_ACCEPTED


@pytest.mark.integration
def test_three_missions_from_one_process_start(start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera")
    rebooted: SitlProcess | None = None
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        mark = gcs.mark()
        proc = companion(sitl, tmp_path, "svc", "--service", "--missions", "3", "--arm")
        try:
            for flight in range(3):
                if flight == 2:  # the autopilot reboots (a new process, its clock at 0)
                    sitl.stop()
                    rebooted = SitlProcess(sitl.instance, sitl.args).start()
                    gcs.heartbeat()
                    gcs.heartbeat_of_autopilot(since=gcs.mark(), timeout_s=30)
                    assert gcs.upload_mission(mission_messages("scenario1")) == \
                        M.MAV_MISSION_ACCEPTED
                    gcs.wait_text("Link: ", since=mark, timeout_s=30)
                gcs.wait_text("legs; waiting for start", since=mark, timeout_s=60)
                mark = gcs.mark()
                start(gcs)
                gcs.wait_text("Phase: inspect", since=mark, timeout_s=60)
                # a start while flying is refused, and does not queue the next flight
                ack = gcs.command(M.MAV_CMD_MISSION_START, 0, 0, target=COMPANION)
                assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED, flight
                gcs.wait_text("Disarmed: mission complete", since=mark, timeout_s=60)
            out, _ = proc.communicate(timeout=30)
        finally:
            stop_process(proc)
            if rebooted is not None:
                rebooted.stop()
    assert proc.returncode == 0, out
    for run_id in ("svc", "svc-2", "svc-3"):
        summary = json.loads((tmp_path / run_id / "summary.json").read_text())
        assert summary["completed"] and summary["landed"] and summary["disarmed"], run_id
        assert summary["metrics"]["samples"] > 300, run_id  # a whole inspection leg each
        assert summary["metrics"]["speed_limit_respected"], run_id
        phases = [json.loads(line).get("phase") for line in
                  (tmp_path / run_id / "events.jsonl").read_text().splitlines()]
        flown = [p for p in phases if p]  # the autopilot may disarm during the thrust ramp
        assert flown[:4] == ["takeoff", "inspect", "descend", "touchdown"], flown
        assert flown[4:] in ([], ["landed"]), flown


@pytest.mark.integration
def test_restarted_mid_flight_it_holds_and_waits_for_a_new_start(start_sitl, tmp_path) -> None:
    # COM_OBL_ACT 2: killed over the line, the failsafe returns to the pad beside it (to
    # land where it holds would land on the conductor: tests/test_companion_killed.py)
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera",
                      "--param", "COM_OBL_ACT=2")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        first = companion(sitl, tmp_path, "first", "--start", "--arm")
        second = None
        try:
            gcs.wait_text("Phase: inspect", timeout_s=60)
            first.kill()  # the companion dies mid-mission, the vehicle in the air
            first.wait()
            mark = gcs.mark()
            # --start and --arm given again: still no flight from the start in the air
            second = companion(sitl, tmp_path, "second", "--service", "--missions", "1",
                               "--start", "--arm")
            gcs.wait_text("armed at start: not flying the mission", since=mark,
                          timeout_s=60)
            # the autopilot's own failsafe brings it home; the companion then waits, disarmed
            gcs.wait_text("waiting for a new start", since=mark, timeout_s=90)
            gcs.wait_text("legs; waiting for start", since=mark, timeout_s=30)
            waited = gcs.mark()
            gcs.wait_sim(5.0)
            assert not [t for t in gcs.texts(since=mark) if t.startswith("Armed")]
            assert not [t for t in gcs.texts(since=mark) if t.startswith("Phase:")]
            beat = gcs.heartbeat_of_autopilot(since=waited)
            assert not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            start(gcs)  # the operator's start: now it flies, the whole mission
            gcs.wait_text("Disarmed: mission complete", since=waited, timeout_s=60)
            out, _ = second.communicate(timeout=30)
        finally:
            stop_process(first)
            if second is not None:
                stop_process(second)
    assert second.returncode == 0, out
    summary = json.loads((tmp_path / "second" / "summary.json").read_text())
    assert summary["completed"]


@pytest.mark.integration
def test_its_own_land_request_is_no_takeover(start_sitl, tmp_path) -> None:
    # COM_DISARM_LAND 0: this autopilot never disarms by itself after landing.
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera",
                      "--param", "COM_DISARM_LAND=0")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        proc = companion(sitl, tmp_path, "land", "--start", "--arm")
        try:
            out, _ = proc.communicate(timeout=120)
        finally:
            stop_process(proc)
    assert proc.returncode == 0, out
    events = [json.loads(line) for line in
              (tmp_path / "land" / "events.jsonl").read_text().splitlines()]
    texts = [e["text"] for e in events if e["event"] == "status"]  # the companion's own
    asked = [t for t in texts if t.startswith(("Still armed", "Disarmed", "Mode changed"))]
    assert asked == ["Still armed after touchdown: asking for LAND",
                     "Still armed after LAND: asking to disarm", "Disarmed: mission complete"]
    summary = json.loads((tmp_path / "land" / "summary.json").read_text())
    assert summary["completed"] and summary["disarmed"]
