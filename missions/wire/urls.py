"""Connection URLs: MAVSDK's spelling and pymavlink's, one parser for every process.

==================================  =====================================================
``udpin://127.0.0.1:14540``          listen on UDP (where the vehicle sends)
``udp://127.0.0.1:14540``            the same (MAVSDK's older spelling of udpin)
``udpout://192.168.1.10:14550``      send to a UDP peer that listens (a telemetry radio
                                     bridge, MAVProxy ``--out``)
``tcp://127.0.0.1:5760``             TCP client (``tcp:HOST:PORT`` also accepted)
``tcpin://127.0.0.1:5760``           TCP server (pymavlink's ``tcpin:``)
``serial:///dev/ttyUSB0:57600``      serial port (``serial:/dev/ttyUSB0``, or a bare
                                     ``/dev/ttyUSB0`` / ``COM3`` with the caller's baud)
==================================  =====================================================

An empty host (``udpin://:14540``) means 127.0.0.1, never 0.0.0.0: everything listens on
the loopback unless a host is written out (``udpin://0.0.0.0:14540`` listens everywhere).
"""

from __future__ import annotations

from dataclasses import dataclass

LOOPBACK = "127.0.0.1"
DEFAULT_BAUD = 57600  # a serial port that names no rate: the telemetry radios' rate
_SCHEMES = (("udpin://", "udpin"), ("udp://", "udpin"), ("udpout://", "udpout"),
            ("tcp://", "tcp"), ("tcpin://", "tcpin"))
_BARE = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}


@dataclass(frozen=True)
class Endpoint:
    """What pymavlink needs to open a link, and what kind of link it is."""

    device: str  # pymavlink device string
    kind: str  # "udpin", "udpout", "tcp", "tcpin" or "serial"
    baud: int

    @property
    def is_stream(self) -> bool:
        """TCP client and serial links break and must be reopened; UDP sockets do not."""
        return self.kind in ("tcp", "serial")


def parse_url(url: str, *, baud: int = DEFAULT_BAUD) -> Endpoint:
    """Endpoint for a connection URL (``baud`` for a serial port that names none);
    ValueError says what is wrong with it."""
    text = url.strip()
    for scheme, kind in _SCHEMES:
        if text.startswith(scheme):
            return Endpoint(f"{kind}:{_host_port(text[len(scheme):], url)}", kind, baud)
    if text.startswith("serial:"):
        rest = text.removeprefix("serial://").removeprefix("serial:")
        path, _, rate = rest.partition(":")
        if not path:
            raise ValueError(f"connection {url!r}: expected serial:///dev/DEVICE[:BAUD]")
        if rate and not rate.isdigit():
            raise ValueError(f"connection {url!r}: baud rate {rate!r} is not a number")
        return Endpoint(path, "serial", int(rate) if rate else baud)
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _BARE:
        kind = _BARE[scheme]
        return Endpoint(f"{kind}:{_host_port(rest, url)}", kind, baud)
    if text.startswith("/dev/") or text.upper().startswith("COM"):
        return Endpoint(text, "serial", baud)
    raise ValueError(f"connection {url!r}: expected udpin://HOST:PORT, udp://, udpout://, "
                     "tcp://HOST:PORT, tcpin://, serial:///dev/DEVICE:BAUD or a serial "
                     "device")


def _host_port(rest: str, url: str) -> str:
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"connection {url!r}: expected HOST:PORT with a port 1..65535")
    return f"{host or LOOPBACK}:{port}"
