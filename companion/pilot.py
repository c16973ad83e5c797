"""The companion's pilot core: one explicit loop, transport-free.

``Pilot.step(state, perception, now_s, vehicle) -> PilotStep(setpoint, events)`` is the
whole of the companion's flying. The MAVLink app (``companion.app``) and the lockstep
runner (``lockstep.runner``) both call it, once per control period, and both turn its
typed events into actions and words the same way:

- ``state``: the newest vehicle state (LOCAL_POSITION_NED), stamped in vehicle time.
  The same object again (no new telemetry) is not flown, only supervised.
- ``now_s``: the companion's own clock mapped to vehicle time (``VehicleClock`` in
  ``companion.vehicle_link``; the simulated time itself in the lockstep). ``now_s -
  state.time_s`` is the state's age.
- ``vehicle``: armed and mode from the heartbeat (``VehicleStatus``).
- ``setpoint``: the ``ControlOutput`` to send now, or None (send nothing).
- ``events``: ``PilotEvent`` s of a closed set of kinds (``EventKind``); the caller acts on
  the requests (HOLD, LAND_REQUEST, DISARM_REQUEST) and says the texts (STATUSTEXT and
  events.jsonl). The texts are those the GCS parses ("Phase: <name>", ...); the MAVLink
  app also keeps the phase and the protocol's state as states it re-sends
  (``VehicleLink.tell_phase``): a lost text is not a lost phase.
- ``phase``: the flight's phase after the step (None before the flight): a telemetry
  row is written for each step with a setpoint and a phase.

The law's latency compensation: the flight's ``step`` is given ``command_delay_s``, the
time from the state's stamp to when the setpoint takes effect: the state's age
(``Pilot.last_state_age_s``, now_s - state.time_s) plus ``Pilot.uplink_s`` (the link's
one-way delay toward the vehicle, set by the caller; 0 in lockstep), predicted across by
``companion.state_predictor`` (``Pilot._fly``, the one place the law is called).

The loop, as states of the pilot::

    PREFLIGHT  hold-here setpoints (PX4 wants a stream before OFFBOARD)
       | armed and in the companion's mode: the mission's reference starts here
    FLYING     the mission (or the interruption protocol) flown by the finite-time law,
       |       supervised: stale, late, future-dated or jumping state, a telemetry rate
       |       below ``min_rate_hz``, tracking error or speed beyond the bounds, the
       |       estimate nearer the known line than ``clearance`` allows -> HOLDING
       | touchdown (the flight says "landed")
    LANDED     idle setpoints until the autopilot disarms; ``land_fallback_s`` after
       |       touchdown still armed: LAND_REQUEST, ``disarm_fallback_s`` later DISARM_REQUEST
       | disarmed (by whoever)
    FINISHED   completed when the flight had touched down

    any in-flight state: somebody else changes the mode -> TAKEN_OVER (never for the
    pilot's own requests); disarmed before touchdown -> FINISHED, not completed.
    HOLDING: the caller asks for the autopilot's hold mode and hands control back.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, NamedTuple

import numpy as np

from companion.clearance import ClearanceRule
from companion.controller import (
    ControllerConfig,
    ControlOutput,
    VehicleState,
    control_step,
    idle_output,
)
from companion.inspection import InspectionFlight, Perception
from companion.mission_flight import MissionFlight
from companion.trajectory import Trajectory
from missions.wire.constants import Severity


class EventKind(Enum):
    PHASE = "phase"  # mission phase change; data: phase
    PROTOCOL = "protocol"  # interruption protocol transition; data: state, ...
    IN_CONTROL = "in_control"  # armed, in the companion's mode: the mission starts
    TAKEOVER = "takeover"  # someone else changed the mode: the companion stops
    HOLD = "hold"  # supervision tripped: ask for the hold mode, hand control back
    LAND_REQUEST = "land_request"  # still armed long after touchdown: ask for LAND
    DISARM_REQUEST = "disarm_request"  # still armed after LAND: ask to disarm
    DISARMED = "disarmed"  # data: completed


@dataclass(frozen=True)
class PilotEvent:
    kind: EventKind
    time_s: float  # vehicle time
    text: str  # what the GCS reads (STATUSTEXT) and events.jsonl keeps
    severity: Severity = Severity.INFO
    data: dict[str, Any] = field(default_factory=dict)


class PilotState(Enum):
    PREFLIGHT = "preflight"
    FLYING = "flying"
    LANDED = "landed"
    HOLDING = "holding"
    TAKEN_OVER = "taken_over"
    FINISHED = "finished"


_DONE = (PilotState.HOLDING, PilotState.TAKEN_OVER, PilotState.FINISHED)


def sensors_failing_text(faults: tuple[str, ...]) -> str:
    """How the companion says the autopilot reports its estimate's sensors failing."""
    return f"the autopilot reports {', '.join(faults)} failing"


