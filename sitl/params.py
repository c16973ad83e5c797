"""Every parameter of the SITL vehicle, declared once: name, default, unit, range, meaning.

Names follow PX4 where PX4 has the parameter (so that QGroundControl, MAVSDK and
scripts written for PX4 find them); vehicle-model parameters use the ``SIH_`` prefix of
PX4's simulator-in-hardware and disturbances ``SIM_``. Defaults are lab scale: the
paper's 1.5 kg quadrotor flying at 0.2 m/s under a 0.5 m/s axis limit.

The set is fixed and indexed in declaration order, which is what the MAVLink parameter
protocol needs (PARAM_VALUE carries index and count).

Rules beyond each parameter's range (PX4's, where PX4 has the parameter and its range
fits a lab-scale vehicle): ``Change`` says when a parameter may change (the vehicle
model and the hover thrust only while disarmed; speed, acceleration, tilt and rate
limits may be lowered in flight but raised only while disarmed), and ``cross_check``
holds the relations between parameters (hover thrust within [MPC_THR_MIN, MPC_THR_MAX],
auto speeds within their limits, a vehicle that can hover and does not lift off at
idle). A value that breaks a rule is refused and nothing changes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from missions.route import DEFAULT_SPEEDS, DEFAULT_TAKEOFF_ALT_M, TAKEOFF_ALT_RANGE_M


class ParamType(Enum):
    FLOAT = "float"
    INT = "int"


class Change(Enum):
    """When a PARAM_SET may change a parameter (start-up files and --param: always)."""

    ANY = "any"
    DISARMED = "disarmed"  # the airframe itself, or what PX4 only reads before take-off
    LOWER_IN_FLIGHT = "lower in flight"  # a limit: tightened any time, raised only disarmed


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter."""

    name: str
    default: float
    unit: str
    min: float
    max: float
    description: str
    type: ParamType = ParamType.FLOAT
    change: Change = Change.ANY

    def check(self, value: float) -> float:
        """The value coerced to this parameter's type, or ValueError saying why not."""
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: value must be finite, got {value}")
        if self.type is ParamType.INT:
            if value != int(value):
                raise ValueError(f"{self.name}: integer parameter, got {value}")
            value = int(value)
        if not (self.min <= value <= self.max):
            raise ValueError(
                f"{self.name}: {value} outside [{self.min:g}, {self.max:g}] {self.unit}".rstrip()
            )
        return value


    def change_refusal(self, old: float, new: float, *, armed: bool) -> str | None:
        """Why a PARAM_SET from old to new is refused now (None: it may change)."""
        if not armed or new == old:
            return None
        if self.change is Change.DISARMED:
            return f"{self.name} only changes while disarmed"
        if self.change is Change.LOWER_IN_FLIGHT and new > old:
            return f"{self.name} only rises while disarmed"
        return None


_DISARMED, _LOWER = Change.DISARMED, Change.LOWER_IN_FLIGHT


def _f(name: str, default: float, unit: str, lo: float, hi: float, text: str, *,
       change: Change = Change.ANY) -> ParamSpec:
    return ParamSpec(name, default, unit, lo, hi, text, change=change)


def _i(name: str, default: int, lo: int, hi: int, text: str, *,
       change: Change = Change.ANY) -> ParamSpec:
    return ParamSpec(name, default, "", lo, hi, text, ParamType.INT, change=change)


