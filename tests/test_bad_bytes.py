"""Garbage on every MAVLink port of a hovering SITL: it must keep flying and talking.

A bounded, seeded run (12 s of the vehicle's simulated time, 3 s of wall time at
--speedup 4 on an idle machine, longer on a loaded one) sends random bytes and mutated
valid frames (bit flips, truncations, wrong length bytes, MAVLink 1 frames, signed
frames, splices, and frames with a valid CRC around a random payload) to the GCS UDP
port, the offboard UDP port and the TCP server, each from the peer that watches it
(so that the SITL's UDP links keep answering that peer). Throughout, the vehicle
hovers in HOLD at the take-off altitude; afterwards every port still answers
PARAM_REQUEST_READ and commands and streams heartbeats.

Valid-CRC garbage decodes into real messages with random fields. Those that could
legitimately change the flight (a COMMAND_LONG that happens to be addressed to 1/1
and to carry, say, MAV_CMD_DO_FLIGHTTERMINATION) need a random 16-bit command, target
system and target component to match at once: about 1e-9 per message.
"""

from __future__ import annotations

import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import MavPeer

M = mavlink2
pytestmark = pytest.mark.integration

SEED = 20261212
FUZZ_SIM_S = 12.0  # garbage for this long on the vehicle's clock
FUZZ_WALL_LIMIT_S = 120.0  # a SITL whose clock stopped ends the run (and fails below)
TAKEOFF_ALT_M = 1.5
HOLD = 4 << 16 | 3 << 24

# messages the SITL handles, so that garbage payloads reach its handlers
HANDLED = [
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    M.MAVLINK_MSG_ID_PARAM_SET, M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT, M.MAVLINK_MSG_ID_TIMESYNC,
    M.MAVLINK_MSG_ID_MISSION_SET_CURRENT, M.MAVLINK_MSG_ID_MISSION_COUNT,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    M.MAVLINK_MSG_ID_MISSION_ACK,
]


def _valid_messages() -> list[mavlink2.MAVLink_message]:
    return [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3),
        M.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                       M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0),
        M.MAVLink_mission_request_list_message(1, 1, 0),
        M.MAVLink_timesync_message(0, 42),
        M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 0, 0, -1.5, 0, 0, 0, 0, 0, 0, 0, 0),
    ]


