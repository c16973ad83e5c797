"""The simulated airframe: dynamics, attitude loop and mixer stepped together at 1 kHz.

``run_inner_loop`` is the compiled lockstep kernel (attitude loop -> mixer -> motors ->
rigid body -> ground contact, every physics step). ``Vehicle`` wraps it with the state,
the parameters and the disturbances, and is what the autopilot and the lockstep runner
drive: it takes an attitude + thrust setpoint and advances by a whole control period.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from missions.collision import Contact, Obstacles
from sitl.attitude_control import (
    G_RATE_I,
    AttitudeGains,
    clamp_rates_into,
    rate_control_torque_scalars,
    rate_setpoint_into,
)
from sitl.disturbances import Disturbances
from sitl.dynamics import (
    I_POS,
    I_QUAT,
    I_RATE,
    I_ROTOR,
    I_VEL,
    STATE_LEN,
    VehicleParams,
    apply_ground_contact,
    initial_state,
    mix_into,
    rk4_step_into,
)
from sitl.params import ParamStore

# Layout of the setpoint vector handed to the kernel.
SP_QUAT, SP_THRUST, SP_RATE, SP_USE_ATTITUDE = 0, 4, 5, 8
SP_LEN = 9
_INTEGRAL_LIMIT = 20.0  # rad/s^2: bounds the rate integrator (anti-windup)


@numba.njit(cache=True)
def run_inner_loop(
    x: np.ndarray, integral: np.ndarray, setpoint: np.ndarray, n_steps: int, dt_s: float,
    vehicle: np.ndarray, gains: np.ndarray, wind_enu_m_s: np.ndarray,
    efficiency: np.ndarray, ground_z_m: float, armed: bool,
) -> bool:
    """Advance the state in place by n_steps physics steps; True if resting on ground.

    Each step runs the attitude loop on the true state (the inner loop of a real
    autopilot sees gyro and attitude at kHz rates with little error), mixes, and
    integrates with RK4. Disarmed, the rotors are commanded to zero.
    """
    contact = False
    # Scratch arrays allocated once per call, not per physics step.
    cmd = np.zeros(4)
    mix_scratch = np.empty(4)
    rate_sp = np.empty(3)
    work = np.empty((5, STATE_LEN))
    for _ in range(n_steps):
        q = x[I_QUAT:I_QUAT + 4]
        rate = x[I_RATE:I_RATE + 3]
        if setpoint[SP_USE_ATTITUDE] > 0.5:
            rate_setpoint_into(q, setpoint[SP_QUAT:SP_QUAT + 4],
                               setpoint[SP_RATE:SP_RATE + 3], gains, rate_sp)
        else:
            clamp_rates_into(setpoint[SP_RATE:SP_RATE + 3], gains, rate_sp)
        if armed:
            tx, ty, tz = rate_control_torque_scalars(rate, rate_sp, integral, gains, vehicle)
            mix_into(setpoint[SP_THRUST], tx, ty, tz, vehicle, cmd, mix_scratch)
            if not contact:
                for i in range(3):
                    integral[i] = min(max(
                        integral[i] + gains[G_RATE_I] * (rate_sp[i] - rate[i]) * dt_s,
                        -_INTEGRAL_LIMIT), _INTEGRAL_LIMIT)
        else:
            cmd[:] = 0.0
            integral[:] = 0.0
        rk4_step_into(x, cmd, wind_enu_m_s, efficiency, vehicle, dt_s, work)
        contact = apply_ground_contact(x, ground_z_m)
    return contact


def attitude_setpoint_vector(
    q_wxyz: np.ndarray, thrust_n: float, rate_ff_rad_s: np.ndarray | None = None,
    *, use_attitude: bool = True,
) -> np.ndarray:
    """Pack an attitude (or body-rate) + thrust setpoint for ``Vehicle.advance``."""
    return fill_attitude_setpoint(np.zeros(SP_LEN), q_wxyz, thrust_n, rate_ff_rad_s,
                                  use_attitude=use_attitude)


def fill_attitude_setpoint(
    out: np.ndarray, q_wxyz: np.ndarray, thrust_n: float,
    rate_ff_rad_s: np.ndarray | None = None, *, use_attitude: bool = True,
) -> np.ndarray:
    """``attitude_setpoint_vector`` written into ``out`` (SP_LEN,): no allocation per tick."""
    out[SP_QUAT:SP_QUAT + 4] = q_wxyz
    out[SP_THRUST] = thrust_n
    if rate_ff_rad_s is None:
        out[SP_RATE:SP_RATE + 3] = 0.0
    else:
        out[SP_RATE:SP_RATE + 3] = rate_ff_rad_s
    out[SP_USE_ATTITUDE] = 1.0 if use_attitude else 0.0
    return out


@dataclass
class VehicleTruth:
    """Read-only view of the true state (copies), in world ENU / body FLU."""

    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    q_wxyz: np.ndarray
    rate_flu_rad_s: np.ndarray
    rotor_rad_s: np.ndarray
    on_ground: bool


@dataclass(frozen=True)
class Crash:
    """The vehicle touched a solid of the world (``missions.collision``) at ``time_s``."""

    time_s: float
    contact: Contact


class Vehicle:
    """The physical vehicle: true state, parameters, disturbances, ground contact, and
    contact with the world's solids (``obstacles``): the first contact is a crash, after
    which the rotors make no thrust whatever is commanded (broken props; it falls)."""

    def __init__(
        self, params: ParamStore, *, physics_rate_hz: float = 1000.0,
        spawn_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0), spawn_yaw_rad: float = 0.0,
        ground_height_m: Callable[[float, float], float] | None = None,
        obstacles: Obstacles | None = None,
    ) -> None:
        if not 100.0 <= physics_rate_hz <= 20000.0:
            raise ValueError(f"physics rate {physics_rate_hz} Hz outside [100, 20000]")
        self.params = params
        self.dt_s = 1.0 / physics_rate_hz
        self.ground_height_m = ground_height_m or (lambda _x, _y: 0.0)
        self.state = initial_state(spawn_enu_m, spawn_yaw_rad)
        self.state[I_POS + 2] = max(spawn_enu_m[2], self.ground_height_m(*spawn_enu_m[:2]))
        self.integral = np.zeros(3)
        self.time_s = 0.0
        self.on_ground = True
        self.disturbances = Disturbances(params)
        self.obstacles = obstacles if obstacles is not None and not obstacles.empty else None
        self.crash: Crash | None = None
        self._params_version = -1
        self._steps_for: tuple[float, int] = (0.0, 0)  # (duration_s, n_steps) last asked
        self._refresh_params()

    def _refresh_params(self) -> None:
        if self._params_version == self.params.version:
            return
        self.model = VehicleParams.from_params(self.params)
        self.gains = AttitudeGains.from_params(self.params)
        self.max_thrust_n = self.model.max_thrust_n  # read every autopilot tick
        self._model_array = self.model.as_array()
        self._gains_array = self.gains.as_array()
        self.disturbances.configure(self.params)
        self.body_radius_m = float(self.params["SIM_COL_RADIUS"])
        self._params_version = self.params.version

    def advance(self, setpoint: np.ndarray, duration_s: float, *, armed: bool) -> None:
        """Fly the setpoint (see ``attitude_setpoint_vector``) for duration_s."""
        if self._params_version != self.params.version:
            self._refresh_params()
        # The autopilot asks for the same period every tick: skip the division then.
        last_duration_s, n_steps = self._steps_for
        if duration_s != last_duration_s:
            n_steps = max(1, round(duration_s / self.dt_s))
            self._steps_for = (duration_s, n_steps)
        x = self.state
        disturbances = self.disturbances
        wind = disturbances.steady_wind_enu_m_s
        if wind is None:
            wind = disturbances.wind_enu_m_s(self.time_s, n_steps * self.dt_s)
        self.on_ground = run_inner_loop(
            x, self.integral, setpoint, n_steps, self.dt_s, self._model_array,
            self._gains_array, wind, disturbances.motor_efficiency,
            float(self.ground_height_m(float(x[I_POS]), float(x[I_POS + 1]))),
            armed and self.crash is None,
        )
        self.time_s += n_steps * self.dt_s
        if self.obstacles is not None and self.crash is None and armed:  # props spinning
            contact = self.obstacles.contact(x[I_POS:I_POS + 3], self.body_radius_m)
            if contact is not None:
                self.crash = Crash(self.time_s, contact)

    def truth(self) -> VehicleTruth:
        # One copy of the state, then views of it: the fields are still a snapshot.
        x = self.state[:I_ROTOR + 4].copy()
        return VehicleTruth(x[I_POS:I_POS + 3], x[I_VEL:I_VEL + 3], x[I_QUAT:I_QUAT + 4],
                            x[I_RATE:I_RATE + 3], x[I_ROTOR:I_ROTOR + 4], self.on_ground)


def warm_up() -> None:
    """Load (or compile) the numba kernel now, not at the first control tick."""
    vehicle = Vehicle(ParamStore())
    vehicle.advance(attitude_setpoint_vector(vehicle.state[I_QUAT:I_QUAT + 4], 0.0), 0.002,
                    armed=True)
