"""One control step of the companion, transport-free: state + reference -> attitude setpoint.

    e = r − ξ, u = law(r, ṙ, r̈, ξ, ξ̇)        (control_law.virtual_control, gain bounded)
    u ← govern_speed(u, ξ̇ + τ a)              (no axis past L = M − 3σ_v; a: the command
                                              still in the attitude loop, lag τ)
    u ← u − d̂                               (the disturbance estimate: hover thrust, wind)
    u ← saturate(u)                          (feasible thrust and tilt, vertical first)
    T, q = invert ξ̈ = (T/m) R e3 − g e3      (attitude_setpoint.thrust_and_attitude)
    thrust = MPC_THR_HOVER · T / (m g)        (normalised, for SET_ATTITUDE_TARGET)

The same function runs in the MAVLink companion and in the lockstep runner. ξ, ξ̇ are
what ``state_predictor`` makes of the estimate (filtered velocity, predicted to when the
setpoint takes effect); without it (``predicted=None``) the measured state itself.

Feed-forward timing. The error terms use the reference at t, where the state was
measured. The feed-forward r̈ is sampled ahead, per axis, by the time the command takes
to become acceleration: half a control period (a setpoint is flown until the next one)
plus, horizontally, the attitude loop's lag (the vehicle must tilt first; for the
SITL's loop 2ζ/ωn = 0.13 s, 0.12 s measured best) and, vertically, the motor lag
(0.02 s). Sampled at t instead, the start and end of the inspection leg (peak jerk
2 m/s³) cost 14 mm of along-track error; with the lead, 2.4 mm. The lead does not change
the law's feedback terms; set it to zero to fly the paper's law literally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from companion.attitude_setpoint import (
    AttitudeSetpoint,
    _check_mass_g,
    normalized_thrust,
    thrust_and_attitude,
    thrust_attitude_floats,
)
from companion.control_law import (
    DEFAULT_GAINS,
    DEFAULT_REFERENCE_WAIT,
    FiniteTimeGains,
    ReferenceWait,
    _law_axis,
    check_governor_rate,
    check_saturation,
    govern_axis,
    saturate_acceleration,
    saturate_floats,
    virtual_control_terms,
)
from companion.estimates import ESTIMATE_VELOCITY_ERROR_STD_M_S
from companion.trajectory import RefSample, TimeScaledReference, Trajectory
from missions.fast_init import fast_frozen_init
from missions.frames import STANDARD_GRAVITY_M_S2

GPS_VELOCITY_ERROR_STD_M_S = ESTIMATE_VELOCITY_ERROR_STD_M_S["gps"]


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True)
class VehicleState:
    """What the companion knows of the vehicle, from telemetry (world ENU, vehicle time)."""

    time_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    on_ground: bool = False  # the autopilot's land detector (EXTENDED_SYS_STATE)
    # A downward rangefinder's fresh reading (m), None without one: companion.rangefinder
    range_m: float | None = None


@dataclass(frozen=True)
class ControllerConfig:
    gains: FiniteTimeGains = DEFAULT_GAINS
    mass_kg: float = 1.5
    hover_thrust: float = 0.3576  # the autopilot's MPC_THR_HOVER (read at connection)
    max_tilt_rad: float = math.radians(30.0)
    # The take-off ramp's tilt limit once the vehicle may be light on the ground
    # (mission_flight: the law holds it horizontally from there): 8 degrees is 1.4 m/s^2,
    # twice the push of a 6 m/s wind on the SITL's 1.5 kg airframe (SIH_KDV, SIH_KDV2:
    # 0.68 m/s^2; 8 m/s: 1.12); under PX4's 12 degrees (MPC_TILTMAX_LND) because on the
    # pad the law acts on the estimate's drift too.
    takeoff_max_tilt_rad: float = math.radians(8.0)
    min_thrust_fraction: float = 0.05  # of full thrust, keeps attitude authority
    control_rate_hz: float = 50.0
    tilt_delay_s: float = 0.12  # attitude loop: 2ζ/ωn = 0.13 s analytic, 0.12 s best measured
    thrust_delay_s: float = 0.02  # motor time constant
    # govern_speed holds each axis of the velocity the law flies on below
    # L = M − coverage × velocity_error_std_m_s (see speed_margin_m_s), the excess braked
    # at speed_governor_rate_1_s.
    velocity_error_std_m_s: tuple[float, float, float] = GPS_VELOCITY_ERROR_STD_M_S
    velocity_error_coverage: float = 3.0
    speed_governor_rate_1_s: float = 2.0
    # The reference-time governor (control_law.reference_rate, applied by mission_flight):
    # the mission's reference waits for a vehicle that lags it along the path.
    reference_wait: ReferenceWait = DEFAULT_REFERENCE_WAIT

    def __post_init__(self) -> None:
        std = tuple(float(s) for s in self.velocity_error_std_m_s)
        if len(std) != 3 or not all(math.isfinite(s) and s >= 0.0 for s in std):
            raise ValueError(f"velocity_error_std_m_s must be 3 finite values >= 0 (m/s, "
                             f"x y z ENU), got {self.velocity_error_std_m_s}")
        object.__setattr__(self, "velocity_error_std_m_s", std)
        if not (0.0 <= self.takeoff_max_tilt_rad <= self.max_tilt_rad):
            raise ValueError(f"takeoff_max_tilt_rad must be in [0, max_tilt_rad = "
                             f"{self.max_tilt_rad:g}] rad, got {self.takeoff_max_tilt_rad}")
        k = self.velocity_error_coverage
        if not (math.isfinite(k) and k >= 0.0):
            raise ValueError(f"velocity_error_coverage must be finite and >= 0, got {k}")
        for axis, m, s in zip("xyz", self.gains.speed_limit_m_s, std, strict=True):
            if not k * s < m:
                raise ValueError(
                    f"the speed governor would hold nothing on {axis}: M = {m:g} m/s minus "
                    f"{k:g} x the estimate's velocity error {s:g} m/s = {m - k * s:.3f} m/s "
                    f"(a better estimate, or a larger M)")

    @cached_property
    def speed_margin_m_s(self) -> tuple[float, float, float]:
        """Per axis, how far below M the governor holds the velocity the law flies on (m/s):
        coverage x the 1-sigma error of that velocity against the truth. The law sees the
        estimate's speed; the limit M is on the true one, which differs by the estimate's
        own error, invisible to any controller (control_law's module docstring)."""
        k = self.velocity_error_coverage
        return tuple(k * s for s in self.velocity_error_std_m_s)  # type: ignore[return-value]

    @cached_property
    def governed_speed_m_s(self) -> tuple[float, float, float]:
        """The per-axis speed govern_speed holds: L = M − speed_margin_m_s."""
        return tuple(m - margin for m, margin in zip(  # type: ignore[return-value]
            self.gains.speed_limit_m_s, self.speed_margin_m_s, strict=True))

    @property
    def feedforward_lead_s(self) -> np.ndarray:
        """How far ahead r̈ is sampled per axis (x, y, z), see the module docstring."""
        return np.array(self._leads_s)

    @cached_property
    def _leads_s(self) -> tuple[float, float, float]:
        """``feedforward_lead_s`` as floats, computed once per config (read every step)."""
        half = 0.5 / self.control_rate_hz
        return (half + self.tilt_delay_s, half + self.tilt_delay_s, half + self.thrust_delay_s)

    @cached_property
    def _thrust_limits_n(self) -> tuple[float, float]:
        """(min_thrust_n, max_thrust_n), computed once per config."""
        return self.min_thrust_n, self.max_thrust_n

    @cached_property
    def _limits_checked(self) -> bool:
        """The governor's rate, the saturation's limits and the mass, checked once per
        config: ValueError, as govern_speed, saturate_acceleration and thrust_and_attitude
        raise on every call (control_step runs their float cores)."""
        check_governor_rate(self.speed_governor_rate_1_s)
        min_thrust_n, max_thrust_n = self._thrust_limits_n
        check_saturation(max_tilt_rad=self.max_tilt_rad, min_thrust_n=min_thrust_n,
                         max_thrust_n=max_thrust_n, mass_kg=self.mass_kg)
        _check_mass_g(self.mass_kg, STANDARD_GRAVITY_M_S2)
        return True

    @property
    def max_thrust_n(self) -> float:
        """Full thrust implied by the hover thrust (thrust is linear in the command)."""
        return self.mass_kg * STANDARD_GRAVITY_M_S2 / self.hover_thrust

    @property
    def min_thrust_n(self) -> float:
        return self.min_thrust_fraction * self.max_thrust_n


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True)
class ControlOutput:
    time_s: float
    ref: RefSample
    error_m: np.ndarray  # r − ξ
    u_m_s2: np.ndarray  # after saturation
    setpoint: AttitudeSetpoint
    thrust: float  # normalised 0..1
    saturated: bool = False  # the thrust or tilt limit cut u (the governor is not counted)
    gain: np.ndarray = field(default_factory=lambda: np.zeros(3))


