"""Ask the autopilot for the telemetry the ground station shows but it does not stream.

ArduCopter sends EXTENDED_SYS_STATE (the landed state) only when asked, so the station's
"landed" stayed "?" on it. Once an autopilot's HEARTBEAT is seen, each wanted message that
has not arrived within ``grace_s`` is asked for with MAV_CMD_SET_MESSAGE_INTERVAL, again
every ``grace_s`` up to ``tries`` times, until it arrives (PX4 and our SITL stream it: no
request is sent to them). Runs in the link thread (``handle`` and ``tick``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2

# message id -> interval (us): what the station's panels read and nothing streams by default
WANTED_INTERVALS_US: dict[int, float] = {
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000.0,
}


@dataclass
class _Want:
    interval_us: float
    requests: int = 0
    next_s: float = 0.0
    seen: bool = False


@dataclass
class StreamRequests:
    send: Callable[[mavlink2.MAVLink_message], bool]
    grace_s: float = 3.0
    tries: int = 5
    clock: Callable[[], float] = time.monotonic
    target: tuple[int, int] | None = None  # the autopilot, from its first HEARTBEAT
    wants: dict[int, _Want] = field(default_factory=lambda: {
        msg_id: _Want(interval) for msg_id, interval in WANTED_INTERVALS_US.items()})

    def handle(self, msg: mavlink2.MAVLink_message) -> None:
        if msg.get_type() == "HEARTBEAT":
            if self.target is None and msg.autopilot != M.MAV_AUTOPILOT_INVALID and \
                    msg.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:  # as VehicleState
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                for want in self.wants.values():
                    want.next_s = self.clock() + self.grace_s
            return
        want = self.wants.get(msg.get_msgId())
        if want is not None and self.target is not None and \
                msg.get_srcSystem() == self.target[0]:
            want.seen = True

    def tick(self) -> None:
        if self.target is None:
            return
        now = self.clock()
        for msg_id, want in self.wants.items():
            if want.seen or want.requests >= self.tries or now < want.next_s:
                continue
            want.requests += 1
            want.next_s = now + self.grace_s
            self.send(M.MAVLink_command_long_message(
                *self.target, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id),
                want.interval_us, 0.0, 0.0, 0.0, 0.0, 0.0))
