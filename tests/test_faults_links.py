"""TCP clients that come and go in every way a GCS, MAVProxy or an attacker does: the
SITL keeps every link it should and serves the next client.

The crash this guards against: a client closes and another connects at once; the
closed link's descriptor was freed before the selector forgot it, the kernel gave the
same number to the new client, and registering it raised KeyError out of the loop.
"""

from __future__ import annotations

import socket
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sitl.server import MAX_TCP_CLIENTS
from tests.mavlink_peer import MavPeer, gcs_peer

M = mavlink2
pytestmark = pytest.mark.integration


def _heartbeat_bytes() -> bytes:
    mav = M.MAVLink(None, srcSystem=250, srcComponent=190)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                       M.MAV_STATE_ACTIVE, 3).pack(mav)


def _connect(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=5)


def _reset(sock: socket.socket) -> None:
    """Close with RST instead of FIN (SO_LINGER 0), as a crashed peer's kernel does."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def _closed_by_peer(sock: socket.socket, timeout_s: float = 15.0) -> bool:
    """Read until the SITL closes the connection (True) or timeout_s passes (False)."""
    sock.settimeout(timeout_s)
    try:
        while sock.recv(4096):
            pass
    except TimeoutError:
        return False
    except ConnectionResetError:
        pass
    return True


def test_tcp_clients_that_reconnect_at_once_or_misbehave_never_crash_the_sitl(start_sitl):
    sitl = start_sitl("--speedup", "2")
    port = sitl.ports.tcp
    with gcs_peer(sitl.ports) as gcs:
        # pymavlink's own TCP client, closed and reopened back to back (the reported crash)
        for _ in range(60):
            conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250)
            conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            conn.close()
        assert sitl.alive, "\n".join(sitl.output[-20:])

        # resets, half-closes, connect-and-vanish, mixed in one burst
        frame = _heartbeat_bytes()
        for i in range(60):
            sock = _connect(port)
            sock.sendall(frame)
            if i % 3 == 0:
                _reset(sock)
            elif i % 3 == 1:
                sock.shutdown(socket.SHUT_WR)
                sock.close()
            else:
                sock.close()
        assert sitl.alive, "\n".join(sitl.output[-20:])

        # more clients than the server keeps: the extra ones are closed, nothing else
        held = [_connect(port) for _ in range(MAX_TCP_CLIENTS)]
        for sock in held:  # each one accepted and streamed to
            assert sock.recv(1)
        late = _connect(port)
        assert _closed_by_peer(late), "a client beyond the limit was kept"
        late.close()
        for sock in held:
            _reset(sock)

        # the vehicle flew on (the UDP GCS still hears it) and a new TCP client is served
        gcs.heartbeat_of_autopilot(since=gcs.mark(), what="after the TCP churn")
        with MavPeer.tcp(port) as client:
            client.heartbeat()
            client.heartbeat_of_autopilot(timeout_s=15, what="on a fresh TCP client")
            since = client.mark()
            client.param_read("MIS_TAKEOFF_ALT")
            assert client.wait_param("MIS_TAKEOFF_ALT", since=since).param_value == \
                pytest.approx(1.5)
    assert sitl.alive
    assert not [line for line in sitl.output if "Traceback" in line]
    assert any("refused" in line for line in sitl.output), "the limit was never reached"
