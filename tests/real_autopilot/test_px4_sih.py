"""Scenario 1 on the real PX4 (SIH simulator, EKF2 estimate), inside a network namespace.

The companion runs with the command line of docs/real-autopilot.md; a GCS peer uploads
the mission and records SIH's ground truth. Then, in the same run, PX4's own position
controller flies the same leg on the same estimate: the companion's tracking error on the
leg must be no larger than PX4's own (issue 15), against the estimate (what both track)
on every axis and against the truth horizontally, less EKF2's steady offset on the leg
(``flight.truth_less_offset_rmse_mm``: it wanders between the two flights by more than
either controller's error; the plain true RMSE is reported). Vertically the truth error
of both is mostly EKF2's own altitude error (baro against GPS): reported, not compared. SIH runs
at twice real time (PX4_SIM_SPEED_FACTOR 2, PX4 in lockstep with it): 50-70 s a flight
(110-120 s in real time). bench.bench_real_autopilots keeps real time.
"""

from __future__ import annotations

import json

import pytest

from tests.real_autopilot.autopilots import px4_unavailable_reason
from tests.real_autopilot.flight import (
    behind_px4_own,
    check_safe,
    check_safe_and_complete,
    held_safely,
)
from tests.real_autopilot.gcs_process import check_gcs_page
from tests.real_autopilot.scenarios import px4_scenario1

pytestmark = pytest.mark.integration
# EKF2's velocity, as the derivative of its position, is off the truth by up to ~0.3 m/s
# (bench/px4_estimate_error.py): no controller can see that, and PX4's own position
# controller on the same leg reaches 0.54-0.69 m/s true at a 0.2 m/s command. The true
# speed is held to the limit plus 0.1 m/s here (the bench's nine completed flights of
# session 9 kept the limit itself: 0.46 m/s at most).
SPEED_SLACK_M_S = 0.1
# The flight's wall time halved; the companion flies on the vehicle's clock. PX4's log says
# "Simulation with 2.0x speedup", and its rcS doubles the link-loss timeouts (COM_OF_LOSS_T
# 2 s). Checked at 2 on EKF2 (docs/test-times.md): 5 of 5 passed at load 2-21, one after
# a safe hold and the re-fly, the figures as at 1. Scenario 2 stays at 1: its camera
# renders 30 fps of vehicle time.
PX4_SPEED_FACTOR = 2.0


# Since session 9 (the take-off read and flown on SIH's downward rangefinder) no xfail
# marker: 9 of 10 bench flights completed (bench.bench_real_autopilots --runs 10 --targets
# px4; the tenth PX4's own sensors failing under load, which the companion now holds on),
# the true speed at most 0.46 m/s in the nine. Before, in the session-7 clean-clone runs,
# this test passed 1 of 6 times and failed twice on its safety checks (0.67 and 0.70 m/s
# true), which the non-strict marker hid. A flight held safely is flown once more; two
# safe holds are still an xfail (the supervision doing its job on EKF2's estimate).
def test_px4_scenario1_companion_then_px4_own_controller(netns, tmp_path) -> None:
    reason = px4_unavailable_reason()
    if reason:
        pytest.skip(reason)
    outcome = px4_scenario1(netns, tmp_path / "1", speed_factor=PX4_SPEED_FACTOR)
    print(json.dumps(outcome.figures))
    check_gcs_page(outcome.figures["gcs_page"], offboard_mode="OFFBOARD",
                   completed=bool(outcome.result.summary.get("completed")))
    if held_safely(outcome.result, slack_m_s=SPEED_SLACK_M_S):
        # On EKF2's GPS-grade estimate the supervision holds some flights (its height
        # steps by 0.5 m at times, its position's rate reads 0.3 m/s off): safely, the
        # vehicle in AUTO.LOITER, nothing beyond the limits, which is what it is for.
        # Flown once more; a second safe hold is a pass of the safety checks, and the
        # completion rate is bench.bench_real_autopilots' figure (9/10, session 9).
        outcome = px4_scenario1(netns, tmp_path / "2", speed_factor=PX4_SPEED_FACTOR)
        print(json.dumps(outcome.figures))
        if held_safely(outcome.result, slack_m_s=SPEED_SLACK_M_S):
            check_safe(outcome.result, speed_slack_m_s=SPEED_SLACK_M_S, companion_only=True)
            pytest.xfail("held safely twice on EKF2's estimate (supervision), see "
                         "bench.bench_real_autopilots for the completion rate")
    check_safe_and_complete(outcome.result, armed_at_end=outcome.armed_at_end,
                            speed_slack_m_s=SPEED_SLACK_M_S)
    assert "px4_own" in outcome.figures, outcome.figures
    own, ours = outcome.figures["px4_own"], outcome.result.figures
    assert not behind_px4_own(ours, own), (behind_px4_own(ours, own), outcome.figures)
