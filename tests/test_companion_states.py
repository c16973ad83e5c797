"""The states the companion re-sends for the GCS (its phase, the protocol's state): the
companion's link (``companion.vehicle_link.VehicleLink``) on a real UDP socket on
loopback, its datagrams read by the GCS's own model (``gcs.vehicle_state``).

A lost change is shown by the next periodic sending (and by the last one, at closing); a
new flight's start stops the last flight's states. Waits are on what arrived (with a
wall-clock deadline), never a sleep.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from companion.connection import Connection
from companion.run_log import RunLog
from companion.vehicle_link import VehicleLink
from gcs.vehicle_state import VehicleState
from missions.frames import DEFAULT_ORIGIN
from missions.wire import companion_gcs as wire

M = mavlink2
DEADLINE_S = 10.0  # wall: a loaded machine's pump; it takes ~STATE_PERIOD_S unloaded


class _Gcs:
    """A UDP socket where the companion's link sends; what arrives, parsed, kept."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = M.MAVLink(None)
        self.state = VehicleState(DEFAULT_ORIGIN, system_id=1)  # the companion's system

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def receive(self, *, lose: bool = False) -> list[mavlink2.MAVLink_message]:
        """What has arrived; given to the GCS's model unless ``lose``."""
        got = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            got += self.parser.parse_buffer(data) or []
        if not lose:
            for msg in got:
                self.state.handle(msg)
        return got


def _pump_until(link: VehicleLink, gcs: _Gcs,
                done: Callable[[list[mavlink2.MAVLink_message]], bool]
                ) -> list[mavlink2.MAVLink_message]:
    seen: list[mavlink2.MAVLink_message] = []
    deadline = time.monotonic() + DEADLINE_S
    while not done(seen):
        assert time.monotonic() < deadline, [m.get_type() for m in seen]
        link.pump(timeout_s=0.02)
        seen += gcs.receive()
    return seen


def _states(seen: list[mavlink2.MAVLink_message]) -> list[str]:
    return [m.get_type() + ":" + wire.text_of(m.name) for m in seen
            if m.get_type() == "NAMED_VALUE_INT"]


def test_a_lost_change_is_shown_by_the_next_sending(tmp_path: Path) -> None:
    gcs = _Gcs()
    link = VehicleLink(Connection(f"udpout://127.0.0.1:{gcs.port}"),
                       RunLog.create(tmp_path, "states"), timeout_s=5.0)
    try:
        link.tell_phase("touchdown", 9_000)
        link.tell_protocol("LAND", 9_000)
        _pump_until(link, gcs, lambda _: gcs.state.snapshot().companion_phase == "touchdown")
        link.tell_phase("landed", 9_700)
        link.tell_protocol("LANDED", 9_700)
        lost = gcs.receive(lose=True)  # the link drops the change
        decoded = [got for m in lost for got in wire.Decoder().feed(m)]
        assert decoded == [wire.PhaseState(9_700, "landed"), wire.ProtocolState(9_700, "LANDED")]
        assert gcs.state.snapshot().companion_phase == "touchdown"
        seen = _pump_until(link, gcs, lambda _: gcs.state.snapshot().companion_phase ==
                           "landed" and gcs.state.snapshot().companion_protocol == "LANDED")
        assert "NAMED_VALUE_INT:phase" in _states(seen)
        # A new flight: the last one's states are sent no more (two heartbeats: at least
        # one second, two periods, of silence).
        link.forget_states()
        gcs.receive()
        seen = _pump_until(link, gcs, lambda seen: sum(m.get_type() == "HEARTBEAT"
                                                       for m in seen) >= 2)
        assert _states(seen) == []
        # The next flight's end is the process's: its last change lost, closing sends it.
        link.tell_phase("takeoff", 30_000)
        gcs.receive()
        link.tell_phase("touchdown", 40_000)
        gcs.receive(lose=True)
        assert gcs.state.snapshot().companion_phase == "takeoff"
        link.close()
        gcs.receive()
        assert gcs.state.snapshot().companion_phase == "touchdown"
    finally:
        link.run.close()
        link.conn.close()
        gcs.sock.close()
