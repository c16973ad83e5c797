"""The ground station's model of the vehicle, fed by MAVLink messages from the link thread.

Every message goes through ``VehicleState.handle`` (any thread); the page reads a
consistent copy with ``snapshot()`` at its own fixed rate, so a fast ``--speedup`` only
makes the model change faster, never the page redraw more often.

What is listened to, and what it means here:

- HEARTBEAT from component 1 (the autopilot): mode (PX4 / ArduPilot names), armed, the
  heartbeat age; from component 191 (MAV_TYPE_ONBOARD_CONTROLLER): the companion is up.
- GLOBAL_POSITION_INT: the vehicle position, turned into world ENU through the scene's
  geodetic origin (so it is right for the SITL and for a real vehicle alike);
  ATTITUDE_QUATERNION (NED/FRD) its attitude; LOCAL_POSITION_NED is used only to learn
  where the autopilot's local frame sits in the world (for detections, below).
- SYS_STATUS / BATTERY_STATUS (battery), GPS_RAW_INT (fix, satellites), HOME_POSITION,
  EXTENDED_SYS_STATE (landed state), MISSION_CURRENT (active item).
- STATUSTEXT from anyone: the log.
- What the companion sends for the GCS (its phase, the interruption protocol's state,
  the tracking error, detections and their labels, captures) is defined, encoded and
  decoded in ``missions.wire.companion_gcs`` only: the phase is the last of its
  STATUSTEXT (once per change) and its periodic state (so a lost text is corrected
  within a period); a state out of its table is refused, counted, logged once; the
  tracking error makes the error plot and the reference trail (position + error); a
  detection's local NED position becomes world ENU through the local frame's origin
  learnt above; a capture's thumbnail is the camera frame nearest in time (see
  ``camera_feed``). A detection without a label is labelled ``obj<N>``.
"""

from __future__ import annotations

import collections
import contextlib
import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from missions.frames import GeodeticOrigin, ned_to_enu, quat_ned_frd_to_enu_flu
from missions.wire import companion_gcs as wire
from missions.wire.companion_gcs import text_of
from missions.wire.constants import AUTOPILOT_COMPONENT_ID as AUTOPILOT_COMPONENT
from missions.wire.constants import AUTOPILOT_PX4
from missions.wire.constants import COMPANION_COMPONENT_ID as COMPANION_COMPONENT
from missions.wire.constants import MODE_FLAG_SAFETY_ARMED as ARMED_FLAG
from missions.wire.modes import mode_name

M = mavlink2
LINK_TIMEOUT_S = 3.0  # no heartbeat for this long: the vehicle is lost (MAVSDK uses 3 s)
TRAIL_STEP_M = 0.02  # a new trail point once the vehicle moved this far
MAX_TRAIL_POINTS = 20_000
MAX_ERROR_ROWS = 6_000
MAX_LOG_LINES = 200
RESTART_BACKSTEP_S = 2.0  # time_boot_ms going back this far: the vehicle restarted

SEVERITY_NAMES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO",
                  "DEBUG")


@dataclass(frozen=True)
class LogLine:
    wall_s: float  # time.time()
    sim_s: float | None
    component: int
    severity: int
    text: str

    @property
    def severity_name(self) -> str:
        return SEVERITY_NAMES[self.severity] if 0 <= self.severity < 8 else str(self.severity)


@dataclass(frozen=True)
class Detection:
    ident: str  # "obj<N>"
    label: str
    position_enu: tuple[float, float, float] | None
    sim_s: float | None


@dataclass(frozen=True)
class Capture:
    index: int
    position_enu: tuple[float, float, float]
    sim_s: float
    success: bool
    file_url: str


