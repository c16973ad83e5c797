"""Scenario 1 on each real autopilot, start to finish: the flows the tests assert on and
bench/bench_real_autopilots.py repeats.

Each starts the autopilot inside the given network namespace, a GCS peer that uploads
the mission and records the truth, the ground station process (``python -m gcs``, its
page read: tests/real_autopilot/gcs_process.py) on a link of its own, the companion with
the command line of docs/real-autopilot.md, and returns the FlightResult, the peer's view
and the figures.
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
from tests.real_autopilot.gcs_process import GcsProcess
from tests.real_autopilot.netns import NetNamespace

M = mavlink2
ARDUPILOT_SPEEDUP = 3.0  # at 5 a loaded 2-core machine starved the companion (held)
ROUTER_COMPANION_PORT = 14551  # MAVProxy --out for the companion
PX4_GCS_PORT_BASE = (18600, 14600)  # PX4 local, remote (+ instance): python -m gcs's link
ARDUPILOT_KINDS = ("thrust-own-port", "acceleration-router")
SCENARIO1_HOME = planned_home("scenario1")  # the pad beside the line


@dataclass
class Outcome:
    result: FlightResult
    armed_at_end: bool
    figures: dict  # "companion", "gcs_page" and, on PX4, "px4_own"


# PX4's own modes (its Hold after the companion hands back, Return, Land) fly at PX4's
# limits, not the companion's: after a hand-back during an EKF2 height correction PX4's
# Hold climbed at 1.98 m/s (MPC_Z_VEL_MAX_UP 3 m/s by default). docs/real-autopilot.md
# asks for these beside a conductor; the tier sets them as the GCS would.
PX4_INSPECTION_LIMITS = {
    "MPC_Z_VEL_MAX_UP": 0.5,  # m/s (PX4's minimum)
    "MPC_Z_VEL_MAX_DN": 0.5,  # m/s
    "MPC_XY_VEL_MAX": 0.5,  # m/s
    "MPC_TKO_SPEED": 0.5,  # m/s, its own take-off (the px4_own legs, AUTO.TAKEOFF)
}


# ArduCopter's likewise (cm/s): its own NAV_TAKEOFF climbed at 0.85 m/s and its LOITER
# after a hand-back at 1.06 m/s on a loaded machine (WPNAV_SPEED_UP, PILOT_SPEED_UP 2.5 m/s
# by default).
ARDUPILOT_INSPECTION_LIMITS = {
    "WPNAV_SPEED_UP": 50.0,  # its take-off and auto climbs
    "WPNAV_SPEED_DN": 50.0,
    "WPNAV_SPEED": 50.0,
    "PILOT_SPEED_UP": 50.0,  # LOITER's (and the other pilot modes') climb
    "PILOT_SPEED_DN": 50.0,
    "LOIT_SPEED": 50.0,
}


def px4_inspection_limits(peer: AutopilotPeer) -> None:
    for name, value in PX4_INSPECTION_LIMITS.items():
        peer.set_param(name, value)


def ardupilot_inspection_limits(peer: AutopilotPeer) -> None:
    for name, value in ARDUPILOT_INSPECTION_LIMITS.items():
        peer.set_param(name, value)


def px4_gcs_link(px4: Px4Sih) -> str:
    """A MAVLink instance of PX4's own for the ground station process (as a user adds
    one for QGroundControl beside the test's peer on the GCS link): normal mode,
    forwarding on (the companion's messages reach it), FTP; the GCS's --connect URL."""
    local, remote = (port + px4.instance for port in PX4_GCS_PORT_BASE)
    px4.shell("mavlink", "start", "-x", "-u", str(local), "-o", str(remote),
              "-t", "127.0.0.1", "-r", "400000", "-f")
    return f"udpin://127.0.0.1:{remote}"


def gcs_page_figures(gcs: GcsProcess, *, settle_s: float = 10.0) -> dict:
    """What the station's page showed, once it shows the vehicle disarmed and on the
    ground (or ``settle_s`` of wall time has passed: the page's own end of the flight)."""
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline:
        latest = gcs.page.latest()
        if latest.get("Armed") == "disarmed" and latest.get("Landed") == "on ground":
            break
        time.sleep(0.2)
    return gcs.page.figures()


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
    gcs = None
    try:
        peer = netns.run_inside(lambda: AutopilotPeer.udp_listen(px4.ports.gcs_remote))
        with peer:
            peer.wait_autopilot(timeout_s=60)
            if not px4.wait_log("Ready for takeoff", 60):
                raise AssertionError("PX4 never ready:\n" + px4.log_text()[-2000:])
            assert peer.interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0) == 0
            assert peer.upload(scenario1_items()) == M.MAV_MISSION_ACCEPTED
            px4_inspection_limits(peer)
            peer.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            gcs = GcsProcess(netns, workdir / "gcs", connect=px4_gcs_link(px4))
            argv = companion_argv(f"udpin://127.0.0.1:{px4.ports.offboard_remote}", workdir,
                                  "s1", "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="PX4", runs=workdir,
                                   run_id="s1", timeout_s=companion_timeout_s)
            figures = {"companion": result.figures}
            # PX4 lands and disarms by itself after a touchdown or a LAND request.
            deadline = time.monotonic() + 20
            while peer.armed() and time.monotonic() < deadline:
                time.sleep(0.2)
            figures["gcs_page"] = gcs_page_figures(gcs)
            upright = peer.truth("PX4").tilt_deg[-1] < 10
            telemetry = result.telemetry
            if own_leg and not peer.armed() and upright and telemetry and \
                    "inspect" in set(telemetry["phase"]):
                yaw = float(np.median(telemetry["sp_yaw"][telemetry["phase"] == "inspect"]))
                figures["px4_own"] = px4_reference_leg(peer, telemetry, yaw_rad=yaw)
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, peer.armed(), figures)
    finally:
        if gcs is not None:
            gcs.stop()
        px4.stop()


