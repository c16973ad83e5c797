"""Seeded flight campaigns through the lockstep runner, and the paper's Table 3.

``python -m lockstep.campaign FILE.toml`` flies a campaign file (scenario, controller,
randomised quantities; ``lockstep.campaigns``, docs/campaigns.md) on a process pool or
Dask, resumably, into ``runs/<name>/``. Without a file, the built-in campaign below.

``python -m lockstep.campaign --objects 200 --clean 200`` flies runs whose object kind,
size, colour and position, lighting, image noise, wind and GPS noise are drawn from the
ranges below (seeded: every run is reproducible from its seed), half with a foreign
object on the line and half without, and writes ``runs/<campaign>/runs.csv`` (one row
per run) and ``summary.md`` (detection rate, false triggers, hover error distribution,
velocity-limit violations), both computed from the rows.

``python -m lockstep.campaign --table3`` flies the paper's ten runs (nominal
conditions, run 3 in low light) and writes Table 3 as Markdown and CSV.

Ranges (objects on the conductor of the Scenario 2 world, line along y at x = 1.2):
    kind        vegetation, debris, plastic_bag, kite, bird_nest (uniform)
    size        0.08 .. 0.25 m (uniform)
    position    y in 0.55 .. 1.15 m along the inspected segment [0, 1.5]
    brightness  0.35 .. 1.2;  image noise std 0 .. 6 grey levels;  blur 0 .. 1.5 px
    wind        0 .. 1.5 m/s, any direction;  gusts std 0 .. 0.4 m/s
    GPS noise   0 .. 5 mm (white)
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import statistics
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.inspection import InspectionConfig
from companion.metrics import back_on_track_s
from lockstep.campaigns.engines import ENGINES, default_workers
from lockstep.campaigns.run import replay, run_campaign
from lockstep.campaigns.spec import CampaignError, load_campaign
from lockstep.runner import RunResult, fly_finite_time
from lockstep.scenes import scene_from_world
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from missions.world import ForeignObject, World, WorldError, load_world, world_path

KINDS = ("vegetation", "debris", "plastic_bag", "kite", "bird_nest")
COLOURS = {"vegetation": (52, 96, 38), "debris": (96, 84, 70), "plastic_bag": (228, 228, 236),
           "kite": (210, 40, 40), "bird_nest": (120, 92, 60)}
PerceptionFactory = Callable[[World], Callable]


@dataclass(frozen=True)
class RunSpec:
    seed: int
    object_kind: str | None  # None: a clean run
    object_size_m: float = 0.15
    object_y_m: float = 0.9
    brightness: float = 1.0
    noise_std: float = 0.0
    blur_px: float = 0.0
    wind_speed_m_s: float = 0.0
    wind_dir_rad: float = 0.0
    gust_std_m_s: float = 0.0
    gps_noise_m: float = 0.0
    world: str = "scenario2"


def draw_specs(n_objects: int, n_clean: int, seed: int = 2026,
               world: str = "scenario2") -> list[RunSpec]:
    """Run specifications with the stated ranges; run i has seed base + i; ``world``: the
    bundled Scenario 2 world they fly over (its object replaced by the run's)."""
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n_objects + n_clean):
        kind = str(rng.choice(KINDS)) if i < n_objects else None
        specs.append(RunSpec(
            seed=seed * 1000 + i, object_kind=kind,
            object_size_m=float(rng.uniform(0.08, 0.25)), object_y_m=float(rng.uniform(0.55, 1.15)),
            brightness=float(rng.uniform(0.35, 1.2)), noise_std=float(rng.uniform(0.0, 6.0)),
            blur_px=float(rng.uniform(0.0, 1.5)), wind_speed_m_s=float(rng.uniform(0.0, 1.5)),
            wind_dir_rad=float(rng.uniform(0.0, 2 * math.pi)),
            gust_std_m_s=float(rng.uniform(0.0, 0.4)), gps_noise_m=float(rng.uniform(0, 0.005)),
            world=world))
    return specs


