"""``python -m lockstep.compare``: the finite-time law against the autopilot's cascade.

Flies one mission twice on the same simulated vehicle, in lockstep: once with the
companion's finite-time law in OFFBOARD, once with the SITL's own PX4-style cascade in
AUTO.MISSION, and prints Table 2's metrics of both, side by side with the paper's.
Each pilot is measured against its own reference (the companion's trajectory, the
cascade's position setpoint) over the inspection leg.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from companion.metrics import format_table2
from lockstep.runner import fly_auto_mission, fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import TABLE2, scenario_path


def paper_reference() -> dict[str, dict[str, float]]:
    """Table 2 of the paper, per axis."""
    return {axis: vars(getattr(TABLE2, axis)) for axis in "xyz"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenario1", help="bundled scenario name")
    parser.add_argument("--runs", type=Path, default=None, help="write both run folders here")
    args = parser.parse_args(argv)
    mission = load_plan(scenario_path(args.scenario))
    scene = bundled_scene(args.scenario)
    ft_dir = args.runs / f"{args.scenario}-finite-time" if args.runs else None
    pid_dir = args.runs / f"{args.scenario}-cascade" if args.runs else None
    finite = fly_finite_time(mission, scene, run_dir=ft_dir)
    cascade = fly_auto_mission(mission, scene, run_dir=pid_dir)
    reference = paper_reference()
    print(format_table2(finite.metrics, title="Finite-time law (companion, OFFBOARD)",
                        reference=reference))
    print()
    print(format_table2(cascade.metrics, title="PX4-style cascade (SITL, AUTO.MISSION)",
                        reference=reference))
    print()
    for name, result in (("finite-time", finite), ("cascade", cascade)):
        clearance = result.min_clearance_true_m
        print(f"{name}: landed {result.landed}, disarmed {result.disarmed}, speed limit "
              f"respected {result.metrics['speed_limit_respected']}, minimum clearance to "
              f"the conductor {'-' if clearance is None else f'{clearance:.3f} m'}"
              + (f", CRASHED: hit {result.crash.contact.describe()}" if result.crash else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
