"""The companion's MAVLink connection: URL parsing, heartbeat as an onboard computer,
sending and receiving with a .tlog of both directions.

Connection URLs: ``missions.wire.urls`` (the same for every process; an empty host is
127.0.0.1). A serial port that names no rate runs at ``--baud`` (default 921600 here).
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import IO

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from missions.mavlink_parse import start_datagram
from missions.signing import SigningState
from missions.wire import urls as wire_urls
from missions.wire.constants import COMPANION_COMPONENT_ID
from missions.wire.items import TextIds, statustext_messages
from missions.wire.urls import Endpoint

M = mavlink2
# Link id of the companion's signed frames: 1, since mavutil adopts the peer's link id
# when its own is 0 (missions.signing numbers links; the receiver keys by system too).
SIGNING_LINK_ID = 1
_signing: SigningState | None = None


def configure_signing(state: SigningState | None) -> None:
    """MAVLink 2 signing for every Connection this process opens (``--signing-key``):
    everything sent is signed, and of what arrives only verified frames are returned."""
    global _signing
    _signing = state


DEFAULT_BAUD = 921600  # the companion's serial default: a flight controller's TELEM port


def parse_url(url: str, *, baud: int = DEFAULT_BAUD) -> Endpoint:
    """``missions.wire.urls.parse_url`` with the companion's serial default."""
    return wire_urls.parse_url(url, baud=baud)


class Tlog:
    """A .tlog: each message prefixed by its 64-bit big-endian time in microseconds."""

    def __init__(self, path: Path) -> None:
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115

    def write(self, data: bytes) -> None:
        self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + data)

    def close(self) -> None:
        self._file.close()


class Connection:
    """A pymavlink connection that speaks as component 191 of the vehicle's system."""

    def __init__(self, url: str, *, baud: int = 921600, tlog: Path | None = None) -> None:
        endpoint = parse_url(url, baud=baud)
        os.environ.setdefault("MAVLINK20", "1")
        self.url = url
        self.mav_conn = mavutil.mavlink_connection(
            endpoint.device, baud=endpoint.baud, source_system=1,
            source_component=COMPANION_COMPONENT_ID, dialect="common", autoreconnect=True)
        self.mav: mavlink2.MAVLink = self.mav_conn.mav
        self.tlog = Tlog(tlog) if tlog else None
        self.target_system = 1
        self.target_component = 1
        self.bad_messages = 0
        self.unsigned_messages = 0
        self.signing = _signing
        self._sender: tuple[str, int] | None = None
        self._text_ids = TextIds()
        if self.signing is not None:
            self.signing.install(self.mav, SIGNING_LINK_ID)
            if isinstance(self.mav_conn, mavutil.mavudp) and self.mav_conn.udp_server:
                self.mav_conn.recv = self._udp_recv  # answer verified senders only

    def set_target(self, system_id: int, component_id: int) -> None:
        """Address the autopilot, and speak as part of its system (as companions do)."""
        self.target_system, self.target_component = system_id, component_id
        self.mav.srcSystem = system_id

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        try:
            self.mav.send(msg)
        except OSError:
            return  # the link is down; the watchdog reports it, the caller goes on
        if self.tlog:
            self.tlog.write(msg.get_msgbuf())

    def recv(self, timeout_s: float) -> mavlink2.MAVLink_message | None:
        """The next message, waiting up to timeout_s (0: only what has arrived). With
        signing on, unsigned frames (the HEARTBEAT and RADIO_STATUS the parser lets
        through) are counted and skipped: the companion acts on verified frames only."""
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self._recv_one(max(deadline - time.monotonic(), 0.0) if timeout_s > 0
                                 else 0.0)
            if msg is None or self.signing is None or msg.get_signed():
                return msg
            self.unsigned_messages += 1
            if timeout_s > 0 and time.monotonic() >= deadline:
                return None

    def _udp_recv(self, n: int | None = None) -> bytes:
        """mavutil's udpin recv, except that a sender becomes a destination only once a
        verified frame came from it (``_recv_one``): mavutil sends to every address that
        ever sent a datagram, so unsigned strangers would get the setpoints, and each
        spoofed source address would cost one more send of every message. Each datagram
        is parsed on its own, so a message is always that of the datagram's sender."""
        mav = self.mav
        if mav.buf_len() > 0 and mav.expected_length <= mav.buf_len():
            return b""  # a whole frame of the last datagram is still to be parsed
        try:
            data, sender = self.mav_conn.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        start_datagram(mav)
        self._sender = sender
        return data

    def _recv_one(self, timeout_s: float) -> mavlink2.MAVLink_message | None:
        try:
            if timeout_s <= 0.0:  # mavutil's timeout=0 returns before reading anything
                msg = self.mav_conn.recv_match(blocking=False)
            else:
                msg = self.mav_conn.recv_match(blocking=True, timeout=timeout_s)
        except (OSError, struct.error, mavutil.mavlink.MAVError):
            self.bad_messages += 1
            return None
        if msg is None:
            return None
        if msg.get_type() == "BAD_DATA":
            self.bad_messages += 1
            return None
        if self.signing is not None and msg.get_signed() and self._sender is not None and \
                isinstance(self.mav_conn, mavutil.mavudp):
            self.mav_conn.clients.add(self._sender)
            self.mav_conn.clients_last_alive[self._sender] = time.time()
        if self.tlog:
            self.tlog.write(msg.get_msgbuf())
        return msg

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT, in MAVLink 2 chunks when longer than one message."""
        for msg in statustext_messages(text, severity, ids=self._text_ids):
            self.send(msg)

    def close(self) -> None:
        if self.signing is not None:
            self.signing.save()
        self.mav_conn.close()
        if self.tlog:
            self.tlog.close()
