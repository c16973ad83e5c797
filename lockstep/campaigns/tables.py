"""Aggregate tables of a campaign, computed from its rows only (Markdown and CSV)."""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from typing import Any

import numpy as np

from lockstep.campaigns.flight import WALL_CLOCK_COLUMNS
from lockstep.campaigns.spec import Campaign

STAT_COLUMNS = ("quantity", "kind", "n", "mean", "std", "min", "median", "p95", "max")
# The metrics a group table shows (those a campaign's rows have), in this order.
HEADLINE = ("rmse_x_m", "rmse_y_m", "rmse_z_m", "max_abs_err_x_m", "max_abs_err_y_m",
            "max_abs_err_z_m", "speed_limit_respected", "max_true_v_x_m_s",
            "max_true_v_y_m_s", "max_true_v_z_m_s", "min_clearance_est_m",
            "min_clearance_true_m", "triggered", "hover_error_m")
_NOT_STATS = {"seed", "status", "error", *WALL_CLOCK_COLUMNS}


def statistics_rows(rows: list[dict[str, Any]], names: list[str]) -> list[dict[str, Any]]:
    """One line per numeric or boolean column: n, mean, std, min, median, 95th pct, max."""
    out = []
    for name in names:
        values = [r[name] for r in rows if r.get(name) is not None]
        if not values or any(isinstance(v, str) for v in values):
            continue
        x = np.array([float(v) for v in values])
        kind = "rate" if all(isinstance(v, bool) for v in values) else "value"
        out.append({"quantity": name, "kind": kind, "n": len(x), "mean": float(x.mean()),
                    "std": float(x.std(ddof=1)) if len(x) > 1 else 0.0, "min": float(x.min()),
                    "median": float(np.median(x)), "p95": float(np.quantile(x, 0.95)),
                    "max": float(x.max())})
    return out


def summary_tables(campaign: Campaign, rows: list[dict[str, Any]]) -> tuple[str, str]:
    """(Markdown, CSV) of a campaign's rows. Only completed flights enter the statistics."""
    statuses = Counter(r.get("status") for r in rows)
    completed = [r for r in rows if r.get("status") == "completed"]
    inputs = [d.name for d in campaign.random]
    names: list[str] = []
    for r in rows:
        names += [k for k in r if k not in names and k not in _NOT_STATS]
    metrics = [n for n in names if n not in inputs]
    inputs_stats = statistics_rows(rows, inputs)
    metric_stats = statistics_rows(completed, metrics)
    lines = [f"# Campaign {campaign.name}", "",
             f"{campaign.controller} controller, perception {campaign.perception}, seeds "
             f"{campaign.first_seed}..{campaign.first_seed + campaign.flights - 1}: "
             f"{len(rows)} of {campaign.flights} flights flown; "
             f"{statuses['completed']} completed (landed and disarmed), "
             f"{statuses['incomplete']} incomplete, {statuses['crashed']} crashed, "
             f"{statuses['error']} errors.", ""]
    if "triggered" in names and "objects" in names:
        lines += [*_detection(completed), ""]
    lines += ["## Metrics (completed flights)", "", *_markdown(metric_stats), ""]
    if inputs_stats:
        lines += ["## Inputs drawn (all flights)", "", *_markdown(inputs_stats), ""]
    choices = [n for n in inputs if any(isinstance(r.get(n), str) for r in rows)]
    for name in choices:
        counts = Counter(str(r.get(name)) for r in rows)
        lines.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if campaign.group_by:
        lines += ["", f"## By {', '.join(campaign.group_by)} (means over completed flights)",
                  "", *_group_markdown(campaign.group_by, rows, metrics)]
    failed = [r for r in rows if r.get("status") != "completed"]
    if failed:
        lines += ["", "## Flights not completed", ""]
        lines += [f"- seed {r['seed']}: {r.get('status')}"
                  + (f" ({r.get('error') or r.get('crash') or r.get('outcome')})"
                     if r.get("error") or r.get("crash") or r.get("outcome") else "")
                  for r in failed[:50]]
        if len(failed) > 50:
            lines.append(f"- ... and {len(failed) - 50} more (flights.csv)")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=("section", *campaign.group_by, *STAT_COLUMNS),
                            lineterminator="\n", restval="")
    writer.writeheader()
    for section, stats in (("metric", metric_stats), ("input", inputs_stats)):
        for s in stats:
            writer.writerow({"section": section, **s})
    for key, members in groups(campaign.group_by, rows).items():
        done = [r for r in members if r.get("status") == "completed"]
        for s in statistics_rows(done, metrics):
            writer.writerow({"section": "group", **dict(zip(campaign.group_by, key,
                                                            strict=True)), **s})
    return "\n".join(lines).rstrip() + "\n", buf.getvalue()


def groups(names: tuple[str, ...], rows: list[dict[str, Any]]
           ) -> dict[tuple[Any, ...], list[dict[str, Any]]]:
    """Rows by their values of ``names``, in sorted order of those values."""
    out: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(n) for n in names), []).append(r)
    return dict(sorted(out.items(), key=lambda kv: [(isinstance(v, str), v) for v in kv[0]]))


def _group_markdown(names: tuple[str, ...], rows: list[dict[str, Any]],
                    metrics: list[str]) -> list[str]:
    shown = [m for m in HEADLINE if m in metrics]
    out = ["| " + " | ".join((*names, "flights", "completed", *shown)) + " |",
           "|" + "---|" * (len(names) + 2 + len(shown))]
    for key, members in groups(names, rows).items():
        done = [r for r in members if r.get("status") == "completed"]
        cells = [str(v) for v in key] + [str(len(members)), str(len(done))]
        for m in shown:
            values = [float(r[m]) for r in done if r.get(m) is not None]
            cells.append(_g(float(np.mean(values))) if values else "-")
        out.append("| " + " | ".join(cells) + " |")
    return out


def _detection(rows: list[dict[str, Any]]) -> list[str]:
    with_object = [r for r in rows if r.get("objects")]
    clean = [r for r in rows if not r.get("objects")]
    hits = sum(bool(r.get("triggered")) for r in with_object)
    false = sum(bool(r.get("triggered")) for r in clean)
    return ["| detection | value |", "|---|---|",
            f"| detection rate (object on the line) | {_pct(hits, len(with_object))} "
            f"({hits}/{len(with_object)}) |",
            f"| false triggers (clean flights) | {_pct(false, len(clean))} "
            f"({false}/{len(clean)}) |"]


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.1f} %" if n else "-"


def _markdown(stats: list[dict[str, Any]]) -> list[str]:
    if not stats:
        return ["(none)"]
    out = ["| quantity | n | mean | std | min | median | p95 | max |",
           "|---|---|---|---|---|---|---|---|"]
    for s in stats:
        if s["kind"] == "rate":
            out.append(f"| {s['quantity']} (fraction true) | {s['n']} | {s['mean']:.3f} | - | "
                       "- | - | - | - |")
        else:
            out.append(f"| {s['quantity']} | {s['n']} | " + " | ".join(
                _g(s[k]) for k in ("mean", "std", "min", "median", "p95", "max")) + " |")
    return out


def _g(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.4g}"
