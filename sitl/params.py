"""Every parameter of the SITL vehicle, declared once: name, default, unit, range, meaning.

Names follow PX4 where PX4 has the parameter (so that QGroundControl, MAVSDK and
scripts written for PX4 find them); vehicle-model parameters use the ``SIH_`` prefix of
PX4's simulator-in-hardware and disturbances ``SIM_``. Defaults are lab scale: the
paper's 1.5 kg quadrotor flying at 0.2 m/s under a 0.5 m/s axis limit.

The set is fixed and indexed in declaration order, which is what the MAVLink parameter
protocol needs (PARAM_VALUE carries index and count).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from pathlib import Path


class ParamType(Enum):
    FLOAT = "float"
    INT = "int"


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


def _f(name: str, default: float, unit: str, lo: float, hi: float, text: str) -> ParamSpec:
    return ParamSpec(name, default, unit, lo, hi, text)


def _i(name: str, default: int, lo: int, hi: int, text: str) -> ParamSpec:
    return ParamSpec(name, default, "", lo, hi, text, ParamType.INT)


# kF, kM ("tuned" in the paper's Table 1): a 1.5 kg quadrotor on 0.1 m arms swings
# roughly 7-8 inch propellers. With kF = 8.5e-6 N s^2 the hover rotor speed is
# sqrt(m g / (4 kF)) = 658 rad/s (6280 rpm) and full speed 1100 rad/s gives a
# thrust-to-weight ratio of 2.8. kM / kF = 0.016 m is typical of such propellers.
PARAMS: tuple[ParamSpec, ...] = (
    # --- vehicle model (paper, Table 1) ---
    _f("SIH_MASS", 1.5, "kg", 0.1, 20.0, "Total mass"),
    _f("SIH_ARM_L", 0.1, "m", 0.02, 2.0, "Distance from centre of mass to each rotor axis"),
    _f("SIH_IXX", 0.03, "kg m^2", 1e-4, 10.0, "Inertia about body x"),
    _f("SIH_IYY", 0.03, "kg m^2", 1e-4, 10.0, "Inertia about body y"),
    _f("SIH_IZZ", 0.05, "kg m^2", 1e-4, 10.0, "Inertia about body z"),
    _f("SIH_KF", 8.5e-6, "N s^2/rad^2", 1e-8, 1e-3, "Rotor thrust coefficient kF"),
    _f("SIH_KM", 1.36e-7, "N m s^2/rad^2", 1e-10, 1e-4, "Rotor drag-torque coefficient kM"),
    _f("SIH_MOT_TAU", 0.02, "s", 0.001, 0.5, "Motor first-order time constant"),
    _f("SIH_ROT_MIN", 100.0, "rad/s", 0.0, 1000.0, "Rotor speed at idle while armed"),
    _f("SIH_ROT_MAX", 1100.0, "rad/s", 100.0, 10000.0, "Maximum rotor speed"),
    _f("SIH_KDV", 0.05, "N s/m", 0.0, 10.0, "Linear translational drag"),
    _f("SIH_KDV2", 0.02, "N s^2/m^2", 0.0, 10.0, "Quadratic translational drag"),
    _f("SIH_KDW", 0.002, "N m s/rad", 0.0, 1.0, "Rotational drag"),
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
    _i("SIM_MOT_FAIL", 0, 0, 4, "Motor with reduced efficiency (1-4, 0 = none)"),
    _f("SIM_MOT_EFF", 1.0, "", 0.0, 1.0, "Thrust efficiency of the failing motor"),
    _i("SIM_SEED", 1, 0, 2**31 - 1, "Seed of every random disturbance"),
    _f("SIM_BAT_TIME", 1200.0, "s", 10.0, 36000.0, "Battery endurance at hover thrust"),
    # --- attitude loop (paper, section 4.2) ---
    _f("MC_ATT_BETA1", 7.58, "1/s", 0.1, 50.0, "Attitude angle gain beta1 (rate sp per rad)"),
    _f("MC_ATT_BETA2", 3.24, "", 0.1, 50.0, "Rate-loop to angle-loop bandwidth ratio beta2"),
    _f("MC_RATE_I", 0.0, "1/s^2", 0.0, 100.0, "Body-rate integral gain (0 = paper's law)"),
    _f("MC_RATE_MAX", 220.0, "deg/s", 10.0, 1000.0, "Body-rate setpoint limit (roll, pitch)"),
    _f("MC_YAWRATE_MAX", 90.0, "deg/s", 5.0, 1000.0, "Yaw-rate setpoint limit"),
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
    _f("MPC_XY_VEL_MAX", 0.45, "m/s", 0.05, 20.0, "Horizontal speed limit"),
    _f("MPC_Z_VEL_MAX_UP", 0.45, "m/s", 0.05, 10.0, "Climb speed limit"),
    _f("MPC_Z_VEL_MAX_DN", 0.45, "m/s", 0.05, 10.0, "Descent speed limit"),
    _f("MPC_XY_CRUISE", 0.2, "m/s", 0.05, 20.0, "Mission horizontal speed"),
    _f("MPC_Z_V_AUTO_UP", 0.2, "m/s", 0.05, 10.0, "Mission climb speed"),
    _f("MPC_Z_V_AUTO_DN", 0.2, "m/s", 0.05, 10.0, "Mission descent speed"),
    _f("MPC_TKO_SPEED", 0.2, "m/s", 0.05, 10.0, "Take-off climb speed"),
    _f("MPC_LAND_SPEED", 0.2, "m/s", 0.05, 10.0, "Landing descent speed"),
    _f("MPC_ACC_HOR", 0.5, "m/s^2", 0.05, 15.0, "Horizontal acceleration of auto trajectories"),
    _f("MPC_ACC_VERT", 0.5, "m/s^2", 0.05, 15.0, "Vertical acceleration of auto trajectories"),
    _f("MPC_TILTMAX_AIR", 35.0, "deg", 5.0, 89.0, "Maximum tilt"),
    _f("MPC_THR_HOVER", 0.3576, "", 0.05, 0.95, "Normalised hover thrust (thrust is linear)"),
    _f("MPC_THR_MIN", 0.05, "", 0.0, 0.5, "Minimum normalised thrust in flight"),
    _f("MPC_THR_MAX", 1.0, "", 0.5, 1.0, "Maximum normalised thrust"),
    _f("NAV_ACC_RAD", 0.05, "m", 0.01, 50.0, "Waypoint acceptance radius"),
    _f("MIS_TAKEOFF_ALT", 1.5, "m", 0.2, 100.0, "Take-off altitude above home"),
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
    _i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (applies at restart)"),
)

SPECS: dict[str, ParamSpec] = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS), "MAVLink parameter ids are 16 chars"


class ParamStore:
    """Current values of the declared parameters, validated on every write."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._values: dict[str, float] = {p.name: p.default for p in PARAMS}
        self._index = {p.name: i for i, p in enumerate(PARAMS)}
        self.version = 0  # bumped on every change, so consumers can cache derived objects
        for name, value in (overrides or {}).items():
            self.set(name, value)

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
        """Set a parameter; KeyError for unknown names, ValueError for bad values."""
        spec = SPECS.get(name)
        if spec is None:
            raise KeyError(f"unknown parameter {name!r}")
        value = spec.check(float(value))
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
