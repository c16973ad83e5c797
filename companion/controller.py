"""One control step of the companion, transport-free: state + reference -> attitude setpoint.

    e = r − ξ, u = law(r, ṙ, r̈, ξ, ξ̇)        (control_law.virtual_control)
    u ← saturate(u)                          (feasible thrust and tilt, vertical first)
    T, q = invert ξ̈ = (T/m) R e3 − g e3      (attitude_setpoint.thrust_and_attitude)
    thrust = MPC_THR_HOVER · T / (m g)        (normalised, for SET_ATTITUDE_TARGET)

The same function runs in the MAVLink companion and in the lockstep runner.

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
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from companion.attitude_setpoint import AttitudeSetpoint, normalized_thrust, thrust_and_attitude
from companion.control_law import (
    DEFAULT_GAINS,
    FiniteTimeGains,
    saturate_acceleration,
    virtual_control_terms,
)
from companion.trajectory import RefSample, Trajectory
from missions.frames import STANDARD_GRAVITY_M_S2


@dataclass(frozen=True)
class VehicleState:
    """What the companion knows of the vehicle, from telemetry (world ENU, vehicle time)."""

    time_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    on_ground: bool = False  # the autopilot's land detector (EXTENDED_SYS_STATE)


@dataclass(frozen=True)
class ControllerConfig:
    gains: FiniteTimeGains = DEFAULT_GAINS
    mass_kg: float = 1.5
    hover_thrust: float = 0.3576  # the autopilot's MPC_THR_HOVER (read at connection)
    max_tilt_rad: float = math.radians(30.0)
    min_thrust_fraction: float = 0.05  # of full thrust, keeps attitude authority
    control_rate_hz: float = 50.0
    tilt_delay_s: float = 0.12  # attitude loop: 2ζ/ωn = 0.13 s analytic, 0.12 s best measured
    thrust_delay_s: float = 0.02  # motor time constant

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

    @property
    def max_thrust_n(self) -> float:
        """Full thrust implied by the hover thrust (thrust is linear in the command)."""
        return self.mass_kg * STANDARD_GRAVITY_M_S2 / self.hover_thrust

    @property
    def min_thrust_n(self) -> float:
        return self.min_thrust_fraction * self.max_thrust_n


@dataclass(frozen=True)
class ControlOutput:
    time_s: float
    ref: RefSample
    error_m: np.ndarray  # r − ξ
    u_m_s2: np.ndarray  # after saturation
    setpoint: AttitudeSetpoint
    thrust: float  # normalised 0..1
    saturated: bool = False
    gain: np.ndarray = field(default_factory=lambda: np.zeros(3))


def control_step(state: VehicleState, trajectory: Trajectory, yaw_rad: float,
                 config: ControllerConfig, *, ref: RefSample | None = None) -> ControlOutput:
    """The paper's law for one control period (pure).

    ``ref``: ``trajectory.sample(state.time_s)`` when the caller already has it (it is
    not modified).
    """
    if ref is None:
        ref = trajectory.sample(state.time_s)
    lead_xy_s, _, lead_z_s = config._leads_s
    acc_ff = trajectory.sample(state.time_s + lead_xy_s).acc_m_s2  # x and y share a lead
    if lead_z_s != lead_xy_s:
        acc_ff[2] = trajectory.sample(state.time_s + lead_z_s).acc_m_s2[2]
    terms = virtual_control_terms(ref.pos_m, ref.vel_m_s, acc_ff, state.pos_enu_m,
                                  state.vel_enu_m_s, config.gains)
    min_thrust_n, max_thrust_n = config._thrust_limits_n
    u = saturate_acceleration(terms.u_m_s2, max_tilt_rad=config.max_tilt_rad,
                              min_thrust_n=min_thrust_n, max_thrust_n=max_thrust_n,
                              mass_kg=config.mass_kg)
    sp = thrust_and_attitude(u, yaw_rad, mass_kg=config.mass_kg)
    thrust = normalized_thrust(sp.thrust_n, mass_kg=config.mass_kg,
                               hover_thrust=config.hover_thrust)
    saturated = bool((u != terms.u_m_s2).any())
    return ControlOutput(state.time_s, ref, terms.e_m, u, sp, thrust, saturated=saturated,
                         gain=terms.gain)


def idle_output(state: VehicleState, trajectory: Trajectory, yaw_rad: float) -> ControlOutput:
    """Zero thrust, level: what to send once landed so the autopilot detects landing."""
    ref = trajectory.sample(state.time_s)
    sp = thrust_and_attitude(np.zeros(3), yaw_rad, mass_kg=1.0)
    level = AttitudeSetpoint(0.0, sp.q_wxyz, 0.0, 0.0, sp.yaw_rad)
    return ControlOutput(state.time_s, ref, ref.pos_m - state.pos_enu_m, np.zeros(3), level, 0.0)
