"""Frames, rotations and geodesy: the one place where conventions are converted.

Conventions used everywhere in this project:

- World frame ENU (the paper's frame): x East, y North, z Up; gravity is [0, 0, -g].
- Body frame FLU: x Forward, y Left, z Up (the paper's thrust is +z body).
- MAVLink uses NED for local positions and FRD for body axes. Conversions to and from
  MAVLink happen only through the functions of this module.
- Quaternions are numpy arrays [w, x, y, z] (Hamilton convention) that rotate a
  body vector into the world frame: v_world = R(q) @ v_body.

The quaternion helpers avoid Python objects and keyword arguments so that the SITL
can compile them with numba unchanged (``numba.njit(quat_multiply)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

#: Standard gravity (m/s²), used by the vehicle model and every controller alike.
STANDARD_GRAVITY_M_S2 = 9.80665

# ENU <-> NED is a symmetric permutation with a sign: n = y, e = x, d = -z.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# FLU <-> FRD: x stays, y and z flip.
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


# --- quaternion algebra (numba-compatible) -------------------------------------------


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of two [w, x, y, z] quaternions."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse rotation of a unit quaternion."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R (3x3) with v_world = R @ v_body, for a unit quaternion."""
    if isinstance(q, np.ndarray) and q.dtype == np.float64:
        w, x, y, z = q.tolist()  # float arithmetic: several times cheaper than on elements
    else:
        w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ], dtype=float)


def rotmat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] (w >= 0) of a rotation matrix (Shepperd's method)."""
    return np.array(rotmat_to_quat_scalars(*np.asarray(r, dtype=float).ravel().tolist()))


def rotmat_to_quat_scalars(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
    r20: float, r21: float, r22: float,
) -> tuple[float, float, float, float]:
    """``rotmat_to_quat`` on the nine entries (row-major) as Python floats: scalar
    arithmetic on floats is several times cheaper than on numpy elements."""
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(w ** 2 + x ** 2 + y ** 2 + z ** 2)
    return w / norm, x / norm, y / norm, z / norm


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of intrinsic Z-Y-X (yaw, then pitch, then roll) Euler angles."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    out = np.empty(4)
    out[0] = cr * cp * cy + sr * sp * sy
    out[1] = sr * cp * cy - cr * sp * sy
    out[2] = cr * sp * cy + sr * cp * sy
    out[3] = cr * cp * sy - sr * sp * cy
    return out


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (roll_rad, pitch_rad, yaw_rad) of a unit quaternion."""
    return quat_to_euler_scalars(q[0], q[1], q[2], q[3])


def quat_to_euler_scalars(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``quat_to_euler`` on the four components."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = 2.0 * (w * y - z * x)
    pitch = math.asin(min(1.0, max(-1.0, sin_pitch)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Quaternion rotating by angle_rad about a (not necessarily unit) axis."""
    norm = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    out = np.zeros(4)
    out[0] = 1.0
    if norm < 1e-12:
        return out
    s = math.sin(0.5 * angle_rad) / norm
    out[0] = math.cos(0.5 * angle_rad)
    out[1] = axis[0] * s
    out[2] = axis[1] * s
    out[3] = axis[2] * s
    return out


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is ~50x slower on tiny arrays)."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def rotation_from_thrust_axis_and_yaw(z_b: np.ndarray, yaw_rad: float) -> np.ndarray:
    """R = [x_b y_b z_b] whose body z is the unit vector z_b and whose Z-Y-X yaw is yaw_rad.

    The attitude setpoint of a multirotor: thrust along body z, heading free. PX4's
    construction (``bodyzToAttitude``): with y_c = [-sin ψ, cos ψ, 0], x_b = y_c × z_b
    normalised and y_b = z_b × x_b, so x_b is orthogonal to y_c and the Z-Y-X yaw (the
    one MAVLink's ATTITUDE reports) is exactly ψ at any tilt. Inverted, the nose stays
    at ψ, as PX4 keeps it.
    """
    z0, z1, z2 = np.asarray(z_b, dtype=float).tolist()
    x_b, y_b = thrust_axis_yaw_xy_scalars(z0, z1, z2, yaw_rad)
    return np.array([[x_b[0], y_b[0], z0], [x_b[1], y_b[1], z1], [x_b[2], y_b[2], z2]])


Vec3 = tuple[float, float, float]


