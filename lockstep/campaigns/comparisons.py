"""The results section "the finite-time law against the cascade", from campaign folders.

``python -m lockstep.campaigns.comparisons`` flies (resumably) the comparison campaigns of
``lockstep/campaigns/examples/`` into ``runs/results/comparisons/`` at the sizes given,
then writes the section into docs/results.md (replacing it, the rest kept) and its
figures into docs/img/. ``tools/make_results.py --only comparisons`` does the same.
Every number in the section is computed from the folders' rows (``flights.jsonl``):

- both controllers on Scenarios 1 and 2, clean and outdoor, on the same seeds (the same
  conditions): each metric over each controller's completed flights, and the paired
  difference over the seeds both completed (``lockstep.campaigns.compare``'s pairing);
- sweeps over the mean wind (both controllers) and the companion link's delay (the law;
  the cascade flies on board), with a figure each;
- gamma2 = 0.86 (the paper's print) against 2 gamma1/(gamma1 + 1) (the default);
- the outdoor profile's figures, each with its source.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from lockstep.campaigns.spec import Campaign, load_campaign

EXAMPLES = Path(__file__).resolve().parent / "examples"
SECTION = "## Comparisons: the finite-time law against the cascade"
FT, CASCADE = "finite-time", "cascade"


@dataclass(frozen=True)
class Pair:
    title: str
    a: str  # the finite-time law's campaign file (stem, in EXAMPLES)
    b: str | None  # the cascade's on the same seeds, or the variant compared with a
    size: str  # which --size applies: clean, outdoor, vision, sweep
    note: str = ""  # what the campaigns are, for the section


PAIRS = (Pair("Scenario 1, clean", "scenario1-clean", "scenario1-clean-cascade", "clean"),
         Pair("Scenario 1, outdoor", "scenario1-outdoor", "scenario1-outdoor-cascade",
              "outdoor"),
         Pair("Scenario 2, clean", "scenario2-clean", "scenario2-clean-cascade", "clean"),
         Pair("Scenario 2, outdoor", "scenario2-outdoor", "scenario2-outdoor-cascade",
              "vision"))
SWEEPS = (
    ("wind_speed_m_s", "mean wind (m/s)",
     Pair("Wind, clean vehicle", "sweep-wind-clean", "sweep-wind-clean-cascade", "sweep",
          "The mean wind swept seed by seed, from any direction, Dryden gusts 0-0.6 m/s, and "
          "nothing else: a perfect estimate, the nominal mass, no motor loss, an instant "
          "link: how each controller rejects wind.")),
    ("wind_speed_m_s", "mean wind (m/s)",
     Pair("Wind, outdoor", "sweep-wind", "sweep-wind-cascade", "sweep",
          "The outdoor profile with the mean wind swept seed by seed (everything else "
          "drawn as in the profile).")),
    ("link_delay_s", "link delay, one way (s)",
     Pair("Link delay", "sweep-latency", None, "sweep",
          "The outdoor profile with the companion link's one-way delay swept seed by seed "
          "(10 ms jitter, 2 % loss, as in the profile).")))
GAMMA = (Pair("clean", "scenario1-clean", "scenario1-clean-gamma086", "clean"),
         Pair("outdoor", "scenario1-outdoor", "scenario1-outdoor-gamma086", "outdoor"))
SIZES = {"clean": 3, "outdoor": 40, "vision": 20, "sweep": 50}  # sweep: 10 per value

# (metric, label, better: "low" or "high"); rows without it are left out.
METRICS = (
    ("rmse_x_m", "RMSE x (m)", "low"), ("rmse_y_m", "RMSE y (m)", "low"),
    ("rmse_z_m", "RMSE z (m)", "low"), ("max_abs_err_x_m", "max error x (m)", "low"),
    ("max_abs_err_y_m", "max error y (m)", "low"), ("max_abs_err_z_m", "max error z (m)", "low"),
    ("settle_c1_2cm_s", "settling within 2 cm, corner 1: top of take-off (s)", "low"),
    ("settle_c2_2cm_s", "settling within 2 cm, corner 2: start of the inspection leg (s)", "low"),
    ("settle_c3_2cm_s", "settling within 2 cm, corner 3: end of the inspection leg (s)", "low"),
    ("settle_c4_2cm_s", "settling within 2 cm, corner 4: start of the landing (s)", "low"),
    ("settle_c1_10cm_s", "settling within 10 cm, corner 1: top of take-off (s)", "low"),
    ("settle_c2_10cm_s", "settling within 10 cm, corner 2: start of the inspection leg (s)", "low"),
    ("settle_c3_10cm_s", "settling within 10 cm, corner 3: end of the inspection leg (s)", "low"),
    ("settle_c4_10cm_s", "settling within 10 cm, corner 4: start of the landing (s)", "low"),
    ("corners_unsettled_2cm", "corners not settled within 2 cm (of 4)", "low"),
    ("corners_unsettled_10cm", "corners not settled within 10 cm (of 4)", "low"),
    ("v_margin_m_s", "velocity-limit margin, M - max true |v| (m/s) *", "high"),
    ("min_clearance_true_m", "minimum clearance to the conductor, true (m) *", "high"),
    ("mean_thrust", "mean thrust command (0..1)", "low"),
    ("thrust_std_inspect", "thrust command std, inspection leg", "low"),
    ("tilt_rms_inspect_deg", "tilt RMS, inspection leg (deg)", "low"),
    ("triggered", "object detected (fraction)", "high"),
    ("captures", "captures", "high"),
    ("hover_error_m", "hover error (m)", "low"),
    ("rmse_after_object_y_m", "RMSE y after the object (m)", "low"),
)
# Safety metrics: over every flight that took off (a flight that broke the limit or came
# close and then held is not completed, and must not drop out of these).
SAFETY = frozenset(("v_margin_m_s", "min_clearance_true_m"))
SWEEP_METRICS = (("completed", "completed (fraction of flights)"),
                 ("rmse_y_m", "RMSE y, inspection leg (m)"),
                 ("max_abs_err_y_m", "max error y (m)"),
                 ("v_margin_m_s", "velocity-limit margin (m/s)"),
                 ("min_clearance_true_m", "min clearance, true (m)"),
                 ("tilt_rms_inspect_deg", "tilt RMS (deg)"))

# The outdoor profile (scenario1-outdoor.toml): where each figure comes from.
PROFILE_SOURCES = {
    "SIM_EKF_POS_STD": "PX4 EKF2 under SIH against SIH's ground truth, two flights "
                       "(bench/px4_estimate_error.py; sitl/sensors.py ESTIMATOR_PROFILES"
                       "['gps']): 0.09-0.14 m N, 0.17-0.25 m E, 3-4 s correlation",
    "SIM_EKF_HGT_STD": "same measurement: 0.06-0.075 m, 1.5 s correlation",
    "SIM_EKF_VEL_STD": "same measurement: 0.13-0.18 m/s N, 0.26-0.35 m/s E, ~3 s",
    "SIM_EKF_VZ_STD": "same measurement: 0.09-0.10 m/s, ~1.3 s",
    "wind_speed_m_s": "judgement, not a measurement: a day one flies 1-2 m from a "
                      "conductor; small multirotors are rated to about 8-10 m/s (the sweep)",
    "wind_dir_rad": "any direction",
    "SIM_GUST_STD": "MIL-HDBK-1797 low-altitude light turbulence (sigma_w = 0.1 W20, "
                    "sigma_u about 1.5 sigma_w): about 15 % of the mean wind, i.e. up to "
                    "0.6 m/s at the 4 m/s maximum; drawn independently of the mean here",
    "SIM_GUST_L": "Dryden scale length near the ground (MIL-HDBK-1797 scales with "
                  "height; 5 m at 1-2 m above ground is a choice)",
    "SIH_MASS": "the issue's +-20 %: payload, battery (the companion keeps MPC_THR_HOVER "
                "and must learn the difference)",
    "SIH_IXX": "the issue's +-20 %", "SIH_IYY": "the issue's +-20 %",
    "SIH_IZZ": "the issue's +-20 %",
    "SIM_MOT_FAIL": "one motor (number 2) with reduced efficiency",
    "SIM_MOT_EFF": "judgement: a worn propeller or motor, 85-100 %; no measurement cited",
    "link_delay_s": "judgement: WiFi or a telemetry radio, 0-50 ms one way; no "
                    "measurement cited (150 ms is swept)",
    "link_jitter_s": "judgement, as the delay",
    "link_loss": "judgement, as the delay",
}


@dataclass(frozen=True)
class Suite:
    """What the section shows: campaign files (stems in ``examples``) paired up."""

    pairs: tuple[Pair, ...] = PAIRS
    sweeps: tuple[tuple[str, str, Pair], ...] = SWEEPS
    gamma: tuple[Pair, ...] = GAMMA
    examples: Path = EXAMPLES
    profile: str = "scenario1-outdoor"  # the outdoor profile's file


# What the numbers come from, read from the code and from replays (not computed; no
# figure here depends on a campaign's size).
MECHANISMS = [
    "Why, read from the code and from replayed flights (`python -m lockstep.campaign FILE "
    "--replay SEED`):", "",
    "- The SITL's cascade freezes its velocity integrator while on the ground "
    "(`sitl/autopilot.py`, `integrate=not self.on_ground`): a vehicle heavier than "
    "MPC_THR_HOVER assumes does not lift off on the proportional term alone, and "
    "COM_DISARM_PRFLT disarms it on the pad. PX4 itself learns the hover thrust; this is "
    "the SITL's cascade, not PX4's.",
    "- The cascade accepts a waypoint within NAV_ACC_RAD = 0.05 m (lab scale; PX4's default "
    "is metres): with a GPS-grade estimate and gusts it seldom gets that close, hovers on, "
    "and the true position wanders with the estimate's error until the time limit or the "
    "conductor (seed 4 of `scenario1-outdoor-cascade`: over 50 s at the take-off "
    "waypoint, the true position up to 0.75 m from it).",
    "- The cascade has no clearance rule; the companion holds when its estimate comes "
    "within 0.3 m of the conductor (`companion/clearance.py`). Part of the difference in "
    "crashes is that rule, not the control law.",
    "- The law's speed governor acts on the *estimated* velocity; the velocity the law "
    "flies on (the estimate's position, differentiated and filtered) is off the truth by "
    "0.08 m/s std on the gps profile (0.28 m/s at p99.9). Held at M - 0.1 m/s the true "
    "speed passed M = 0.5 m/s in 8 of 20 outdoor flights of each scenario (up to 0.599 "
    "m/s): each time the law was catching up (0.34-0.45 m/s against a 0.2 m/s reference) "
    "while the estimate's error ran the same way. The governor now holds M - 3 sigma_v "
    "(0.245 m/s horizontally, `ControllerConfig.speed_margin_m_s`, "
    "`companion/control_law.py`) on the speed the commanded acceleration will reach: 0 of "
    "20 and 0 of 20 flights above M on the same seeds (largest true speed 0.472 and 0.478 "
    "m/s), all completed; over Scenario 1's 40 seeds 1 flight against 16 (seed 25, 0.567 "
    "m/s on the slanted descent: the estimate's position error swept 0.45 m in 2 s, up to "
    "0.33 m/s, while the estimated speed stayed within L). The price is catch-up: "
    "behind the reference the vehicle gains "
    "at most 0.045 m/s on the leg (Scenario 1 RMSE y against the estimate 47.6 to 75.6 "
    "mm, against the truth 166 to 181 mm, means over the 20 flights; 3 sigma_v is the "
    "smallest multiple that kept all 40 flights below M: 2.5 left 1 and 4 above it, 2 "
    "left 8 and 6), and in the outdoor wind sweep at 6 m/s the vehicle blown off in the "
    "take-off and the climb comes back too slowly for the pilot's 0.5 m tracking bound "
    "(6 of 10 completed before, 0 of 10 now, held 3.6-8.2 s into the flight; 5-6 of 10 "
    "broke M either way). Campaign "
    "flights tell the companion the kind of estimate their SITL flies "
    "(`lockstep/campaigns/flight.py` `declared_estimate`, as `--estimate` does): a "
    "perfect estimate gets mocap's margin (L = 0.494 m/s).",
    "- Scenario 2 outdoors: APPROACH waits for the vehicle within `hover_tolerance_m` = "
    "0.03 m of the hover point, which follows the object's fix as the estimate wanders; "
    "after `settle_timeout_s` (5 s) 0.10 m is enough and after `approach_timeout_s` "
    "(20 s) the object is given up (`companion/inspection.py`). Campaigns flown before "
    "that rule waited for ever (seed 6 of `scenario2-outdoor`: APPROACH at 15.8 s, "
    "nothing more until the 120 s limit).",
    "- Where one controller completed no flight, a table has no pairs: the clean-vehicle "
    "wind sweep is then the comparison of the two laws in wind.",
]


def _shown(path: Path) -> str:
    """A folder as the section names it: relative to the repository when inside it."""
    repo = Path(__file__).resolve().parents[2]
    try:
        return str(path.resolve().relative_to(repo)) + "/"
    except ValueError:
        return path.name + "/"


def campaign_of(suite: Suite, stem: str, flights: int) -> Campaign:
    return load_campaign(suite.examples / f"{stem}.toml").with_flights(flights)


def fly_all(runs: Path, sizes: dict[str, int], *, suite: Suite = Suite(),
            workers: int | None = None, quiet: bool = False) -> None:
    """Fly every campaign the section needs (a finished one is skipped: resumable)."""
    from lockstep.campaigns.run import run_campaign

    wanted: dict[str, int] = {}
    for pair in (*suite.pairs, *(p for _, _, p in suite.sweeps), *suite.gamma):
        for stem in (pair.a, pair.b):
            if stem is not None:
                wanted[stem] = max(wanted.get(stem, 0), sizes[pair.size])
    for stem, flights in wanted.items():
        campaign = campaign_of(suite, stem, flights)
        run_campaign(campaign, runs / campaign.name, workers=workers, quiet=quiet)


def read_rows(folder: Path, flights: int | None = None) -> list[dict[str, Any]]:
    path = folder / "flights.jsonl"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file (fly the campaign first)")
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    rows.sort(key=lambda r: r["seed"])
    return rows[:flights] if flights else rows


def _value(row: dict[str, Any], metric: str) -> float | None:
    v = row.get(metric)
    if v is None or isinstance(v, str):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _f(x: float | None, digits: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def status_line(rows: list[dict[str, Any]]) -> str:
    c = Counter(r.get("status") for r in rows)
    return (f"{c['completed']}/{len(rows)} completed, {c['incomplete']} incomplete, "
            f"{c['crashed']} crashed, {c['error']} errors")


def pair_table(rows_a: list[dict[str, Any]], rows_b: list[dict[str, Any]],
               name_a: str, name_b: str) -> list[str]:
    """Per metric: A's and B's mean over their completed flights, and over the seeds both
    completed the paired mean B - A and in how many B did better."""
    lines = [f"| metric | {name_a} mean (n) | {name_b} mean (n) | paired {name_b} - {name_a} "
             f"(seeds both completed) | {name_b} better |", "|---|---|---|---|---|"]
    for metric, label, better in METRICS:
        if metric in SAFETY:
            done_a = {r["seed"]: r for r in _flew(rows_a)}
            done_b = {r["seed"]: r for r in _flew(rows_b)}
        else:
            done_a = {r["seed"]: r for r in rows_a if r.get("status") == "completed"}
            done_b = {r["seed"]: r for r in rows_b if r.get("status") == "completed"}
        both = sorted(set(done_a) & set(done_b))
        xa = [v for r in done_a.values() if (v := _value(r, metric)) is not None]
        xb = [v for r in done_b.values() if (v := _value(r, metric)) is not None]
        if not xa and not xb:
            continue
        pairs = [(_value(done_a[s], metric), _value(done_b[s], metric)) for s in both]
        pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
        diff = "-"
        wins = "-"
        if pairs:
            d = np.array([y - x for x, y in pairs])
            diff = f"{_f(float(d.mean()))} (n {len(d)})"
            won = int((d < 0).sum() if better == "low" else (d > 0).sum())
            tied = int((d == 0).sum())
            wins = f"{won}/{len(d)}" + (f" ({tied} tied)" if tied else "")
        lines.append(f"| {label} | {_f(float(np.mean(xa))) if xa else '-'} ({len(xa)}) | "
                     f"{_f(float(np.mean(xb))) if xb else '-'} ({len(xb)}) | {diff} | {wins} |")
    return lines


def not_completed(rows: list[dict[str, Any]]) -> list[str]:
    """Why flights did not complete: each reason with its count."""
    reasons = Counter()
    for r in rows:
        if r.get("status") == "completed":
            continue
        why = r.get("crash") or r.get("outcome") or r.get("error") or \
            f"not finished after {r.get('flight_time_s', 0):g} s"
        reasons[_reason_class(str(why))] += 1
    return [f"{n} x {why}" for why, n in reasons.most_common()]


def _reason_class(why: str) -> str:
    """A reason without its per-flight numbers, so that alike ones are counted together."""
    import re
    return re.sub(r"-?\d+\.\d+", "#", why)


def mean_of(rows: list[dict[str, Any]], key: str) -> float | None:
    x = [v for r in rows if (v := _value(r, key)) is not None]
    return float(np.mean(x)) if x else None


def sweep_stats(rows: list[dict[str, Any]], quantity: str
                ) -> dict[float, dict[str, tuple[float, float, float] | None]]:
    """Per value of the swept quantity: (5 %, median, 95 %) of each sweep metric over the
    completed flights; 'completed' as a fraction of all flights (three times)."""
    by: dict[float, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(float(r[quantity]), []).append(r)
    out: dict[float, dict[str, tuple[float, float, float] | None]] = {}
    for value, members in sorted(by.items()):
        done = [r for r in members if r.get("status") == "completed"]
        frac = len(done) / len(members)
        stats: dict[str, tuple[float, float, float] | None] = {"completed": (frac, frac, frac)}
        for metric, _ in SWEEP_METRICS[1:]:
            over = _flew(members) if metric in SAFETY else done
            x = np.array([v for r in over if (v := _value(r, metric)) is not None])
            stats[metric] = tuple(float(q) for q in np.quantile(x, [0.05, 0.5, 0.95])) \
                if x.size else None
        out[value] = stats
    return out


def sweep_figure(series: dict[str, dict[float, dict[str, Any]]], quantity_label: str,
                 title: str, path: Path) -> Path:
    """Each sweep metric against the swept value, one line (median) and band (5-95 %) per
    controller."""
    fig = Figure(figsize=(12.6, 6.0), layout="constrained")
    colours = {FT: "#4477aa", CASCADE: "#cc6677"}
    for i, (metric, label) in enumerate(SWEEP_METRICS):
        ax = fig.add_subplot(2, 3, i + 1)
        for name, stats in series.items():
            values = np.array(list(stats))
            q = np.array([stats[v][metric] if stats[v][metric] is not None else [np.nan] * 3
                          for v in stats], dtype=float).reshape(-1, 3)
            colour = colours.get(name, "#228833")
            if metric != "completed":
                ax.fill_between(values, q[:, 0], q[:, 2], alpha=0.2, color=colour)
            ax.plot(values, q[:, 1], "o-", color=colour, label=name)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel(quantity_label, fontsize=8)
        if metric == "completed":
            ax.set_ylim(-0.05, 1.05)
        if metric == "v_margin_m_s":
            ax.axhline(0.0, color="k", lw=0.8)
    fig.axes[0].legend(fontsize=8)
    fig.suptitle(f"{title}: median and 5-95 % per value over the completed flights "
                 "(margin, clearance: every flight that took off)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    return path


def sweep_table(series: dict[str, dict[float, dict[str, Any]]], counts: dict[str, Counter],
                quantity_label: str) -> list[str]:
    names = list(series)
    head = f"| {quantity_label} | " + " | ".join(
        f"{n}: completed | {n}: RMSE y median (m) | {n}: max err y median (m) | "
        f"{n}: v margin, 5th pct (m/s) | {n}: clearance, 5th pct (m)" for n in names) + " |"
    lines = [head, "|" + "---|" * (1 + 5 * len(names))]
    for value in sorted({v for s in series.values() for v in s}):
        cells = [f"{value:g}"]
        for n in names:
            s = series[n].get(value)
            if s is None:
                cells += ["-"] * 5
                continue
            done = round(s["completed"][0] * counts[n][value])
            cells.append(f"{done}/{counts[n][value]}")
            for metric, k in (("rmse_y_m", 1), ("max_abs_err_y_m", 1), ("v_margin_m_s", 0),
                              ("min_clearance_true_m", 0)):
                q = s[metric]
                cells.append(_f(q[k], 3) if q else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def sweep_failures(series: dict[str, list[dict[str, Any]]], quantity: str,
                   label: str) -> list[str]:
    """Per controller and swept value: why flights did not complete, and when they ended."""
    out = []
    for name, rows in series.items():
        by: dict[float, list[dict[str, Any]]] = {}
        for r in rows:
            if r.get("status") != "completed":
                by.setdefault(float(r[quantity]), []).append(r)
        for value, failed in sorted(by.items()):
            times = [float(r.get("flight_time_s") or 0.0) for r in failed]
            out.append(f"- {name}, {label} {value:g}: {'; '.join(not_completed(failed))} "
                       f"(flights ended {min(times):.1f}-{max(times):.1f} s after the start)")
    return out or ["- every flight completed"]


def profile_table(campaign: Campaign) -> list[str]:
    lines = ["| quantity | value in the profile | source |", "|---|---|---|"]
    for name, value in campaign.params.items():
        lines.append(f"| {name} | {value:g} | {PROFILE_SOURCES.get(name, '**no source given**')} |")
    for d in campaign.random:
        a = d.args
        shown = f"uniform {a[0]:g} to {a[1]:g}" if d.kind == "uniform" else \
            f"{a[0]:g}" if d.kind == "value" else f"{d.kind} {list(a)}"
        lines.append(f"| {d.name} | {shown} | "
                     f"{PROFILE_SOURCES.get(d.name, '**no source given**')} |")
    return lines


def section(runs: Path, sizes: dict[str, int], img_dir: Path, img_rel: str, *,
            suite: Suite = Suite()) -> str:
    """The Markdown section from the campaign folders in ``runs`` (and its figures)."""
    text = [SECTION, "",
            f"Generated on {time.strftime('%Y-%m-%d')} by `python tools/make_results.py "
            "--only comparisons` (`lockstep/campaigns/comparisons.py`) from the campaign "
            f"folders in `{_shown(runs)}`: one row per flight, "
            "every figure below computed from them. Campaign files: "
            "`lockstep/campaigns/examples/` (the names below). Sizes this time: "
            + ", ".join(f"{k} {v} seeds" for k, v in sizes.items())
            + " (clean flights are deterministic: every seed flies the same flight). Both "
            "controllers fly the same seeds, so the same wind, gusts, mass, inertia, motor "
            "and estimator errors; the cascade has no companion link (it flies on board) "
            "and no vision (the cascade on Scenario 2 flies the mission only).", "",
            "Metrics (`lockstep/campaigns/flight.py`): RMSE and max error per axis over the "
            "inspection leg, each pilot against its own reference (Table 2's way); "
            "settling after a corner: the time until the estimate stays within 2 cm (and "
            "10 cm) of the *planned* straight segment (the mission's geometry, the same "
            "yardstick for both; judged for at most 5 s and until 0.15 m short of the "
            "segment's end; "
            "'not settled' if still outside then); velocity-limit margin: M = 0.5 m/s minus "
            "the largest true |v| on any axis (negative: the limit broken); clearance: the "
            "true centre of mass to the conductor's axis; effort: the commanded collective "
            "thrust (0..1 of full) and the true tilt. A metric's mean is over the flights "
            "that completed (landed and disarmed at the mission's end), but the two marked * "
            "(safety) are over every flight that took off, since a flight that broke the "
            "limit and then held is not completed; the paired difference over the seeds "
            "both completed (took off, for *). The sweeps' figures and tables alike.", ""]
    text += ["### In short (computed from the rows below)", "",
             *summary_lines(runs, sizes, suite), "", *MECHANISMS, ""]
    for pair in suite.pairs:
        n = sizes[pair.size]
        rows_a = read_rows(runs / pair.a, n)
        rows_b = read_rows(runs / pair.b, n) if pair.b else []
        text += [f"### {pair.title} (`{pair.a}` against `{pair.b}`, {n} seeds)", "",
                 f"- {FT}: {status_line(rows_a)}"
                 + (f"; not completed: {'; '.join(not_completed(rows_a))}"
                    if not_completed(rows_a) else ""),
                 f"- {CASCADE}: {status_line(rows_b)}"
                 + (f"; not completed: {'; '.join(not_completed(rows_b))}"
                    if not_completed(rows_b) else ""), ""]
        text += never_took_off(rows_b)
        text += [*pair_table(rows_a, rows_b, FT, CASCADE), ""]
    for quantity, label, pair in suite.sweeps:
        n = sizes[pair.size]
        series = {FT: read_rows(runs / pair.a, n)}
        if pair.b:
            series[CASCADE] = read_rows(runs / pair.b, n)
        stats = {k: sweep_stats(v, quantity) for k, v in series.items()}
        counts = {k: Counter(float(r[quantity]) for r in v) for k, v in series.items()}
        name = f"compare_{pair.a}.png"
        sweep_figure(stats, label, f"{pair.title} sweep", img_dir / name)
        text += [f"### {pair.title} sweep (`{pair.a}`"
                 + (f" and `{pair.b}`" if pair.b else "") + f", {n} seeds)", "",
                 pair.note + ("" if pair.b else " The cascade flies on board (no link): "
                              "its outdoor Scenario 1 campaign above is its reference."), "",
                 *sweep_table(stats, counts, label), "",
                 *sweep_failures(series, quantity, label), "",
                 f"![{pair.title} sweep]({img_rel}/{name})", ""]
    text += ["### gamma2: the paper's printed 0.86 against 2 gamma1/(gamma1 + 1) = 0.8764", "",
             "The default is the paper's condition (`companion/control_law.py`); the paper's "
             "simulation printed 0.86. Same seeds, Scenario 1.", ""]
    for pair in suite.gamma:
        n = sizes[pair.size]
        rows_a, rows_b = read_rows(runs / pair.a, n), read_rows(runs / pair.b, n)
        text += [f"**{pair.title}** (`{pair.a}` against `{pair.b}`, {n} seeds): formula "
                 f"{status_line(rows_a)}; 0.86 {status_line(rows_b)}", "",
                 *pair_table(rows_a, rows_b, "formula", "0.86"), ""]
    text += ["### The outdoor profile and where each figure comes from", "",
             f"`lockstep/campaigns/examples/{suite.profile}.toml` (Scenario 2's and the "
             "sweeps' files build on it with `base`):", "",
             *profile_table(load_campaign(suite.examples / f"{suite.profile}.toml")), "",
             "Not in the profile yet: attitude (IMU) noise (SIM_ATT_NOISE; no measured "
             "figure in the repository) and the estimator's delay (the SITL's estimate "
             "has correlated errors, not lag).", ""]
    return "\n".join(text) + "\n"


def _paired(rows_a: list[dict[str, Any]], rows_b: list[dict[str, Any]], metric: str
            ) -> tuple[np.ndarray, np.ndarray]:
    """``metric`` of A and of B on the seeds both completed."""
    a = {r["seed"]: r for r in rows_a if r.get("status") == "completed"}
    b = {r["seed"]: r for r in rows_b if r.get("status") == "completed"}
    pairs = [(_value(a[s], metric), _value(b[s], metric)) for s in sorted(set(a) & set(b))]
    pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
    return (np.array([x for x, _ in pairs]), np.array([y for _, y in pairs]))


def _flew(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The flights that left the ground (a margin and a clearance mean something)."""
    return [r for r in rows if r.get("status") != "error" and
            (r.get("flight_time_s") or 0) > 0 and "(reached item0)" not in
            str(r.get("outcome", ""))]


