"""Inner attitude loop with the paper's gains β1 = 7.58, β2 = 3.24 (section 4.2).

The paper gives two gains for a "high-bandwidth controller (e.g. PID or sliding mode)"
and no law. We read them as the cascade PX4 flies, a proportional attitude loop over a
proportional body-rate loop, with the rate loop expressed as angular acceleration:

    e      = rotation vector of q⁻¹ ⊗ q_sp            (body FLU, rad)
    ω_sp   = β1 · e + ω_ff                             (clamped to the rate limits)
    ω̇_cmd = β1·β2 · (ω_sp − ω) + ∫ k_I (ω_sp − ω) dt
    τ      = J ω̇_cmd + ω × J ω

β1 (1/s) is the attitude gain, the role of PX4's MC_ROLL_P (default 6.5); β2 is the
ratio of rate-loop to angle-loop bandwidth. For small angles each axis closes as
s² + β1β2 s + β1²β2 = 0, i.e. ωn = β1·√β2 = 13.6 rad/s and ζ = √β2 / 2 = 0.90: well
damped and about eight times faster than the paper's position loop (α1 = 2.89,
ωn ≈ 1.7 rad/s). Large yaw errors are braked with a square-root limit (see
``rate_setpoint``) because yaw torque is small. The integral (MC_RATE_I) is 0 by
default, which is the paper's law; it only matters under a motor fault. Its state is
frozen while on the ground.

The functions are pure and compiled with numba; the lockstep kernel in
``sitl.vehicle`` calls them at the physics rate (1 kHz by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sitl.dynamics import P_JXX, P_JYY, P_JZZ
from sitl.params import ParamStore

# Layout of the attitude-loop gain vector handed to the compiled functions.
G_BETA1, G_BETA2, G_RATE_I, G_RATE_MAX, G_YAWRATE_MAX, G_YAW_ACC = 0, 1, 2, 3, 4, 5
GAIN_LEN = 6

_jit = numba.njit(cache=True)


@dataclass(frozen=True)
class AttitudeGains:
    beta1_1_s: float = 7.58
    beta2: float = 3.24
    rate_i_1_s2: float = 0.0
    rate_max_rad_s: float = math.radians(220.0)
    yawrate_max_rad_s: float = math.radians(90.0)
    yaw_acc_max_rad_s2: float = 2.5

    @classmethod
    def from_params(cls, params: ParamStore) -> AttitudeGains:
        return cls(
            beta1_1_s=params["MC_ATT_BETA1"], beta2=params["MC_ATT_BETA2"],
            rate_i_1_s2=params["MC_RATE_I"],
            rate_max_rad_s=math.radians(params["MC_RATE_MAX"]),
            yawrate_max_rad_s=math.radians(params["MC_YAWRATE_MAX"]),
            yaw_acc_max_rad_s2=params["MC_YAW_ACC_MAX"],
        )

    def as_array(self) -> np.ndarray:
        return np.array([self.beta1_1_s, self.beta2, self.rate_i_1_s2, self.rate_max_rad_s,
                         self.yawrate_max_rad_s, self.yaw_acc_max_rad_s2])

    @property
    def natural_frequency_rad_s(self) -> float:
        return self.beta1_1_s * math.sqrt(self.beta2)

    @property
    def damping_ratio(self) -> float:
        return 0.5 * math.sqrt(self.beta2)


@_jit
def attitude_error(q: np.ndarray, q_sp: np.ndarray) -> np.ndarray:
    """Rotation vector (body frame, rad) that takes attitude q to q_sp, shortest way."""
    e0, e1, e2 = attitude_error_scalars(q, q_sp)
    return np.array([e0, e1, e2])


@_jit
def attitude_error_scalars(q: np.ndarray, q_sp: np.ndarray) -> tuple[float, float, float]:
    """``attitude_error`` as three scalars: no array per physics step.

    The Hamilton product q* ⊗ q_sp written out (``frames.quat_multiply``'s arithmetic).
    """
    a0, a1, a2, a3 = q[0], -q[1], -q[2], -q[3]  # the conjugate of q
    b0, b1, b2, b3 = q_sp[0], q_sp[1], q_sp[2], q_sp[3]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    x = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    y = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    z = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    vec_norm = math.sqrt(x ** 2 + y ** 2 + z ** 2)
    if vec_norm < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    scale = 2.0 * math.atan2(vec_norm, w) / vec_norm
    return x * scale, y * scale, z * scale


@_jit
def rate_setpoint(
    q: np.ndarray, q_sp: np.ndarray, rate_ff_rad_s: np.ndarray, gains: np.ndarray
) -> np.ndarray:
    """Body-rate setpoint of the attitude loop: ω_sp = β1 e + ω_ff, clamped.

    Yaw torque comes only from rotor drag and is an order of magnitude weaker than roll
    and pitch torque, so the yaw rate setpoint is also kept below √(2 a e): the rate from
    which the vehicle can still stop within the remaining error e at the yaw
    acceleration a (MC_YAW_ACC_MAX). Without it a large yaw step overshoots.
    """
    out = np.empty(3)
    rate_setpoint_into(q, q_sp, rate_ff_rad_s, gains, out)
    return out


@_jit
def rate_setpoint_into(
    q: np.ndarray, q_sp: np.ndarray, rate_ff_rad_s: np.ndarray, gains: np.ndarray,
    out: np.ndarray,
) -> None:
    """``rate_setpoint`` written into out (3,)."""
    err = attitude_error_scalars(q, q_sp)
    for i in range(3):
        out[i] = gains[G_BETA1] * err[i] + rate_ff_rad_s[i]
    brake = math.sqrt(2.0 * gains[G_YAW_ACC] * abs(err[2]))
    if abs(out[2] - rate_ff_rad_s[2]) > brake:
        out[2] = rate_ff_rad_s[2] + math.copysign(brake, err[2])
    clamp_rates_into(out, gains, out)


@_jit
def clamp_rates(rate_rad_s: np.ndarray, gains: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    clamp_rates_into(rate_rad_s, gains, out)
    return out


@_jit
def clamp_rates_into(rate_rad_s: np.ndarray, gains: np.ndarray, out: np.ndarray) -> None:
    """``clamp_rates`` written into out (3,), which may be rate_rad_s itself."""
    for i in range(2):
        out[i] = min(max(rate_rad_s[i], -gains[G_RATE_MAX]), gains[G_RATE_MAX])
    out[2] = min(max(rate_rad_s[2], -gains[G_YAWRATE_MAX]), gains[G_YAWRATE_MAX])


@_jit
def rate_control_torque(
    rate_rad_s: np.ndarray, rate_sp_rad_s: np.ndarray, integral: np.ndarray,
    gains: np.ndarray, vehicle: np.ndarray,
) -> np.ndarray:
    """Torque (N m) of the rate loop: τ = J (β1β2 (ω_sp − ω) + i) + ω × J ω."""
    tx, ty, tz = rate_control_torque_scalars(rate_rad_s, rate_sp_rad_s, integral, gains,
                                             vehicle)
    return np.array([tx, ty, tz])


@_jit
def rate_control_torque_scalars(
    rate_rad_s: np.ndarray, rate_sp_rad_s: np.ndarray, integral: np.ndarray,
    gains: np.ndarray, vehicle: np.ndarray,
) -> tuple[float, float, float]:
    """``rate_control_torque`` as three scalars (np.cross's arithmetic written out)."""
    k_rate = gains[G_BETA1] * gains[G_BETA2]
    j0, j1, j2 = vehicle[P_JXX], vehicle[P_JYY], vehicle[P_JZZ]
    r0, r1, r2 = rate_rad_s[0], rate_rad_s[1], rate_rad_s[2]
    alpha0 = k_rate * (rate_sp_rad_s[0] - r0) + integral[0]
    alpha1 = k_rate * (rate_sp_rad_s[1] - r1) + integral[1]
    alpha2 = k_rate * (rate_sp_rad_s[2] - r2) + integral[2]
    jw0, jw1, jw2 = j0 * r0, j1 * r1, j2 * r2
    return (j0 * alpha0 + (r1 * jw2 - r2 * jw1),
            j1 * alpha1 + (r2 * jw0 - r0 * jw2),
            j2 * alpha2 + (r0 * jw1 - r1 * jw0))