def build_world(spec: RunSpec) -> World:
    """The Scenario 2 world with this run's object (or none) and image conditions."""
    base = load_world(world_path(spec.world))
    objects: tuple[ForeignObject, ...] = ()
    if spec.object_kind is not None:
        template = base.objects[0]
        conductor = base.conductors[template.conductor or 0]
        start_y = conductor.start_m[1]
        position = (conductor.start_m[0], spec.object_y_m, template.position_m[2])
        objects = (dataclasses.replace(
            template, kind=spec.object_kind, size_m=spec.object_size_m,
            colour_rgb=COLOURS[spec.object_kind], position_m=position,
            distance_m=spec.object_y_m - start_y),)
    lighting = dataclasses.replace(base.lighting, brightness=spec.brightness,
                                   noise_std=spec.noise_std, motion_blur_px=spec.blur_px)
    return dataclasses.replace(base, objects=objects, lighting=lighting, seed=spec.seed)


def sim_params(spec: RunSpec) -> dict[str, float]:
    return {"SIM_SEED": spec.seed % (2**31 - 1),
            "SIM_WIND_E": spec.wind_speed_m_s * math.cos(spec.wind_dir_rad),
            "SIM_WIND_N": spec.wind_speed_m_s * math.sin(spec.wind_dir_rad),
            "SIM_GUST_STD": spec.gust_std_m_s, "SIM_GPS_NOISE": spec.gps_noise_m}


def fly_spec(spec: RunSpec, perception: PerceptionFactory,
             protocol: InspectionConfig | None = None) -> tuple[RunResult, World]:
    world = build_world(spec)
    result = fly_finite_time(load_plan(scenario_path("scenario2")), scene_from_world(world),
                             params=sim_params(spec), perception=perception(world),
                             protocol=protocol, max_time_s=120.0)
    return result, world


def run_row(spec: RunSpec, result: RunResult, world: World,
            protocol: InspectionConfig) -> dict[str, Any]:
    """One campaign row: what happened, measured against the world's truth."""
    inspection = result.inspection
    assert inspection is not None
    approached = [text for _, text in result.events if text.endswith(": APPROACH")]
    row: dict[str, Any] = {**dataclasses.asdict(spec), "landed": result.landed,
                           "disarmed": result.disarmed, "triggered": bool(approached),
                           "captures": len(inspection.captures)}
    for axis in "xyz":
        row[f"max_abs_v_{axis}"] = max(abs(r[f"vel_{axis}"]) for r in result.rows)
    row["speed_violation"] = any(row[f"max_abs_v_{a}"] >= 0.5 for a in "xyz")
    if world.objects and inspection.hover_log:
        target = np.array(world.objects[0].position_m) + np.array(protocol.hover_offset_m)
        hover = np.mean([p for _, p in inspection.hover_log], axis=0)
        row.update({"hover_x": hover[0], "hover_y": hover[1], "hover_z": hover[2],
                    "hover_error_m": float(np.linalg.norm(hover - target))})
    back = back_on_track_s(result.events)
    after = [r for r in result.rows if back is not None and r["time_s"] >= back and
             r["phase"] == "inspect"]
    if after:
        for axis in "xyz":
            err = np.array([r[f"err_{axis}"] for r in after])
            row[f"rmse_after_object_{axis}_m"] = float(np.sqrt(np.mean(err**2)))
    return row


# --- worker, campaign, table 3 -------------------------------------------------------------


def _perception_factory(kind: str) -> PerceptionFactory:
    if kind == "oracle":
        from lockstep.oracle import oracle_perception
        return oracle_perception
    from lockstep.camera_perception import camera_perception
    return camera_perception


def _worker(args: tuple[RunSpec, str]) -> dict[str, Any]:
    spec, kind = args
    protocol = InspectionConfig()
    result, world = fly_spec(spec, _perception_factory(kind), protocol)
    return run_row(spec, result, world, protocol)


def fly_all(specs: list[RunSpec], perception: str, workers: int) -> list[dict[str, Any]]:
    jobs = [(s, perception) for s in specs]
    if workers <= 1:
        return [_worker(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_worker, jobs, chunksize=4))


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    names: list[str] = []
    for r in rows:
        names += [k for k in r if k not in names]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        writer.writerows(rows)


