"""A fault-injecting proxy for MAVLink links (UDP or TCP), seeded, between any two processes.

    python tools/fault_proxy.py udp --listen 127.0.0.1:14640 --forward 127.0.0.1:24640 \\
        --drop 0.3 --delay-ms 100 --jitter-ms 10 --duplicate 0.02 --reorder 0.05 --seed 1

UDP: the proxy takes the port one side sends to (``--listen``; e.g. the companion's
14540+100N, where the SITL sends) and forwards to where the other side now listens
(``--forward``; start the companion on that port instead). Answers come back to the
proxy and go to whoever last spoke to ``--listen``, as a UDP peer learns its remote.
TCP: each connection accepted on ``--listen`` is joined to a new connection to
``--forward`` (e.g. MAVProxy -> proxy -> the SITL's 5760+100N).

Faults apply to each datagram (UDP) or each received chunk (TCP), in each direction,
from that direction's own ``random.Random(seed, direction)``, so that a run repeats:
- drop: lost (TCP: the chunk's bytes are lost; MAVLink parsers resynchronise);
- delay: held delay_ms (+ uniform jitter) before it is sent;
- duplicate: sent twice;
- reorder: held back until the next one has gone.
``stats`` counts, per direction, what was received, dropped, duplicated, reordered and
sent.
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import itertools
import random
import selectors
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Faults:
    drop: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} {getattr(self, name)} outside [0, 1]")
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ValueError("delays must be >= 0")


class _Direction:
    """The fault model of one direction: decides when (and how often) a packet goes."""

    def __init__(self, faults: Faults, name: str, stats: Counter[str]) -> None:
        self.faults = faults
        self.rng = random.Random(f"{faults.seed}:{name}")
        self.name = name
        self.stats = stats
        self.held: tuple[bytes, Callable[[bytes], None]] | None = None

    def plan(self, data: bytes, send: Callable[[bytes], None],
             schedule: Callable[[float, bytes, Callable[[bytes], None]], None]) -> None:
        f, rng, n = self.faults, self.rng, self.name
        self.stats[f"{n} received"] += 1
        if rng.random() < f.drop:
            self.stats[f"{n} dropped"] += 1
            return
        copies = 2 if rng.random() < f.duplicate else 1
        if copies == 2:
            self.stats[f"{n} duplicated"] += 1
        if self.held is None and rng.random() < f.reorder:
            self.held = (data, send)  # goes out after the next one
            self.stats[f"{n} reordered"] += 1
            return
        delay_s = (f.delay_ms + rng.uniform(0.0, f.jitter_ms)) / 1e3
        for _ in range(copies):
            schedule(delay_s, data, send)
        if self.held is not None:
            held, held_send = self.held
            self.held = None
            schedule(delay_s, held, held_send)


class FaultProxy:
    """The proxy in a background thread: start(), then stop()."""

    def __init__(self, kind: str, *, listen: tuple[str, int], forward: tuple[str, int],
                 faults: Faults = Faults()) -> None:
        if kind not in ("udp", "tcp"):
            raise ValueError(f"kind {kind!r}: udp or tcp")
        self.kind, self.listen, self.forward, self.faults = kind, listen, forward, faults
        self.stats: Counter[str] = Counter()
        self._selector = selectors.DefaultSelector()
        self._queue: list[tuple[float, int, bytes, Callable[[bytes], None]]] = []
        self._order = itertools.count()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        self._up = _Direction(faults, "listen->forward", self.stats)
        self._down = _Direction(faults, "forward->listen", self.stats)
        self._sockets: list[socket.socket] = []
        if kind == "udp":
            self._a = self._udp(listen)
            self._b = self._udp(("127.0.0.1", 0))
            self._peer: tuple[str, int] | None = None
            self._selector.register(self._a, selectors.EVENT_READ, self._from_listen_udp)
            self._selector.register(self._b, selectors.EVENT_READ, self._from_forward_udp)
        else:
            server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.bind(listen)
            server.listen(8)
            server.setblocking(False)
            self._sockets.append(server)
            self._selector.register(server, selectors.EVENT_READ, self._accept)

    def _udp(self, bind: tuple[str, int]) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(bind)
        sock.setblocking(False)
        self._sockets.append(sock)
        return sock

    @property
    def address(self) -> tuple[str, int]:
        """Where the listen side's process sends (the --listen socket)."""
        return self._sockets[0].getsockname()

    @property
    def reply_address(self) -> tuple[str, int]:
        """UDP: the proxy's socket facing --forward (the forward side's process answers
        there, as it answers whoever spoke to it)."""
        return self._b.getsockname()

    # --- lifecycle ---------------------------------------------------------------------

    def start(self) -> FaultProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for sock in self._sockets:
            sock.close()
        self._selector.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the loop ------------------------------------------------------------------------

    def _schedule(self, delay_s: float, data: bytes, send: Callable[[bytes], None]) -> None:
        heapq.heappush(self._queue, (time.monotonic() + delay_s, next(self._order), data, send))

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, data, send = heapq.heappop(self._queue)
                try:
                    send(data)
                except OSError:
                    self.stats["send errors"] += 1
            timeout = min(0.05, max(0.0, self._queue[0][0] - now)) if self._queue else 0.05
            for key, _ in self._selector.select(timeout):
                try:
                    key.data(key.fileobj)
                except OSError:
                    self.stats["receive errors"] += 1

    # --- UDP -----------------------------------------------------------------------------

    def _from_listen_udp(self, sock: socket.socket) -> None:
        for _ in range(64):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return
            self._peer = addr
            self._up.plan(data, lambda d: self._sent("listen->forward",
                                                     self._b.sendto(d, self.forward)),
                          self._schedule)

    def _from_forward_udp(self, sock: socket.socket) -> None:
        for _ in range(64):
            try:
                data, _addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return
            if self._peer is None:
                self.stats["forward->listen dropped (no peer yet)"] += 1
                continue
            self._down.plan(data, lambda d, peer=self._peer: self._sent(
                "forward->listen", self._a.sendto(d, peer)), self._schedule)

    def _sent(self, direction: str, _n: int | None = None) -> None:
        self.stats[f"{direction} sent"] += 1

    # --- TCP -----------------------------------------------------------------------------

    def _accept(self, server: socket.socket) -> None:
        try:
            client, _ = server.accept()
        except (BlockingIOError, InterruptedError):
            return
        try:
            upstream = socket.create_connection(self.forward, timeout=5)
        except OSError:
            self.stats["tcp connect failed"] += 1
            client.close()
            return
        for sock in (client, upstream):
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sockets.append(sock)
        self.stats["tcp connections"] += 1
        pair = {client: upstream, upstream: client}
        direction = {client: self._up, upstream: self._down}

        def pump(sock: socket.socket) -> None:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                data = b""
            if not data:
                for s in (sock, pair[sock]):
                    with contextlib.suppress(KeyError, ValueError):
                        self._selector.unregister(s)
                    s.close()
                return
            other, d = pair[sock], direction[sock]
            d.plan(data, lambda b, other=other, d=d: self._tcp_send(other, b, d.name),
                   self._schedule)
        for sock in (client, upstream):
            self._selector.register(sock, selectors.EVENT_READ, pump)

    def _tcp_send(self, sock: socket.socket, data: bytes, name: str) -> None:
        if sock.fileno() < 0:
            return
        sock.setblocking(True)  # a slow reader slows the proxy, as a slow link would
        try:
            sock.sendall(data)
        finally:
            if sock.fileno() >= 0:
                sock.setblocking(False)
        self.stats[f"{name} sent"] += 1


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/fault_proxy.py",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("kind", choices=("udp", "tcp"))
    parser.add_argument("--listen", type=_address, required=True, metavar="HOST:PORT")
    parser.add_argument("--forward", type=_address, required=True, metavar="HOST:PORT")
    for name, text in (("drop", "probability a packet is lost"),
                       ("duplicate", "probability it is sent twice"),
                       ("reorder", "probability it is held until the next one has gone")):
        parser.add_argument(f"--{name}", type=float, default=0.0, help=text)
    parser.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="uniform extra delay")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        faults = Faults(args.drop, args.delay_ms, args.jitter_ms, args.duplicate,
                        args.reorder, args.seed)
        proxy = FaultProxy(args.kind, listen=args.listen, forward=args.forward,
                           faults=faults)
    except (ValueError, OSError) as exc:
        print(f"fault_proxy: {exc}", file=sys.stderr)
        return 2
    print(f"fault_proxy: {args.kind} {args.listen[0]}:{args.listen[1]} -> "
          f"{args.forward[0]}:{args.forward[1]} {faults}", flush=True)
    proxy.start()
    try:
        while True:
            time.sleep(10)
            print(f"fault_proxy: {dict(proxy.stats)}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        proxy.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
