"""The companion's MAVLink link to the autopilot: what it hears, and how it asks.

``VehicleLink`` keeps the latest of what the autopilot says (``VehicleView``), detects
PX4 or ArduPilot from the heartbeat, answers commands addressed to component 191, and
provides the waits and requests (command with retries, parameter read, mission
download) that the companion's sequence (``companion.app``) is written with.

``VehicleClock`` maps the companion's monotonic clock to the vehicle's time from TIMESYNC
round trips (the autopilot answers with its time since boot, simulated time in the
SITL, so the mapping holds at any ``--speedup``): the pilot core's ``now_s``, against
which a state's age is measured. An autopilot that does not answer TIMESYNC gets the
same mapping from the telemetry's own stamps (then only staleness, not a constant
latency, can be seen).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import ArduPilot
from companion.connection import COMPANION_COMPONENT_ID, Connection
from companion.controller import VehicleState
from companion.dialect import Dialect, Px4
from companion.estimates import GPS_FIX_NAMES
from companion.pilot import VehicleStatus
from companion.rangefinder import downward_range_m, fresh_range_m
from companion.run_log import RunLog
from missions.frames import (
    GeodeticOrigin,
    local_origin_from_home,
    ned_to_enu,
    quat_ned_frd_to_enu_flu,
)
from missions.mission import Mission
from missions.wire import companion_gcs as gcs
from missions.wire.mission_client import MissionClient
from missions.wire.modes import ModeCommand

M = mavlink2
# What the position the law flies on is estimated from (SYS_STATUS bits), by name, and
# the estimator itself: the AHRS bit is ArduPilot's ahrs.healthy() (the EKF's own
# innovation checks) and PX4's health report for its local position estimate (in older
# versions; the attitude estimate in the main we test, whose local position estimate is
# on the XY position control bit, which ArduPilot reports healthy while it controls
# position): the autopilot saying its estimate is bad, which no clearance margin declared
# for a healthy one covers.
ESTIMATE_SENSORS = (
    ("GPS", M.MAV_SYS_STATUS_SENSOR_GPS), ("accelerometer", M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
    ("gyro", M.MAV_SYS_STATUS_SENSOR_3D_GYRO), ("magnetometer", M.MAV_SYS_STATUS_SENSOR_3D_MAG),
    ("barometer", M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
    ("estimator (AHRS)", M.MAV_SYS_STATUS_AHRS),
    ("position estimate (XY position control)", M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL))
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


class LinkLostError(CompanionError):
    """The autopilot went silent or rebooted: whatever was under way is void."""


LINK_LOST_S = 3.0  # wall seconds without a message from the autopilot
# Tries of each request/answer exchange (a parameter, an item, a command) before giving
# up: at 30 % loss each way one exchange in two fails, and 3 tries failed one step in 8.
LINK_TRIES = 10
MISSION_TIMEOUT_S = 0.5  # wall seconds without an answer before a mission message is re-sent
REBOOT_BACK_S = 1.0  # vehicle time going back this much: the autopilot rebooted


def hold_mode(dialect: Dialect) -> ModeCommand:
    """The autopilot's position hold: PX4 AUTO.LOITER, ArduPilot LOITER."""
    return dialect.hold_mode()


def mode_matches(dialect: Dialect, heartbeat: mavlink2.MAVLink_heartbeat_message | None,
                 mode: ModeCommand) -> bool:
    """The heartbeat shows the mode that ``mode`` asks for."""
    return dialect.shows(heartbeat, mode)