def control_step(state: VehicleState, trajectory: Trajectory | TimeScaledReference,
                 yaw_rad: float, config: ControllerConfig, *, ref: RefSample | None = None,
                 predicted: VehicleState | None = None,
                 disturbance_m_s2: np.ndarray | None = None,
                 governed_vel_m_s: np.ndarray | None = None) -> ControlOutput:
    """The law for one control period (pure); see the module docstring.

    ``state``: the measured state (the output's time and tracking error are its).
    ``trajectory``: the reference, or the one the reference-time governor slows
    (``TimeScaledReference``). ``ref``: ``trajectory.sample(state.time_s)`` when the caller
    already has it (it is not modified). ``predicted``: the state the law acts on
    (``state_predictor``), with its own time (the reference is sampled there).
    ``disturbance_m_s2``: d̂, subtracted. ``governed_vel_m_s``: the velocity the speed
    governor holds below L (default: the law state's);
    ``state_predictor.StatePredictor.governed_velocity``: the speed the vehicle reaches
    once the acceleration already commanded has come through the attitude loop.
    """
    if ref is None:
        ref = trajectory.sample(state.time_s)
    law_state = state if predicted is None else predicted
    law_ref = ref if law_state.time_s == state.time_s else trajectory.sample(law_state.time_s)
    lead_xy_s, _, lead_z_s = config._leads_s
    t_ff = law_state.time_s
    ff_x, ff_y, ff_z = trajectory.acceleration_m_s2(t_ff + lead_xy_s)  # x and y share a lead
    if lead_z_s != lead_xy_s:
        ff_z = trajectory.acceleration_m_s2(t_ff + lead_z_s)[2]
    # On Python floats from here on (the law, the governor, the saturation and the
    # attitude are each a few float operations per axis; numpy's small arrays between them
    # cost more than all of it): step_floats, or its compiled twin (use_compiled_core).
    xi, xi_dot = _floats3(law_state.pos_enu_m), _floats3(law_state.vel_enu_m_s)
    if xi is None or xi_dot is None:
        raise ValueError(f"the state's position and velocity must have shape (3,), got "
                         f"{np.shape(law_state.pos_enu_m)}, {np.shape(law_state.vel_enu_m_s)}")
    d = (0.0, 0.0, 0.0) if disturbance_m_s2 is None else _floats3(disturbance_m_s2)
    if d is None:
        raise ValueError(f"disturbance_m_s2 must have shape (3,), got "
                         f"{np.shape(disturbance_m_s2)}")
    b = xi_dot if governed_vel_m_s is None else _floats3(governed_vel_m_s)
    if b is None:
        raise ValueError(f"governed_vel_m_s must have shape (3,), got "
                         f"{np.shape(governed_vel_m_s)}")
    min_thrust_n, max_thrust_n = config._thrust_limits_n
    mass_kg = config.mass_kg
    (r0, r1, r2), (v0, v1, v2) = law_ref.pos_m.tolist(), law_ref.vel_m_s.tolist()
    (x0, x1, x2), (w0, w1, w2), (d0, d1, d2), (b0, b1, b2) = xi, xi_dot, d, b
    m2, floor = config.gains._law_constants_floats
    code, _, e_law, gain, wanted, u, f_norm, q, roll, pitch, yaw, saturated = _core(
        r0, r1, r2, v0, v1, v2, ff_x, ff_y, ff_z, x0, x1, x2, w0, w1, w2, d0, d1, d2, b0, b1,
        b2, yaw_rad, m2, floor, config.gains._law_scalars, config.governed_speed_m_s,
        config.speed_governor_rate_1_s, config.max_tilt_rad, min_thrust_n / mass_kg,
        max_thrust_n / mass_kg, STANDARD_GRAVITY_M_S2)
    # The checked functions raise, naming what is wrong, in the order they ran: the law,
    # then the config's limits (checked once per config), then the inputs after the law.
    if code == _LAW_FAILED:
        virtual_control_terms(law_ref.pos_m, law_ref.vel_m_s, np.array([ff_x, ff_y, ff_z]),
                              law_state.pos_enu_m, law_state.vel_enu_m_s, config.gains)
    config._limits_checked  # noqa: B018 (ValueError for a config out of range)
    if code != _OK:
        if code == _WANTED_NOT_FINITE:
            saturate_acceleration(np.array(wanted), max_tilt_rad=config.max_tilt_rad,
                                  min_thrust_n=min_thrust_n, max_thrust_n=max_thrust_n,
                                  mass_kg=mass_kg)
        thrust_and_attitude(np.array(u), yaw_rad, mass_kg=mass_kg)
        raise AssertionError(f"control_step: step_floats failed ({code}), the checks passed")
    sp = AttitudeSetpoint(thrust_n=mass_kg * f_norm, q_wxyz=np.array(q), roll_rad=roll,
                          pitch_rad=pitch, yaw_rad=yaw)
    thrust = normalized_thrust(sp.thrust_n, mass_kg=mass_kg, hover_thrust=config.hover_thrust)
    error = e_law if law_state is state else [
        r - p for r, p in zip(ref.pos_m.tolist(), np.asarray(state.pos_enu_m, float).tolist(),
                              strict=True)]
    return ControlOutput(state.time_s, ref, np.array(error), np.array(u), sp, thrust,
                         saturated=saturated, gain=np.array(gain))


