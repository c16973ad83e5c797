"""Connection strings for the GCS link: MAVSDK's URL spelling and pymavlink's.

==================================  =====================================================
``udpin://127.0.0.1:14550``          listen on UDP where the vehicle sends (PX4's GCS port)
``udp://127.0.0.1:14550``            the same (MAVSDK's older spelling of udpin)
``udpout://192.168.1.10:14550``      send to a UDP peer that listens (a telemetry radio
                                     bridge, MAVProxy ``--out``)
``tcp://127.0.0.1:5760``             TCP client (``tcp:HOST:PORT`` also accepted)
``serial:///dev/ttyUSB0:57600``      serial port (``/dev/ttyUSB0`` with ``--baud`` too)
==================================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_UDP_PORT = 14550
DEFAULT_TCP_PORT = 5760
DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class Endpoint:
    """What pymavlink needs to open a link, and what kind of link it is."""

    device: str  # pymavlink device string
    kind: str  # "udpin", "udpout", "tcp" or "serial"
    baud: int = DEFAULT_BAUD

    @property
    def is_stream(self) -> bool:
        """TCP and serial links break and must be reopened; UDP sockets do not."""
        return self.kind in ("tcp", "serial")


def default_url(instance: int = 0) -> str:
    return f"udpin://127.0.0.1:{DEFAULT_UDP_PORT + 100 * instance}"


def parse_url(url: str, *, baud: int = DEFAULT_BAUD) -> Endpoint:
    """Endpoint for a connection string; ValueError says what is wrong with it."""
    text = url.strip()
    for scheme, kind in (("udpin://", "udpin"), ("udp://", "udpin"), ("udpout://", "udpout"),
                         ("tcp://", "tcp")):
        if text.startswith(scheme):
            return Endpoint(f"{kind}:{_host_port(text[len(scheme):], url)}", kind, baud)
    if text.startswith(("tcp:", "udpin:", "udpout:", "udp:")):
        scheme, _, rest = text.partition(":")
        kind = "udpin" if scheme == "udp" else scheme
        return Endpoint(f"{kind}:{_host_port(rest, url)}", kind, baud)
    if text.startswith("serial://") or text.startswith("serial:"):
        rest = text.removeprefix("serial://").removeprefix("serial:")
        path, _, rate = rest.partition(":")
        if not path:
            raise ValueError(f"connection {url!r}: expected serial:///dev/DEVICE[:BAUD]")
        if rate and not rate.isdigit():
            raise ValueError(f"connection {url!r}: baud rate {rate!r} is not a number")
        return Endpoint(path, "serial", int(rate) if rate else baud)
    if text.startswith("/dev/") or text.upper().startswith("COM"):
        return Endpoint(text, "serial", baud)
    raise ValueError(f"connection {url!r}: expected udpin://HOST:PORT, udp://, udpout://, "
                     "tcp://HOST:PORT, serial:///dev/DEVICE:BAUD or a serial device")


def _host_port(rest: str, url: str) -> str:
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"connection {url!r}: expected HOST:PORT with a port 1..65535")
    return f"{host}:{port}"