# kF, kM ("tuned" in the paper's Table 1): a 1.5 kg quadrotor on 0.1 m arms swings
# roughly 7-8 inch propellers. With kF = 8.5e-6 N s^2 the hover rotor speed is
# sqrt(m g / (4 kF)) = 658 rad/s (6280 rpm) and full speed 1100 rad/s gives a
# thrust-to-weight ratio of 2.8. kM / kF = 0.016 m is typical of such propellers.
PARAMS: tuple[ParamSpec, ...] = (
    # --- vehicle model (paper, Table 1) ---
    _f("SIH_MASS", 1.5, "kg", 0.1, 20.0, "Total mass", change=_DISARMED),
    _f("SIH_ARM_L", 0.1, "m", 0.02, 2.0, "Distance from centre of mass to each rotor axis",
       change=_DISARMED),
    _f("SIH_IXX", 0.03, "kg m^2", 1e-4, 10.0, "Inertia about body x", change=_DISARMED),
    _f("SIH_IYY", 0.03, "kg m^2", 1e-4, 10.0, "Inertia about body y", change=_DISARMED),
    _f("SIH_IZZ", 0.05, "kg m^2", 1e-4, 10.0, "Inertia about body z", change=_DISARMED),
    _f("SIH_KF", 8.5e-6, "N s^2/rad^2", 1e-8, 1e-3, "Rotor thrust coefficient kF",
       change=_DISARMED),
    _f("SIH_KM", 1.36e-7, "N m s^2/rad^2", 1e-10, 1e-4, "Rotor drag-torque coefficient kM",
       change=_DISARMED),
    _f("SIH_MOT_TAU", 0.02, "s", 0.001, 0.5, "Motor first-order time constant", change=_DISARMED),
    _f("SIH_ROT_MIN", 100.0, "rad/s", 0.0, 1000.0, "Rotor speed at idle while armed",
       change=_DISARMED),
    _f("SIH_ROT_MAX", 1100.0, "rad/s", 100.0, 10000.0, "Maximum rotor speed", change=_DISARMED),
    _f("SIH_KDV", 0.05, "N s/m", 0.0, 10.0, "Linear translational drag", change=_DISARMED),
    _f("SIH_KDV2", 0.02, "N s^2/m^2", 0.0, 10.0, "Quadratic translational drag", change=_DISARMED),
    _f("SIH_KDW", 0.002, "N m s/rad", 0.0, 1.0, "Rotational drag", change=_DISARMED),
    # --- disturbances (all off by default) ---
    _f("SIM_WIND_E", 0.0, "m/s", -30.0, 30.0, "Constant wind towards East"),
    _f("SIM_WIND_N", 0.0, "m/s", -30.0, 30.0, "Constant wind towards North"),
    _f("SIM_WIND_U", 0.0, "m/s", -10.0, 10.0, "Constant wind upwards"),
    _f("SIM_GUST_STD", 0.0, "m/s", 0.0, 10.0, "Dryden gust intensity (standard deviation)"),
    _f("SIM_GUST_L", 5.0, "m", 0.5, 500.0, "Dryden gust scale length"),
    _f("SIM_GUST_V", 1.0, "m/s", 0.1, 30.0, "Speed of the turbulence field past the vehicle"),
    _f("SIM_GPS_NOISE", 0.0, "m", 0.0, 5.0, "Position noise std (white part)"),
    _f("SIM_GPS_DRIFT", 0.0, "m", 0.0, 5.0, "Position noise std (slow Gauss-Markov part, 10 s)"),
    _f("SIM_VEL_NOISE", 0.0, "m/s", 0.0, 2.0, "Velocity noise std"),
    _f("SIM_ATT_NOISE", 0.0, "rad", 0.0, 0.2, "Attitude noise std per axis"),
    _f("SIM_EKF_POS_STD", 0.0, "m", 0.0, 5.0,
       "Estimator horizontal position error std per axis (smooth Gauss-Markov, as an EKF)"),
    _f("SIM_EKF_HGT_STD", 0.0, "m", 0.0, 5.0, "Estimator height error std"),
    _f("SIM_EKF_VEL_STD", 0.0, "m/s", 0.0, 2.0,
       "Estimator horizontal velocity error std per axis (smooth Gauss-Markov)"),
    _f("SIM_EKF_VZ_STD", 0.0, "m/s", 0.0, 2.0, "Estimator vertical velocity error std"),
    _f("SIM_EKF_POS_TAU", 3.5, "s", 0.05, 600.0,
       "Correlation time of the horizontal position error"),
    _f("SIM_EKF_VEL_TAU", 3.0, "s", 0.05, 600.0,
       "Correlation time of the horizontal velocity error"),
    _f("SIM_EKF_Z_TAU", 1.5, "s", 0.05, 600.0,
       "Correlation time of the height and vertical velocity errors"),
    _f("SIM_EKF_POS_SMTH", 0.9, "s", 0.01, 60.0,
       "Smoothing time of the position errors (how fast they may change)"),
    _f("SIM_EKF_VEL_SMTH", 0.5, "s", 0.01, 60.0,
       "Smoothing time of the velocity errors"),
    _f("SIM_EKF_GND_VZ", 0.0, "m/s", 0.0, 1.0,
       "Estimated height drifting up at this rate while the vehicle sits on the ground "
       "with its rotors at half its weight or more (PX4 SIH's EKF2 before a lift-off)"),
    _f("SIM_RNG_MAX", 0.0, "m", 0.0, 100.0,
       "Downward rangefinder's range (DISTANCE_SENSOR when asked for: the true distance "
       "to the ground along the body's down axis, 1 cm steps); 0 = no rangefinder. PX4 "
       "SIH's is SIH_DISTSNSR_MAX (100 m there)"),
    _i("SIM_MOT_FAIL", 0, 0, 4, "Motor with reduced efficiency (1-4, 0 = none)"),
    _i("SIM_HEALTH_FAIL", 0, 0, 0xFFFFFF,
       "SYS_STATUS sensor bits reported unhealthy (MAV_SYS_STATUS_SENSOR_*: 4 magnetometer, "
       "8 barometer, 32 GPS), as PX4 SIH did under load; the estimate itself is unchanged"),
    _i("SIM_GPS_FIX", 3, 0, 8,
       "GNSS fix type GPS_RAW_INT reports (GPS_FIX_TYPE: 3 3D, 5 RTK float, 6 RTK fixed), "
       "e.g. an RTK fix lost in flight; the estimate itself is unchanged"),
    _f("SIM_MOT_EFF", 1.0, "", 0.0, 1.0, "Thrust efficiency of the failing motor"),
    # A sphere around the centre of mass through the rotor tips: 0.1 m arm (SIH_ARM_L) +
    # 0.1 m radius of an 8-inch propeller. Touching a conductor, pylon or object is a crash.
    _f("SIM_COL_RADIUS", 0.2, "m", 0.0, 2.0,
       "Collision radius of the vehicle around its centre of mass (0 = no collisions)",
       change=_DISARMED),
    _i("SIM_SEED", 1, 0, 2**31 - 1, "Seed of every random disturbance"),
    _f("SIM_BAT_TIME", 1200.0, "s", 10.0, 36000.0, "Battery endurance at hover thrust"),
    # The camera's gimbal: pitch only (deg, -90 straight down, its rest; 0 the horizon).
    _f("SIM_CAM_PTCH_MIN", -90.0, "deg", -90.0, 30.0, "Camera gimbal: lowest pitch"),
    _f("SIM_CAM_PTCH_MAX", 0.0, "deg", -90.0, 30.0, "Camera gimbal: highest pitch"),
    # --- attitude loop (paper, section 4.2) ---
    _f("MC_ATT_BETA1", 7.58, "1/s", 0.1, 50.0, "Attitude angle gain beta1 (rate sp per rad)"),
    _f("MC_ATT_BETA2", 3.24, "", 0.1, 50.0, "Rate-loop to angle-loop bandwidth ratio beta2"),
    _f("MC_RATE_I", 0.0, "1/s^2", 0.0, 100.0, "Body-rate integral gain (0 = paper's law)"),
    _f("MC_RATE_MAX", 220.0, "deg/s", 10.0, 1000.0, "Body-rate setpoint limit (roll, pitch)",
       change=_LOWER),
    _f("MC_YAWRATE_MAX", 90.0, "deg/s", 5.0, 1000.0, "Yaw-rate setpoint limit", change=_LOWER),
    _f("MC_YAW_ACC_MAX", 2.5, "rad/s^2", 0.1, 100.0, "Yaw acceleration assumed when braking"),
    # --- position controller (PX4 names and structure) ---
    _f("MPC_XY_P", 0.95, "1/s", 0.0, 5.0, "Horizontal position gain"),
    _f("MPC_Z_P", 1.0, "1/s", 0.0, 5.0, "Vertical position gain"),
    _f("MPC_XY_VEL_P_ACC", 1.8, "1/s", 0.0, 20.0, "Horizontal velocity P gain"),
    _f("MPC_XY_VEL_I_ACC", 0.4, "1/s^2", 0.0, 20.0, "Horizontal velocity I gain"),
    _f("MPC_XY_VEL_D_ACC", 0.2, "", 0.0, 5.0, "Horizontal velocity D gain"),
    _f("MPC_Z_VEL_P_ACC", 4.0, "1/s", 0.0, 20.0, "Vertical velocity P gain"),
    _f("MPC_Z_VEL_I_ACC", 2.0, "1/s^2", 0.0, 20.0, "Vertical velocity I gain"),
    _f("MPC_Z_VEL_D_ACC", 0.0, "", 0.0, 5.0, "Vertical velocity D gain"),
    _f("MPC_XY_VEL_MAX", 0.45, "m/s", 0.05, 20.0, "Horizontal speed limit", change=_LOWER),
    _f("MPC_Z_VEL_MAX_UP", 0.45, "m/s", 0.05, 10.0, "Climb speed limit", change=_LOWER),
    _f("MPC_Z_VEL_MAX_DN", 0.45, "m/s", 0.05, 10.0, "Descent speed limit", change=_LOWER),
    # the flyer's own speeds: one source with the companion's (missions.route)
    _f("MPC_XY_CRUISE", DEFAULT_SPEEDS.horizontal_m_s, "m/s", 0.05, 20.0,
       "Mission horizontal speed"),
    _f("MPC_Z_V_AUTO_UP", DEFAULT_SPEEDS.climb_m_s, "m/s", 0.05, 10.0, "Mission climb speed"),
    _f("MPC_Z_V_AUTO_DN", DEFAULT_SPEEDS.descent_m_s, "m/s", 0.05, 10.0,
       "Mission descent speed"),
    _f("MPC_TKO_SPEED", DEFAULT_SPEEDS.takeoff_m_s, "m/s", 0.05, 10.0, "Take-off climb speed"),
    _f("MPC_LAND_SPEED", DEFAULT_SPEEDS.land_m_s, "m/s", 0.05, 10.0, "Landing descent speed"),
    _f("MPC_ACC_HOR", 0.5, "m/s^2", 0.05, 15.0, "Horizontal acceleration of auto trajectories",
       change=_LOWER),
    _f("MPC_ACC_VERT", 0.5, "m/s^2", 0.05, 15.0, "Vertical acceleration of auto trajectories",
       change=_LOWER),
    _f("MPC_TILTMAX_AIR", 35.0, "deg", 5.0, 89.0, "Maximum tilt", change=_LOWER),
    # PX4's range; PX4 flies its hover-thrust estimate, which this value only seeds
    _f("MPC_THR_HOVER", 0.3576, "", 0.1, 0.8, "Normalised hover thrust (thrust is linear)",
       change=_DISARMED),
    _f("MPC_THR_MIN", 0.05, "", 0.0, 0.5, "Minimum normalised thrust in flight"),
    _f("MPC_THR_MAX", 1.0, "", 0.5, 1.0, "Maximum normalised thrust"),
    _f("NAV_ACC_RAD", 0.05, "m", 0.01, 50.0, "Waypoint acceptance radius"),
    # the take-off command's, and from the ground the climb before a first item that is
    # not a take-off (missions.route, which the companion and the GCS read alike)
    _f("MIS_TAKEOFF_ALT", DEFAULT_TAKEOFF_ALT_M, "m", *TAKEOFF_ALT_RANGE_M,
       "Take-off altitude above home"),
    _f("RTL_RETURN_ALT", 2.0, "m", 0.5, 150.0, "Return altitude above home"),
    # --- commander: arming, landing, failsafes ---
    _f("COM_DISARM_LAND", 2.0, "s", 0.0, 20.0, "Auto-disarm delay after landing (0 = off)"),
    _f("COM_DISARM_PRFLT", 10.0, "s", 0.0, 60.0, "Auto-disarm if no take-off (0 = off)"),
    _f("COM_OF_LOSS_T", 1.0, "s", 0.1, 60.0, "Offboard setpoint loss timeout"),
    _i("COM_OBL_ACT", 1, 0, 2, "Offboard loss action: 0 land, 1 hold then land, 2 return"),
    _f("COM_OBL_LAND_T", 5.0, "s", 0.0, 300.0, "Time in hold after offboard loss before landing"),
    _f("COM_DL_LOSS_T", 10.0, "s", 1.0, 300.0, "GCS link loss timeout"),
    _i("NAV_DLL_ACT", 0, 0, 2, "GCS link loss action: 0 none, 1 hold, 2 return"),
    _f("BAT_LOW_THR", 0.15, "", 0.05, 0.5, "Battery fraction that warns"),
    _f("BAT_CRIT_THR", 0.07, "", 0.01, 0.3, "Battery fraction that returns"),
    _f("LNDMC_Z_VEL_MAX", 0.15, "m/s", 0.01, 2.0, "Land detector: vertical speed below"),
    _f("LNDMC_TRIG_T", 0.5, "s", 0.05, 5.0, "Land detector: time the conditions must hold"),
    # --- geofence (PX4's names, ranges and actions; PX4 ships 0 = off for the distances,
    # this lab-scale vehicle a fence around its flying room). A peer must not lift the
    # fence in flight: all of them change only while disarmed.
    _i("GF_ACTION", 2, 0, 5, "Geofence breach: 0 none, 1 warn, 2 hold, 3 return, 4 terminate, "
       "5 land", change=_DISARMED),
    _f("GF_MAX_HOR_DIST", 100.0, "m", 0.0, 10000.0, "Geofence: horizontal distance from home "
       "(0 = none)", change=_DISARMED),
    _f("GF_MAX_VER_DIST", 30.0, "m", 0.0, 1000.0, "Geofence: height above home (0 = none)",
       change=_DISARMED),
    _i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (applies at restart)"),
)