# step_floats' outcome: done, or which check the checked functions must make (they raise)
_OK, _LAW_FAILED, _WANTED_NOT_FINITE, _YAW_NOT_FINITE = 0, 1, 2, 3
Vec3 = tuple[float, float, float]


def step_floats(r0: float, r1: float, r2: float, v0: float, v1: float, v2: float,
                a0: float, a1: float, a2: float, x0: float, x1: float, x2: float,
                w0: float, w1: float, w2: float, d0: float, d1: float, d2: float,
                b0: float, b1: float, b2: float, yaw_rad: float, m2: Vec3, floor: Vec3,
                law: tuple[float, float, float, float, float], limit_m_s: Vec3,
                rate_1_s: float, max_tilt_rad: float, f_min: float, f_max: float,
                g: float) -> tuple[int, Vec3, Vec3, Vec3, Vec3, Vec3, float,
                                   tuple[float, float, float, float], float, float, float,
                                   bool]:
    """control_step's arithmetic on floats: the law (``_law_axis``) on the reference (r,
    v = r_dot, a = the feed-forward r_ddot) and the law's state (x, w), the governor
    (``govern_axis`` on the velocity b, limit and checked rate), d subtracted, the saturation
    (``saturate_floats``; f_min, f_max per unit mass) and the attitude
    (``thrust_attitude_floats``). Returns (code, u_law, e, gain, wanted, u, |f|, q_wxyz,
    roll, pitch, yaw, saturated); code ``_OK``, or the first check that failed.

    Plain floats and the functions above only: numba compiles this same source
    (``companion.control_kernel``) for the lockstep runner (``use_compiled_core``).
    """
    zero3 = (0.0, 0.0, 0.0)
    a_1, a_2, g_1, g_2, k_max = law
    if not (v0 * v0 < m2[0] and v1 * v1 < m2[1] and v2 * v2 < m2[2]):
        return _LAW_FAILED, zero3, zero3, zero3, zero3, zero3, 0.0, (1.0, 0.0, 0.0, 0.0), \
            0.0, 0.0, 0.0, False
    u0, e0, _, k0, _ = _law_axis(r0, v0, a0, x0, w0, m2[0], floor[0], a_1, a_2, g_1, g_2, k_max)
    u1, e1, _, k1, _ = _law_axis(r1, v1, a1, x1, w1, m2[1], floor[1], a_1, a_2, g_1, g_2, k_max)
    u2, e2, _, k2, _ = _law_axis(r2, v2, a2, x2, w2, m2[2], floor[2], a_1, a_2, g_1, g_2, k_max)
    u_law, e, gain = (u0, u1, u2), (e0, e1, e2), (k0, k1, k2)
    if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)):
        return _LAW_FAILED, u_law, e, gain, zero3, zero3, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, \
            0.0, 0.0, False
    n0 = govern_axis(u0, b0, limit_m_s[0], rate_1_s, a0, v0) - d0
    n1 = govern_axis(u1, b1, limit_m_s[1], rate_1_s, a1, v1) - d1
    n2 = govern_axis(u2, b2, limit_m_s[2], rate_1_s, a2, v2) - d2
    wanted = (n0, n1, n2)
    if not (math.isfinite(n0) and math.isfinite(n1) and math.isfinite(n2)):
        return _WANTED_NOT_FINITE, u_law, e, gain, wanted, zero3, 0.0, (1.0, 0.0, 0.0, 0.0), \
            0.0, 0.0, 0.0, False
    s0, s1, s2 = saturate_floats(n0, n1, n2, max_tilt_rad=max_tilt_rad, f_min=f_min,
                                 f_max=f_max, g=g)
    u = (s0, s1, s2)
    if not math.isfinite(yaw_rad):
        return _YAW_NOT_FINITE, u_law, e, gain, wanted, u, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, \
            0.0, 0.0, False
    f_norm, q, roll, pitch, yaw = thrust_attitude_floats(s0, s1, s2, yaw_rad, g)
    # the thrust or tilt limit cut u (the governor is not counted)
    saturated = s0 != n0 or s1 != n1 or s2 != n2
    return _OK, u_law, e, gain, wanted, u, f_norm, q, roll, pitch, yaw, saturated


