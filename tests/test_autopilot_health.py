"""The autopilot's own health in flight: SYS_STATUS saying a sensor of its estimate is
failing holds the companion's flight (over real MAVLink, our SITL's SIM_HEALTH_FAIL), as
PX4 SIH's baro and magnetometer failing under load should have."""

from __future__ import annotations

import json
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.vehicle_link import VehicleView
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import stop_process
from tests.test_companion_e2e import mission_messages
from tests.test_companion_service import companion

M = mavlink2


def _int32_bytes(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


@pytest.mark.integration
def test_a_barometer_reported_failing_in_flight_holds_and_is_not_completed(
        start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        mark = gcs.mark()
        proc = companion(sitl, tmp_path, "baro", "--start", "--arm")
        try:
            gcs.wait_text("Phase: inspect", since=mark, timeout_s=60)
            since = gcs.mark()
            baro = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            gcs.param_set("SIM_HEALTH_FAIL", _int32_bytes(baro), M.MAV_PARAM_TYPE_INT32)
            gcs.wait_text("Companion holds: the autopilot reports barometer", since=since,
                          timeout_s=30)  # (STATUSTEXT: 50 characters a chunk)
            out, _ = proc.communicate(timeout=60)
        finally:
            stop_process(proc)
            gcs.param_set("SIM_HEALTH_FAIL", _int32_bytes(0), M.MAV_PARAM_TYPE_INT32)
    assert proc.returncode == 3, out
    assert "Companion holds: the autopilot reports barometer failing" in out, out
    summary = json.loads((tmp_path / "baro" / "summary.json").read_text())
    assert not summary["completed"], summary


@pytest.mark.integration
def test_an_rtk_fix_lost_in_flight_holds_a_companion_told_it_flies_on_rtk(
        start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera",
                      "--param", "SIM_GPS_FIX=6")
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        mark = gcs.mark()
        proc = companion(sitl, tmp_path, "rtk", "--start", "--arm", "--estimate", "rtk")
        try:
            gcs.wait_text("Phase: inspect", since=mark, timeout_s=60)
            since = gcs.mark()
            gcs.param_set("SIM_GPS_FIX", _int32_bytes(M.GPS_FIX_TYPE_3D_FIX),
                          M.MAV_PARAM_TYPE_INT32)  # the RTK fix lost: a plain 3D fix
            gcs.wait_text("Companion holds: the autopilot reports the GNSS", since=since,
                          timeout_s=30)
            out, _ = proc.communicate(timeout=60)
        finally:
            stop_process(proc)
    assert proc.returncode == 3, out
    assert "the GNSS fix (3D fix, the estimate declared needs RTK fixed)" in out, out
    summary = json.loads((tmp_path / "rtk" / "summary.json").read_text())
    assert not summary["completed"], summary


def _never_arms(sitl, tmp_path, run: str, *options: str) -> str:
    """The companion's output, asserted: it waited for health, timed out (exit 2) and
    never armed, the vehicle still on its pad."""
    with gcs_peer(sitl.ports) as gcs:
        assert gcs.upload_mission(mission_messages("scenario1")) == M.MAV_MISSION_ACCEPTED
        proc = companion(sitl, tmp_path, run, "--start", "--arm", "--timeout", "3", *options)
        try:
            out, _ = proc.communicate(timeout=60)
        finally:
            stop_process(proc)
        position = gcs.wait("LOCAL_POSITION_NED", since=gcs.mark())
        assert -position.z < 0.35  # still on its pad
    assert proc.returncode == 2, out
    assert "timed out waiting for vehicle health" in out, out
    assert "Arming" not in out and "armed" not in out.lower().replace("disarmed", ""), out
    return out


@pytest.mark.integration
def test_a_companion_told_rtk_does_not_arm_on_a_plain_3d_fix(start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera")  # fix 3D
    out = _never_arms(sitl, tmp_path, "rtk3d", "--estimate", "rtk")
    assert "the GNSS fix (3D fix, the estimate declared needs RTK fixed)" in out, out


def _sys_status(unhealthy: int) -> mavlink2.MAVLink_sys_status_message:
    present = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS | \
        M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    return M.MAVLink_sys_status_message(present, present, present & ~unhealthy,
                                        0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


@pytest.mark.parametrize(("unhealthy", "named"), [
    (0, ()),
    (M.MAV_SYS_STATUS_AHRS, ("estimator (AHRS)",)),  # ArduPilot: ahrs.healthy() false
    (M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
     ("barometer", "estimator (AHRS)")),
    # PX4's main: its local position estimate's health
    (M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL, ("position estimate (XY position control)",))])
def test_the_autopilots_estimator_reported_unhealthy_is_a_fault_of_the_estimate(
        unhealthy: int, named: tuple[str, ...]) -> None:
    view = VehicleView(sys_status=_sys_status(unhealthy))
    assert view.sensor_faults == named


@pytest.mark.integration
def test_a_companion_does_not_arm_while_the_autopilot_reports_its_estimator_failing(
        start_sitl, tmp_path) -> None:
    sitl = start_sitl("--world", "scenario1", "--speedup", "4", "--no-camera", "--param",
                      f"SIM_HEALTH_FAIL={M.MAV_SYS_STATUS_AHRS}")
    out = _never_arms(sitl, tmp_path, "ahrs")
    assert "the autopilot reports estimator (AHRS) failing" in out, out
