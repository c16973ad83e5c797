"""Companion figures: control step time (µs) and the lockstep real-time factor of Scenario 1.

- control step: one ``companion.controller.control_step`` (law, saturation, attitude
  extraction, thrust normalisation) at a state on the inspection leg; median over
  batches. Baseline in the same run: ``virtual_control`` alone (the law's arithmetic).
- lockstep: Scenario 1 flown end to end by the finite-time law in the lockstep runner
  (vehicle at 1 kHz, autopilot at 250 Hz, companion at 50 Hz), no camera; median of
  runs, as simulated seconds per wall second.

    .venv/bin/python -m bench.bench_companion [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from companion.control_law import virtual_control
from companion.controller import ControllerConfig, VehicleState, control_step
from companion.trajectory import Leg, Trajectory
from lockstep.runner import fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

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


if __name__ == "__main__":
    main()
