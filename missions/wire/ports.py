"""The ports of one stack instance: PX4's SITL layout, offset by 100 per ``--instance``.

Every process (sitl, companion, gcs, the demo and the tests) takes its default ports
from ``Ports.for_instance(n)``; nothing else adds 100·n.
"""

from __future__ import annotations

import random
import socket
from dataclasses import dataclass

INSTANCE_STRIDE = 100
MAX_INSTANCE = 99


@dataclass(frozen=True)
class Ports:
    """Every port of one instance (the defaults: instance 0)."""

    gcs_remote: int = 14550  # the GCS listens here (QGroundControl's default)
    gcs_local: int = 18570  # the SITL's side of the GCS link
    offboard_remote: int = 14540  # the companion / MAVSDK listens here
    offboard_local: int = 14580  # the SITL's side of the offboard link
    tcp: int = 5760  # the SITL's TCP server
    camera: int = 5600  # SITL -> companion camera frames

    @classmethod
    def for_instance(cls, instance: int) -> Ports:
        if not 0 <= instance <= MAX_INSTANCE:
            raise ValueError(f"instance {instance} outside 0..{MAX_INSTANCE}")
        base = cls()
        return cls(**{name: getattr(base, name) + INSTANCE_STRIDE * instance
                      for name in cls.__dataclass_fields__})

    @property
    def annotated_camera(self) -> int:
        """Companion -> GCS annotated frames."""
        return self.camera + 1

    def all_free(self, host: str = "127.0.0.1") -> bool:
        """True if every port of this instance, ours and the peers', can be bound now."""
        udp = (self.gcs_remote, self.gcs_local, self.offboard_remote, self.offboard_local,
               self.camera, self.annotated_camera)
        return all(_bindable(host, port, socket.SOCK_DGRAM) for port in udp) and \
            _bindable(host, self.tcp, socket.SOCK_STREAM)


def _bindable(host: str, port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_instance(host: str = "127.0.0.1", *, candidates: list[int] | None = None) -> int:
    """The first instance (of candidates, default 1..99 shuffled) whose ports are free."""
    if candidates is None:
        candidates = random.sample(range(1, MAX_INSTANCE + 1), MAX_INSTANCE)
    for n in candidates:
        if Ports.for_instance(n).all_free(host):
            return n
    raise RuntimeError("no SITL instance has all its ports free")
