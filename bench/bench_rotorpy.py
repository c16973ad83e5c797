"""The same quadrotor flown by RotorPy and by our dynamics, in the same run.

RotorPy (PyPI ``rotorpy``, a bench-only dependency: ``pip install rotorpy``) is given
our airframe (``sitl.dynamics.VehicleParams`` defaults: mass, inertia, kF, kM, arm, motor
lag, rotor limits, the "+" layout and spin directions) with the aerodynamics off on both
sides (RotorPy's ``aero=False``; our drag terms zeroed) and RotorPy's gravity, 9.81.
Both fly the same open-loop rotor-speed commands at 1 kHz from a hover: a thrust step, a
roll doublet, a pitch doublet and a yaw step (2 s simulated). Reported: the median over
runs of physics steps per second and real-time factor of each (RotorPy's own
``Multirotor.step``, scipy's RK45 per step, as its simulator calls it; ours, the compiled
RK4 step ``sitl.dynamics.rk4_step_into`` called once per step from Python), their ratio
within the run, and how far apart the two trajectories end (position, attitude): the
check that it is the same quadrotor. Without RotorPy it says so and exits 0.

    .venv/bin/python -m bench.bench_rotorpy [--runs 3] [--seconds 2]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from sitl.dynamics import (
    I_POS,
    I_QUAT,
    I_ROTOR,
    P_G,
    P_KDV,
    P_KDV2,
    P_KDW,
    ROTOR_ARM_FLU,
    ROTOR_SPIN_CCW,
    STATE_LEN,
    VehicleParams,
    initial_state,
    quat_conjugate,
    quat_multiply,
    rk4_step_into,
)

DT_S = 1e-3
G_ROTORPY = 9.81  # RotorPy's constant; ours is set to it for the comparison


def commands(model: VehicleParams, seconds: float) -> np.ndarray:
    """(n, 4) rotor-speed commands: hover, then thrust, roll, pitch and yaw excitations."""
    hover = math.sqrt(model.mass_kg * G_ROTORPY / (4.0 * model.kf_n_s2))
    n = round(seconds / DT_S)
    out = np.full((n, 4), hover)
    t = np.arange(n) * DT_S
    d = 0.02 * hover
    # rotors: 1 rear, 2 right, 3 front, 4 left (sitl.dynamics.ROTOR_ARM_FLU)
    out[(t >= 0.1) & (t < 0.4)] += d  # climb
    roll = (t >= 0.5) & (t < 0.6)
    out[roll, 3] += d
    out[roll, 1] -= d
    roll_back = (t >= 0.6) & (t < 0.7)
    out[roll_back, 3] -= d
    out[roll_back, 1] += d
    pitch = (t >= 0.9) & (t < 1.0)
    out[pitch, 0] += d
    out[pitch, 2] -= d
    pitch_back = (t >= 1.0) & (t < 1.1)
    out[pitch_back, 0] -= d
    out[pitch_back, 2] += d
    yaw = t >= 1.3
    out[yaw] += np.where(ROTOR_SPIN_CCW > 0, d, -d)
    return out


def ours(model: VehicleParams, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    """(wall s, final state) of our compiled RK4 step, one call per 1 ms step."""
    p = model.as_array()
    p[[P_KDV, P_KDV2, P_KDW]] = 0.0
    p[P_G] = G_ROTORPY
    x = initial_state((0.0, 0.0, 10.0), 0.0)
    x[I_ROTOR:I_ROTOR + 4] = cmds[0]
    wind, eff, work = np.zeros(3), np.ones(4), np.empty((5, STATE_LEN))
    start = time.perf_counter()
    for cmd in cmds:
        rk4_step_into(x, cmd, wind, eff, p, DT_S, work)
    return time.perf_counter() - start, x


def rotorpy_params(model: VehicleParams) -> dict:
    arm = model.arm_length_m
    return {
        "mass": model.mass_kg, "Ixx": model.inertia_kg_m2[0], "Iyy": model.inertia_kg_m2[1],
        "Izz": model.inertia_kg_m2[2], "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "num_rotors": 4, "rotor_radius": 0.1,
        "rotor_pos": {f"r{i + 1}": arm * np.array([*ROTOR_ARM_FLU[i], 0.0]) for i in range(4)},
        # RotorPy's yaw moment is +dir kM w^2; ours -spin kM w^2 (drag opposes the spin)
        "rotor_directions": -ROTOR_SPIN_CCW,
        "rI": np.zeros(3), "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0,
        "k_eta": model.kf_n_s2, "k_m": model.km_n_m_s2, "k_d": 0.0, "k_z": 0.0, "k_h": 0.0,
        "k_flap": 0.0, "tau_m": model.motor_tau_s, "rotor_speed_min": model.rotor_min_rad_s,
        "rotor_speed_max": model.rotor_max_rad_s, "motor_noise_std": 0.0,
    }


def theirs(model: VehicleParams, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    """(wall s, final state in our layout) of RotorPy's Multirotor.step at 1 kHz."""
    from rotorpy.vehicles.multirotor import Multirotor

    state = {"x": np.array([0.0, 0.0, 10.0]), "v": np.zeros(3),
             "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
             "rotor_speeds": cmds[0].copy()}
    vehicle = Multirotor(rotorpy_params(model), initial_state=state, aero=False)
    start = time.perf_counter()
    for cmd in cmds:
        state = vehicle.step(state, {"cmd_motor_speeds": cmd}, DT_S)
    wall = time.perf_counter() - start
    x = np.zeros(STATE_LEN)
    x[I_POS:I_POS + 3] = state["x"]
    qx, qy, qz, qw = state["q"]
    x[I_QUAT:I_QUAT + 4] = (qw, qx, qy, qz)
    return wall, x