class VehicleClock:
    """The companion's monotonic clock mapped to vehicle time.

    Samples are (wall time, vehicle time, round trip). A line is fitted over the last
    ``window_s``, each sample weighted by its round trip (a delayed answer says little
    about when it was stamped): its slope is the vehicle clock's rate (the SITL's
    simulated time runs ``--speedup`` times faster, and slower when it cannot keep up).
    A sample off the line by more than its round trip allows and ``jump_s`` restarts the
    fit (the SITL rebased its clock); one going back by ``REBOOT_BACK_S``: a reboot.
    """

    def __init__(self, window_s: float = 2.0, min_span_s: float = 0.5, *,
                 jump_s: float = 0.1, min_interval_s: float = 0.0) -> None:
        self.window_s = window_s
        self.min_span_s = min_span_s
        self.jump_s = jump_s
        self.min_interval_s = min_interval_s  # fewer samples: the fit stays cheap
        self.samples: deque[tuple[float, float, float]] = deque()
        self._fit: tuple[float, float, float] | None = None  # (wall0, vehicle at wall0, rate)

    def reset(self) -> None:
        self.samples.clear()
        self._fit = None

    def add(self, wall_s: float, vehicle_s: float, rtt_s: float = 0.0) -> None:
        if self.samples and vehicle_s < self.samples[-1][1] - REBOOT_BACK_S:
            self.reset()  # the vehicle's clock restarted
        if self.samples and wall_s - self.samples[-1][0] < self.min_interval_s:
            return
        predicted = self.now(wall_s)
        if predicted is not None and \
                abs(vehicle_s - predicted) > self._fit[2] * 0.5 * rtt_s + self.jump_s:
            self.reset()
        self.samples.append((wall_s, vehicle_s, rtt_s))
        while self.samples and self.samples[0][0] < wall_s - self.window_s:
            self.samples.popleft()
        if len(self.samples) >= 3 and \
                self.samples[-1][0] - self.samples[0][0] >= self.min_span_s:
            w = np.array([x[0] for x in self.samples])
            v = np.array([x[1] for x in self.samples])
            sigma = np.array([0.5 * x[2] + 0.0005 for x in self.samples])
            w0 = float(w[-1])
            rate, at_w0 = np.polyfit(w - w0, v, 1, w=1.0 / sigma)
            self._fit = (w0, float(at_w0), float(rate))

    @property
    def ready(self) -> bool:
        return self._fit is not None

    def one_way_s(self) -> float:
        """The link's one-way delay in vehicle seconds: half the median round trip of the
        samples in the window (0 until there are any), what a setpoint takes to arrive."""
        if not self.samples:
            return 0.0
        rate = self._fit[2] if self._fit is not None else 1.0
        return 0.5 * rate * float(np.median([x[2] for x in self.samples]))

    def now(self, wall_s: float) -> float | None:
        """Vehicle time at wall_s (None until the rate is known)."""
        if self._fit is None:
            return None
        w0, v0, rate = self._fit
        return v0 + rate * (wall_s - w0)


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
    range_m: float | None = None  # the downward rangefinder's last usable reading
    range_time_s: float | None = None  # its vehicle time
    gps_present: bool = False  # SYS_STATUS has said the GPS is there
    gps_fix_type: int | None = None  # GPS_RAW_INT's last fix_type (GPS_FIX_TYPE)

    @property
    def sensor_faults(self) -> tuple[str, ...]:
        """The estimate's sensors the autopilot reports failing (SYS_STATUS: present and
        enabled but not healthy, or a GPS that was there and is gone). PX4 SIH, on a
        loaded machine: baro and magnetometer unhealthy from 1.5 s after arming, the
        vehicle still on the pad, the GPS gone 6 s later, and EKF2's horizontal estimate
        drove the vehicle to 1.2 m/s true before the speed bound held it."""
        s = self.sys_status
        if s is None:
            return ()
        present, enabled = s.onboard_control_sensors_present, s.onboard_control_sensors_enabled
        health = s.onboard_control_sensors_health
        faults = [name for name, bit in ESTIMATE_SENSORS
                  if present & bit and enabled & bit and not health & bit]
        if self.gps_present and not present & M.MAV_SYS_STATUS_SENSOR_GPS:
            faults.append("GPS (gone)")
        return tuple(faults)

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
        # Mission transfers: each message of the exchange re-sent after 0.5 s, LINK_TRIES
        # times in all (a lossy link loses whole exchanges, not just one message).
        self.missions = MissionClient(self._send_ok, timeout_s=MISSION_TIMEOUT_S,
                                      retries=LINK_TRIES - 1)
        self.acks: dict[int, int] = {}
        self.clock = VehicleClock()  # from TIMESYNC
        # from the telemetry's stamps (fallback): one-way, so its jitter is allowed for
        self.telemetry_clock = VehicleClock(jump_s=0.5, min_interval_s=0.1)
        self.reboots = 0
        self.reordered_states = 0  # LOCAL_POSITION_NED older than the last one, dropped
        self.refused_ranges = 0  # downward DISTANCE_SENSOR readings out of their own range
        self.armed_at_s: float | None = None  # vehicle time the heartbeat first said armed
        # The GNSS fix the declared estimate needs (estimates.ESTIMATE_MIN_GPS_FIX): set
        # by the app from --estimate; 0 checks nothing.
        self.min_gps_fix = 0
        self._last_heartbeat_wall = 0.0
        self._last_timesync_wall = 0.0
        # The states the GCS shows: the flight's phase and the interruption protocol's
        # state (None: none yet). Each goes out at once when it changes and again every
        # gcs.STATE_PERIOD_S (``pump``): a change lost on the link is corrected by the next.
        self.gcs_phase: str | None = None
        self.gcs_protocol: str | None = None
        self._last_states_wall = 0.0
        self._timesync_period_s = 0.25

    def reset_view(self) -> None:
        """Forget what the autopilot said (it rebooted or the link dropped)."""
        self.view = VehicleView()
        self.params.clear()
        self.forget_states()  # the flight they were of is over
        self.clock.reset()
        self.telemetry_clock.reset()

    def now_s(self) -> float:
        """The companion's clock as vehicle time (the pilot core's ``now_s``)."""
        wall = time.monotonic()
        for clock in (self.clock, self.telemetry_clock):
            t = clock.now(wall)
            if t is not None:
                return t
        return self.vehicle_time_s

    def vehicle_status(self) -> VehicleStatus:
        beat = self.view.heartbeat
        if self.dialect is None or beat is None:
            return VehicleStatus(armed=False, in_companion_mode=False, mode="?")
        armed_at = self.armed_at_s
        ready = armed_at is not None and self.dialect.ready_to_fly(
            self.vehicle_time_s, armed_at, self.view.landed_state) and self.takeoff_done()
        fault = self.estimate_fault()
        return VehicleStatus(armed=self.view.armed,
                             in_companion_mode=self.dialect.is_offboard(beat),
                             mode=self.dialect.mode_name(beat), ready_to_fly=ready,
                             sensor_faults=self.view.sensor_faults + ((fault,) if fault else ()))

    def estimate_fault(self) -> str | None:
        """What the autopilot's own GNSS report says is worse than the declared estimate
        needs (None: nothing, or no GPS_RAW_INT heard: an autopilot without one is not
        held on it): an RTK fix lost in flight leaves an estimate metres off that the
        clearance rule counts centimetres for."""
        need, fix = self.min_gps_fix, self.view.gps_fix_type
        if need <= 0 or fix is None or fix >= need:
            return None
        return (f"the GNSS fix ({GPS_FIX_NAMES.get(fix, fix)}, the estimate declared needs "
                f"{GPS_FIX_NAMES.get(need, need)})")

    def takeoff_done(self) -> bool:
        """Where the dialect flies its own take-off first: the app sent it and the
        vehicle has climbed most of the way (the companion's own estimate against home);
        True for a dialect without one."""
        return True

    @property
    def link_alive(self) -> bool:
        return time.monotonic() - self.view.last_rx_wall_s < LINK_LOST_S

    # --- messaging ----------------------------------------------------------------------

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO, *,
            message: gcs.CompanionMessage | None = None, **data: object) -> None:
        """STATUSTEXT to the GCS (in chunks when longer than one), a log line and an
        event with the whole text. With ``message`` (``missions.wire.companion_gcs``), the
        GCS is told that typed message instead of the text."""
        log.info(text)
        if message is None:
            self.conn.statustext(text, severity)
        else:
            self.tell_gcs(message)
        self.run.event(self.vehicle_time_s, "status", text=text, **data)

    def tell_gcs(self, message: gcs.CompanionMessage) -> None:
        """A message of the companion -> GCS contract, encoded there."""
        for msg in message.encode():
            self.conn.send(msg)

    def tell_phase(self, phase: str, time_boot_ms: int) -> None:
        """The flight's phase changed: the GCS told now, and again until it changes."""
        self.gcs_phase = phase
        self.tell_gcs(gcs.PhaseState(time_boot_ms, phase))

    def tell_protocol(self, state: str, time_boot_ms: int) -> None:
        """The interruption protocol's state changed: told now, and again until it changes."""
        self.gcs_protocol = state
        self.tell_gcs(gcs.ProtocolState(time_boot_ms, state))

    def forget_states(self) -> None:
        """A new flight (or a new autopilot): the last one's states are not re-sent."""
        self.gcs_phase = None
        self.gcs_protocol = None

    def close(self) -> None:
        """The connection closed, the GCS's states sent a last time first (a flight's
        end is often the process's: the last change may have been lost a moment ago)."""
        self._send_states()
        self.conn.close()

    def _send_states(self) -> None:
        boot_ms = self.view.time_boot_ms
        if self.gcs_phase is not None:
            self.tell_gcs(gcs.PhaseState(boot_ms, self.gcs_phase))
        if self.gcs_protocol is not None:
            self.tell_gcs(gcs.ProtocolState(boot_ms, self.gcs_protocol))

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
        if now - self._last_states_wall >= gcs.STATE_PERIOD_S:
            self._last_states_wall = now
            self._send_states()
        if self.dialect is not None and \
                now - self._last_timesync_wall >= self._timesync_period_s:
            self._last_timesync_wall = now
            self.conn.send(M.MAVLink_timesync_message(0, time.monotonic_ns()))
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
                was_armed = self.view.armed
                self.view.heartbeat = msg
                self.view.last_rx_wall_s = time.monotonic()
                if self.view.armed and not was_armed:
                    self.armed_at_s = self.vehicle_time_s  # (a heartbeat's worth late, at most)
                elif not self.view.armed:
                    self.armed_at_s = None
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
            if msg.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS:
                self.view.gps_present = True
        elif kind == "EXTENDED_SYS_STATE":
            self.view.landed_state = msg.landed_state
        elif kind == "GPS_RAW_INT":
            self.view.gps_fix_type = int(msg.fix_type)
        elif kind == "DISTANCE_SENSOR":
            reading = downward_range_m(msg)
            if reading is None and msg.orientation == M.MAV_SENSOR_ROTATION_PITCH_270:
                self.refused_ranges += 1  # facing down, out of its own range: no height
            self.view.range_m = reading
            self.view.range_time_s = msg.time_boot_ms / 1000.0
        elif kind == "TIMESYNC":
            self._on_timesync(msg)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = msg.param_value
        elif kind.startswith("MISSION_"):
            self.missions.handle(msg)
        elif kind == "STATUSTEXT":
            self.run.event(self.vehicle_time_s, "autopilot_status", text=msg.text,
                           severity=msg.severity)

    def _send_ok(self, msg: mavlink2.MAVLink_message) -> bool:
        self.conn.send(msg)  # a link down is the watchdog's to report; retries go on
        return True

    def _on_timesync(self, msg: mavlink2.MAVLink_timesync_message) -> None:
        if msg.tc1 == 0:  # the autopilot's own request: not a time for us
            return
        now_ns = time.monotonic_ns()
        rtt_ns = now_ns - msg.ts1
        if not 0 <= rtt_ns < 5_000_000_000:
            return  # not an answer to one of ours
        mid_s = (msg.ts1 + 0.5 * rtt_ns) * 1e-9
        self.clock.add(mid_s, msg.tc1 * 1e-9, rtt_ns * 1e-9)

    def _on_local_position(self, msg: mavlink2.MAVLink_local_position_ned_message) -> None:
        pos = ned_to_enu(np.array([msg.x, msg.y, msg.z]))
        vel = ned_to_enu(np.array([msg.vx, msg.vy, msg.vz]))
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
            raise ValueError("non-finite local position")
        back_ms = self.view.time_boot_ms - msg.time_boot_ms
        if 0 < back_ms <= REBOOT_BACK_S * 1000:
            self.reordered_states += 1  # an older sample overtaken on the link: not news
            return
        if back_ms > REBOOT_BACK_S * 1000:
            self.reboots += 1  # the autopilot's clock restarted: it rebooted
            log.warning("vehicle time went back %.1f s: the autopilot rebooted",
                        (self.view.time_boot_ms - msg.time_boot_ms) / 1000)
            self.clock.reset()
            self.telemetry_clock.reset()
        self.view.time_boot_ms = msg.time_boot_ms
        self.telemetry_clock.add(time.monotonic(), msg.time_boot_ms / 1000.0)
        time_s = msg.time_boot_ms / 1000.0
        self.view.state = VehicleState(
            time_s, pos, vel, self.view.landed_state == M.MAV_LANDED_STATE_ON_GROUND,
            fresh_range_m(self.view.range_m, self.view.range_time_s, time_s))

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

    def command(self, command: int, *params: float, retries: int = LINK_TRIES) -> int:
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

    def read_param(self, name: str, *, attempts: int = LINK_TRIES) -> float | None:
        for _ in range(attempts):
            self.conn.send(M.MAVLink_param_request_read_message(
                self.conn.target_system, self.conn.target_component, name.encode(), -1))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and name not in self.params:
                self.pump()
            if name in self.params:
                return self.params[name]
        return None

    def read_params(self, names: list[str], *, timeout_s: float = 1.0) -> dict[str, float]:
        """Several parameters at once: every request sent, then one wait (those that did
        not come are left out)."""
        for name in names:
            self.conn.send(M.MAVLink_param_request_read_message(
                self.conn.target_system, self.conn.target_component, name.encode(), -1))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not all(n in self.params for n in names):
            self.pump()
        return {n: self.params[n] for n in names if n in self.params}

    def download_mission(self) -> Mission:
        """The autopilot's mission (``missions.wire.mission_client``, as the GCS's; the
        ArduPilot rules there too); CompanionError when the download fails."""
        assert self.dialect is not None
        client = self.missions
        client.target = (self.conn.target_system, self.conn.target_component)
        client.autopilot = self.dialect.autopilot
        client.download()
        while client.status.running:  # bounded: every step fails after its retries
            self.pump()
            client.tick()
        status = client.status
        if status.state != "done" or status.mission is None:
            if status.failed_at == "the count":
                raise CompanionError(f"no answer to the mission download ({status.result})")
            raise CompanionError(f"mission download failed at {status.failed_at}: "
                                 f"{status.result}")
        return status.mission

    def home(self) -> tuple[GeodeticOrigin, np.ndarray, float]:
        """World origin (of the local frame), home ENU and home altitude AMSL."""
        h = self.view.home
        assert h is not None
        home_enu = ned_to_enu(np.array([h.x, h.y, h.z]))
        origin = local_origin_from_home(h.latitude * 1e-7, h.longitude * 1e-7,
                                        h.altitude * 1e-3, home_enu)
        return origin, home_enu, h.altitude * 1e-3
