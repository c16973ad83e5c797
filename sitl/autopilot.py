"""The autopilot: arming, flight modes, failsafes and the control loop, without transport.

It behaves like PX4's commander + navigator + multicopter position controller, as far
as a MAVLink peer can tell: modes OFFBOARD, HOLD (AUTO.LOITER), POSCTL, AUTO.TAKEOFF,
AUTO.LAND, AUTO.RTL and AUTO.MISSION; pre-arm checks with reasons; auto-disarm after
landing; offboard-loss, link-loss and battery failsafes announced by status text.
``sitl.mavlink_endpoint`` translates MAVLink into calls of this class.

The control loop runs at ``tick_hz`` (250 Hz by default, like PX4's attitude setpoint
rate) and steps the vehicle, whose attitude loop and physics run at 1 kHz.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np

from missions.collision import Obstacles
from missions.fast_init import fast_frozen_init
from missions.frames import GeodeticOrigin, quat_from_euler, quat_to_euler
from missions.mission import MissionItem
from missions.wire.constants import LandedState, Result, Severity
from sitl import navigator as nav
from sitl.geofence import Geofence, Zone
from sitl.mission_camera import MissionCamera
from sitl.params import SPECS, ParamStore
from sitl.position_control import PositionController, PositionGains, PositionSetpoint
from sitl.sensors import EstimatedState, StateEstimator
from sitl.vehicle import Crash, Vehicle, attitude_setpoint_vector, fill_attitude_setpoint

OFFBOARD_MIN_RATE_HZ = 2.0  # PX4: offboard needs setpoints faster than this
REPOSITION_CLEARANCE_M = 0.5  # a reposition's path stays this far above the ground
_FENCE_CHECK_TICKS = 25  # geofence checked at 10 Hz (PX4's geofence runs at 10 Hz too)
# The true clearance to the conductors sampled at 50 Hz, as the telemetry rows: within
# 1 cm of the minimum at the 0.5 m/s limit, at a fifth of the cost of every tick.
_CLEARANCE_TICKS = 5
_LIFTOFF_CONFIRM_S = 0.1


class FlightMode(Enum):
    POSCTL = "POSCTL"
    HOLD = "HOLD"
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    RTL = "RTL"
    MISSION = "MISSION"
    OFFBOARD = "OFFBOARD"


# Read on every tick: looking an Enum member up on its class costs ~0.1 us in Python 3.11.
_MISSION, _OFFBOARD = FlightMode.MISSION, FlightMode.OFFBOARD
_F64 = np.dtype(np.float64)  # native float64: an array's bytes are then its values


@dataclass(frozen=True)
class StatusText:
    severity: Severity
    text: str


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True)
class AttitudeTarget:
    """An offboard attitude/rate + thrust target (FLU body, ENU world, thrust 0..1)."""

    q_wxyz: np.ndarray | None
    thrust: float
    body_rate_rad_s: np.ndarray | None = None


@dataclass(frozen=True)
class Outcome:
    result: Result
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result == Result.ACCEPTED


ACCEPTED = Outcome(Result.ACCEPTED)


@dataclass(frozen=True, slots=True)
class _TickParams:
    """The parameters read every tick, fetched once per parameter change, not per read."""

    of_loss_t_s: float  # COM_OF_LOSS_T
    obl_act: int  # COM_OBL_ACT
    obl_land_t_s: float  # COM_OBL_LAND_T
    dll_act: int  # NAV_DLL_ACT
    dl_loss_t_s: float  # COM_DL_LOSS_T
    hover_thrust: float  # MPC_THR_HOVER
    min_thrust: float  # MPC_THR_MIN
    bat_time_s: float  # SIM_BAT_TIME
    bat_low_frac: float  # BAT_LOW_THR
    bat_crit_frac: float  # BAT_CRIT_THR
    disarm_prflt_s: float  # COM_DISARM_PRFLT
    disarm_land_s: float  # COM_DISARM_LAND
    land_trig_t_s: float  # LNDMC_TRIG_T
    land_z_vel_max_m_s: float  # LNDMC_Z_VEL_MAX

    @classmethod
    def from_params(cls, p: ParamStore) -> _TickParams:
        return cls(p["COM_OF_LOSS_T"], int(p["COM_OBL_ACT"]), p["COM_OBL_LAND_T"],
                   int(p["NAV_DLL_ACT"]), p["COM_DL_LOSS_T"], p["MPC_THR_HOVER"],
                   p["MPC_THR_MIN"], p["SIM_BAT_TIME"], p["BAT_LOW_THR"], p["BAT_CRIT_THR"],
                   p["COM_DISARM_PRFLT"], p["COM_DISARM_LAND"], p["LNDMC_TRIG_T"],
                   p["LNDMC_Z_VEL_MAX"])


class Autopilot:
    def __init__(
        self, params: ParamStore, *, origin: GeodeticOrigin,
        spawn_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0), spawn_yaw_rad: float = 0.0,
        ground_height_m: Callable[[float, float], float] | None = None,
        physics_rate_hz: float = 1000.0, tick_hz: float = 250.0,
        obstacles: Obstacles | None = None,
    ) -> None:
        """``obstacles``: the world's solids; touching one crashes the vehicle (the SITL
        says so, stops the motors and refuses to arm again)."""
        self.params = params
        self.origin = origin
        self.tick_s = 1.0 / tick_hz
        self.vehicle = Vehicle(params, physics_rate_hz=physics_rate_hz, spawn_enu_m=spawn_enu_m,
                               spawn_yaw_rad=spawn_yaw_rad, ground_height_m=ground_height_m,
                               obstacles=obstacles)
        self.estimator = StateEstimator(params)
        self.time_s = 0.0
        self._est: EstimatedState | None = None  # None: the noiseless one, taken when read
        self._est_time_s = 0.0
        self.est = self.estimator.estimate(self.vehicle.truth(), 0.0, self.tick_s)
        self.armed = False
        self.mode = FlightMode.HOLD
        self.on_ground = True
        self.home_enu_m = self.est.pos_enu_m.copy()
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.battery_remaining = 1.0
        self.texts: deque[StatusText] = deque(maxlen=64)
        self.mission_events: deque[tuple[str, int]] = deque(maxlen=256)
        self.camera = MissionCamera(params)  # the mission's camera and gimbal items
        self.attitude_sp_q = self.est.q_wxyz.copy()
        self.thrust_sp = 0.0  # normalised, 0..1
        self.position_sp: PositionSetpoint | None = None
        self._pos_ctrl = PositionController(PositionGains.from_params(params))
        self._gains_version = params.version
        # Refreshed at the start of a tick when params.version moved (PARAM_SET).
        self._tp = _TickParams.from_params(params)
        self._setpoint_buf = attitude_setpoint_vector(self.attitude_sp_q, 0.0)
        self._setpoint_key: tuple | None = None  # what the buffer holds (tick)
        self._behaviour: nav.Behaviour | None = None
        self._offboard_att: AttitudeTarget | None = None
        self._offboard_pos: PositionSetpoint | None = None
        self._offboard_times: deque[float] = deque(maxlen=3)
        self._failsafe: str | None = None
        self._failsafe_since_s = 0.0
        self._armed_since_s = 0.0
        self._took_off = False
        self._contact_since_s: float | None = 0.0
        self._idle_landed_since_s: float | None = None  # landed, in contact, thrust low
        self._airborne_since_s: float | None = None
        self._last_gcs_s: float | None = None
        self._battery_warned = False
        self._takeoff_alt_enu_m: float | None = None
        self.fence_zones: list[Zone] = []
        self.fence_breaches = 0
        self._fence_breached = False
        self._ticks = 0
        self.crash: Crash | None = None  # announced: the vehicle stays down
        self.min_clearance_m = math.inf  # true, to the conductors, since arming

    # --- queries ------------------------------------------------------------------

    @property
    def yaw_rad(self) -> float:
        return quat_to_euler(self.est.q_wxyz)[2]

    @property
    def landed_state(self) -> LandedState:
        if self.on_ground:
            return LandedState.ON_GROUND
        if self.mode == FlightMode.TAKEOFF and self._behaviour and not self._behaviour.done:
            return LandedState.TAKEOFF
        if isinstance(self._behaviour, nav.Land) or (
                isinstance(self._behaviour, nav.MissionRunner) and self._behaviour.landing):
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def failsafe_active(self) -> bool:
        return self._failsafe is not None

    @property
    def home_alt_amsl_m(self) -> float:
        return self.origin.alt_m + float(self.home_enu_m[2])

    def offboard_signal_ok(self) -> bool:
        """Setpoints arriving faster than 2 Hz (the last two within 0.5 s of now)."""
        if len(self._offboard_times) < 2:
            return False
        window = 1.0 / OFFBOARD_MIN_RATE_HZ
        return self.time_s - self._offboard_times[-2] <= window

    def prearm_failures(self) -> list[str]:
        """Reasons arming would be refused now (empty list: ready to arm)."""
        reasons = []
        if self.crash is not None:
            reasons.append("vehicle crashed (restart the simulation)")
        if not self.on_ground:
            reasons.append("vehicle not landed")
        if self.battery_remaining <= self.params["BAT_CRIT_THR"]:
            reasons.append("battery critically low")
        if int(self.params["SIM_HEALTH_FAIL"]):
            reasons.append("a sensor unhealthy (SIM_HEALTH_FAIL)")
        if self.mode in (FlightMode.LAND, FlightMode.RTL):
            reasons.append(f"mode {self.mode.value} cannot take off")
        if self.mode == FlightMode.MISSION and not self.mission:
            reasons.append("no valid mission")
        if self.mode == FlightMode.OFFBOARD and not self.offboard_signal_ok():
            reasons.append("no offboard setpoints")
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, 1 - 2 * (
            self.est.q_wxyz[1] ** 2 + self.est.q_wxyz[2] ** 2)))))
        if tilt > 30.0:
            reasons.append(f"tilted {tilt:.0f} deg")
        return reasons

    # --- commands -------------------------------------------------------------------

    def say(self, text: str, severity: Severity = Severity.INFO) -> None:
        self.texts.append(StatusText(severity, text))

    def arm(self, *, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        failures = [] if force else self.prearm_failures()
        if failures:
            reason = "Arming denied: " + failures[0]
            self.say(reason, Severity.CRITICAL)
            return Outcome(Result.DENIED, reason)
        self.armed = True
        self.min_clearance_m = math.inf
        self._armed_since_s = self.time_s
        self._took_off = not self.on_ground
        if self.on_ground:
            self.home_enu_m = self.est.pos_enu_m.copy()  # PX4 sets home at arming
        self._pos_ctrl.reset()
        self._enter_mode(self.mode)
        self.say("Armed by external command")
        return ACCEPTED

    def disarm(self, *, force: bool = False, reason: str = "external command") -> Outcome:
        if not self.armed:
            return ACCEPTED
        if not self.on_ground and not force:
            text = "Disarming denied: not landed"
            self.say(text, Severity.CRITICAL)
            return Outcome(Result.DENIED, text)
        self.armed = False
        self._failsafe = None
        self._behaviour = None
        self.say(f"Disarmed by {reason}")
        if math.isfinite(self.min_clearance_m):
            self.say(f"Minimum clearance to the conductors: {self.min_clearance_m:.3f} m")
        return ACCEPTED

    def terminate(self) -> Outcome:
        """Flight termination: motors off at once, wherever the vehicle is."""
        self.say("Flight termination active", Severity.CRITICAL)
        return self.disarm(force=True, reason="flight termination")

    def set_mode(self, mode: FlightMode) -> Outcome:
        if mode == FlightMode.OFFBOARD and not self.offboard_signal_ok():
            text = "Switching to Offboard denied: no setpoints"
            self.say(text, Severity.CRITICAL)
            return Outcome(Result.DENIED, text)
        if mode == FlightMode.MISSION and not self.mission:
            text = "Switching to Mission denied: no mission"
            self.say(text, Severity.CRITICAL)
            return Outcome(Result.DENIED, text)
        self._failsafe = None
        if mode != self.mode:
            self.say(f"Mode: {mode.value}")
        self._enter_mode(mode)
        return ACCEPTED

    def takeoff(self, altitude_amsl_m: float | None = None) -> Outcome:
        if altitude_amsl_m is not None and not math.isfinite(altitude_amsl_m):
            altitude_amsl_m = None
        if altitude_amsl_m is not None:
            above_home = altitude_amsl_m - self.home_alt_amsl_m
            highest = SPECS["MIS_TAKEOFF_ALT"].max
            if not 0.2 <= above_home <= highest:
                return Outcome(Result.DENIED, f"Takeoff denied: {above_home:.1f} m above "
                               f"home is outside [0.2, {highest:g}] m")
        self._takeoff_alt_enu_m = None if altitude_amsl_m is None else \
            altitude_amsl_m - self.origin.alt_m
        return self.set_mode(FlightMode.TAKEOFF)

    def start_mission(self, first_seq: int = 0) -> Outcome:
        if not self.mission:
            return self.set_mode(FlightMode.MISSION)  # denied with the reason
        if not 0 <= first_seq < len(self.mission):
            return Outcome(Result.DENIED, f"Mission start denied: no item {first_seq}")
        self.mission_current = first_seq
        return self.set_mode(FlightMode.MISSION)

    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the mission (already validated by the mission protocol)."""
        self.mission = list(items)
        self.mission_current = 0
        for text in self.camera.short_texts(self.mission):  # listed before flight
            self.say(text, Severity.WARNING)
        if self.mode == FlightMode.MISSION and self.armed:
            self.say("Mission changed in flight: holding", Severity.WARNING)
            self.set_mode(FlightMode.HOLD)

    def set_mission_current(self, seq: int) -> Outcome:
        if not 0 <= seq < max(1, len(self.mission)):
            return Outcome(Result.DENIED, f"no mission item {seq}")
        self.mission_current = seq
        self.mission_events.append(("current", seq))
        if self.mode == FlightMode.MISSION and self.armed:
            self._enter_mode(FlightMode.MISSION)
        return ACCEPTED

    def reposition(self, target_enu_m: np.ndarray, *,
                   ground_speed_m_s: float | None = None) -> Outcome:
        """Fly to a point and hold there (MAV_CMD_DO_REPOSITION). A NaN component keeps
        the current one (PX4: NaN altitude keeps the altitude); refused if the target or
        the straight path to it is within REPOSITION_CLEARANCE_M of the ground, or the
        target is outside the geofence."""
        if not self.armed or self.on_ground:
            return Outcome(Result.DENIED, "Reposition denied: not flying")
        start = self._current_target()
        target = np.where(np.isfinite(target_enu_m), target_enu_m, start)
        reason = self.fence_violation(target)
        if reason is None:
            reason = self._ground_too_close(start, target)
        if reason is not None:
            self.say(f"Reposition denied: {reason}", Severity.WARNING)
            return Outcome(Result.DENIED, f"Reposition denied: {reason}")
        self.mode = FlightMode.HOLD
        self._failsafe = None
        speed = ground_speed_m_s if ground_speed_m_s and ground_speed_m_s > 0 else None
        self._behaviour = nav.line_to(start, target, self._nav_context(), self.time_s,
                                      self.yaw_rad, horizontal_m_s=speed)
        return ACCEPTED

    def _ground_too_close(self, start: np.ndarray, end: np.ndarray) -> str | None:
        """Why the target, or the path to it, is too near the ground (None: clear). The
        path may stay as low as the start (a vehicle low over a pad may still climb
        away), never lower."""
        def clearance(p: np.ndarray) -> float:
            return float(p[2]) - float(self.vehicle.ground_height_m(float(p[0]), float(p[1])))
        if clearance(end) < REPOSITION_CLEARANCE_M:
            return f"target {clearance(end):.1f} m above the ground"
        floor = min(REPOSITION_CLEARANCE_M, clearance(start))
        length = float(np.linalg.norm(end - start))
        for f in np.linspace(0.0, 1.0, max(2, min(200, int(length / 0.25) + 2))):
            height = clearance(start + f * (end - start))
            if height < floor - 1e-9:
                return f"path {height:.1f} m above the ground"
        return None

    # --- geofence --------------------------------------------------------------------

    @property
    def geofence(self) -> Geofence:
        p = self.params
        return Geofence(self.home_enu_m.copy(), p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"],
                        self.fence_zones)

    def fence_violation(self, pos_enu_m: np.ndarray) -> str | None:
        return self.geofence.violation(pos_enu_m)

    def set_fence(self, zones: list[Zone]) -> None:
        self.fence_zones = list(zones)

    def _check_geofence(self) -> None:
        """PX4's GF_ACTION on the first tick outside; re-armed once back inside."""
        if not self.armed or self.on_ground:
            self._fence_breached = False
            return
        reason = self.fence_violation(self.est.pos_enu_m)
        if reason is None or self._fence_breached:
            self._fence_breached = reason is not None
            return
        self._fence_breached = True
        self.fence_breaches += 1
        action = int(self.params["GF_ACTION"])
        if action == 0:
            return
        self.say(f"Geofence breached: {reason}", Severity.CRITICAL)
        if action == 4:
            self.terminate()
        elif action in (2, 3, 5):
            mode, what = {2: (FlightMode.HOLD, "holding"), 3: (FlightMode.RTL, "returning"),
                          5: (FlightMode.LAND, "landing")}[action]
            self._start_failsafe("geofence", mode, what)

    def set_home(self, home_enu_m: np.ndarray) -> Outcome:
        self.home_enu_m = np.asarray(home_enu_m, dtype=float).copy()
        self.say("Home position set")
        return ACCEPTED

    def offboard_attitude(self, target: AttitudeTarget) -> None:
        self._offboard_att, self._offboard_pos = target, None
        self._offboard_times.append(self.time_s)

    def offboard_position(self, target: PositionSetpoint) -> None:
        self._offboard_att, self._offboard_pos = None, target
        self._offboard_times.append(self.time_s)

    def note_gcs_heartbeat(self) -> None:
        self._last_gcs_s = self.time_s

    @property
    def est(self) -> EstimatedState:
        """The state estimate of the last tick. A noiseless one is the vehicle's state
        copied on the first read after the tick (the state changes only in ``tick``):
        four ticks in five at 250 Hz nobody reads it in lockstep, and the copy was a
        tenth of the tick."""
        est = self._est
        if est is None:
            est = self._est = self.estimator.noiseless_estimate(self.vehicle, self._est_time_s)
        return est

    @est.setter
    def est(self, value: EstimatedState) -> None:
        self._est = value

    # --- the loop ---------------------------------------------------------------------

    def tick(self) -> None:
        """One control period: failsafes, navigation, control, physics, estimation."""
        dt = self.tick_s
        if self._gains_version != self.params.version:
            self._pos_ctrl.gains = PositionGains.from_params(self.params)
            self._tp = _TickParams.from_params(self.params)
            self._gains_version = self.params.version
        self._check_failsafes()
        self._ticks += 1
        if self._ticks % _FENCE_CHECK_TICKS == 0:
            self._check_geofence()
        q, rate_ff, use_attitude = self._control(dt)
        vehicle = self.vehicle
        thrust_n = self.thrust_sp * vehicle.max_thrust_n
        # The setpoint is refilled only when it changed (an offboard target is flown for
        # several ticks): compared on its bits (float64 vectors of the kernel's shapes;
        # anything else refills), so that what the vehicle flies is exactly what a refill
        # would write (-0.0 is not 0.0; a NaN thrust refills). The fill was a fortieth of
        # the lockstep's Scenario 1.
        key = (q.tobytes(), None if rate_ff is None else rate_ff.tobytes(), use_attitude,
               thrust_n, math.copysign(1.0, thrust_n)) \
            if type(q) is np.ndarray and q.dtype is _F64 and q.shape == (4,) and (
                rate_ff is None or (type(rate_ff) is np.ndarray and rate_ff.dtype is _F64
                and rate_ff.shape == (3,))) else None
        if key is None or key != self._setpoint_key:
            fill_attitude_setpoint(self._setpoint_buf, q, thrust_n, rate_ff,
                                   use_attitude=use_attitude)
            self._setpoint_key = key
        vehicle.advance(self._setpoint_buf, dt, armed=self.armed)
        self.time_s += dt
        if vehicle.obstacles is not None and (self._ticks % _CLEARANCE_TICKS == 0 or
                                              vehicle.crash is not None):  # (what it reads)
            self._check_contact(vehicle)
        if self.estimator.noiseless:  # taken when read (est): most ticks nobody does
            self._est, self._est_time_s = None, self.time_s
        else:
            self.est = self.estimator.estimate_vehicle(vehicle, self.time_s, dt)
        self._update_land_detector()
        self._update_battery(dt)
        if self.mode == _MISSION and self.armed:
            self.camera.update(self.time_s, self.est.pos_enu_m)

    def _check_contact(self, vehicle: Vehicle) -> None:
        obstacles = vehicle.obstacles
        if obstacles is not None and self.armed and self._ticks % _CLEARANCE_TICKS == 0:
            pos = vehicle.state[:3]  # I_POS = 0
            # Only a distance below the minimum so far changes it: the conductors' box
            # (a lower bound of it, a few operations) says when it cannot be.
            if obstacles.conductor_chords.box_distance_m(pos) < self.min_clearance_m + 1e-9:
                clearance = obstacles.conductor_clearance_m(pos)
                self.min_clearance_m = min(self.min_clearance_m, clearance)
        if vehicle.crash is not None and self.crash is None:
            self.crash = vehicle.crash
            contact = vehicle.crash.contact  # two texts: STATUSTEXT holds 50 characters
            self.say(f"Crash: hit {contact.what}, motors stopped", Severity.CRITICAL)
            x, y, z = contact.position_enu_m
            self.say(f"Crash at ({x:.2f}, {y:.2f}, {z:.2f}) m ENU", Severity.CRITICAL)
            self.disarm(force=True, reason="crash")

    def _idle(self) -> tuple[np.ndarray, np.ndarray | None, bool]:
        self.thrust_sp = 0.0
        self.attitude_sp_q = quat_from_euler(0.0, 0.0, self.yaw_rad)
        self.position_sp = None
        return self.attitude_sp_q, None, True

    def _control(self, dt: float) -> tuple[np.ndarray, np.ndarray | None, bool]:
        if not self.armed:
            return self._idle()
        if self.mode == _OFFBOARD and self._offboard_att is not None:
            target = self._offboard_att
            # min(max(thrust, 0.0), 1.0) written as the comparisons the builtins make (the
            # same value, NaN and -0.0 included; a call less each, on every tick)
            thrust = target.thrust
            thrust = 0.0 if thrust < 0.0 else thrust
            self.thrust_sp = 1.0 if thrust > 1.0 else thrust
            self.position_sp = None
            if target.q_wxyz is None:
                return self.attitude_sp_q, target.body_rate_rad_s, False
            self.attitude_sp_q = target.q_wxyz
            return target.q_wxyz, target.body_rate_rad_s, True
        if self.mode == FlightMode.OFFBOARD:
            sp = self._offboard_pos
        else:
            if self._behaviour is None:
                self._enter_mode(self.mode)
            sp = self._behaviour.setpoint(self.est, self._nav_context()) \
                if self._behaviour else None
            self._after_behaviour()
            if self.on_ground and self.mode == FlightMode.MISSION and \
                    self._behaviour is not None and self._behaviour.done:
                sp = None  # landed at the mission's end: idle, as PX4 once landed (it held
                # the NAV_LAND's descent setpoint, 0.33 thrust on the ground, until disarmed)
        if sp is None:
            return self._idle()
        self.position_sp = sp
        rate_ff = None if sp.yaw_rate_rad_s == 0.0 else np.array([0.0, 0.0, sp.yaw_rate_rad_s])
        q, thrust = self._pos_ctrl.update(sp, self.est.pos_enu_m, self.est.vel_enu_m_s,
                                         self.yaw_rad, dt, integrate=not self.on_ground)
        self.attitude_sp_q, self.thrust_sp = q, thrust
        return q, rate_ff, True

    def _nav_context(self) -> nav.NavContext:
        return nav.NavContext(self.params, self.origin, self.home_enu_m, landed=self.on_ground)

    def _current_target(self) -> np.ndarray:
        sp = self.position_sp
        if sp is not None and sp.pos_enu_m is not None and np.all(np.isfinite(sp.pos_enu_m)):
            return sp.pos_enu_m.copy()
        return self.est.pos_enu_m.copy()

    def _enter_mode(self, mode: FlightMode) -> None:
        self.mode = mode
        est, ctx, yaw = self.est, self._nav_context(), self.yaw_rad
        if mode in (FlightMode.HOLD, FlightMode.POSCTL):
            self._behaviour = nav.Hold(self._current_target() if not self.on_ground
                                       else est.pos_enu_m, yaw, on_ground=self.on_ground)
        elif mode == FlightMode.TAKEOFF:
            alt = self._takeoff_alt_enu_m
            if alt is None:
                alt = self.home_enu_m[2] + self.params["MIS_TAKEOFF_ALT"]
            self._behaviour = nav.takeoff(est, ctx, alt, yaw) if self.armed else None
        elif mode == FlightMode.LAND:
            self._behaviour = nav.Land(est.pos_enu_m, yaw)
        elif mode == FlightMode.RTL:
            self._behaviour = nav.return_to_launch(est, ctx, yaw)
        elif mode == FlightMode.MISSION:
            if self.armed:
                self.camera.start()
            self._behaviour = nav.MissionRunner(
                self.mission, self.mission_current, est, ctx, yaw,
                on_current=self._on_mission_current, on_reached=self._on_mission_reached,
                on_camera=lambda seq, item: self.camera.on_item(seq, item, self.time_s,
                                                                self.est.pos_enu_m),
            ) if self.armed else None
        else:
            self._behaviour = None
        if not self.armed and mode != FlightMode.HOLD:
            self._behaviour = None

    def _after_behaviour(self) -> None:
        b = self._behaviour
        if b is None or not b.done:
            return
        if self.mode == FlightMode.TAKEOFF:
            self.say("Takeoff complete")
            self._takeoff_alt_enu_m = None
            self._enter_mode(FlightMode.HOLD)
        elif self.mode == FlightMode.MISSION and not self.on_ground:
            self.say("Mission finished, loitering")
            self._enter_mode(FlightMode.HOLD)

    def _on_mission_current(self, seq: int) -> None:
        self.mission_current = seq
        self.mission_events.append(("current", seq))

    def _on_mission_reached(self, seq: int) -> None:
        self.mission_events.append(("reached", seq))

    # --- land detector, failsafes, battery -------------------------------------------

    def _update_land_detector(self) -> None:
        # The landed state comes from ground contact (and the estimate's vertical speed);
        # the navigator then idles the motors, as PX4's mc_pos_control does at
        # maybe_landed. COM_DISARM_LAND counts, as PX4's Commander does, from the landed
        # state, which in PX4's MulticopterLandDetector needs the thrust at its minimum
        # (maybe_landed: at most MPC_THR_MIN + 0.1 (MPC_THR_HOVER - MPC_THR_MIN)): so never
        # under a thrust that still carries the vehicle. It counted from contact, whatever
        # the thrust, and disarmed a companion's vehicle 2.0 s after contact at 0.94 x the
        # hover thrust, before the companion had confirmed its touchdown.
        contact = self.vehicle.on_ground
        t = self.time_s
        p = self._tp
        idle = self.thrust_sp <= p.min_thrust + 0.1 * (p.hover_thrust - p.min_thrust)
        if not (self.on_ground and contact and idle):
            self._idle_landed_since_s = None
        elif self._idle_landed_since_s is None:
            self._idle_landed_since_s = t
        if contact:
            self._airborne_since_s = None
            if self._contact_since_s is None:
                self._contact_since_s = t
        else:
            self._contact_since_s = None
            if self._airborne_since_s is None:
                self._airborne_since_s = t
        if self.on_ground:
            if self._airborne_since_s is not None and \
                    t - self._airborne_since_s >= _LIFTOFF_CONFIRM_S:
                self.on_ground = False
                self._took_off = True
            elif self.armed and not self._took_off and \
                    self._tp.disarm_prflt_s > 0 and \
                    t - self._armed_since_s > self._tp.disarm_prflt_s:
                self.disarm(reason="auto preflight disarming")
            elif self.armed and self._took_off and self._tp.disarm_land_s > 0 and \
                    self._idle_landed_since_s is not None and \
                    t - self._idle_landed_since_s > self._tp.disarm_land_s:
                self.disarm(reason="auto disarm on land")
            return
        if self._contact_since_s is not None and \
                t - self._contact_since_s >= self._tp.land_trig_t_s and \
                abs(self.est.vel_enu_m_s[2]) < self._tp.land_z_vel_max_m_s:
            self.on_ground = True
            self._pos_ctrl.reset()
            self.say("Landing detected")

    def _check_failsafes(self) -> None:
        if not self.armed:
            return
        p, t = self._tp, self.time_s
        if self.mode == _OFFBOARD and (
                not self._offboard_times or t - self._offboard_times[-1] > p.of_loss_t_s):
            action = p.obl_act
            self.say("Failsafe: offboard setpoints lost", Severity.CRITICAL)
            if action == 1:
                self._start_failsafe("offboard", FlightMode.HOLD, "holding")
            else:
                self._start_failsafe(
                    "offboard", FlightMode.RTL if action == 2 else FlightMode.LAND,
                    "returning" if action == 2 else "landing")
        elif self._failsafe == "offboard" and self.mode == FlightMode.HOLD and \
                t - self._failsafe_since_s > p.obl_land_t_s:
            self._start_failsafe("offboard-land", FlightMode.LAND, "hold timed out, landing")
        if p.dll_act and self._last_gcs_s is not None and not self.on_ground and \
                self._failsafe is None and t - self._last_gcs_s > p.dl_loss_t_s:
            self.say("Failsafe: GCS link lost", Severity.CRITICAL)
            if p.dll_act == 1:
                self._start_failsafe("link", FlightMode.HOLD, "holding")
            else:
                self._start_failsafe("link", FlightMode.RTL, "returning")

    def _start_failsafe(self, kind: str, mode: FlightMode, what: str) -> None:
        self.say(f"Failsafe: {what}", Severity.CRITICAL)
        self._enter_mode(mode)
        self._failsafe = kind
        self._failsafe_since_s = self.time_s

    def _update_battery(self, dt: float) -> None:
        if not self.armed:
            return
        p = self._tp
        # max(thrust, 0.05) and max(0.0, left) as the builtins' comparisons (every tick)
        thrust = self.thrust_sp
        load = (0.05 if thrust < 0.05 else thrust) / p.hover_thrust
        left = self.battery_remaining - load * dt / p.bat_time_s
        self.battery_remaining = left if left > 0.0 else 0.0
        if not self._battery_warned and self.battery_remaining < p.bat_low_frac:
            self._battery_warned = True
            self.say("Low battery, return advised", Severity.WARNING)
        if self.battery_remaining < p.bat_crit_frac and not self.on_ground and \
                self._failsafe != "battery":
            self.say("Failsafe: battery critical", Severity.CRITICAL)
            self._start_failsafe("battery", FlightMode.RTL, "returning")
