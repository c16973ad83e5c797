"""What each auto mode asks the position controller for: hold, take-off, land, return, mission.

A behaviour is started at a time from the current estimate and is asked for a
``PositionSetpoint`` every control period; ``None`` means "stay idle on the ground".
Behaviours never touch the vehicle: the autopilot owns arming, modes and failsafes.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from missions.frames import GeodeticOrigin
from missions.mission import Command, MissionError, MissionItem
from missions.mission_io import CAMERA_ITEMS, SKIPPED_COMMANDS
from missions.route import (
    FlightSpeeds,
    LegKind,
    MissionSpeeds,
    RouteLeg,
    item_legs,
    segment_speed_m_s,
)
from sitl.auto_trajectory import LineProfile
from sitl.params import ParamStore
from sitl.position_control import PositionSetpoint
from sitl.sensors import EstimatedState


@dataclass
class NavContext:
    """What behaviours may read: parameters, the estimate, home, landed flag."""

    params: ParamStore
    origin: GeodeticOrigin
    home_enu_m: np.ndarray
    landed: bool = True


class Behaviour:
    done: bool = False

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint | None:
        raise NotImplementedError


class Hold(Behaviour):
    """Hold a position and heading; idle if started on the ground."""

    def __init__(self, pos_enu_m: np.ndarray, yaw_rad: float, *, on_ground: bool) -> None:
        self.pos = pos_enu_m.copy()
        self.yaw = yaw_rad
        self.on_ground = on_ground

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint | None:
        if self.on_ground and ctx.landed:
            return None
        self.on_ground = False
        return PositionSetpoint(self.pos, yaw_rad=self.yaw)


class FollowLine(Behaviour):
    """Fly a straight rest-to-rest segment, then hold its end (done when within radius)."""

    def __init__(self, profile: LineProfile, start_time_s: float, yaw_rad: float,
                 acceptance_m: float) -> None:
        self.profile = profile
        self.t0 = start_time_s
        self.yaw = yaw_rad
        self.acceptance_m = acceptance_m

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint:
        t = est.time_s - self.t0
        pos, vel, acc = self.profile.sample(t)
        if t >= self.profile.duration_s and \
                np.linalg.norm(est.pos_enu_m - self.profile.end_enu_m) <= self.acceptance_m:
            self.done = True
        return PositionSetpoint(pos, vel, acc, yaw_rad=self.yaw)


class Land(Behaviour):
    """Descend at MPC_LAND_SPEED over a fixed point until the land detector triggers."""

    def __init__(self, xy_enu_m: np.ndarray, yaw_rad: float) -> None:
        self.xy = xy_enu_m[:2].copy()
        self.yaw = yaw_rad

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint | None:
        if ctx.landed:
            self.done = True
            return None
        speed = ctx.params["MPC_LAND_SPEED"]
        # xy held by position, z flown by velocity (NaN: that axis has no position target)
        pos = np.array([self.xy[0], self.xy[1], math.nan])
        return PositionSetpoint(pos, np.array([0.0, 0.0, -speed]), yaw_rad=self.yaw)


_NO_SPEEDS = MissionSpeeds()  # the mission asked for none: the MPC_* cruise speeds


def line_to(
    start: np.ndarray, end: np.ndarray, ctx: NavContext, now_s: float, yaw_rad: float,
    *, horizontal_m_s: float | None = None, vertical_m_s: float | None = None,
    speeds: MissionSpeeds = _NO_SPEEDS,
) -> FollowLine:
    """A FollowLine at the given speeds, else those the mission asked for (``speeds``),
    else the MPC_* cruise ones; limited by the MPC_* maxima."""
    p = ctx.params
    horizontal = min(horizontal_m_s or speeds.horizontal_m_s or p["MPC_XY_CRUISE"],
                     p["MPC_XY_VEL_MAX"])
    up = min(vertical_m_s or speeds.climb_m_s or p["MPC_Z_V_AUTO_UP"], p["MPC_Z_VEL_MAX_UP"])
    down = min(vertical_m_s or speeds.descent_m_s or p["MPC_Z_V_AUTO_DN"],
               p["MPC_Z_VEL_MAX_DN"])
    speed = segment_speed_m_s(start, end, horizontal_m_s=horizontal, up_m_s=up, down_m_s=down)
    delta = end - start
    accel = p["MPC_ACC_HOR"] if math.hypot(delta[0], delta[1]) > abs(delta[2]) \
        else p["MPC_ACC_VERT"]
    profile = LineProfile(start.copy(), end.copy(), speed, accel)
    return FollowLine(profile, now_s, yaw_rad, p["NAV_ACC_RAD"])


def vehicle_speeds(params: ParamStore) -> FlightSpeeds:
    """The MPC_* speeds as ``missions.route`` names them, within the MPC_* maxima."""
    p = params
    return FlightSpeeds(
        horizontal_m_s=min(p["MPC_XY_CRUISE"], p["MPC_XY_VEL_MAX"]),
        climb_m_s=min(p["MPC_Z_V_AUTO_UP"], p["MPC_Z_VEL_MAX_UP"]),
        descent_m_s=min(p["MPC_Z_V_AUTO_DN"], p["MPC_Z_VEL_MAX_DN"]),
        takeoff_m_s=min(p["MPC_TKO_SPEED"], p["MPC_Z_VEL_MAX_UP"]),
        land_m_s=p["MPC_LAND_SPEED"])


def _capped(asked: MissionSpeeds, params: ParamStore) -> MissionSpeeds:
    """The mission's speeds within the MPC_* maxima (PX4 limits DO_CHANGE_SPEED so)."""
    def cap(value: float | None, limit: str) -> float | None:
        return None if value is None else min(value, params[limit])
    return MissionSpeeds(cap(asked.horizontal_m_s, "MPC_XY_VEL_MAX"),
                         cap(asked.climb_m_s, "MPC_Z_VEL_MAX_UP"),
                         cap(asked.descent_m_s, "MPC_Z_VEL_MAX_DN"))


