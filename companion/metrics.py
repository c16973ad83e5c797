"""Table 2's metrics from a run's telemetry: RMSE, max and mean absolute error per axis over
the horizontal (inspection) phase, and the largest |v| per axis against the limit M."""

from __future__ import annotations

from typing import Any

import numpy as np

from companion.inspection import InspectionFlight

AXES = "xyz"


def tracking_metrics(columns: dict[str, np.ndarray], *, phase: str = "inspect",
                     speed_limit_m_s: tuple[float, float, float] = (0.5, 0.5, 0.5),
                     after_s: float | None = None) -> dict[str, Any]:
    """Metrics over the rows of one phase (and |v| over the whole armed flight).

    ``after_s``: only rows from that time on (e.g. the inspection leg after an object).
    A column no row filled (a run ended before the law's first step) counts as empty.
    """
    n = len(columns.get("time_s", ()))

    def col(name: str) -> np.ndarray:
        return columns[name] if name in columns else np.full(n, np.nan)

    rows = columns["phase"] == phase if "phase" in columns else np.zeros(n, bool)
    if after_s is not None:
        rows &= columns["time_s"] >= after_s
    out: dict[str, Any] = {"phase": phase, "samples": int(rows.sum())}
    if rows.any():
        t = columns["time_s"][rows]
        out["duration_s"] = float(t[-1] - t[0])
    for axis in AXES:
        err = col(f"err_{axis}")[rows]
        err = err[np.isfinite(err)]
        out[axis] = {
            "rmse_m": float(np.sqrt(np.mean(err**2))) if err.size else None,
            "max_abs_m": float(np.max(np.abs(err))) if err.size else None,
            "mean_abs_m": float(np.mean(np.abs(err))) if err.size else None,
        }
    flying = col("armed") > 0.5
    for i, axis in enumerate(AXES):
        v = np.abs(col(f"vel_{axis}")[flying])
        out[axis]["max_abs_speed_m_s"] = float(v.max()) if v.size else 0.0
        out[axis]["speed_limit_m_s"] = speed_limit_m_s[i]
    out["speed_limit_respected"] = all(
        out[a]["max_abs_speed_m_s"] < speed_limit_m_s[i] for i, a in enumerate(AXES))
    return out


def _speed_cell(speed_m_s: float, limit_m_s: float) -> str:
    """'0.209 < 0.5', or '0.888 > 0.5 (EXCEEDED)': never a passing look for a broken limit."""
    if speed_m_s < limit_m_s:
        return f"{speed_m_s:.3f} < {limit_m_s:g}"
    return f"{speed_m_s:.3f} >= {limit_m_s:g} (EXCEEDED)"


def format_table2(metrics: dict[str, Any], *, title: str = "Tracking (horizontal phase)",
                  reference: dict[str, dict[str, float]] | None = None) -> str:
    """Markdown table in the paper's layout, optionally with the paper's figures beside."""
    head = "| Axis | RMSE (m) | Max abs error (m) | Mean abs error (m) | max abs v (m/s) |"
    if reference:
        head += " paper RMSE | paper max | paper mean |"
    lines = [f"**{title}** ({metrics['samples']} samples)", "", head,
             "|" + "---|" * (head.count("|") - 1)]
    for axis in AXES:
        m = metrics[axis]
        line = (f"| {axis} | {_f(m['rmse_m'])} | {_f(m['max_abs_m'])} | {_f(m['mean_abs_m'])} "
                f"| {_speed_cell(m['max_abs_speed_m_s'], m['speed_limit_m_s'])} |")
        if reference:
            r = reference[axis]
            line += f" {r['rmse_m']:.3f} | {r['max_abs_m']:.3f} | {r['mean_abs_m']:.3f} |"
        lines.append(line)
    return "\n".join(lines)


def _f(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def inspection_summary(inspection: InspectionFlight, columns: dict[str, np.ndarray],
                       speed_limit_m_s: tuple[float, float, float]) -> dict[str, Any]:
    """What the interruption protocol did: objects, hover, captures, tracking after."""
    history = inspection.history
    approaches = [e.data for e in history if e.state == "APPROACH"]
    off_line = [e.data for e in history if e.data.get("on_line") is False]
    back = back_on_track_s([(e.time_s, e.text) for e in history])
    out: dict[str, Any] = {
        "states": [e.text for e in history], "approached": approaches, "off_line": off_line,
        "captures": [{"object_id": c.object_id, "index": c.index, "yaw_rad": c.yaw_rad,
                      "pos_enu_m": c.pos_enu_m.tolist()} for c in inspection.captures],
    }
    if inspection.hover_log:
        hover = np.array([p for _, p in inspection.hover_log])
        out["hover_mean_enu_m"] = hover.mean(axis=0).tolist()
        out["hover_std_enu_m"] = hover.std(axis=0).tolist()
        out["hover_target_enu_m"] = None if inspection.hover_target is None else \
            inspection.hover_target.tolist()
    if back is not None:
        out["after_object"] = tracking_metrics(columns, speed_limit_m_s=speed_limit_m_s,
                                               after_s=back)
    return out


def back_on_track_s(events: list[tuple[float, str]]) -> float | None:
    """When the protocol was back on TRACK after inspecting an object (first time)."""
    resumed = False
    for time_s, text in events:
        if text == "State: RESUME past the object":
            resumed = True
        elif resumed and text == "State: TRACK":
            return time_s
    return None
