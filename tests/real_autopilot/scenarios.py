"""Scenario 1 on each real autopilot, start to finish: the flows the tests assert on and
bench/bench_real_autopilots.py repeats.

Each starts the autopilot inside the given network namespace, a GCS peer that uploads
the mission and records the truth, the companion with the command line of
docs/real-autopilot.md, and returns the FlightResult, the peer's view and the figures.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from tests.real_autopilot.autopilots import (
    ArduCopterSitl,
    MavProxyRouter,
    Px4Sih,
    planned_home,
)
from tests.real_autopilot.flight import (
    AutopilotPeer,
    FlightResult,
    companion_argv,
    fly_scenario1,
    px4_reference_leg,
    scenario1_items,
)
from tests.real_autopilot.netns import NetNamespace

M = mavlink2
ARDUPILOT_SPEEDUP = 5.0
ROUTER_COMPANION_PORT = 14551  # MAVProxy --out for the companion
ARDUPILOT_KINDS = ("thrust-own-port", "acceleration-router")
SCENARIO1_HOME = planned_home("scenario1")  # the pad beside the line


@dataclass
class Outcome:
    result: FlightResult
    armed_at_end: bool
    figures: dict  # "companion" and, on PX4, "px4_own"


def _connect_tcp(netns: NetNamespace, port: int, timeout_s: float = 20.0) -> AutopilotPeer:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return netns.run_inside(lambda: AutopilotPeer.tcp(port))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def px4_scenario1(netns: NetNamespace, workdir: Path, *, own_leg: bool = True,
                  companion_timeout_s: float = 150.0, speed_factor: float = 1.0) -> Outcome:
    """Scenario 1 by the companion on PX4 SIH, then (if PX4 landed upright and disarmed)
    the same leg by PX4's own position controller on the same estimate. speed_factor:
    SIH's time against the wall (Px4Sih); the companion flies on the vehicle's clock."""
    px4 = Px4Sih(netns, workdir / "px4", home=SCENARIO1_HOME, speed_factor=speed_factor)
    try:
        peer = netns.run_inside(lambda: AutopilotPeer.udp_listen(px4.ports.gcs_remote))
        with peer:
            peer.wait_autopilot(timeout_s=60)
            if not px4.wait_log("Ready for takeoff", 60):
                raise AssertionError("PX4 never ready:\n" + px4.log_text()[-2000:])
            assert peer.interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0) == 0
            assert peer.upload(scenario1_items()) == M.MAV_MISSION_ACCEPTED
            peer.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            argv = companion_argv(f"udpin://127.0.0.1:{px4.ports.offboard_remote}", workdir,
                                  "s1", "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="PX4", runs=workdir,
                                   run_id="s1", timeout_s=companion_timeout_s)
            figures = {"companion": result.figures}
            # PX4 lands and disarms by itself after a touchdown or a LAND request.
            deadline = time.monotonic() + 20
            while peer.armed() and time.monotonic() < deadline:
                time.sleep(0.2)
            upright = peer.truth("PX4").tilt_deg[-1] < 10
            telemetry = result.telemetry
            if own_leg and not peer.armed() and upright and telemetry and \
                    "inspect" in set(telemetry["phase"]):
                yaw = float(np.median(telemetry["sp_yaw"][telemetry["phase"] == "inspect"]))
                figures["px4_own"] = px4_reference_leg(peer, telemetry, yaw_rad=yaw)
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, peer.armed(), figures)
    finally:
        px4.stop()


def ardupilot_scenario1(netns: NetNamespace, workdir: Path, kind: str, *,
                        companion_timeout_s: float = 90.0) -> Outcome:
    """kind "thrust-own-port": GUID_OPTIONS 8, the companion on SERIAL2 (TCP 5763), the GCS
    peer on SERIAL0. kind "acceleration-router": GUID_OPTIONS 0, the companion through
    MAVProxy (SERIAL0 -> UDP 14551), the GCS peer on SERIAL1."""
    if kind not in ARDUPILOT_KINDS:
        raise ValueError(kind)
    thrust = kind.startswith("thrust")
    sitl = ArduCopterSitl(netns, workdir / "ardupilot", speedup=ARDUPILOT_SPEEDUP,
                          home=SCENARIO1_HOME)
    router = None
    try:
        if thrust:
            peer = _connect_tcp(netns, sitl.ports.serial0)
            connect = f"tcp://127.0.0.1:{sitl.ports.serial2}"
        else:
            time.sleep(0.5)  # SERIAL0 listening
            router = MavProxyRouter(netns, workdir / "mavproxy",
                                    master=f"tcp:127.0.0.1:{sitl.ports.serial0}",
                                    outs=[f"udp:127.0.0.1:{ROUTER_COMPANION_PORT}"],
                                    python=sys.executable)
            peer = _connect_tcp(netns, sitl.ports.serial1)
            connect = f"udpin://127.0.0.1:{ROUTER_COMPANION_PORT}"
        with peer:
            peer.wait_autopilot(timeout_s=30)
            peer.set_param("GUID_OPTIONS", 8.0 if thrust else 0.0)
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE):
                assert peer.interval(msg_id, 50.0) == M.MAV_RESULT_ACCEPTED
            assert peer.upload(scenario1_items(ardupilot_home=SCENARIO1_HOME)) == \
                M.MAV_MISSION_ACCEPTED
            argv = companion_argv(connect, workdir, "s1", "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="ArduPilot", runs=workdir,
                                   run_id="s1", timeout_s=companion_timeout_s,
                                   before_truth=lambda: peer.cmd(
                                       M.MAV_CMD_REQUEST_MESSAGE,
                                       M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
            figures = {"companion": result.figures}
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, peer.armed(), figures)
    finally:
        if router is not None:
            router.stop()
        sitl.stop()
