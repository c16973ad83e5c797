"""Issue 15's figures: Scenario 1 N times on each real autopilot, from the documented
command lines (tests/real_autopilot/scenarios.py, the same flows the tier asserts on).

Per run: exit status, completed / landed / disarmed, the autopilot's armed state after,
true speed max per axis, true tilt max, tilt after landing, the leg RMSE per axis against
the estimate and against the truth, and on PX4 the same leg flown by PX4's own position
controller. Needs root (network namespaces) and PX4_SITL_DIR / ARDUPILOT_SITL; prints
why and exits 0 without them (``make bench`` runs every bench_*.py).

    sudo PX4_SITL_DIR=... ARDUPILOT_SITL=... .venv/bin/python -m bench.bench_real_autopilots \
        --runs 10 --out runs/bench_real_autopilots.json

About 70 s per PX4 run (SIH runs in real time) and 20-100 s per ArduPilot run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import traceback
from pathlib import Path

from missions.scenarios import PATH
from tests.real_autopilot.autopilots import (
    ardupilot_unavailable_reason,
    px4_unavailable_reason,
)
from tests.real_autopilot.flight import behind_px4_own
from tests.real_autopilot.netns import NetNamespace, netns_unavailable_reason
from tests.real_autopilot.scenarios import (
    ARDUPILOT_KINDS,
    ardupilot_scenario1,
    px4_scenario1,
)


def one_run(target: str, keep: Path | None = None) -> dict:
    """One flight; its run folders (telemetry, events, the simulator's truth) are kept
    under ``keep`` when given, else thrown away."""
    with NetNamespace() as ns, tempfile.TemporaryDirectory(prefix="bench-ra-") as tmp:
        where = Path(tmp) if keep is None else Path(tempfile.mkdtemp(prefix=f"{target}-",
                                                                     dir=keep))
        try:
            if target == "px4":
                outcome = px4_scenario1(ns, where)
            else:
                outcome = ardupilot_scenario1(ns, where, target)
        except Exception as exc:  # a run that breaks is a figure too
            return {"error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc()[-2000:]}
        s = outcome.result.summary
        return {"returncode": outcome.result.returncode,
                "completed": s.get("completed"), "landed": s.get("landed"),
                "disarmed": s.get("disarmed"), "armed_after": outcome.armed_at_end,
                "metrics_rmse_m": [s.get("metrics", {}).get(a, {}).get("rmse_m")
                                   for a in "xyz"],
                # the companion's last words: why it ended (holds, takeover, disarmed)
                "last_words": [line.split(": ", 1)[-1] for line in
                               outcome.result.output.strip().splitlines()[-2:]],
                **outcome.figures}


def passed(run: dict) -> bool:
    c = run.get("companion", {})
    if "error" in run or not c.get("true_speed_max_m_s"):
        return False
    ok = run["returncode"] == 0 and run["completed"] and not run["armed_after"]
    ok = ok and c["final_tilt_deg"] < 10 and c["true_tilt_max_deg"] <= 30
    ok = ok and all(v <= lim for v, lim in zip(c["true_speed_max_m_s"],
                                               PATH.axis_speed_limit_m_s, strict=True))
    own = run.get("px4_own")
    if own is not None:
        ok = ok and not behind_px4_own(c, own)
    elif all(r is not None for r in run["metrics_rmse_m"]):
        ok = ok and all(r <= 0.015 for r in run["metrics_rmse_m"])
    return bool(ok)


def _fmt(v, scale=1.0, nd=0) -> str:
    if v is None:
        return "-"
    return "/".join(f"{x * scale:.{nd}f}" for x in v)


def report(target: str, runs: list[dict]) -> str:
    lines = [f"\n== {target}: {sum(passed(r) for r in runs)}/{len(runs)} runs pass every check",
             "run | exit | completed | armed after | true speed max (m/s) | tilt max / after "
             "(deg) | leg RMSE est (mm) | leg RMSE true (mm) | PX4 own true (mm)"]
    for i, r in enumerate(runs):
        if "error" in r:
            lines.append(f"{i} | error: {r['error'][:150]}")
            continue
        c = r.get("companion", {})
        own = r.get("px4_own", {})
        lines.append(
            f"{i} | {r['returncode']} | {r['completed']} | {r['armed_after']} | "
            f"{_fmt(c.get('true_speed_max_m_s'), 1, 2)} | "
            f"{c.get('true_tilt_max_deg', float('nan')):.1f} / "
            f"{c.get('tilt_after_deg') or float('nan'):.1f} | "
            f"{_fmt(c.get('leg_est_rmse_mm'), 1, 1)} | {_fmt(c.get('leg_true_rmse_mm'))} | "
            f"{_fmt(own.get('leg_true_rmse_mm'))}")
    est = [r["companion"]["leg_est_rmse_mm"] for r in runs
           if "error" not in r and "leg_est_rmse_mm" in r.get("companion", {})]
    if est:
        med = [statistics.median(v[i] for v in est) for i in range(3)]
        lines.append(f"median leg RMSE against the estimate: {_fmt(med, 1, 1)} mm")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--targets", default="px4," + ",".join(ARDUPILOT_KINDS),
                        help="comma-separated: px4, " + ", ".join(ARDUPILOT_KINDS))
    parser.add_argument("--out", type=Path, default=None, help="all figures as JSON")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="keep every run's folders (telemetry, events, truth) under DIR")
    args = parser.parse_args()
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    reason = netns_unavailable_reason()
    if reason:
        print(f"bench_real_autopilots: skipped: {reason}")
        return
    results: dict[str, list[dict]] = {}
    for target in args.targets.split(","):
        why = px4_unavailable_reason() if target == "px4" else ardupilot_unavailable_reason()
        if why:
            print(f"bench_real_autopilots: {target} skipped: {why}")
            continue
        results[target] = []
        for i in range(args.runs):
            results[target].append(one_run(target, args.keep))
            print(f"{target} run {i}: {json.dumps(results[target][-1])[:400]}", flush=True)
        print(report(target, results[target]), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2))
    for target, runs in results.items():
        print(report(target, runs))


if __name__ == "__main__":
    main()
