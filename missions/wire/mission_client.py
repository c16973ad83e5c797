"""The client side of the MAVLink mission protocol (_INT): upload, download, clear.

Upload: MISSION_COUNT -> the vehicle asks for each item (MISSION_REQUEST_INT, or the
older MISSION_REQUEST) -> MISSION_ITEM_INT -> MISSION_ACK, whose type is the answer.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per item ->
MISSION_ITEM_INT -> our MISSION_ACK. Clear: MISSION_CLEAR_ALL -> MISSION_ACK.
Without an answer within ``timeout_s`` the last message is sent again, ``retries`` times,
then the transfer fails with "timeout" (the protocol's defaults: 1.5 s, 5 times).

A state machine, not a loop: the owner feeds it every message (``handle``) and calls
``tick`` for the timers, from whatever loop it runs (the GCS's link thread, the
companion's pump), so that each request is answered at once whatever the vehicle's
speed-up. ArduPilot's home at seq 0 and its frames: ``missions.wire.ardupilot_mission``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

from missions.mission import Mission, MissionError, WireItem
from missions.wire import ardupilot_mission
from missions.wire.constants import AUTOPILOT_ARDUPILOT
from missions.wire.items import item_int_message, wire_item

M = mavlink2
MISSION_TYPE = M.MAV_MISSION_TYPE_MISSION
_PROTOCOL = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
             "MISSION_ITEM_INT")


def ack_name(result: int) -> str:
    """MAV_MISSION_RESULT name of a MISSION_ACK type ("MAV_MISSION_ACCEPTED", ...)."""
    entry = M.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


@dataclass(frozen=True)
class TransferStatus:
    kind: str = ""  # "upload", "download" or "clear"
    state: str = "idle"  # "idle", "running", "done", "failed"
    done: int = 0
    total: int = 0
    result: str = ""  # MISSION_ACK name, or "timeout", "link down", "empty"
    mission: Mission | None = None  # the mission uploaded, or downloaded
    finished_wall_s: float | None = None

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else (1.0 if self.state == "done" else 0.0)

    @property
    def running(self) -> bool:
        return self.state == "running"

    @property
    def failed_at(self) -> str:
        """Where a failed transfer stopped, for messages ("the count", "item 3")."""
        if self.kind == "download" and not self.total:
            return "the count"
        return f"item {self.done}" if self.total else "the start"


class MissionClient:
    """One transfer at a time with the autopilot ``target`` (system, component).

    ``send(msg) -> bool`` (False: the link is down). ``autopilot`` (MAV_AUTOPILOT) is
    learned from the target's HEARTBEAT given to ``handle``, or set by the owner.
    """

    def __init__(self, send: Callable[[mavlink2.MAVLink_message], bool], *,
                 target: tuple[int, int] = (1, 1), timeout_s: float = 1.5,
                 retries: int = 5) -> None:
        self._send = send
        self.target = target
        self.timeout_s = timeout_s
        self.retries = retries
        self.autopilot: int | None = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._status = TransferStatus()
        self._wire: list[WireItem] = []
        self._received: dict[int, WireItem] = {}
        self._last_sent: mavlink2.MAVLink_message | None = None
        self._deadline = 0.0
        self._tries = 0
        self.on_change: Callable[[TransferStatus], None] | None = None

    @property
    def status(self) -> TransferStatus:
        with self._lock:
            return self._status

    def wait(self, *, timeout_s: float = 30.0) -> TransferStatus:
        """Block until the running transfer ends (another thread feeds the messages)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self._status.running and time.monotonic() < deadline:
                self._changed.wait(max(0.0, deadline - time.monotonic()))
            return self._status

    # --- starting -------------------------------------------------------------------

    def upload(self, mission: Mission) -> bool:
        """Start uploading ``mission``; False if a transfer is already running.
        MissionError (nothing sent) when an item cannot be put on the wire."""
        wire = mission.to_wire(MISSION_TYPE)
        if self.autopilot == AUTOPILOT_ARDUPILOT:
            wire = ardupilot_mission.items_to_upload(mission, wire)
        with self._lock:
            if self._status.running:
                return False
            self._wire = wire
            self._set(TransferStatus("upload", "running", 0, len(wire), mission=mission))
            self._transmit(M.MAVLink_mission_count_message(*self.target, len(wire),
                                                           MISSION_TYPE))
        return True

    def download(self) -> bool:
        """Start downloading the vehicle's mission; False if a transfer is running."""
        with self._lock:
            if self._status.running:
                return False
            self._received = {}
            self._set(TransferStatus("download", "running"))
            self._transmit(M.MAVLink_mission_request_list_message(*self.target, MISSION_TYPE))
        return True

    def clear(self) -> bool:
        """Start clearing the vehicle's mission; False if a transfer is running."""
        with self._lock:
            if self._status.running:
                return False
            self._set(TransferStatus("clear", "running"))
            self._transmit(M.MAVLink_mission_clear_all_message(*self.target, MISSION_TYPE))
        return True

    # --- the state machine (the owner's loop) ----------------------------------------

    def _set(self, status: TransferStatus) -> None:
        """With the lock held."""
        self._status = status
        self._changed.notify_all()
        if self.on_change is not None:
            self.on_change(status)

    def _transmit(self, msg: mavlink2.MAVLink_message, *, fresh: bool = True) -> None:
        """With the lock held: send, and arm the retry timer."""
        if fresh:
            self._tries = 0
        self._last_sent = msg
        self._deadline = time.monotonic() + self.timeout_s
        if not self._send(msg):
            self._finish("failed", "link down")

    def _finish(self, state: str, result: str, **changes: object) -> None:
        self._set(replace(self._status, state=state, result=result,
                          finished_wall_s=time.time(), **changes))
        self._last_sent = None

    def tick(self) -> None:
        """Re-send what went unanswered for ``timeout_s``; fail after ``retries``."""
        with self._lock:
            if not self._status.running or self._last_sent is None:
                return
            if time.monotonic() < self._deadline:
                return
            self._tries += 1
            if self._tries > self.retries:
                self._finish("failed", "timeout")
                return
            self._transmit(self._last_sent, fresh=False)

    def handle(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and src == self.target:
            self.autopilot = msg.autopilot
            return
        if src != self.target or kind not in _PROTOCOL:
            return
        if getattr(msg, "mission_type", MISSION_TYPE) != MISSION_TYPE:
            return
        with self._lock:
            if not self._status.running:
                return
            if self._status.kind == "upload":
                self._upload_step(msg)
            elif self._status.kind == "download":
                self._download_step(msg)
            elif kind == "MISSION_ACK":
                accepted = msg.type == M.MAV_MISSION_ACCEPTED
                self._finish("done" if accepted else "failed", ack_name(msg.type))

    def _upload_step(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self._wire):
                return  # the vehicle's own error; its ACK follows
            self._transmit(item_int_message(self._wire[msg.seq], *self.target,
                                            mission_type=MISSION_TYPE))
            self._set(replace(self._status, done=max(self._status.done, msg.seq)))
        elif kind == "MISSION_ACK":
            accepted = msg.type == M.MAV_MISSION_ACCEPTED
            self._finish("done" if accepted else "failed", ack_name(msg.type),
                         done=len(self._wire) if accepted else self._status.done)

    def _download_step(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and not self._status.total and not self._received:
            self._set(replace(self._status, total=msg.count))
            if msg.count == 0:
                self._finish("done", "empty", mission=Mission())
                return
            self._request(0)
        elif kind == "MISSION_ITEM_INT" and self._status.total:
            expected = len(self._received)
            if msg.seq != expected:
                return  # a duplicate or a stale answer; the timer re-asks
            self._received[msg.seq] = wire_item(msg)
            self._set(replace(self._status, done=len(self._received)))
            if len(self._received) < self._status.total:
                self._request(len(self._received))
                return
            self._send(M.MAVLink_mission_ack_message(*self.target, M.MAV_MISSION_ACCEPTED,
                                                     MISSION_TYPE))
            wire = [self._received[i] for i in range(self._status.total)]
            if self.autopilot == AUTOPILOT_ARDUPILOT:
                wire = ardupilot_mission.items_flown(wire)
            try:
                mission = Mission.from_wire(wire)
            except (MissionError, ValueError) as exc:  # the vehicle's items, not ours
                self._finish("failed", f"item not readable: {exc}")
                return
            self._finish("done", ack_name(M.MAV_MISSION_ACCEPTED), mission=mission)
        elif kind == "MISSION_ACK":
            self._finish("failed", ack_name(msg.type))

    def _request(self, seq: int) -> None:
        self._transmit(M.MAVLink_mission_request_int_message(*self.target, seq, MISSION_TYPE))
