"""Convert a mission between .plan, WPL (.waypoints, .txt) and QGC .mission files.

    python -m missions.convert IN OUT [--validate] [--max-speed M]

Converts every file the readers accept, without flying rules: prints a summary line,
then one line for each thing the output format cannot hold (``lost: ...``) and for each
warning from reading (``warning: ...``). ``--validate`` also runs the flight check and
prints its findings (``skip: ...`` for items the vehicle passes over, ``error: ...`` for
what it cannot fly); with an error it exits 2 and writes nothing. ``--max-speed``
implies ``--validate``. Exits 2 with the error on a file that cannot be read or written.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from missions.mission import Mission, MissionError, command_name
from missions.mission_io import ERROR, check_mission, load_mission, losses, save_mission


def summary(mission: Mission) -> str:
    """One line: item count by command, complex items, and the planned home."""
    counts = Counter(command_name(it.command) for it in mission.items)
    parts = ", ".join(f"{name} {n}" for name, n in counts.items())
    complex_part = ""
    if mission.complex_items:
        kinds = Counter(c.kind for c in mission.complex_items)
        complex_part = "; complex items: " + ", ".join(f"{k} {n}" for k, n in kinds.items())
    home = ("unknown" if mission.planned_home is None
            else "{:.7f}, {:.7f}, {:.2f} m".format(*mission.planned_home))
    return f"{len(mission.items)} items ({parts}){complex_part}; home {home}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m missions.convert", description=__doc__
                                     .split("\n")[0])
    parser.add_argument("input", type=Path, help=".plan, .waypoints, .txt or .mission file")
    parser.add_argument("output", type=Path, help=".plan, .waypoints or .txt file")
    parser.add_argument("--validate", action="store_true",
                        help="run the flight check; exit 2 (writing nothing) on an error")
    parser.add_argument("--max-speed", type=float, default=None, metavar="M_S",
                        help="flight check: refuse speeds at or above this (m/s); "
                             "implies --validate")
    args = parser.parse_args(argv)
    validate = args.validate or args.max_speed is not None
    try:
        mission = load_mission(args.input)
        findings = check_mission(mission, max_speed_m_s=args.max_speed) if validate else []
        if any(f.severity == ERROR for f in findings):
            for f in findings:
                print(f, file=sys.stderr)
            print(f"error: {args.input}: the flight check refused it; nothing written",
                  file=sys.stderr)
            return 2
        lost = losses(mission, args.output.suffix)
        save_mission(mission, args.output)
    except (MissionError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.input} -> {args.output}: {summary(mission)}")
    for line in lost:
        print(f"lost: {line}")
    for line in mission.warnings:
        print(f"warning: {line}")
    for f in findings:
        print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