_core = step_floats  # or its compiled twin: use_compiled_core


def use_compiled_core() -> None:
    """control_step's arithmetic compiled (``companion.control_kernel``: numba, from
    step_floats' own source) from now on in this process: for the lockstep runner and
    campaigns, where it was a tenth of a flight's CPU. Loads (or compiles, once per
    source change) the kernel now. The MAVLink companion keeps the Python one."""
    global _core
    if _core is step_floats:
        from companion.control_kernel import compiled_step_floats

        _core = compiled_step_floats()


def _floats3(a: np.ndarray) -> list[float] | None:
    """A (3,) vector as Python floats; None for any other shape (the checked path's)."""
    x = np.asarray(a, dtype=float)
    return x.tolist() if x.shape == (3,) else None


def level_output(state: VehicleState, trajectory: Trajectory, yaw_rad: float,
                 thrust: float) -> ControlOutput:
    """Level attitude at the given normalised thrust (on the ground, ramping down)."""
    ref = trajectory.sample(state.time_s)
    sp = thrust_and_attitude(np.zeros(3), yaw_rad, mass_kg=1.0)
    level = AttitudeSetpoint(0.0, sp.q_wxyz, 0.0, 0.0, sp.yaw_rad)
    return ControlOutput(state.time_s, ref, ref.pos_m - state.pos_enu_m, np.zeros(3), level,
                         thrust)


