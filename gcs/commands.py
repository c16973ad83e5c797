"""Vehicle commands (COMMAND_LONG) and their answers (COMMAND_ACK), with retries.

Each command is sent to its target (the vehicle's autopilot, component 1, or its
companion, 191: ``GroundStation._target``), and
re-sent with ``confirmation`` + 1 after 1 s without an answer, 3 times in all (MAVSDK's
policy); the answer is the COMMAND_ACK result by name (MAV_RESULT_ACCEPTED, ..._DENIED)
or "timeout". MAV_RESULT_IN_PROGRESS keeps waiting. Runs in the link thread.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

from missions.wire.constants import AUTOPILOT_COMPONENT_ID, COMPANION_COMPONENT_ID

M = mavlink2
AUTOPILOT = (1, AUTOPILOT_COMPONENT_ID)  # our SITL's; the station targets the vehicle it heard
COMPANION = (1, COMPANION_COMPONENT_ID)


def result_name(result: int) -> str:
    entry = M.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


def command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


@dataclass(frozen=True)
class CommandResult:
    label: str  # what the operator asked for ("Arm", "Start inspection", ...)
    command: int
    target: tuple[int, int]
    state: str  # "waiting", "done", "failed"
    result: str  # MAV_RESULT name, or "timeout", "link down"
    sent_wall_s: float
    answered_wall_s: float | None = None

    @property
    def text(self) -> str:
        if self.state == "waiting":
            return f"{self.label}: waiting for {command_name(self.command)} ack"
        return f"{self.label}: {self.result}"


@dataclass
class _Pending:
    result: CommandResult
    params: tuple[float, ...]
    tries: int
    deadline: float


class CommandClient:
    def __init__(self, send: Callable[[mavlink2.MAVLink_message], bool], *,
                 timeout_s: float = 1.0, tries: int = 3) -> None:
        self._send = send
        self.timeout_s = timeout_s
        self.tries = tries
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._pending: dict[tuple[tuple[int, int], int], _Pending] = {}
        self.history: collections.deque[CommandResult] = collections.deque(maxlen=20)

    def send(self, label: str, command: int, *params: float,
             target: tuple[int, int] = AUTOPILOT) -> CommandResult:
        """Send a command now; its result arrives in ``history`` (and ``wait``)."""
        values = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
        result = CommandResult(label, command, target, "waiting", "", time.time())
        with self._lock:
            pending = _Pending(result, values, 1, time.monotonic() + self.timeout_s)
            self._pending[(target, command)] = pending
            self.history.append(result)
            self._transmit(pending)
        return result

    def wait(self, command: int, *, target: tuple[int, int] = AUTOPILOT,
             timeout_s: float = 10.0) -> CommandResult | None:
        """The newest finished result for this command (blocking until one is)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while (target, command) in self._pending and time.monotonic() < deadline:
                self._changed.wait(max(0.0, deadline - time.monotonic()))
            for r in reversed(self.history):
                if r.command == command and r.target == target:
                    return r
        return None

    def latest(self) -> CommandResult | None:
        with self._lock:
            return self.history[-1] if self.history else None

    def _transmit(self, pending: _Pending) -> None:
        r = pending.result
        ok = self._send(M.MAVLink_command_long_message(
            *r.target, r.command, pending.tries - 1, *pending.params))
        if not ok:
            self._finish(pending, "failed", "link down")

    def _finish(self, pending: _Pending, state: str, result: str) -> None:
        done = replace(pending.result, state=state, result=result, answered_wall_s=time.time())
        self._pending.pop((done.target, done.command), None)
        for i in range(len(self.history) - 1, -1, -1):
            if self.history[i] is pending.result:
                self.history[i] = done
                break
        self._changed.notify_all()

    def tick(self) -> None:
        now = time.monotonic()
        with self._lock:
            for pending in list(self._pending.values()):
                if now < pending.deadline:
                    continue
                if pending.tries >= self.tries:
                    self._finish(pending, "failed", "timeout")
                    continue
                pending.tries += 1
                pending.deadline = now + self.timeout_s
                self._transmit(pending)

    def handle(self, msg: mavlink2.MAVLink_message) -> None:
        if msg.get_type() != "COMMAND_ACK":
            return
        key = ((msg.get_srcSystem(), msg.get_srcComponent()), msg.command)
        with self._lock:
            pending = self._pending.get(key)
            if pending is None:
                return
            if msg.result == M.MAV_RESULT_IN_PROGRESS:
                pending.deadline = time.monotonic() + 5 * self.timeout_s
                return
            accepted = msg.result == M.MAV_RESULT_ACCEPTED
            self._finish(pending, "done" if accepted else "failed", result_name(msg.result))
