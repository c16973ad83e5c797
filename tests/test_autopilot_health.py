"""The autopilot's own health in flight: SYS_STATUS saying a sensor of its estimate is
failing holds the companion's flight (over real MAVLink, our SITL's SIM_HEALTH_FAIL), as
PX4 SIH's baro and magnetometer failing under load should have."""

from __future__ import annotations

import json
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import gcs_peer
from tests.sitl_process import stop_process
from tests.test_companion_e2e import mission_messages
from tests.test_companion_service import companion

M = mavlink2
pytestmark = pytest.mark.integration


def _int32_bytes(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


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
