"""Scenario 1 on the real ArduCopter SITL, inside a network namespace, both setpoint kinds.

- thrust: GUID_OPTIONS bit 3 set (SET_ATTITUDE_TARGET thrust is thrust); the companion on
  a port of its own (SERIAL2, TCP 5763), the test's GCS peer on SERIAL0.
- acceleration: GUID_OPTIONS bit 3 clear (the companion sends acceleration targets); the
  companion through MAVProxy (SERIAL0 -> UDP 14551), the GCS peer on SERIAL1.

The GCS peer uploads the mission as QGroundControl does (home at seq 0), sets the
parameters docs/real-autopilot.md asks for, and records SIM_STATE (the simulator's truth).
"""

from __future__ import annotations

import json
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.real_autopilot.autopilots import (
    HOME_ALT_M,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    ArduCopterSitl,
    MavProxyRouter,
    ardupilot_unavailable_reason,
)
from tests.real_autopilot.flight import (
    AutopilotPeer,
    check_safe_and_complete,
    companion_argv,
    fly_scenario1,
    scenario1_items,
)

M = mavlink2
pytestmark = pytest.mark.integration
SPEEDUP = 5.0
LEG_RMSE_MAX_M = 0.015  # issue 15: the paper's figures, per axis, on the inspection leg
COMPANION_PORT = 14551  # MAVProxy --out for the companion


def _connect_tcp(netns, port: int, timeout_s: float = 20.0) -> AutopilotPeer:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return netns.run_inside(lambda: AutopilotPeer.tcp(port))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@pytest.mark.parametrize("kind", ["thrust-own-port", "acceleration-router"])
def test_ardupilot_scenario1(netns, tmp_path, kind: str) -> None:
    reason = ardupilot_unavailable_reason()
    if reason:
        pytest.skip(reason)
    thrust = kind.startswith("thrust")
    sitl = ArduCopterSitl(netns, tmp_path / "ardupilot", speedup=SPEEDUP)
    router = None
    try:
        if thrust:
            peer = _connect_tcp(netns, sitl.ports.serial0)
            connect = f"tcp://127.0.0.1:{sitl.ports.serial2}"
        else:
            time.sleep(0.5)
            router = MavProxyRouter(netns, tmp_path / "mavproxy",
                                    master=f"tcp:127.0.0.1:{sitl.ports.serial0}",
                                    outs=[f"udp:127.0.0.1:{COMPANION_PORT}"],
                                    python=sys.executable)
            peer = _connect_tcp(netns, sitl.ports.serial1)
            connect = f"udpin://127.0.0.1:{COMPANION_PORT}"
        with peer:
            peer.wait_autopilot(timeout_s=30)
            peer.set_param("GUID_OPTIONS", 8.0 if thrust else 0.0)
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE):
                assert peer.interval(msg_id, 50.0) == M.MAV_RESULT_ACCEPTED
            home = (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)
            assert peer.upload(scenario1_items(ardupilot_home=home)) == M.MAV_MISSION_ACCEPTED
            argv = companion_argv(connect, tmp_path, "s1", "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="ArduPilot", runs=tmp_path,
                                   run_id="s1", timeout_s=90,
                                   before_truth=lambda: peer.cmd(
                                       M.MAV_CMD_REQUEST_MESSAGE,
                                       M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
            print(json.dumps({kind: result.figures}))
            check_safe_and_complete(result, peer)
            for i, axis in enumerate("xyz"):
                rmse = result.summary["metrics"][axis]["rmse_m"]
                assert rmse <= LEG_RMSE_MAX_M, (axis, result.figures)
                assert result.figures["leg_true_rmse_mm"][i] <= 1e3 * LEG_RMSE_MAX_M, \
                    (axis, result.figures)
    finally:
        if router is not None:
            router.stop()
        sitl.stop()
