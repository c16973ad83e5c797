"""The interruption protocol (paper sections 4.3 and 5.2), transport-free.

A state machine around the mission flight; the finite-time law flies every state:

    TRACK ──(object confirmed ON the line, not yet dealt with)──> APPROACH
    APPROACH ──(at the hover point)──> INSPECT        (object lost for long: -> RESUME)
    APPROACH ──(hover point not held in time)──> RESUME   (given up, logged)
    INSPECT ──(every yaw angle captured)──> RESUME
    RESUME ──(past the object by a margin)──> TRACK
    TRACK ──(line lost while inspecting)──> SEARCH
    SEARCH ──(line back)──> TRACK                     (timeout: -> LAND, abort)
    any ──(mission reference complete / landed)──> LANDED

- TRACK flies the mission. While inspecting, the reference is corrected toward the
  line the vision sees (the mission path is the prior, vision the correction), limited
  to ``max_correction_m`` and slewed at ``correction_rate_m_s``.
- An object OFF the line is logged and the flight goes on.
- An object ON the line is approached when confirmed ahead of the vehicle or up to
  ``behind_max_m`` behind it (the vision may confirm it only once the vehicle is over
  it: the approach then flies back), unless it is within ``same_object_m`` of an object
  already inspected or given up (the debouncer may lose a track and confirm the same
  object again under a new id).
- APPROACH replans from the current state (position, velocity, acceleration: the
  reference stays continuous) to the hover point, object position + ``hover_offset_m``.
- The approach is over once the vehicle is within ``hover_tolerance_m`` of the latest
  hover point after the approach leg's planned end (the hover point follows the object's
  fix near the end: the camera sees it better closer). On a GPS-grade estimate that fix
  wanders with the estimate and the tracking error stays at several cm: after
  ``settle_timeout_s`` ``hover_tolerance_max_m`` is enough, and after
  ``approach_timeout_s`` the object is given up ("not inspected"), never waited on for ever.
- INSPECT holds there and turns through ``inspect_yaws_rad`` (relative to the
  inspection heading), each reached and held for ``dwell_s``; at each it requests a
  capture (the caller saves the image with pose, time and object id, and announces it
  with CAMERA_IMAGE_CAPTURED).
- RESUME replans the rest of the mission from the hover point: the remaining part of
  the inspection leg (beyond the object), then the descent and landing.
- SEARCH holds where the line was lost and waits for it; after ``search_timeout_s`` it
  lands where it is.

Every transition is an ``InspectionEvent`` (logged, sent as STATUSTEXT by the caller).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from companion.controller import ControllerConfig, ControlOutput, VehicleState
from companion.mission_flight import FlightPlan, MissionFlight
from companion.trajectory import LAND_BELOW_GROUND_M, Leg, Trajectory
from missions.frames import wrap_pi


class State(Enum):
    TRACK = "TRACK"
    APPROACH = "APPROACH"
    INSPECT = "INSPECT"
    RESUME = "RESUME"
    SEARCH = "SEARCH"
    LAND = "LAND"
    LANDED = "LANDED"


_PHASE_NAMES = {State.APPROACH: "approach", State.INSPECT: "inspect_object",
                State.RESUME: "resume", State.SEARCH: "search"}


@dataclass(frozen=True)
class ObjectFix:
    """A confirmed (debounced) foreign object, world ENU."""

    object_id: int
    pos_enu_m: np.ndarray
    size_m: float
    on_line: bool
    confidence: float = 1.0


@dataclass(frozen=True)
class Perception:
    """What the vision tells the protocol at one instant."""

    time_s: float
    line_visible: bool
    line_point_enu_m: np.ndarray | None = None  # the line's point nearest the vehicle
    objects: tuple[ObjectFix, ...] = ()


@dataclass(frozen=True)
class InspectionConfig:
    hover_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.9)  # from the object
    inspect_yaws_rad: tuple[float, ...] = tuple(math.radians(a) for a in (0, -40, 40, 0))
    dwell_s: float = 1.0
    # Turned at 50 Hz in steps, yaw makes the attitude loop ask for a jittering rotor
    # differential; through thrust ∝ ω² that costs mean thrust: 0.5 rad/s sagged 4 mm
    # while turning, 0.25 rad/s 0.6 mm.
    yaw_rate_rad_s: float = 0.25
    hover_tolerance_m: float = 0.03
    # Settling (on a GPS-grade estimate the hover point follows the object, whose estimated
    # position wanders with the estimate's error, and the tracking error stays at several
    # cm: 0.03 m may never come). From the approach leg's planned end: after
    # settle_timeout_s, within hover_tolerance_max_m is enough (the camera at 0.9 m still
    # frames the object); after approach_timeout_s the object is given up, logged.
    settle_timeout_s: float = 5.0
    hover_tolerance_max_m: float = 0.10
    approach_timeout_s: float = 20.0
    refine_m: float = 0.01  # move the hover point when the estimate moves more than this
    approach_speed_m_s: float = 0.2
    resume_margin_m: float = 0.3  # past the object before TRACK again
    object_lost_timeout_s: float = 3.0
    line_lost_timeout_s: float = 1.0  # without the line while inspecting: SEARCH
    search_timeout_s: float = 10.0
    max_correction_m: float = 0.15
    correction_rate_m_s: float = 0.05
    behind_max_m: float = 0.3  # an object confirmed this far behind is still approached
    # A confirmation this close to one dealt with is that one. On a GPS-grade estimate an
    # object's fix wanders by 0.4 m over the 20 s of an inspection (lockstep outdoor
    # Scenario 2: the same object inspected twice in 2 of 20 flights at 0.3 m, fixes 0.36
    # and 0.45 m apart); two objects nearer than this are in one inspection's images (the
    # camera's footprint from 0.9 m is about 1 m).
    same_object_m: float = 0.5


@dataclass(frozen=True)
class InspectionEvent:
    time_s: float
    state: str
    text: str
    data: dict = field(default_factory=dict)


@dataclass(frozen=True)
class CaptureRequest:
    time_s: float
    object_id: int
    index: int
    yaw_rad: float
    pos_enu_m: np.ndarray


class InspectionFlight:
    """Mission flight with the interruption protocol; call ``start``, then ``step``.

    There is always exactly one reference: the mission flight's trajectory. An
    interruption replaces it by a replanned one that starts from the current reference
    state (continuous position, velocity, acceleration): to the hover point, a hold,
    the rest of the mission. Phases and touchdown stay with the mission flight.
    """

    def __init__(self, plan: FlightPlan, config: ControllerConfig,
                 protocol: InspectionConfig | None = None, *, yaw_rad: float) -> None:
        self.plan = plan
        self.config = config
        self.protocol = protocol or InspectionConfig()
        self.mission = MissionFlight(plan, config, yaw_rad=yaw_rad)
        self.base_yaw = yaw_rad
        self.state = State.TRACK
        self.events: list[InspectionEvent] = []  # new events; the caller drains it
        self.history: list[InspectionEvent] = []  # every event, kept
        self.captures: list[CaptureRequest] = []
        # Objects inspected or given up: id -> where it was.
        self.inspected: dict[int, np.ndarray] = {}
        self.logged_off_line: set[int] = set()
        self.correction_m = np.zeros(3)
        self.hover_target: np.ndarray | None = None
        self.target_object: ObjectFix | None = None
        self.hover_log: list[tuple[float, np.ndarray]] = []  # positions while inspecting
        self._inspect_index = 0
        self._dwell_until: float | None = None
        self._object_seen_s = 0.0
        self._approach_end_s = 0.0  # the approach leg's planned end (refinements keep it)
        self._line_seen_s = 0.0
        self._inspecting_since_s: float | None = None
        self._search_since = 0.0
        self._last_t: float | None = None
        self._line_direction: tuple[FlightPlan, np.ndarray] | None = None  # (for plan, d)
        # Why the mission was abandoned for a landing where the vehicle is (None: it was
        # not): such a landing is no completed mission.
        self.aborted: str | None = None

    @property
    def yaw(self) -> float:
        return self.mission.yaw_rad

    @yaw.setter
    def yaw(self, value: float) -> None:
        self.mission.yaw_rad = value

    @property
    def phase(self) -> str:
        """For telemetry: the protocol state while interrupted, else the mission phase.

        INSPECT shows as "inspect_object": "inspect" is the mission's inspection leg,
        the phase Table 2's metrics are computed over.
        """
        if self.state in (State.TRACK, State.LAND, State.LANDED) or self.mission.landed:
            return self.mission.phase
        return _PHASE_NAMES[self.state]

    @property
    def landed(self) -> bool:
        return self.mission.landed

    def _emit(self, event: InspectionEvent) -> None:
        self.events.append(event)
        self.history.append(event)

    def _go(self, t: float, state: State, text: str, **data: object) -> None:
        self.state = state
        self._emit(InspectionEvent(t, state.value, text, dict(data)))

    def start(self, state: VehicleState) -> None:
        self.mission.start(state)
        self._line_seen_s = state.time_s
        self._last_t = state.time_s
        self._emit(InspectionEvent(state.time_s, State.TRACK.value, "State: TRACK"))

    # --- geometry and replanning -------------------------------------------------------

    def _direction(self) -> np.ndarray:
        """Unit direction of the plan's longest horizontal leg: the inspected line.

        The longest, not the first: the climb starts where the vehicle stands, a few
        millimetres off the waypoint, which leaves a tiny horizontal leg after it.
        """
        cached = self._line_direction
        if cached is None or cached[0] is not self.plan:  # asked every camera frame
            self._line_direction = cached = (self.plan, self._longest_leg_direction())
        return cached[1].copy()

    def _longest_leg_direction(self) -> np.ndarray:
        targets = [np.array(leg.target_m) for leg in self.plan.legs]
        best, best_length = None, 0.0
        for a, b in itertools.pairwise(targets):
            d = b - a
            length = math.hypot(d[0], d[1])
            if length > best_length and abs(d[2]) < 1e-6:
                best, best_length = d / np.linalg.norm(d), length
        if best is None:
            return np.array([math.cos(self.base_yaw), math.sin(self.base_yaw), 0.0])
        return best

    def _along(self, delta: np.ndarray) -> float:
        return float(np.dot(delta, self._direction()))

    def _replan(self, state: VehicleState, legs: list[Leg]) -> None:
        """Replace the reference by one from the current reference state through legs."""
        ref = self.mission.reference_sample(state.time_s)  # as flown (the governor's rate)
        limit = self.config.gains.speed_limit
        self.mission.trajectory = Trajectory.from_waypoints(
            ref.pos_m + self.correction_m, legs,
            start_vel_m_s=np.clip(ref.vel_m_s, -0.99 * limit, 0.99 * limit),
            start_acc_m_s2=ref.acc_m_s2, t0_s=state.time_s,
            speed_limit_m_s=tuple(limit), initial_phase="inspect")
        self.correction_m = np.zeros(3)

    def _remaining_legs(self, here: np.ndarray) -> list[Leg]:
        """The mission's legs from the first target ahead of here (along the line) on."""
        legs = list(self.plan.legs)
        for i, leg in enumerate(legs):
            if self._along(np.array(leg.target_m) - here) > 1e-3:
                return legs[i:]
        return legs[-1:]

    # --- the step ------------------------------------------------------------------------

    def uses_perception(self, time_s: float, *, lead_s: float = 0.0) -> bool:
        """Whether a frame at ``time_s`` can change what the protocol does: in TRACK on an
        inspection leg (or within ``lead_s`` before one starts: the line tracker and the
        object debouncer need a few frames to lock on), in APPROACH and in SEARCH.
        Elsewhere (the take-off and climb, INSPECT's hover turns, RESUME, the descent,
        LAND) ``step`` reads nothing of it. The lockstep runner renders and runs the
        vision only then (docs/campaigns.md, "Speed")."""
        if self.state in (State.APPROACH, State.SEARCH):
            return True
        if self.state is not State.TRACK:
            return False
        if self.mission.phase == "inspect":
            return True
        trajectory = self.mission.trajectory
        if trajectory is None:
            return False
        for interval in trajectory.phase_intervals():
            if interval.phase == "inspect" and interval.end_s > time_s:
                return interval.start_s - lead_s <= time_s
        return False

    def step(self, state: VehicleState, perception: Perception | None, *,
             command_delay_s: float = 0.0) -> ControlOutput:
        dt = 0.0 if self._last_t is None else max(state.time_s - self._last_t, 0.0)
        self._last_t = state.time_s
        if perception is not None and perception.line_visible:
            self._line_seen_s = state.time_s
        if not self.mission.landed:
            handler = _HANDLERS[self.state]
            if handler is not None:
                handler(self, state, perception, dt)
        # The reference waits for a lagging vehicle on the mission's legs only (TRACK, and
        # RESUME's rest of the mission): the protocol's own phases keep their timing.
        self.mission.reference_waits = self.state in (State.TRACK, State.RESUME)
        out = self.mission.step(state, command_delay_s=command_delay_s,
                                shift_m=self.correction_m)
        if self.mission.landed and self.state != State.LANDED:
            self._go(state.time_s, State.LANDED, "State: LANDED")
        return out

    def _track(self, state: VehicleState, perception: Perception | None, dt: float) -> None:
        p = self.protocol
        if self.mission.phase != "inspect":
            return
        if self._inspecting_since_s is None:
            # the line may come into view only now (a slanted climb from a pad beside it):
            # "lost" counts from the start of the inspection, not of the flight
            self._inspecting_since_s = state.time_s
            self._line_seen_s = max(self._line_seen_s, state.time_s)
        if perception is not None:
            self._correct(perception, dt)
            for obj in perception.objects:
                if obj.object_id in self.inspected:
                    continue
                if not obj.on_line:
                    self._log_off_line(state, obj)
                elif (not self._near_inspected(obj) and
                      self._along(obj.pos_enu_m - state.pos_enu_m) >= -p.behind_max_m):
                    self._start_approach(state, obj)
                    return
        if state.time_s - self._line_seen_s > p.line_lost_timeout_s:
            self._search_since = state.time_s
            self._replan(state, [])  # brake to a hold where we are
            self._go(state.time_s, State.SEARCH, "Line lost: holding and searching")

    def _near_inspected(self, obj: ObjectFix) -> bool:
        return any(np.linalg.norm(obj.pos_enu_m - at) < self.protocol.same_object_m
                   for at in self.inspected.values())

    def _done_with(self, obj: ObjectFix) -> None:
        self.inspected[obj.object_id] = obj.pos_enu_m.copy()

    def _log_off_line(self, state: VehicleState, obj: ObjectFix) -> None:
        if obj.object_id in self.logged_off_line:
            return
        self.logged_off_line.add(obj.object_id)
        self._emit(InspectionEvent(
            state.time_s, self.state.value, f"Object {obj.object_id} off the line: logged",
            {"object_id": obj.object_id, "pos_enu_m": obj.pos_enu_m.tolist(),
             "size_m": obj.size_m, "on_line": False}))

    def _correct(self, perception: Perception, dt: float) -> None:
        """Slew the reference correction toward the line the camera sees, within limits."""
        if not perception.line_visible or perception.line_point_enu_m is None:
            return
        assert self.mission.trajectory is not None
        ref = self.mission.trajectory.sample(perception.time_s).pos_m
        direction = self._direction()
        normal = np.array([-direction[1], direction[0], 0.0])
        limit = self.protocol.max_correction_m
        wanted = float(np.clip(np.dot(perception.line_point_enu_m - ref, normal), -limit, limit))
        current = float(np.dot(self.correction_m, normal))
        slew = self.protocol.correction_rate_m_s * dt
        self.correction_m = (current + float(np.clip(wanted - current, -slew, slew))) * normal

    def _start_approach(self, state: VehicleState, obj: ObjectFix) -> None:
        p = self.protocol
        self.target_object = obj
        self.hover_target = obj.pos_enu_m + np.array(p.hover_offset_m)
        self._object_seen_s = state.time_s
        self._replan(state, [Leg(tuple(self.hover_target), p.approach_speed_m_s,
                                 label="hover point")])
        assert self.mission.trajectory is not None
        self._approach_end_s = self.mission.trajectory.end_time_s
        self._go(state.time_s, State.APPROACH, f"Object {obj.object_id} on the line: APPROACH",
                 object_id=obj.object_id, pos_enu_m=obj.pos_enu_m.tolist(), size_m=obj.size_m,
                 on_line=True, hover_enu_m=self.hover_target.tolist())

    def _approach(self, state: VehicleState, perception: Perception | None, dt: float) -> None:
        p = self.protocol
        target = self.target_object
        assert target is not None and self.hover_target is not None
        seen = self._target_fixes(perception, target)
        if seen:
            self._object_seen_s = state.time_s
            self._refine_hover_point(state, seen[0])
        if state.time_s - self._object_seen_s > p.object_lost_timeout_s:
            self._done_with(target)  # do not chase it again
            self._replan(state, self._remaining_legs(state.pos_enu_m))
            self._go(state.time_s, State.RESUME,
                     f"Object {target.object_id} lost during approach: resuming",
                     object_id=target.object_id)
            return
        settling_s = state.time_s - self._approach_end_s
        if settling_s < 0.0:
            return
        # Judged against the latest hover point, not the end of the latest replan: a
        # refinement every frame would push that end out for ever.
        error_m = float(np.linalg.norm(state.pos_enu_m - self.hover_target))
        tolerance_m = p.hover_tolerance_m if settling_s < p.settle_timeout_s \
            else p.hover_tolerance_max_m
        if error_m < tolerance_m:
            self._inspect_index = 0
            self._dwell_until = None
            self._go(state.time_s, State.INSPECT, "State: INSPECT at the hover point",
                     object_id=target.object_id, hover_enu_m=self.hover_target.tolist(),
                     hover_error_m=error_m, settled_after_s=settling_s)
        elif settling_s > p.approach_timeout_s:
            self._done_with(target)  # given up: not chased again
            self._replan(state, self._remaining_legs(state.pos_enu_m))
            self._go(state.time_s, State.RESUME,
                     f"Object {target.object_id} not inspected: hover point not held within "
                     f"{p.hover_tolerance_max_m:.2f} m in {p.approach_timeout_s:.0f} s "
                     f"({error_m:.2f} m off): resuming",
                     object_id=target.object_id, hover_error_m=error_m)

    def _target_fixes(self, perception: Perception | None, target: ObjectFix) -> list[ObjectFix]:
        """The target's fixes in this frame: its track, or else a fix on the line within
        ``same_object_m`` of it (on a GPS-grade estimate the object's fix wanders and the
        debouncer may lose the track and confirm the same object under a new id: lockstep
        scenario2-outdoor seeds 3 and 5 were "lost during approach" so)."""
        if perception is None:
            return []
        same = [o for o in perception.objects if o.object_id == target.object_id]
        if same:
            return same
        near = [o for o in perception.objects if o.on_line and
                np.linalg.norm(o.pos_enu_m - target.pos_enu_m) < self.protocol.same_object_m]
        return sorted(near, key=lambda o: float(np.linalg.norm(o.pos_enu_m - target.pos_enu_m)))

    def _refine_hover_point(self, state: VehicleState, obj: ObjectFix) -> None:
        """Closer, the camera sees the object better: move the hover point with it.

        Only near the end of the approach leg (no zig-zag on the way), and only for a
        change above ``refine_m``; the reference stays continuous (replanned from it).
        """
        p = self.protocol
        self.target_object = obj
        wanted = obj.pos_enu_m + np.array(p.hover_offset_m)
        assert self.mission.trajectory is not None and self.hover_target is not None
        near_end = state.time_s >= self.mission.trajectory.end_time_s - 1.0
        if near_end and np.linalg.norm(wanted - self.hover_target) > p.refine_m:
            self.hover_target = wanted
            self._replan(state, [Leg(tuple(wanted), p.approach_speed_m_s, label="hover point")])

    def _inspect(self, state: VehicleState, perception: Perception | None, dt: float) -> None:
        p = self.protocol
        target = self.target_object
        assert target is not None
        self.hover_log.append((state.time_s, state.pos_enu_m.copy()))
        wanted = wrap_pi(self.base_yaw + p.inspect_yaws_rad[self._inspect_index])
        max_step = p.yaw_rate_rad_s * dt
        self.yaw = wrap_pi(self.yaw + float(np.clip(wrap_pi(wanted - self.yaw),
                                                     -max_step, max_step)))
        if abs(wrap_pi(wanted - self.yaw)) > 1e-9:
            return
        if self._dwell_until is None:  # arrived at this angle: capture, then dwell
            self._dwell_until = state.time_s + p.dwell_s
            self.captures.append(CaptureRequest(state.time_s, target.object_id,
                                                self._inspect_index, self.yaw,
                                                state.pos_enu_m.copy()))
            return
        if state.time_s < self._dwell_until:
            return
        self._dwell_until = None
        self._inspect_index += 1
        if self._inspect_index < len(p.inspect_yaws_rad):
            return
        self._done_with(target)
        self._replan(state, self._remaining_legs(target.pos_enu_m))
        self._go(state.time_s, State.RESUME, "State: RESUME past the object",
                 object_id=target.object_id, captures=self._inspect_index)

    def _resume(self, state: VehicleState, perception: Perception | None, dt: float) -> None:
        target = self.target_object
        beyond = target is None or \
            self._along(state.pos_enu_m - target.pos_enu_m) > self.protocol.resume_margin_m
        if beyond or self.mission.phase == "descend":
            self._line_seen_s = state.time_s
            self._go(state.time_s, State.TRACK, "State: TRACK")

    def _search(self, state: VehicleState, perception: Perception | None, dt: float) -> None:
        if perception is not None and perception.line_visible:
            self.target_object = None
            self._replan(state, self._remaining_legs(state.pos_enu_m))
            self._go(state.time_s, State.RESUME, "Line found again: resuming")
            return
        if state.time_s - self._search_since > self.protocol.search_timeout_s:
            ground = (float(state.pos_enu_m[0]), float(state.pos_enu_m[1]),
                      self.plan.ground_z_m - LAND_BELOW_GROUND_M)
            self._replan(state, [Leg(ground, 0.2, label="abort landing")])
            self.aborted = "line not found"
            self._go(state.time_s, State.LAND, "Line not found: landing here")


# What ``InspectionFlight.step`` does in each state (None: the mission flight alone).
_HANDLERS: dict[State, Callable[[InspectionFlight, VehicleState, Perception | None, float],
                                None] | None] = {
    State.TRACK: InspectionFlight._track, State.APPROACH: InspectionFlight._approach,
    State.INSPECT: InspectionFlight._inspect, State.RESUME: InspectionFlight._resume,
    State.SEARCH: InspectionFlight._search, State.LAND: None, State.LANDED: None,
}
