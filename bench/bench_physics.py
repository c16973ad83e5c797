"""Physics + attitude loop at 1 kHz in lockstep, without sockets: steps/s and real-time factor.

The vehicle hovers while the attitude setpoint sweeps through small roll/pitch/yaw
steps (so the mixer and the attitude law do real work), in chunks of 4 steps as the
autopilot's 250 Hz loop drives it. Reported: the median over several runs of steps
per second and real-time factor, and the ratio against a baseline measured in the same
run: the same kernel's interpreted Python version (numba's ``py_func``), i.e. how much
compiling buys on this machine. Target (tracker issue 2): real-time factor >= 200.

    .venv/bin/python -m bench.bench_physics [--runs 7] [--seconds 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from missions.frames import quat_from_euler
from sitl.params import ParamStore
from sitl.vehicle import Vehicle, attitude_setpoint_vector, run_inner_loop

CHUNK_STEPS = 4


def setpoints(weight_n: float) -> list[np.ndarray]:
    angles = [(0.0, 0.0, 0.0), (0.05, 0.0, 0.0), (0.0, -0.05, 0.0), (0.0, 0.0, 0.2)]
    return [attitude_setpoint_vector(quat_from_euler(*a), weight_n) for a in angles]


def run(seconds: float, kernel=run_inner_loop) -> float:
    """Wall time to simulate `seconds` at 1 kHz with the given kernel."""
    vehicle = Vehicle(ParamStore(), spawn_enu_m=(0.0, 0.0, 10.0))
    vehicle.state[2] = 10.0
    vehicle.state[13:17] = vehicle.model.hover_rotor_rad_s
    model, gains = vehicle.model.as_array(), vehicle.gains.as_array()
    sps = setpoints(vehicle.model.weight_n)
    wind, eff = np.zeros(3), np.ones(4)
    chunks = round(seconds * 1000 / CHUNK_STEPS)
    start = time.perf_counter()
    for i in range(chunks):
        kernel(vehicle.state, vehicle.integral, sps[(i // 250) % len(sps)], CHUNK_STEPS, 1e-3,
               model, gains, wind, eff, 0.0, True)
    elapsed = time.perf_counter() - start
    assert np.all(np.isfinite(vehicle.state))
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated s per run")
    args = parser.parse_args()
    run(0.1)  # load the compiled kernel
    compiled = [run(args.seconds) for _ in range(args.runs)]
    baseline_s = 0.5  # the interpreted kernel is slow: a shorter simulated span
    interpreted = [run(baseline_s, run_inner_loop.py_func) for _ in range(3)]
    steps = args.seconds * 1000
    steps_per_s = statistics.median(steps / t for t in compiled)
    rtf = statistics.median(args.seconds / t for t in compiled)
    base_steps_per_s = statistics.median(baseline_s * 1000 / t for t in interpreted)
    print("physics + attitude loop, 1 kHz lockstep, one core")
    print(f"  runs: {args.runs} x {args.seconds:g} s simulated")
    print(f"  compiled kernel:     {steps_per_s:12,.0f} steps/s   real-time factor {rtf:8.1f}x "
          f"(min {min(args.seconds / t for t in compiled):.1f}x, "
          f"max {max(args.seconds / t for t in compiled):.1f}x)")
    print(f"  interpreted kernel:  {base_steps_per_s:12,.0f} steps/s   (baseline, same run)")
    print(f"  ratio compiled / interpreted: {steps_per_s / base_steps_per_s:.0f}x")
    print(f"  target real-time factor >= 200x: {'met' if rtf >= 200 else 'NOT met'}")


if __name__ == "__main__":
    main()
