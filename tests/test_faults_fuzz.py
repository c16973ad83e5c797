"""Fuzzing a signed SITL: mutated and forged frames on every port, bounded (seeded, a
few seconds). The SITL keeps running, the signed GCS is still answered, and nothing an
unsigned or wrongly signed frame says has changed anything."""

from __future__ import annotations

import os
import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import MavPeer
from tests.test_bad_bytes import Garbage
from tests.test_security_signing import GCS_LINK_ID, _key_file, _param, _sign

M = mavlink2
pytestmark = pytest.mark.integration
FUZZ_WALL_S = 1.5
# the handlers added for issue 12, on top of test_bad_bytes' list
EXTRA = [M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL, M.MAVLINK_MSG_ID_PARAM_SET,
         M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_MISSION_COUNT]


def _random_payload(rng: random.Random, msg_id: int) -> bytes:
    """A MAVLink 2 frame of msg_id with a valid CRC around a random payload."""
    length = rng.randrange(1, M.mavlink_map[msg_id].unpacker.size + 1)
    payload = bytes(rng.randrange(256) for _ in range(length))
    header = struct.pack("<BBBBBBBHB", 0xFD, length, 0, 0, rng.randrange(256),
                         rng.randrange(256), rng.randrange(256), msg_id & 0xFFFF, msg_id >> 16)
    crc = M.x25crc(header[1:] + payload + bytes([M.mavlink_map[msg_id].crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def _signed_garbage(rng: random.Random, frame: bytes) -> bytes:
    """A frame claiming a signature: random link id, timestamp (often far ahead) and
    signature bytes."""
    f = bytearray(frame)
    f[2] |= M.MAVLINK_IFLAG_SIGNED
    stamp = rng.choice([rng.randrange(1 << 48), (1 << 48) - 1, int(time.time() * 1e5)])
    return bytes(f) + bytes([rng.choice([0, GCS_LINK_ID, rng.randrange(256)])]) + \
        struct.pack("<Q", stamp)[:6] + os.urandom(6)


def test_fuzzing_a_signed_sitl_changes_nothing_and_crashes_nothing(start_sitl, tmp_path):
    key_path, key = _key_file(tmp_path)
    sitl = start_sitl("--speedup", "4", "--signing-key", str(key_path))
    p = sitl.ports
    rng = random.Random(20261217)
    garbage = Garbage(20261217)
    with _sign(MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local), key,
               GCS_LINK_ID) as gcs, \
            MavPeer.udp(bind_port=p.offboard_remote, sitl_port=p.offboard_local,
                        system_id=1, component_id=191) as api, \
            MavPeer.tcp(p.tcp, system_id=254) as tcp:
        gcs.heartbeat()
        gcs.heartbeat_of_autopilot(timeout_s=30)
        before = {name: _param(gcs, name) for name in ("MPC_XY_P", "GF_ACTION", "SIH_MASS")}
        sent = 0
        deadline = time.monotonic() + FUZZ_WALL_S
        while time.monotonic() < deadline:
            for peer in (gcs, api, tcp):
                roll = rng.random()
                if roll < 0.3:  # test_bad_bytes' mutations (unsigned: all refused)
                    chunk = garbage.chunk()
                elif roll < 0.6:  # the new handlers, unsigned
                    chunk = _random_payload(rng, rng.choice(EXTRA))
                else:  # claiming a signature, the new handlers or valid frames
                    chunk = _signed_garbage(rng, _random_payload(rng, rng.choice(EXTRA))
                                            if roll < 0.8 else bytes(garbage.frame()))
                peer.send_raw(chunk)
                sent += 1
            time.sleep(0.002)
        assert sitl.alive, "\n".join(sitl.output[-30:])
        assert sent > 300
        after = {name: _param(gcs, name) for name in before}
        assert after == before
        state = gcs.heartbeat_of_autopilot(since=gcs.mark())
        assert not state.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
    assert not [line for line in sitl.output if "Traceback" in line]
