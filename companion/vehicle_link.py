"""The companion's MAVLink link to the autopilot: what it hears, and how it asks.

``VehicleLink`` keeps the latest of what the autopilot says (``VehicleView``), detects
PX4 or ArduPilot from the heartbeat, answers commands addressed to component 191, and
provides the waits and requests (command with retries, parameter read, mission
download) that the companion's sequence (``companion.app``) is written with.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import ArduPilot
from companion.connection import COMPANION_COMPONENT_ID, Connection
from companion.controller import VehicleState
from companion.dialect import Dialect, Px4
from companion.run_log import RunLog
from missions.frames import GeodeticOrigin, ned_to_enu, quat_ned_frd_to_enu_flu
from missions.mission import Mission, WireItem

M = mavlink2
log = logging.getLogger("companion")


def dialect_for(heartbeat: mavlink2.MAVLink_heartbeat_message) -> Dialect:
    """The dialect of the autopilot that sent this heartbeat."""
    if heartbeat.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilot()
    if heartbeat.autopilot == M.MAV_AUTOPILOT_PX4:
        return Px4()
    raise ValueError(f"autopilot type {heartbeat.autopilot} is neither PX4 (12) nor "
                     "ArduPilot (3)")


class CompanionError(RuntimeError):
    """A step of the sequence that cannot go on; the message says why."""


@dataclass
class VehicleView:
    """The latest of what the autopilot tells us."""

    heartbeat: mavlink2.MAVLink_heartbeat_message | None = None
    state: VehicleState | None = None
    q_wxyz: np.ndarray | None = None
    home: mavlink2.MAVLink_home_position_message | None = None
    sys_status: mavlink2.MAVLink_sys_status_message | None = None
    landed_state: int = 0
    time_boot_ms: int = 0
    last_rx_wall_s: float = 0.0

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def healthy(self) -> tuple[bool, str]:
        s = self.sys_status
        if s is None:
            return False, "no SYS_STATUS yet"
        gps = M.MAV_SYS_STATUS_SENSOR_GPS
        if not (s.onboard_control_sensors_present & gps and
                s.onboard_control_sensors_health & gps):
            return False, "GPS not healthy"
        if not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK:
            return False, "pre-arm checks failing"
        if self.home is None:
            return False, "no home position"
        if self.state is None:
            return False, "no local position"
        return True, "ok"


class VehicleLink:
    """The companion's side of the MAVLink conversation with one autopilot.

    Receives and dispatches telemetry into a ``VehicleView``, detects the dialect,
    answers commands addressed to component 191 (``handle_command``), and offers the
    blocking helpers the sequence is written with: ``wait_for``, ``command``,
    ``read_param``, ``download_mission``. Every wait has a wall-clock timeout.
    """

    def __init__(self, conn: Connection, run: RunLog, *, timeout_s: float) -> None:
        self.conn = conn
        self.run = run
        self.timeout_s = timeout_s
        self.view = VehicleView()
        self.dialect: Dialect | None = None
        self.params: dict[str, float] = {}
        self.mission_wire: dict[int, WireItem] = {}
        self.mission_count: int | None = None
        self.acks: dict[int, int] = {}
        self.on_state: Callable[[VehicleState], None] | None = None
        self._last_heartbeat_wall = 0.0

    # --- messaging ----------------------------------------------------------------------

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO, **data: object) -> None:
        """STATUSTEXT to the GCS, a log line and an event."""
        log.info(text)
        self.conn.statustext(text, severity)
        self.run.event(self.vehicle_time_s, "status", text=text, **data)

    @property
    def vehicle_time_s(self) -> float:
        return self.view.time_boot_ms / 1000.0

    def pump(self, timeout_s: float = 0.05, *, max_messages: int = 200) -> None:
        """Receive and dispatch what has arrived (waiting up to timeout_s for the first).

        Everything queued is handled before returning, so that the state the control
        law sees is never older than the newest telemetry.
        """
        now = time.monotonic()
        if now - self._last_heartbeat_wall >= 1.0:
            self._last_heartbeat_wall = now
            self.conn.heartbeat()
        wait = timeout_s
        for _ in range(max_messages):
            msg = self.conn.recv(wait)
            if msg is None:
                return
            wait = 0.0
            try:
                self._dispatch(msg)
            except (ValueError, ArithmeticError) as exc:  # malformed content: count, go on
                self.conn.bad_messages += 1
                log.warning("ignored %s: %s", msg.get_type(), exc)

    def _from_autopilot(self, msg: mavlink2.MAVLink_message) -> bool:
        if self.dialect is None:
            return False
        return (msg.get_srcSystem(), msg.get_srcComponent()) == (
            self.conn.target_system, self.conn.target_component)

    def _dispatch(self, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if self.dialect is None and msg.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1 \
                    and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                self.dialect = dialect_for(msg)
                self.conn.set_target(msg.get_srcSystem(), msg.get_srcComponent())
            if self._from_autopilot(msg):
                self.view.heartbeat = msg
                self.view.last_rx_wall_s = time.monotonic()
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT") and \
                msg.target_component == COMPANION_COMPONENT_ID:
            self._on_command(msg)
            return
        if not self._from_autopilot(msg):
            return
        self.view.last_rx_wall_s = time.monotonic()
        if kind == "LOCAL_POSITION_NED":
            self._on_local_position(msg)
        elif kind == "ATTITUDE_QUATERNION":
            self.view.q_wxyz = quat_ned_frd_to_enu_flu(np.array([msg.q1, msg.q2, msg.q3,
                                                                 msg.q4]))
        elif kind == "HOME_POSITION":
            self.view.home = msg
        elif kind == "SYS_STATUS":
            self.view.sys_status = msg
        elif kind == "EXTENDED_SYS_STATE":
            self.view.landed_state = msg.landed_state
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = msg.param_value
        elif kind == "MISSION_COUNT":
            self.mission_count = msg.count
        elif kind == "MISSION_ITEM_INT":
            self.mission_wire[msg.seq] = WireItem(
                msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type)
        elif kind == "STATUSTEXT":
            self.run.event(self.vehicle_time_s, "autopilot_status", text=msg.text,
                           severity=msg.severity)

    def _on_local_position(self, msg: mavlink2.MAVLink_local_position_ned_message) -> None:
        pos = ned_to_enu(np.array([msg.x, msg.y, msg.z]))
        vel = ned_to_enu(np.array([msg.vx, msg.vy, msg.vz]))
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
            raise ValueError("non-finite local position")
        self.view.time_boot_ms = msg.time_boot_ms
        self.view.state = VehicleState(msg.time_boot_ms / 1000.0, pos, vel,
                                       self.view.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        if self.on_state is not None:
            self.on_state(self.view.state)

    def _on_command(self, msg: mavlink2.MAVLink_message) -> None:
        result = self.handle_command(msg)
        self.conn.send(M.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def handle_command(self, msg: mavlink2.MAVLink_message) -> int:
        """MAV_RESULT for a command addressed to us (override to support some)."""
        return M.MAV_RESULT_UNSUPPORTED

    # --- waiting helpers ------------------------------------------------------------------

    def wait_for(self, what: str, predicate: Callable[[], bool], timeout_s: float | None = None,
                 detail: Callable[[], str] | None = None) -> None:
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while not predicate():
            if time.monotonic() > deadline:
                extra = f" ({detail()})" if detail else ""
                raise CompanionError(f"timed out waiting for {what}{extra}")
            self.pump()

    def command(self, command: int, *params: float, retries: int = 3) -> int:
        """COMMAND_LONG to the autopilot; its MAV_RESULT (or -1 after the retries)."""
        values = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            self.acks.pop(command, None)
            self.conn.send(M.MAVLink_command_long_message(
                self.conn.target_system, self.conn.target_component, command, attempt, *values))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and command not in self.acks:
                self.pump()
            if command in self.acks:
                return self.acks[command]
        return -1

    def read_param(self, name: str) -> float | None:
        for _ in range(3):
            self.conn.send(M.MAVLink_param_request_read_message(
                self.conn.target_system, self.conn.target_component, name.encode(), -1))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and name not in self.params:
                self.pump()
            if name in self.params:
                return self.params[name]
        return None

    def download_mission(self) -> Mission:
        self.mission_count = None
        self.mission_wire.clear()
        for _ in range(3):
            self.conn.send(M.MAVLink_mission_request_list_message(
                self.conn.target_system, self.conn.target_component, 0))
            deadline = time.monotonic() + 1.5
            while time.monotonic() < deadline and self.mission_count is None:
                self.pump()
            if self.mission_count is not None:
                break
        if self.mission_count is None:
            raise CompanionError("no answer to the mission download")
        for seq in range(self.mission_count):
            for _ in range(5):
                self.conn.send(M.MAVLink_mission_request_int_message(
                    self.conn.target_system, self.conn.target_component, seq, 0))
                deadline = time.monotonic() + 0.5
                while time.monotonic() < deadline and seq not in self.mission_wire:
                    self.pump()
                if seq in self.mission_wire:
                    break
            else:
                raise CompanionError(f"mission item {seq} never arrived")
        self.conn.send(M.MAVLink_mission_ack_message(
            self.conn.target_system, self.conn.target_component, M.MAV_MISSION_ACCEPTED, 0))
        assert self.dialect is not None
        items = self.dialect.mission_items([self.mission_wire[s]
                                            for s in range(self.mission_count)])
        return Mission.from_wire(items)

    def home(self) -> tuple[GeodeticOrigin, np.ndarray, float]:
        """World origin (of the local frame), home ENU and home altitude AMSL."""
        h = self.view.home
        assert h is not None
        home_enu = ned_to_enu(np.array([h.x, h.y, h.z]))
        home_geo = GeodeticOrigin(h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3)
        lat, lon, alt = home_geo.enu_to_geodetic(-home_enu)  # the local origin, from home
        return GeodeticOrigin(lat, lon, alt), home_enu, home_geo.alt_m
