"""Convert a mission between .plan and WPL (.waypoints, .txt) files, validating it.

    python -m missions.convert IN OUT [--max-speed M]

Prints a one-line summary; exits 2 with the error on bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from missions.mission import Command, Mission, MissionError
from missions.mission_io import WPL_SUFFIXES, load_mission, save_mission, validate_mission


def summary(mission: Mission) -> str:
    """One line: item count by command, and the planned home."""
    counts = Counter(_command_name(it.command) for it in mission.items)
    parts = ", ".join(f"{name} {n}" for name, n in counts.items())
    home = ("unknown" if mission.planned_home is None
            else "{:.7f}, {:.7f}, {:.2f} m".format(*mission.planned_home))
    return f"{len(mission.items)} items ({parts}); home {home}"


def _command_name(command: int) -> str:
    try:
        return Command(command).name
    except ValueError:
        return f"command {command}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m missions.convert", description=__doc__
                                     .split("\n")[0])
    parser.add_argument("input", type=Path, help=".plan, .waypoints or .txt file")
    parser.add_argument("output", type=Path, help=".plan, .waypoints or .txt file")
    parser.add_argument("--max-speed", type=float, default=None, metavar="M_S",
                        help="refuse speeds at or above this (m/s)")
    args = parser.parse_args(argv)
    try:
        mission = load_mission(args.input)
        validate_mission(mission, max_speed_m_s=args.max_speed)
        save_mission(mission, args.output)
    except (MissionError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dropped = ""
    if args.output.suffix.lower() in WPL_SUFFIXES and (
            mission.notes or mission.extra or mission.cruise_speed_m_s is not None
            or mission.hover_speed_m_s is not None):
        dropped = " (notes, speeds and plan extras have no place in WPL: not written)"
    print(f"{args.input} -> {args.output}: {summary(mission)}{dropped}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
