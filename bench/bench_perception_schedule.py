"""When the camera and vision run in lockstep: the schedule against every frame, same seeds.

Flights of the built-in Scenario 2 campaign (``lockstep.campaign``: object kind, size,
place, image, light, wind and GPS noise drawn per seed; the first ``--objects`` seeds
with an object, the first ``--clean`` without) flown twice each, alternating: with the
runner's schedule (``PERCEPTION_RATE_HZ`` on the frames the protocol reads,
``InspectionFlight.uses_perception``; docs/campaigns.md, "Speed") and the old path,
every frame at 30 Hz (``every_frame=True``). Reported per seed: whether the object was
approached, captures, hover error, landed, frames and CPU seconds of each; then the
totals and the ratio of CPU time within the run.

    .venv/bin/python -m bench.bench_perception_schedule [--objects 4] [--clean 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2

from companion.inspection import InspectionConfig, Perception
from lockstep.camera_perception import camera_perception
from lockstep.campaign import RunSpec, build_world, draw_specs, run_row, sim_params
from lockstep.runner import PERCEPTION_RATE_HZ, fly_finite_time
from lockstep.scenes import scene_from_world
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from sitl.autopilot import Autopilot

OLD_RATE_HZ = 30.0


def fly(spec: RunSpec, *, every_frame: bool) -> tuple[dict, int, float]:
    """(campaign row, frames processed, CPU s) of one flight."""
    world = build_world(spec)
    frames = 0
    perceive = camera_perception(world)

    def counted(ap: Autopilot) -> Perception:
        nonlocal frames
        frames += 1
        return perceive(ap)

    protocol = InspectionConfig()
    start = time.process_time()
    result = fly_finite_time(load_plan(scenario_path("scenario2")), scene_from_world(world),
                             params=sim_params(spec), perception=counted, protocol=protocol,
                             max_time_s=120.0, every_frame=every_frame,
                             perception_rate_hz=OLD_RATE_HZ if every_frame
                             else PERCEPTION_RATE_HZ)
    cpu_s = time.process_time() - start
    return run_row(spec, result, world, protocol), frames, cpu_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=4)
    parser.add_argument("--clean", type=int, default=2)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    specs = draw_specs(200, 200)  # the campaign's own draws (make results flies 200 + 200)
    specs = specs[:args.objects] + specs[200:200 + args.clean]
    fly(specs[0], every_frame=False)  # warm up (kernels)
    print(f"Scenario 2 campaign seeds flown with the schedule ({PERCEPTION_RATE_HZ:g} Hz, "
          f"frames the protocol reads) and with every frame at {OLD_RATE_HZ:g} Hz, "
          "alternating, one core\n")
    print("| seed | object | approached (schedule / every frame) | captures | "
          "hover error mm | landed | frames | CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    cpu = {False: [], True: []}
    same = 0
    for spec in specs:
        new, new_frames, new_cpu = fly(spec, every_frame=False)
        old, old_frames, old_cpu = fly(spec, every_frame=True)
        cpu[False].append(new_cpu)
        cpu[True].append(old_cpu)
        same += new["triggered"] == old["triggered"] and new["landed"] == old["landed"]

        def mm(row: dict) -> str:
            return f"{1e3 * row['hover_error_m']:.1f}" if "hover_error_m" in row else "-"
        print(f"| {spec.seed} | {spec.object_kind or 'none'} | {new['triggered']} / "
              f"{old['triggered']} | {new['captures']} / {old['captures']} | {mm(new)} / "
              f"{mm(old)} | {new['landed']} / {old['landed']} | {new_frames} / {old_frames} | "
              f"{new_cpu:.2f} / {old_cpu:.2f} |")
    total_new, total_old = sum(cpu[False]), sum(cpu[True])
    print(f"\nsame approach decision and landing on {same}/{len(specs)} seeds; CPU "
          f"{total_new:.1f} s against {total_old:.1f} s ({total_old / total_new:.1f}x less; "
          f"median per flight {statistics.median(cpu[False]):.2f} s against "
          f"{statistics.median(cpu[True]):.2f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
