"""MAVLink FTP: the SITL answers every request at once, as PX4 does for missing files,
so that MAVProxy and QGroundControl fall back without waiting on their time-outs."""

from __future__ import annotations

import errno
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.params import PARAMS
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import SitlProcess, free_instance, wait_until
from tests.test_mavproxy import MAVPROXY

M = mavlink2
pytestmark = pytest.mark.integration
HEADER = struct.Struct("<HBBBBBBI")
NAK, ACK = 129, 128


def _request(seq: int, opcode: int, data: bytes = b"", *, size: int | None = None,
             session: int = 0) -> mavlink2.MAVLink_message:
    header = HEADER.pack(seq, session, opcode, len(data) if size is None else size, 0, 0, 0, 0)
    return M.MAVLink_file_transfer_protocol_message(0, 1, 1, list((header + data).ljust(251,
                                                                                       b"\0")))


# (opcode, data, size) -> (reply opcode, error bytes); PX4's MavlinkFTP for no files
CASES = [
    ((4, b"@PARAM/param.pck?withdefaults=1", None), (NAK, [10])),  # MAVProxy's first ask
    ((4, b"/fs/microsd/etc/extras.txt", None), (NAK, [10])),
    ((3, b"/", None), (NAK, [6])),  # the root: an empty directory
    ((3, b"/fs/microsd", None), (NAK, [10])),
    ((15, b"", None), (NAK, [4])),  # burst read of a session never opened
    ((1, b"", None), (NAK, [4])),
    ((2, b"", None), (ACK, [])),  # reset sessions
    ((6, b"/x.txt", None), (NAK, [2, errno.EROFS])),  # create: read-only
    ((14, b"/x.txt", None), (NAK, [10])),
    ((99, b"", None), (NAK, [7])),
    ((4, b"", 250), (NAK, [3])),  # a size beyond the payload
]


@pytest.fixture(scope="module")
def sitl() -> Iterator[SitlProcess]:
    proc = SitlProcess(free_instance(), ["--speedup", "4"]).start()
    yield proc
    proc.stop()


def test_every_ftp_request_is_answered_once_at_once_as_px4_does(sitl):
    with gcs_peer(sitl.ports) as gcs:
        for seq, ((opcode, data, size), (reply, error)) in enumerate(CASES, start=40):
            since = gcs.mark()
            gcs.send(_request(seq, opcode, data, size=size, session=3))
            msg = gcs.wait("FILE_TRANSFER_PROTOCOL", since=since, where=gcs.from_autopilot,
                           timeout_s=5)
            raw = bytes(msg.payload)
            r_seq, r_session, r_opcode, r_size, r_req, *_ = HEADER.unpack_from(raw)
            assert (r_seq, r_session, r_opcode, r_req) == (seq + 1, 3, reply, opcode), opcode
            assert list(raw[HEADER.size:HEADER.size + r_size]) == error, opcode
            assert (msg.target_system, msg.target_component) == (255, 190)
        gcs.wait_sim(0.5)
        assert len(gcs.received("FILE_TRANSFER_PROTOCOL", where=gcs.from_autopilot)) == \
            len(CASES)
    assert sitl.alive


def test_mavproxy_falls_back_from_ftp_to_the_parameter_protocol_at_once(sitl, tmp_path):
    if not MAVPROXY.exists():
        pytest.skip("mavproxy.py not installed")
    start = len(sitl.output)
    # MAVProxy's default: parameters by FTP first (ArduPilot's @PARAM/param.pck)
    proc = subprocess.Popen([sys.executable, str(MAVPROXY), "--master",
                             f"tcp:127.0.0.1:{sitl.ports.tcp}", "--state-basedir",
                             str(tmp_path)], cwd=tmp_path, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        wait_until("MAVProxy's parameter download",
                   lambda: any(f"Received {len(PARAMS)} parameters" in line for line in lines),
                   timeout_s=90)
    finally:
        assert proc.stdin is not None
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    asked = [line for line in sitl.output[start:]
             if "FTP OpenFileRO '@PARAM/param.pck" in line]
    assert len(asked) == 1, asked  # one request, answered: no retry after a time-out
    assert "NAK (10,)" in asked[0]