@dataclass(frozen=True)
class VehicleStatus:
    """What the heartbeat says."""

    armed: bool
    in_companion_mode: bool  # PX4 OFFBOARD, ArduPilot GUIDED
    mode: str  # its name, for words and telemetry
    # The motors make the thrust asked and, where the autopilot needed its own take-off,
    # the vehicle is airborne (``Dialect.ready_to_fly``): the mission's reference may start.
    ready_to_fly: bool = True
    # The estimate's sensors the autopilot reports failing (``VehicleView.sensor_faults``)
    sensor_faults: tuple[str, ...] = ()


class PilotStep(NamedTuple):
    setpoint: ControlOutput | None
    events: tuple[PilotEvent, ...]
    phase: str | None  # the flight's phase after this step; None before the flight


@dataclass(frozen=True)
class Supervision:
    """When the companion stops flying by itself (holds and hands back). Vehicle time.

    Staleness and gaps are bounded just under PX4's own offboard-loss timeout
    (COM_OF_LOSS_T 1 s; setpoints go out on new states only): the companion asks for
    the hold and says why before the autopilot fails over by itself. Tighter bounds
    trip on the SITL's scheduling on a loaded machine at --speedup 4 (a 130 ms stall of
    the process is a 0.52 s gap of simulated time), not on anything the vehicle does.
    Latency the law cannot fly shows as divergence, which stops it sooner.
    """

    max_state_age_s: float = 0.8  # now - state time: stale or late
    # state time - now: future-dated (the clock's fit follows a SITL that runs slower
    # while it starts or cannot keep up: 0.27 s seen after a SITL restart at 4x)
    max_future_s: float = 0.5
    max_gap_s: float = 0.8  # between consecutive states (jump forward)
    max_position_jump_m: float = 0.5  # beyond what the velocity explains
    min_rate_hz: float = 10.0  # new states per second, over rate_window_s
    rate_window_s: float = 2.0
    max_error_m: float = 0.5  # |reference - position| on any axis
    speed_margin_m_s: float = 0.25  # over the law's axis limit M
    persist_s: float = 0.1  # a divergence must last this long (not one noisy sample)
    # the autopilot reporting a sensor of its estimate failing, this long: the position
    # the law flies on is no longer one (the autopilot's own failsafe knows what is left)
    sensor_fault_s: float = 0.5


@dataclass(frozen=True)
class Landing:
    """Fallbacks after touchdown, longer than the autopilot's own sequence (PX4: land
    detector ~3 s + COM_DISARM_LAND 2 s; ArduPilot: DISARM_DELAY 10 s)."""

    land_fallback_s: float = 8.0
    disarm_fallback_s: float = 5.0  # after the LAND request

    @classmethod
    def after_autopilot_disarm(cls, disarm_delay_s: float, *,
                               detector_s: float = 3.0, margin_s: float = 3.0) -> Landing:
        return cls(land_fallback_s=detector_s + max(disarm_delay_s, 0.0) + margin_s)


@dataclass(frozen=True)
class Outcome:
    completed: bool  # landed and disarmed under the companion's control
    touched_down: bool
    reason: str