@dataclass(frozen=True)
class StateView:
    """A consistent copy of the model at one instant (what the page draws)."""

    now_wall_s: float
    link_messages: int
    last_message_wall_s: float | None
    last_heartbeat_wall_s: float | None
    autopilot: int | None
    mode: str
    armed: bool
    system_status: int | None
    landed_state: int | None
    battery_v: float | None
    battery_pct: int | None
    battery_a: float | None
    gps_fix: int | None
    gps_sats: int | None
    gps_eph_m: float | None
    position_enu: tuple[float, float, float] | None
    q_wxyz: tuple[float, float, float, float] | None
    home_enu: tuple[float, float, float] | None
    home_alt_amsl_m: float | None
    sim_s: float | None
    companion_heartbeat_wall_s: float | None
    companion_phase: str
    companion_protocol: str  # the interruption protocol's state ("" before any)
    companion_refused: int  # the companion's states refused (a value out of the tables)
    companion_text: str
    mission_seq: int | None
    mission_total: int | None
    restarts: int
    trail_len: int
    reference_len: int
    detections: tuple[Detection, ...]
    captures: tuple[Capture, ...]
    log: tuple[LogLine, ...]
    error_rows: int

    @property
    def heartbeat_age_s(self) -> float | None:
        if self.last_heartbeat_wall_s is None:
            return None
        return self.now_wall_s - self.last_heartbeat_wall_s

    @property
    def connected(self) -> bool:
        age = self.heartbeat_age_s
        return age is not None and age < LINK_TIMEOUT_S

    @property
    def companion_age_s(self) -> float | None:
        if self.companion_heartbeat_wall_s is None:
            return None
        return self.now_wall_s - self.companion_heartbeat_wall_s

    @property
    def in_air(self) -> bool:
        """Armed and not known to be on the ground (what makes a disarm dangerous)."""
        return self.armed and self.landed_state != M.MAV_LANDED_STATE_ON_GROUND


@dataclass
class _Mutable:
    link_messages: int = 0
    last_message_wall_s: float | None = None
    last_heartbeat_wall_s: float | None = None
    autopilot: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int | None = None
    landed_state: int | None = None
    battery_v: float | None = None
    battery_pct: int | None = None
    battery_a: float | None = None
    gps_fix: int | None = None
    gps_sats: int | None = None
    gps_eph_m: float | None = None
    position_enu: tuple[float, float, float] | None = None
    position_boot_ms: int | None = None
    q_wxyz: tuple[float, float, float, float] | None = None
    home_enu: tuple[float, float, float] | None = None
    home_alt_amsl_m: float | None = None
    boot_ms: int | None = None
    companion_heartbeat_wall_s: float | None = None
    companion_phase: str = ""
    companion_protocol: str = ""
    companion_text: str = ""
    mission_seq: int | None = None
    mission_total: int | None = None
    restarts: int = 0
    local_offset_enu: np.ndarray | None = None  # world ENU of the local frame's origin
    detections: dict[str, Detection] = field(default_factory=dict)
    captures: list[Capture] = field(default_factory=list)


def _autopilot_heartbeat(msg: mavlink2.MAVLink_message) -> bool:
    return msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT \
        and msg.autopilot != M.MAV_AUTOPILOT_INVALID


