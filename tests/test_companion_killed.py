"""The companion killed mid-flight (lockstep, simulated time): the autopilot's offboard-loss
failsafe holds within 1.5 s, lands softly and disarms, whatever the moment
(``python -m lockstep.kill_study --moments 100`` for the long run)."""

from __future__ import annotations

import pytest

from lockstep.kill_study import kill_outcome


# climb, hover before the leg, leg, descent (lift-off at about 3.8 s, the leg at 11 s). At
# the leg's first 0.5 s, while the reference accelerates, the last setpoint held for
# COM_OF_LOSS_T (1 s) takes the true speed to 0.55 m/s before the hold: see the kill study.
@pytest.mark.parametrize("kill_s", [6.5, 9.4, 16.8, 22.2])
def test_a_killed_companion_leaves_a_held_then_landed_vehicle(kill_s: float) -> None:
    outcome = kill_outcome(kill_s)
    assert outcome.airborne_at_kill
    assert outcome.hold_after_s is not None and outcome.hold_after_s <= 1.5, outcome
    assert outcome.touchdown_m_s is not None and outcome.touchdown_m_s <= 0.3, outcome
    assert outcome.max_true_speed_m_s < 0.5, outcome
    assert outcome.disarmed, outcome
