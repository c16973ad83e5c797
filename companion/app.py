"""The companion over MAVLink: connect, check, download, wait for start, fly, land.

Sequence (each step announced by STATUSTEXT from component 191 and written to
``runs/<id>/events.jsonl``):

1. Wait for an autopilot heartbeat; detect PX4 or ArduPilot; ask for the telemetry it
   needs (SET_MESSAGE_INTERVAL; LOCAL_POSITION_NED at the control rate).
2. Wait for health: SYS_STATUS GPS present and healthy, the pre-arm bit, a home position.
3. Read the hover thrust parameter, download the mission, plan it. A mission that cannot
   be flown (no items, NaN coordinates, a speed at or above M) is refused here, before
   anything is armed, with the reason.
4. Wait for MAV_CMD_MISSION_START addressed to component 191 (from the GCS), or start
   at once with ``--start``. Commands to 191 are acknowledged.
5. Stream setpoints, then switch to OFFBOARD (PX4) / GUIDED (ArduPilot) and confirm it
   in the heartbeat; arm if ``--arm`` was given, else wait for the operator to arm.
6. Fly the finite-time law on every LOCAL_POSITION_NED (the vehicle's clock, so the
   same at any ``--speedup``); tracking errors go out as NAMED_VALUE_FLOAT.
   If anybody else changes the mode, stop commanding at once.
7. After touchdown send zero thrust until the autopilot disarms (it does after landing);
   if it does not, ask for its LAND mode. Write summary.json.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import ArduPilot
from companion.connection import Connection
from companion.control_law import FiniteTimeGains
from companion.controller import ControllerConfig, ControlOutput, VehicleState, control_step
from companion.inspection import InspectionConfig, InspectionFlight, Perception
from companion.inspection_io import InspectionIO, StreamSource
from companion.metrics import inspection_summary, tracking_metrics
from companion.mission_flight import FlightPlan, MissionFlight, plan_flight
from companion.perception import PerceptionConfig, PerceptionPipeline
from companion.run_log import RunLog, read_telemetry, telemetry_row
from companion.trajectory import Trajectory
from companion.vehicle_link import CompanionError, VehicleLink
from companion.vision import DEFAULT_LINE_HEIGHT_M
from missions.camera_stream import FrameSender
from missions.frames import quat_to_euler
from missions.mission import MissionError

M = mavlink2
log = logging.getLogger("companion")
WATCHDOG_S = 3.0  # wall seconds without vehicle telemetry: link lost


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
    timeout_s: float = 60.0  # wall seconds for each waiting step before giving up
    camera_port: int | None = None  # SITL camera stream: enables the inspection protocol
    annotated_port: int | None = None  # annotated frames to the GCS
    line_height_m: float = DEFAULT_LINE_HEIGHT_M
    protocol: InspectionConfig = field(default_factory=InspectionConfig)


class Companion(VehicleLink):
    """The sequence of the module docstring, on top of the link."""

    def __init__(self, options: Options) -> None:
        self.opt = options
        run = RunLog.create(options.runs_dir, options.run_id)
        super().__init__(Connection(options.url, baud=options.baud, tlog=run.tlog_path), run,
                         timeout_s=options.timeout_s)
        self.start_requested = options.start
        self.plan: FlightPlan | None = None
        self.plan_error: str | None = None

    def handle_command(self, msg: mavlink2.MAVLink_message) -> int:
        """MISSION_START (from the GCS, to component 191) starts the mission."""
        if msg.command != M.MAV_CMD_MISSION_START:
            return M.MAV_RESULT_UNSUPPORTED
        if self.plan is None:
            reason = self.plan_error or "not ready"
            self.say(f"Start refused: {reason}"[:50], M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_TEMPORARILY_REJECTED if self.plan_error is None \
                else M.MAV_RESULT_DENIED
        self.start_requested = True
        return M.MAV_RESULT_ACCEPTED

    # --- steps ------------------------------------------------------------------------------

    def connect(self) -> None:
        self.say(f"Companion: waiting for an autopilot on {self.opt.url}")
        self.wait_for("an autopilot heartbeat", lambda: self.view.heartbeat is not None)
        assert self.dialect is not None
        self.say(f"Autopilot: {self.dialect.name}, system {self.conn.target_system}")
        for msg_id, rate in self.dialect.streams.items():
            if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                rate = self.opt.rate_hz
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate, retries=1)

    def check_health(self) -> None:
        self.say("Waiting for vehicle health")
        self.wait_for("vehicle health", lambda: self.view.healthy[0],
                      detail=lambda: self.view.healthy[1])
        self.say("Vehicle healthy")

    def controller_config(self) -> ControllerConfig:
        assert self.dialect is not None
        hover = self.read_param(self.dialect.hover_thrust_param)
        if isinstance(self.dialect, ArduPilot):
            self.dialect.configure(self.read_param("GUID_OPTIONS"))
        if hover is None or not 0.05 < hover < 0.95:
            raise CompanionError(f"hover thrust {self.dialect.hover_thrust_param} unreadable "
                                 f"or implausible: {hover}")
        return ControllerConfig(gains=self.opt.gains, hover_thrust=float(hover),
                                max_tilt_rad=math.radians(self.opt.max_tilt_deg),
                                control_rate_hz=self.opt.rate_hz)

    def prepare(self, config: ControllerConfig) -> FlightPlan:
        mission = self.download_mission()
        self.say(f"Mission downloaded: {len(mission)} items")
        origin, home_enu, home_alt = self.home()
        assert self.view.state is not None
        try:
            plan = plan_flight(mission, origin=origin, home_alt_amsl_m=home_alt,
                               home_enu_m=home_enu, start_enu_m=self.view.state.pos_enu_m,
                               config=config)
        except MissionError as exc:
            self.plan_error = str(exc)
            raise CompanionError(f"mission refused: {exc}") from None
        self.plan = plan
        return plan

    def enter_offboard(self, config: ControllerConfig, yaw_rad: float) -> None:
        """Stream a hold-here setpoint (PX4 wants a stream first), then switch mode."""
        assert self.dialect is not None and self.view.state is not None
        hold = Trajectory.from_waypoints(self.view.state.pos_enu_m, [],
                                         t0_s=self.view.state.time_s)
        self.on_state = lambda s: self._send(control_step(s, hold, yaw_rad, config))
        start = self.vehicle_time_s
        self.wait_for("setpoints to stream", lambda: self.vehicle_time_s - start >= 1.0)
        mode = self.dialect.offboard_mode()
        result = self.command(M.MAV_CMD_DO_SET_MODE, mode.base_mode, mode.custom_main,
                              mode.custom_sub)
        if result != M.MAV_RESULT_ACCEPTED:
            raise CompanionError(f"{self.dialect.name} refused the offboard mode "
                                 f"(result {result})")
        self.wait_for("the offboard mode in the heartbeat",
                      lambda: self.dialect.is_offboard(self.view.heartbeat))
        self.say(f"Mode {self.dialect.mode_name(self.view.heartbeat)}: companion in control")

    def arm(self) -> None:
        if self.view.armed:
            return
        if self.opt.arm:
            result = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            self.say(f"Arm request: {'accepted' if result == 0 else f'refused ({result})'}")
            if result != M.MAV_RESULT_ACCEPTED:
                raise CompanionError(f"arming refused (result {result})")
        else:
            self.say("Waiting for the operator to arm")
        self.wait_for("arming", lambda: self.view.armed)

    def _send(self, out: ControlOutput) -> None:
        assert self.dialect is not None
        if not (np.all(np.isfinite(out.setpoint.q_wxyz)) and math.isfinite(out.thrust)):
            self.say("Setpoint not finite: not sent", M.MAV_SEVERITY_CRITICAL)
            return
        self.conn.send(self.dialect.setpoint(
            out, time_boot_ms=self.view.time_boot_ms, target_system=self.conn.target_system,
            target_component=self.conn.target_component))

    def fly(self, flight: MissionFlight | InspectionFlight,
            io: InspectionIO | None = None) -> bool:
        """Fly until landed and disarmed; False if someone else took control.

        With ``io`` (a camera) the flight is an InspectionFlight: each new frame's
        perception goes to the next control step, captures are saved and announced.
        """
        assert self.dialect is not None and self.view.state is not None
        flight.start(self.view.state)
        last_errors_s = -math.inf
        taken_over = False
        inspection = flight if isinstance(flight, InspectionFlight) else None
        mission = inspection.mission if inspection else flight
        perception: Perception | None = None

        def step(state: VehicleState) -> None:
            nonlocal last_errors_s, taken_over
            if taken_over:
                return
            if not self.dialect.is_offboard(self.view.heartbeat):
                taken_over = True
                self.say(f"Mode changed to {self.dialect.mode_name(self.view.heartbeat)}: "
                         "companion stops", M.MAV_SEVERITY_WARNING)
                return
            nonlocal perception
            if inspection is not None:
                out = inspection.step(state, perception)
                perception = None  # each frame's perception is used once
            else:
                out = mission.step(state)
            self._send(out)
            self.run.row(telemetry_row(state, out, phase=flight.phase,
                                       mode=self.dialect.mode_name(self.view.heartbeat),
                                       armed=self.view.armed))
            for event in mission.events:
                self.say(event.text, phase=event.phase)
            mission.events.clear()
            if inspection is not None:
                for event in inspection.events:
                    self.say(event.text, state=event.state, **event.data)
                inspection.events.clear()
                if io is not None:
                    io.captures(inspection, time_boot_ms=self.view.time_boot_ms)
            if state.time_s - last_errors_s >= 0.1:
                last_errors_s = state.time_s
                for axis, value in zip("xyz", out.error_m, strict=True):
                    self.conn.send(M.MAVLink_named_value_float_message(
                        self.view.time_boot_ms, f"err_{axis}".encode(), float(value)))

        self.on_state = step
        landed_at: float | None = None
        asked_land = False
        while self.view.armed and not taken_over:
            self.pump()
            if io is not None and inspection is not None:
                io.state_text = f"{inspection.state.value} {inspection.phase}"
                perception = io.take(self.vehicle_time_s) or perception
            if time.monotonic() - self.view.last_rx_wall_s > WATCHDOG_S:
                self.say("Vehicle telemetry lost", M.MAV_SEVERITY_CRITICAL)
                self.wait_for("vehicle telemetry", lambda: time.monotonic() -
                              self.view.last_rx_wall_s < 1.0, timeout_s=3600.0)
            if mission.landed and landed_at is None:
                landed_at = self.vehicle_time_s
            if landed_at is not None and not asked_land and self.vehicle_time_s - landed_at > 5.0:
                mode = self.dialect.land_mode()
                self.say("Still armed after touchdown: asking for LAND")
                self.command(M.MAV_CMD_DO_SET_MODE, mode.base_mode, mode.custom_main,
                             mode.custom_sub)
                asked_land = True
        self.on_state = None
        if not taken_over:
            self.say("Disarmed: mission complete")
        return not taken_over

    def summary(self, config: ControllerConfig, *, completed: bool,
                inspection: InspectionFlight | None = None,
                io: InspectionIO | None = None) -> dict:
        self.run.close()
        columns = read_telemetry(self.run.directory / "telemetry.csv")
        limit = tuple(config.gains.speed_limit)
        metrics = tracking_metrics(columns, speed_limit_m_s=limit)
        summary = {"pilot": "finite-time", "transport": "mavlink", "url": self.opt.url,
                   "autopilot": self.dialect.name if self.dialect else None,
                   "completed": completed, "landed": completed, "disarmed": not self.view.armed,
                   "rate_hz": self.opt.rate_hz, "gamma2": config.gains.gamma2,
                   "metrics": metrics, "bad_messages": self.conn.bad_messages}
        if inspection is not None:
            summary["inspection"] = inspection_summary(inspection, columns, limit)
            summary["inspection"]["frames"] = io.frames if io else 0
        self.run.summary(summary)
        return summary

    def execute(self) -> int:
        """The whole sequence; exit status 0 on a completed mission."""
        config = None
        io: InspectionIO | None = None
        try:
            self.connect()
            self.check_health()
            config = self.controller_config()
            plan = self.prepare(config)
            io = self._inspection_io(plan) if self.opt.camera_port is not None else None
            self.say(f"Ready: {len(plan.legs)} legs; waiting for start")
            self.wait_for("the start command", lambda: self.start_requested, timeout_s=1e9)
            self.say("Start")
            yaw = self._yaw()
            flight = InspectionFlight(plan, config, self.opt.protocol, yaw_rad=yaw) if io \
                else MissionFlight(plan, config, yaw_rad=yaw)
            self.enter_offboard(config, yaw)
            self.arm()
            completed = self.fly(flight, io) and flight.landed
            self.summary(config, completed=completed,
                         inspection=flight if io else None, io=io)
            return 0 if completed else 3
        except CompanionError as exc:
            self.say(f"Companion stopped: {exc}"[:50], M.MAV_SEVERITY_ERROR)
            log.error("%s", exc)
            if config is not None:
                self.summary(config, completed=False)
            return 2
        finally:
            if io is not None:
                io.close()
            self.run.close()
            self.conn.close()

    def _inspection_io(self, plan: FlightPlan) -> InspectionIO:
        origin, home_enu, _ = self.home()
        source = StreamSource(self.opt.camera_port)
        annotated = FrameSender(port=self.opt.annotated_port) \
            if self.opt.annotated_port is not None else None
        pipeline = PerceptionPipeline(PerceptionConfig(line_height_m=self.opt.line_height_m,
                                                       ground_z_m=plan.ground_z_m))
        pipeline.warm_up()
        self.say(f"Camera: UDP {self.opt.camera_port}, line at {self.opt.line_height_m} m")
        io = InspectionIO(self.conn, self.run.directory, source, pipeline, origin,
                          self._pose, annotated=annotated, home_z_m=float(home_enu[2]))
        io.start()
        return io

    def _pose(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The newest estimate (read by the vision thread: references, no copies)."""
        state, q = self.view.state, self.view.q_wxyz
        if state is None or q is None:
            return None
        return state.time_s, state.pos_enu_m, q

    def _yaw(self) -> float:
        q = self.view.q_wxyz
        return quat_to_euler(q)[2] if q is not None else 0.5 * math.pi