def campaign_summary(rows: list[dict[str, Any]]) -> str:
    objects = [r for r in rows if r["object_kind"]]
    clean = [r for r in rows if not r["object_kind"]]
    detected = [r for r in objects if r["triggered"]]
    false = sum(r["triggered"] for r in clean)
    errors = sorted(r["hover_error_m"] for r in detected if "hover_error_m" in r)
    lines = ["| metric | value | target |", "|---|---|---|",
             f"| detection rate (object on the line) | {_pct(len(detected), len(objects))} "
             f"({len(detected)}/{len(objects)}) | >= 98 % |",
             f"| false triggers (clean runs) | {_pct(false, len(clean))} "
             f"({false}/{len(clean)}) | <= 1 % |",
             f"| velocity-limit violations | {sum(r['speed_violation'] for r in rows)} | 0 |",
             f"| landed | {sum(r['landed'] for r in rows)}/{len(rows)} | all |"]
    if errors:
        q = np.quantile(errors, [0.5, 0.95])
        lines.append(f"| hover error median / 95th pct / max (m) | {q[0]:.4f} / {q[1]:.4f} / "
                     f"{errors[-1]:.4f} | <= 0.05 |")
    missed = [r for r in objects if not r["triggered"]]
    if missed:
        lines += ["", "Missed runs (seed: kind, size m, brightness, noise):"]
        lines += [f"- {r['seed']}: {r['object_kind']}, {r['object_size_m']:.3f}, "
                  f"{r['brightness']:.2f}, {r['noise_std']:.1f}" for r in missed]
    return "\n".join(lines)


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.1f} %" if n else "-"


def table3_specs() -> list[RunSpec]:
    """The paper's 10 runs: nominal conditions with run-to-run noise; run 3 in low light."""
    specs = []
    for run in range(1, 11):
        low_light = run == 3
        specs.append(RunSpec(seed=300 + run, object_kind="vegetation", object_size_m=0.15,
                             object_y_m=0.9, brightness=0.3 if low_light else 1.0,
                             noise_std=7.0 if low_light else 2.0, blur_px=2.0 if low_light else 0,
                             gps_noise_m=0.002, wind_speed_m_s=0.3, wind_dir_rad=run * 0.6))
    return specs


