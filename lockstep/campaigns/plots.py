"""Figures of a campaign from its rows: metric histograms and, for a sweep, metric vs input.

``plots/metrics.png``: a histogram of each headline metric over the completed flights.
``plots/sweep_<quantity>.png`` (when ``group_by`` names one numeric quantity): each
headline metric's median and 5-95 % band over the flights of each value.
Drawn with matplotlib's Figure (no pyplot, no display needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from lockstep.campaigns.spec import Campaign
from lockstep.campaigns.tables import HEADLINE, groups


def write_plots(campaign: Campaign, rows: list[dict[str, Any]], folder: Path) -> list[Path]:
    completed = [r for r in rows if r.get("status") == "completed"]
    shown = [m for m in HEADLINE if any(isinstance(r.get(m), int | float) and
                                        not isinstance(r.get(m), bool) for r in completed)]
    if not shown:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    written = [_histograms(campaign, completed, shown, folder / "metrics.png")]
    if len(campaign.group_by) == 1:
        name = campaign.group_by[0]
        if all(isinstance(r.get(name), int | float) for r in rows):
            written.append(_sweep(campaign, rows, name, shown, folder / f"sweep_{name}.png"))
    return written


def _grid(n: int) -> tuple[Figure, list[Any]]:
    cols = min(3, n)
    nrows = (n + cols - 1) // cols
    fig = Figure(figsize=(4.2 * cols, 3.0 * nrows), layout="constrained")
    axes = [fig.add_subplot(nrows, cols, i + 1) for i in range(n)]
    return fig, axes


def _histograms(campaign: Campaign, rows: list[dict[str, Any]], shown: list[str],
                path: Path) -> Path:
    fig, axes = _grid(len(shown))
    for ax, metric in zip(axes, shown, strict=True):
        x = np.array([float(r[metric]) for r in rows if r.get(metric) is not None])
        ax.hist(x, bins=min(30, max(5, len(x) // 5)), color="#4477aa")
        ax.set_title(metric, fontsize=9)
        ax.set_ylabel("flights")
    fig.suptitle(f"{campaign.name}: {campaign.controller}, {len(rows)} completed flights")
    fig.savefig(path, dpi=90)
    return path


def _sweep(campaign: Campaign, rows: list[dict[str, Any]], name: str, shown: list[str],
           path: Path) -> Path:
    by_value = groups((name,), [r for r in rows if r.get("status") == "completed"])
    values = np.array([k[0] for k in by_value], dtype=float)
    fig, axes = _grid(len(shown))
    for ax, metric in zip(axes, shown, strict=True):
        stats = []
        for members in by_value.values():
            x = np.array([float(r[metric]) for r in members if r.get(metric) is not None])
            stats.append(np.quantile(x, [0.05, 0.5, 0.95]) if x.size else [np.nan] * 3)
        q = np.array(stats).reshape(-1, 3)
        ax.fill_between(values, q[:, 0], q[:, 2], alpha=0.25, color="#4477aa",
                        label="5-95 %")
        ax.plot(values, q[:, 1], "o-", color="#4477aa", label="median")
        ax.set_title(metric, fontsize=9)
        ax.set_xlabel(name)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{campaign.name}: {campaign.controller}, by {name}")
    fig.savefig(path, dpi=90)
    return path
