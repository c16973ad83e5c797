"""The companion over MAVLink: connect, check, download, wait for start, fly, land.

Sequence (each step announced by STATUSTEXT from component 191 and written to
``runs/<id>/events.jsonl``):

1. Wait for an autopilot heartbeat; detect PX4 or ArduPilot; ask for the telemetry it
   needs (SET_MESSAGE_INTERVAL; LOCAL_POSITION_NED at the control rate).
2. Wait for health: SYS_STATUS GPS present and healthy, the pre-arm bit, a home position.
   Take stock: a vehicle already armed (the companion restarted mid-flight) is not
   flown; in the companion's mode it is asked to hold, and the companion waits for it
   to be disarmed, then for a new start (``--start`` does not count then).
3. Read the hover thrust parameter, download the mission, plan it. A mission that cannot
   be flown (no items, NaN coordinates, a speed at or above M) is refused here, before
   anything is armed, with the reason.
4. Wait for MAV_CMD_MISSION_START addressed to component 191 (from the GCS), or start
   at once with ``--start``. Commands to 191 are acknowledged; a start while flying is
   refused (it never queues the next flight).
5. Stream setpoints, then ask for OFFBOARD (PX4) / GUIDED (ArduPilot) until the
   heartbeat shows it (an ACK lost on the link is not a refusal); arm if ``--arm`` was
   given, else wait for the operator to arm (again: the heartbeat says).
6. The pilot core (``companion.pilot.Pilot``) flies: on every LOCAL_POSITION_NED (the
   vehicle's clock, so the same at any ``--speedup``) its step gives the setpoint and
   typed events; what the GCS reads (phase, protocol state, tracking error) goes out
   as ``missions.wire.companion_gcs`` messages, the phase and the protocol state at
   each change and again every ``STATE_PERIOD_S`` (a link loses messages). It holds
   and hands back (the autopilot's hold mode) on stale, late, jumping or too rare
   state and on divergence; if anybody else changes the mode, it stops commanding at
   once.
7. After touchdown zero thrust until the autopilot disarms; long after the autopilot's
   own sequence, ask for its LAND mode, later for a disarm. Write summary.json:
   ``completed`` only when the vehicle touched down and was disarmed (by whoever)
   under the companion's control.

With ``service`` (``--service``), steps 1-7 repeat: mission after mission from one
process start, each in its own run folder, through autopilot reboots and link losses.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import ArduPilot
from companion.camera_source import CameraSpec, open_camera
from companion.clearance import ClearanceRule, point_clearance_m
from companion.connection import Connection, Tlog
from companion.control_law import FiniteTimeGains
from companion.controller import ControllerConfig, ControlOutput, VehicleState
from companion.estimates import (
    DEFAULT_ESTIMATE,
    ESTIMATE_MIN_GPS_FIX,
    ESTIMATE_VELOCITY_ERROR_STD_M_S,
)
from companion.inspection import InspectionConfig, InspectionFlight, Perception
from companion.inspection_io import InspectionIO
from companion.known_line_prior import acquisition_sigma_m
from companion.metrics import inspection_summary, tracking_metrics
from companion.mission_camera import FlightCamera, camera_step
from companion.mission_flight import FlightEnvelope, FlightPlan, MissionFlight, plan_flight
from companion.perception import PerceptionConfig, PerceptionPipeline
from companion.pilot import (
    EventKind,
    Landing,
    Pilot,
    PilotEvent,
    PilotState,
    Supervision,
    VehicleStatus,
    finite_setpoint,
    sensors_failing_text,
)
from companion.run_log import RunLog, new_run_id, read_telemetry, telemetry_row
from companion.vehicle_link import (
    CompanionError,
    LinkLostError,
    VehicleLink,
    hold_mode,
    mode_matches,
)
from companion.vision import DEFAULT_LINE_HEIGHT_M
from companion.vision.camera_info import load_camera_info
from missions.camera_commands import GIMBAL_COMMANDS, CameraCapability
from missions.camera_stream import FrameSender
from missions.frames import quat_to_euler
from missions.mission import Mission, MissionError, command_name
from missions.mission_io import CAMERA_ITEMS, SKIP, check_mission
from missions.route import DEFAULT_TAKEOFF_ALT_M
from missions.wire import companion_gcs as gcs
from missions.wire.modes import ModeCommand

M = mavlink2
log = logging.getLogger("companion")
# The dialect's own take-off (ArduCopter) climbs this far, then the mission's reference
# starts from where the vehicle is, even if its first waypoint is lower (Scenario 1's is
# 0.2 m up: a descent first). Handed over at 0.16 m instead (a 0.2 m take-off),
# ArduCopter SITL's own take-off was still climbing at 0.6-0.94 m/s.
TAKEOFF_HANDOVER_ALT_M = 0.4
TAKEOFF_HANDOVER_FRACTION = 0.8  # handed over once this much of it is climbed
REQUEST_PERIOD_S = 1.0  # wall seconds between tries of a mode or arming request
OPTIONAL_PARAM_TRIES = 3
NOT_DONE_SHOWN = 5  # items said one by one before flight (all are in the log, summary)
REQUEST_TRIES = 10  # a lossy link (30 % each way) loses a few in a row
FOREVER_S = 1e9


@dataclass
class Options:
    url: str = "udpin://127.0.0.1:14540"
    baud: int = 921600
    start: bool = False
    arm: bool = False
    rate_hz: float = 50.0
    runs_dir: Path = Path("runs")
    run_id: str | None = None
    gains: FiniteTimeGains = field(default_factory=FiniteTimeGains.paper_formula)
    max_tilt_deg: float = 30.0
    # --estimate: the kind of state estimate (companion.estimates), whose velocity error the
    # speed governor keeps below M (the clearance rule is built with it: --world)
    estimate: str = DEFAULT_ESTIMATE
    envelope: FlightEnvelope = field(default_factory=FlightEnvelope)
    takeoff_alt_m: float = DEFAULT_TAKEOFF_ALT_M  # --takeoff-alt
    clearance: ClearanceRule | None = None  # the known line (--world) and --min-clearance
    timeout_s: float = 60.0  # wall seconds for each waiting step before giving up
    camera: CameraSpec | None = None  # a camera: enables the inspection protocol
    camera_info: Path | None = None  # its calibration (OpenCV / ROS camera_info YAML)
    annotated_port: int | None = None  # annotated frames to the GCS
    line_height_m: float = DEFAULT_LINE_HEIGHT_M
    # "local": the conductor's height is its z in the autopilot's local frame (our SITL,
    # whose z = 0 is the ground); "home": above home, where the vehicle took off (an
    # EKF's local z = 0 is where its baro or GPS altitude started, decimetres off).
    line_datum: str = "local"
    camera_first_frame_s: float = 10.0  # wall seconds for a first frame before "Ready"
    protocol: InspectionConfig = field(default_factory=InspectionConfig)
    supervision: Supervision = field(default_factory=Supervision)
    service: bool = False  # mission after mission from one process start
    missions: int | None = None  # in service: stop after this many flights (None: never)


@dataclass
class _Request:
    """A mode or arming change, asked again until the heartbeat shows it."""

    what: str
    command: int
    params: tuple[float, ...]
    confirmed: Callable[[], bool]
    on_confirmed: Callable[[], None] | None = None
    tries: int = 0
    sent_wall_s: float = -math.inf
    results: list[int] = field(default_factory=list)


class Companion(VehicleLink):
    """The sequence of the module docstring, on top of the link."""

    def __init__(self, options: Options) -> None:
        self.opt = options
        self._base_run_id = options.run_id or new_run_id()
        self._runs = 0
        run = self._new_run_log()
        super().__init__(Connection(options.url, baud=options.baud, tlog=run.tlog_path), run,
                         timeout_s=options.timeout_s)
        self.min_gps_fix = ESTIMATE_MIN_GPS_FIX[options.estimate]
        self.start_requested = options.start
        self.plan: FlightPlan | None = None
        self.plan_error: str | None = None
        self.flight_camera: FlightCamera | None = None  # the mission's camera items
        self.capture_errors = 0
        self.not_done: list[str] = []  # items the flight will not fully carry out
        self.flying = False
        self._takeoff_sent = False  # the dialect's own take-off, this flight
        self.awaiting_disarm = False  # found armed at (re)start: no start until disarmed
        self.requests: list[_Request] = []
        self._reboots_seen = 0

    def _new_run_log(self) -> RunLog:
        self._runs += 1
        run_id = self._base_run_id if self._runs == 1 else f"{self._base_run_id}-{self._runs}"
        return RunLog.create(self.opt.runs_dir, run_id)

    def _next_run(self) -> None:
        """A new run folder (service: one per mission), the .tlog with it."""
        self.run.close()
        self.run = self._new_run_log()
        if self.conn.tlog is not None:
            self.conn.tlog.close()
        self.conn.tlog = Tlog(self.run.tlog_path)
        print(f"companion: run folder {self.run.directory}", flush=True)

    def handle_command(self, msg: mavlink2.MAVLink_message) -> int:
        """MISSION_START (from the GCS, to component 191) starts the mission."""
        if msg.command != M.MAV_CMD_MISSION_START:
            return M.MAV_RESULT_UNSUPPORTED
        if self.flying:
            self.say("Start refused: already flying", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.view.armed and self.view.landed_state != M.MAV_LANDED_STATE_ON_GROUND:
            self.say("Start refused: vehicle in the air", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.awaiting_disarm:
            self.say("Start refused: waiting for the vehicle to be disarmed",
                     M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.plan is None:
            reason = self.plan_error or "not ready"
            self.say(f"Start refused: {reason}", M.MAV_SEVERITY_WARNING)
            if self.plan_error is not None and self.opt.service:
                self.start_requested = True  # read the mission again, maybe it changed
            return M.MAV_RESULT_TEMPORARILY_REJECTED if self.plan_error is None \
                else M.MAV_RESULT_DENIED
        self.start_requested = True
        return M.MAV_RESULT_ACCEPTED

    # --- waiting, with the link watched ------------------------------------------------

    def _watch_link(self) -> None:
        if self.reboots != self._reboots_seen:
            self._reboots_seen = self.reboots
            raise LinkLostError("the autopilot rebooted")
        if self.view.heartbeat is not None and not self.link_alive:
            raise LinkLostError("autopilot silent")

    def wait(self, what: str, predicate: Callable[[], bool], timeout_s: float | None = None,
             detail: Callable[[], str] | None = None) -> None:
        """``wait_for`` that raises LinkLostError when the autopilot goes silent or reboots."""
        def ready() -> bool:
            self._watch_link()
            self._service_requests()
            return predicate()
        self.wait_for(what, ready, timeout_s, detail)

    # --- steps ------------------------------------------------------------------------------

    def connect(self, timeout_s: float | None = None) -> None:
        self.say(f"Companion: waiting for an autopilot on {self.opt.url}")
        self.wait_for("an autopilot heartbeat", lambda: self.view.heartbeat is not None and
                      self.link_alive, timeout_s=timeout_s)
        self._reboots_seen = self.reboots
        assert self.dialect is not None
        self.say(f"Autopilot: {self.dialect.name}, system {self.conn.target_system}")
        for msg_id, rate in self.dialect.stream_rates_hz(self.opt.rate_hz).items():
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate, retries=1)

    def check_health(self, timeout_s: float | None = None) -> None:
        self.say("Waiting for vehicle health")
        self.wait("vehicle health", self._healthy, timeout_s=timeout_s,
                  detail=lambda: self.estimate_fault() or self._sensors_failing() or
                  self.view.healthy[1])
        self.say("Vehicle healthy")

    def _sensors_failing(self) -> str | None:
        """The estimate's sensors (and estimator) the autopilot reports failing, if any:
        what would hold the flight 0.5 s after arming holds the arming instead."""
        faults = self.view.sensor_faults
        return sensors_failing_text(faults) if faults else None

    def _healthy(self) -> bool:
        if self.estimate_fault() is not None or self._sensors_failing() is not None:
            return False
        ok, why = self.view.healthy
        if ok:
            return True
        # Left in OFFBOARD after a flight, PX4's pre-arm check fails for want of our own
        # setpoints, which stream again before arming (arming says any other reason).
        beat = self.view.heartbeat
        return why == "pre-arm checks failing" and self.dialect is not None and \
            beat is not None and self.dialect.is_offboard(beat) and not self.view.armed

    def take_stock(self) -> bool:
        """After (re)connecting: True if the vehicle is disarmed and may be flown.

        Armed, it is flying (or about to) without this process: a companion restarted
        mid-mission must not fly it from the start. In the companion's mode it is asked
        to hold; either way the operator's new start is needed once it is disarmed.
        """
        if not self.view.armed:
            return True
        assert self.dialect is not None
        mode = self.dialect.mode_name(self.view.heartbeat)
        self.start_requested = False  # --start or an old start does not count now
        self.say("Vehicle armed at start: not flying the mission", M.MAV_SEVERITY_WARNING,
                 mode=mode)
        if self.dialect.is_offboard(self.view.heartbeat):
            self._ask_hold("companion restarted mid-flight")
        return False

    def controller_config(self) -> ControllerConfig:
        assert self.dialect is not None
        hover = self.read_param(self.dialect.hover_thrust_param)
        # Optional (a default stands in for one an older firmware lacks): fewer tries.
        self.dialect.configure({name: self.read_param(name, attempts=OPTIONAL_PARAM_TRIES)
                                for name in self.dialect.config_params})
        if hover is None or not 0.05 < hover < 0.95:
            raise CompanionError(f"hover thrust {self.dialect.hover_thrust_param} unreadable "
                                 f"or implausible: {hover}")
        config = ControllerConfig(
            gains=self.opt.gains, hover_thrust=float(hover),
            max_tilt_rad=math.radians(self.opt.max_tilt_deg), control_rate_hz=self.opt.rate_hz,
            velocity_error_std_m_s=ESTIMATE_VELOCITY_ERROR_STD_M_S[self.opt.estimate])
        self._warn_of_own_speeds(max(config.gains.speed_limit_m_s))
        return config

    def _warn_of_own_speeds(self, limit_m_s: float) -> None:
        """The autopilot's own modes fly at its own limits, not the law's: after a
        hand-back PX4 SIH's Hold climbed at 1.98 m/s, ArduCopter's LOITER at 1.06 m/s."""
        assert self.dialect is not None
        scale = self.dialect.own_speed_params
        values = self.read_params(list(scale))
        faster = {n: v * scale[n] for n, v in values.items()
                  if math.isfinite(v) and v * scale[n] > limit_m_s + 1e-6}
        if faster:
            listed = ", ".join(f"{n} {v:g} m/s" for n, v in faster.items())
            self.say(f"Autopilot's own modes faster than {limit_m_s:g} m/s: {listed}",
                     M.MAV_SEVERITY_WARNING, params=faster)

    def landing(self) -> Landing:
        """Fallbacks after the autopilot's own landing sequence (its disarm delay read)."""
        ardupilot = isinstance(self.dialect, ArduPilot)
        name, default = ("DISARM_DELAY", 10.0) if ardupilot else ("COM_DISARM_LAND", 2.0)
        value = self.read_param(name, attempts=1)
        delay = float(value) if value is not None and math.isfinite(value) else default
        return Landing.after_autopilot_disarm(delay if delay > 0 else default)

    def prepare(self, config: ControllerConfig) -> FlightPlan:
        self.plan, self.plan_error, self.not_done = None, None, []
        mission = self.download_mission()
        self.say(f"Mission downloaded: {len(mission)} items")
        origin, home_enu, home_alt = self.home()
        assert self.view.state is not None
        try:
            plan = plan_flight(mission, origin=origin, home_alt_amsl_m=home_alt,
                               home_enu_m=home_enu, start_enu_m=self.view.state.pos_enu_m,
                               config=config, envelope=self.opt.envelope,
                               clearance=self.opt.clearance,
                               takeoff_alt_m=self.opt.takeoff_alt_m)
        except MissionError as exc:
            self.plan_error = str(exc)
            raise CompanionError(f"mission refused: {exc}") from None
        self.plan = plan
        self.flight_camera = self._flight_camera(mission, plan)
        return plan

    def _flight_camera(self, mission: Mission, plan: FlightPlan) -> FlightCamera | None:
        """The mission's camera and gimbal items (the autopilot's camera moves with the
        pitch range it declares: SIM_CAM_PTCH_MIN/MAX on the SITL; none read, a fixed
        camera), and every item not fully carried out said before the flight."""
        capability = CameraCapability(
            captures=self.opt.camera is not None, pitch_range_deg=None,
            capture_reason="" if self.opt.camera is not None else
            "the companion has no camera stream (--camera)")
        if any(it.command in GIMBAL_COMMANDS for it in mission.items):
            lo, hi = (self.read_param(n, attempts=2) for n in ("SIM_CAM_PTCH_MIN",
                                                              "SIM_CAM_PTCH_MAX"))
            if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
                capability = replace(capability, pitch_range_deg=(min(lo, hi), max(lo, hi)))
        findings = [f for f in check_mission(mission, camera=capability)
                    if f.severity == SKIP and f.index is not None]
        self.not_done = [f.reason for f in findings]
        for f in findings:
            log.warning("not carried out: %s", f.reason)
        for f in findings[:NOT_DONE_SHOWN]:
            command = mission.items[f.index].command
            what = "not all done" if command in CAMERA_ITEMS else "passed over"
            self.say(f"Item {f.index} {command_name(command)}: {what}",
                     M.MAV_SEVERITY_WARNING)
        if len(findings) > NOT_DONE_SHOWN:
            self.say(f"and {len(findings) - NOT_DONE_SHOWN} more items not carried out",
                     M.MAV_SEVERITY_WARNING)
        camera = FlightCamera.for_mission(mission, plan.legs, capability)
        return camera if camera.active else None

    def _camera_step(self, pilot: Pilot, state: VehicleState,
                     io: InspectionIO | None) -> None:
        """The mission's camera items now. A gimbal pitch is asked of the autopilot until
        it accepts (then the vision's geometry takes the new mount, and the items after it
        act); an image that cannot be saved is logged and counted, never raised."""
        camera = self.flight_camera
        assert camera is not None
        pending = any(r.command == M.MAV_CMD_DO_MOUNT_CONTROL for r in self.requests)
        captures = camera_step(camera, pilot.mission, state, gimbal_ready=not pending)
        while camera.pitch_changes:
            self._point_gimbal(camera.pitch_changes.pop(0), io)
        for capture in captures:
            if io is None:
                continue
            try:
                io.mission_capture(capture, time_boot_ms=self.view.time_boot_ms)
            except Exception:  # a full disk must not stop the flight
                self.capture_errors += 1
                log.exception("mission capture %d failed", capture.sequence)

    def _point_gimbal(self, pitch_deg: float, io: InspectionIO | None) -> None:
        request = _Request(f"Gimbal pitch {pitch_deg:g} deg", M.MAV_CMD_DO_MOUNT_CONTROL,
                           (pitch_deg, 0.0, 0.0, 0.0, 0.0, 0.0,
                            M.MAV_MOUNT_MODE_MAVLINK_TARGETING),
                           lambda: M.MAV_RESULT_ACCEPTED in request.results,
                           (lambda: io.point_camera(pitch_deg)) if io is not None else None)
        self._request(request)

    # --- requests to the autopilot, confirmed by the heartbeat ----------------------------

    def _request(self, request: _Request) -> None:
        self.requests = [r for r in self.requests if r.command != request.command]
        self.requests.append(request)
        self._service_requests()

    def _request_mode(self, what: str, mode: ModeCommand, *, moot_disarmed: bool = True,
                      on_confirmed: Callable[[], None] | None = None) -> _Request:
        """Ask for a mode until the heartbeat shows it (or, ``moot_disarmed``, the
        vehicle is disarmed: no hold or landing is needed any more)."""
        assert self.dialect is not None
        dialect = self.dialect
        request = _Request(what, M.MAV_CMD_DO_SET_MODE,
                           (mode.base_mode, mode.custom_main, mode.custom_sub),
                           lambda: mode_matches(dialect, self.view.heartbeat, mode) or
                           (moot_disarmed and not self.view.armed), on_confirmed)
        self._request(request)
        return request

    def _service_requests(self) -> None:
        """Send each pending request again every REQUEST_PERIOD_S until confirmed."""
        now = time.monotonic()
        for request in list(self.requests):
            if request.command in self.acks:
                request.results.append(self.acks.pop(request.command))
            if request.confirmed():
                self.requests.remove(request)
                if request.on_confirmed is not None:
                    request.on_confirmed()
                continue
            if now - request.sent_wall_s < REQUEST_PERIOD_S:
                continue
            if request.tries >= REQUEST_TRIES:
                self.requests.remove(request)
                results = ", ".join(str(r) for r in request.results) or "no answer"
                self.say(f"{request.what}: not confirmed by the heartbeat after "
                         f"{request.tries} tries (results: {results})", M.MAV_SEVERITY_ERROR)
                continue
            request.tries += 1
            request.sent_wall_s = now
            values = list(request.params) + [0.0] * (7 - len(request.params))
            self.conn.send(M.MAVLink_command_long_message(
                self.conn.target_system, self.conn.target_component, request.command,
                request.tries - 1, *values))

    def _ask_hold(self, why: str) -> _Request:
        assert self.dialect is not None
        dialect = self.dialect

        def handed_back() -> None:
            what = f"Mode {dialect.mode_name(self.view.heartbeat)}" if self.view.armed \
                else "Disarmed"
            self.say(f"{what}: control handed back ({why})", M.MAV_SEVERITY_WARNING)
        return self._request_mode("Hold request", hold_mode(dialect), on_confirmed=handed_back)

    # --- flying ----------------------------------------------------------------------------

    def _send(self, out: ControlOutput) -> None:
        assert self.dialect is not None
        if not finite_setpoint(out):
            self.say("Setpoint not finite: not sent", M.MAV_SEVERITY_CRITICAL)
            return
        self.conn.send(self.dialect.setpoint(
            out, time_boot_ms=self.view.time_boot_ms, target_system=self.conn.target_system,
            target_component=self.conn.target_component))

    def _on_event(self, event: PilotEvent) -> None:
        """Words and actions for the pilot's events (the lockstep runner acts alike)."""
        assert self.dialect is not None
        kind = event.kind
        if kind is EventKind.IN_CONTROL:
            self.run.event(event.time_s, kind.value, text=event.text, **event.data)
            range_m = event.data.get("range_m")
            if event.data.get("takeoff"):  # what the lift-off is read on, for the operator
                self.say("Lift-off read on the estimate: no rangefinder"
                         if range_m is None else
                         f"Lift-off read on the rangefinder ({range_m:.2f} m down)")
            return
        if kind is EventKind.PHASE:
            self.say(event.text, int(event.severity),
                     message=gcs.CompanionPhase(event.data["phase"]), **event.data)
            self.tell_phase(event.data["phase"], round(event.time_s * 1000))
        else:
            self.say(event.text, int(event.severity), **event.data)
        if kind is EventKind.PROTOCOL:
            self.tell_protocol(event.data["state"], round(event.time_s * 1000))
        elif kind is EventKind.HOLD:
            self._ask_hold(event.data.get("reason", "supervision"))
        elif kind is EventKind.LAND_REQUEST:
            land = self.dialect.land_mode()
            self._request_mode("LAND request", land)
        elif kind is EventKind.DISARM_REQUEST:
            self._request(_Request("Disarm request", M.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,),
                                   lambda: not self.view.armed))

    def run_pilot(self, pilot: Pilot, until: Callable[[], bool], *, what: str,
                  timeout_s: float | None = None, io: InspectionIO | None = None) -> None:
        """The control loop: receive, step the pilot, send, act on its events.

        Runs until ``until()`` (or the pilot is done); raises CompanionError after
        ``timeout_s`` wall seconds.
        """
        assert self.dialect is not None
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        inspection = pilot.inspection
        perception: Perception | None = None
        while not until() and not pilot.done:
            if time.monotonic() > deadline:
                raise CompanionError(f"timed out waiting for {what}")
            self.pump()
            if io is not None and inspection is not None:
                io.state_text = f"{inspection.state.value} {inspection.phase}"
                perception = io.take(self.vehicle_time_s) or perception
                said = io.camera_check(self.vehicle_time_s)
                if said is not None:
                    ok = said.endswith("again")
                    self.say(said, M.MAV_SEVERITY_INFO if ok else M.MAV_SEVERITY_WARNING)
            status = self.vehicle_status()
            state = self.view.state
            pilot.uplink_s = self.clock.one_way_s()
            result = pilot.step(state, perception, self.now_s(), status)
            out = result.setpoint
            taking_off = self._autopilot_takeoff(pilot, status)
            if out is not None and state is not None and not taking_off:
                self._send(out)
                perception = None  # each frame's perception is used once
                if result.phase is not None:
                    self.run.row(telemetry_row(state, out, phase=result.phase,
                                               mode=status.mode, armed=status.armed,
                                               state_age_s=pilot.last_state_age_s))
                    self._send_errors(state.time_s, out)
            if self.flight_camera is not None and result.phase is not None and \
                    state is not None:
                self._camera_step(pilot, state, io)
            for event in result.events:
                self._on_event(event)
            if io is not None and inspection is not None and out is not None:
                io.captures(inspection, time_boot_ms=self.view.time_boot_ms)
            self._service_requests()
            # In flight the pilot sees a reboot itself (its state's time goes back) and
            # holds; before, nothing is flying yet: start again from the connection.
            if self.reboots != self._reboots_seen and pilot.state is PilotState.PREFLIGHT:
                self._reboots_seen = self.reboots
                pilot.abandon("the autopilot rebooted")
                raise LinkLostError("the autopilot rebooted")

    def _send_errors(self, time_s: float, out: ControlOutput) -> None:
        if time_s - self._last_errors_s < 0.1:
            return
        self._last_errors_s = time_s
        ex, ey, ez = (float(v) for v in out.error_m)
        self.tell_gcs(gcs.TrackingError(self.view.time_boot_ms, (ex, ey, ez)))

    _last_errors_s = -math.inf

    def enter_offboard(self, pilot: Pilot) -> None:
        """Stream hold-here setpoints (PX4 wants a stream first), then switch mode."""
        assert self.dialect is not None and self.view.state is not None
        dialect = self.dialect
        start = self.vehicle_time_s
        self.run_pilot(pilot, lambda: self.vehicle_time_s - start >= 1.0,
                       what="setpoints to stream")
        request = self._request_mode("Offboard request", dialect.offboard_mode(),
                                     moot_disarmed=False)

        def refused() -> str:
            results = ", ".join(str(r) for r in request.results) or "no answer"
            return f"{dialect.name} refused the offboard mode (results {results})"
        try:
            self.run_pilot(pilot, lambda: dialect.is_offboard(self.view.heartbeat) or
                           (request not in self.requests and request.tries >= REQUEST_TRIES),
                           what="the offboard mode in the heartbeat")
        except CompanionError:
            raise CompanionError(refused()) from None
        if not dialect.is_offboard(self.view.heartbeat):
            raise CompanionError(refused())
        self.say(f"Mode {dialect.mode_name(self.view.heartbeat)}: companion in control")

    def arm(self, pilot: Pilot) -> None:
        if self.view.armed:
            return
        if self.opt.arm:
            request = _Request("Arm request", M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,),
                               lambda: self.view.armed)
            self._request(request)
            self.run_pilot(pilot, lambda: self.view.armed or request not in self.requests,
                           what="arming")
            ok = self.view.armed
            results = ", ".join(str(r) for r in request.results) or "no answer"
            self.say(f"Arm request: {'accepted' if ok else f'refused ({results})'}")
            if not ok:
                raise CompanionError(f"arming refused (results {results})")
        else:
            self.say("Waiting for the operator to arm")
            self.run_pilot(pilot, lambda: self.view.armed, what="arming")

    def fly(self, pilot: Pilot, io: InspectionIO | None = None) -> bool:
        """Fly until the pilot is done (landed and disarmed, holding, taken over).

        True when the mission completed. A hold request is followed until the heartbeat
        confirms it (or its tries run out).
        """
        self.run_pilot(pilot, lambda: False, what="the end of the flight",
                       timeout_s=FOREVER_S, io=io)
        self.follow_requests()
        return bool(pilot.outcome and pilot.outcome.completed)

    def follow_requests(self) -> None:
        """Until the pending requests are confirmed or their tries run out."""
        deadline = time.monotonic() + REQUEST_PERIOD_S * (REQUEST_TRIES + 1)
        while self.requests and time.monotonic() < deadline:
            self.pump()
            self._service_requests()

    def summary(self, config: ControllerConfig, *, completed: bool,
                pilot: Pilot | None = None, inspection: InspectionFlight | None = None,
                io: InspectionIO | None = None) -> dict:
        self.run.close()
        columns = read_telemetry(self.run.directory / "telemetry.csv")
        limit = tuple(config.gains.speed_limit)
        metrics = tracking_metrics(columns, speed_limit_m_s=limit)
        outcome = pilot.outcome if pilot is not None else None
        landed = bool(outcome.touched_down) if outcome else False
        summary = {"pilot": "finite-time", "transport": "mavlink", "url": self.opt.url,
                   "autopilot": self.dialect.name if self.dialect else None,
                   "completed": completed, "landed": landed, "disarmed": not self.view.armed,
                   "outcome": outcome.reason if outcome else None,
                   "rate_hz": self.opt.rate_hz, "gamma2": config.gains.gamma2,
                   "estimate": self.opt.estimate,
                   "governed_speed_m_s": list(config.governed_speed_m_s),
                   "metrics": metrics, "bad_messages": self.conn.bad_messages,
                   "reordered_states": self.reordered_states,
                   "refused_ranges": self.refused_ranges}
        if self.opt.clearance is not None:  # the estimate's, armed rows: what the rule saw
            armed = columns["armed"] > 0.5 if "armed" in columns else slice(None)
            pos = np.column_stack([columns[f"pos_{a}"][armed] for a in "xyz"]) \
                if "pos_x" in columns else np.zeros((0, 3))
            nearest = point_clearance_m(pos, self.opt.clearance.line) if len(pos) else math.inf
            summary["min_clearance_est_m"] = nearest if math.isfinite(nearest) else None
            summary["min_clearance_rule_m"] = self.opt.clearance.required_m
        if pilot is not None:
            # What the flight learned: a hover thrust far from the parameter's means the
            # parameter (MPC_THR_HOVER / MOT_THST_HOVER) should be set to it.
            summary["hover_thrust"] = {"configured": config.hover_thrust,
                                       "learned": pilot.mission.hover_thrust_estimate}
            # The estimator's sudden corrections the law did not fly at once
            # (companion.estimate_corrections): zero with a perfect state.
            corrections = pilot.mission.corrections
            summary["estimate_corrections"] = {"absorbed_m": corrections.absorbed_m,
                                               "largest_m": corrections.largest_m}
        if inspection is not None:
            summary["inspection"] = inspection_summary(inspection, columns, limit)
            summary["inspection"]["frames"] = io.frames if io else 0
            summary["inspection"]["stale_frames"] = io.stale if io else 0
            summary["inspection"]["camera_outages"] = io.outages if io else 0
        summary["items_not_done"] = self.not_done
        if self.flight_camera is not None:
            summary["mission_camera"] = {
                "captures": self.flight_camera.scheduler.captures,
                "saved": io.mission_captures if io else 0, "errors": self.capture_errors,
                "not_done": [f.reason for f in self.flight_camera.findings]}
        self.run.summary(summary)
        return summary

    def takeoff_done(self) -> bool:
        assert self.dialect is not None
        if self.dialect.takeoff_command(TAKEOFF_HANDOVER_ALT_M) is None:
            return True
        state, home = self.view.state, self.view.home
        if not self._takeoff_sent or state is None or home is None:
            return False
        return float(state.pos_enu_m[2]) - self.home()[1][2] >= \
            TAKEOFF_HANDOVER_FRACTION * TAKEOFF_HANDOVER_ALT_M

    def _autopilot_takeoff(self, pilot: Pilot, status: VehicleStatus) -> bool:
        """The dialect's own take-off (ArduCopter: acceleration targets never lift a landed
        vehicle, thrust targets meet its lift-off jump): sent once the motors are live;
        True from arming until the vehicle is airborne, when the companion sends nothing
        (the pilot then starts the mission from the airborne state)."""
        assert self.dialect is not None
        if pilot.state is not PilotState.PREFLIGHT or not (status.armed and
                                                            status.in_companion_mode):
            return False
        command = self.dialect.takeoff_command(TAKEOFF_HANDOVER_ALT_M)
        if command is None:
            return False
        armed_at = self.armed_at_s
        if armed_at is None or not self.dialect.motors_live(self.vehicle_time_s, armed_at):
            return True  # armed, motors spooling: no setpoint may lift it before its take-off
        if not self._takeoff_sent:
            self._takeoff_sent = True
            cmd, params = command
            self.say(f"{self.dialect.name} take-off to {TAKEOFF_HANDOVER_ALT_M:g} m before "
                     "the mission")
            self.command(cmd, *params, retries=1)
        return True

    def fly_mission(self, config: ControllerConfig, plan: FlightPlan,
                    io: InspectionIO | None) -> bool:
        """From the start command to the end of the flight; writes summary.json."""
        self.say("Start")
        yaw = self._yaw()
        flight = InspectionFlight(plan, config, self.opt.protocol, yaw_rad=yaw) if io \
            else MissionFlight(plan, config, yaw_rad=yaw)
        pilot = Pilot(flight, supervision=self.opt.supervision, landing=self.landing(),
                      clearance=self.opt.clearance)
        self.flying = True
        self._takeoff_sent = False
        self._last_errors_s = -math.inf
        self.forget_states()  # the last flight's "landed" is not this one's
        try:
            self.enter_offboard(pilot)
            self.arm(pilot)
            completed = self.fly(pilot, io)
        except CompanionError as exc:
            pilot.abandon(str(exc))
            self.summary(config, completed=False, pilot=pilot,
                         inspection=flight if io else None, io=io)
            raise
        finally:
            self.flying = False
        self.summary(config, completed=completed, pilot=pilot,
                     inspection=flight if io else None, io=io)
        return completed

    def execute(self) -> int:
        """The whole sequence; exit status 0 on a completed mission.

        In service mode: mission after mission (``serve``).
        """
        if self.opt.service:
            return self.serve()
        config = None
        io: InspectionIO | None = None
        try:
            self.connect()
            self.check_health()
            if not self.take_stock():
                self.follow_requests()
                raise CompanionError("vehicle armed at companion start: not flown")
            config = self.controller_config()
            plan = self.prepare(config)
            io = self._inspection_io(plan) if self.opt.camera is not None else None
            self.say(f"Ready: {len(plan.legs)} legs; waiting for start")
            self.wait_for("the start command", lambda: self.start_requested,
                          timeout_s=FOREVER_S)
            return 0 if self.fly_mission(config, plan, io) else 3
        except CompanionError as exc:
            self.say(f"Companion stopped: {exc}", M.MAV_SEVERITY_ERROR)
            log.error("%s", exc)
            if config is not None and not (self.run.directory / "summary.json").exists():
                self.summary(config, completed=False)
            return 2
        finally:
            if io is not None:
                io.close()
            self.run.close()
            self.close()

    def serve(self) -> int:
        """Mission after mission from one process start, until ``missions`` flights
        (or for ever). A start is needed for each; a reboot or a lost link resets."""
        flights = 0
        io: InspectionIO | None = None
        used = False  # the current run folder holds a flight
        try:
            while self.opt.missions is None or flights < self.opt.missions:
                if used:
                    self._next_run()
                    used = False
                try:
                    self.connect(timeout_s=FOREVER_S)
                    self.check_health(timeout_s=FOREVER_S)
                    if not self.take_stock():
                        self.awaiting_disarm = True
                        try:
                            self.wait("the vehicle to be disarmed",
                                      lambda: not self.view.armed, timeout_s=FOREVER_S)
                        finally:
                            self.awaiting_disarm = False
                        self.start_requested = False  # a start while it was armed is void
                        self.say("Vehicle disarmed: waiting for a new start")
                    config = self.controller_config()
                    try:
                        plan = self.prepare(config)
                    except CompanionError as exc:
                        self.say(f"Companion stopped: {exc}", M.MAV_SEVERITY_ERROR)
                        self.start_requested = False
                        self.wait("a start to read the mission again",
                                  lambda: self.start_requested, timeout_s=FOREVER_S)
                        self.start_requested = False
                        continue
                    if io is None and self.opt.camera is not None:
                        io = self._inspection_io(plan)
                    elif io is not None:
                        io.new_flight(self.run.directory)
                    self.say(f"Ready: {len(plan.legs)} legs; waiting for start")
                    self.wait("the start command", lambda: self.start_requested,
                              timeout_s=FOREVER_S)
                    self.start_requested = False
                    used = True
                    self.fly_mission(config, plan, io)
                    flights += 1
                except LinkLostError as exc:
                    self.say(f"Link: {exc}; waiting for the autopilot again",
                             M.MAV_SEVERITY_WARNING)
                    self.reset_view()
                    self.requests.clear()
                    self.start_requested = False
                except CompanionError as exc:
                    self.say(f"Companion stopped: {exc}", M.MAV_SEVERITY_ERROR)
                    log.error("%s", exc)
                    self.start_requested = False
            return 0
        finally:
            if io is not None:
                io.close()
            self.run.close()
            self.close()

    def _inspection_io(self, plan: FlightPlan) -> InspectionIO:
        origin, home_enu, _ = self.home()
        spec = self.opt.camera
        assert spec is not None
        info = None
        if self.opt.camera_info is not None:
            try:
                info = load_camera_info(self.opt.camera_info)
            except ValueError as exc:
                raise CompanionError(f"--camera-info {exc}") from None
        # The conductor's plane in the local frame: from the camera and the altitude
        # above it, which is the estimate's height less this.
        line_z = self.opt.line_height_m + (float(home_enu[2]) if self.opt.line_datum == "home"
                                           else 0.0)
        annotated = FrameSender(port=self.opt.annotated_port) \
            if self.opt.annotated_port is not None else None
        # The known line (--world) ranks the lines at acquisition, as wide as the
        # declared estimate's error (companion.known_line_prior).
        known = self.opt.clearance.line if self.opt.clearance is not None else None
        pipeline = PerceptionPipeline(PerceptionConfig(
            line_height_m=line_z, ground_z_m=plan.ground_z_m, camera_info=info,
            known_line=known, known_line_sigma_m=acquisition_sigma_m(self.opt.estimate)))
        if not pipeline.warm_up():
            log.warning("the vision's warm-up frame did not take every path at %dx%d: "
                        "some kernels may compile in flight", pipeline.config.camera.width_px,
                        pipeline.config.camera.height_px)
        source = open_camera(spec)
        io = InspectionIO(self.conn, self.run.directory, source, pipeline, origin,
                          self._pose, annotated=annotated, home_z_m=float(home_enu[2]),
                          vehicle_time_at=self._vehicle_time_at if spec.live_clock else None)
        io.start()
        try:  # (the warm-up did not read the link: no silence check on the backlog)
            self.wait_for(f"a first frame from the camera ({spec.describe()})",
                          lambda: io.last_frame_s is not None or
                          (source.status.error is not None and not source.status.open),
                          timeout_s=self.opt.camera_first_frame_s,
                          detail=lambda: source.status.error or "nothing received")
        except CompanionError:
            io.close()
            raise
        if io.last_frame_s is None:
            io.close()
            raise CompanionError(f"camera {spec.describe()}: {source.status.error}")
        calibrated = f", calibration {self.opt.camera_info.name}" if info else ""
        self.say(f"Camera: {spec.describe()}{calibrated}, line at {line_z:.2f} m "
                 f"(local z, {self.opt.line_height_m:g} m above {self.opt.line_datum})")
        return io

    def _vehicle_time_at(self, wall_s: float) -> float | None:
        """Vehicle time at a host monotonic instant (a live camera's stamp)."""
        for clock in (self.clock, self.telemetry_clock):
            t = clock.now(wall_s)
            if t is not None:
                return t
        return None

    def _pose(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The newest estimate (read by the vision thread: references, no copies)."""
        state, q = self.view.state, self.view.q_wxyz
        if state is None or q is None:
            return None
        return state.time_s, state.pos_enu_m, q

    def _yaw(self) -> float:
        q = self.view.q_wxyz
        return quat_to_euler(q)[2] if q is not None else 0.5 * math.pi

