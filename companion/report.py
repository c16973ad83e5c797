"""``python -m companion.report RUN_DIR...``: Table 2 and plots from a run's telemetry.

Everything is recomputed from ``telemetry.csv`` (never copied from summary.json), so a
table or a figure always matches the evidence it came from. Plots written next to the
telemetry: ``path3d.png`` (flown path against the reference), ``errors.png`` (error per
axis against time, phases shaded), ``velocity.png`` (velocity per axis against ±M).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from companion.metrics import AXES, format_table2, tracking_metrics
from companion.run_log import read_telemetry

_PHASE_COLOURS = {"takeoff": "#dbe9f6", "inspect": "#e2f3df", "descend": "#f6e8d8",
                  "approach": "#f3dff0", "inspect_object": "#fff3c4", "resume": "#e0e0f5"}


def _speed_limit(run: Path) -> tuple[float, float, float]:
    summary = run / "summary.json"
    if summary.exists():
        m = json.loads(summary.read_text()).get("metrics", {})
        if all(axis in m for axis in AXES):
            return tuple(float(m[a]["speed_limit_m_s"]) for a in AXES)
    return (0.5, 0.5, 0.5)


def _shade_phases(ax: plt.Axes, t: np.ndarray, phase: np.ndarray) -> None:
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phase[i] != phase[start]:
            colour = _PHASE_COLOURS.get(str(phase[start]))
            if colour:
                ax.axvspan(t[start], t[i - 1], color=colour, zorder=0, lw=0)
            start = i


def plot_run(run: Path, columns: dict[str, np.ndarray], limit: tuple[float, float, float],
             ) -> list[Path]:
    t = columns["time_s"] - columns["time_s"][0]
    written = []

    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(columns["ref_x"], columns["ref_y"], columns["ref_z"], "k--", lw=1, label="reference")
    ax.plot(columns["pos_x"], columns["pos_y"], columns["pos_z"], "C0", lw=1.5, label="flown")
    ax.set_xlabel("x East (m)")
    ax.set_ylabel("y North (m)")
    ax.set_zlabel("z Up (m)")
    ax.legend()
    ax.set_title(f"{run.name}: path")
    written.append(run / "path3d.png")
    fig.savefig(written[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for i, axis in enumerate(AXES):
        _shade_phases(axes[i], t, columns["phase"])
        axes[i].plot(t, 1000 * columns[f"err_{axis}"], "C3", lw=1)
        axes[i].set_ylabel(f"e_{axis} (mm)")
        axes[i].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{run.name}: tracking error (shaded: phases)")
    written.append(run / "errors.png")
    fig.savefig(written[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for i, axis in enumerate(AXES):
        _shade_phases(axes[i], t, columns["phase"])
        axes[i].plot(t, columns[f"vel_{axis}"], "C0", lw=1, label="flown")
        axes[i].plot(t, columns[f"ref_v{axis}"], "k--", lw=0.8, label="reference")
        for sign in (1, -1):
            axes[i].axhline(sign * limit[i], color="C3", lw=1, ls=":")
        axes[i].set_ylabel(f"v_{axis} (m/s)")
        axes[i].grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{run.name}: velocity against the limits ±M")
    written.append(run / "velocity.png")
    fig.savefig(written[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return written


def report(run: Path, *, plots: bool = True) -> str:
    columns = read_telemetry(run / "telemetry.csv")
    if len(columns["time_s"]) == 0:
        raise ValueError(f"{run}: telemetry.csv has no rows")
    limit = _speed_limit(run)
    metrics = tracking_metrics(columns, speed_limit_m_s=limit)
    text = format_table2(metrics, title=f"{run.name}: tracking over the horizontal phase")
    if plots:
        for path in plot_run(run, columns, limit):
            text += f"\nwrote {path}"
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (runs/<id>)")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    status = 0
    for run in args.runs:
        try:
            print(report(run, plots=not args.no_plots))
        except (OSError, ValueError, KeyError) as exc:
            print(f"companion.report: {run}: {exc}", file=sys.stderr)
            status = 2
        print()
    return status


if __name__ == "__main__":
    sys.exit(main())
