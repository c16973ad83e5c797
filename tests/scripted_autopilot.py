"""A scripted autopilot peer for companion tests: speaks ArduPilot's (or PX4's) MAVLink.

It is not a simulator: it answers the protocol the way the real autopilot does (its
heartbeat, Copter mode numbers, command acks, parameters, a mission download with home
at seq 0 and frame 3 items) and records what the companion sends, so that tests can
check the companion's dialect handling without an ArduPilot build on the machine.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from missions.mission import WireItem

M = mavlink2


@dataclass
class ScriptedAutopilot:
    companion_port: int
    autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    params: dict[str, float] = field(default_factory=lambda: {
        "MOT_THST_HOVER": 0.35, "GUID_OPTIONS": 8.0, "MPC_THR_HOVER": 0.35})
    mission: list[WireItem] = field(default_factory=list)
    home_at_seq0: bool = True
    custom_mode: int = 5  # LOITER
    armed: bool = False
    received: list[mavlink2.MAVLink_message] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> ScriptedAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        with contextlib.suppress(OSError):
            self.sock.sendto(buf, ("127.0.0.1", self.companion_port))

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000)

    def _telemetry(self) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.autopilot, base,
                                               self.custom_mode, M.MAV_STATE_STANDBY, 3))
        health = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK
        self._send(M.MAVLink_sys_status_message(health, health, health, 0, 16000, 0, 90, 0, 0,
                                                0, 0, 0, 0))
        self._send(M.MAVLink_home_position_message(473977420, 85455940, 488000, 0, 0, 0,
                                                   [1, 0, 0, 0], 0, 0, 0, 0))
        self._send(M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_ON_GROUND))

    def _run(self) -> None:
        next_slow = 0.0
        next_fast = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_slow:
                next_slow = now + 0.5
                self._telemetry()
            if now >= next_fast:
                next_fast = now + 0.02
                self._send(M.MAVLink_local_position_ned_message(self._boot_ms(), 0, 0, 0, 0, 0,
                                                                0))
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    self.received.append(msg)
                    self._answer(msg)

    def _ack(self, msg: mavlink2.MAVLink_message, result: int = M.MAV_RESULT_ACCEPTED) -> None:
        self._send(M.MAVLink_command_ack_message(msg.command, result, 0, 0,
                                                 msg.get_srcSystem(), msg.get_srcComponent()))

    def _answer(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.command == M.MAV_CMD_DO_SET_MODE:
                if self.autopilot == M.MAV_AUTOPILOT_PX4:  # main << 16 | sub << 24
                    self.custom_mode = int(msg.param2) << 16 | int(msg.param3) << 24
                else:  # ArduPilot: the Copter mode number
                    self.custom_mode = int(msg.param2)
            elif msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1.0
            self._ack(msg)
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            name = name.split("\x00")[0]
            if name in self.params:
                self._send(M.MAVLink_param_value_message(
                    name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
                    len(self.params), list(self.params).index(name)))
        elif kind == "MISSION_REQUEST_LIST":
            self._send(M.MAVLink_mission_count_message(255, 190, len(self._items()), 0))
        elif kind == "MISSION_REQUEST_INT":
            items = self._items()
            if 0 <= msg.seq < len(items):
                w = items[msg.seq]
                self._send(M.MAVLink_mission_item_int_message(255, 190, *w))

    def _items(self) -> list[WireItem]:
        """What ArduPilot returns: home first, then the items, frame 6 reported as 3 and
        DO_* items (frame 2 uploaded) with frame 0, as ArduCopter 4.7 answers."""
        def frame(w: WireItem) -> int:
            if w.frame == 6:
                return 3
            return 0 if w.frame == 2 and self.home_at_seq0 else w.frame
        items = [w._replace(seq=w.seq + int(self.home_at_seq0), frame=frame(w))
                 for w in self.mission]
        if self.home_at_seq0:
            home = WireItem(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
                            473977420, 85455940, 488.0, 0)
            items.insert(0, home)
        return items

    def sent(self, kind: str) -> list[mavlink2.MAVLink_message]:
        return [m for m in list(self.received) if m.get_type() == kind]
