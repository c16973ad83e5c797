"""Thrust and attitude setpoint from the outer loop's commanded acceleration u.

Translational dynamics in world ENU (z up): xi_ddot = (T/m) R e3 - g e3. The paper writes
u = [0, 0, g] - (T/m) R[:, 3], a sign slip for a z-up frame; solving the dynamics above
for a commanded xi_ddot = u gives the specific thrust f = u + g e3, so

    T = m |f|,   body z_b = f / |f|   (FLU body: thrust along +z_b).

The rotation about z_b is fixed by the desired yaw psi (ENU: counter-clockwise from
East) with PX4's construction, ``missions.frames.rotation_from_thrust_axis_and_yaw``
(shared with the SITL's position controller): its Z-Y-X Euler yaw (the yaw MAVLink's
ATTITUDE reports and PX4 tracks) is exactly psi. The Mellinger-Kumar variant (y_b =
z_b x x_c, x_c = [cos psi, sin psi, 0]) has the same z_b and thrust but makes the
Z-X-Y yaw exact instead, so its Z-Y-X yaw drifts from psi by a term of second order in
the tilt.

Thrust for SET_ATTITUDE_TARGET is normalised (0..1): ``normalized_thrust`` maps
T = m g to the autopilot's hover thrust (PX4 parameter MPC_THR_HOVER) and scales
linearly. The SITL maps normalised thrust linearly to total thrust, so this is exact
there; on a real vehicle the map is only approximately linear and hover_thrust should be
PX4's own hover-thrust estimate (MPC_THR_HOVER, or the hover thrust estimator's value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from missions.fast_init import fast_frozen_init
from missions.frames import (
    STANDARD_GRAVITY_M_S2,
    quat_to_euler_scalars,
    quat_to_rotmat,
    rotmat_to_quat_scalars,
    thrust_axis_yaw_xy_scalars,
)

_E3 = np.array([0.0, 0.0, 1.0])
# Below this specific thrust (m/s^2) the thrust direction is meaningless: keep level.
_MIN_SPECIFIC_THRUST = 1e-9


@fast_frozen_init  # (made on every control step: missions.fast_init)
@dataclass(frozen=True, eq=False)
class AttitudeSetpoint:
    """Total thrust and attitude (FLU body -> ENU world) for the inner loop."""

    thrust_n: float
    q_wxyz: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float  # Z-Y-X Euler yaw of q_wxyz; equals the requested yaw (wrapped)


def _check_mass_g(mass_kg: float, g: float) -> None:
    if not (math.isfinite(mass_kg) and mass_kg > 0.0):
        raise ValueError(f"mass_kg must be finite and > 0, got {mass_kg}")
    if not (math.isfinite(g) and g > 0.0):
        raise ValueError(f"g must be finite and > 0, got {g}")


def thrust_and_attitude(
    u_m_s2: ArrayLike, yaw_rad: float, *, mass_kg: float, g: float = STANDARD_GRAVITY_M_S2
) -> AttitudeSetpoint:
    """Thrust and attitude that produce the acceleration u (world ENU) at yaw yaw_rad.

    Saturate u first (``control_law.saturate_acceleration``): this function inverts the
    dynamics for any u, including ones that need the vehicle tilted past 90 degrees.
    A specific thrust of (almost) zero gives zero thrust and a level attitude.
    """
    _check_mass_g(mass_kg, g)
    u = np.asarray(u_m_s2, dtype=float)
    if u.shape != (3,):
        raise ValueError(f"u_m_s2 must be 3 finite values and yaw finite, got {u}, {yaw_rad}")
    ux, uy, uz = u.tolist()
    if not (math.isfinite(ux) and math.isfinite(uy) and math.isfinite(uz) and
            math.isfinite(yaw_rad)):
        raise ValueError(f"u_m_s2 must be 3 finite values and yaw finite, got {u}, {yaw_rad}")
    f_norm, q_floats, roll, pitch, yaw = thrust_attitude_floats(ux, uy, uz, yaw_rad, g)
    return AttitudeSetpoint(
        thrust_n=mass_kg * f_norm, q_wxyz=np.array(q_floats), roll_rad=roll, pitch_rad=pitch,
        yaw_rad=yaw,
    )


def thrust_attitude_floats(
    ux: float, uy: float, uz: float, yaw_rad: float, g: float,
) -> tuple[float, tuple[float, float, float, float], float, float, float]:
    """``thrust_and_attitude`` on finite floats: (|f|, q_wxyz, roll, pitch, yaw), |f| the
    specific thrust (m/s^2). On Python floats (one setpoint per control step: numpy's
    small arrays cost more than the arithmetic), the operations of u + g e3 and f / |f|."""
    f0, f1, f2 = ux + 0.0, uy + 0.0, uz + g  # (+ 0.0: as numpy's, -0.0 becomes 0.0)
    f_norm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)  # (np.linalg.norm's BLAS may differ by
    # an ulp; numba compiles this function too, without BLAS)
    if f_norm < _MIN_SPECIFIC_THRUST:
        z0, z1, z2 = 0.0, 0.0, 1.0
        f_norm = 0.0
    else:
        z0, z1, z2 = f0 / f_norm, f1 / f_norm, f2 / f_norm
    # rotmat_to_quat(rotation_from_thrust_axis_and_yaw(z_b, yaw_rad)), same arithmetic.
    x_b, y_b = thrust_axis_yaw_xy_scalars(z0, z1, z2, yaw_rad)
    q_floats = rotmat_to_quat_scalars(x_b[0], y_b[0], z0, x_b[1], y_b[1], z1,
                                      x_b[2], y_b[2], z2)
    roll, pitch, yaw = quat_to_euler_scalars(*q_floats)
    return f_norm, q_floats, roll, pitch, yaw


def acceleration_from_attitude(
    thrust_n: float, q_wxyz: ArrayLike, *, mass_kg: float, g: float = STANDARD_GRAVITY_M_S2
) -> np.ndarray:
    """xi_ddot = (T/m) R(q) e3 - g e3 (world ENU), the inverse of thrust_and_attitude."""
    _check_mass_g(mass_kg, g)
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or not math.isfinite(thrust_n):
        raise ValueError(f"thrust_n and q_wxyz (4 values) must be finite, got {thrust_n}, {q}")
    q = q / float(np.linalg.norm(q))
    return thrust_n / mass_kg * quat_to_rotmat(q)[:, 2] - g * _E3


def normalized_thrust(
    thrust_n: float, *, mass_kg: float, hover_thrust: float, g: float = STANDARD_GRAVITY_M_S2
) -> float:
    """SET_ATTITUDE_TARGET thrust: hover_thrust T / (m g), clipped to [0, 1].

    hover_thrust is the normalised thrust that holds the vehicle in hover (PX4:
    MPC_THR_HOVER); see the module docstring for when the linear map is exact.
    """
    _check_mass_g(mass_kg, g)
    if not (0.0 < hover_thrust <= 1.0):
        raise ValueError(f"hover_thrust must be in (0, 1], got {hover_thrust}")
    if not math.isfinite(thrust_n):
        raise ValueError(f"thrust_n must be finite, got {thrust_n}")
    return min(max(hover_thrust * thrust_n / (mass_kg * g), 0.0), 1.0)
