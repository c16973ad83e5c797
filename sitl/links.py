"""MAVLink links of the SITL: UDP peers and a TCP server, non-blocking, with statistics.

Each link has its own pymavlink codec (own sequence numbers and parser state) and its
own telemetry stream schedule, as each PX4 mavlink instance does. Bad bytes are
counted and dropped by the parser (robust parsing); a socket error never propagates,
and neither does a message that cannot be encoded (a value out of its field's range):
it is counted, logged once per message type, and not sent.

A link that closes (peer gone, socket error, a client too slow to read) only stops its
I/O: its descriptor stays open until the server has unregistered it and calls
``release()``. Otherwise the kernel hands the same descriptor number to the next
accepted client while the selector still holds the old one (the crash of a client that
reconnects at once).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import socket
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from missions.mavlink_parse import start_datagram
from missions.signing import SigningState

_RECV_BYTES = 65535
_TCP_RECVS_PER_READ = 4
log = logging.getLogger("sitl.links")


@dataclass
class LinkStats:
    rx_messages: int = 0
    rx_bad: int = 0
    rx_unsigned: int = 0
    tx_messages: int = 0
    tx_errors: int = 0
    encode_errors: int = 0
    handler_errors: int = 0


class Link:
    """One MAVLink channel. Subclasses provide the socket I/O."""

    def __init__(self, name: str, *, system_id: int, component_id: int = 1) -> None:
        self.name = name
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.closed = False
        self.signing: SigningState | None = None
        self._unencodable: set[str] = set()

    def enable_signing(self, state: SigningState, link_id: int) -> None:
        """MAVLink 2 signing (``missions.signing``): sign everything sent; of what
        arrives, act only on frames whose signature verifies. The unsigned HEARTBEAT and
        RADIO_STATUS the spec lets through the parser are counted and dropped here: an
        unsigned peer must not teach a route, a UDP reply address or a live GCS."""
        state.install(self.mav, link_id)
        self.signing = state

    def fileno(self) -> int:
        raise NotImplementedError

    def _write(self, data: bytes) -> None:
        raise NotImplementedError

    def read(self) -> list[mavlink2.MAVLink_message]:
        raise NotImplementedError

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Encode with this link's sequence number and send."""
        try:
            buf = msg.pack(self.mav)
        except (struct.error, ValueError, OverflowError) as exc:
            self.stats.encode_errors += 1
            if msg.get_type() not in self._unencodable:
                self._unencodable.add(msg.get_type())
                log.error("%s: cannot encode %s, not sent: %s", self.name, msg.get_type(), exc)
            return
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(buf)

    def send_raw(self, data: bytes) -> None:
        try:
            self._write(data)
            self.stats.tx_messages += 1
        except OSError:
            self.stats.tx_errors += 1

    def _parse(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # a parser bug on hostile bytes must not take the vehicle down
            self.stats.rx_bad += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.rx_bad += 1
            elif self.signing is not None and not m.get_signed():
                self.stats.rx_unsigned += 1
            else:  # unknown message ids are kept: they are still routed to other links
                good.append(m)
        self.stats.rx_messages += len(good)
        return good

    def close(self) -> None:
        """Stop all I/O on this link; the descriptor is kept until release()."""
        self.closed = True

    def release(self) -> None:
        """Free the OS resources (after the server unregistered the link)."""
        self.closed = True


class UdpLink(Link):
    """A UDP socket bound locally that talks to one remote (learned from who talks to it).

    As PX4's SITL, it sends to a fixed default remote (e.g. 127.0.0.1:14550) until a
    peer sends something, then answers that peer.
    """

    def __init__(self, name: str, *, bind: tuple[str, int], remote: tuple[str, int],
                 system_id: int) -> None:
        super().__init__(name, system_id=system_id)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        self.bind_addr = bind
        self.remote = remote

    def fileno(self) -> int:
        return self.sock.fileno()

    def _write(self, data: bytes) -> None:
        if self.closed:
            return
        # nobody listening yet is normal for UDP to a GCS that is not running
        with contextlib.suppress(ConnectionRefusedError):
            self.sock.sendto(data, self.remote)

    def read(self) -> list[mavlink2.MAVLink_message]:
        out: list[mavlink2.MAVLink_message] = []
        if self.closed:
            return out
        for _ in range(64):  # bounded, so one flooding peer cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.stats.rx_bad += 1
                break
            start_datagram(self.mav)
            msgs = self._parse(data)
            if msgs:
                self.remote = addr
            out.extend(msgs)
        return out

    def release(self) -> None:
        super().release()
        self.sock.close()


class TcpClientLink(Link):
    """One accepted TCP connection of the TCP server."""

    def __init__(self, sock: socket.socket, addr: tuple[str, int], *, system_id: int) -> None:
        super().__init__(f"tcp {addr[0]}:{addr[1]}", system_id=system_id)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self._pending = bytearray()

    def fileno(self) -> int:
        return self.sock.fileno()

    def _write(self, data: bytes) -> None:
        if self.closed:
            return
        self._pending += data
        if len(self._pending) > 1 << 20:  # a stuck client: drop it rather than grow
            self.close()
            return
        self.flush()

    def flush(self) -> None:
        if self.closed or not self._pending:
            return
        try:
            sent = self.sock.send(self._pending)
            del self._pending[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                self.close()

    def read(self) -> list[mavlink2.MAVLink_message]:
        """What has arrived, up to the peer's close: a client that sends and closes at
        once leaves its bytes and its FIN together, and one recv took only the bytes, so
        the server counted a gone client as connected and refused the next one."""
        if self.closed:
            return []
        data = bytearray()
        for _ in range(_TCP_RECVS_PER_READ):  # bounded: a flooding client cannot stall the loop
            try:
                chunk = self.sock.recv(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.close()
                break
            if not chunk:
                self.close()
                break
            data += chunk
        return self._parse(bytes(data)) if data else []

    def close(self) -> None:
        if not self.closed:
            super().close()
            self._pending.clear()
            with contextlib.suppress(OSError):  # tell the peer now; the fd stays reserved
                self.sock.shutdown(socket.SHUT_RDWR)

    def release(self) -> None:
        super().release()
        self.sock.close()


class TcpServer:
    """Listening socket; accepted clients become TcpClientLinks."""

    def __init__(self, bind: tuple[str, int], *, system_id: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(bind)
        self.sock.listen(32)
        self.sock.setblocking(False)
        self.bind_addr = bind
        self.system_id = system_id

    def fileno(self) -> int:
        return self.sock.fileno()

    def accept(self) -> TcpClientLink | None:
        try:
            sock, addr = self.sock.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return None
        return TcpClientLink(sock, addr, system_id=self.system_id)

    def close(self) -> None:
        self.sock.close()