class VehicleState:
    """Thread-safe model of one vehicle (system ``system_id``) and its companion.

    ``system_id`` None (the default) follows the first autopilot whose HEARTBEAT arrives,
    as QGroundControl does: a real vehicle's MAV_SYS_ID is not always 1 (PX4 SITL
    instance N is system N + 1). Other systems are ignored after that.
    """

    def __init__(self, origin: GeodeticOrigin, *, system_id: int | None = None) -> None:
        self.origin = origin
        self.system_id = system_id
        self._lock = threading.Lock()
        self._m = _Mutable()
        self._trail: list[tuple[float, float, float]] = []
        self._reference: list[tuple[float, float, float]] = []
        self._errors: collections.deque[tuple[float, float, float, float]] = \
            collections.deque(maxlen=MAX_ERROR_ROWS)
        self._decoder = wire.Decoder()
        self._log: collections.deque[LogLine] = collections.deque(maxlen=MAX_LOG_LINES)
        self._labels: dict[str, str] = {}
        self.trail_generation = 0  # bumped when the trail is cleared (new flight, restart)

    # --- input ------------------------------------------------------------------------

    def handle(self, msg: mavlink2.MAVLink_message, *, wall_s: float | None = None) -> None:
        """Update the model from one received message (ignores other systems)."""
        if self.system_id is None:
            if not _autopilot_heartbeat(msg):
                return
            self.system_id = msg.get_srcSystem()
        if msg.get_srcSystem() != self.system_id and msg.get_type() != "HEARTBEAT":
            return
        now = time.time() if wall_s is None else wall_s
        kind = msg.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        with self._lock:
            self._m.link_messages += 1
            self._m.last_message_wall_s = now
            if handler is not None:
                # A malformed field never takes the ground station down.
                with contextlib.suppress(ValueError, ArithmeticError, TypeError, IndexError):
                    handler(msg, now)

    def _time(self, boot_ms: int) -> None:
        previous = self._m.boot_ms
        if previous is not None and boot_ms < previous - RESTART_BACKSTEP_S * 1000:
            self._m.restarts += 1
            self._clear_flight()
            self._log.append(LogLine(time.time(), boot_ms / 1000, 0, 5,
                                     "GCS: vehicle clock went back: vehicle restarted"))
            self._m.detections.clear()
            self._m.captures.clear()
            self._m.companion_phase = ""
            self._m.companion_protocol = ""
        self._m.boot_ms = boot_ms

    def _clear_flight(self) -> None:
        self._trail = []
        self._reference = []
        self._errors.clear()
        self._decoder.reset()
        self.trail_generation += 1

    def _on_heartbeat(self, msg: mavlink2.MAVLink_heartbeat_message, now: float) -> None:
        if msg.get_srcSystem() != self.system_id:
            return
        comp = msg.get_srcComponent()
        if _autopilot_heartbeat(msg):
            was_armed = bool(self._m.base_mode & ARMED_FLAG)
            self._m.last_heartbeat_wall_s = now
            self._m.autopilot = msg.autopilot
            self._m.base_mode = msg.base_mode
            self._m.custom_mode = msg.custom_mode
            self._m.system_status = msg.system_status
            if msg.base_mode & ARMED_FLAG and not was_armed:
                self._clear_flight()  # each flight draws its own trail
        elif comp == COMPANION_COMPONENT or msg.type == M.MAV_TYPE_ONBOARD_CONTROLLER:
            self._m.companion_heartbeat_wall_s = now

    def _on_global_position_int(self, msg: mavlink2.MAVLink_global_position_int_message,
                                now: float) -> None:
        if msg.get_srcComponent() != AUTOPILOT_COMPONENT:
            return
        if msg.lat == 0 and msg.lon == 0:
            return  # no position yet
        self._time(msg.time_boot_ms)
        enu = self.origin.geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        if not np.all(np.isfinite(enu)):
            return
        pos = (float(enu[0]), float(enu[1]), float(enu[2]))
        self._m.position_enu = pos
        self._m.position_boot_ms = msg.time_boot_ms
        if not self._trail or math.dist(self._trail[-1], pos) >= TRAIL_STEP_M:
            self._trail.append(pos)
            if len(self._trail) > MAX_TRAIL_POINTS:
                self._trail = self._trail[::2]  # keep the whole flight, coarser

    def _on_local_position_ned(self, msg: mavlink2.MAVLink_local_position_ned_message,
                               now: float) -> None:
        if msg.get_srcComponent() != AUTOPILOT_COMPONENT or self._m.position_enu is None:
            return
        if self._m.position_boot_ms is None or \
                abs(msg.time_boot_ms - self._m.position_boot_ms) > 150:
            return
        local = ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
        offset = np.asarray(self._m.position_enu) - local
        if not np.all(np.isfinite(offset)):
            return
        previous = self._m.local_offset_enu
        if previous is None or np.linalg.norm(offset - previous) > 1.0:
            self._m.local_offset_enu = offset  # first estimate, or the origin moved
        else:
            self._m.local_offset_enu = previous + 0.05 * (offset - previous)  # GPS rounding

    def _on_attitude_quaternion(self, msg: mavlink2.MAVLink_attitude_quaternion_message,
                                now: float) -> None:
        if msg.get_srcComponent() != AUTOPILOT_COMPONENT:
            return
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        n = float(np.linalg.norm(q))
        if not math.isfinite(n) or n < 0.5:
            return
        q = quat_ned_frd_to_enu_flu(q / n)
        self._m.q_wxyz = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def _on_sys_status(self, msg: mavlink2.MAVLink_sys_status_message, now: float) -> None:
        if msg.get_srcComponent() != AUTOPILOT_COMPONENT:
            return
        if msg.voltage_battery not in (0, 65535):
            self._m.battery_v = msg.voltage_battery / 1000
        if msg.battery_remaining >= 0:
            self._m.battery_pct = msg.battery_remaining
        if msg.current_battery >= 0:
            self._m.battery_a = msg.current_battery / 100

    def _on_battery_status(self, msg: mavlink2.MAVLink_battery_status_message,
                           now: float) -> None:
        cells = [v for v in msg.voltages if v not in (0, 65535)]
        if cells:
            self._m.battery_v = sum(cells) / 1000
        if msg.battery_remaining >= 0:
            self._m.battery_pct = msg.battery_remaining
        if msg.current_battery >= 0:
            self._m.battery_a = msg.current_battery / 100

    def _on_gps_raw_int(self, msg: mavlink2.MAVLink_gps_raw_int_message, now: float) -> None:
        self._m.gps_fix = msg.fix_type
        self._m.gps_sats = None if msg.satellites_visible == 255 else msg.satellites_visible
        self._m.gps_eph_m = None if msg.eph == 65535 else msg.eph / 100

    def _on_home_position(self, msg: mavlink2.MAVLink_home_position_message,
                          now: float) -> None:
        alt = msg.altitude * 1e-3
        enu = self.origin.geodetic_to_enu(msg.latitude * 1e-7, msg.longitude * 1e-7, alt)
        self._m.home_enu = (float(enu[0]), float(enu[1]), float(enu[2]))
        self._m.home_alt_amsl_m = alt

    def _on_extended_sys_state(self, msg: mavlink2.MAVLink_extended_sys_state_message,
                               now: float) -> None:
        self._m.landed_state = msg.landed_state

    def _on_mission_current(self, msg: mavlink2.MAVLink_mission_current_message,
                            now: float) -> None:
        self._m.mission_seq = msg.seq
        total = getattr(msg, "total", 0)
        self._m.mission_total = None if total in (0, 65535) else total

    def _on_statustext(self, msg: mavlink2.MAVLink_statustext_message, now: float) -> None:
        text = text_of(msg.text)
        comp = msg.get_srcComponent()
        sim = None if self._m.boot_ms is None else self._m.boot_ms / 1000
        self._log.append(LogLine(now, sim, comp, msg.severity, text))
        if comp == COMPANION_COMPONENT:
            self._m.companion_text = text
        self._from_companion(msg, now)

    def _from_companion(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        """What the companion sends for us (``missions.wire.companion_gcs``)."""
        refused = len(self._decoder.refused)
        for got in self._decoder.feed(msg):
            # The phase's STATUSTEXT (once per change) or its periodic state: whichever
            # came last; the state's next sending corrects a change whose text was lost.
            if isinstance(got, wire.CompanionPhase | wire.PhaseState):
                self._m.companion_phase = got.phase
            elif isinstance(got, wire.ProtocolState):
                self._m.companion_protocol = got.state
            elif isinstance(got, wire.TrackingError):
                self._add_error(got)
            elif isinstance(got, wire.DetectionLabel):
                self._label(got)
            elif isinstance(got, wire.Detection):
                self._detection(got)
            elif isinstance(got, wire.Capture):
                self._capture(got)
        if len(self._decoder.refused) > refused:  # a new kind of refusal: logged once
            what = next(reversed(self._decoder.refused))
            sim = None if self._m.boot_ms is None else self._m.boot_ms / 1000
            self._log.append(LogLine(now, sim, msg.get_srcComponent(), 4,
                                     f"GCS: refused {msg.get_type()} {what} (a value this "
                                     "GCS does not know)"))

    _on_named_value_float = _from_companion
    _on_named_value_int = _from_companion
    _on_debug_vect = _from_companion
    _on_camera_image_captured = _from_companion

    def _label(self, got: wire.DetectionLabel) -> None:
        sim = None if self._m.boot_ms is None else self._m.boot_ms / 1000
        self._labels[got.ident] = got.label
        old = self._m.detections.get(got.ident)
        if old is not None:
            self._m.detections[got.ident] = replace(old, label=got.label)
        else:
            self._m.detections[got.ident] = Detection(got.ident, got.label, None, sim)

    def _add_error(self, got: wire.TrackingError) -> None:
        ex, ey, ez = got.error_enu_m
        self._errors.append((got.time_boot_ms / 1000, ex, ey, ez))
        pos = self._m.position_enu
        if pos is not None and got.complete:
            ref = (pos[0] + ex, pos[1] + ey, pos[2] + ez)
            if not self._reference or math.dist(self._reference[-1], ref) >= TRAIL_STEP_M:
                self._reference.append(ref)
                if len(self._reference) > MAX_TRAIL_POINTS:
                    self._reference = self._reference[::2]

    def _detection(self, got: wire.Detection) -> None:
        offset = self._m.local_offset_enu
        enu = ned_to_enu(np.array(got.position_ned_m)) + (offset if offset is not None else 0.0)
        self._m.detections[got.ident] = Detection(
            got.ident, self._labels.get(got.ident, got.ident),
            (float(enu[0]), float(enu[1]), float(enu[2])),
            None if self._m.boot_ms is None else self._m.boot_ms / 1000)

    def _capture(self, got: wire.Capture) -> None:
        enu = self.origin.geodetic_to_enu(got.lat_deg, got.lon_deg, got.alt_amsl_m)
        if not np.all(np.isfinite(enu)):
            return
        captures = [c for c in self._m.captures if c.index != got.image_index]
        captures.append(Capture(got.image_index, (float(enu[0]), float(enu[1]), float(enu[2])),
                                got.time_boot_ms / 1000, got.success, got.file_url))
        self._m.captures = captures[-200:]

    def _on_mission_item_reached(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        self._m.mission_seq = msg.seq

    # --- output -----------------------------------------------------------------------

    def snapshot(self, *, now_wall_s: float | None = None) -> StateView:
        now = time.time() if now_wall_s is None else now_wall_s
        with self._lock:
            m = self._m
            autopilot = m.autopilot if m.autopilot is not None else AUTOPILOT_PX4
            mode = mode_name(autopilot, m.base_mode, m.custom_mode) \
                if m.last_heartbeat_wall_s is not None else "unknown"
            return StateView(
                now_wall_s=now, link_messages=m.link_messages,
                last_message_wall_s=m.last_message_wall_s,
                last_heartbeat_wall_s=m.last_heartbeat_wall_s, autopilot=m.autopilot,
                mode=mode, armed=bool(m.base_mode & ARMED_FLAG), system_status=m.system_status,
                landed_state=m.landed_state, battery_v=m.battery_v, battery_pct=m.battery_pct,
                battery_a=m.battery_a, gps_fix=m.gps_fix, gps_sats=m.gps_sats,
                gps_eph_m=m.gps_eph_m, position_enu=m.position_enu, q_wxyz=m.q_wxyz,
                home_enu=m.home_enu, home_alt_amsl_m=m.home_alt_amsl_m,
                sim_s=None if m.boot_ms is None else m.boot_ms / 1000,
                companion_heartbeat_wall_s=m.companion_heartbeat_wall_s,
                companion_phase=m.companion_phase, companion_protocol=m.companion_protocol,
                companion_refused=sum(self._decoder.refused.values()),
                companion_text=m.companion_text, mission_seq=m.mission_seq,
                mission_total=m.mission_total, restarts=m.restarts,
                trail_len=len(self._trail), reference_len=len(self._reference),
                detections=tuple(m.detections.values()), captures=tuple(m.captures),
                log=tuple(self._log), error_rows=len(self._errors))

    def trail(self) -> tuple[int, np.ndarray]:
        """(generation, N x 3 ENU points of the actual path of this flight)."""
        with self._lock:
            return self.trail_generation, np.array(self._trail, dtype=float).reshape(-1, 3)

    def reference_trail(self) -> np.ndarray:
        """N x 3 ENU points of the companion's reference (position + tracking error)."""
        with self._lock:
            return np.array(self._reference, dtype=float).reshape(-1, 3)

    def errors(self, *, window_s: float | None = None) -> np.ndarray:
        """N x 4 rows (sim time s, err_x, err_y, err_z), the last ``window_s`` seconds."""
        with self._lock:
            rows = np.array(self._errors, dtype=float).reshape(-1, 4)
        if window_s is not None and len(rows):
            rows = rows[rows[:, 0] >= rows[-1, 0] - window_s]
        return rows
