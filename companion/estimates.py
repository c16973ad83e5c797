"""The kinds of state estimate an operator declares (``--estimate``) and their errors.

What the companion knows of the estimate it flies on, 1 sigma against the truth, per axis
x y z ENU, by kind: gps (a GPS-grade EKF: PX4 EKF2 on GNSS and baro), rtk (RTK GNSS) and
mocap (motion capture or vision fused through EKF2_EV_*). Two uses, each with a margin of
``coverage`` sigmas: the speed governor keeps the velocity it flies on under the limit
less the velocity error (``controller.ControllerConfig``), the clearance rule keeps the
position error beyond its minimum from the line (``clearance.ClearanceRule``).
"""

from __future__ import annotations

# The velocity the law flies on (the estimate's position differentiated and filtered,
# ``state_predictor``), m/s. gps: PX4 SIH's EKF2 measured 0.065 N / 0.10 E / 0.08 U
# (bench/px4_estimate_error.py, sitl/sensors.py); the SITL's matched "gps" profile gives
# 0.080-0.086 horizontally and 0.055-0.061 vertically (40 outdoor lockstep flights and 3
# Scenario 1 flights). rtk, mocap: the SITL's profiles of those names, 0.011 and 0.0016
# horizontally over 3 Scenario 1 flights each; vertically 0.02 for both, which a perfect
# estimate shows too (the predictor's model knows no ground: lift-off and touchdown).
ESTIMATE_VELOCITY_ERROR_STD_M_S: dict[str, tuple[float, float, float]] = {
    "gps": (0.085, 0.085, 0.07),
    "rtk": (0.012, 0.012, 0.02),
    "mocap": (0.002, 0.002, 0.02),
}

# The position, m: the SITL's estimator profiles of the same names (sitl/sensors.py
# ESTIMATOR_PROFILES: SIM_EKF_POS_STD per horizontal axis, SIM_EKF_HGT_STD), gps matched
# to PX4 SIH's EKF2 against SIH's truth; 40 outdoor lockstep flights on the gps profile
# gave a horizontal RMSE against the truth of 0.20 m median, 0.39 m at worst
# (docs/real-estimate.md). A real GNSS receiver without RTK is often worse (1-2 m).
ESTIMATE_POSITION_ERROR_STD_M: dict[str, tuple[float, float, float]] = {
    "gps": (0.16, 0.16, 0.07),
    "rtk": (0.02, 0.02, 0.02),
    "mocap": (0.002, 0.002, 0.002),
}

# The GNSS fix (GPS_RAW_INT fix_type, GPS_FIX_TYPE) an estimate of the kind needs: below
# it the autopilot's own report says the estimate is worse than declared (an RTK fix
# lost: decimetres to metres instead of centimetres), and the companion does not fly on
# it (``VehicleLink.estimate_fault``). mocap: no GNSS needed.
ESTIMATE_MIN_GPS_FIX: dict[str, int] = {"gps": 3, "rtk": 6, "mocap": 0}
GPS_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS",
                 5: "RTK float", 6: "RTK fixed", 7: "static", 8: "PPP"}

ESTIMATE_KINDS = tuple(ESTIMATE_VELOCITY_ERROR_STD_M_S)
DEFAULT_ESTIMATE = "gps"
