"""The companion against scripted autopilot peers: ArduPilot's dialect, PX4's offboard
entry order, and missions that must be refused before anything is armed."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import GUIDED, TYPE_MASK_ACCELERATION
from missions.mission import WireItem
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from tests.scripted_autopilot import ScriptedAutopilot
from tests.sitl_process import REPO, stop_process, wait_until

M = mavlink2
SCENARIO1 = load_plan(scenario_path("scenario1")).to_wire()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def companion_against(peer: ScriptedAutopilot, tmp_path, *args: str,
                      ) -> Iterator[subprocess.Popen]:
    cmd = [sys.executable, "-m", "companion", "--connect",
           f"udpin://127.0.0.1:{peer.companion_port}", "--runs", str(tmp_path),
           "--timeout", "20", *args]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    peer.start()
    try:
        yield proc
    finally:
        stop_process(proc)
        peer.stop()


def first_index(peer: ScriptedAutopilot, predicate) -> int:
    for i, msg in enumerate(list(peer.received)):
        if predicate(msg):
            return i
    return -1


def is_set_mode(msg) -> bool:
    return msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_SET_MODE


@pytest.mark.integration
@pytest.mark.parametrize("guid_options, setpoint_kind", [
    (8.0, "SET_ATTITUDE_TARGET"),  # bit 3: thrust is thrust -> attitude + thrust
    (0.0, "SET_POSITION_TARGET_LOCAL_NED"),  # otherwise: acceleration targets
])
def test_ardupilot_guided(tmp_path, guid_options: float, setpoint_kind: str) -> None:
    peer = ScriptedAutopilot(free_udp_port(), mission=SCENARIO1,
                             params={"MOT_THST_HOVER": 0.35, "GUID_OPTIONS": guid_options})
    with companion_against(peer, tmp_path, "--start", "--arm") as proc:
        wait_until("armed and streaming setpoints",
                   lambda: peer.armed and len(peer.sent(setpoint_kind)) > 20,
                   timeout_s=30, poll_s=0.05)
        assert proc.poll() is None
    mode_cmds = [m for m in peer.received if is_set_mode(m)]
    assert mode_cmds and int(mode_cmds[0].param2) == GUIDED  # Copter GUIDED is 4
    setpoints = peer.sent(setpoint_kind)
    if setpoint_kind == "SET_POSITION_TARGET_LOCAL_NED":
        assert all(m.type_mask == TYPE_MASK_ACCELERATION for m in setpoints)
        assert not peer.sent("SET_ATTITUDE_TARGET")  # never thrust-as-climb-rate
    else:
        assert all(0.0 <= m.thrust <= 1.0 for m in setpoints)
    # streaming first, then the mode, then arming
    first_sp = first_index(peer, lambda m: m.get_type() == setpoint_kind)
    mode_at = first_index(peer, is_set_mode)
    arm_at = first_index(peer, lambda m: m.get_type() == "COMMAND_LONG" and
                         m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert 0 <= first_sp < mode_at < arm_at
    # telemetry asked for explicitly (ArduPilot streams only when asked)
    intervals = {int(m.param1) for m in peer.received if m.get_type() == "COMMAND_LONG" and
                 m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert M.MAVLINK_MSG_ID_LOCAL_POSITION_NED in intervals
    # the home at seq 0 was dropped: the companion flies the 6 items, not 7
    texts = [m.text for m in peer.sent("STATUSTEXT")]
    assert "Mission downloaded: 6 items" in texts
    heartbeats = [m for m in peer.sent("HEARTBEAT")]
    assert heartbeats and heartbeats[0].type == M.MAV_TYPE_ONBOARD_CONTROLLER


@pytest.mark.integration
def test_px4_offboard_entry_order(tmp_path) -> None:
    peer = ScriptedAutopilot(free_udp_port(), autopilot=M.MAV_AUTOPILOT_PX4,
                             mission=SCENARIO1, home_at_seq0=False, custom_mode=4 << 16 | 3 << 24,
                             params={"MPC_THR_HOVER": 0.36})
    with companion_against(peer, tmp_path, "--start", "--arm"):
        wait_until("armed", lambda: peer.armed, timeout_s=30, poll_s=0.05)
    mode_at = first_index(peer, is_set_mode)
    before = [m for m in list(peer.received)[:mode_at] if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(before) >= 20  # about a second of setpoints at 50 Hz before asking
    assert int(peer.received[mode_at].param2) == 6  # PX4 OFFBOARD main mode


def bad(items: list[WireItem]) -> list[WireItem]:
    return [w._replace(seq=i) for i, w in enumerate(items)]


@pytest.mark.integration
@pytest.mark.parametrize("mission, reason", [
    ([], "no items"),
    (bad([SCENARIO1[0], SCENARIO1[1]._replace(param2=0.6), *SCENARIO1[2:]]), "limit"),
    (bad([SCENARIO1[0], SCENARIO1[2]._replace(z=math.nan), *SCENARIO1[3:]]), "finite"),
], ids=["empty", "speed-at-limit", "nan-altitude"])
def test_bad_missions_refused_before_arming(tmp_path, mission, reason: str) -> None:
    peer = ScriptedAutopilot(free_udp_port(), autopilot=M.MAV_AUTOPILOT_PX4, mission=mission,
                             home_at_seq0=False, params={"MPC_THR_HOVER": 0.36})
    with companion_against(peer, tmp_path, "--start", "--arm") as proc:
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "mission refused" in out and reason in out
    # events.jsonl keeps the whole reason (only STATUSTEXT is cut into 50-char chunks)
    run = next(tmp_path.iterdir())
    stopped = [e["text"] for e in map(json.loads, (run / "events.jsonl").read_text()
                                      .splitlines()) if e.get("text", "").startswith(
                                          "Companion stopped: mission refused")]
    assert len(stopped) == 1 and reason in stopped[0] and stopped[0] in out
    assert not any(m.get_type() == "COMMAND_LONG" and
                   m.command == M.MAV_CMD_COMPONENT_ARM_DISARM for m in peer.received)
    assert not peer.sent("SET_ATTITUDE_TARGET")


class _AckLosingAutopilot(ScriptedAutopilot):
    """Does what it is asked but every mode and arming ACK is lost on the link."""

    def _ack(self, msg, result: int = M.MAV_RESULT_ACCEPTED) -> None:
        if msg.command in (M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_COMPONENT_ARM_DISARM):
            return
        super()._ack(msg, result)


@pytest.mark.integration
def test_mode_and_arming_from_the_heartbeat_when_acks_are_lost(tmp_path) -> None:
    peer = _AckLosingAutopilot(free_udp_port(), autopilot=M.MAV_AUTOPILOT_PX4,
                               mission=SCENARIO1, home_at_seq0=False,
                               custom_mode=4 << 16 | 3 << 24, params={"MPC_THR_HOVER": 0.36})
    with companion_against(peer, tmp_path, "--start", "--arm") as proc:
        wait_until("armed in OFFBOARD", lambda: peer.armed and
                   (peer.custom_mode >> 16) & 0xFF == 6, timeout_s=30, poll_s=0.05)
        wait_until("in control", lambda: "Mode OFFBOARD: companion in control" in
                   [m.text for m in peer.sent("STATUSTEXT")], timeout_s=10, poll_s=0.05)
        assert proc.poll() is None  # not "refused the offboard mode" for a lost ACK
