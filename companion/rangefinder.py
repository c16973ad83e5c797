"""The downward rangefinder, where the vehicle has one (DISTANCE_SENSOR).

A direct measure of the height above the ground, independent of the estimate: PX4 SIH's
EKF2 climbed 0.3-1.1 m in 4-6 s with the vehicle still on the pad at 0.85-0.9 x the hover
thrust (its IMU's vibration noise, and the baro deadzone EKF2 applies in ground effect),
and no estimate-based rule can tell that from a lift-off; the rangefinder reads 0.00 m
throughout. Where there is one, ``companion.mission_flight`` reads the take-off's lift-off
and flies its first 0.5 m on it, and reads the touchdown on it.

Only a reading that says what it measures is taken: facing down
(MAV_SENSOR_ROTATION_PITCH_270), inside its own declared range, and fresh
(RANGE_MAX_AGE_S of vehicle time older than the state it is attached to, at most).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
RANGE_MAX_AGE_S = 0.3  # about 15 samples at PX4's 50 Hz; a stale reading is none


def downward_range_m(msg: mavlink2.MAVLink_distance_sensor_message) -> float | None:
    """The distance (m) a DISTANCE_SENSOR message reports, or None when it is not a
    usable downward reading (another orientation, out of its own range, a range that
    makes no sense)."""
    if msg.orientation != M.MAV_SENSOR_ROTATION_PITCH_270:
        return None
    lo_cm, hi_cm, cm = int(msg.min_distance), int(msg.max_distance), int(msg.current_distance)
    if not 0 <= lo_cm < hi_cm or not lo_cm <= cm <= hi_cm:
        return None  # (UINT16_MAX and out-of-range values: no reading)
    return cm / 100.0


def fresh_range_m(range_m: float | None, range_time_s: float | None,
                  state_time_s: float) -> float | None:
    """``range_m`` if it was measured within RANGE_MAX_AGE_S of ``state_time_s`` (both
    vehicle time), else None."""
    if range_m is None or range_time_s is None:
        return None
    age_s = state_time_s - range_time_s
    return range_m if -RANGE_MAX_AGE_S <= age_s <= RANGE_MAX_AGE_S else None