def table3(rows: list[dict[str, Any]]) -> str:
    head = ["| Run # | Detection | Hover x (m) | Hover y (m) | Hover z (m) | Hover error (m) |",
            "|---|---|---|---|---|---|"]
    body = []
    for i, r in enumerate(rows, start=1):
        if r["triggered"] and "hover_x" in r:
            body.append(f"| {i} | Yes | {r['hover_x']:.3f} | {r['hover_y']:.3f} | "
                        f"{r['hover_z']:.3f} | {r['hover_error_m']:.4f} |")
        else:
            body.append(f"| {i} | No | - | - | - | - |")
    detected = [r for r in rows if r["triggered"] and "hover_x" in r]
    if detected:
        mean = [statistics.fmean(r[k] for r in detected) for k in ("hover_x", "hover_y",
                                                                    "hover_z", "hover_error_m")]
        body.append(f"| Avg. (detected) | {len(detected)}/{len(rows)} | {mean[0]:.3f} | "
                    f"{mean[1]:.3f} | {mean[2]:.3f} | {mean[3]:.4f} |")
        if len(detected) > 1:
            std = [statistics.stdev(r[k] for r in detected) for k in ("hover_x", "hover_y",
                                                                      "hover_z")]
            body.append(f"| Std. dev. (detected) | - | {std[0]:.3f} | {std[1]:.3f} | "
                        f"{std[2]:.3f} | - |")
    return "\n".join(head + body)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Seeded flight campaigns: from a campaign file (see docs/campaigns.md), "
                    "or the built-in Scenario 2 campaign / the paper's Table 3.")
    parser.add_argument("file", nargs="?", type=Path,
                        help="campaign file (TOML); without it, the built-in campaign")
    parser.add_argument("--out", type=Path, default=Path("runs"),
                        help="results go to OUT/<campaign name>/ (default runs)")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: all cores)")
    file_group = parser.add_argument_group("campaign files")
    file_group.add_argument("--flights", type=int, default=None,
                            help="number of seeds to fly (overrides the file's flights)")
    file_group.add_argument("--engine", choices=ENGINES, default="process",
                            help="process: a local process pool (default); dask: Dask "
                                 "distributed, a LocalCluster unless --scheduler")
    file_group.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                            help="an existing Dask scheduler (with --engine dask)")
    file_group.add_argument("--replay", type=int, default=None, metavar="SEED",
                            help="fly this seed again with full telemetry into "
                                 "OUT/<name>/replay/seed-SEED/")
    file_group.add_argument("--frames", action="store_true",
                            help="with --replay: also save the camera frames (PNG)")
    file_group.add_argument("--frame-every", type=int, default=1, metavar="N",
                            help="with --frames: every N-th frame only (default 1)")
    file_group.add_argument("--quiet", action="store_true", help="no progress line")
    builtin = parser.add_argument_group("the built-in Scenario 2 campaign (without a file)")
    builtin.add_argument("--objects", type=int, default=None, help="runs with an object (200)")
    builtin.add_argument("--clean", type=int, default=None, help="runs without (200)")
    builtin.add_argument("--seed", type=int, default=2026)
    builtin.add_argument("--table3", action="store_true", help="the paper's ten runs instead")
    builtin.add_argument("--world", default="scenario2", metavar="NAME",
                         help="the bundled Scenario 2 world to fly over (default scenario2; "
                              "scenario2_urban: a street photograph, road markings and a kerb "
                              "beside the line; scenario2_crossing: paths across it)")
    builtin.add_argument("--perception", choices=("vision", "oracle"), default="vision",
                         help="camera + vision (default), or the world's ground truth")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.file is not None:
        if args.objects is not None or args.clean is not None or args.table3 or \
                args.world != "scenario2":
            parser.error("--objects, --clean, --table3 and --world are for the built-in "
                         "campaign")
        try:
            return _file_main(args)
        except CampaignError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except RuntimeError as e:  # an engine failed (a worker died, Dask refused)
            print(f"error: {e}", file=sys.stderr)
            return 1
    if args.engine != "process" or args.scheduler or args.replay is not None or args.flights:
        parser.error("--engine, --scheduler, --replay and --flights need a campaign file")
    objects = 200 if args.objects is None else args.objects
    clean = 200 if args.clean is None else args.clean
    if args.table3 and args.world != "scenario2":
        parser.error("--table3 flies the paper's worlds: no --world")
    try:
        world_path(args.world)
    except WorldError as e:
        parser.error(str(e))
    name = "table3" if args.table3 else f"campaign-{args.seed}-{objects}-{clean}" + (
        "" if args.world == "scenario2" else f"-{args.world}")
    out = args.out / f"{name}-{args.perception}"
    out.mkdir(parents=True, exist_ok=True)
    specs = table3_specs() if args.table3 else draw_specs(objects, clean, args.seed, args.world)
    rows = fly_all(specs, args.perception, args.workers or default_workers())
    write_csv(rows, out / "runs.csv")
    text = table3(rows) if args.table3 else campaign_summary(rows)
    (out / ("table3.md" if args.table3 else "summary.md")).write_text(text + "\n")
    print(text)
    print(f"\nwrote {out}")
    return 0


def _file_main(args: argparse.Namespace) -> int:
    campaign = load_campaign(args.file)
    if args.flights is not None:
        campaign = campaign.with_flights(args.flights)
    folder = args.out / campaign.name
    if args.frame_every < 1:
        raise CampaignError("--frame-every N: N >= 1")
    if args.replay is not None:
        frames = args.frame_every if args.frames else 0
        target = replay(campaign, folder, args.replay, frames=frames)
        print(f"wrote {target}")
        return 0
    if args.frames:
        raise CampaignError("--frames goes with --replay SEED")
    rows = run_campaign(campaign, folder, engine=args.engine, workers=args.workers,
                        scheduler=args.scheduler, quiet=args.quiet)
    print((folder / "summary.md").read_text())
    print(f"wrote {folder} ({len(rows)} rows)")
    return 0 if len(rows) == campaign.flights else 1


if __name__ == "__main__":
    sys.exit(main())
