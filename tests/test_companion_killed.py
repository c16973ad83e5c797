"""The companion killed mid-flight (lockstep, simulated time): the autopilot's offboard-loss
failsafe holds within 1.5 s, lands softly and disarms (``python -m lockstep.kill_study
--moments 100`` for the long run). Over the line, landing where it holds lands on the
conductor (solid: ``missions.collision``): there the failsafe must return home."""

from __future__ import annotations

import pytest

from lockstep.kill_study import kill_outcome
from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

OVER_THE_LINE_S = 17.2  # on the inspection leg (12.4 s to 20.6 s), 0.9 m above the line


def check_soft_landing(outcome) -> None:
    assert outcome.airborne_at_kill
    assert outcome.hold_after_s is not None and outcome.hold_after_s <= 1.5, outcome
    assert outcome.touchdown_m_s is not None and outcome.touchdown_m_s <= 0.3, outcome
    assert outcome.max_true_speed_m_s < 0.5, outcome
    assert outcome.disarmed, outcome


# climb (lift-off at about 4.2 s), slanting climb (beside the line until about 10 s: each
# axis at its own speed since missions.route), slanting descent (0.5 m beside the line).
# Just after lift-off, while the reference accelerates, the last setpoint held for
# COM_OF_LOSS_T (1 s) takes the true speed to 0.35 m/s before the hold (kill at 6.0 s).
@pytest.mark.parametrize("kill_s", [6.0, 7.5, 26.4])
def test_a_killed_companion_leaves_a_held_then_landed_vehicle(kill_s: float) -> None:
    check_soft_landing(kill_outcome(kill_s))


def test_killed_over_the_line_the_failsafe_must_return_home() -> None:
    # COM_OBL_ACT 1 (PX4's default: hold, then land where it is) descends onto the wire.
    held = fly_finite_time(load_plan(scenario_path("scenario1")), bundled_scene("scenario1"),
                           companion_dies_at_s=OVER_THE_LINE_S, max_time_s=60.0)
    assert held.crash is not None and held.crash.contact.kind == "conductor"
    assert kill_outcome(OVER_THE_LINE_S).crashed == "conductor 0"
    assert held.crash.contact.position_enu_m[2] == pytest.approx(0.6 + 0.21, abs=0.01)
    # COM_OBL_ACT 2: climb to RTL_RETURN_ALT, fly to the pad beside the line, land there.
    check_soft_landing(kill_outcome(OVER_THE_LINE_S, params={"COM_OBL_ACT": 2}))