def thrust_axis_yaw_xy_scalars(z0: float, z1: float, z2: float,
                               yaw_rad: float) -> tuple[Vec3, Vec3]:
    """Body x and y axes of ``rotation_from_thrust_axis_and_yaw`` for a unit body z,
    on Python floats (the companion computes one attitude setpoint per control step)."""
    yc0, yc1, yc2 = -math.sin(yaw_rad), math.cos(yaw_rad), 0.0
    # x_b = y_c × z_b (cross3's arithmetic)
    x0, x1, x2 = yc1 * z2 - yc2 * z1, yc2 * z0 - yc0 * z2, yc0 * z1 - yc1 * z0
    norm = math.sqrt(x0 ** 2 + x1 ** 2 + x2 ** 2)
    if norm < 1e-9:
        # z_b along ±y_c (a 90 degree roll): yaw is undefined, keep x_b along x_c.
        xc0, xc1, xc2 = math.cos(yaw_rad), math.sin(yaw_rad), 0.0
        dot = xc0 * z0 + xc1 * z1 + xc2 * z2
        x0, x1, x2 = xc0 - dot * z0, xc1 - dot * z1, xc2 - dot * z2
        norm = math.sqrt(x0 ** 2 + x1 ** 2 + x2 ** 2)
    x0, x1, x2 = x0 / norm, x1 / norm, x2 / norm
    if z2 < 0.0:
        x0, x1, x2 = -x0, -x1, -x2
    # y_b = z_b × x_b
    y_b = (z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0)
    return (x0, x1, x2), y_b


def quat_from_thrust_axis_and_yaw(z_axis: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Quaternion of ``rotation_from_thrust_axis_and_yaw`` for any non-zero thrust axis."""
    z = np.asarray(z_axis, dtype=float)
    norm = math.sqrt(z[0] ** 2 + z[1] ** 2 + z[2] ** 2)
    z_b = np.array([0.0, 0.0, 1.0]) if norm < 1e-9 else z / norm
    return rotmat_to_quat(rotation_from_thrust_axis_and_yaw(z_b, yaw_rad))


# --- ENU/FLU (inside) <-> NED/FRD (MAVLink) -------------------------------------------


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """Vector (or N x 3 array) from world ENU to local NED."""
    v = np.asarray(v_enu, dtype=float)
    return v[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """Vector (or N x 3 array) from local NED to world ENU (the same permutation)."""
    return enu_to_ned(v_ned)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body vector from FLU to FRD (also the inverse)."""
    v = np.asarray(v_flu, dtype=float)
    return v * np.array([1.0, -1.0, -1.0])


frd_to_flu = flu_to_frd


def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude as MAVLink wants it (FRD body to NED world) from ours (FLU to ENU)."""
    r = ENU_TO_NED @ quat_to_rotmat(np.asarray(q_enu_flu, dtype=float)) @ FLU_TO_FRD
    return rotmat_to_quat(r)


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude from MAVLink (FRD body to NED world) to ours (FLU body to ENU world)."""
    r = ENU_TO_NED @ quat_to_rotmat(np.asarray(q_ned_frd, dtype=float)) @ FLU_TO_FRD
    return rotmat_to_quat(r)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading: ENU yaw is counter-clockwise from East, NED yaw clockwise from North."""
    return wrap_pi(0.5 * math.pi - yaw_enu_rad)


yaw_ned_to_enu = yaw_enu_to_ned


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# --- geodesy --------------------------------------------------------------------------


@dataclass(frozen=True)
class GeodeticOrigin:
    """WGS84 position of the world frame's origin (ENU (0, 0, 0))."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level (WGS84 ellipsoid height, as PX4's SITL)

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0) or not (-180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")
        if not all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.alt_m)):
            raise ValueError("origin must be finite")

    @classmethod
    def parse(cls, text: str) -> GeodeticOrigin:
        """From 'lat,lon,alt' (degrees, degrees, metres)."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ValueError(f"expected lat,lon,alt, got {text!r}")
        return cls(*(float(p) for p in parts))

    def enu_to_geodetic(self, enu_m: np.ndarray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of a world ENU position."""
        lat, lon, alt = pymap3d.enu2geodetic(
            float(enu_m[0]), float(enu_m[1]), float(enu_m[2]),
            self.lat_deg, self.lon_deg, self.alt_m,
        )
        return float(lat), float(lon), float(alt)

    def geodetic_to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """World ENU position (m) of a WGS84 position."""
        e, n, u = pymap3d.geodetic2enu(
            lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg, self.alt_m
        )
        return np.array([float(e), float(n), float(u)])


#: PX4's SITL default home (Zurich); used when no --home is given.
DEFAULT_ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)


def local_origin_from_home(home_lat_deg: float, home_lon_deg: float, home_alt_m: float,
                           home_enu_m: np.ndarray) -> GeodeticOrigin:
    """The geodetic origin of an autopilot's local frame, from HOME_POSITION: home's
    WGS84 position and home in the local frame (ENU, from its x, y, z)."""
    home_geo = GeodeticOrigin(home_lat_deg, home_lon_deg, home_alt_m)
    lat, lon, alt = home_geo.enu_to_geodetic(-np.asarray(home_enu_m, dtype=float))
    return GeodeticOrigin(lat, lon, alt)