def ardupilot_scenario1(netns: NetNamespace, workdir: Path, kind: str, *,
                        companion_timeout_s: float = 90.0) -> Outcome:
    """kind "thrust-own-port": GUID_OPTIONS 8, the companion on SERIAL2 (TCP 5763), the GCS
    peer on SERIAL0, python -m gcs on SERIAL1. kind "acceleration-router": GUID_OPTIONS 0,
    the companion through MAVProxy (SERIAL0 -> UDP 14551), the GCS peer on SERIAL1,
    python -m gcs on SERIAL2."""
    if kind not in ARDUPILOT_KINDS:
        raise ValueError(kind)
    thrust = kind.startswith("thrust")
    sitl = ArduCopterSitl(netns, workdir / "ardupilot", speedup=ARDUPILOT_SPEEDUP,
                          home=SCENARIO1_HOME)
    router = gcs = None
    try:
        if thrust:
            peer = _connect_tcp(netns, sitl.ports.serial0)
            connect = f"tcp://127.0.0.1:{sitl.ports.serial2}"
            gcs_connect = f"tcp://127.0.0.1:{sitl.ports.serial1}"
        else:
            time.sleep(0.5)  # SERIAL0 listening
            router = MavProxyRouter(netns, workdir / "mavproxy",
                                    master=f"tcp:127.0.0.1:{sitl.ports.serial0}",
                                    outs=[f"udp:127.0.0.1:{ROUTER_COMPANION_PORT}"],
                                    python=sys.executable)
            peer = _connect_tcp(netns, sitl.ports.serial1)
            connect = f"udpin://127.0.0.1:{ROUTER_COMPANION_PORT}"
            # Not a second MAVProxy output: MAVProxy sends what an output says to the
            # master only, and ArduPilot routes nothing back to the port it came in on,
            # so a GCS beside the companion behind MAVProxy never sees the companion.
            gcs_connect = f"tcp://127.0.0.1:{sitl.ports.serial2}"
        with peer:
            peer.wait_autopilot(timeout_s=30)
            peer.set_param("GUID_OPTIONS", 8.0 if thrust else 0.0)
            ardupilot_inspection_limits(peer)
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE):
                assert peer.interval(msg_id, 50.0) == M.MAV_RESULT_ACCEPTED
            assert peer.upload(scenario1_items(ardupilot_home=SCENARIO1_HOME)) == \
                M.MAV_MISSION_ACCEPTED
            gcs = GcsProcess(netns, workdir / "gcs", connect=gcs_connect)
            argv = companion_argv(connect, workdir, "s1", "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="ArduPilot", runs=workdir,
                                   run_id="s1", timeout_s=companion_timeout_s,
                                   before_truth=lambda: peer.cmd(
                                       M.MAV_CMD_REQUEST_MESSAGE,
                                       M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
            figures = {"companion": result.figures, "gcs_page": gcs_page_figures(gcs)}
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, peer.armed(), figures)
    finally:
        if gcs is not None:
            gcs.stop()
        if router is not None:
            router.stop()
        sitl.stop()
