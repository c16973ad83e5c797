"""The SITL's TCP client link on a real loopback socket: what a peer sends just before it
closes is read, and the close is seen in the same read."""

from __future__ import annotations

import select
import socket

from pymavlink.dialects.v20 import common as mavlink2

from sitl.links import TcpServer

M = mavlink2


def _heartbeat_bytes() -> bytes:
    mav = M.MAVLink(None, srcSystem=250, srcComponent=190)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                       M.MAV_STATE_ACTIVE, 3).pack(mav)


def test_a_client_that_sends_and_closes_at_once_is_read_and_seen_closed_in_one_read():
    server = TcpServer(("127.0.0.1", 0), system_id=1)
    port = server.sock.getsockname()[1]
    try:
        peer = socket.create_connection(("127.0.0.1", port), timeout=5)
        peer.sendall(_heartbeat_bytes())
        peer.close()
        assert select.select([server], [], [], 5.0)[0], "the connection never arrived"
        link = server.accept()
        assert link is not None
        assert select.select([link], [], [], 5.0)[0], "nothing readable on the client"
        messages = link.read()
        assert [m.get_type() for m in messages] == ["HEARTBEAT"]
        # one read: a server full of clients counts this one as gone before refusing another
        assert link.closed
        link.release()
    finally:
        server.close()
