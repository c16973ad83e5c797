"""The companion killed at a moment of the flight: what the autopilot does with the vehicle.

A companion can die at any time (SIGKILL, a crash, a cut cable, a flat battery). PX4's
answer is its offboard-loss failsafe: after COM_OF_LOSS_T without setpoints it holds
(COM_OBL_RC_ACT / COM_OBL_ACT), then lands. ``kill_outcome`` flies Scenario 1 in
lockstep, silences the companion at ``kill_s`` and measures, from the simulator's truth:
how long until the autopilot left OFFBOARD (the hold), the largest true speed after the
kill, the touchdown speed (the true vertical speed at the first ground contact after the
kill), and whether it disarmed. ``python -m lockstep.kill_study --moments 100`` spreads
the moments over the whole flight (seeded) and prints the worst of each.
"""

from __future__ import annotations

import argparse
import random
import sys
from dataclasses import dataclass

import numpy as np

from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

FLIGHT_S = 28.0  # Scenario 1 lasts about this long, take-off to disarm


@dataclass(frozen=True)
class KillOutcome:
    kill_s: float
    hold_after_s: float | None  # from the kill to the autopilot leaving OFFBOARD
    max_true_speed_m_s: float  # after the kill, any axis
    touchdown_m_s: float | None  # true |v_z| at the first contact after the kill
    disarmed: bool
    airborne_at_kill: bool


def kill_outcome(kill_s: float, *, params: dict[str, float] | None = None) -> KillOutcome:
    mission = load_plan(scenario_path("scenario1"))
    result = fly_finite_time(mission, bundled_scene("scenario1"), params=params,
                             companion_dies_at_s=kill_s, max_time_s=kill_s + 60.0)
    t = result.column("time_s")
    after = t >= kill_s
    modes = [r["mode"] for r in result.rows]
    hold = next((t[i] - kill_s for i in np.flatnonzero(after) if modes[i] != "OFFBOARD"),
                None)
    speeds = np.max(np.abs(np.stack([result.column(f"true_v{a}") for a in "xyz"])), axis=0)
    z = result.column("true_z")
    ground = float(np.nanmin(z))
    touchdown = None
    lifted = after & (z > ground + 0.02)
    if lifted.any():
        first_up = int(np.flatnonzero(lifted)[0])
        on = np.flatnonzero((np.arange(len(z)) > first_up) & (z <= ground + 0.005))
        if on.size:
            touchdown = float(abs(result.column("true_vz")[on[0] - 1]))
    airborne = bool(np.interp(kill_s, t, z) > ground + 0.05) if len(t) else False
    return KillOutcome(kill_s, hold, float(np.nanmax(speeds[after])) if after.any() else 0.0,
                       touchdown, result.disarmed, airborne)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moments", type=int, default=100)
    parser.add_argument("--seed", type=int, default=2027)
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    outcomes = [kill_outcome(rng.uniform(1.5, FLIGHT_S)) for _ in range(args.moments)]
    flying = [o for o in outcomes if o.airborne_at_kill]
    holds = [o.hold_after_s for o in flying if o.hold_after_s is not None]
    touch = [o.touchdown_m_s for o in flying if o.touchdown_m_s is not None]
    print(f"{len(outcomes)} kill moments, {len(flying)} airborne at the kill")
    print(f"hold after the kill: max {max(holds):.2f} s (median {np.median(holds):.2f} s); "
          f"{len(flying) - len(holds)} never held")
    print(f"touchdown: max {max(touch):.2f} m/s (median {np.median(touch):.2f} m/s)")
    print(f"max true speed after the kill: {max(o.max_true_speed_m_s for o in outcomes):.2f} m/s")
    print(f"disarmed: {sum(o.disarmed for o in outcomes)}/{len(outcomes)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
