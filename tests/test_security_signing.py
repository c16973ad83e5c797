"""MAVLink 2 signing with real processes: the SITL with --signing-key, a signed GCS
peer (pymavlink's own signing, an implementation independent of ours), an unsigned or
forging attacker on every port, and the signed ground station and companion processes.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from missions.signing import EPOCH_2015_S, SigningError, SigningState, load_key
from tests.mavlink_peer import MavPeer
from tests.sitl_process import REPO, SitlProcess, free_instance, stop_process, wait_until

M = mavlink2
pytestmark = pytest.mark.integration
GCS_LINK_ID = 3


def _key_file(tmp_path: Path) -> tuple[Path, bytes]:
    key = os.urandom(32)
    path = tmp_path / "vehicle.key"
    path.write_bytes(key)
    path.chmod(0o600)
    return path, key


def _sign(peer: MavPeer, key: bytes, link_id: int) -> MavPeer:
    peer.mav.signing.secret_key = key
    peer.mav.signing.sign_outgoing = True
    peer.mav.signing.link_id = link_id
    peer.mav.signing.timestamp = int((time.time() - EPOCH_2015_S) * 1e5)
    return peer


def _frame(msg: mavlink2.MAVLink_message, *, key: bytes | None, link_id: int = 0,
           timestamp: int | None = None, source: tuple[int, int] = (255, 190)) -> bytes:
    codec = M.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
    if key is not None:
        codec.signing.secret_key = key
        codec.signing.sign_outgoing = True
        codec.signing.link_id = link_id
        codec.signing.timestamp = timestamp if timestamp is not None else \
            int((time.time() - EPOCH_2015_S) * 1e5)
    return msg.pack(codec)


def _param(peer: MavPeer, name: str) -> float:
    for _ in range(5):
        since = peer.mark()
        peer.param_read(name)
        try:
            return peer.wait_param(name, since=since, timeout_s=2.0).param_value
        except AssertionError:
            continue
    raise AssertionError(f"{name} never answered")


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_attacker(sitl: SitlProcess) -> tuple[socket.socket, tuple[str, int]]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock, ("127.0.0.1", sitl.ports.gcs_local)


def test_key_file_rules(tmp_path):
    path, key = _key_file(tmp_path)
    assert load_key(path) == key
    hex_path = tmp_path / "hex.key"
    hex_path.write_text(key.hex() + "\n")
    assert load_key(hex_path) == key
    for bad in (b"short", os.urandom(33), b"z" * 64):
        (tmp_path / "bad.key").write_bytes(bad)
        with pytest.raises(SigningError) as err:
            load_key(tmp_path / "bad.key")
        assert bad.hex() not in str(err.value) and repr(bad) not in str(err.value)
    assert key.hex() not in repr(SigningState(key))


def test_forged_frames_unsigned_commands_and_replays_change_nothing(tmp_path):
    key_path, key = _key_file(tmp_path)
    sitl = SitlProcess(free_instance(), ["--speedup", "4", "--signing-key", str(key_path)])
    sitl.start()
    p = sitl.ports
    attacker, sitl_gcs_port = _udp_attacker(sitl)
    try:
        with _sign(MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local), key,
                   GCS_LINK_ID) as gcs, MavPeer.tcp(p.tcp, system_id=200) as tcp:
            gcs.heartbeat()
            gcs.heartbeat_of_autopilot(timeout_s=30)
            assert _param(gcs, "MPC_XY_P") == pytest.approx(0.95)

            # 1. the lock-out: the real GCS's stream, ten years ahead, a wrong signature
            future = int((time.time() + 10 * 365 * 86400 - EPOCH_2015_S) * 1e5)
            forged = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                    1, 0, 0, 0, 0, 0, 0)
            frame = _frame(forged, key=os.urandom(32), link_id=GCS_LINK_ID, timestamp=future)
            attacker.sendto(frame, sitl_gcs_port)
            tcp.send_raw(frame)
            ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack.result == M.MAV_RESULT_ACCEPTED, "the signed GCS was locked out"

            # 2. unsigned: commands, parameters, missions, setpoints, heartbeats, on every port
            hostile = [
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                               21196, 0, 0, 0, 0, 0),
                M.MAVLink_param_set_message(1, 1, b"MPC_XY_P", 2.0, M.MAV_PARAM_TYPE_REAL32),
                M.MAVLink_mission_clear_all_message(1, 1, 0),
                M.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0),
                M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3),
            ]
            since = gcs.mark()
            tcp_since = tcp.mark()
            for msg in hostile:
                attacker.sendto(_frame(msg, key=None), sitl_gcs_port)
                tcp.send(msg)
            # the vehicle still answers the real GCS on UDP (an unsigned HEARTBEAT did not
            # take its reply address), and nothing changed
            assert _param(gcs, "MPC_XY_P") == pytest.approx(0.95)
            state = gcs.heartbeat_of_autopilot(since=gcs.mark())
            assert not state.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            gcs.wait_sim(1.0)
            assert not gcs.received("COMMAND_ACK", since=since)
            assert not tcp.received(("COMMAND_ACK", "PARAM_VALUE", "MISSION_ACK"),
                                    since=tcp_since)
            attacker.settimeout(0.5)
            with pytest.raises(TimeoutError):
                attacker.recv(65535)

            # 3. replay of a signed PARAM_SET: on another link, and after a restart
            captured = gcs.mav.signing.timestamp
            set_frame = _frame(M.MAVLink_param_set_message(1, 1, b"MPC_XY_P", 0.9,
                                                           M.MAV_PARAM_TYPE_REAL32),
                               key=key, link_id=GCS_LINK_ID, timestamp=captured)
            gcs.mav.signing.timestamp = captured + 1
            gcs.send_raw(set_frame)
            wait_until("the signed PARAM_SET", lambda: _param(gcs, "MPC_XY_P") ==
                       pytest.approx(0.9), timeout_s=10)
            gcs.param_set("MPC_XY_P", 0.95)
            wait_until("the second signed PARAM_SET", lambda: _param(gcs, "MPC_XY_P") ==
                       pytest.approx(0.95), timeout_s=10)
            tcp.send_raw(set_frame)  # replayed on the TCP link
            attacker.sendto(set_frame, sitl_gcs_port)  # and on the UDP link
            gcs.wait_sim(1.0)
            assert _param(gcs, "MPC_XY_P") == pytest.approx(0.95)
        sitl.stop()
        sitl.output.clear()
        sitl.start()
        with _sign(MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local), key,
                   GCS_LINK_ID) as gcs:
            gcs.heartbeat()
            gcs.heartbeat_of_autopilot(timeout_s=30)
            attacker.sendto(set_frame, sitl_gcs_port)  # replayed to the restarted vehicle
            gcs.wait_sim(1.0)
            assert _param(gcs, "MPC_XY_P") == pytest.approx(0.95)
    finally:
        attacker.close()
        sitl.stop()
    assert not [line for line in sitl.output if "Traceback" in line]
    assert key.hex() not in "\n".join(sitl.output)


def test_signed_ground_station_and_companion_fly_a_signed_vehicle(tmp_path):
    """The GCS process uploads Scenario 1 signed; the companion arms and takes off signed."""
    key_path, key = _key_file(tmp_path)
    sitl = SitlProcess(free_instance(), ["--speedup", "2", "--world", "scenario1",
                                         "--no-camera", "--signing-key", str(key_path)])
    sitl.start()
    p = sitl.ports
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "gcs", "--instance", str(sitl.instance), "--port",
             str(_free_tcp_port()),
             "--camera", "off", "--scenario", "scenario1", "--upload",
             "--signing-key", str(key_path)],
            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with _sign(MavPeer.tcp(p.tcp), key, GCS_LINK_ID) as watch:
            watch.heartbeat()
            watch.heartbeat_of_autopilot(timeout_s=30)
            watch.wait_text("Mission accepted", timeout_s=60)
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "companion", "--connect",
                 f"udpin://127.0.0.1:{p.offboard_remote}", "--start", "--arm", "--runs",
                 str(tmp_path), "--signing-key", str(key_path)],
                cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            offboard = 6 << 16
            watch.heartbeat_of_autopilot(
                timeout_s=60, what="armed in OFFBOARD",
                where=lambda m: m.custom_mode == offboard and
                bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
            watch.wait("LOCAL_POSITION_NED", timeout_s=60, what="above 0.8 m",
                       where=lambda m: watch.from_autopilot(m) and -m.z > 0.8)
    finally:
        for proc in procs:
            stop_process(proc)
        sitl.stop()
    assert not [line for line in sitl.output if "Traceback" in line]


def test_the_companion_answers_verified_senders_only():
    """mavutil's udpin sends to every address that ever sent it a datagram; with
    signing on, the companion's connection sends only to senders of verified frames."""
    import companion.connection as connection

    key = os.urandom(32)
    port = _free_udp_port()
    connection.configure_signing(SigningState(key))
    try:
        conn = connection.Connection(f"udpin://127.0.0.1:{port}")
    finally:
        connection.configure_signing(None)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for sock in (vehicle, attacker):
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
    try:
        beat = M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
        signed = _frame(beat, key=key, source=(1, 1))
        two = signed + _frame(beat, key=key, source=(1, 1))
        vehicle.sendto(two, ("127.0.0.1", port))  # two frames in one datagram,
        attacker.sendto(_frame(beat, key=None, source=(1, 1)), ("127.0.0.1", port))
        attacker.sendto(b"\xfd\x09garbage", ("127.0.0.1", port))  # then a stranger's
        got = [conn.recv(1.0) for _ in range(4)]
        assert [m is not None and m.get_signed() for m in got] == [True, True, False, False]
        assert conn.unsigned_messages == 1
        conn.heartbeat()
        assert vehicle.recv(65535)
        with pytest.raises(TimeoutError):
            attacker.recv(65535)
    finally:
        conn.close()
        vehicle.close()
        attacker.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
