"""Two campaign folders flown on the same seeds, compared flight by flight.

``python -m lockstep.campaigns.compare runs/scenario1-wind runs/scenario1-wind-cascade``
prints (and with ``--out`` writes as Markdown and CSV) for each headline metric the
mean over the seeds both completed, of A, of B, of the paired difference B - A, and in
how many of those flights B was lower. The seeds' drawn inputs must agree (same
quantities, same values) for the comparison to be fair; otherwise it is refused.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from lockstep.campaigns.tables import HEADLINE

COLUMNS = ("metric", "flights", "mean_a", "mean_b", "mean_b_minus_a", "std_b_minus_a",
           "b_lower")


def read_rows(folder: Path) -> dict[int, dict[str, Any]]:
    path = folder / "flights.jsonl"
    if not path.exists():
        raise SystemExit(f"{path}: no such file (run the campaign first)")
    return {int(r["seed"]): r for r in map(json.loads, path.read_text().splitlines())}


def inputs_of(folder: Path) -> list[str]:
    identity = json.loads((folder / "identity.json").read_text())
    return [d["name"] for d in identity["random"]]


def compare(a: Path, b: Path) -> tuple[str, str]:
    rows_a, rows_b = read_rows(a), read_rows(b)
    shared_inputs = sorted(set(inputs_of(a)) & set(inputs_of(b)))
    seeds = sorted(set(rows_a) & set(rows_b))
    differ = [s for s in seeds
              if any(rows_a[s].get(q) != rows_b[s].get(q) for q in shared_inputs)]
    if differ:
        raise SystemExit(f"seeds {differ[:5]} drew different inputs in the two campaigns: "
                         "not the same conditions")
    only = sorted(set(inputs_of(a)) ^ set(inputs_of(b)))
    both = [s for s in seeds if rows_a[s].get("status") == "completed" and
            rows_b[s].get("status") == "completed"]
    lines = [f"# {a.name} (A) against {b.name} (B)", "",
             f"{len(seeds)} seeds in both, {len(both)} completed by both; drawn alike: "
             f"{', '.join(shared_inputs) or '-'}"
             + (f"; in one campaign only: {', '.join(only)}" if only else "") + ".", "",
             "| metric | flights | A mean | B mean | B - A mean | B - A std | B lower |",
             "|---|---|---|---|---|---|---|"]
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for metric in HEADLINE:
        pairs = [(rows_a[s].get(metric), rows_b[s].get(metric)) for s in both]
        pairs = [(float(x), float(y)) for x, y in pairs if x is not None and y is not None]
        if not pairs:
            continue
        x, y = np.array(pairs).T
        d = y - x
        row = {"metric": metric, "flights": len(d), "mean_a": float(x.mean()),
               "mean_b": float(y.mean()), "mean_b_minus_a": float(d.mean()),
               "std_b_minus_a": float(d.std(ddof=1)) if len(d) > 1 else 0.0,
               "b_lower": int((d < 0).sum())}
        writer.writerow(row)
        lines.append(f"| {metric} | {len(d)} | {row['mean_a']:.4g} | {row['mean_b']:.4g} | "
                     f"{row['mean_b_minus_a']:+.4g} | {row['std_b_minus_a']:.3g} | "
                     f"{row['b_lower']}/{len(d)} |")
    return "\n".join(lines) + "\n", out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="results folder of campaign A")
    parser.add_argument("b", type=Path, help="results folder of campaign B")
    parser.add_argument("--out", type=Path, default=None,
                        help="write OUT.md and OUT.csv as well")
    args = parser.parse_args(argv)
    markdown, table = compare(args.a, args.b)
    print(markdown)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".md").write_text(markdown)
        args.out.with_suffix(".csv").write_text(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
