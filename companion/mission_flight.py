"""A mission flown by the finite-time law: plan, phases, touchdown. Transport-free.

``plan_flight`` turns a mission (as downloaded from the autopilot, or a ``.plan``) into
legs and checks, before anything is armed, that it can be flown under the axis speed
limit. ``MissionFlight`` then produces one ``ControlOutput`` per control period from the
vehicle state, and reports phase changes (take-off, inspect, descend, landed) as events.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from companion.clearance import ClearanceRule
from companion.control_law import reference_rate
from companion.controller import (
    ControllerConfig,
    ControlOutput,
    VehicleState,
    control_step,
    idle_output,
    level_output,
    ramp_output,
)
from companion.estimate_corrections import EstimateCorrections
from companion.state_predictor import StatePredictor
from companion.trajectory import (
    LAND_BELOW_GROUND_M,
    Leg,
    Phase,
    RefSample,
    TimeScaledReference,
    Trajectory,
    waypoints_from_mission,
)
from missions.frames import STANDARD_GRAVITY_M_S2, GeodeticOrigin
from missions.mission import Command, Mission, MissionError
from missions.mission_io import validate_mission
from missions.route import DEFAULT_TAKEOFF_ALT_M

#: Every phase a flight can be in (``MissionFlight.phase``; the trajectory's ``Phase``
#: less "done", which is "hold" here). The GCS reads them by their index in
#: ``missions.wire.companion_gcs.PHASES``: tests/test_wire.py holds the two equal, and
#: every phase set in companion/ to this list. (``InspectionFlight.phase`` names the
#: protocol's legs too, "approach", "inspect_object", ...: telemetry.csv only; the GCS
#: has the protocol's state for them.)
FlightPhase = Literal["idle", "takeoff", "inspect", "descend", "hold", "touchdown", "landed"]

# Touchdown. The ground is where the vehicle stood at arming (home, its estimate then), not
# an item's altitude: PX4 and ArduPilot ignore NAV_LAND's, and the estimate's height
# drifts by decimetres. The descent aims LAND_BELOW_GROUND_M under it and, if the vehicle
# still flies when the reference rests, goes on in steps of EXTRA_DESCENT_M (at most
# MAX_EXTRA_DESCENT_M): the vehicle meets the ground while still sinking. Touchdown is
# the autopilot's land detector (EXTENDED_SYS_STATE), or the companion's own: asked to
# sink, the vehicle is at least TOUCHDOWN_LAG_M above the reference; either held for
# TOUCHDOWN_CONFIRM_S, over which the vehicle did not sink: its height's least-squares
# slope over each half of that time within -TOUCHDOWN_SPEED_M_S .. TOUCHDOWN_RISE_M_S
# (halves: a window half sinking, half still would pass on its mean). Slopes over the
# window, not the low-passed speed at every step: on an estimate with 5 mm of white
# noise (SIM_GPS_NOISE 0.005, the campaigns' top) that speed read below -0.06 m/s every
# 0.1-0.4 s on the ground (its std 0.037 m/s), each time restarting the confirmation,
# which then never ended, and the SITL disarmed the landed vehicle first ("disarmed
# before touchdown", seed 2026237 of the 2026 campaign); a half window's slope has a std
# of 0.02 m/s there, and one out of the band only delays the verdict a step. Then level
# (no horizontal command: tilting on the ground tips the vehicle over) and the thrust
# ramps to zero over TOUCHDOWN_RAMP_S, only while the vehicle is slow (below
# TOUCHDOWN_SLIDE_M_S horizontally); if it sinks fast instead (no ground after all), the
# descent resumes.
TOUCHDOWN_LAG_M = 0.08
TOUCHDOWN_SPEED_M_S = 0.06
# Not sinking, but the estimate may rise: on PX4 SIH EKF2's height crept up at 0.15-0.2 m/s
# with the vehicle on the ground under a sinking reference (the supervision then held at
# 0.5 m of error). A false touchdown in the air ends as the vehicle sinks (below).
TOUCHDOWN_RISE_M_S = 0.3
TOUCHDOWN_CONFIRM_S = 0.5
TOUCHDOWN_RAMP_S = 1.0
TOUCHDOWN_SLIDE_M_S = 0.25
TOUCHDOWN_ABORT_SINK_M_S = 0.3
# Held up however the estimate sinks: on PX4 SIH EKF2's height went on sinking at 0.1-0.2
# m/s after a touchdown (0.37 m below the ground, then reset by 0.3 m), slower than the
# reference, and the supervision held on 0.51 m of error. In the air the law, that far
# above its reference, dives after it; an estimate TOUCHDOWN_DEEP_LAG_M above a sinking
# reference and sinking no faster than it over TOUCHDOWN_CONFIRM_S is held up.
TOUCHDOWN_DEEP_LAG_M = 0.2
# With a downward rangefinder that read on the pad (companion.rangefinder), touchdown is
# read on it instead: within TOUCHDOWN_RANGE_M of the pad's reading and not sinking on it
# for TOUCHDOWN_CONFIRM_S, whatever the estimate does (an estimate climbing on the ground
# at 0.3 m/s beat TOUCHDOWN_RISE_M_S and was held); the descent resumes if it reads
# more than twice that again.
TOUCHDOWN_RANGE_M = 0.05
# And the take-off is flown on it: EKF2's height, 0.7 m up by lift-off, raced 0.2 m further
# ahead of the truth in the next 0.5 s; the law, flying on it, cut the thrust, the
# vehicle fell back onto the pad and sat there tilting after EKF2's horizontal drift,
# then left at 0.7 m/s (PX4 SIH, 2 of 6). So while the phase is "takeoff" the law's
# height is the pad's estimate plus the rangefinder's rise (tilt not corrected: 1.5 % at
# 10 degrees), and its climb the rise's, low-passed over TOUCHDOWN_FILTER_S (EKF2's
# vertical velocity read +0.3 m/s on the pad); then the estimate takes over with the
# height difference absorbed (companion.estimate_corrections: bled in at 0.1 m/s, not a
# step) once the rangefinder reads TAKEOFF_RANGE_HANDOVER_M above the pad, or steps by
# more than RANGE_STEP_M in one reading (the ground under it changed: the pad's edge, a
# kerb, a bush), or the take-off leg ends: a rangefinder measures the ground under it, not
# the height the mission is planned in.
TAKEOFF_RANGE_HANDOVER_M = 0.5
RANGE_STEP_M = 0.1
# The ramps' tests read the velocity of the estimate's position, low-passed (see
# MissionFlight._filter_measured_velocity).
TOUCHDOWN_FILTER_S = 0.15
EXTRA_DESCENT_M = 0.5
MAX_EXTRA_DESCENT_M = 2.0

# Take-off from the ground. The hover thrust is a parameter (MPC_THR_HOVER, MOT_THST_HOVER)
# that is often 5-15 % off, and d^_z cannot learn it on the ground: a reference started at
# arming ran ahead while the vehicle sat there, and the vehicle then jumped after it
# (0.99 m/s on ArduCopter, where the supervision holds at 0.75 m/s), or never left the
# ground with a parameter 15 % low. So, as PX4's smooth take-off does, the thrust first
# ramps up level from TAKEOFF_RAMP_START of the configured hover thrust, at
# TAKEOFF_RAMP_RATE_1_S (fractions of it a second) from TAKEOFF_RAMP_SLOW_FROM on (faster
# below), the reference resting where the vehicle is, until lift-off (rising at
# LIFTOFF_SPEED_M_S, at TAKEOFF_MIN_LIFT of the configured hover thrust or more). Not the
# height alone: an estimate drifting up while the vehicle sits (PX4 SIH's EKF2, 0.07 m/s
# for seconds) reaches any height, and was read as a lift-off at 5 cm; a vehicle really
# lifted by the ramp accelerates, and rises at 0.1 m/s 1.5 cm up. The thrust at
# lift-off, less what the ramp added since the vehicle left the ground
# (MissionFlight._liftoff_lag_s), is the hover thrust: d^_z starts from it, and the
# mission's reference starts there and then, rising as the vehicle does.
# A vehicle still on the ground at TAKEOFF_RAMP_MAX x the hover thrust for TAKEOFF_STUCK_S
# is stuck or far heavier than configured: the thrust goes to zero and the pilot holds
# (the flight is not completed).
TAKEOFF_RAMP_START = 0.6
TAKEOFF_RAMP_FAST_1_S = 0.4  # up to TAKEOFF_RAMP_SLOW_FROM: no vehicle lifts off there
# A vehicle 20 % lighter than configured (no payload; the outdoor campaigns' mass range)
# lifts at 0.8 x: the ramp is slow from below there (at 0.9 such a vehicle, lifted during
# the fast part, climbed at 0.71 m/s true and was held on its tracking error).
# From there too the vehicle may be light on the ground, and a wind pushes it as soon as
# it leaves: the ramp was level on thrust alone until the lift-off was read (0.6-0.8 s
# after the vehicle left, at 0.1/s), and in a 6 m/s wind the vehicle left at 0.3-0.4 m/s
# downwind before the law was in control (18 of 20 outdoor flights held on their tracking
# error). So from TAKEOFF_RAMP_SLOW_FROM on the law holds it horizontally where the ramp
# got there, the thrust's vertical part still the ramp's and its tilt at most
# ControllerConfig.takeoff_max_tilt_rad, as PX4's take-off ramp flies its position
# control with MPC_TILTMAX_LND. Not below: on the pad the law would tilt the vehicle
# after the estimate's drift (our SITL's GPS-grade estimate: 0.27 m in 4 s), for seconds.
TAKEOFF_RAMP_SLOW_FROM = 0.75
TAKEOFF_RAMP_RATE_1_S = 0.1  # then: the slower, the less the vehicle jumps at lift-off
# An estimate that rises at less thrust than this may be drifting, not lifting: PX4 SIH's
# EKF2 climbed 0.75 m (and in another run sank 0.17 m) with the vehicle on the ground at
# 0.6-0.82 x the hover thrust. Below it the ramp pauses while the estimate rises, and only
# a rise that goes on accelerating at the held thrust (TAKEOFF_LIGHT_RISE_M_S: a vehicle
# lighter than configured) is a lift-off, taught as it is.
TAKEOFF_MIN_LIFT = 0.85
TAKEOFF_LIGHT_RISE_M_S = 0.2
# A lift-off below TAKEOFF_TRUST_LOW x the configured hover thrust teaches only down to
# there; d^_z learns the rest in flight. It was 0.95 while a lift-off could be a height
# drift (PX4 SIH: a vehicle still on the ground then sat at the taught 0.65-0.86 x); read
# on the rise's speed, a lift-off at 0.85 x is a vehicle 15 % lighter, which the 0.95
# floor sent up at 0.5 m/s (25 % lighter: 0.51 m past the reference, held).
TAKEOFF_TRUST_LOW = 0.75
TAKEOFF_RAMP_MAX = 1.4
TAKEOFF_LAG_S = 0.1
TAKEOFF_STUCK_S = 2.0
LIFTOFF_SPEED_M_S = 0.1
# The rise is the least-squares slope of the estimate's height over LIFTOFF_WINDOW_S, not
# its low-passed speed: on 5 mm of white noise (SIM_GPS_NOISE 0.005, the campaigns' top)
# that speed crossed 0.1 m/s with the vehicle on the pad (1 of 15 seeds; campaign seed 47:
# a hover thrust 7 % low taught, then held); the window's slope has a std of 0.015 m/s.
LIFTOFF_WINDOW_S = 0.3


@dataclass(frozen=True)
class FlightEnvelope:
    """Where the companion agrees to fly, checked on every leg before anything arms:
    at most ``max_altitude_m`` above home and ``max_distance_m`` from it horizontally (a
    cylinder around home, as PX4's GF_MAX_VER_DIST / GF_MAX_HOR_DIST), never below home
    by more than the landing descent. The autopilot's own geofence is the second line."""

    max_altitude_m: float = 30.0
    max_distance_m: float = 100.0

    def __post_init__(self) -> None:
        for name in ("max_altitude_m", "max_distance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")

    def check(self, target_enu_m: tuple[float, float, float], home_enu_m: np.ndarray,
              label: str) -> None:
        dx, dy, dz = (float(a - b) for a, b in zip(target_enu_m, home_enu_m, strict=True))
        if dz > self.max_altitude_m:
            raise MissionError(f"{label}: {dz:.1f} m above home, beyond the envelope's "
                               f"{self.max_altitude_m:g} m (--max-altitude)")
        if dz < -(LAND_BELOW_GROUND_M + MAX_EXTRA_DESCENT_M):
            raise MissionError(f"{label}: {-dz:.1f} m below home")
        if math.hypot(dx, dy) > self.max_distance_m:
            raise MissionError(f"{label}: {math.hypot(dx, dy):.1f} m from home, beyond the "
                               f"envelope's {self.max_distance_m:g} m (--max-distance)")


@dataclass(frozen=True)
class FlightPlan:
    legs: tuple[Leg, ...]
    ground_z_m: float
    lands: bool  # the mission ends with NAV_LAND


def plan_flight(mission: Mission, *, origin: GeodeticOrigin, home_alt_amsl_m: float,
                home_enu_m: np.ndarray, start_enu_m: np.ndarray,
                config: ControllerConfig,
                envelope: FlightEnvelope | None = None,
                clearance: ClearanceRule | None = None,
                takeoff_alt_m: float = DEFAULT_TAKEOFF_ALT_M) -> FlightPlan:
    """Legs of the mission, or MissionError saying why it cannot be flown.
    ``takeoff_alt_m`` (``--takeoff-alt``): the climb from the pad before a first item
    that is not a take-off (``companion.trajectory.waypoints_from_mission``).

    Checks: the mission validates (items, frames, finite coordinates), every leg stays in
    the envelope (default ``FlightEnvelope()``), and no leg asks for a speed at or above
    the axis limit M, or above what the governor holds (we name the leg); with
    ``clearance``, no leg comes nearer the known line than its minimum.
    """
    limit = float(np.min(config.gains.speed_limit))
    validate_mission(mission, max_speed_m_s=limit)
    # The expected ground: home's height (see TOUCHDOWN_LAG_M's comment), not NAV_LAND's.
    ground_z = float(np.asarray(home_enu_m, float)[2])
    lands = any(item.command == Command.NAV_LAND for item in mission.items)
    legs = waypoints_from_mission(mission, origin, home_alt_amsl_m, start_enu_m,
                                  ground_z_m=ground_z, takeoff_alt_m=takeoff_alt_m)
    if not legs:
        raise MissionError("mission has no leg to fly")
    envelope = envelope or FlightEnvelope()
    home = np.asarray(home_enu_m, float)
    for leg in legs:
        envelope.check(leg.target_m, home, leg.label or "leg")
    if clearance is not None:
        clearance.check_plan(start_enu_m, legs)
    try:
        Trajectory.from_waypoints(start_enu_m, legs, speed_limit_m_s=tuple(
            config.gains.speed_limit))
    except ValueError as exc:
        raise MissionError(str(exc)) from None
    _check_governed_speeds(legs, start_enu_m, config)
    return FlightPlan(tuple(legs), ground_z, lands)


def _check_governed_speeds(legs: list[Leg], start_enu_m: np.ndarray,
                           config: ControllerConfig) -> None:
    """Every leg's per-axis speed within what the governor holds (L = M - margin): faster
    legs leave no room for the estimate's velocity error, and the vehicle would lag."""
    here = np.asarray(start_enu_m, float)
    for leg in legs:
        target = np.asarray(leg.target_m, float)
        length = float(np.linalg.norm(target - here))
        if length > 0.0:
            axis_speed = leg.speed_m_s * np.abs(target - here) / length
            for name, v, limit, margin in zip("xyz", axis_speed, config.governed_speed_m_s,
                                              config.speed_margin_m_s, strict=True):
                if v > limit + 1e-9:
                    raise MissionError(
                        f"{leg.label or 'leg'}: {v:.3f} m/s along {name} is above the "
                        f"{limit:.3f} m/s the companion holds (speed limit "
                        f"{limit + margin:.2f} minus a {margin:.3f} m/s margin for the "
                        f"estimate's velocity error)")
        here = target


@dataclass(frozen=True)
class PhaseEvent:
    time_s: float
    phase: FlightPhase
    text: str


@dataclass
class MissionFlight:
    """The flight of one plan: call ``start`` once, then ``step`` every control period.

    Phases: takeoff, inspect, descend, hold (the reference rests, no landing),
    touchdown (on the ground, thrust ramping down), landed (zero thrust until disarmed).
    """

    plan: FlightPlan
    config: ControllerConfig
    yaw_rad: float = 0.5 * math.pi  # ENU: facing North, along the paper's line
    trajectory: Trajectory | None = None
    phase: FlightPhase = "idle"
    events: list[PhaseEvent] = field(default_factory=list)
    predictor: StatePredictor = field(default_factory=StatePredictor)
    corrections: EstimateCorrections = field(default_factory=EstimateCorrections)
    # (time, height) of the raw estimate while held up, the last TOUCHDOWN_CONFIRM_S
    _held_up: deque[tuple[float, float]] = field(default_factory=deque)
    # (time, height, on the rangefinder?) of the take-off ramp: see _rise_m_s
    _rise: deque[tuple[float, float, bool]] = field(default_factory=deque)
    _pad_range_m: float | None = None  # the rangefinder on the pad: lift-off, touchdown
    _pad_z_m: float | None = None  # the estimate's height on the pad, while on the range
    _range_lead_m: float = 0.0  # the estimate's height less the rangefinder's, last step
    _range_climb: list[float] | None = None  # [time, height, low-passed climb] on it
    _touchdown: list[float] | None = None  # [time, thrust] of the last ramp step
    _extra_descent_m: float = 0.0
    _last_thrust: float = 0.0
    _measured_vel_m_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _measured_time_s: float | None = None  # of _measured_vel_m_s (TOUCHDOWN_FILTER_S)
    _measured_pos_m: list[float] | None = None
    _ramp: list[float] | None = None  # [time, thrust] of the take-off ramp's last step
    _stuck_since_s: float | None = None
    _ramp_hold: Trajectory | None = field(default=None, repr=False)  # see _resting_at
    _light_at_xy_m: tuple[float, float] | None = None  # where the ramp got light (x, y)
    failure: str | None = None  # why the flight cannot go on (the pilot hands back)
    # The reference-time governor (control_law.reference_rate) slows the mission's legs;
    # the interruption protocol clears this while it flies its own (approach, inspection
    # hover, search, abort landing): their timing is the protocol's, on the vehicle's clock.
    reference_waits: bool = True
    # Its state: the rate s, ds/dt, the time of the last step, and the trajectory they
    # belong to (another one, set by anyone, starts at s = 1 on its own clock).
    reference_rate: float = 1.0
    _rate_dot_1_s: float = 0.0
    _clock_s: float | None = None
    _clock_trajectory: Trajectory | None = field(default=None, repr=False)
    # (trajectory, per segment: ends where it ends), see _ends_at_flight_end
    _final_ends: tuple[Trajectory, tuple[bool, ...]] | None = field(default=None, repr=False)

    def start(self, state: VehicleState) -> None:
        self.predictor.update(state)
        if state.on_ground:  # the take-off ramp first; the mission starts at lift-off
            self._ramp = [state.time_s, TAKEOFF_RAMP_START * self.config.hover_thrust]
            self._light_at_xy_m = None
            self._pad_range_m = state.range_m
            if state.range_m is not None:
                self._pad_z_m = float(state.pos_enu_m[2])
            self.trajectory = Trajectory.from_waypoints(state.pos_enu_m, [],
                                                        t0_s=state.time_s)
            self._set_phase(state.time_s, "takeoff")
            return
        self._start_mission(state)

    def _start_mission(self, state: VehicleState, *, rising_m_s: float = 0.0) -> None:
        limit = tuple(self.config.gains.speed_limit)
        rising_m_s = min(max(rising_m_s, 0.0), 0.5 * limit[2])  # the lift-off's, kept
        self.trajectory = Trajectory.from_waypoints(
            state.pos_enu_m, self.plan.legs, t0_s=state.time_s,
            start_vel_m_s=(0.0, 0.0, rising_m_s), speed_limit_m_s=limit)
        self._set_phase(state.time_s, self.trajectory.sample(state.time_s).phase)

    @property
    def landed(self) -> bool:
        """On the ground: touched down (thrust ramping down) or idle; the autopilot may
        disarm from here on, and the flight then counts as landed."""
        return self.phase in ("touchdown", "landed")

    @property
    def hover_thrust_estimate(self) -> float:
        """The hover thrust the flight has learned: what the law sends to hover, the
        configured one less d^_z (see StatePredictor.seed_hover_thrust)."""
        g = STANDARD_GRAVITY_M_S2
        return self.config.hover_thrust * (g - self.predictor.disturbance_m_s2[2]) / g

    def _set_phase(self, time_s: float, phase: FlightPhase | Phase) -> None:
        if phase == "done":  # the reference is complete and holds its end point
            phase = "hold"
        if phase != self.phase:
            self.phase = phase
            self.events.append(PhaseEvent(time_s, phase, f"Phase: {phase}"))

    def step(self, state: VehicleState, *, command_delay_s: float = 0.0,
             shift_m: np.ndarray | None = None) -> ControlOutput:
        """The setpoint for ``state``; ``command_delay_s``: from the state's time to when
        the setpoint takes effect (its age plus the uplink), predicted across.
        ``shift_m``: subtracted from the estimate's position (the inspection's line
        correction). The law flies on the estimate less its absorbed sudden corrections
        (``companion.estimate_corrections``); the ramps and the touchdown tests read it
        as it is."""
        if self.trajectory is None:
            raise RuntimeError("MissionFlight.step before start")
        law = self._take_off_height(self.corrections.view(state), state.range_m)
        if shift_m is not None:
            state = replace(state, pos_enu_m=np.asarray(state.pos_enu_m) - shift_m)
            law = replace(law, pos_enu_m=np.asarray(law.pos_enu_m) - shift_m)
        if self.phase == "landed" or self.failure is not None:
            return idle_output(state, self.trajectory, self.yaw_rad)
        self.predictor.update(law)
        self._filter_measured_velocity(state)
        if self._ramp is not None:
            out = self._ramp_up(state, law, command_delay_s)
            if out is not None:
                return out
        if self._touchdown is not None:
            return self._ramp_down(state, command_delay_s)
        ref = self._reference_now(law, state.time_s)  # also the law's reference below
        ref_phase = ref.phase
        # A landing: the reference ends under the expected ground (not a hover point the
        # interruption protocol holds, whose reference is "done" too).
        landing = self.plan.lands and ref_phase in ("descend", "done") and \
            float(self.trajectory.end_pos_m[2]) < self.plan.ground_z_m and \
            self._on_final_leg(ref)
        if landing and self._touched_down(law, ref, float(state.pos_enu_m[2]), state.range_m):
            self._touchdown = [state.time_s, self._last_thrust]
            self._set_phase(state.time_s, "touchdown")
            return self._ramp_down(state, command_delay_s)
        if landing and ref_phase == "done":
            ref_phase = "descend"  # until touchdown (the reference rests under the ground)
            self._descend_further(state)
        self._set_phase(state.time_s, ref_phase)
        return self._fly(law, ref, command_delay_s)

    def _reference_now(self, law: VehicleState, time_s: float) -> RefSample:
        """The reference at time_s as the law flies it, the reference-time governor's clock
        advanced to time_s (``control_law.reference_rate``): the trajectory is delayed by
        the (1 - s) dt it waited over the last step (so whoever samples it at the vehicle's
        time, the protocol and the camera's triggers too, gets r(tau)), then s updated on
        the along-track lag of ``law`` (the law's view of the vehicle). No lag on the
        landing leg: its reference ends under the ground, and the touchdown tests read the
        vehicle's lag behind it."""
        trajectory = self.trajectory
        assert trajectory is not None
        if trajectory is not self._clock_trajectory:  # a new reference: its own clock
            self.reference_rate, self._rate_dot_1_s = 1.0, 0.0
            self._clock_trajectory, self._clock_s = trajectory, None
        dt_s = 0.0 if self._clock_s is None else max(time_s - self._clock_s, 0.0)
        self._clock_s = time_s
        if self.reference_rate < 1.0 and dt_s > 0.0:
            trajectory = trajectory.delayed((1.0 - self.reference_rate) * dt_s)
            self.trajectory = self._clock_trajectory = trajectory
        ref = trajectory.sample(time_s)
        lag_m = 0.0
        direction = trajectory.along_track(ref) if self.reference_waits else None
        if direction is not None and not self._landing_leg(ref):
            p0, p1, p2 = np.asarray(law.pos_enu_m, float).tolist()
            r0, r1, r2 = ref.pos_m.tolist()
            d0, d1, d2 = direction
            lag_m = (r0 - p0) * d0 + (r1 - p1) * d1 + (r2 - p2) * d2
        self.reference_rate, self._rate_dot_1_s = reference_rate(
            self.reference_rate, along_track_lag_m=lag_m, dt_s=dt_s,
            wait=self.config.reference_wait)
        if self.reference_rate == 1.0 and self._rate_dot_1_s == 0.0:
            return ref
        return self._law_reference().sample(time_s)

    def _law_reference(self) -> Trajectory | TimeScaledReference:
        """What the law samples: the trajectory, or it flown at the rate s."""
        trajectory = self.trajectory
        assert trajectory is not None
        if trajectory is not self._clock_trajectory or self._clock_s is None or \
                (self.reference_rate == 1.0 and self._rate_dot_1_s == 0.0):
            return trajectory
        return TimeScaledReference(trajectory, self._clock_s, self.reference_rate,
                                   self._rate_dot_1_s)

    def reference_sample(self, time_s: float) -> RefSample:
        """The reference as the law flies it at time_s (velocity and acceleration scaled by
        the reference-time governor's rate): where a replanned reference must start from
        to continue it."""
        if self.trajectory is None:
            raise RuntimeError("MissionFlight.reference_sample before start")
        return self._law_reference().sample(time_s)

    def _landing_leg(self, ref: RefSample) -> bool:
        """On the leg that lands: the last one, ending under the expected ground."""
        assert self.trajectory is not None
        return self.plan.lands and \
            float(self.trajectory.end_pos_m[2]) < self.plan.ground_z_m and \
            self._on_final_leg(ref)

    def _take_off_height(self, law: VehicleState, range_m: float | None) -> VehicleState:
        """``law`` with its height on the rangefinder while taking off (see
        TOUCHDOWN_RANGE_M's note); the first step after, the difference is absorbed."""
        pad_z, pad_range = self._pad_z_m, self._pad_range_m
        if pad_z is None or pad_range is None:
            return law
        pos = np.array(law.pos_enu_m, dtype=float)
        height_z = None if range_m is None else pad_z + (range_m - pad_range)
        last = self._range_climb
        if self.phase == "takeoff" and height_z is not None and \
                range_m - pad_range < TAKEOFF_RANGE_HANDOVER_M and \
                (last is None or abs(height_z - last[1]) <= RANGE_STEP_M):
            self._range_lead_m = float(pos[2]) - height_z
            pos[2] = height_z
            vel = np.array(law.vel_enu_m_s, dtype=float)
            vel[2] = self._range_climb_m_s(law.time_s, height_z)
            return replace(law, pos_enu_m=pos, vel_enu_m_s=vel)
        self._pad_z_m = None  # the estimate from now on, less what it led by
        self.corrections.absorb((0.0, 0.0, self._range_lead_m))
        pos[2] -= self._range_lead_m
        return replace(law, pos_enu_m=pos)

    def _range_climb_m_s(self, time_s: float, height_z_m: float) -> float:
        """The rangefinder height's rate, low-passed (TOUCHDOWN_FILTER_S)."""
        last = self._range_climb
        if last is None or not time_s > last[0]:
            climb = 0.0 if last is None else last[2]
        else:
            dt = time_s - last[0]
            climb = last[2] + _filter_gain(dt) * ((height_z_m - last[1]) / dt - last[2])
        self._range_climb = [time_s, height_z_m, climb]
        return climb

    def _on_final_leg(self, ref: RefSample) -> bool:
        """The reference is on the leg that ends the flight (a plan may descend earlier:
        from an autopilot's own take-off height to a lower first waypoint)."""
        assert self.trajectory is not None
        segments = self.trajectory.segments
        if not segments or ref.phase == "done":
            return True
        return self._ends_at_flight_end()[ref.segment_index]

    def _ends_at_flight_end(self) -> tuple[bool, ...]:
        """Per segment of the trajectory: does it end where the trajectory ends? Computed
        once per trajectory (np.allclose every step was a twentieth of the lockstep's)."""
        trajectory = self.trajectory
        assert trajectory is not None
        cached = self._final_ends
        if cached is None or cached[0] is not trajectory:
            end = trajectory.end_pos_m
            cached = (trajectory, tuple(bool(np.allclose(s.end_pos_m, end, atol=1e-3))
                                        for s in trajectory.segments))
            self._final_ends = cached
        return cached[1]

    def _resting_at(self, pos_enu_m: np.ndarray, time_s: float) -> Trajectory:
        """``Trajectory.from_waypoints(pos_enu_m, [], t0_s=time_s)``. Its last one, moved:
        planning a trajectory from scratch on every step of the ramp was a twentieth of
        the lockstep's Scenario 1 (a legless trajectory is its start and its time)."""
        last = self._ramp_hold
        pos = np.array(pos_enu_m, dtype=float)
        if last is None or last is not self.trajectory or pos.shape != (3,) or \
                not (math.isfinite(time_s) and all(math.isfinite(p) for p in pos.tolist())):
            return Trajectory.from_waypoints(pos_enu_m, [], t0_s=time_s)  # (its checks)
        return replace(last, start_m=pos, t0_s=float(time_s))

    def _fly(self, state: VehicleState, ref: RefSample | None,
             command_delay_s: float) -> ControlOutput:
        out = self._law_output(state, ref, command_delay_s)
        self.predictor.command(state.time_s + command_delay_s, out.u_m_s2)
        self._last_thrust = out.thrust
        return out

    def _law_output(self, state: VehicleState, ref: RefSample | None,
                    command_delay_s: float) -> ControlOutput:
        """The law on the state predicted across ``command_delay_s`` (nothing recorded)."""
        assert self.trajectory is not None
        pos, vel, governed = self.predictor.predict_governed(command_delay_s)
        predicted = VehicleState(state.time_s + command_delay_s, pos, vel, state.on_ground)
        return control_step(state, self._law_reference(), self.yaw_rad, self.config, ref=ref,
                            predicted=predicted,
                            disturbance_m_s2=np.array(self.predictor.disturbance_m_s2),
                            governed_vel_m_s=governed)

    def _ramp_up(self, state: VehicleState, law: VehicleState,
                 command_delay_s: float) -> ControlOutput | None:
        """The take-off ramp (see TAKEOFF_RAMP_START); None once lifted off. Lift-off is
        read on ``state``; the reference rests at ``law`` (the law's view of it)."""
        assert self.trajectory is not None and self._ramp is not None
        hover = self.config.hover_thrust
        last_s, thrust = self._ramp
        rate_1_s = TAKEOFF_RAMP_RATE_1_S if thrust >= TAKEOFF_RAMP_SLOW_FROM * hover \
            else TAKEOFF_RAMP_FAST_1_S
        rate = rate_1_s * hover
        rise_m_s = self._rise_m_s(state)
        rising = rise_m_s >= LIFTOFF_SPEED_M_S
        if rising and thrust >= TAKEOFF_MIN_LIFT * hover:
            measured = thrust - rate * self._liftoff_lag_s(rate_1_s, command_delay_s,
                                                           rise_m_s)
            return self._lifted_off(law, max(measured / hover, TAKEOFF_TRUST_LOW))
        if rising and rise_m_s >= TAKEOFF_LIGHT_RISE_M_S:  # at a thrust held since it rose
            return self._lifted_off(law, thrust / hover)
        if not rising:  # (rising below TAKEOFF_MIN_LIFT: the thrust held, see above)
            thrust = min(thrust + rate * max(state.time_s - last_s, 0.0),
                         TAKEOFF_RAMP_MAX * hover)
        self._ramp = [state.time_s, thrust]
        if thrust < TAKEOFF_RAMP_MAX * hover:
            self._stuck_since_s = None
        elif self._stuck_since_s is None:
            self._stuck_since_s = state.time_s
        elif state.time_s - self._stuck_since_s >= TAKEOFF_STUCK_S:
            self.failure = (f"no lift-off at {thrust:.2f} thrust ({TAKEOFF_RAMP_MAX:g} x the "
                            f"hover thrust {hover:g})")
            return idle_output(state, self.trajectory, self.yaw_rad)
        self._last_thrust = thrust
        # The acceleration the ramp's thrust gives once the vehicle is off the ground (none
        # while the ground holds it): at hand-over the predictor then carries the climb the
        # link's delay hides (with zero, a 0.1-0.15 s delay let the take-off reach
        # 0.50-0.66 m/s true in the latency sweep, the predicted climb 0.4 m/s behind).
        lift_m_s2 = max(0.0, STANDARD_GRAVITY_M_S2 * (thrust / hover - 1.0))
        if thrust < TAKEOFF_RAMP_SLOW_FROM * hover:
            # The reference rests where the vehicle is, so the mission's starts from it.
            self.trajectory = self._ramp_hold = self._resting_at(law.pos_enu_m, state.time_s)
            self.predictor.command(state.time_s + command_delay_s,
                                   np.array([0.0, 0.0, lift_m_s2]))
            return level_output(law, self.trajectory, self.yaw_rad, thrust)  # (its reference)
        # Light on the ground from here: the law holds it horizontally where it got light
        # (see TAKEOFF_RAMP_SLOW_FROM), its reference resting there at the vehicle's height.
        if self._light_at_xy_m is None:
            self._light_at_xy_m = tuple(np.asarray(law.pos_enu_m, float).tolist()[:2])
        hold_x, hold_y = self._light_at_xy_m
        self.trajectory = self._ramp_hold = self._resting_at(
            np.array([hold_x, hold_y, float(law.pos_enu_m[2])]), state.time_s)
        out = ramp_output(self._law_output(law, None, command_delay_s), thrust, self.yaw_rad,
                          self.config)
        ux, uy, _ = out.u_m_s2.tolist()
        self.predictor.command(state.time_s + command_delay_s, np.array([ux, uy, lift_m_s2]))
        return out

    def _rise_m_s(self, state: VehicleState) -> float:
        """See LIFTOFF_WINDOW_S (0 until the window is full). Read on the downward
        rangefinder when one read on the pad and still reads (``companion.rangefinder``:
        an estimate drifting up on the pad is no lift-off there), else on the estimate;
        never both in one window."""
        by_range = self._pad_range_m is not None and state.range_m is not None
        height_m = float(state.range_m) if by_range else float(state.pos_enu_m[2])
        window = self._rise
        if window and window[-1][2] != by_range:  # the rangefinder stopped (or came back)
            window.clear()
        now_s = state.time_s
        window.append((now_s, height_m, by_range))
        while len(window) > 2 and now_s - window[1][0] >= LIFTOFF_WINDOW_S:
            window.popleft()
        if now_s - window[0][0] < LIFTOFF_WINDOW_S:
            return 0.0
        return _slope([(t, h) for t, h, _ in window])

    def _lifted_off(self, law: VehicleState, hover_fraction: float) -> None:
        """The ramp ends: d^_z seeded with the hover thrust it found, the mission starts."""
        self._ramp = self._light_at_xy_m = None
        self.predictor.seed_hover_thrust(hover_fraction)
        self.predictor.lifted_off()
        self._start_mission(law, rising_m_s=self._measured_vel_m_s[2])

    def _liftoff_lag_s(self, rate_1_s: float, command_delay_s: float,
                       rise_m_s: float) -> float:
        """From the thrust that lifted the vehicle to now. On a ramp of r (fraction of the
        hover thrust per second) the vehicle, once lifted, accelerates at g r t: it takes
        sqrt(2 v / (g r)) to reach the rise v seen now (0.32 s to 0.1 m/s), plus the
        motors' and the state's lag and the link's delay. v: the rangefinder's rise where
        the lift-off was read on it, else the estimate's low-passed climb."""
        by_range = self._pad_range_m is not None
        rising = max(rise_m_s if by_range else self._measured_vel_m_s[2], 0.0)
        seen_s = math.sqrt(2.0 * rising / (STANDARD_GRAVITY_M_S2 * rate_1_s))
        return seen_s + TAKEOFF_LAG_S + max(command_delay_s, 0.0)

    def _touched_down(self, state: VehicleState, ref: RefSample, raw_z_m: float,
                      range_m: float | None) -> bool:
        """The land detector, or the vehicle held up above a sinking reference, either
        for TOUCHDOWN_CONFIRM_S and with the vehicle not sinking over that time (or, far
        above it, not sinking as fast: TOUCHDOWN_DEEP_LAG_M): never one message (a spoofed
        or stale EXTENDED_SYS_STATE "on ground" in the air cut the thrust). ``raw_z_m``:
        the estimate's height as it is (the speed is read on it). With the rangefinder
        (``range_m``, see TOUCHDOWN_RANGE_M), its reading alone."""
        window = self._held_up
        above_m = float(state.pos_enu_m[2]) - float(ref.pos_m[2])
        by_range = self._pad_range_m is not None and range_m is not None
        if by_range:
            down = range_m <= self._pad_range_m + TOUCHDOWN_RANGE_M
        else:
            down = state.on_ground or above_m >= TOUCHDOWN_LAG_M
        if not down:
            window.clear()
            return False
        now_s = state.time_s
        window.append((now_s, float(range_m) if by_range else raw_z_m))
        while len(window) > 2 and now_s - window[1][0] >= TOUCHDOWN_CONFIRM_S:
            window.popleft()  # the oldest kept is the last at or before the window's start
        start_s = window[0][0]
        if now_s - start_s < TOUCHDOWN_CONFIRM_S:
            return False
        mid_s = 0.5 * (start_s + now_s)
        halves = ([w for w in window if w[0] <= mid_s], [w for w in window if w[0] >= mid_s])
        low = -TOUCHDOWN_SPEED_M_S
        if above_m >= TOUCHDOWN_DEEP_LAG_M and not by_range:
            low = min(low, float(ref.vel_m_s[2]))
        return all(len(h) >= 2 and low < _slope(h) < TOUCHDOWN_RISE_M_S for h in halves)

    def _filter_measured_velocity(self, state: VehicleState) -> None:
        """The velocity of the estimate's position, low-passed: the estimate's velocity
        field can read -0.15 m/s for seconds on the ground (an EKF's wander), and the
        predictor's model expects the commanded acceleration, which the ground cancels."""
        pos = np.asarray(state.pos_enu_m, float).tolist()
        last, last_pos = self._measured_time_s, self._measured_pos_m
        self._measured_time_s, self._measured_pos_m = state.time_s, pos
        if last is None or last_pos is None or not state.time_s > last:
            return
        dt = state.time_s - last
        k = _filter_gain(dt)
        self._measured_vel_m_s = [v + k * ((b - a) / dt - v) for v, a, b in
                                  zip(self._measured_vel_m_s, last_pos, pos, strict=True)]

    def _descend_further(self, state: VehicleState) -> None:
        """The reference rests under the expected ground and the vehicle still flies."""
        assert self.trajectory is not None
        if self._extra_descent_m >= MAX_EXTRA_DESCENT_M:
            return  # holds there: the pilot's supervision hands back control
        self._extra_descent_m += EXTRA_DESCENT_M
        end = self.trajectory.end_pos_m
        leg = Leg((float(end[0]), float(end[1]), float(end[2]) - EXTRA_DESCENT_M),
                  self.plan.legs[-1].speed_m_s, label="descend further")
        self.trajectory = Trajectory.from_waypoints(
            end, [leg], t0_s=state.time_s, speed_limit_m_s=tuple(self.config.gains.speed_limit),
            initial_phase="descend")

    def _ramp_down(self, state: VehicleState, command_delay_s: float) -> ControlOutput:
        """Level, thrust to zero over TOUCHDOWN_RAMP_S while slow; resume if sinking."""
        assert self.trajectory is not None and self._touchdown is not None
        vel = self._measured_vel_m_s
        pad, range_m = self._pad_range_m, state.range_m
        if pad is not None and range_m is not None:
            airborne = range_m > pad + 2.0 * TOUCHDOWN_RANGE_M
        else:
            airborne = vel[2] < -TOUCHDOWN_ABORT_SINK_M_S and not state.on_ground
        if airborne:
            self._touchdown = None  # no ground after all: fly the descent again
            self._held_up.clear()
            self._set_phase(state.time_s, "descend")
            return self._fly(state, self.reference_sample(state.time_s), command_delay_s)
        last_s, thrust = self._touchdown
        if math.hypot(vel[0], vel[1]) <= TOUCHDOWN_SLIDE_M_S:  # sliding: hold it, level
            rate = max(self._last_thrust, 0.05) / TOUCHDOWN_RAMP_S
            thrust = max(0.0, thrust - rate * max(state.time_s - last_s, 0.0))
        self._touchdown = [state.time_s, thrust]
        if thrust == 0.0:
            self._set_phase(state.time_s, "landed")
            return idle_output(state, self.trajectory, self.yaw_rad)
        return level_output(state, self.trajectory, self.yaw_rad, thrust)


def _filter_gain(dt_s: float) -> float:
    """The gain over dt_s of the ramps' first-order low-pass (TOUCHDOWN_FILTER_S)."""
    return 1.0 - math.exp(-dt_s / TOUCHDOWN_FILTER_S)


def _slope(samples: list[tuple[float, float]]) -> float:
    """The least-squares slope of (time, value) samples (0 without two distinct times)."""
    n = len(samples)
    t_mean = sum(t for t, _ in samples) / n
    v_mean = sum(v for _, v in samples) / n
    num = sum((t - t_mean) * (v - v_mean) for t, v in samples)
    den = sum((t - t_mean) ** 2 for t, _ in samples)
    return num / den if den > 0.0 else 0.0
