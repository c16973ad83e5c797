"""Ground truth from a real autopilot's simulator, in the autopilot's own local frame.

PX4 SIH: HIL_STATE_QUATERNION, which current PX4 fills from the simulator's
``vehicle_*_groundtruth`` topics (time_usec left 0). ArduPilot SITL: SIM_STATE (lat_int /
lon_int in 1e-7 deg; the float lat/lon fields are too coarse). Neither carries a usable
timestamp, so each truth sample is tagged with the newest ``time_boot_ms`` the same link
carried before it (telemetry at 50 Hz: +-20 ms of vehicle time).

Positions are projected about the estimator's origin (GPS_GLOBAL_ORIGIN) the way each
autopilot projects its own local frame, so that truth and the companion's reference
(which lives in LOCAL_POSITION_NED's frame) compare to the millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PX4_EARTH_RADIUS_M = 6371000.0  # PX4 MapProjection (azimuthal equidistant on a sphere)
ARDUPILOT_SCALING_M_PER_E7 = 0.011131884502145034  # ArduPilot LOCATION_SCALING_FACTOR


def px4_geodetic_to_ned(lat_deg, lon_deg, alt_m, origin) -> np.ndarray:
    """NED (m) about origin (lat, lon, alt AMSL), as PX4's MapProjection projects."""
    lat0, lon0, alt0 = (math.radians(origin[0]), math.radians(origin[1]), origin[2])
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    dlon = np.radians(np.asarray(lon_deg, dtype=float)) - lon0
    cos_c = np.clip(math.sin(lat0) * np.sin(lat) + math.cos(lat0) * np.cos(lat) * np.cos(dlon),
                    -1.0, 1.0)
    c = np.arccos(cos_c)
    k = np.where(c > 1e-12, c / np.sin(np.maximum(c, 1e-12)), 1.0)
    north = k * (math.cos(lat0) * np.sin(lat) - math.sin(lat0) * np.cos(lat) * np.cos(dlon))
    east = k * np.cos(lat) * np.sin(dlon)
    return np.column_stack([north * PX4_EARTH_RADIUS_M, east * PX4_EARTH_RADIUS_M,
                            -(np.asarray(alt_m, dtype=float) - alt0)])


def ardupilot_geodetic_to_ned(lat_deg, lon_deg, alt_m, origin) -> np.ndarray:
    """NED (m) about origin, as ArduPilot's Location::get_distance_NE (flat earth)."""
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    scale = np.cos(np.radians(0.5 * (lat + origin[0])))
    north = (lat - origin[0]) * 1e7 * ARDUPILOT_SCALING_M_PER_E7
    east = (lon - origin[1]) * 1e7 * ARDUPILOT_SCALING_M_PER_E7 * scale
    return np.column_stack([north, east, -(np.asarray(alt_m, dtype=float) - origin[2])])


def tilt_deg(q_wxyz: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and the vertical (any right-handed frame pair)."""
    q = np.atleast_2d(q_wxyz)
    x, y = q[:, 1], q[:, 2]
    return np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0)))


@dataclass
class Truth:
    """True state samples, ENU in the estimator's local frame, tagged with vehicle time."""

    time_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    tilt_deg: np.ndarray

    def window(self, t0_s: float, t1_s: float) -> Truth:
        m = (self.time_s >= t0_s) & (self.time_s <= t1_s)
        return Truth(self.time_s[m], self.pos_enu_m[m], self.vel_enu_m_s[m], self.tilt_deg[m])

    def write_csv(self, path) -> None:
        """time_s, true_x/y/z, true_vx/vy/vz (ENU), true_tilt_deg: a run's evidence."""
        table = np.column_stack([self.time_s, self.pos_enu_m, self.vel_enu_m_s, self.tilt_deg])
        np.savetxt(path, table, delimiter=",", fmt="%.4f", comments="",
                   header="time_s,true_x,true_y,true_z,true_vx,true_vy,true_vz,true_tilt_deg")

    def pos_at(self, t_s: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t_s, self.time_s, self.pos_enu_m[:, i])
                                for i in range(3)])


def _ned_to_enu(v: np.ndarray) -> np.ndarray:
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])


def truth_from_log(messages, *, system_id: int, autopilot: str) -> Truth:
    """Truth from a peer's received messages (in arrival order) of one autopilot.

    ``messages``: iterable of pymavlink messages. ``autopilot``: "PX4" or "ArduPilot".
    Raises ValueError when there is no origin or no truth sample.
    """
    origin = None
    time_boot_s = None
    rows: list[tuple] = []
    kind = "HIL_STATE_QUATERNION" if autopilot == "PX4" else "SIM_STATE"
    for msg in messages:
        if msg.get_srcSystem() != system_id:
            continue
        name = msg.get_type()
        if name == "GPS_GLOBAL_ORIGIN":
            origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif name == kind and time_boot_s is not None:
            if autopilot == "PX4":
                rows.append((time_boot_s, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                             msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2,
                             *msg.attitude_quaternion))
            else:
                rows.append((time_boot_s, msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt,
                             msg.vn, msg.ve, msg.vd, msg.q1, msg.q2, msg.q3, msg.q4))
        elif hasattr(msg, "time_boot_ms") and msg.get_srcComponent() == 1:
            time_boot_s = msg.time_boot_ms * 1e-3
    if origin is None:
        raise ValueError("no GPS_GLOBAL_ORIGIN received")
    if not rows:
        raise ValueError(f"no {kind} received")
    a = np.array(rows, dtype=float)
    project = px4_geodetic_to_ned if autopilot == "PX4" else ardupilot_geodetic_to_ned
    ned = project(a[:, 1], a[:, 2], a[:, 3], origin)
    return Truth(a[:, 0], _ned_to_enu(ned), _ned_to_enu(a[:, 4:7]), tilt_deg(a[:, 7:11]))
