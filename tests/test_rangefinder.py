"""The downward rangefinder: what the companion takes from DISTANCE_SENSOR, and the
SITL's (SIM_RNG_MAX) over real MAVLink."""

from __future__ import annotations

import json

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.rangefinder import RANGE_MAX_AGE_S, downward_range_m, fresh_range_m
from tests.mavlink_peer import gcs_peer
from tests.test_companion_e2e import fly_companion, mission_messages

M = mavlink2
DOWN = M.MAV_SENSOR_ROTATION_PITCH_270


def _reading(cm: int, *, lo: int = 0, hi: int = 1000, orientation: int = DOWN):
    return M.MAVLink_distance_sensor_message(1000, lo, hi, cm, M.MAV_DISTANCE_SENSOR_LASER,
                                             0, orientation, 0)


@pytest.mark.parametrize(("msg", "expected"), [
    (_reading(0), 0.0),  # on the pad (PX4 SIH: 0 cm, its range from 0)
    (_reading(153), 1.53),
    (_reading(153, orientation=M.MAV_SENSOR_ROTATION_NONE), None),  # facing forward
    (_reading(5, lo=10), None),  # under its own minimum: no reading
    (_reading(65535, hi=4000), None),  # "nothing in range"
    (_reading(100, lo=500, hi=400), None),  # a range that makes no sense
])
def test_only_a_downward_reading_inside_its_own_range_is_a_height(msg, expected) -> None:
    assert downward_range_m(msg) == expected


def test_a_stale_reading_is_none() -> None:
    assert fresh_range_m(1.0, 10.0, 10.0 + RANGE_MAX_AGE_S - 0.01) == 1.0
    assert fresh_range_m(1.0, 10.0, 10.0 + RANGE_MAX_AGE_S + 0.01) is None
    assert fresh_range_m(None, None, 10.0) is None


@pytest.mark.integration
def test_the_sitl_streams_its_rangefinder_only_when_it_has_one(start_sitl) -> None:
    for params, has_one in ((("--param", "SIM_RNG_MAX=12"), True), ((), False)):
        sitl = start_sitl("--speedup", "4", *params)
        with gcs_peer(sitl.ports) as gcs:
            assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                               M.MAVLINK_MSG_ID_DISTANCE_SENSOR, 20_000).result == \
                M.MAV_RESULT_ACCEPTED
            since = gcs.mark()
            gcs.wait_sim(1.0)
            readings = gcs.received("DISTANCE_SENSOR", since=since, where=gcs.from_autopilot)
            answer = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_DISTANCE_SENSOR)
            if has_one:
                assert len(readings) >= 40  # 50 Hz of simulated time
                assert {(m.orientation, m.max_distance) for m in readings} == {(DOWN, 1200)}
                # on the pad: the ground at the body's feet
                assert all(downward_range_m(m) == 0.0 for m in readings)
                assert answer.result == M.MAV_RESULT_ACCEPTED
            else:
                assert readings == []
                assert answer.result == M.MAV_RESULT_DENIED
        sitl.stop()


@pytest.mark.integration
def test_the_companion_lifts_off_on_the_rangefinder_while_the_estimate_climbs_on_the_pad(
        start_sitl, tmp_path) -> None:
    # PX4 SIH's EKF2 on the pad (tests/test_safe_law.py): the estimate climbing at 0.3 m/s
    # with the vehicle sitting. Over MAVLink: the companion asks for DISTANCE_SENSOR, says
    # what it reads the lift-off on, and the flight completes (without the rangefinder it
    # sits and is held: the same flight in lockstep, tests/test_safe_law.py).
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera",
                      "--param", "SIM_RNG_MAX=10", "--param", "SIM_EKF_GND_VZ=0.3")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
    proc = fly_companion(sitl, tmp_path, "rng")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "Lift-off read on the rangefinder (0.00 m down)" in out, out
    summary = json.loads((tmp_path / "rng" / "summary.json").read_text())
    assert summary["completed"] and summary["landed"] and summary["disarmed"], summary
    # (Its tracking metrics are on the estimate, whose velocity shows the climb it takes
    # back once off the pad; the true speeds: the lockstep twin of this flight.)