def follow(leg: RouteLeg, ctx: NavContext, now_s: float, yaw_rad: float) -> FollowLine:
    """A FollowLine along one of ``missions.route``'s legs at its speed."""
    p = ctx.params
    start, end = np.array(leg.start_enu_m), np.array(leg.target_enu_m)
    delta = end - start
    accel = p["MPC_ACC_HOR"] if math.hypot(delta[0], delta[1]) > abs(delta[2]) \
        else p["MPC_ACC_VERT"]
    return FollowLine(LineProfile(start, end, leg.speed_m_s, accel), now_s, yaw_rad,
                      p["NAV_ACC_RAD"])


def takeoff(est: EstimatedState, ctx: NavContext, altitude_enu_m: float,
            yaw_rad: float) -> FollowLine:
    start = est.pos_enu_m.copy()
    end = np.array([start[0], start[1], altitude_enu_m])
    return line_to(start, end, ctx, est.time_s, yaw_rad,
                   vertical_m_s=ctx.params["MPC_TKO_SPEED"])


class Sequence(Behaviour):
    """Behaviours one after another, each built when the previous one is done."""

    def __init__(self, steps: list[Callable[[EstimatedState], Behaviour]]) -> None:
        self._steps = list(steps)
        self._current: Behaviour | None = None
        self._last_sp: PositionSetpoint | None = None

    @property
    def current(self) -> Behaviour | None:
        """The step being flown (None before the first setpoint)."""
        return self._current

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint | None:
        while self._current is None or self._current.done:
            if not self._steps:
                self.done = True
                return self._last_sp
            self._current = self._steps.pop(0)(est)
        self._last_sp = self._current.setpoint(est, ctx)
        return self._last_sp


def return_to_launch(est: EstimatedState, ctx: NavContext, yaw_rad: float) -> Sequence:
    """Climb to RTL_RETURN_ALT above home (if lower), fly home, land."""
    home = ctx.home_enu_m
    return_z = max(est.pos_enu_m[2], home[2] + ctx.params["RTL_RETURN_ALT"])

    def climb(e: EstimatedState) -> Behaviour:
        end = np.array([e.pos_enu_m[0], e.pos_enu_m[1], return_z])
        return line_to(e.pos_enu_m, end, ctx, e.time_s, yaw_rad)

    def fly_home(e: EstimatedState) -> Behaviour:
        end = np.array([home[0], home[1], return_z])
        return line_to(e.pos_enu_m, end, ctx, e.time_s, yaw_rad)

    return Sequence([climb, fly_home, lambda e: Land(home, yaw_rad)])


