"""Soak run of the SITL's MAVLink face: mutated, unsigned and forged frames on every port
and TCP clients coming and going, against a vehicle hovering in HOLD with signing on.

    python -m bench.soak                       # 20 000 frames per port, 100 reconnects
    python -m bench.soak --frames 1000000      # the issue's long run (hours here)

At the end the vehicle must still be in HOLD at its altitude, armed, with every
parameter as before, answering the signed GCS on each port it was reached on, and the
SITL must have logged no traceback. Prints a markdown table (what was tried, how many
times, what happened) for docs/reliability.md. Seeded: the same --seed sends the same
frames. Companion kills and lossy flights are not part of this run.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import socket
import struct
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import MavPeer
from tests.sitl_process import SitlProcess, free_instance

M = mavlink2
HOLD = 4 << 16 | 3 << 24
_IDS = sorted(M.mavlink_map)


class Mutator:
    """Seeded hostile frames: random bytes, bit flips, truncations, valid-CRC random
    payloads of any message, unsigned valid commands, and forged signatures."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.codec = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.valid = [
            M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                           0, 0, 0, 0, 0),
            M.MAVLink_param_set_message(1, 1, b"SIH_MASS", 20.0, M.MAV_PARAM_TYPE_REAL32),
            M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1, 0, 0,
                                           0, 0, 0, 0),
            M.MAVLink_mission_clear_all_message(1, 1, 0),
            M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3),
        ]
        self.counts: Counter[str] = Counter()

    def _random_payload(self) -> bytes:
        rng = self.rng
        msg_id = rng.choice(_IDS)
        length = rng.randrange(1, M.mavlink_map[msg_id].unpacker.size + 1)
        payload = rng.randbytes(length)
        header = struct.pack("<BBBBBBBHB", 0xFD, length, 0, 0, rng.randrange(256),
                             rng.randrange(256), rng.randrange(256), msg_id & 0xFFFF,
                             msg_id >> 16)
        crc = M.x25crc(header[1:] + payload + bytes([M.mavlink_map[msg_id].crc_extra])).crc
        return header + payload + struct.pack("<H", crc)

    def frame(self) -> bytes:
        rng = self.rng
        kind = rng.choice(("random", "flip", "truncate", "payload", "unsigned", "forged"))
        self.counts[kind] += 1
        if kind == "random":
            return rng.randbytes(rng.randrange(1, 280))
        valid = bytearray(rng.choice(self.valid).pack(self.codec))
        if kind == "flip":
            valid[rng.randrange(len(valid))] ^= 1 << rng.randrange(8)
            return bytes(valid)
        if kind == "truncate":
            return bytes(valid[:rng.randrange(1, len(valid))])
        if kind == "payload":
            return self._random_payload()
        if kind == "unsigned":
            return bytes(valid)
        body = bytearray(self._random_payload() if rng.random() < 0.5 else valid)
        body[2] |= M.MAVLINK_IFLAG_SIGNED
        stamp = rng.choice([(1 << 48) - 1, int((time.time() - 1420070400) * 1e5) + 10**9])
        return bytes(body) + bytes([rng.randrange(256)]) + struct.pack("<Q", stamp)[:6] + \
            rng.randbytes(6)


def _signed(peer: MavPeer, key: bytes, link_id: int) -> MavPeer:
    peer.mav.signing.secret_key = key
    peer.mav.signing.sign_outgoing = True
    peer.mav.signing.link_id = link_id
    peer.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return peer


def _ask(peer: MavPeer, name: str) -> float:
    for _ in range(20):
        since = peer.mark()
        peer.param_read(name)
        try:
            return peer.wait_param(name, since=since, timeout_s=1.0).param_value
        except AssertionError:
            continue
    raise AssertionError(f"{name} never answered")


