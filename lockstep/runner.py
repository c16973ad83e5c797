"""The lockstep runner: the SITL vehicle and the companion core in one process, no sockets.

The same objects as the multi-process stack (``sitl.autopilot.Autopilot`` with its
vehicle, attitude loop and estimator; the companion's pilot core ``companion.pilot.Pilot``
around ``companion.mission_flight.MissionFlight`` and the finite-time law, the very loop
the MAVLink app runs), wired directly: the pilot reads the autopilot's estimate (what
LOCAL_POSITION_NED would carry) after each control period, with the simulated time as its
clock, and its attitude setpoint is flown from the next tick on, the one-tick latency of
the real link; its requests (hold, LAND, disarm) are asked of the autopilot directly.
Deterministic for a seed (SIM_SEED). The engine for tests, campaigns and benchmarks.

Two pilots fly the same mission: ``fly_finite_time`` (the paper's law, offboard) and
``fly_auto_mission`` (the autopilot's own PX4-style cascade in AUTO.MISSION), so that
they can be compared on the same vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import repeat
from operator import itemgetter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.clearance import (
    DEFAULT_CLEARANCE_COVERAGE,
    DEFAULT_MIN_CLEARANCE_M,
    ClearanceRule,
    KnownLine,
)
from companion.controller import ControllerConfig, VehicleState, use_compiled_core
from companion.inspection import InspectionConfig, InspectionFlight, Perception
from companion.metrics import tracking_metrics
from companion.mission_camera import FlightCamera, camera_step
from companion.mission_flight import MissionFlight, plan_flight
from companion.pilot import (
    EventKind,
    Landing,
    Outcome,
    Pilot,
    PilotEvent,
    Supervision,
    VehicleStatus,
)
from companion.rangefinder import downward_range_m
from companion.run_log import RunLog, telemetry_row
from companion.trajectory import waypoints_from_mission
from lockstep.link_model import LinkModel, LinkQuality
from missions.collision import Obstacles
from missions.frames import DEFAULT_ORIGIN, GeodeticOrigin, quat_to_euler
from missions.mission import Command, Mission
from sitl import telemetry
from sitl.autopilot import AttitudeTarget, Autopilot, FlightMode
from sitl.dynamics import I_POS, I_QUAT, I_VEL
from sitl.mission_camera import SavedImage
from sitl.params import ParamStore
from sitl.vehicle import Crash

if TYPE_CHECKING:
    from lockstep.camera_perception import LockstepCamera


@dataclass(frozen=True)
class Scene:
    """Where the vehicle starts, what the ground looks like and what is solid."""

    spawn_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spawn_yaw_rad: float = 0.5 * math.pi
    ground_height_m: Callable[[float, float], float] | None = None
    origin: GeodeticOrigin = DEFAULT_ORIGIN
    obstacles: Obstacles | None = None  # the world's conductors, pylons, objects


@dataclass(frozen=True)
class Link:
    """The companion link of a lockstep flight: each direction late and lossy (seeded)."""

    down: LinkQuality = field(default_factory=LinkQuality)  # states to the companion
    up: LinkQuality = field(default_factory=LinkQuality)  # setpoints to the vehicle
    seed: int = 0
    uplink_known: bool = True  # the companion knows the uplink's delay (TIMESYNC)

    @classmethod
    def symmetric(cls, delay_s: float, *, jitter_s: float = 0.0, loss: float = 0.0,
                  seed: int = 0, uplink_known: bool = True) -> Link:
        quality = LinkQuality(delay_s=delay_s, jitter_s=jitter_s, loss=loss)
        return cls(quality, quality, seed, uplink_known)


@dataclass
class RunResult:
    rows: list[dict[str, Any]]
    metrics: dict[str, Any]
    landed: bool
    disarmed: bool
    events: list[tuple[float, str]] = field(default_factory=list)
    inspection: InspectionFlight | None = None  # with perception: the protocol's record
    completed: bool = False  # landed and disarmed under the companion's control
    outcome: Outcome | None = None  # the pilot's, with its reason
    pilot_events: list[PilotEvent] = field(default_factory=list)  # every event, typed
    final_mode: str = ""
    captures: list[SavedImage] = field(default_factory=list)  # the mission's camera items
    camera_findings: list[str] = field(default_factory=list)  # what they left undone
    hover_thrust_learned: float | None = None  # the finite-time flight's, at its end
    corrections_absorbed_m: float = 0.0  # its estimate corrections not flown at once
    crash: Crash | None = None  # the vehicle touched a solid: the flight ended there
    min_clearance_true_m: float | None = None  # to the conductors, armed, the SITL's 50 Hz

    def column(self, name: str) -> np.ndarray:
        return np.array([r.get(name, np.nan) for r in self.rows], dtype=float)


def _state(ap: Autopilot) -> VehicleState:
    est = ap.est
    return VehicleState(ap.time_s, est.pos_enu_m.copy(), est.vel_enu_m_s.copy(), ap.on_ground,
                        _range_m(ap))


def _range_m(ap: Autopilot) -> float | None:
    """The downward rangefinder as the companion reads it over MAVLink (None without
    one, SIM_RNG_MAX 0): the SITL's DISTANCE_SENSOR, through the companion's parser."""
    msg = telemetry.distance_sensor(ap, telemetry.Clock(ap.time_s, 0))
    return None if msg is None else downward_range_m(msg)


PerceptionFn = Callable[[Autopilot], Perception | None]
# Frames start this long before the inspection leg: the line comes into view at the end of
# the climb, and the tracker and the object debouncer (3 of 5 frames) lock on in well
# under it; the protocol's "line lost" (1 s) counts from the leg's start.
PERCEPTION_LEAD_S = 1.0
# The frame rate of the camera + vision in lockstep: the SITL's stream, 30 fps. Detection
# alone would allow 15 Hz, but the protocol slews its correction toward the line by
# correction_rate x the control period on each step that brings a frame, so fewer frames
# would fly a slower correction than the companion does on the stream (docs/campaigns.md,
# "Speed").
PERCEPTION_RATE_HZ = 30.0


_STATUSES: dict[tuple[bool, FlightMode], VehicleStatus] = {}  # (frozen: shared)


def _status(ap: Autopilot) -> VehicleStatus:
    """What the heartbeat would say (one object per armed state and mode, made once)."""
    key = (ap.armed, ap.mode)
    status = _STATUSES.get(key)
    if status is None:
        status = _STATUSES[key] = VehicleStatus(
            armed=ap.armed, in_companion_mode=ap.mode == FlightMode.OFFBOARD, mode=ap.mode.value)
    return status


def _act(ap: Autopilot, event: PilotEvent) -> None:
    """What the MAVLink app asks of the autopilot for an event, asked directly."""
    if event.kind is EventKind.HOLD:
        ap.set_mode(FlightMode.HOLD)
    elif event.kind is EventKind.LAND_REQUEST:
        ap.set_mode(FlightMode.LAND)
    elif event.kind is EventKind.DISARM_REQUEST:
        ap.disarm()


def fly_finite_time(
    mission: Mission, scene: Scene, *, params: dict[str, float] | None = None,
    config: ControllerConfig | None = None, max_time_s: float = 120.0,
    run_dir: Path | None = None, settle_s: float = 1.0,
    perception: PerceptionFn | None = None, perception_rate_hz: float = PERCEPTION_RATE_HZ,
    protocol: InspectionConfig | None = None, supervision: Supervision | None = None,
    landing: Landing | None = None, disturb: Callable[[Autopilot], None] | None = None,
    state_of: Callable[[Autopilot], VehicleState | None] | None = None,
    link: Link | None = None, companion_dies_at_s: float | None = None,
    camera: LockstepCamera | None = None,
    min_clearance_m: float | None = DEFAULT_MIN_CLEARANCE_M,
    clearance_estimate: str | None = None,
    clearance_coverage: float = DEFAULT_CLEARANCE_COVERAGE,
    every_frame: bool = False,
) -> RunResult:
    """Fly a mission with the companion's pilot core (``companion.pilot``) in OFFBOARD,
    until the pilot is done (disarmed, holding or taken over) or ``max_time_s``.

    With ``perception`` (called at ``perception_rate_hz`` of simulated time, e.g. camera
    + vision), the interruption protocol flies it (``companion.inspection``). It is
    called only on the frames the protocol reads (``InspectionFlight.uses_perception``,
    from ``PERCEPTION_LEAD_S`` before the inspection leg; the rest would be thrown away
    unseen), or on every frame with ``every_frame`` (to score or save them all).
    ``disturb(ap)`` runs before every control step (a test's operator or fault);
    ``state_of(ap)`` replaces what the link would carry (None: nothing new arrived).
    ``link``: a late and lossy link both ways (``Link``); the companion is told the
    uplink's delay (as TIMESYNC's round trip tells it over MAVLink) unless
    ``link.uplink_known`` is False. ``companion_dies_at_s``: from then on the companion
    sends nothing (killed: SIGKILL, a crash, a cut cable) and the autopilot's failsafe
    has the vehicle; rows go on (phase "companion lost", no setpoint) until it disarms.
    ``camera``: the mission's camera and gimbal items carried out by the companion
    (``companion.mission_camera``), the images rendered and saved by it
    (``result.captures``); without it they are passed over, as before.
    ``min_clearance_m``: the companion's clearance rule against the scene's conductors
    (the known line, as ``--world`` gives it), before arming (MissionError) and in
    flight (hold); None: not checked (to fly into a conductor on purpose).
    ``clearance_estimate``: the kind of estimate the rule's margin covers (``--estimate``:
    gps, rtk, mocap; ``clearance_coverage`` sigmas of its position error beyond the
    minimum, ``companion.clearance``); None: the bare minimum.
    """
    use_compiled_core()  # the control step's arithmetic compiled (loaded once per process)
    ap = Autopilot(ParamStore(params or {}), origin=scene.origin, spawn_enu_m=scene.spawn_enu_m,
                   spawn_yaw_rad=scene.spawn_yaw_rad, ground_height_m=scene.ground_height_m,
                   obstacles=scene.obstacles)
    config = config or ControllerConfig(hover_thrust=ap.params["MPC_THR_HOVER"])
    ticks_per_control = max(1, round(1.0 / (config.control_rate_hz * ap.tick_s)))
    clearance = None
    if min_clearance_m is not None and scene.obstacles is not None:
        line = KnownLine.from_world(scene.obstacles.world)
        clearance = ClearanceRule(line, min_clearance_m) if clearance_estimate is None else \
            ClearanceRule.for_estimate(line, clearance_estimate, min_clearance_m=min_clearance_m,
                                       coverage=clearance_coverage)
    plan = plan_flight(mission, origin=scene.origin, home_alt_amsl_m=ap.home_alt_amsl_m,
                       home_enu_m=ap.home_enu_m, start_enu_m=ap.est.pos_enu_m, config=config,
                       clearance=clearance)
    yaw = quat_to_euler(ap.est.q_wxyz)[2]
    flight = InspectionFlight(plan, config, protocol, yaw_rad=yaw) if perception \
        else MissionFlight(plan, config, yaw_rad=yaw)
    landing = landing or Landing.after_autopilot_disarm(ap.params["COM_DISARM_LAND"])
    pilot = Pilot(flight, supervision=supervision, landing=landing,
                  start_enu_m=ap.est.pos_enu_m, start_time_s=ap.time_s, clearance=clearance)
    ap.camera.available = camera is not None
    flight_camera = FlightCamera.for_mission(mission, plan.legs, ap.camera.capability()) \
        if camera is not None else None
    log = RunLog.create(run_dir.parent, run_dir.name) if run_dir else None
    rows: list[dict[str, Any]] = []
    events: list[tuple[float, str]] = []
    record: list[PilotEvent] = []
    read = state_of or _state
    last_state: VehicleState | None = None
    link = link or Link()
    downlink: LinkModel[VehicleState] = LinkModel(link.down, seed=link.seed)
    uplink: LinkModel[AttitudeTarget] = LinkModel(link.up, seed=link.seed + 1)
    if link.uplink_known:
        pilot.uplink_s = link.up.delay_s + 0.5 * link.up.jitter_s
    perfect_down, perfect_up = link.down.perfect, link.up.perfect  # (frozen: read once)

    def carried(ap: Autopilot) -> VehicleState | None:
        """What arrives over the downlink now (the newest), None if nothing."""
        got = read(ap)
        if perfect_down:
            return got
        if got is not None:
            downlink.send(ap.time_s, got)
        arrived = [s for s in downlink.receive(ap.time_s)
                   if last_state is None or s.time_s > last_state.time_s]
        return max(arrived, key=lambda s: s.time_s) if arrived else None  # (reordered: old)

    def deliver() -> None:
        for target in uplink.receive(ap.time_s):
            ap.offboard_attitude(target)

    def control() -> None:
        nonlocal last_state, seen
        if disturb is not None:
            disturb(ap)
        got = carried(ap)
        last_state = got if got is not None else last_state
        status = _status(ap)
        result = pilot.step(last_state, seen, ap.time_s, status)
        out = result.setpoint
        if out is not None:
            target = AttitudeTarget(out.setpoint.q_wxyz, out.thrust)
            if perfect_up:
                ap.offboard_attitude(target)
            else:
                uplink.send(ap.time_s, target)
            seen = None  # each perception is used once, as a frame would be
            if result.phase is not None:
                row = telemetry_row(last_state, out, phase=result.phase, mode=status.mode,
                                    armed=status.armed, state_age_s=pilot.last_state_age_s)
                _add_truth(row, ap)
                rows.append(row)
                if log:
                    log.row(row)
        if flight_camera is not None and camera is not None and result.phase is not None \
                and last_state is not None:
            captures = camera_step(flight_camera, pilot.mission, last_state)
            camera.take(ap, captures, flight_camera.pitch_changes)
            flight_camera.pitch_changes.clear()
        for event in result.events:
            record.append(event)
            if event.kind in (EventKind.PHASE, EventKind.PROTOCOL):
                events.append((event.time_s, event.text))
            if log:
                log.event(event.time_s, event.kind.value, text=event.text, **event.data)
            _act(ap, event)

    # PX4's order: stream setpoints, then switch to OFFBOARD, then arm.
    seen: Perception | None = None
    lossy_uplink = not perfect_up
    for i in range(round(settle_s / ap.tick_s)):
        if i % ticks_per_control == 0:
            control()
        if lossy_uplink:
            deliver()
        ap.tick()
    if not ap.set_mode(FlightMode.OFFBOARD).ok or not ap.arm().ok:
        raise RuntimeError(f"offboard/arm refused: {[t.text for t in ap.texts]}")
    ticks_per_frame = max(1, round(1.0 / (perception_rate_hz * ap.tick_s)))
    n = 0
    dead = False
    done = pilot.done  # (it changes in control() only: read there, not on every tick)
    while ap.time_s < max_time_s and not done and not (dead and not ap.armed):
        dead = companion_dies_at_s is not None and ap.time_s >= companion_dies_at_s
        if perception is not None and n % ticks_per_frame == 0 and (
                every_frame or (isinstance(flight, InspectionFlight) and
                                flight.uses_perception(ap.time_s, lead_s=PERCEPTION_LEAD_S))):
            seen = perception(ap)
        if n % ticks_per_control == 0:
            if not dead:
                control()
                done = pilot.done
            else:
                row = telemetry_row(_state(ap), None, phase="companion lost",
                                    mode=ap.mode.value, armed=ap.armed)
                _add_truth(row, ap)
                rows.append(row)
        if lossy_uplink:
            deliver()
        ap.tick()
        n += 1
    if not pilot.done:
        pilot.abandon("the companion died" if dead else f"not finished after {max_time_s:g} s")
    if ap.crash is not None and pilot.outcome is not None:  # the truth the pilot cannot see
        pilot.outcome = Outcome(False, pilot.outcome.touched_down,
                                f"crashed: hit {ap.crash.contact.describe()}")
    result = _finish(rows, events, flight.landed, not ap.armed, config, log,
                     completed=bool(pilot.outcome and pilot.outcome.completed), ap=ap)
    result.pilot_events = record
    result.outcome = pilot.outcome
    result.final_mode = ap.mode.value
    if camera is not None and flight_camera is not None:
        result.captures = list(camera.saved)
        result.camera_findings = [f.reason for f in flight_camera.findings]
    result.hover_thrust_learned = pilot.mission.hover_thrust_estimate
    result.corrections_absorbed_m = pilot.mission.corrections.absorbed_m
    if isinstance(flight, InspectionFlight):
        result.inspection = flight
    return result


def _add_truth(row: dict[str, Any], ap: Autopilot) -> None:
    """The true position and velocity beside the estimate (what a conductor nearby and a
    speed limit are really about)."""
    x = ap.vehicle.state.tolist()  # one conversion, then list slices
    row["true_x"], row["true_y"], row["true_z"] = x[I_POS:I_POS + 3]
    row["true_vx"], row["true_vy"], row["true_vz"] = x[I_VEL:I_VEL + 3]
    _, qx, qy, _ = x[I_QUAT:I_QUAT + 4]
    row["true_tilt_deg"] = math.degrees(math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (qx * qx +
                                                                            qy * qy)))))


_METRIC_COLUMNS = frozenset(("time_s", "armed", "err_x", "err_y", "err_z", "vel_x", "vel_y",
                             "vel_z"))  # what companion.metrics.tracking_metrics reads


def _finish(rows: list[dict[str, Any]], events: list[tuple[float, str]], landed: bool,
            disarmed: bool, config: ControllerConfig, log: RunLog | None, *,
            completed: bool | None = None, ap: Autopilot) -> RunResult:
    # Only the columns the metrics read (of those the first row has, as before).
    # (map over dict.get: a list comprehension per column was a hundredth of a flight)
    columns = {k: np.array(list(map(dict.get, rows, repeat(k), repeat(np.nan))))
               for k in rows[0] if k in _METRIC_COLUMNS} if rows else {}
    columns["phase"] = np.array(list(map(itemgetter("phase"), rows)), dtype=str)
    metrics = tracking_metrics(columns, speed_limit_m_s=tuple(config.gains.speed_limit))
    result = RunResult(rows, metrics, landed, disarmed, events)
    result.completed = (landed and disarmed if completed is None else completed) \
        and ap.crash is None
    result.crash = ap.crash
    result.min_clearance_true_m = ap.min_clearance_m if math.isfinite(ap.min_clearance_m) \
        else None
    if log:
        log.summary({"metrics": metrics, "landed": landed, "disarmed": disarmed,
                     "completed": result.completed, "crash": crash_summary(ap.crash),
                     "min_clearance_true_m": result.min_clearance_true_m,
                     "pilot": "finite-time" if rows and "err_x" in rows[0] else "cascade"})
        log.close()
    return result


def fly_auto_mission(
    mission: Mission, scene: Scene, *, params: dict[str, float] | None = None,
    max_time_s: float = 120.0, control_rate_hz: float = 50.0, run_dir: Path | None = None,
) -> RunResult:
    """Fly the same mission with the autopilot's own cascade (AUTO.MISSION), logged alike.

    The reference of each sample is the cascade's own position setpoint (its
    trajectory generator's output), so the errors measure tracking, as for the
    finite-time law; the horizontal phase is the items whose legs the companion's plan
    calls "inspect" (mostly horizontal: the leg between the two inspection waypoints).
    """
    ap = Autopilot(ParamStore(params or {}), origin=scene.origin, spawn_enu_m=scene.spawn_enu_m,
                   spawn_yaw_rad=scene.spawn_yaw_rad, ground_height_m=scene.ground_height_m,
                   obstacles=scene.obstacles)
    ap.set_mission(list(mission.items))
    if not ap.set_mode(FlightMode.MISSION).ok or not ap.arm().ok:
        raise RuntimeError(f"mission/arm refused: {[t.text for t in ap.texts]}")
    inspect_seqs = _inspection_items(mission, ap)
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
        phase = "inspect" if ap.mission_current in inspect_seqs else f"item{ap.mission_current}"
        row = telemetry_row(state, None, phase=phase, mode=ap.mode.value, armed=ap.armed)
        row["thrust"] = ap.thrust_sp  # the cascade's collective command, as the companion's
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
    return _finish(rows, [], landed_once and ap.crash is None, not ap.armed, config, log, ap=ap)


def _inspection_items(mission: Mission, ap: Autopilot) -> set[int]:
    """The NAV_WAYPOINT items whose legs are horizontal (the companion's "inspect")."""
    legs = waypoints_from_mission(mission, ap.origin, ap.home_alt_amsl_m, ap.est.pos_enu_m,
                                  ground_z_m=float(ap.home_enu_m[2]))
    here, out = ap.est.pos_enu_m.copy(), set()
    for leg in legs:
        delta = np.asarray(leg.target_m) - here
        index = int(leg.label.split()[-1]) if leg.label.startswith("item ") else -1
        if index >= 0 and mission.items[index].command == Command.NAV_WAYPOINT and \
                math.hypot(delta[0], delta[1]) > abs(delta[2]):
            out.add(index)
        here = np.asarray(leg.target_m)
    return out


def crash_summary(crash: Crash | None) -> dict[str, Any] | None:
    """A crash for summary.json and the campaign rows: what was hit, where, when."""
    if crash is None:
        return None
    c = crash.contact
    return {"time_s": crash.time_s, "what": c.what, "kind": c.kind, "index": c.index,
            "position_enu_m": list(c.position_enu_m), "point_enu_m": list(c.point_enu_m)}
