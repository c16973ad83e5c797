"""The lockstep runner: the SITL vehicle and the companion core in one process, no sockets.

The same objects as the multi-process stack (``sitl.autopilot.Autopilot`` with its
vehicle, attitude loop and estimator; ``companion.mission_flight.MissionFlight`` with
the finite-time law), wired directly: the companion reads the autopilot's estimate
(what LOCAL_POSITION_NED would carry) after each control period and its attitude
setpoint is flown from the next tick on, the one-tick latency of the real link.
Deterministic for a seed (SIM_SEED). The engine for tests, campaigns and benchmarks.

Two pilots fly the same mission: ``fly_finite_time`` (the paper's law, offboard) and
``fly_auto_mission`` (the autopilot's own PX4-style cascade in AUTO.MISSION), so that
they can be compared on the same vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.controller import ControllerConfig, ControlOutput, VehicleState, control_step
from companion.inspection import InspectionConfig, InspectionFlight, Perception
from companion.metrics import tracking_metrics
from companion.mission_flight import MissionFlight, plan_flight
from companion.run_log import RunLog, telemetry_row
from companion.trajectory import Trajectory
from missions.frames import DEFAULT_ORIGIN, GeodeticOrigin, quat_to_euler
from missions.mission import Command, Mission
from sitl.autopilot import AttitudeTarget, Autopilot, FlightMode
from sitl.dynamics import I_POS, I_QUAT, I_VEL
from sitl.params import ParamStore


@dataclass(frozen=True)
class Scene:
    """Where the vehicle starts and what the ground looks like (until worlds are wired)."""

    spawn_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spawn_yaw_rad: float = 0.5 * math.pi
    ground_height_m: Callable[[float, float], float] | None = None
    origin: GeodeticOrigin = DEFAULT_ORIGIN


@dataclass
class RunResult:
    rows: list[dict[str, Any]]
    metrics: dict[str, Any]
    landed: bool
    disarmed: bool
    events: list[tuple[float, str]] = field(default_factory=list)
    inspection: InspectionFlight | None = None  # with perception: the protocol's record

    def column(self, name: str) -> np.ndarray:
        return np.array([r.get(name, np.nan) for r in self.rows], dtype=float)


def _state(ap: Autopilot) -> VehicleState:
    return VehicleState(ap.time_s, ap.est.pos_enu_m.copy(), ap.est.vel_enu_m_s.copy(),
                        ap.on_ground)


PerceptionFn = Callable[[Autopilot], Perception | None]


def fly_finite_time(
    mission: Mission, scene: Scene, *, params: dict[str, float] | None = None,
    config: ControllerConfig | None = None, max_time_s: float = 120.0,
    run_dir: Path | None = None, settle_s: float = 1.0,
    perception: PerceptionFn | None = None, perception_rate_hz: float = 30.0,
    protocol: InspectionConfig | None = None,
) -> RunResult:
    """Fly a mission with the companion's finite-time law in OFFBOARD, until disarmed.

    With ``perception`` (called at ``perception_rate_hz`` of simulated time, e.g. camera
    + vision), the interruption protocol flies it (``companion.inspection``).
    """
    ap = Autopilot(ParamStore(params or {}), origin=scene.origin, spawn_enu_m=scene.spawn_enu_m,
                   spawn_yaw_rad=scene.spawn_yaw_rad, ground_height_m=scene.ground_height_m)
    config = config or ControllerConfig(hover_thrust=ap.params["MPC_THR_HOVER"])
    ticks_per_control = max(1, round(1.0 / (config.control_rate_hz * ap.tick_s)))
    plan = plan_flight(mission, origin=scene.origin, home_alt_amsl_m=ap.home_alt_amsl_m,
                       home_enu_m=ap.home_enu_m, start_enu_m=ap.est.pos_enu_m, config=config)
    yaw = quat_to_euler(ap.est.q_wxyz)[2]
    inspection = InspectionFlight(plan, config, protocol, yaw_rad=yaw) if perception else None
    mission_flight = inspection.mission if inspection else MissionFlight(plan, config,
                                                                         yaw_rad=yaw)
    log = RunLog.create(run_dir.parent, run_dir.name) if run_dir else None
    rows: list[dict[str, Any]] = []
    events: list[tuple[float, str]] = []

    def send(out: ControlOutput) -> None:
        ap.offboard_attitude(AttitudeTarget(out.setpoint.q_wxyz, out.thrust))

    # PX4's order: stream setpoints, then switch to OFFBOARD, then arm.
    hold = Trajectory.from_waypoints(ap.est.pos_enu_m, [], t0_s=ap.time_s)
    for i in range(round(settle_s / ap.tick_s)):
        if i % ticks_per_control == 0:
            send(control_step(_state(ap), hold, yaw, config))
        ap.tick()
    if not ap.set_mode(FlightMode.OFFBOARD).ok or not ap.arm().ok:
        raise RuntimeError(f"offboard/arm refused: {[t.text for t in ap.texts]}")
    if inspection:
        inspection.start(_state(ap))
    else:
        mission_flight.start(_state(ap))
    ticks_per_frame = max(1, round(1.0 / (perception_rate_hz * ap.tick_s)))
    seen: Perception | None = None
    n = 0
    while ap.time_s < max_time_s and ap.armed:
        if perception is not None and n % ticks_per_frame == 0:
            seen = perception(ap)
        if n % ticks_per_control == 0:
            state = _state(ap)
            out = inspection.step(state, seen) if inspection else mission_flight.step(state)
            seen = None  # each perception is used once, as a frame would be
            send(out)
            phase = inspection.phase if inspection else mission_flight.phase
            row = telemetry_row(state, out, phase=phase, mode=ap.mode.value, armed=ap.armed)
            _add_truth(row, ap)
            rows.append(row)
            if log:
                log.row(row)
        ap.tick()
        n += 1
        if mission_flight.events:  # rare: skip the call on the other ticks
            _collect(mission_flight.events, events, log, "phase")
        if inspection and inspection.events:
            _collect(inspection.events, events, log, "protocol")
    result = _finish(rows, events, mission_flight.landed, not ap.armed, config, log)
    if inspection:
        result.inspection = inspection
    return result


def _add_truth(row: dict[str, Any], ap: Autopilot) -> None:
    """The true position and velocity beside the estimate (what a conductor nearby and a
    speed limit are really about)."""
    x = ap.vehicle.state
    row["true_x"], row["true_y"], row["true_z"] = x[I_POS:I_POS + 3].tolist()
    row["true_vx"], row["true_vy"], row["true_vz"] = x[I_VEL:I_VEL + 3].tolist()
    _, qx, qy, _ = x[I_QUAT:I_QUAT + 4].tolist()
    row["true_tilt_deg"] = math.degrees(math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (qx * qx +
                                                                            qy * qy)))))


def _collect(source: list, events: list[tuple[float, str]], log: RunLog | None,
             kind: str) -> None:
    for event in source:
        events.append((event.time_s, event.text))
        if log:
            data = {"phase": event.phase} if kind == "phase" else \
                {"state": event.state, **event.data}
            log.event(event.time_s, kind, text=event.text, **data)
    source.clear()


_METRIC_COLUMNS = frozenset(("time_s", "armed", "err_x", "err_y", "err_z", "vel_x", "vel_y",
                             "vel_z"))  # what companion.metrics.tracking_metrics reads


def _finish(rows: list[dict[str, Any]], events: list[tuple[float, str]], landed: bool,
            disarmed: bool, config: ControllerConfig, log: RunLog | None) -> RunResult:
    # Only the columns the metrics read (of those the first row has, as before).
    columns = {k: np.array([r.get(k, np.nan) for r in rows]) for k in rows[0]
               if k in _METRIC_COLUMNS} if rows else {}
    columns["phase"] = np.array([r["phase"] for r in rows], dtype=str)
    metrics = tracking_metrics(columns, speed_limit_m_s=tuple(config.gains.speed_limit))
    result = RunResult(rows, metrics, landed, disarmed, events)
    if log:
        log.summary({"metrics": metrics, "landed": landed, "disarmed": disarmed,
                     "pilot": "finite-time" if "err_x" in rows[0] else "cascade"})
        log.close()
    return result


def fly_auto_mission(
    mission: Mission, scene: Scene, *, params: dict[str, float] | None = None,
    max_time_s: float = 120.0, control_rate_hz: float = 50.0, run_dir: Path | None = None,
) -> RunResult:
    """Fly the same mission with the autopilot's own cascade (AUTO.MISSION), logged alike.

    The reference of each sample is the cascade's own position setpoint (its
    trajectory generator's output), so the errors measure tracking, as for the
    finite-time law; the horizontal phase is the leg between the two inspection
    waypoints (the two NAV_WAYPOINT items).
    """
    ap = Autopilot(ParamStore(params or {}), origin=scene.origin, spawn_enu_m=scene.spawn_enu_m,
                   spawn_yaw_rad=scene.spawn_yaw_rad, ground_height_m=scene.ground_height_m)
    ap.set_mission(list(mission.items))
    if not ap.set_mode(FlightMode.MISSION).ok or not ap.arm().ok:
        raise RuntimeError(f"mission/arm refused: {[t.text for t in ap.texts]}")
    waypoints = [i for i, it in enumerate(mission.items) if it.command == Command.NAV_WAYPOINT]
    inspect_seq = waypoints[-1] if len(waypoints) >= 2 else None
    ticks_per_sample = max(1, round(1.0 / (control_rate_hz * ap.tick_s)))
    log = RunLog.create(run_dir.parent, run_dir.name) if run_dir else None
    rows: list[dict[str, Any]] = []
    n = 0
    landed_once = False
    while ap.time_s < max_time_s and ap.armed:
        ap.tick()
        n += 1
        landed_once |= ap.on_ground and n > 250
        if n % ticks_per_sample:
            continue
        state = _state(ap)
        phase = "inspect" if ap.mission_current == inspect_seq else f"item{ap.mission_current}"
        row = telemetry_row(state, None, phase=phase, mode=ap.mode.value, armed=ap.armed)
        _add_truth(row, ap)
        sp = ap.position_sp
        if sp is not None and sp.pos_enu_m is not None:
            for i, axis in enumerate("xyz"):
                ref = float(sp.pos_enu_m[i])
                if math.isfinite(ref):
                    row[f"ref_{axis}"] = ref
                    row[f"err_{axis}"] = ref - float(state.pos_enu_m[i])
        rows.append(row)
        if log:
            log.row(row)
    config = ControllerConfig()
    return _finish(rows, [], landed_once, not ap.armed, config, log)