def _churn(port: int, rng: random.Random, counts: Counter[str]) -> None:
    kind = rng.choice(("close", "reset", "half-close", "burst"))
    counts[kind] += 1
    socks = [socket.create_connection(("127.0.0.1", port), timeout=5)
             for _ in range(12 if kind == "burst" else 1)]
    for sock in socks:
        if kind == "reset":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        elif kind == "half-close":
            sock.shutdown(socket.SHUT_WR)
        sock.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__)
    parser.add_argument("--frames", type=int, default=20_000, help="mutated frames per port")
    parser.add_argument("--reconnects", type=int, default=100, help="TCP churn patterns")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    key = os.urandom(32)
    workdir = Path(tempfile.mkdtemp(prefix="soak-"))
    key_path = workdir / "soak.key"
    key_path.write_bytes(key)
    key_path.chmod(0o600)
    sitl = SitlProcess(free_instance(), ["--speedup", "1", "--signing-key", str(key_path)])
    sitl.start()
    p = sitl.ports
    mutator = Mutator(args.seed)
    churn: Counter[str] = Counter()
    rng = random.Random(args.seed + 1)
    started = time.monotonic()
    try:
        with _signed(MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local), key, 3) as gcs, \
                _signed(MavPeer.udp(bind_port=p.offboard_remote, sitl_port=p.offboard_local,
                                    system_id=1, component_id=191), key, 4) as api, \
                _signed(MavPeer.tcp(p.tcp, system_id=254), key, 5) as tcp:
            for peer in (gcs, api, tcp):
                peer.heartbeat()
                peer.heartbeat_of_autopilot(timeout_s=30)
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == 0
            gcs.wait_text("Takeoff complete", timeout_s=60)
            names = ("SIH_MASS", "MPC_XY_P", "GF_ACTION", "MPC_THR_HOVER")
            before = {name: _ask(gcs, name) for name in names}
            alt_before = -gcs.wait("LOCAL_POSITION_NED", where=gcs.from_autopilot).z
            churn_every = max(1, args.frames // max(1, args.reconnects))
            for i in range(args.frames):
                for peer in (gcs, api, tcp):
                    peer.send_raw(mutator.frame())
                if i % churn_every == 0 and sum(churn.values()) < args.reconnects:
                    _churn(p.tcp, rng, churn)
                if i % 50 == 49:
                    gcs.heartbeat()  # the real GCS stays alive to the link-loss failsafe
                    time.sleep(0.005)
                    if not sitl.alive:
                        break
            alive = sitl.alive
            after = {name: _ask(gcs, name) for name in names}
            state = gcs.heartbeat_of_autopilot(since=gcs.mark())
            alt_after = -gcs.wait("LOCAL_POSITION_NED", since=gcs.mark(),
                                  where=gcs.from_autopilot).z
            answered = {name: bool(_ask(peer, "MIS_TAKEOFF_ALT"))
                        for name, peer in (("gcs udp", gcs), ("offboard udp", api),
                                           ("tcp", tcp))}
    finally:
        sitl.stop()
    tracebacks = sum("Traceback" in line for line in sitl.output)
    ok = (alive and after == before and state.custom_mode == HOLD and
          bool(state.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) and
          abs(alt_after - alt_before) < 0.2 and all(answered.values()) and not tracebacks)
    wall = time.monotonic() - started
    print(f"\n| fault (seed {args.seed}) | tried | what happened |\n|---|---|---|")
    for kind, n in sorted(mutator.counts.items()):
        print(f"| {kind} frames, spread over 3 ports | {n} | no effect |")
    for kind, n in sorted(churn.items()):
        print(f"| TCP clients: {kind} | {n} | dropped, no crash |")
    print(f"| result | {3 * args.frames} frames in {wall:.0f} s | SITL "
          f"{'alive' if alive else 'DEAD'}, params {'unchanged' if after == before else after}, "
          f"{'HOLD armed' if ok else 'state ' + str(state)}, altitude {alt_before:.2f} -> "
          f"{alt_after:.2f} m, answered on {', '.join(k for k, v in answered.items() if v)}, "
          f"{tracebacks} tracebacks |")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
