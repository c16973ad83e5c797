"""Scenario 1 over a late and lossy MAVLink link: SITL and companion processes with the
fault proxy (tools/fault_proxy.py) between them, dropping 30 % of the datagrams and
delaying the rest 100 ms (vehicle time) each way.

Before the companion predicted its state across the link, a constant 100 ms alone drove
the loop into 27 m/s and the ground, and the companion still wrote ``completed: true``.
Now it measures the round trip (TIMESYNC) and the state's age and flies the state it
predicts for when its setpoint arrives.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO
from tests.test_companion_e2e import mission_messages
from tools.fault_proxy import FaultProxy, Faults

M = mavlink2
SPEEDUP = 2.0  # the proxy delays in wall time: 50 ms wall is 100 ms of flight


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.integration
def test_scenario1_through_100_ms_and_30_percent_loss(start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", f"{SPEEDUP:g}", "--no-camera")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
    companion_port = _free_udp_port()
    faults = Faults(drop=0.3, delay_ms=100.0 / SPEEDUP, seed=11)
    with FaultProxy("udp", listen=("127.0.0.1", sitl.ports.offboard_remote),
                    forward=("127.0.0.1", companion_port), faults=faults) as proxy:
        proc = subprocess.run(
            [sys.executable, "-m", "companion", "--connect",
             f"udpin://127.0.0.1:{companion_port}", "--start", "--arm",
             "--runs", str(tmp_path), "--run-id", "lossy", "--timeout", "60"],
            cwd=REPO, capture_output=True, text=True, timeout=300)
        stats = dict(proxy.stats)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output
    assert stats, "nothing went through the proxy"
    summary = json.loads((tmp_path / "lossy" / "summary.json").read_text())
    assert summary["completed"] and summary["landed"] and summary["disarmed"], summary
    for axis in "xyz":
        m = summary["metrics"][axis]
        assert m["rmse_m"] <= 0.03, (axis, m)
        assert m["max_abs_speed_m_s"] < 0.5, (axis, m)
