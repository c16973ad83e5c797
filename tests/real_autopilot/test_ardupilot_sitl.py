"""Scenario 1 on the real ArduCopter SITL, inside a network namespace, both setpoint kinds.

- thrust: GUID_OPTIONS bit 3 set (SET_ATTITUDE_TARGET thrust is thrust); the companion on
  a port of its own (SERIAL2, TCP 5763), the test's GCS peer on SERIAL0, ``python -m gcs``
  on SERIAL1.
- acceleration: GUID_OPTIONS bit 3 clear (the companion sends acceleration targets); the
  companion through MAVProxy (SERIAL0 -> UDP 14551), the GCS peer on SERIAL1,
  ``python -m gcs`` on SERIAL2.

The GCS peer uploads the mission as QGroundControl does (home at seq 0), sets the
parameters docs/real-autopilot.md asks for, and records SIM_STATE (the simulator's truth).
About 35 s each at --speedup 3 when the flight finishes (at 5, on a machine at load 11,
12 of 20 flights were held on starved telemetry; at 3, 8 of 10: bench_real_autopilots).
"""

from __future__ import annotations

import json

import pytest

from tests.real_autopilot.autopilots import ardupilot_unavailable_reason
from tests.real_autopilot.flight import check_safe_and_complete
from tests.real_autopilot.gcs_process import check_gcs_page
from tests.real_autopilot.scenarios import ARDUPILOT_KINDS, ardupilot_scenario1

pytestmark = pytest.mark.integration
LEG_RMSE_MAX_M = 0.015  # issue 15: the paper's figures, per axis, on the inspection leg


# Thrust targets (GUID_OPTIONS bit 3) from the ground met ArduCopter SITL's lift-off
# jump (a 0.05-0.09 m/s creep of the estimate as the thrust passed the hover thrust, then
# 1.25 m/s up in SIM_STATE within 0.3 s, the companion's thrust already falling): both
# kinds now take off by ArduCopter's own NAV_TAKEOFF (companion.ardupilot.takeoff_command)
# and the companion takes over in the air.
@pytest.mark.parametrize("kind", ARDUPILOT_KINDS)
def test_ardupilot_scenario1(netns, tmp_path, kind: str) -> None:
    reason = ardupilot_unavailable_reason()
    if reason:
        pytest.skip(reason)
    outcome = ardupilot_scenario1(netns, tmp_path, kind)
    print(json.dumps({kind: outcome.figures}))
    check_safe_and_complete(outcome.result, armed_at_end=outcome.armed_at_end)
    # python -m gcs on a port of its own (SERIAL1, or MAVProxy's second output): the
    # landed state only because the station asks for EXTENDED_SYS_STATE itself
    check_gcs_page(outcome.figures["gcs_page"], offboard_mode="GUIDED", completed=True)
    # The paper's measure: the vehicle's own estimate against the reference on the leg.
    for axis in "xyz":
        rmse = outcome.result.summary["metrics"][axis]["rmse_m"]
        assert rmse <= LEG_RMSE_MAX_M, (axis, outcome.figures)
