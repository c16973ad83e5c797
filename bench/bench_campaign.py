"""Campaign throughput: one worker, two process workers, a two-worker Dask LocalCluster;
and the Scenario 2 campaign with camera and vision, extrapolated to 1000 flights.

A small Scenario 1 campaign (finite-time law, light wind, gusts and GPS noise; about
34 s simulated per flight) is flown into a fresh folder by each engine in turn, the
three alternating within each run so that they share the machine's load; reported are
the median over runs of flights per second, end to end (pool or cluster start
included, as a user waits for it) and in steady state (first flight to last), the
ratios to one worker within the same run, and the peak resident memory of a worker
process (ru_maxrss; for one worker, the campaign process itself).

Then ``lockstep/campaigns/examples/scenario2-objects.toml`` (an object on the line in
two flights of three, image, light, wind and GPS noise drawn) for ``--s2-flights``
seeds on two process workers, and again for a fifth of them: the wall time, the CPU
time its workers spent (their rusage: what the flights cost whatever else shares the
machine), the difference of the two CPU times per extra flight (what a flight costs
once the workers have started), hence flights per second per core, and what 1000
flights take on two cores with nothing else running: the pool's start plus 1000 x (CPU
s per flight) / 2. Target (issue 13): 1000 flights in at most 10 minutes on this 2-core
machine.

    python -m bench.bench_campaign [--flights 8] [--runs 3] [--s2-flights 40]
"""

from __future__ import annotations

import argparse
import json
import os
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
SCENARIO2 = "Scenario 2 campaign, 2 process workers"
SCENARIO2_FILE = Path(__file__).resolve().parent.parent / "lockstep" / "campaigns" / \
    "examples" / "scenario2-objects.toml"
TARGET_1000_S = 600.0


def _one(config: str, flights: int) -> dict[str, Any]:
    """Fly the campaign once with one configuration (in a fresh interpreter)."""
    from lockstep.campaigns.engines import run_flights

    if config == SCENARIO2:
        from lockstep.campaigns.spec import load_campaign
        campaign = load_campaign(SCENARIO2_FILE).with_flights(flights)
    else:
        campaign = parse_campaign(CAMPAIGN.format(flights=flights))
    cluster = client = None
    kwargs: dict[str, Any] = {"workers": 1}
    started = time.perf_counter()
    load_before = os.getloadavg()[0]
    if config in ("2 process workers", SCENARIO2):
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
        statuses: dict[str, int] = {}
        for row in run_flights(campaign, campaign.seeds, **kwargs):
            # A Scenario 2 flight may end incomplete (its row says why); none may fail.
            assert row["status"] != "error" and (config == SCENARIO2 or
                                                 row["status"] == "completed"), row
            statuses[row["status"]] = statuses.get(row["status"], 0) + 1
            store.write_row(row)
            ends.append(time.perf_counter())
    total_s = ends[-1] - started
    first_s = ends[0] - started
    if client is not None:
        peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
        peak_kib = max(peaks.values())
        client.close()
        cluster.close()
    elif kwargs["workers"] == 1:
        peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    else:  # the pool has shut down: its workers are waited-for children
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    usage = resource.getrusage(resource.RUSAGE_CHILDREN if kwargs["workers"] > 1 and
                               client is None else resource.RUSAGE_SELF)
    return {"flights_per_s": flights / total_s,
            "steady_flights_per_s": (flights - 1) / (ends[-1] - ends[0]),
            "peak_mib": peak_kib / 1024.0, "wall_s": total_s, "first_flight_s": first_s,
            "cpu_s": usage.ru_utime + usage.ru_stime,
            "load": (load_before + os.getloadavg()[0]) / 2.0, "statuses": statuses}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=8)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--s2-flights", type=int, default=40,
                        help="flights of the Scenario 2 campaign (0: skip it)")
    parser.add_argument("--one", choices=(*CONFIGS, SCENARIO2), help=argparse.SUPPRESS)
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
    if args.s2_flights > 0:
        scenario2(args.s2_flights)
    return 0


def scenario2(flights: int) -> None:
    def fly(n: int) -> dict[str, Any]:
        out = subprocess.run([sys.executable, "-W", "ignore", "-m", "bench.bench_campaign",
                              "--one", SCENARIO2, "--flights", str(n)],
                             check=True, capture_output=True, text=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    # Two sizes: the difference of their CPU times is what a flight costs once the
    # workers have started (interpreter, imports, compiled kernels loaded: paid once).
    small_n = max(2, flights // 5)
    small, r = fly(small_n), fly(flights)
    per_flight_s = (r["cpu_s"] - small["cpu_s"]) / (flights - small_n)
    projected_s = r["first_flight_s"] + 1000 * per_flight_s / 2.0
    print(f"\nScenario 2 campaign with camera and vision ({SCENARIO2_FILE.name}) on 2 process "
          f"workers: {small_n} and {flights} flights, load average {r['load']:.1f} during "
          "the larger run\n")
    print("| measure | value |")
    print("|---|---|")
    print(f"| wall time, {flights} flights | {r['wall_s']:.1f} s "
          f"({flights / r['wall_s']:.2f} flights/s on this machine as loaded) |")
    print(f"| pool start to the first row | {r['first_flight_s']:.1f} s |")
    print(f"| CPU time of the workers, {small_n} / {flights} flights | {small['cpu_s']:.1f} s / "
          f"{r['cpu_s']:.1f} s |")
    print(f"| CPU time per flight (the difference over {flights - small_n} flights) | "
          f"{per_flight_s:.2f} s |")
    print(f"| flights per second per core | {1.0 / per_flight_s:.2f} |")
    print(f"| peak RSS per worker | {r['peak_mib']:.0f} MiB |")
    print("| flights by status | " + ", ".join(f"{k} {v}" for k, v in sorted(
        r["statuses"].items())) + " |")
    verdict = "meets" if projected_s <= TARGET_1000_S else "misses"
    print(f"| 1000 flights on 2 free cores: start + 1000 x CPU per flight / 2 | "
          f"{projected_s / 60:.1f} min: {verdict} the {TARGET_1000_S / 60:.0f} min target |")


if __name__ == "__main__":
    sys.exit(main())
