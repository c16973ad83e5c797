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
from pathlib import Path

import numpy as np

from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

FLIGHT_S = 31.0  # Scenario 1 lasts about this long, take-off to disarm


@dataclass(frozen=True)
class KillOutcome:
    kill_s: float
    hold_after_s: float | None  # from the kill to the autopilot leaving OFFBOARD
    max_true_speed_m_s: float  # after the kill, any axis
    touchdown_m_s: float | None  # true |v_z| at the first contact after the kill
    disarmed: bool
    airborne_at_kill: bool
    crashed: str | None = None  # what it hit (missions.collision), e.g. landing over the line


def kill_outcome(kill_s: float, *, params: dict[str, float] | None = None) -> KillOutcome:
    """``params``: the SITL's, e.g. COM_OBL_ACT 2 (return home, not land in place)."""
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
                       touchdown, result.disarmed, airborne,
                       result.crash.contact.what if result.crash else None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moments", type=int, default=100)
    parser.add_argument("--seed", type=int, default=2027)
    parser.add_argument("--out", type=Path, default=None, help="also write a Markdown table")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="a SITL parameter, e.g. COM_OBL_ACT=2 (return home)")
    args = parser.parse_args(argv)
    params = {k: float(v) for k, v in (p.split("=", 1) for p in args.param)}
    rng = random.Random(args.seed)
    outcomes = [kill_outcome(rng.uniform(1.5, FLIGHT_S), params=params or None)
                for _ in range(args.moments)]
    flying = [o for o in outcomes if o.airborne_at_kill]
    holds = [o.hold_after_s for o in flying if o.hold_after_s is not None]
    touch = [o.touchdown_m_s for o in flying if o.touchdown_m_s is not None] or [float("nan")]
    crashed = [o for o in outcomes if o.crashed]
    given = "".join(f" --param {p}" for p in args.param)
    lines = [
        "# The companion killed mid-flight", "",
        f"`python -m lockstep.kill_study --moments {args.moments} --seed {args.seed}{given}`: "
        "Scenario "
        f"1 in lockstep, the companion silenced at {len(outcomes)} moments drawn over the "
        f"flight ({len(flying)} with the vehicle in the air), the SITL's offboard-loss "
        "failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT) then has the vehicle; figures from the "
        "simulator's truth.", "",
        "| quantity | worst | median | target |", "|---|---|---|---|",
        f"| hold after the kill (s) | {max(holds):.2f} | {np.median(holds):.2f} | <= 1.5 |",
        f"| never held (airborne kills) | {len(flying) - len(holds)} | | 0 |",
        f"| touchdown speed (m/s) | {max(touch):.2f} | {np.median(touch):.2f} | <= 0.3 |",
        f"| true speed after the kill (m/s) | "
        f"{max(o.max_true_speed_m_s for o in outcomes):.2f} | | < 0.5 |",
        f"| disarmed | {sum(o.disarmed for o in outcomes)}/{len(outcomes)} | | all |",
        f"| crashed (landed on the conductor: killed over the line) | {len(crashed)} | | 0 |",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
