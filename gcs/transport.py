"""Byte transports under the MAVLink link: UDP listen, UDP send, TCP client, serial.

Each has ``recv(timeout_s) -> bytes`` (b"" when nothing came) and ``send(data)``; they
raise ``OSError`` when the link is broken, so that the link thread can reopen it.
``accept_peer()`` is called by the link after the last datagram held a valid message
(a verified one when signing is on): only then does a UDP listener answer its sender,
so one stray or hostile datagram cannot take the GCS's commands away from the vehicle.
"""

from __future__ import annotations

import contextlib
import select
import socket
from typing import Protocol

from missions.wire.urls import Endpoint


class Transport(Protocol):
    description: str

    def recv(self, timeout_s: float) -> bytes: ...
    def send(self, data: bytes) -> None: ...
    def accept_peer(self) -> None: ...
    def close(self) -> None: ...


def _split(device: str) -> tuple[str, int]:
    _, _, rest = device.partition(":")
    host, _, port = rest.rpartition(":")
    return host, int(port)


class UdpListen:
    """Bound where the vehicle sends; replies go to whoever spoke last (as QGC does)."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.peer: tuple[str, int] | None = None
        self._sender: tuple[str, int] | None = None
        self.description = f"UDP listening on {host}:{port}"

    def recv(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return b""
        try:
            data, addr = self.sock.recvfrom(65535)
        except ConnectionRefusedError:  # ICMP from an earlier send: the peer went away
            return b""
        self._sender = addr
        return data

    def accept_peer(self) -> None:
        if self._sender is not None:
            self.peer = self._sender

    def send(self, data: bytes) -> None:
        if self.peer is not None:
            # Refused: the vehicle is restarting; it will speak first again.
            with contextlib.suppress(ConnectionRefusedError):
                self.sock.sendto(data, self.peer)

    def close(self) -> None:
        self.sock.close()


class UdpSend(UdpListen):
    """Sends to a fixed host:port and hears the answers on an ephemeral port."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else host, 0))
        self.target = (host, port)
        self.peer = self.target
        self._sender = None
        self.description = f"UDP to {host}:{port}"

    def accept_peer(self) -> None:
        pass  # always the configured target


class TcpClient:
    def __init__(self, host: str, port: int, *, timeout_s: float = 3.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.description = f"TCP to {host}:{port}"

    def recv(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return b""
        data = self.sock.recv(65535)
        if not data:
            raise ConnectionResetError("the vehicle closed the TCP connection")
        return data

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def accept_peer(self) -> None:
        pass

    def close(self) -> None:
        self.sock.close()


class SerialPort:
    def __init__(self, device: str, baud: int) -> None:
        try:
            import serial  # pyserial, only needed for serial links
        except ImportError as exc:
            raise OSError("serial links need pyserial (pip install pyserial)") from exc
        try:
            self.port = serial.Serial(device, baud, timeout=0)
        except serial.SerialException as exc:
            raise OSError(str(exc)) from exc
        self.description = f"serial {device} at {baud} baud"

    def recv(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self.port.fileno()], [], [], timeout_s)
        if not ready:
            return b""
        data = self.port.read(4096)
        return bytes(data)

    def send(self, data: bytes) -> None:
        self.port.write(data)

    def accept_peer(self) -> None:
        pass

    def close(self) -> None:
        self.port.close()


def open_transport(endpoint: Endpoint) -> Transport:
    """Open the link's transport; OSError when it cannot be opened now."""
    if endpoint.kind == "serial":
        return SerialPort(endpoint.device, endpoint.baud)
    host, port = _split(endpoint.device)
    if endpoint.kind == "udpin":
        return UdpListen(host, port)
    if endpoint.kind == "udpout":
        return UdpSend(host, port)
    return TcpClient(host, port)
