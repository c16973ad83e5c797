"""Mission upload and download over the MAVLink mission protocol (client side, _INT).

Upload: MISSION_COUNT -> the vehicle asks for each item (MISSION_REQUEST_INT, or the
older MISSION_REQUEST) -> MISSION_ITEM_INT -> MISSION_ACK, whose type is the answer.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per item ->
MISSION_ITEM_INT -> our MISSION_ACK. The protocol's timeouts: 1.5 s without an answer
re-sends the last message, 5 times, then the transfer fails with "timeout".

The state machine runs in the link thread (``handle`` for each message, ``tick`` for
timers), so that each request is answered at once, whatever the vehicle's speed-up.
ArduPilot keeps home at seq 0: for it, uploads send a home item first and downloads
drop it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

from gcs.modes import AUTOPILOT_ARDUPILOT
from missions.frames import GeodeticOrigin
from missions.mission import (
    RELATIVE_ALT_FRAMES,
    Command,
    Frame,
    Mission,
    MissionError,
    MissionItem,
    WireItem,
)
from missions.mission_io import validate_mission

M = mavlink2
MISSION_TYPE = M.MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class UploadEnvelope:
    """What the GCS sends to a vehicle at all, whatever a plan file says about itself
    (a file's own ``axis_speed_limit_m_s`` is the file's claim, not a limit). Lab
    scale, as the SITL's defaults: the paper's 0.5 m/s axis limit, the SITL's geofence
    (GF_MAX_HOR_DIST 100 m, GF_MAX_VER_DIST 30 m) and mission size (500 items)."""

    max_speed_m_s: float = 0.5
    max_distance_m: float = 100.0  # horizontal, from the planned home (else item 0)
    max_height_m: float = 30.0  # above the planned home
    max_depth_m: float = 30.0  # below it (a landing pad lower than the take-off)
    max_items: int = 500

    def check(self, mission: Mission) -> None:
        """MissionError naming the item unless the mission fits."""
        validate_mission(mission, max_speed_m_s=self.max_speed_m_s)
        if len(mission.items) > self.max_items:
            raise MissionError(f"{len(mission.items)} items > {self.max_items}")
        origin = _reference(mission)
        if origin is None:
            return
        for index, item in enumerate(mission.items):
            if not (item.has_position and item.is_global) or (item.x, item.y) == (0.0, 0.0):
                continue  # no position, or QGC's "here"
            relative = item.frame in RELATIVE_ALT_FRAMES
            if relative or mission.planned_home is not None:  # else: AMSL, no home to compare
                height = item.z if relative else item.z - origin.alt_m
                if not -self.max_depth_m <= height <= self.max_height_m:
                    raise MissionError(f"item {index}: {height:.4g} m above home outside "
                                       f"[-{self.max_depth_m:g}, {self.max_height_m:g}] m",
                                       field="z")
            east, north, _ = origin.geodetic_to_enu(item.x, item.y, origin.alt_m)
            distance = math.hypot(east, north)
            if not distance <= self.max_distance_m:
                raise MissionError(f"item {index}: {distance:.0f} m from home > "
                                   f"{self.max_distance_m:g} m", field="x")


def _reference(mission: Mission) -> GeodeticOrigin | None:
    if mission.planned_home is not None:
        return GeodeticOrigin(*mission.planned_home)
    for item in mission.items:
        if item.is_global and item.has_position and (item.x, item.y) != (0.0, 0.0):
            # the first item's horizontal position; heights relative to home as flown
            return GeodeticOrigin(item.x, item.y, 0.0)
    return None


def ack_name(result: int) -> str:
    """MAV_MISSION_RESULT name of a MISSION_ACK type ("MAV_MISSION_ACCEPTED", ...)."""
    entry = M.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


@dataclass(frozen=True)
class TransferStatus:
    kind: str = ""  # "upload" or "download"
    state: str = "idle"  # "idle", "running", "done", "failed"
    done: int = 0
    total: int = 0
    result: str = ""  # MISSION_ACK name, or "timeout", "link down"
    mission: Mission | None = None  # the mission uploaded, or downloaded
    finished_wall_s: float | None = None

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else (1.0 if self.state == "done" else 0.0)

    @property
    def running(self) -> bool:
        return self.state == "running"


class MissionClient:
    """One transfer at a time with the autopilot ``target`` (system, component)."""

    def __init__(self, send: Callable[[mavlink2.MAVLink_message], bool], *,
                 target: tuple[int, int] = (1, 1), timeout_s: float = 1.5,
                 retries: int = 5, envelope: UploadEnvelope = UploadEnvelope()) -> None:
        self._send = send
        self.envelope = envelope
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
        self._generation = 0
        self.on_change: Callable[[TransferStatus], None] | None = None

    @property
    def status(self) -> TransferStatus:
        with self._lock:
            return self._status

    def wait(self, *, timeout_s: float = 30.0) -> TransferStatus:
        """Block until the running transfer ends (for scripts and tests)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self._status.running and time.monotonic() < deadline:
                self._changed.wait(max(0.0, deadline - time.monotonic()))
            return self._status

    # --- starting -------------------------------------------------------------------

    def upload(self, mission: Mission) -> bool:
        """Start uploading ``mission``; False if a transfer is already running,
        MissionError (nothing sent) unless it fits the fixed ``envelope``."""
        self.envelope.check(mission)
        wire = mission.to_wire(MISSION_TYPE)
        if self.autopilot == AUTOPILOT_ARDUPILOT:
            wire = self._with_ardupilot_home(mission, wire)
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

    def _with_ardupilot_home(self, mission: Mission, wire: list[WireItem]) -> list[WireItem]:
        lat, lon, alt = mission.planned_home or (0.0, 0.0, 0.0)
        home = MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL, x=lat, y=lon, z=alt,
                           param4=0.0).to_wire(0, mission_type=MISSION_TYPE)
        shifted = [w._replace(seq=w.seq + 1, current=0) for w in wire]
        return [home._replace(current=1), *shifted]

    # --- the state machine (link thread) ---------------------------------------------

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
        if src != self.target or kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                              "MISSION_ACK", "MISSION_COUNT",
                                              "MISSION_ITEM_INT"):
            return
        if getattr(msg, "mission_type", MISSION_TYPE) != MISSION_TYPE:
            return
        with self._lock:
            if not self._status.running:
                return
            if self._status.kind == "upload":
                self._upload_step(msg)
            else:
                self._download_step(msg)

    def _upload_step(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self._wire):
                return  # the vehicle's own error; its ACK follows
            w = self._wire[msg.seq]
            self._transmit(M.MAVLink_mission_item_int_message(
                *self.target, w.seq, w.frame, w.command, w.current, w.autocontinue, w.param1,
                w.param2, w.param3, w.param4, w.x, w.y, w.z, MISSION_TYPE))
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
            self._received[msg.seq] = WireItem(
                msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type)
            self._set(replace(self._status, done=len(self._received)))
            if len(self._received) < self._status.total:
                self._request(len(self._received))
                return
            self._send(M.MAVLink_mission_ack_message(*self.target, M.MAV_MISSION_ACCEPTED,
                                                     MISSION_TYPE))
            wire = [self._received[i] for i in range(self._status.total)]
            if self.autopilot == AUTOPILOT_ARDUPILOT and wire:
                wire = [w._replace(seq=w.seq - 1) for w in wire[1:]]
            self._finish("done", ack_name(M.MAV_MISSION_ACCEPTED),
                         mission=Mission.from_wire(wire))
        elif kind == "MISSION_ACK":
            self._finish("failed", ack_name(msg.type))

    def _request(self, seq: int) -> None:
        self._transmit(M.MAVLink_mission_request_int_message(*self.target, seq, MISSION_TYPE))