SPECS: dict[str, ParamSpec] = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS), "MAVLink parameter ids are 16 chars"

_G_M_S2 = 9.80665
# (lower, upper): lower <= upper must hold (PX4 constrains these pairs in
# mc_pos_control and commander; here a set that breaks one is refused instead)
_ORDERED: tuple[tuple[str, str], ...] = (
    ("MPC_THR_MIN", "MPC_THR_HOVER"), ("MPC_THR_HOVER", "MPC_THR_MAX"),
    ("MPC_XY_CRUISE", "MPC_XY_VEL_MAX"), ("MPC_Z_V_AUTO_UP", "MPC_Z_VEL_MAX_UP"),
    ("MPC_Z_V_AUTO_DN", "MPC_Z_VEL_MAX_DN"), ("MPC_TKO_SPEED", "MPC_Z_VEL_MAX_UP"),
    ("MPC_LAND_SPEED", "MPC_Z_VEL_MAX_DN"), ("SIH_ROT_MIN", "SIH_ROT_MAX"),
    ("BAT_CRIT_THR", "BAT_LOW_THR"),
)


def cross_check(values: Mapping[str, float]) -> list[str]:
    """What a set of values breaks between parameters (empty: a consistent set)."""
    problems = [f"{lo} {values[lo]:g} above {hi} {values[hi]:g}"
                for lo, hi in _ORDERED if values[lo] > values[hi]]
    weight_n = values["SIH_MASS"] * _G_M_S2
    idle_n = 4 * values["SIH_KF"] * values["SIH_ROT_MIN"] ** 2
    full_n = 4 * values["SIH_KF"] * values["SIH_ROT_MAX"] ** 2 * values["MPC_THR_MAX"]
    if idle_n >= weight_n:
        problems.append(f"idle {idle_n:.1f} N lifts {weight_n:.1f} N")
    if full_n <= 1.2 * weight_n:  # no margin left to control attitude while hovering
        problems.append(f"max {full_n:.1f} N cannot hover {weight_n:.1f} N")
    return problems


