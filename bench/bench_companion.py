"""Companion figures: control step time (µs) and the lockstep real-time factors.

- control step: one ``companion.controller.control_step`` (law, saturation, attitude
  extraction, thrust normalisation) at a state on the inspection leg; median over
  batches. Baseline in the same run: ``virtual_control`` alone (the law's arithmetic).
- lockstep: Scenario 1 flown end to end by the finite-time law in the lockstep runner
  (vehicle at 1 kHz, autopilot at 250 Hz, companion at 50 Hz), no camera; median of
  runs, as simulated seconds per wall second.
- lockstep Scenario 2 with camera and vision (tracker issue 5, target >= 50x): the
  camera rendered at 30 Hz from the vehicle's pose and the companion's whole
  perception (vision, line tracker, object debouncer) feeding the interruption
  protocol; baseline in the same run: the same flight with ground-truth perception
  (``lockstep.oracle``), i.e. everything but the camera and the vision. Also the time
  per frame of the renderer and of the perception alone, from the same run.

    .venv/bin/python -m bench.bench_companion [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.control_law import virtual_control
from companion.controller import ControllerConfig, VehicleState, control_step
from companion.perception import PerceptionPipeline
from companion.trajectory import Leg, Trajectory
from lockstep.camera_perception import camera_perception
from lockstep.oracle import oracle_perception
from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene, scene_from_world
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from missions.world import load_world, world_path
from sitl.render import Renderer

TARGET_SCENARIO2_X = 50.0
CAMERA_HZ = 30.0  # the lockstep runner's default perception rate, passed explicitly

BATCH = 2000


def time_per_call_us(fn, batches: int = 7) -> float:
    samples = []
    for _ in range(batches):
        start = time.perf_counter()
        for _ in range(BATCH):
            fn()
        samples.append((time.perf_counter() - start) / BATCH * 1e6)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()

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
    factors = []
    for _ in range(args.runs):
        start = time.perf_counter()
        result = fly_finite_time(mission, scene)
        wall = time.perf_counter() - start
        factors.append(result.rows[-1]["time_s"] / wall)
    print("companion control step (one core)")
    print(f"  control_step:      {step_us:8.1f} us   (at 50 Hz: {step_us * 50 / 1e4:.2f} % "
          "of a core)")
    print(f"  virtual_control:   {law_us:8.1f} us   (baseline, same run; ratio "
          f"{step_us / law_us:.1f}x)")
    print(f"lockstep Scenario 1, no camera: {statistics.median(factors):.1f}x real time "
          f"(median of {args.runs}; min {min(factors):.1f}x, max {max(factors):.1f}x)")
    scenario2(args.runs)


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
    fly_finite_time(mission, scene, perception=camera_perception(world),
                    perception_rate_hz=CAMERA_HZ)  # warm up
    vision_x, oracle_x, render_ms, perceive_ms = [], [], [], []
    for _ in range(runs):
        start = time.perf_counter()
        result = fly_finite_time(mission, scene, perception=oracle_perception(world))
        oracle_x.append(result.rows[-1]["time_s"] / (time.perf_counter() - start))
        # The renderer's and the perception's share, timed inside the same flight.
        originals = Renderer.render, PerceptionPipeline.process
        render, r_spent = _timed(originals[0])
        process, p_spent = _timed(originals[1])
        Renderer.render, PerceptionPipeline.process = render, process
        try:
            start = time.perf_counter()
            result = fly_finite_time(mission, scene, perception=camera_perception(world),
                                     perception_rate_hz=CAMERA_HZ)
            vision_x.append(result.rows[-1]["time_s"] / (time.perf_counter() - start))
        finally:
            Renderer.render, PerceptionPipeline.process = originals
        render_ms.append(1e3 * statistics.median(r_spent))
        perceive_ms.append(1e3 * statistics.median(p_spent))
    x, base = statistics.median(vision_x), statistics.median(oracle_x)
    print(f"lockstep Scenario 2, camera + vision: {x:.1f}x real time (median of {runs}; "
          f"min {min(vision_x):.1f}x, max {max(vision_x):.1f}x)")
    print(f"  baseline, ground-truth perception (same run): {base:.1f}x; ratio {x / base:.2f}")
    frame_ms = statistics.median(render_ms) + statistics.median(perceive_ms)
    print(f"  per camera frame: render {statistics.median(render_ms):.2f} ms, perception "
          f"{statistics.median(perceive_ms):.2f} ms (medians)")
    # What the frames alone allow: at N x real time a simulated second has 1000/N ms.
    print(f"  the camera alone: {CAMERA_HZ:.0f} frames x {frame_ms:.2f} ms = "
          f"{CAMERA_HZ * frame_ms:.1f} ms per simulated second, a ceiling of "
          f"{1e3 / (CAMERA_HZ * frame_ms):.1f}x with the rest of the loop free "
          f"({TARGET_SCENARIO2_X:.0f}x allows {1e3 / TARGET_SCENARIO2_X / CAMERA_HZ:.2f} ms "
          "per frame)")
    verdict = "meets" if x >= TARGET_SCENARIO2_X else "misses"
    print(f"  {verdict} the {TARGET_SCENARIO2_X:.0f}x target")


if __name__ == "__main__":
    main()