class MissionRunner(Behaviour):
    """Flies mission items in order, reporting the current item and the reached ones."""

    def __init__(
        self, items: list[MissionItem], first_seq: int, est: EstimatedState, ctx: NavContext,
        yaw_rad: float, *, on_current: Callable[[int], None],
        on_reached: Callable[[int], None],
        on_camera: Callable[[int, MissionItem], None] | None = None,
    ) -> None:
        self.items = items
        self.seq = first_seq
        self.yaw = yaw_rad
        self.on_current = on_current
        self.on_reached = on_reached
        self.on_camera = on_camera
        self.speeds = MissionSpeeds()  # what the mission's DO_CHANGE_SPEED items asked
        self.target_sp: PositionSetpoint | None = None
        self._behaviour: Behaviour | None = None
        self._loiter_until_s: float | None = None
        self._hold_s = 0.0  # the current item's hold once its legs are flown
        self._start_item(est, ctx)

    @property
    def landing(self) -> bool:
        """In the landing's descent (EXTENDED_SYS_STATE says LANDING)."""
        behaviour = self._behaviour
        if isinstance(behaviour, Sequence):
            behaviour = behaviour.current
        return isinstance(behaviour, Land)

    def _legs(self, item: MissionItem, start: np.ndarray, ctx: NavContext) -> list[RouteLeg]:
        """What the item flies from ``start`` (``missions.route``: positions, "here",
        speeds, and from the ground the climb to MIS_TAKEOFF_ALT before a first item that
        is not a take-off); [] for one that cannot be resolved (the upload checked it:
        passed)."""
        try:
            return item_legs(item, self.seq, start, origin=ctx.origin,
                             home_alt_m=ctx.origin.alt_m + ctx.home_enu_m[2],
                             home_enu_m=ctx.home_enu_m, on_ground=ctx.landed,
                             takeoff_alt_m=ctx.params["MIS_TAKEOFF_ALT"],
                             asked=_capped(self.speeds, ctx.params),
                             speeds=vehicle_speeds(ctx.params), ground=float(ctx.home_enu_m[2]))
        except (MissionError, ValueError):
            return []

    def _fly(self, legs: list[RouteLeg], ctx: NavContext, est: EstimatedState) -> Behaviour:
        """The legs one after another: lines, and the landing's descent until the land
        detector fires (the first built now, the others as the previous one ends)."""
        def step(leg: RouteLeg) -> Callable[[EstimatedState], Behaviour]:
            if leg.kind is LegKind.LAND:
                return lambda e: Land(np.array(leg.target_enu_m), self.yaw)
            return lambda e: follow(leg, ctx, e.time_s, self.yaw)
        steps = [step(leg) for leg in legs]
        first = steps[0](est)
        return Sequence([lambda e: first, *steps[1:]])

    def _start_item(self, est: EstimatedState, ctx: NavContext) -> None:
        while self.seq < len(self.items):
            item = self.items[self.seq]
            self.on_current(self.seq)
            if item.command == Command.DO_CHANGE_SPEED:
                # PX4's SPEED_TYPE: horizontal, climb or descent (missions.route); the
                # upload checked the item, so a speed that means nothing is only passed
                with contextlib.suppress(MissionError):
                    self.speeds = self.speeds.after(item)
                self._advance_silently()
                continue
            if item.command in SKIPPED_COMMANDS:  # camera, gimbal, ROI, DO_JUMP...: passed
                if self.on_camera is not None and item.command in CAMERA_ITEMS:
                    self.on_camera(self.seq, item)  # the camera acts; the path goes on
                self._advance_silently()
                continue
            self._hold_s = 0.0
            self._loiter_until_s = None
            if item.command == Command.NAV_RETURN_TO_LAUNCH:
                self._behaviour = return_to_launch(est, ctx, self.yaw)  # RTL_RETURN_ALT first
                return
            if item.command == Command.NAV_TAKEOFF or ctx.landed:
                legs = self._legs(item, est.pos_enu_m.copy(), ctx)  # from where it stands
            else:
                legs = self._legs(item, self._behaviour_start(est), ctx)
            if not legs:  # nothing to fly (a take-off already at its altitude): reached
                self._advance_silently()
                continue
            self._hold_s = legs[-1].hold_s
            self._behaviour = self._fly(legs, ctx, est)
            return
        self.done = True

    def _behaviour_start(self, est: EstimatedState) -> np.ndarray:
        sp = self.target_sp
        if sp is not None and sp.pos_enu_m is not None and np.all(np.isfinite(sp.pos_enu_m)):
            return sp.pos_enu_m.copy()
        return est.pos_enu_m.copy()

    def _advance_silently(self) -> None:
        self.on_reached(self.seq)
        self.seq += 1

    def setpoint(self, est: EstimatedState, ctx: NavContext) -> PositionSetpoint | None:
        if self.done or self._behaviour is None:
            return self.target_sp
        sp = self._behaviour.setpoint(est, ctx)
        if sp is not None:
            self.target_sp = sp
        if self._behaviour.done:
            if self._hold_s > 0.0:  # a waypoint's or a loiter's param1 (missions.route)
                if self._loiter_until_s is None:
                    self._loiter_until_s = est.time_s + self._hold_s
                if est.time_s < self._loiter_until_s:
                    return sp
            self.on_reached(self.seq)
            self.seq += 1
            self._behaviour = None
            self._start_item(est, ctx)
        return sp
