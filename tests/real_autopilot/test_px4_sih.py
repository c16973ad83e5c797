"""Scenario 1 on the real PX4 (SIH simulator, EKF2 estimate), inside a network namespace.

The companion runs with the command line of docs/real-autopilot.md; a GCS peer uploads
the mission and records SIH's ground truth. Then, in the same run, PX4's own position
controller flies the same leg on the same estimate: the companion's true tracking error
on the leg must be no larger than PX4's own (issue 15).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.real_autopilot.autopilots import Px4Sih, px4_unavailable_reason
from tests.real_autopilot.flight import (
    AutopilotPeer,
    check_safe_and_complete,
    companion_argv,
    fly_scenario1,
    px4_reference_leg,
    scenario1_items,
)

M = mavlink2
pytestmark = pytest.mark.integration


@pytest.fixture
def px4(netns, tmp_path):
    reason = px4_unavailable_reason()
    if reason:
        pytest.skip(reason)
    sitl = Px4Sih(netns, tmp_path / "px4")
    yield sitl
    sitl.stop()


def test_px4_scenario1_companion_then_px4_own_controller(netns, px4, tmp_path) -> None:
    peer = netns.run_inside(lambda: AutopilotPeer.udp_listen(px4.ports.gcs_remote))
    with peer:
        peer.wait_autopilot(timeout_s=60)
        assert px4.wait_log("Ready for takeoff", 60), px4.log_text()[-2000:]
        assert peer.interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0) == 0
        assert peer.upload(scenario1_items()) == M.MAV_MISSION_ACCEPTED
        argv = companion_argv(f"udpin://127.0.0.1:{px4.ports.offboard_remote}", tmp_path,
                              "s1", "--timeout", "60")
        peer.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        result = fly_scenario1(netns, peer, argv, autopilot="PX4", runs=tmp_path,
                               run_id="s1", timeout_s=150)
        figures = {"companion": result.figures}
        fig = result.figures
        # PX4 lands and disarms by itself after the companion's touchdown or LAND request.
        deadline = time.monotonic() + 20
        while peer.armed() and time.monotonic() < deadline:
            time.sleep(0.2)
        upright = peer.truth("PX4").tilt_deg[-1] < 10
        if not peer.armed() and upright and "inspect" in set(result.telemetry["phase"]):
            yaw = float(np.median(result.telemetry["sp_yaw"][
                result.telemetry["phase"] == "inspect"]))
            figures["px4_own"] = px4_reference_leg(peer, result.telemetry, yaw_rad=yaw)
        (tmp_path / "figures.json").write_text(json.dumps(figures, indent=2))
        print(json.dumps(figures))
        check_safe_and_complete(result, peer)
        own = figures["px4_own"]["leg_true_rmse_mm"]
        for i, axis in enumerate("xyz"):
            assert fig["leg_true_rmse_mm"][i] <= own[i], (axis, figures)
