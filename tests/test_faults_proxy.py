"""tools/fault_proxy.py: seeded drop, delay, duplicate and reorder on UDP and TCP, and
the SITL reached through it by a GCS peer."""

from __future__ import annotations

import contextlib
import itertools
import socket
import struct
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import MavPeer
from tools.fault_proxy import FaultProxy, Faults

M = mavlink2
N = 600


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_udp(faults: Faults) -> list[tuple[int, float]]:
    """N numbered datagrams through the proxy: (number, delay in s) in arrival order,
    read until the proxy has taken all N and sent nothing more than arrived (a stall of
    the machine delays the end, never cuts it short)."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(0.05)
    got: list[tuple[int, float]] = []
    with FaultProxy("udp", listen=("127.0.0.1", _port()), forward=sink.getsockname(),
                    faults=faults) as proxy:

        def all_through() -> bool:
            stats = proxy.stats
            return stats["listen->forward received"] == N and not proxy._queue and \
                len(got) == stats["listen->forward sent"]

        def read() -> None:  # at once, so the kernel never drops for a full buffer
            deadline, quiet = time.monotonic() + 30.0, 0
            while time.monotonic() < deadline and quiet < 2:  # twice: one may be in send
                try:
                    number, sent = struct.unpack("<Id", sink.recv(64))
                    got.append((number, time.monotonic() - sent))
                    quiet = 0
                except TimeoutError:
                    quiet = quiet + 1 if all_through() else 0

        reader = threading.Thread(target=read)
        reader.start()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as source:
            for i in range(N):
                source.sendto(struct.pack("<Id", i, time.monotonic()), proxy.address)
                if i % 20 == 19:
                    time.sleep(0.002)
            reader.join()
        assert all_through(), dict(proxy.stats)
    sink.close()
    return got


def test_udp_faults_are_seeded_and_do_what_they_say():
    faults = Faults(drop=0.3, delay_ms=20.0, jitter_ms=5.0, duplicate=0.05, reorder=0.05,
                    seed=7)
    first = _run_udp(faults)
    numbers = [n for n, _ in first]
    # the same seed, the same faults (the order of packets in flight together varies)
    assert sorted(numbers) == sorted(n for n, _ in _run_udp(faults))
    assert sorted(numbers) != sorted(n for n, _ in _run_udp(
        Faults(**{**faults.__dict__, "seed": 8})))
    unique = set(numbers)
    assert 0.6 * N < len(unique) < 0.8 * N  # ~30 % lost (binomial: 4 sigma either side)
    assert len(numbers) > len(unique)  # duplicates
    assert any(b < a for a, b in itertools.pairwise(numbers))  # reordered
    assert min(delay for _, delay in first) >= 0.020  # never earlier than the delay
    clean = [n for n, _ in _run_udp(Faults())]
    assert clean == list(range(N))


def test_tcp_faults_apply_per_chunk_and_the_stream_carries_on():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    faults = Faults(duplicate=0.2, seed=3)
    with FaultProxy("tcp", listen=("127.0.0.1", _port()), forward=server.getsockname(),
                    faults=faults) as proxy:
        client = socket.create_connection(proxy.address, timeout=5)
        upstream, _ = server.accept()
        upstream.settimeout(1.0)
        for i in range(200):
            client.sendall(struct.pack("<I", i))
            time.sleep(0.001)
        data, values = b"", []
        deadline = time.monotonic() + 30.0  # read until every number is through
        while set(values) != set(range(200)) and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                data += upstream.recv(65536)
            values = [struct.unpack_from("<I", data, k)[0]
                      for k in range(0, len(data) // 4 * 4, 4)]
        assert set(values) == set(range(200)) and len(values) > 200
        client.close()
        upstream.close()
        assert proxy.stats["listen->forward duplicated"] > 0
    server.close()


@pytest.mark.integration
def test_the_sitl_through_a_lossy_delayed_udp_link_and_a_garbled_tcp_link(start_sitl):
    sitl = start_sitl("--speedup", "2")
    p = sitl.ports
    lossy = Faults(drop=0.3, delay_ms=50.0, jitter_ms=20.0, duplicate=0.05, reorder=0.05,
                   seed=11)
    # the SITL sends to gcs_remote: the proxy takes that port, the GCS listens behind it
    gcs_port = _port()
    with FaultProxy("udp", listen=("127.0.0.1", p.gcs_remote),
                    forward=("127.0.0.1", gcs_port), faults=lossy) as udp, \
            FaultProxy("tcp", listen=("127.0.0.1", _port()), forward=("127.0.0.1", p.tcp),
                       faults=Faults(drop=0.05, duplicate=0.1, reorder=0.1, seed=12)) as tcp, \
            MavPeer.udp(bind_port=gcs_port, sitl_port=udp.reply_address[1]) as gcs, \
            MavPeer.tcp(tcp.address[1], system_id=250) as other:
        for peer in (gcs, other):
            peer.heartbeat()
            peer.heartbeat_of_autopilot(timeout_s=30)
            for _ in range(20):  # requests get lost: ask until answered
                since = peer.mark()
                peer.param_read("MIS_TAKEOFF_ALT")
                try:
                    assert peer.wait_param("MIS_TAKEOFF_ALT", since=since,
                                           timeout_s=1.0).param_value == pytest.approx(1.5)
                    break
                except AssertionError:
                    continue
            else:
                raise AssertionError("never answered through the proxy")
        assert udp.stats["listen->forward dropped"] > 0
    assert sitl.alive