class Garbage:
    """Seeded generator of hostile datagrams / stream chunks."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.codec = M.MAVLink(None, srcSystem=200, srcComponent=200)
        self.valid = _valid_messages()
        self.kinds = [self.random_bytes, self.bit_flip, self.truncated, self.wrong_length,
                      self.garbage_payload, self.mavlink1, self.signed, self.splice]

    def frame(self) -> bytearray:
        msg = self.rng.choice(self.valid)
        self.codec.seq = self.rng.randrange(256)
        return bytearray(msg.pack(self.codec))

    def random_bytes(self) -> bytes:
        data = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 300)))
        if self.rng.random() < 0.3:  # with magic bytes sprinkled in, to start false frames
            data = bytes(b if self.rng.random() > 0.05 else 0xFD for b in data)
        return data

    def bit_flip(self) -> bytes:
        f = self.frame()
        for _ in range(self.rng.randrange(1, 4)):
            f[self.rng.randrange(len(f))] ^= 1 << self.rng.randrange(8)
        return bytes(f)

    def truncated(self) -> bytes:
        f = self.frame()
        return bytes(f[:self.rng.randrange(1, len(f))])

    def wrong_length(self) -> bytes:
        f = self.frame()
        f[1] = (f[1] + self.rng.randrange(1, 255)) % 256
        return bytes(f)

    def garbage_payload(self) -> bytes:
        """A frame with a valid CRC around random bytes: it decodes into a message."""
        msg_id = self.rng.choice(HANDLED) if self.rng.random() < 0.8 else \
            self.rng.choice(list(M.mavlink_map))
        crc_extra = M.mavlink_map[msg_id].crc_extra
        length = self.rng.randrange(1, 256) if self.rng.random() < 0.1 else \
            self.rng.randrange(1, M.mavlink_map[msg_id].unpacker.size + 1)
        payload = bytes(self.rng.randrange(256) for _ in range(length))
        header = struct.pack("<BBBBBBBHB", 0xFD, length, 0, 0, self.rng.randrange(256),
                             self.rng.randrange(256), self.rng.randrange(256),
                             msg_id & 0xFFFF, msg_id >> 16)
        crc = M.x25crc(header[1:] + payload + bytes([crc_extra])).crc
        return header + payload + struct.pack("<H", crc)

    def mavlink1(self) -> bytes:
        body = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(0, 40)))
        header = bytes([0xFE, len(body), self.rng.randrange(256), self.rng.randrange(256),
                        self.rng.randrange(256), self.rng.choice([0, 4, 11, 20, 76])])
        return header + body + bytes([self.rng.randrange(256), self.rng.randrange(256)])

    def signed(self) -> bytes:
        f = self.frame()
        f[2] |= M.MAVLINK_IFLAG_SIGNED  # claims a signature it does not carry correctly
        return bytes(f) + bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(14)))

    def splice(self) -> bytes:
        a, b = self.frame(), self.frame()
        return bytes(a[:self.rng.randrange(1, len(a))] + b)

    def chunk(self) -> bytes:
        return b"".join(self.rng.choice(self.kinds)() for _ in range(self.rng.randrange(1, 4)))


def _not_from_autopilot(msg: mavlink2.MAVLink_message) -> bool:
    return (msg.get_srcSystem(), msg.get_srcComponent()) != (1, 1)


def _ask_param(peer: MavPeer, name: str, *, attempts: int = 20) -> mavlink2.MAVLink_message:
    """PARAM_REQUEST_READ until answered: a byte stream may need a frame to resync."""
    for _ in range(attempts):
        since = peer.mark()
        peer.param_read(name)
        try:
            return peer.wait_param(name, since=since, timeout_s=0.5)
        except AssertionError:
            continue
    raise AssertionError(f"{name} never answered after the garbage")


def test_garbage_on_every_port_leaves_the_vehicle_flying_and_talking(start_sitl):
    sitl = start_sitl("--speedup", "4")
    p = sitl.ports
    with MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local) as gcs, \
            MavPeer.udp(bind_port=p.offboard_remote, sitl_port=p.offboard_local,
                        system_id=1, component_id=191) as api, \
            MavPeer.tcp(p.tcp, system_id=254, component_id=190) as tcp:
        peers = {"gcs udp": gcs, "offboard udp": api, "tcp": tcp}
        for peer in peers.values():
            peer.heartbeat()
            peer.heartbeat_of_autopilot(timeout_s=30)

        # hover first: arm, take off to MIS_TAKEOFF_ALT, wait for HOLD
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"),
                           float("nan"), float("nan")).result == M.MAV_RESULT_ACCEPTED
        gcs.wait_text("Takeoff complete", timeout_s=60)
        gcs.heartbeat_of_autopilot(where=lambda m: m.custom_mode == HOLD)
        gcs.wait_sim(2.0)
        before = gcs.mark()
        sim_before = gcs.sim_time_s()

        garbage = Garbage(SEED)
        sent = 0
        wall_limit = time.monotonic() + FUZZ_WALL_LIMIT_S
        while (gcs.latest_sim_s() or 0.0) < sim_before + FUZZ_SIM_S and \
                time.monotonic() < wall_limit:
            for peer in peers.values():
                peer.send_raw(garbage.chunk())
                sent += 1
            time.sleep(0.002)
        assert sitl.alive, "\n".join(sitl.output[-30:])
        sim_after = gcs.sim_time_s()
        during = gcs.mark()
        # proof that garbage got through the parsers: decoded frames routed to other links
        routed = {name: len(peer.received(since=0, where=_not_from_autopilot))
                  for name, peer in peers.items()}
        assert all(routed.values()), routed
        assert any("rejected" in t for t in gcs.texts(since=before))

        # every port still answers parameters and commands, and streams heartbeats
        for name, peer in peers.items():
            value = _ask_param(peer, "MIS_TAKEOFF_ALT")
            assert value.param_value == pytest.approx(TAKEOFF_ALT_M), name
            ack = peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack.result == M.MAV_RESULT_ACCEPTED, name
        since = gcs.mark()
        for name, peer in peers.items():
            peer.heartbeat_of_autopilot(since=peer.mark(), what=f"on {name} after the garbage")
        state = gcs.heartbeat_of_autopilot(since=since)
        assert state.custom_mode == HOLD
        assert state.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

        # and the hover was not disturbed, during the garbage or after it
        positions = gcs.received("GLOBAL_POSITION_INT", since=before, where=gcs.from_autopilot)
        local = gcs.received("LOCAL_POSITION_NED", since=before, where=gcs.from_autopilot)
        attitudes = gcs.received("ATTITUDE", since=before, where=gcs.from_autopilot)
        beats_during = gcs.received("HEARTBEAT", since=before, until=during,
                                    where=gcs.from_autopilot)
    assert sim_after - sim_before >= FUZZ_SIM_S, "simulated time kept running"
    assert len(beats_during) >= int(sim_after - sim_before) - 1
    assert sent > 300
    alts = [m.relative_alt / 1e3 for m in positions]
    assert len(alts) > 20
    assert max(abs(a - TAKEOFF_ALT_M) for a in alts) < 0.05, (min(alts), max(alts))
    x0, y0 = local[0].x, local[0].y
    assert max(abs(m.x - x0) + abs(m.y - y0) for m in local) < 0.05
    assert max(max(abs(m.roll), abs(m.pitch)) for m in attitudes) < 0.05
    tracebacks = [line for line in sitl.output if "Traceback" in line or "ERROR" in line]
    assert not tracebacks, "\n".join(sitl.output[-60:])