def _done(rows: list[dict[str, Any]]) -> str:
    return f"{sum(r.get('status') == 'completed' for r in rows)}/{len(rows)}"


def summary_lines(runs: Path, sizes: dict[str, int], suite: Suite) -> list[str]:
    """The headline numbers, each sentence computed from the folders' rows."""
    out = []
    for pair in suite.pairs:
        if pair.b is None:
            continue
        n = sizes[pair.size]
        a, b = read_rows(runs / pair.a, n), read_rows(runs / pair.b, n)
        line = f"- {pair.title}: completed {_done(a)} ({FT}) and {_done(b)} ({CASCADE})"
        xa, xb = _paired(a, b, "rmse_y_m")
        if xa.size:
            ma, mb = _paired(a, b, "max_abs_err_y_m")
            line += (f"; on the {xa.size} seeds both completed, RMSE y {1e3 * xa.mean():.1f} "
                     f"against {1e3 * xb.mean():.1f} mm (the law lower in "
                     f"{int((xa < xb).sum())}), max error y {1e3 * ma.mean():.1f} against "
                     f"{1e3 * mb.mean():.1f} mm")
            sa, sb = _paired(a, b, "settle_max_2cm_s")
            if sa.size:
                line += (f", slowest corner settling (2 cm) {sa.mean():.2f} against "
                         f"{sb.mean():.2f} s")
        for name, rows in ((FT, a), (CASCADE, b)):
            flew = _flew(rows)
            broke = [r for r in flew if (_value(r, "v_margin_m_s") or 0.0) < 0.0]
            clear = [v for r in flew if (v := _value(r, "min_clearance_true_m")) is not None]
            if flew:
                line += (f"; {name}: speed limit broken (true speed) in {len(broke)}/"
                         f"{len(flew)} flights that took off, closest true approach to the "
                         f"conductor {min(clear):.2f} m" if clear else "")
        crashed = sum(r.get("status") == "crashed" for r in a + b)
        line += f"; {crashed} crashes." if crashed else "; no crash."
        if any("triggered" in r for r in a):
            tried = [r for r in a if r.get("objects") and "triggered" in r]
            found = sum(bool(r.get("triggered")) for r in tried)
            inspected = sum((r.get("captures") or 0) >= 4 for r in tried)
            finished = sum((r.get("captures") or 0) >= 4 and r.get("status") == "completed"
                           for r in tried)
            hover = [v for r in tried if (v := _value(r, "hover_error_m")) is not None]
            line += (f" The law's vision found the object in {found}/{len(tried)} flights, "
                     f"{inspected} took the protocol's four images, {finished} of them also "
                     "completed" + (f"; hover error median {1e3 * np.median(hover):.1f} mm"
                                    if hover else "") + " (the cascade has no vision).")
        out.append(line)
    for quantity, label, pair in suite.sweeps:
        n = sizes[pair.size]
        for stem, name in ((pair.a, FT), (pair.b, CASCADE)):
            if stem is None:
                continue
            stats = sweep_stats(read_rows(runs / stem, n), quantity)
            cells = ", ".join(f"{v:g}: {100 * s['completed'][0]:.0f} %" for v, s in
                              stats.items())
            medians = ", ".join(f"{v:g}: {1e3 * st['rmse_y_m'][1]:.1f}" for v, st in
                                stats.items() if st["rmse_y_m"] is not None)
            out.append(f"- {pair.title} sweep, {name}: completed per {label}: {cells}"
                       + (f"; RMSE y median (mm) of the completed: {medians}" if medians
                          else "") + ".")
    for pair in suite.gamma:
        n = sizes[pair.size]
        a, b = read_rows(runs / pair.a, n), read_rows(runs / pair.b, n)
        xa, xb = _paired(a, b, "rmse_y_m")
        if xa.size:
            d = xb - xa
            sem = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0
            out.append(f"- gamma2 = 0.86 against 0.8764, {pair.title}: completed {_done(b)} "
                       f"against {_done(a)}; RMSE y {1e3 * xb.mean():.2f} against "
                       f"{1e3 * xa.mean():.2f} mm, paired difference {1e3 * d.mean():+.3f} "
                       f"+- {1e3 * sem:.3f} mm (standard error, {d.size} seeds).")
    return out


