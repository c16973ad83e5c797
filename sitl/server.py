"""The SITL process: sockets, the simulated clock, and the loop that ties them together.

The simulation owns the clock. Each pass of the loop runs as many autopilot ticks as
the wall clock (times ``speedup``) allows, then waits on the sockets until the next
tick is due. Messages are handled at the simulated time at which they arrive. When the
machine cannot keep up, simulated time slows down rather than stepping unevenly, and
this is announced once.
"""

from __future__ import annotations

import contextlib
import logging
import select
import selectors
import time
from collections.abc import Callable

from missions.signing import SigningState
from missions.wire.ports import Ports
from sitl.autopilot import Autopilot
from sitl.links import Link, TcpClientLink, TcpServer, UdpLink
from sitl.mavlink_endpoint import Endpoint

log = logging.getLogger("sitl")
_MAX_TICKS_PER_PASS = 25
_MAX_LAG_S = 0.25  # simulated seconds behind the wall clock before we rebase
# TCP clients at once (PX4 runs a handful of mavlink instances); more are refused, so a
# peer opening connections in a loop cannot exhaust descriptors or memory.
MAX_TCP_CLIENTS = 8
_ACCEPTS_PER_PASS = 16


class SitlServer:
    def __init__(self, autopilot: Autopilot, *, host: str, ports: Ports, speedup: float = 1.0,
                 system_id: int = 1, on_tick: Callable[[Autopilot], None] | None = None,
                 signing: SigningState | None = None) -> None:
        if not 0.01 <= speedup <= 1000.0:
            raise ValueError(f"speedup {speedup} outside [0.01, 1000]")
        self.ap = autopilot
        self.speedup = speedup
        self.on_tick = on_tick
        self.endpoint = Endpoint(autopilot, system_id=system_id,
                                 unix_epoch_us=int(time.time() * 1e6))
        self.selector = selectors.DefaultSelector()
        self.gcs = UdpLink("udp gcs", bind=(host, ports.gcs_local),
                           remote=(host, ports.gcs_remote), system_id=system_id)
        self.offboard = UdpLink("udp offboard", bind=(host, ports.offboard_local),
                                remote=(host, ports.offboard_remote), system_id=system_id)
        self.tcp = TcpServer((host, ports.tcp), system_id=system_id)
        self.signing = signing
        self._next_link_id = 0
        self.refused_clients = 0
        for link, kind in ((self.gcs, "gcs"), (self.offboard, "onboard")):
            self._sign(link)
            self.endpoint.add_link(link, kind)
            self.selector.register(link, selectors.EVENT_READ)
        self.selector.register(self.tcp, selectors.EVENT_READ)
        self.ports = ports
        self.host = host
        self._running = False
        self._warned_slow = False

    def describe(self) -> list[str]:
        p, h = self.ports, self.host
        return [
            f"MAVLink UDP  -> {h}:{p.gcs_remote} (GCS; from {h}:{p.gcs_local})",
            f"MAVLink UDP  -> {h}:{p.offboard_remote} (offboard API / companion; "
            f"from {h}:{p.offboard_local})",
            f"MAVLink TCP  server on {h}:{p.tcp} (MAVProxy, QGroundControl)",
        ]

    def _sign(self, link: Link) -> None:
        """Every link its own link id (0, 1, 2, ...), one signing state for all."""
        if self.signing is not None:
            link.enable_signing(self.signing, self._next_link_id % 256)
            self._next_link_id += 1

    def stop(self) -> None:
        self._running = False

    def _accept(self) -> None:
        """Every pending connection (bounded per pass): one per pass let a burst of
        reconnects fill the listen backlog, and the kernel then delays SYNs by seconds."""
        self._sweep()
        for _ in range(_ACCEPTS_PER_PASS):
            client = self.tcp.accept()
            if client is None:
                return
            self._admit(client)

    def _tcp_clients(self) -> list[TcpClientLink]:
        return [link for link in self.endpoint.links if isinstance(link, TcpClientLink)]

    def _admit(self, client: TcpClientLink) -> None:
        clients = len(self._tcp_clients())
        if clients >= MAX_TCP_CLIENTS:  # first notice clients that have gone meanwhile
            readable, _, _ = select.select(self._tcp_clients(), [], [], 0.0)
            for link in readable:
                self.endpoint.receive(link)
            self._sweep()
            clients = len(self._tcp_clients())
        if clients >= MAX_TCP_CLIENTS:
            self.refused_clients += 1
            log.warning("TCP client %s refused: %d clients already", client.name, clients)
            client.close()
            client.release()
            return
        try:
            self.selector.register(client, selectors.EVENT_READ)
        except (KeyError, ValueError, OSError) as exc:  # cannot happen while _sweep runs first
            self.refused_clients += 1
            log.error("TCP client %s refused: %s", client.name, exc)
            client.close()
            client.release()
            return
        self._sign(client)
        self.endpoint.add_link(client, "gcs")
        log.info("TCP client connected: %s", client.name)

    def _drop(self, link: Link) -> None:
        """Forget a closed link everywhere, then free its descriptor (in that order)."""
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(link)
        self.endpoint.remove_link(link)
        link.release()
        log.info("link closed: %s", link.name)

    def _sweep(self) -> None:
        for link in list(self.endpoint.links):
            if isinstance(link, TcpClientLink):
                link.flush()
            if link.closed:
                self._drop(link)

    def _poll(self, timeout_s: float) -> None:
        for key, _ in self.selector.select(max(timeout_s, 0.0)):
            obj = key.fileobj
            if obj is self.tcp:
                self._accept()
            elif obj in self.endpoint.kinds and not obj.closed:  # not dropped in this batch
                self.endpoint.receive(obj)
        self._sweep()

    def run(self, *, duration_s: float | None = None) -> None:
        """Run until stop() (or until duration_s of simulated time has passed)."""
        self._running = True
        tick = self.ap.tick_s
        wall0 = time.monotonic()
        sim0 = start = self.ap.time_s
        while self._running:
            if duration_s is not None and self.ap.time_s - start >= duration_s:
                break
            target = sim0 + (time.monotonic() - wall0) * self.speedup
            ticks = 0
            while self.ap.time_s + tick <= target and ticks < _MAX_TICKS_PER_PASS:
                self.ap.tick()
                if self.on_tick is not None:
                    self.on_tick(self.ap)
                self.endpoint.after_tick()
                ticks += 1
            lag = target - self.ap.time_s
            if lag > _MAX_LAG_S:  # cannot keep up: slow simulated time down, evenly
                if not self._warned_slow:
                    log.warning("cannot keep up with --speedup %g; simulated time slows down",
                                self.speedup)
                    self._warned_slow = True
                wall0 = time.monotonic()
                sim0 = self.ap.time_s
                lag = 0.0
            self._poll((tick - lag) / self.speedup if lag < tick else 0.0)

    def close(self) -> None:
        for link in list(self.endpoint.links):
            link.close()
            link.release()
        self.tcp.close()
        self.selector.close()
        if self.signing is not None:
            self.signing.save()
