"""Campaign throughput: one worker, two process workers, a two-worker Dask LocalCluster.

A small Scenario 1 campaign (finite-time law, light wind, gusts and GPS noise; about
26 s simulated per flight) is flown into a fresh folder by each engine in turn, the
three alternating within each run so that they share the machine's load; reported are
the median over runs of flights per second, end to end (pool or cluster start
included, as a user waits for it) and in steady state (first flight to last), the
ratios to one worker within the same run, and the peak resident memory of a worker
process (ru_maxrss; for one worker, the campaign process itself).

    python -m bench.bench_campaign [--flights 8] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from lockstep.campaigns.spec import parse_campaign
from lockstep.campaigns.store import ResultStore

CAMPAIGN = """
name = "bench"
scenario = "scenario1"
controller = "finite-time"
flights = {flights}
first_seed = 1
[random]
wind_speed_m_s = {{ uniform = [0.0, 2.0] }}
wind_dir_rad = {{ uniform = [0.0, 6.283185307179586] }}
SIM_GUST_STD = {{ uniform = [0.0, 0.3] }}
SIM_GPS_NOISE = {{ uniform = [0.0, 0.003] }}
"""
CONFIGS = ("1 worker", "2 process workers", "Dask LocalCluster, 2 workers")


def _one(config: str, flights: int) -> dict[str, Any]:
    """Fly the campaign once with one configuration (in a fresh interpreter)."""
    from lockstep.campaigns.engines import run_flights

    campaign = parse_campaign(CAMPAIGN.format(flights=flights))
    cluster = client = None
    kwargs: dict[str, Any] = {"workers": 1}
    started = time.perf_counter()
    if config == "2 process workers":
        kwargs = {"workers": 2}
    elif config.startswith("Dask"):
        from distributed import Client, LocalCluster
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
        kwargs = {"engine": "dask", "workers": 2, "scheduler": cluster.scheduler_address}
    ends = []
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(Path(tmp) / "bench", campaign)
        store.open()
        for row in run_flights(campaign, campaign.seeds, **kwargs):
            assert row["status"] == "completed", row
            store.write_row(row)
            ends.append(time.perf_counter())
    total_s = ends[-1] - started
    if client is not None:
        peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
        peak_kib = max(peaks.values())
        client.close()
        cluster.close()
    elif kwargs["workers"] == 1:
        peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    else:  # the pool has shut down: its workers are waited-for children
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"flights_per_s": flights / total_s,
            "steady_flights_per_s": (flights - 1) / (ends[-1] - ends[0]),
            "peak_mib": peak_kib / 1024.0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=8)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--one", choices=CONFIGS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(_one(args.one, args.flights)))
        return 0
    results: dict[str, list[dict[str, Any]]] = {c: [] for c in CONFIGS}
    for _ in range(args.runs):
        for config in CONFIGS:
            out = subprocess.run([sys.executable, "-W", "ignore", "-m", "bench.bench_campaign",
                                  "--one", config, "--flights", str(args.flights)],
                                 check=True, capture_output=True, text=True).stdout
            results[config].append(json.loads(out.strip().splitlines()[-1]))
    base = results[CONFIGS[0]]
    print(f"Campaign throughput: Scenario 1, {args.flights} flights per campaign, median of "
          f"{args.runs} runs (ratios to one worker within each run)\n")
    print("| engine | flights/s end to end | ratio | flights/s steady | ratio | "
          "peak RSS per worker (MiB) |")
    print("|---|---|---|---|---|---|")
    for config in CONFIGS:
        r = results[config]
        med = statistics.median
        ratio = med(x["flights_per_s"] / b["flights_per_s"] for x, b in zip(r, base, strict=True))
        steady = med(x["steady_flights_per_s"] / b["steady_flights_per_s"]
                     for x, b in zip(r, base, strict=True))
        print(f"| {config} | {med(x['flights_per_s'] for x in r):.2f} | {ratio:.2f} | "
              f"{med(x['steady_flights_per_s'] for x in r):.2f} | {steady:.2f} | "
              f"{med(x['peak_mib'] for x in r):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