class Pilot:
    """The loop of the module docstring around one flight (``MissionFlight`` or
    ``InspectionFlight``). One ``Pilot`` per mission."""

    def __init__(self, flight: MissionFlight | InspectionFlight, *,
                 supervision: Supervision | None = None, landing: Landing | None = None,
                 start_enu_m: np.ndarray | None = None, start_time_s: float = 0.0,
                 clearance: ClearanceRule | None = None) -> None:
        self.flight = flight
        self.clearance = clearance  # checked on every state in flight: too close -> HOLDING
        self.inspection = flight if isinstance(flight, InspectionFlight) else None
        self.mission = flight.mission if isinstance(flight, InspectionFlight) else flight
        self.config: ControllerConfig = self.mission.config
        self.supervision = supervision or Supervision()
        self.landing = landing or Landing()
        self.state = PilotState.PREFLIGHT
        self.outcome: Outcome | None = None
        self.last_state_age_s: float | None = None  # now_s - state.time_s, last flown
        self._hold: Trajectory | None = None
        if start_enu_m is not None:
            self._hold = Trajectory.from_waypoints(np.asarray(start_enu_m, float), [],
                                                   t0_s=start_time_s)
        self._last: VehicleState | None = None
        self._stamps: deque[float] = deque()  # state times within the rate window
        self._flying_since_s = 0.0
        self._diverged_since_s: float | None = None
        self._sensor_fault_since_s: float | None = None
        self._touchdown_s: float | None = None
        self._land_asked_s: float | None = None
        self._disarm_asked = False
        self._own_mode_request = False  # our LAND request: a mode change is ours
        self.uplink_s = 0.0  # one-way delay of a setpoint to the vehicle (vehicle time)

    # --- queries ---------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.state in _DONE

    @property
    def phase(self) -> str:
        return self.flight.phase

    @property
    def yaw_rad(self) -> float:
        return self.mission.yaw_rad

    # --- the step --------------------------------------------------------------------

    def step(self, state: VehicleState | None, perception: Perception | None, now_s: float,
             vehicle: VehicleStatus) -> PilotStep:
        events: list[PilotEvent] = []
        out = self._step(state, perception, now_s, vehicle, events)
        in_flight = self.state not in (PilotState.PREFLIGHT,) and out is not None
        return PilotStep(out, tuple(events), self.flight.phase if in_flight else None)

    def _step(self, state: VehicleState | None, perception: Perception | None, now_s: float,
              vehicle: VehicleStatus, events: list[PilotEvent]) -> ControlOutput | None:
        if self.done or state is None:
            return None
        new = self._last is None or (state is not self._last and
                                     state.time_s != self._last.time_s)
        if self.state is PilotState.PREFLIGHT:
            return self._preflight(state, new, now_s, vehicle, events)
        if not vehicle.armed:
            self._finish(now_s, events)
            return None
        if not vehicle.in_companion_mode and not self._own_mode_request:
            if self.state is PilotState.LANDED:  # on the ground: no pulling back, wait
                self._own_mode_request = True
                events.append(PilotEvent(EventKind.TAKEOVER, now_s,
                                         f"Mode changed to {vehicle.mode} after touchdown",
                                         Severity.NOTICE, {"mode": vehicle.mode}))
                return None
            self.state = PilotState.TAKEN_OVER
            self.outcome = Outcome(False, self.mission.landed, f"mode changed to {vehicle.mode}")
            events.append(PilotEvent(EventKind.TAKEOVER, now_s,
                                     f"Mode changed to {vehicle.mode}: companion stops",
                                     Severity.WARNING, {"mode": vehicle.mode}))
            return None
        if self.state is PilotState.LANDED:
            self._landing_fallbacks(now_s, events)
        if self.state is PilotState.FLYING:
            reason = self._state_fault(state, new, now_s) or \
                self._sensor_fault(vehicle, now_s) or (
                self.clearance.violation(state.pos_enu_m) if self.clearance else None)
            if reason is not None:
                self._hold_and_hand_back(now_s, reason, events)
                return None
        if not new:
            return None
        self._accept(state, now_s)
        if self._own_mode_request:  # the autopilot lands or holds: its mode, not ours
            return None
        out = self._fly(state, perception)
        self._drain(events)
        if self.state is PilotState.FLYING:
            reason = self.mission.failure or self._divergence(state, out)
            if reason is not None:
                self._hold_and_hand_back(now_s, reason, events)
                return None
            if self.mission.landed:
                self.state = PilotState.LANDED
                self._touchdown_s = now_s
        return out

    def _preflight(self, state: VehicleState, new: bool, now_s: float,
                   vehicle: VehicleStatus, events: list[PilotEvent]) -> ControlOutput | None:
        if not new:
            return None
        if vehicle.armed and vehicle.in_companion_mode and vehicle.ready_to_fly:
            # The mission's reference starts at this state: the motors are live (ArduCopter
            # holds them ARMING_DELAY_SEC + MOT_SPOOL_TIME after arming).
            self.flight.start(state)
            self.state = PilotState.FLYING
            self._flying_since_s = state.time_s
            self._stamps.clear()
            events.append(PilotEvent(EventKind.IN_CONTROL, state.time_s, "Flying the mission",
                                     data={"mode": vehicle.mode, "takeoff": state.on_ground,
                                           "range_m": state.range_m}))
            self._accept(state, now_s)
            out = self._fly(state, None)
            self._drain(events)
            return out
        self._last = state
        if self._hold is None:
            self._hold = Trajectory.from_waypoints(state.pos_enu_m, [], t0_s=state.time_s)
        if state.on_ground:  # idle: setpoints still in the uplink at arming must not lift it
            return idle_output(state, self._hold, self.yaw_rad)
        return control_step(state, self._hold, self.yaw_rad, self.config)

    def _fly(self, state: VehicleState, perception: Perception | None) -> ControlOutput:
        # The one place the law is flown, predicted to when its setpoint takes effect.
        delay_s = max(self.last_state_age_s or 0.0, 0.0) + self.uplink_s
        if self.inspection is not None:
            return self.inspection.step(state, perception, command_delay_s=delay_s)
        return self.mission.step(state, command_delay_s=delay_s)

    def _accept(self, state: VehicleState, now_s: float) -> None:
        self._last = state
        self.last_state_age_s = now_s - state.time_s
        self._stamps.append(state.time_s)

    def _drain(self, events: list[PilotEvent]) -> None:
        for e in self.mission.events:
            events.append(PilotEvent(EventKind.PHASE, e.time_s, e.text, data={"phase": e.phase}))
        self.mission.events.clear()
        if self.inspection is not None:
            for e in self.inspection.events:
                events.append(PilotEvent(EventKind.PROTOCOL, e.time_s, e.text,
                                         data={"state": e.state, **e.data}))
            self.inspection.events.clear()

    # --- supervision -------------------------------------------------------------------

    def _state_fault(self, state: VehicleState, new: bool, now_s: float) -> str | None:
        """Why this state cannot be flown on (None: it can)."""
        s = self.supervision
        age = now_s - state.time_s
        if age > s.max_state_age_s:
            return f"state {age:.2f} s old (limit {s.max_state_age_s:g} s)"
        if -age > s.max_future_s:
            return f"state {-age:.2f} s in the future (limit {s.max_future_s:g} s)"
        last = self._last
        if new and last is not None:
            gap = state.time_s - last.time_s
            if gap < 0.0:
                return f"state time went back {-gap:.2f} s"
            if gap > s.max_gap_s:
                return f"state time jumped {gap:.2f} s (limit {s.max_gap_s:g} s)"
            # On floats, per axis written out: numpy's small-array overhead was a tenth of
            # the lockstep's step, and a generator a third of what was left here.
            (p0, p1, p2), (q0, q1, q2) = state.pos_enu_m.tolist(), last.pos_enu_m.tolist()
            (v0, v1, v2), (w0, w1, w2) = state.vel_enu_m_s.tolist(), last.vel_enu_m_s.tolist()
            jump = math.sqrt((p0 - q0 - 0.5 * (v0 + w0) * gap) ** 2 +
                             (p1 - q1 - 0.5 * (v1 + w1) * gap) ** 2 +
                             (p2 - q2 - 0.5 * (v2 + w2) * gap) ** 2)
            if jump > s.max_position_jump_m:
                return f"position jumped {jump:.2f} m (limit {s.max_position_jump_m:g} m)"
        window_start = now_s - s.rate_window_s
        stamps = self._stamps
        while stamps and stamps[0] < window_start:
            stamps.popleft()
        if now_s - self._flying_since_s >= s.rate_window_s:
            rate = (len(stamps) + (1 if new else 0)) / s.rate_window_s
            if rate < s.min_rate_hz:
                return f"telemetry at {rate:.0f} Hz (needs {s.min_rate_hz:g} Hz)"
        return None

    def _sensor_fault(self, vehicle: VehicleStatus, now_s: float) -> str | None:
        """Why the autopilot's own health stops the flight (None: it does not)."""
        if not vehicle.sensor_faults:
            self._sensor_fault_since_s = None
            return None
        if self._sensor_fault_since_s is None:
            self._sensor_fault_since_s = now_s
        if now_s - self._sensor_fault_since_s < self.supervision.sensor_fault_s:
            return None
        return sensors_failing_text(vehicle.sensor_faults)

    def _divergence(self, state: VehicleState, out: ControlOutput) -> str | None:
        s = self.supervision
        # On floats, per axis written out (as in _state_fault); max(range, key) is argmax's
        # first maximum.
        margin = s.speed_margin_m_s
        m0, m1, m2 = self.config.gains.speed_limit_m_s
        limit = [m0 + margin, m1 + margin, m2 + margin]
        e0, e1, e2 = out.error_m.tolist()
        err = [abs(e0), abs(e1), abs(e2)]
        # The velocity the law flies on (state_predictor's, from the estimate's position):
        # a GPS-grade EKF's velocity field alone wanders by up to 0.9 m/s for seconds.
        v0, v1, v2 = self.mission.predictor.velocity_m_s.tolist()
        speed = [abs(v0), abs(v1), abs(v2)]
        reason = None
        isfinite, max_error_m = math.isfinite, s.max_error_m
        if not (isfinite(e0) and isfinite(e1) and isfinite(e2) and isfinite(v0) and
                isfinite(v1) and isfinite(v2)):
            reason = "state or reference not finite"
        elif err[0] > max_error_m or err[1] > max_error_m or err[2] > max_error_m:
            axis = max(range(3), key=err.__getitem__)
            reason = (f"tracking error {err[axis]:.2f} m on {'xyz'[axis]} "
                      f"(limit {s.max_error_m:g} m)")
        elif speed[0] > limit[0] or speed[1] > limit[1] or speed[2] > limit[2]:
            axis = max(range(3), key=lambda i: speed[i] - limit[i])
            reason = (f"speed {speed[axis]:.2f} m/s on {'xyz'[axis]} "
                      f"(limit {limit[axis]:g} m/s)")
        if reason is None:
            self._diverged_since_s = None
            return None
        if self._diverged_since_s is None:
            self._diverged_since_s = state.time_s
        return reason if state.time_s - self._diverged_since_s >= s.persist_s else None

    def _hold_and_hand_back(self, now_s: float, reason: str, events: list[PilotEvent]) -> None:
        self.state = PilotState.HOLDING
        self.outcome = Outcome(False, self.mission.landed, reason)
        events.append(PilotEvent(EventKind.HOLD, now_s, f"Companion holds: {reason}",
                                 Severity.CRITICAL, {"reason": reason}))

    # --- landing and finishing ------------------------------------------------------------

    def _landing_fallbacks(self, now_s: float, events: list[PilotEvent]) -> None:
        assert self._touchdown_s is not None
        if self._land_asked_s is None:
            if now_s - self._touchdown_s > self.landing.land_fallback_s:
                self._land_asked_s = now_s
                self._own_mode_request = True
                events.append(PilotEvent(EventKind.LAND_REQUEST, now_s,
                                         "Still armed after touchdown: asking for LAND"))
        elif not self._disarm_asked and \
                now_s - self._land_asked_s > self.landing.disarm_fallback_s:
            self._disarm_asked = True
            events.append(PilotEvent(EventKind.DISARM_REQUEST, now_s,
                                     "Still armed after LAND: asking to disarm",
                                     Severity.WARNING))

    def _finish(self, now_s: float, events: list[PilotEvent]) -> None:
        touched = self.mission.landed
        aborted = self.inspection.aborted if self.inspection is not None else None
        self.state = PilotState.FINISHED
        if touched and aborted:  # landed where it was, the mission not flown
            self.outcome = Outcome(False, True, f"landed after an abort ({aborted})")
            text, severity = f"Disarmed: mission not completed ({aborted})", Severity.WARNING
            touched = False  # (the event's "completed")
        elif touched:
            self.outcome = Outcome(True, True, "landed and disarmed")
            text, severity = "Disarmed: mission complete", Severity.INFO
        else:
            self.outcome = Outcome(False, False, "disarmed before touchdown")
            text, severity = "Disarmed before touchdown: mission not completed", \
                Severity.CRITICAL
        events.append(PilotEvent(EventKind.DISARMED, now_s, text, severity,
                                 {"completed": touched}))

    def abandon(self, reason: str) -> None:
        """The caller cannot go on (link gone, process stopping): not completed."""
        if not self.done:
            self.state = PilotState.HOLDING
            self.outcome = Outcome(False, self.mission.landed, reason)


def finite_setpoint(out: ControlOutput) -> bool:
    """What a transport may send: a finite attitude and thrust."""
    return bool(np.all(np.isfinite(out.setpoint.q_wxyz)) and math.isfinite(out.thrust))