def never_took_off(rows: list[dict[str, Any]]) -> list[str]:
    """The cascade's flights disarmed on the pad: how heavy the vehicle was in them."""
    stuck = [r for r in rows if "(reached item0)" in str(r.get("outcome", ""))]
    if not stuck:
        return []
    masses = [float(r["SIH_MASS"]) for r in stuck if r.get("SIH_MASS") is not None]
    others = [float(r["SIH_MASS"]) for r in rows if r not in stuck and r.get("SIH_MASS")]
    if not masses:
        return []
    return [f"The cascade never left the pad in {len(stuck)} flights (disarmed by "
            f"COM_DISARM_PRFLT): their mass {min(masses):.2f}-{max(masses):.2f} kg, the "
            f"other flights' {min(others):.2f}-{max(others):.2f} kg, MPC_THR_HOVER being "
            "set for 1.5 kg." if others else
            f"The cascade never left the pad in {len(stuck)} flights.", ""]


def write_section(md: Path, body: str) -> None:
    """Replace (or insert, before "## Real photographs") this section of md."""
    text = md.read_text() if md.is_file() else ""
    start = text.find(SECTION)
    if start >= 0:
        end = text.find("\n## ", start + len(SECTION))
        rest = text[end + 1:] if end >= 0 else ""
        text = text[:start] + body + ("\n" + rest if rest else "")
    else:
        at = text.find("## Real photographs")
        text = (text[:at] + body + "\n" + text[at:]) if at >= 0 else \
            text.rstrip("\n") + "\n\n" + body
    md.write_text(text)


def main(argv: list[str] | None = None) -> int:
    repo = Path(__file__).resolve().parents[2]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=repo / "runs" / "results" / "comparisons")
    parser.add_argument("--md", type=Path, default=repo / "docs" / "results.md")
    parser.add_argument("--img", type=Path, default=repo / "docs" / "img")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--no-fly", action="store_true",
                        help="only regenerate the section from the folders as they are")
    for key, n in SIZES.items():
        parser.add_argument(f"--{key}", type=int, default=n, help=f"seeds per {key} cell")
    args = parser.parse_args(argv)
    sizes = {k: getattr(args, k) for k in SIZES}
    if not args.no_fly:
        fly_all(args.runs, sizes, workers=args.workers)
    rel = Path("img") if args.img.resolve().parent == args.md.resolve().parent else args.img
    write_section(args.md, section(args.runs, sizes, args.img, str(rel)))
    print(f"wrote the comparisons section of {args.md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
