"""The paper's quadrotor (section 2) as pure functions: state, inputs, params -> next state.

World frame ENU, body frame FLU, SI units. The state is one float64 vector:

==========  =====  ==============================================
index       size   meaning
==========  =====  ==============================================
I_POS       3      position, world ENU (m)
I_VEL       3      velocity, world ENU (m/s)
I_QUAT      4      attitude [w, x, y, z], body FLU -> world ENU
I_RATE      3      body angular rate FLU (rad/s)
I_ROTOR     4      rotor speeds (rad/s)
==========  =====  ==============================================

Translational dynamics: m ξ̈ = R [0, 0, T]ᵀ + m [0, 0, -g]ᵀ + F_drag(ξ̇ - wind).
Rotational dynamics: J ω̇ + ω × J ω = τ_B - k_ω ω.
Rotors: first-order lag ω̇_i = (ω_cmd,i - ω_i) / τ_m, commands clamped to the limits.

The "+" mixer is the paper's matrix, rows [T, τφ, τθ, τψ] over columns ω_i². It is
declared once, by where the rotors are and which way they spin (``ROTOR_ARM_FLU``,
``ROTOR_SPIN_CCW``: rotor 1 rear, 2 right, 3 front, 4 left; 1 and 3 counter-clockwise
seen from above), and everything is derived from it: ``ALLOCATION_UNIT`` (τ = r × F and
the rotors' drag torques), ``mixer_matrix``, the wrench in ``thrust_torque`` and
``derivative_into``, and its inverse in ``mix_into``.

These functions are compiled with numba (``cache=True``) so that the SITL and the
lockstep runner can integrate at 1 kHz far faster than real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from missions import frames
from sitl.params import ParamStore

I_POS, I_VEL, I_QUAT, I_RATE, I_ROTOR = 0, 3, 6, 10, 13
STATE_LEN = 17

# Layout of the parameter vector handed to the compiled functions.
P_MASS, P_ARM, P_JXX, P_JYY, P_JZZ, P_KF, P_KM, P_TAU = 0, 1, 2, 3, 4, 5, 6, 7
P_ROT_MIN, P_ROT_MAX, P_KDV, P_KDV2, P_KDW, P_G = 8, 9, 10, 11, 12, 13
PARAM_LEN = 14

GRAVITY_M_S2 = frames.STANDARD_GRAVITY_M_S2

_jit = numba.njit(cache=True, fastmath=False)
quat_multiply = _jit(frames.quat_multiply)
quat_conjugate = _jit(frames.quat_conjugate)

# --- the airframe's rotors, declared once ----------------------------------------------

#: Rotor i sits at arm_length_m * ROTOR_ARM_FLU[i] (x forward, y left, in arm lengths) in
#: the body frame FLU: the paper's "+" layout, 1 rear, 2 right, 3 front, 4 left.
ROTOR_ARM_FLU = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
#: +1 for a rotor turning counter-clockwise seen from above, -1 clockwise. Its drag torque
#: on the body, -spin km ω² about body z, opposes its spin.
ROTOR_SPIN_CCW = np.array([1.0, -1.0, 1.0, -1.0])
#: The allocation in units of its coefficients: rows [T / kF, τφ / (kF l), τθ / (kF l),
#: τψ / kM] over columns ω_i². Thrust kF ω² along body z at r_i = l (x_i, y_i, 0) gives
#: τ = r × F = kF l ω² (y_i, -x_i, 0); the drag torque gives the last row.
ALLOCATION_UNIT = np.vstack([np.ones(4), ROTOR_ARM_FLU[:, 1], -ROTOR_ARM_FLU[:, 0],
                             -ROTOR_SPIN_CCW])
#: Its inverse, ω² per unit of each row: the rows are orthogonal, so A⁻¹ = Aᵀ (A Aᵀ)⁻¹.
ALLOCATION_UNIT_INV = ALLOCATION_UNIT.T / np.sum(ALLOCATION_UNIT**2, axis=1)
if not np.array_equal(ALLOCATION_UNIT @ ALLOCATION_UNIT_INV, np.eye(4)):
    raise RuntimeError("rotor layout: the allocation rows must be orthogonal")
ALLOCATION_UNIT.setflags(write=False)
ALLOCATION_UNIT_INV.setflags(write=False)


@dataclass(frozen=True)
class VehicleParams:
    """Physical constants of the airframe (defaults: the paper's Table 1, see params.py)."""

    mass_kg: float
    arm_length_m: float
    inertia_kg_m2: tuple[float, float, float]
    kf_n_s2: float
    km_n_m_s2: float
    motor_tau_s: float
    rotor_min_rad_s: float
    rotor_max_rad_s: float
    drag_lin_n_s_m: float
    drag_quad_n_s2_m2: float
    drag_rot_n_m_s: float
    gravity_m_s2: float = GRAVITY_M_S2

    @classmethod
    def from_params(cls, params: ParamStore) -> VehicleParams:
        return cls(
            mass_kg=params["SIH_MASS"], arm_length_m=params["SIH_ARM_L"],
            inertia_kg_m2=(params["SIH_IXX"], params["SIH_IYY"], params["SIH_IZZ"]),
            kf_n_s2=params["SIH_KF"], km_n_m_s2=params["SIH_KM"],
            motor_tau_s=params["SIH_MOT_TAU"], rotor_min_rad_s=params["SIH_ROT_MIN"],
            rotor_max_rad_s=params["SIH_ROT_MAX"], drag_lin_n_s_m=params["SIH_KDV"],
            drag_quad_n_s2_m2=params["SIH_KDV2"], drag_rot_n_m_s=params["SIH_KDW"],
        )

    @classmethod
    def default(cls) -> VehicleParams:
        return cls.from_params(ParamStore())

    def as_array(self) -> np.ndarray:
        p = np.zeros(PARAM_LEN)
        p[P_MASS], p[P_ARM] = self.mass_kg, self.arm_length_m
        p[P_JXX], p[P_JYY], p[P_JZZ] = self.inertia_kg_m2
        p[P_KF], p[P_KM], p[P_TAU] = self.kf_n_s2, self.km_n_m_s2, self.motor_tau_s
        p[P_ROT_MIN], p[P_ROT_MAX] = self.rotor_min_rad_s, self.rotor_max_rad_s
        p[P_KDV], p[P_KDV2], p[P_KDW] = (
            self.drag_lin_n_s_m, self.drag_quad_n_s2_m2, self.drag_rot_n_m_s)
        p[P_G] = self.gravity_m_s2
        return p

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def max_thrust_n(self) -> float:
        return 4.0 * self.kf_n_s2 * self.rotor_max_rad_s**2

    @property
    def hover_rotor_rad_s(self) -> float:
        return math.sqrt(self.weight_n / (4.0 * self.kf_n_s2))

    def mixer_matrix(self) -> np.ndarray:
        return mixer_matrix(self.kf_n_s2, self.km_n_m_s2, self.arm_length_m)


def initial_state(
    pos_enu_m: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0
) -> np.ndarray:
    """Vehicle at rest at a position, level, heading yaw_rad (ENU), rotors stopped."""
    x = np.zeros(STATE_LEN)
    x[I_POS:I_POS + 3] = pos_enu_m
    x[I_QUAT:I_QUAT + 4] = frames.quat_from_euler(0.0, 0.0, yaw_rad)
    return x


@_jit
def _row_coefficient(row: int, kf: float, km: float, arm_m: float) -> float:
    """The coefficient of an ``ALLOCATION_UNIT`` row: kF (N s²), kF l (N m s²), kM (N m s²)."""
    return kf if row == 0 else km if row == 3 else kf * arm_m


@_jit
def mixer_matrix(kf: float, km: float, arm_m: float) -> np.ndarray:
    """The paper's "+" mixer: [T, τφ, τθ, τψ] = M @ ω² (``ALLOCATION_UNIT`` scaled)."""
    m = np.zeros((4, 4))
    for j in range(4):
        coefficient = _row_coefficient(j, kf, km, arm_m)
        for i in range(4):
            m[j, i] = coefficient * ALLOCATION_UNIT[j, i]
    return m


@_jit
def _row_sum(row: int, s: tuple[float, float, float, float]) -> float:
    """ALLOCATION_UNIT[row] @ s with the zero entries skipped: the per-rotor formulas'
    own sums, to the bit (s3 - s1, not 0 s0 - s1 + 0 s2 + s3)."""
    acc = 0.0
    for i in range(4):
        a = ALLOCATION_UNIT[row, i]
        if a != 0.0:
            acc += a * s[i]
    return acc


@_jit
def _wrench(s: tuple[float, float, float, float], kf: float, km: float,
            arm_m: float) -> tuple[float, float, float, float]:
    """[T (N), τφ, τθ, τψ (N m)] for the rotors' (efficiency-scaled) ω² ``s`` (rad²/s²)."""
    return (_row_coefficient(0, kf, km, arm_m) * _row_sum(0, s),
            _row_coefficient(1, kf, km, arm_m) * _row_sum(1, s),
            _row_coefficient(2, kf, km, arm_m) * _row_sum(2, s),
            _row_coefficient(3, kf, km, arm_m) * _row_sum(3, s))


@_jit
def thrust_torque(rotor_rad_s: np.ndarray, efficiency: np.ndarray, p: np.ndarray) -> np.ndarray:
    """[T (N), τφ, τθ, τψ (N m)] produced by the rotors (efficiency scales each rotor)."""
    s = efficiency * rotor_rad_s * rotor_rad_s
    thrust, tau_x, tau_y, tau_z = _wrench((s[0], s[1], s[2], s[3]), p[P_KF], p[P_KM],
                                          p[P_ARM])
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = thrust, tau_x, tau_y, tau_z
    return out


@_jit
def _scale_into_box(base: np.ndarray, delta: np.ndarray, lo: float, hi: float) -> float:
    """Largest k in [0, 1] with lo <= base + k * delta <= hi elementwise."""
    k = 1.0
    for i in range(4):
        if delta[i] > 1e-12:
            k = min(k, (hi - base[i]) / delta[i])
        elif delta[i] < -1e-12:
            k = min(k, (lo - base[i]) / delta[i])
    return max(0.0, k)


@_jit
def mix(thrust_n: float, torque_nm: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotor speed commands (rad/s) for a thrust and torque, saturating with priority.

    Inverse of the paper's mixer. When the rotor limits cannot deliver everything,
    thrust is kept first (clamped only to what four rotors can give), then roll and
    pitch torque are scaled down together, and yaw torque gets what margin is left.
    """
    out = np.empty(4)
    mix_into(thrust_n, torque_nm[0], torque_nm[1], torque_nm[2], p, out, np.empty(4))
    return out


@_jit
def mix_into(thrust_n: float, torque_x_nm: float, torque_y_nm: float, torque_z_nm: float,
             p: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> None:
    """``mix`` written into out (4,), with a (4,) scratch: no array per physics step."""
    kf, km, arm = p[P_KF], p[P_KM], p[P_ARM]
    s_lo, s_hi = p[P_ROT_MIN] ** 2, p[P_ROT_MAX] ** 2
    # The wrench in units of the allocation's rows; ω² = ALLOCATION_UNIT_INV @ those.
    t = thrust_n / _row_coefficient(0, kf, km, arm)
    b = torque_x_nm / _row_coefficient(1, kf, km, arm)
    c = torque_y_nm / _row_coefficient(2, kf, km, arm)
    d = torque_z_nm / _row_coefficient(3, kf, km, arm)
    base, delta = out, scratch  # out holds the squared speeds until the last line
    for i in range(4):  # thrust first: the same ω² on every rotor, within the limits
        base[i] = min(max(ALLOCATION_UNIT_INV[i, 0] * t, s_lo), s_hi)
    for i in range(4):  # then roll and pitch together (each rotor serves one of them)
        delta[i] = ALLOCATION_UNIT_INV[i, 1] * b + ALLOCATION_UNIT_INV[i, 2] * c
    k = _scale_into_box(base, delta, s_lo, s_hi)
    for i in range(4):
        base[i] += k * delta[i]
    for i in range(4):  # yaw gets what margin is left
        delta[i] = ALLOCATION_UNIT_INV[i, 3] * d
    k = _scale_into_box(base, delta, s_lo, s_hi)
    for i in range(4):
        base[i] += k * delta[i]
    for i in range(4):  # np.sqrt(np.maximum(base, 0.0)): NaN passes, negatives give 0
        out[i] = math.sqrt(base[i]) if (base[i] >= 0.0 or math.isnan(base[i])) else 0.0


@_jit
def derivative_into(
    x: np.ndarray, rotor_cmd_rad_s: np.ndarray, wind_enu_m_s: np.ndarray,
    efficiency: np.ndarray, p: np.ndarray, out: np.ndarray,
) -> None:
    """dx/dt of the rigid body with motors, written into ``out`` (no allocation).

    Scalar code on purpose: this runs four times per physics step.
    """
    mass = p[P_MASS]
    w, qx, qy, qz = x[I_QUAT], x[I_QUAT + 1], x[I_QUAT + 2], x[I_QUAT + 3]
    wx, wy, wz = x[I_RATE], x[I_RATE + 1], x[I_RATE + 2]
    s = (efficiency[0] * x[I_ROTOR] ** 2, efficiency[1] * x[I_ROTOR + 1] ** 2,
         efficiency[2] * x[I_ROTOR + 2] ** 2, efficiency[3] * x[I_ROTOR + 3] ** 2)
    thrust, tau_x, tau_y, tau_z = _wrench(s, p[P_KF], p[P_KM], p[P_ARM])
    # third column of R(q): the body z axis in the world frame
    zx = 2.0 * (qx * qz + w * qy)
    zy = 2.0 * (qy * qz - w * qx)
    zz = 1.0 - 2.0 * (qx * qx + qy * qy)
    vx = x[I_VEL] - wind_enu_m_s[0]
    vy = x[I_VEL + 1] - wind_enu_m_s[1]
    vz = x[I_VEL + 2] - wind_enu_m_s[2]
    drag = p[P_KDV] + p[P_KDV2] * math.sqrt(vx * vx + vy * vy + vz * vz)
    out[I_POS] = x[I_VEL]
    out[I_POS + 1] = x[I_VEL + 1]
    out[I_POS + 2] = x[I_VEL + 2]
    out[I_VEL] = (zx * thrust - drag * vx) / mass
    out[I_VEL + 1] = (zy * thrust - drag * vy) / mass
    out[I_VEL + 2] = (zz * thrust - drag * vz) / mass - p[P_G]
    # q̇ = ½ q ⊗ [0, ω]
    out[I_QUAT] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[I_QUAT + 1] = 0.5 * (w * wx + qy * wz - qz * wy)
    out[I_QUAT + 2] = 0.5 * (w * wy - qx * wz + qz * wx)
    out[I_QUAT + 3] = 0.5 * (w * wz + qx * wy - qy * wx)
    # J ω̇ = τ − ω × J ω − k_ω ω
    jx, jy, jz = p[P_JXX], p[P_JYY], p[P_JZZ]
    kw = p[P_KDW]
    out[I_RATE] = (tau_x - (wy * jz * wz - wz * jy * wy) - kw * wx) / jx
    out[I_RATE + 1] = (tau_y - (wz * jx * wx - wx * jz * wz) - kw * wy) / jy
    out[I_RATE + 2] = (tau_z - (wx * jy * wy - wy * jx * wx) - kw * wz) / jz
    inv_tau = 1.0 / p[P_TAU]
    for i in range(4):
        cmd = min(max(rotor_cmd_rad_s[i], 0.0), p[P_ROT_MAX])
        out[I_ROTOR + i] = (cmd - x[I_ROTOR + i]) * inv_tau


@_jit
def state_derivative(
    x: np.ndarray, rotor_cmd_rad_s: np.ndarray, wind_enu_m_s: np.ndarray,
    efficiency: np.ndarray, p: np.ndarray,
) -> np.ndarray:
    """dx/dt of the rigid body with motors, for rotor commands held constant."""
    out = np.empty(STATE_LEN)
    derivative_into(x, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, out)
    return out


@_jit
def rk4_step_into(
    x: np.ndarray, rotor_cmd_rad_s: np.ndarray, wind_enu_m_s: np.ndarray,
    efficiency: np.ndarray, p: np.ndarray, dt_s: float, work: np.ndarray,
) -> None:
    """One classical Runge-Kutta step of x in place; ``work`` is a (5, STATE_LEN) scratch.

    The rotor commands are held over the step (zero-order hold, as an ESC sees them);
    the quaternion is renormalised afterwards.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    n = x.shape[0]
    derivative_into(x, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, k1)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt_s * k1[i]
    derivative_into(tmp, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, k2)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt_s * k2[i]
    derivative_into(tmp, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, k3)
    for i in range(n):
        tmp[i] = x[i] + dt_s * k3[i]
    derivative_into(tmp, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, k4)
    for i in range(n):
        x[i] += (dt_s / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    norm = math.sqrt(x[I_QUAT] ** 2 + x[I_QUAT + 1] ** 2 + x[I_QUAT + 2] ** 2 +
                     x[I_QUAT + 3] ** 2)
    for i in range(4):
        x[I_QUAT + i] /= norm


@_jit
def rk4_step(
    x: np.ndarray, rotor_cmd_rad_s: np.ndarray, wind_enu_m_s: np.ndarray,
    efficiency: np.ndarray, p: np.ndarray, dt_s: float,
) -> np.ndarray:
    """One RK4 step: the next state (a new array)."""
    out = x.copy()
    rk4_step_into(out, rotor_cmd_rad_s, wind_enu_m_s, efficiency, p, dt_s,
                  np.empty((5, STATE_LEN)))
    return out


@_jit
def apply_ground_contact(x: np.ndarray, ground_z_m: float) -> bool:
    """Keep the vehicle on or above the ground; True while it rests on it.

    The landing gear is rigid and does not bounce: at contact the vehicle stops sinking,
    skids to rest (friction) and stands level, keeping its heading. It lifts off by
    itself as soon as thrust exceeds weight, because nothing then pulls it below.
    """
    if x[I_POS + 2] > ground_z_m:
        return False
    x[I_POS + 2] = ground_z_m
    x[I_VEL] = 0.0
    x[I_VEL + 1] = 0.0
    x[I_VEL + 2] = max(x[I_VEL + 2], 0.0)
    w, qx, qy, qz = x[I_QUAT], x[I_QUAT + 1], x[I_QUAT + 2], x[I_QUAT + 3]
    yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    x[I_QUAT] = math.cos(0.5 * yaw)
    x[I_QUAT + 1] = 0.0
    x[I_QUAT + 2] = 0.0
    x[I_QUAT + 3] = math.sin(0.5 * yaw)
    x[I_RATE:I_RATE + 3] = 0.0
    return True