def ramp_output(held: ControlOutput, thrust: float, yaw_rad: float,
                config: ControllerConfig) -> ControlOutput:
    """The take-off ramp's setpoint once the vehicle may be light on the ground: the
    vertical specific force of the ramp's normalised ``thrust`` (g thrust / hover_thrust,
    the linear map of ``normalized_thrust``) kept, the horizontal acceleration ``held``
    asks (the law holding where the ramp got light) tilted in, at most the config's
    ``takeoff_max_tilt_rad``. The total thrust grows by 1 / cos(tilt), so the lift-off is
    still the ramp's."""
    g, hover_thrust = STANDARD_GRAVITY_M_S2, config.hover_thrust
    fz = g * thrust / hover_thrust
    ux, uy, _ = held.u_m_s2.tolist()
    uz = fz - g
    ux, uy, uz = saturate_floats(ux, uy, uz, config.takeoff_max_tilt_rad, 0.0, math.inf, g)
    f_norm, q, roll, pitch, yaw = thrust_attitude_floats(ux, uy, uz, yaw_rad, g)
    sp = AttitudeSetpoint(thrust_n=config.mass_kg * f_norm, q_wxyz=np.array(q), roll_rad=roll,
                          pitch_rad=pitch, yaw_rad=yaw)
    return replace(held, u_m_s2=np.array([ux, uy, uz]), setpoint=sp,
                   thrust=min(max(hover_thrust * f_norm / g, 0.0), 1.0), saturated=False)


def idle_output(state: VehicleState, trajectory: Trajectory, yaw_rad: float) -> ControlOutput:
    """Zero thrust, level: what to send once landed so the autopilot detects landing."""
    return level_output(state, trajectory, yaw_rad, 0.0)
