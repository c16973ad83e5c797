"""Companion figures: control step time (µs) and the lockstep real-time factors.

- control step: one ``companion.controller.control_step`` (law, saturation, attitude
  extraction, thrust normalisation) at a state on the inspection leg; median over
  batches. Baseline in the same run: ``virtual_control`` alone (the law's arithmetic).
- lockstep: Scenario 1 flown end to end by the finite-time law in the lockstep runner
  (vehicle at 1 kHz, autopilot at 250 Hz, companion at 50 Hz), no camera; median of
  runs, as simulated seconds per second of this process's CPU time (one core: the
  runner is one thread, and the machine may be shared) and per wall second. Target
  (issue 13): >= 200x.
- lockstep Scenario 2 with camera and vision (target, issue 13: >= 40x): the camera
  rendered at 30 Hz (``lockstep.runner.PERCEPTION_RATE_HZ``) from the vehicle's pose
  and the companion's whole perception (vision, line tracker, object debouncer)
  feeding the interruption protocol, on the frames the protocol reads
  (``InspectionFlight.uses_perception``: the inspection leg from 1 s before it,
  APPROACH, SEARCH; docs/campaigns.md, "Speed"). Baselines in the same run: the old
  path, every frame rendered and processed (``every_frame=True``) at 30 Hz, the SITL's
  camera rate; and the same flight with ground-truth perception (``lockstep.oracle``),
  i.e. everything but the camera and the vision. Also the frames per flight and the
  time per frame of the renderer and of the perception alone, from the same runs.

OpenCV runs on one thread here (``cv2.setNumThreads(1)``), as in bench_render/vision.

    .venv/bin/python -m bench.bench_companion [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from companion.control_law import virtual_control
from companion.controller import ControllerConfig, VehicleState, control_step
from companion.perception import PerceptionPipeline
from companion.trajectory import Leg, Trajectory
from lockstep.camera_perception import camera_perception
from lockstep.oracle import oracle_perception
from lockstep.runner import PERCEPTION_RATE_HZ, fly_finite_time
from lockstep.scenes import bundled_scene, scene_from_world
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from missions.world import load_world, world_path
from sitl.render import Renderer

TARGET_SCENARIO1_X = 200.0
TARGET_SCENARIO2_X = 40.0
CAMERA_HZ = PERCEPTION_RATE_HZ  # the lockstep runner's, passed explicitly
OLD_CAMERA_HZ = 30.0  # the old path: every frame of the SITL's 30 fps stream

BATCH = 2000


def time_per_call_us(fn, batches: int = 7) -> float:
    samples = []
    for _ in range(batches):
        start = time.process_time()  # CPU time: one core, whatever else shares it
        for _ in range(BATCH):
            fn()
        samples.append((time.process_time() - start) / BATCH * 1e6)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)

    trajectory = Trajectory.from_waypoints((1.2, 0.0, 1.5), [Leg((1.2, 1.5, 1.5), 0.2)])
    config = ControllerConfig()
    state = VehicleState(3.0, np.array([1.201, 0.45, 1.499]), np.array([0.0, 0.199, 0.001]))
    ref = trajectory.sample(3.0)
    step_us = time_per_call_us(lambda: control_step(state, trajectory, 1.57, config))
    law_us = time_per_call_us(lambda: virtual_control(ref.pos_m, ref.vel_m_s, ref.acc_m_s2,
                                                      state.pos_enu_m, state.vel_enu_m_s))

    mission = load_plan(scenario_path("scenario1"))
    scene = bundled_scene("scenario1")
    fly_finite_time(mission, scene)  # warm up (kernel load)
    cpu_x, wall_x = [], []
    for _ in range(args.runs):
        result, cpu_s, wall_s = _flown(lambda: fly_finite_time(mission, scene))
        cpu_x.append(result.rows[-1]["time_s"] / cpu_s)
        wall_x.append(result.rows[-1]["time_s"] / wall_s)
    print("companion control step (one core)")
    print(f"  control_step:      {step_us:8.1f} us   (at 50 Hz: {step_us * 50 / 1e4:.2f} % "
          "of a core)")
    print(f"  virtual_control:   {law_us:8.1f} us   (baseline, same run; ratio "
          f"{step_us / law_us:.1f}x)")
    x = statistics.median(cpu_x)
    print(f"lockstep Scenario 1, no camera: {x:.1f}x real time on one core (CPU time; median "
          f"of {args.runs}, min {min(cpu_x):.1f}x, max {max(cpu_x):.1f}x); "
          f"{statistics.median(wall_x):.1f}x on the wall clock")
    print(f"  {'meets' if x >= TARGET_SCENARIO1_X else 'misses'} the "
          f"{TARGET_SCENARIO1_X:.0f}x target")
    scenario2(args.runs)


def _flown(fly: Callable[[], Any]) -> tuple[Any, float, float]:
    """(fly(), CPU s, wall s)."""
    cpu, wall = time.process_time(), time.perf_counter()
    result = fly()
    return result, time.process_time() - cpu, time.perf_counter() - wall


def _timed(fn: Callable[..., Any]) -> tuple[Callable[..., Any], list[float]]:
    """fn wrapped to add its wall time to a list (returned alongside)."""
    spent: list[float] = []

    def wrapped(*a: Any, **k: Any) -> Any:
        start = time.perf_counter()
        out = fn(*a, **k)
        spent.append(time.perf_counter() - start)
        return out
    return wrapped, spent


def scenario2(runs: int) -> None:
    mission = load_plan(scenario_path("scenario2"))
    world = load_world(world_path("scenario2"))
    scene = scene_from_world(world)

    def camera(every_frame: bool) -> Any:
        return fly_finite_time(mission, scene, perception=camera_perception(world),
                               perception_rate_hz=OLD_CAMERA_HZ if every_frame else CAMERA_HZ,
                               every_frame=every_frame)

    camera(False)  # warm up
    x: dict[str, list[float]] = {"vision": [], "every frame": [], "oracle": []}
    render_ms, perceive_ms, frames = [], [], {"vision": 0, "every frame": 0}
    detected = {"vision": [], "every frame": []}
    for _ in range(runs):
        result, cpu_s, _ = _flown(lambda: fly_finite_time(mission, scene,
                                                          perception=oracle_perception(world)))
        x["oracle"].append(result.rows[-1]["time_s"] / cpu_s)
        for name, every in (("vision", False), ("every frame", True)):
            # The renderer's and the perception's share, timed inside the same flight.
            originals = Renderer.render, PerceptionPipeline.process
            render, r_spent = _timed(originals[0])
            process, p_spent = _timed(originals[1])
            Renderer.render, PerceptionPipeline.process = render, process
            try:
                result, cpu_s, _ = _flown(lambda every=every: camera(every))
            finally:
                Renderer.render, PerceptionPipeline.process = originals
            x[name].append(result.rows[-1]["time_s"] / cpu_s)
            frames[name] = len(p_spent)
            detected[name].append(any(t.endswith(": APPROACH") for _, t in result.events))
            if name == "vision":
                render_ms.append(1e3 * statistics.median(r_spent))
                perceive_ms.append(1e3 * statistics.median(p_spent))
    med = {k: statistics.median(v) for k, v in x.items()}
    v = x["vision"]
    print(f"lockstep Scenario 2, camera + vision: {med['vision']:.1f}x real time on one core "
          f"(CPU time; median of {runs}, min {min(v):.1f}x, max {max(v):.1f}x), "
          f"{frames['vision']} frames per flight")
    print(f"  old path, every frame rendered and processed (same run): "
          f"{med['every frame']:.1f}x, {frames['every frame']} frames at "
          f"{OLD_CAMERA_HZ:.0f} Hz; ratio {med['vision'] / med['every frame']:.2f}")
    print(f"  baseline, ground-truth perception (same run): {med['oracle']:.1f}x; ratio "
          f"{med['vision'] / med['oracle']:.2f}")
    print(f"  object detected and approached: {sum(detected['vision'])}/{runs} flights "
          f"(old path {sum(detected['every frame'])}/{runs})")
    frame_ms = statistics.median(render_ms) + statistics.median(perceive_ms)
    print(f"  per camera frame: render {statistics.median(render_ms):.2f} ms, perception "
          f"{statistics.median(perceive_ms):.2f} ms (medians)")
    # What the frames alone allow: at N x real time a simulated second has 1000/N ms.
    hz = OLD_CAMERA_HZ
    print(f"  every frame at {hz:.0f} Hz would cost {hz * frame_ms:.1f} ms per simulated "
          f"second, a ceiling of {1e3 / (hz * frame_ms):.1f}x with the rest of the loop free "
          f"({TARGET_SCENARIO2_X:.0f}x allows {1e3 / TARGET_SCENARIO2_X / hz:.2f} ms per frame)")
    verdict = "meets" if med["vision"] >= TARGET_SCENARIO2_X else "misses"
    print(f"  {verdict} the {TARGET_SCENARIO2_X:.0f}x target")


if __name__ == "__main__":
    main()
