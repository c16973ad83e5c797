"""A mission flown by the finite-time law: plan, phases, touchdown. Transport-free.

``plan_flight`` turns a mission (as downloaded from the autopilot, or a ``.plan``) into
legs and checks, before anything is armed, that it can be flown under the axis speed
limit. ``MissionFlight`` then produces one ``ControlOutput`` per control period from the
vehicle state, and reports phase changes (take-off, inspect, descend, landed) as events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.controller import (
    ControllerConfig,
    ControlOutput,
    VehicleState,
    control_step,
    idle_output,
)
from companion.trajectory import Leg, Trajectory, waypoints_from_mission
from missions.frames import GeodeticOrigin
from missions.mission import Command, Mission, MissionError, item_position_enu
from missions.mission_io import validate_mission

# Touchdown, while descending: the autopilot says it is on the ground, or (an autopilot
# that does not say) the reference came to rest (under the ground: the descent aims
# trajectory.LAND_BELOW_GROUND_M below it) TOUCHDOWN_SETTLE_S ago and the vehicle is
# within TOUCHDOWN_HEIGHT_M of the planned ground at below TOUCHDOWN_SPEED_M_S. Not on
# height alone while the reference still descends: with a few mm of position noise the
# vehicle can be 2-3 cm up, and cutting the thrust there drops it at 0.5 m/s.
TOUCHDOWN_HEIGHT_M = 0.03
TOUCHDOWN_SPEED_M_S = 0.05
TOUCHDOWN_SETTLE_S = 1.0


@dataclass(frozen=True)
class FlightPlan:
    legs: tuple[Leg, ...]
    ground_z_m: float
    lands: bool  # the mission ends with NAV_LAND


def _ground_z(mission: Mission, origin: GeodeticOrigin, home_alt_amsl_m: float,
              home_enu_m: np.ndarray) -> tuple[float, bool]:
    """Ground height at the landing point: NAV_LAND's altitude when set, else home's."""
    for item in mission.items:
        if item.command == Command.NAV_LAND:
            pos = item_position_enu(item, origin, home_alt_amsl_m) if \
                math.isfinite(item.z) else None
            return (float(pos[2]) if pos is not None else float(home_enu_m[2])), True
    return float(home_enu_m[2]), False


def plan_flight(mission: Mission, *, origin: GeodeticOrigin, home_alt_amsl_m: float,
                home_enu_m: np.ndarray, start_enu_m: np.ndarray,
                config: ControllerConfig) -> FlightPlan:
    """Legs of the mission, or MissionError saying why it cannot be flown.

    Checks: the mission validates (items, frames, finite coordinates), and no leg asks
    for a speed at or above the axis limit M (the trajectory raises, we name the leg).
    """
    limit = float(np.min(config.gains.speed_limit))
    validate_mission(mission, max_speed_m_s=limit)
    ground_z, lands = _ground_z(mission, origin, home_alt_amsl_m, home_enu_m)
    legs = waypoints_from_mission(mission, origin, home_alt_amsl_m, start_enu_m,
                                  ground_z_m=ground_z)
    if not legs:
        raise MissionError("mission has no leg to fly")
    try:
        Trajectory.from_waypoints(start_enu_m, legs, speed_limit_m_s=tuple(
            config.gains.speed_limit))
    except ValueError as exc:
        raise MissionError(str(exc)) from None
    return FlightPlan(tuple(legs), ground_z, lands)


@dataclass(frozen=True)
class PhaseEvent:
    time_s: float
    phase: str
    text: str


@dataclass
class MissionFlight:
    """The flight of one plan: call ``start`` once, then ``step`` every control period."""

    plan: FlightPlan
    config: ControllerConfig
    yaw_rad: float = 0.5 * math.pi  # ENU: facing North, along the paper's line
    trajectory: Trajectory | None = None
    phase: str = "idle"
    events: list[PhaseEvent] = field(default_factory=list)

    def start(self, state: VehicleState) -> None:
        self.trajectory = Trajectory.from_waypoints(
            state.pos_enu_m, self.plan.legs, t0_s=state.time_s,
            speed_limit_m_s=tuple(self.config.gains.speed_limit))
        self._set_phase(state.time_s, self.trajectory.sample(state.time_s).phase)

    @property
    def landed(self) -> bool:
        return self.phase == "landed"

    def _set_phase(self, time_s: float, phase: str) -> None:
        if phase == "done":  # the reference is complete and holds its end point
            phase = "hold"
        if phase != self.phase:
            self.phase = phase
            self.events.append(PhaseEvent(time_s, phase, f"Phase: {phase}"))

    def step(self, state: VehicleState) -> ControlOutput:
        if self.trajectory is None:
            raise RuntimeError("MissionFlight.step before start")
        if self.landed:
            return idle_output(state, self.trajectory, self.yaw_rad)
        ref = self.trajectory.sample(state.time_s)  # also the law's reference below
        ref_phase = ref.phase
        settled = state.time_s >= self.trajectory.end_time_s + TOUCHDOWN_SETTLE_S
        on_ground = state.on_ground or (
            settled and state.pos_enu_m[2] - self.plan.ground_z_m < TOUCHDOWN_HEIGHT_M and
            abs(state.vel_enu_m_s[2]) < TOUCHDOWN_SPEED_M_S)
        if self.plan.lands and ref_phase in ("descend", "done") and on_ground:
            self._set_phase(state.time_s, "landed")
            return idle_output(state, self.trajectory, self.yaw_rad)
        if self.plan.lands and ref_phase == "done":
            ref_phase = "descend"  # until touchdown (the reference rests under the ground)
        self._set_phase(state.time_s, ref_phase)
        return control_step(state, self.trajectory, self.yaw_rad, self.config, ref=ref)