class ParamStore:
    """Current values of the declared parameters, validated on every write."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._values: dict[str, float] = {p.name: p.default for p in PARAMS}
        self._index = {p.name: i for i, p in enumerate(PARAMS)}
        self.version = 0  # bumped on every change, so consumers can cache derived objects
        for name, value in (overrides or {}).items():  # a file may change related values in
            spec = SPECS.get(name)                     # any order: checked together below
            if spec is None:
                raise KeyError(f"unknown parameter {name!r}")
            self._values[name] = spec.check(float(value))
        problems = cross_check(self._values)
        if problems:
            raise ValueError("inconsistent parameters: " + "; ".join(problems))

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __len__(self) -> int:
        return len(PARAMS)

    def __iter__(self) -> Iterator[tuple[int, ParamSpec, float]]:
        for i, spec in enumerate(PARAMS):
            yield i, spec, self._values[spec.name]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def by_index(self, index: int) -> tuple[ParamSpec, float]:
        spec = PARAMS[index]
        return spec, self._values[spec.name]

    def set(self, name: str, value: float) -> float:
        """Set a parameter; KeyError for unknown names, ValueError for bad values (out
        of range, or breaking a relation with other parameters: nothing changes)."""
        spec = SPECS.get(name)
        if spec is None:
            raise KeyError(f"unknown parameter {name!r}")
        value = spec.check(float(value))
        problems = cross_check({**self._values, name: value})
        if problems:
            raise ValueError(problems[0])
        if self._values[name] != value:
            self._values[name] = value
            self.version += 1
        return value


_QGC_LINE = re.compile(r"^\s*\d+\s+\d+\s+(\S+)\s+(\S+)\s+\d+\s*$")


def load_param_file(path: Path) -> dict[str, float]:
    """Values from a parameter file: 'NAME VALUE' lines (MAVProxy) or QGC's 5 columns.

    Errors name the line; unknown names and out-of-range values are errors too, so a
    typo never silently leaves a default in place.
    """
    values: dict[str, float] = {}
    for number, raw in enumerate(Path(path).read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = _QGC_LINE.match(line)
        fields = list(match.groups()) if match else line.replace(",", " ").split()
        if len(fields) != 2:
            raise ValueError(f"{path}:{number}: expected 'NAME VALUE', got {raw!r}")
        name, text = fields
        if name not in SPECS:
            raise ValueError(f"{path}:{number}: unknown parameter {name!r}")
        try:
            values[name] = SPECS[name].check(float(text))
        except ValueError as exc:
            raise ValueError(f"{path}:{number}: {exc}") from None
    return values