def attitude_gap_deg(qa: np.ndarray, qb: np.ndarray) -> float:
    """The angle of the rotation from qa to qb (atan2: exact near zero, where acos is not)."""
    rel = quat_multiply(quat_conjugate(qa), qb)
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(rel[1:])), abs(float(rel[0]))))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated s per run")
    args = parser.parse_args()
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        print("RotorPy against our dynamics: skipped, rotorpy is not installed "
              "(pip install rotorpy)")
        return 0
    model = VehicleParams.default()
    cmds = commands(model, args.seconds)
    ours(model, cmds[:10])  # load the compiled kernel
    mine, others = [], []
    for _ in range(args.runs):  # alternating: both see the same load
        wall, x_ours = ours(model, cmds)
        mine.append(wall)
        wall, x_theirs = theirs(model, cmds)
        others.append(wall)
    n = len(cmds)
    ours_sps, theirs_sps = n / statistics.median(mine), n / statistics.median(others)
    print(f"RotorPy against our dynamics: the same quadrotor ({model.mass_kg:g} kg, "
          f"'+' layout), the same rotor commands, {args.seconds:g} s at 1 kHz, median of "
          f"{args.runs} alternating runs\n")
    print("| simulator | physics steps/s | real-time factor |")
    print("|---|---|---|")
    print(f"| ours: compiled RK4 (sitl.dynamics), one call per step | {ours_sps:,.0f} | "
          f"{ours_sps * DT_S:,.1f}x |")
    print(f"| RotorPy {_version()}: Multirotor.step (scipy RK45) | {theirs_sps:,.0f} | "
          f"{theirs_sps * DT_S:,.2f}x |")
    print(f"\nratio ours / RotorPy (same run): {ours_sps / theirs_sps:,.0f}x")
    gap_m = float(np.linalg.norm(x_ours[I_POS:I_POS + 3] - x_theirs[I_POS:I_POS + 3]))
    moved_m = float(np.linalg.norm(x_ours[I_POS:I_POS + 3] - np.array([0.0, 0.0, 10.0])))
    level = np.array([1.0, 0.0, 0.0, 0.0])
    turned = attitude_gap_deg(x_ours[I_QUAT:I_QUAT + 4], level)
    gap_deg = attitude_gap_deg(x_ours[I_QUAT:I_QUAT + 4], x_theirs[I_QUAT:I_QUAT + 4])
    print(f"the two trajectories at the end: positions {gap_m:.2e} m apart (of {moved_m:.3f} m "
          f"flown), attitudes {gap_deg:.2e} deg apart (of {turned:.2f} deg turned)")
    return 0


def _version() -> str:
    from importlib.metadata import version
    return version("rotorpy")


if __name__ == "__main__":
    raise SystemExit(main())
