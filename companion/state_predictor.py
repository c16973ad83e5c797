"""What the law is fed: a filtered velocity, a disturbance estimate, the state predicted
to the time the setpoint takes effect. Per axis, world ENU, vehicle time.

Model. The vehicle's acceleration follows the commanded acceleration u through a first-
order lag (the attitude loop horizontally, tau ``tilt_lag_s``; the motors vertically,
``thrust_lag_s``) plus a slowly varying disturbance d (hover-thrust mismatch, wind, drag):

    a' = (u(t) - a) / tau,     v' = a + d,     p' = v.

Observer. On every state measurement at time t the model is run from the previous one
with the commands that were in effect (``command`` records each with the time it takes
effect), then corrected by the innovation n = v_m - v^, where v_m is the velocity of the
estimate's *position* over the last ``velocity_window_s`` (the backward difference, its
half-window lag taken out with the model's acceleration), not the estimate's velocity
field: on PX4 SIH the derivative of EKF2's position is 2-3x closer to the true velocity
than EKF2's own velocity output (0.065 / 0.10 m/s std N / E against 0.15 / 0.29, peaks
0.3 against 0.9 m/s; bench/px4_estimate_error.py), which wanders for seconds while the
position is held by GNSS. ``velocity_from_position=False`` uses the velocity field.

    v^ += (1 - exp(-l1 dt)) n,      d^ += l2 dt n   (clipped to +-disturbance_limit).

l1 (``velocity_bandwidth_1_s``) filters the estimate's velocity noise; l2 = lv ld makes
d^ an integral action of bandwidth ``disturbance_bandwidth_1_s`` (the poles of the
continuous observer are lv and ld for l1 = lv + ld), which removes the steady z error of a
wrong MPC_THR_HOVER / MOT_THST_HOVER (5 % off is 0.1 m with the paper's law alone). d^ is
only learned while airborne and clear of the ground (the ground's reaction is no
disturbance to compensate; horizontally from the take-off ramp's lift-off on,
``lifted_off``). Positions are not filtered: the law tracks the autopilot's
estimate, as the autopilot's own controller would.

Prediction. ``predict(h)`` runs the model h seconds past the last measurement with the
commands already sent: the state at the time the next setpoint takes effect, so a link
delay (the state's age plus the uplink) is compensated instead of closing the loop on
old data (a Smith predictor). h = 0 returns the measurement with the filtered velocity.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from companion.controller import VehicleState
from missions.frames import STANDARD_GRAVITY_M_S2

_STEP_S = 0.005  # integration step of the model (the lags are >= 0.02 s)
_MAX_GAP_S = 0.5  # a longer gap between measurements restarts the observer
_HISTORY_S = 2.0  # commands kept (more than any prediction horizon)


@dataclass(frozen=True)
class PredictorConfig:
    velocity_bandwidth_1_s: float = 8.0
    disturbance_bandwidth_1_s: float = 0.5
    disturbance_limit_m_s2: tuple[float, float, float] = (1.5, 1.5, 3.0)
    tilt_lag_s: float = 0.12
    thrust_lag_s: float = 0.02
    learn_above_start_m: float = 0.15  # d^ is learned only this far above the start
    velocity_from_position: bool = True
    velocity_window_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("velocity_bandwidth_1_s", "tilt_lag_s", "thrust_lag_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.disturbance_bandwidth_1_s) and
                self.disturbance_bandwidth_1_s >= 0.0):
            raise ValueError("disturbance_bandwidth_1_s must be finite and >= 0")


class StatePredictor:
    """The observer and predictor of the module docstring, for one flight."""

    def __init__(self, config: PredictorConfig | None = None) -> None:
        self.config = config or PredictorConfig()
        c = self.config
        self._taus = (c.tilt_lag_s, c.tilt_lag_s, c.thrust_lag_s)
        self._full_step_decay = [math.exp(-_STEP_S / tau) for tau in self._taus]
        self._l1 = c.velocity_bandwidth_1_s + c.disturbance_bandwidth_1_s
        self._l2 = c.velocity_bandwidth_1_s * c.disturbance_bandwidth_1_s
        self._commands: deque[tuple[float, tuple[float, float, float]]] = deque()
        self._time_s: float | None = None
        self._pos = [0.0, 0.0, 0.0]
        self._vel = [0.0, 0.0, 0.0]
        self._acc = [0.0, 0.0, 0.0]
        self.disturbance_m_s2 = [0.0, 0.0, 0.0]
        self._start_z_m: float | None = None
        self._lifted_off = False  # see lifted_off
        self._positions: deque[tuple[float, list[float]]] = deque()

    @property
    def velocity_m_s(self) -> np.ndarray:
        return np.array(self._vel)

    def seed_hover_thrust(self, ratio: float) -> None:
        """Start d^_z from a measured hover thrust, ``ratio`` x the configured one (the
        take-off ramp's lift-off). The law sends T = T_hover (g + u - d^) / g; it hovers
        at u = 0 when T = ratio T_hover, i.e. d^ = g (1 - ratio)."""
        if not (math.isfinite(ratio) and ratio > 0.0):
            return
        limit = self.config.disturbance_limit_m_s2[2]
        d = STANDARD_GRAVITY_M_S2 * (1.0 - ratio)
        self.disturbance_m_s2[2] = min(max(d, -limit), limit)

    def lifted_off(self) -> None:
        """The take-off ramp read a lift-off: d^ learns horizontally from now on, not only
        ``learn_above_start_m`` up (that gate is for the ground's reaction and the ground
        effect, which are vertical). A wind pushes the vehicle from the moment it leaves;
        learned from 0.15 m up, at 0.1-0.2 m/s of climb, d^ started a second late in a
        6 m/s wind, and the speed governor, expecting the tilt it commanded to brake the
        vehicle, let it drift on."""
        self._lifted_off = True

    def command(self, effective_time_s: float, u_m_s2: np.ndarray) -> None:
        """Record the acceleration commanded from ``effective_time_s`` on."""
        ux, uy, uz = np.asarray(u_m_s2, float).tolist()
        if not (math.isfinite(effective_time_s) and math.isfinite(ux) and math.isfinite(uy)
                and math.isfinite(uz)):
            return
        self._commands.append((effective_time_s, (ux, uy, uz)))
        while len(self._commands) > 1 and self._commands[1][0] < effective_time_s - _HISTORY_S:
            self._commands.popleft()

    def _command_at(self, time_s: float) -> tuple[float, float, float]:
        for t, u in reversed(self._commands):  # the newest first: usually the first hit
            if t <= time_s + 1e-9:
                return u
        return (0.0, 0.0, 0.0)

    def _run(self, t0: float, t1: float, vel: list[float], acc: list[float],
             pos: list[float] | None) -> None:
        """Advance (vel, acc[, pos]) in place from t0 to t1 with the recorded commands.

        Per axis i: a' = u + (a - u) decay, a_mid = (a + a') / 2, p += (v + (a_mid + d)
        step / 2) step, v += (a_mid + d) step; written out for the three axes on locals
        (it runs on every measurement and prediction: the loop over axes cost more than
        the arithmetic)."""
        t = t0
        d0, d1, d2 = self.disturbance_m_s2
        v0, v1, v2 = vel
        a0, a1, a2 = acc
        p0, p1, p2 = pos if pos is not None else (0.0, 0.0, 0.0)
        f0, f1, f2 = self._full_step_decay
        step_s = _STEP_S
        # The newest command, when it is in effect from t0 on, is _command_at's answer for
        # every t of the run (it looks at the newest first): looked up once.
        commands = self._commands
        steady = commands[-1][0] <= t0 + 1e-9 if commands else False
        u0 = u1 = u2 = 0.0
        if steady:
            u0, u1, u2 = commands[-1][1]
        while t < t1 - 1e-12:
            rest = t1 - t
            if rest < step_s:  # min(step_s, rest): a last, shorter step
                step = rest
                k0, k1, k2 = [math.exp(-step / tau) for tau in self._taus]
            else:
                step, k0, k1, k2 = step_s, f0, f1, f2
            if not steady:
                u0, u1, u2 = self._command_at(t)
            n0, n1, n2 = u0 + (a0 - u0) * k0, u1 + (a1 - u1) * k1, u2 + (a2 - u2) * k2
            m0, m1, m2 = 0.5 * (a0 + n0) + d0, 0.5 * (a1 + n1) + d1, 0.5 * (a2 + n2) + d2
            p0 += (v0 + 0.5 * m0 * step) * step
            p1 += (v1 + 0.5 * m1 * step) * step
            p2 += (v2 + 0.5 * m2 * step) * step
            v0, v1, v2 = v0 + m0 * step, v1 + m1 * step, v2 + m2 * step
            a0, a1, a2 = n0, n1, n2
            t += step
        vel[:] = v0, v1, v2
        acc[:] = a0, a1, a2
        if pos is not None:
            pos[:] = p0, p1, p2

    def update(self, state: VehicleState) -> None:
        """Take a measurement: advance the model to it and correct."""
        t = state.time_s
        pos = np.asarray(state.pos_enu_m, float).tolist()
        vel = np.asarray(state.vel_enu_m_s, float).tolist()
        if self._start_z_m is None:
            self._start_z_m = pos[2]
        if self._time_s is None or not (0.0 < t - self._time_s <= _MAX_GAP_S):
            if self._time_s is not None and t == self._time_s:
                return  # the same sample again
            self._time_s, self._pos, self._vel = t, pos, vel
            self._positions.clear()
            self._positions.append((t, pos))
            return
        vel = self._position_velocity(t, pos, vel)
        dt = t - self._time_s
        self._run(self._time_s, t, self._vel, self._acc, None)
        k1 = 1.0 - math.exp(-self._l1 * dt)
        learn = not state.on_ground and pos[2] - self._start_z_m > self.config.learn_above_start_m
        learn_xy = learn or self._lifted_off
        own = self._vel
        # per axis written out (as in _run): the comprehensions cost more than the sums
        (v0, v1, v2), (w0, w1, w2) = vel, own
        n0, n1, n2 = v0 - w0, v1 - w1, v2 - w2  # the innovations
        own[:] = w0 + k1 * n0, w1 + k1 * n1, w2 + k1 * n2
        if learn_xy:
            l2_dt = self._l2 * dt
            (d0, d1, d2), (c0, c1, c2) = self.disturbance_m_s2, \
                self.config.disturbance_limit_m_s2
            self.disturbance_m_s2[:] = (min(max(d0 + l2_dt * n0, -c0), c0),
                                        min(max(d1 + l2_dt * n1, -c1), c1),
                                        min(max(d2 + l2_dt * n2, -c2), c2) if learn else d2)
        self._time_s, self._pos = t, pos

    def _position_velocity(self, t: float, pos: list[float], vel: list[float]) -> list[float]:
        """The backward difference of positions over the window (``vel`` until it fills)."""
        window = self.config.velocity_window_s
        self._positions.append((t, pos))
        while len(self._positions) > 2 and self._positions[1][0] <= t - window:
            self._positions.popleft()
        t0, p0 = self._positions[0]
        if not self.config.velocity_from_position or t - t0 < 0.75 * window:
            return vel
        half = 0.5 * (t - t0)  # the difference is the velocity at t - half
        span = t - t0
        (a0, a1, a2), (b0, b1, b2) = p0, pos
        (c0, c1, c2), (d0, d1, d2) = self._acc, self.disturbance_m_s2
        return [(b0 - a0) / span + (c0 + d0) * half, (b1 - a1) / span + (c1 + d1) * half,
                (b2 - a2) / span + (c2 + d2) * half]

    def predict(self, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) horizon_s after the last measurement."""
        pos, vel, _ = self.predict_governed(horizon_s)
        return pos, vel

    def predict_governed(self, horizon_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, governed velocity) horizon_s after the last measurement.

        The governed velocity is v + tau (a + d) per axis, tau the lag: the law's command
        is u = u_cmd + d (the controller subtracts d from what it governs), a' = (u_cmd -
        a)/tau and v' = a + d, so its rate is u itself, and a barrier on it
        (``control_law.govern_speed``) keeps v below the limit also while the
        acceleration already commanded is still coming through the attitude loop (v's
        maxima, where v' = a + d = 0, are the governed velocity's). Without d it would
        sit tau d off v in a steady wind (0.18 m/s at d = 1.5 m/s^2)."""
        if self._time_s is None:
            raise RuntimeError("StatePredictor.predict before the first update")
        pos, vel, acc = list(self._pos), list(self._vel), list(self._acc)
        if horizon_s > 0.0:
            self._run(self._time_s, self._time_s + horizon_s, vel, acc, pos)
        governed = [v + tau * (a + d) for v, tau, a, d in
                    zip(vel, self._taus, acc, self.disturbance_m_s2, strict=True)]
        return np.array(pos), np.array(vel), np.array(governed)
