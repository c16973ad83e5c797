"""Touchdown on a noisy estimate: the companion must see a landed vehicle as landed soon,
or a good flight is reported failed.

Campaign flights with SIM_GPS_NOISE near 5 mm ended "disarmed before touchdown": the
vehicle stood on the ground (true height 0, true vertical speed 0) and the SITL disarmed it
2.0 s after contact while the companion still waited, its "not sinking" test (the
low-passed speed of the estimate's position above -0.06 m/s at every step for 0.5 s)
restarted by noise every 0.1-0.4 s. The SITL no longer disarms under a thrust that carries
the vehicle (PX4's land detector does not either), but a late touchdown still fails: the
reference sinks on under the ground, and the supervision holds at 0.5 m of tracking error,
about 3.2 s after contact (seed 2026237 below, with the old test: touchdown 3.1 s after
contact, at 0.49 m).
"""

from __future__ import annotations

import math

import numpy as np

from companion.controller import ControllerConfig, VehicleState
from companion.inspection import InspectionConfig
from companion.mission_flight import TOUCHDOWN_CONFIRM_S, FlightPlan, MissionFlight
from companion.trajectory import LAND_BELOW_GROUND_M, Leg
from lockstep.camera_perception import camera_perception
from lockstep.campaign import RunSpec, fly_spec

DT_S = 0.02


def _noisy_landing(noise_m: float, seed: int, *, ground_z_m: float = 0.0,
                   until_s: float = 8.0) -> tuple[float, float | None]:
    """A vehicle that follows a descent from 0.5 m exactly until the ground holds it,
    seen through white position noise of noise_m; (time it met the ground, time of the
    companion's touchdown or None)."""
    plan = FlightPlan(legs=(Leg((0.0, 0.0, -LAND_BELOW_GROUND_M), 0.2),), ground_z_m=0.0,
                      lands=True)
    flight = MissionFlight(plan, ControllerConfig())
    flight.start(VehicleState(0.0, np.array([0.0, 0.0, 0.5]), np.zeros(3)))
    assert flight.trajectory is not None
    rng = np.random.default_rng(seed)
    t, t_ground = 0.0, math.inf
    while t < until_s:
        ref = flight.trajectory.sample(t)
        z, vz = float(ref.pos_m[2]), float(ref.vel_m_s[2])
        if z <= ground_z_m:
            z, vz = ground_z_m, 0.0
            t_ground = min(t_ground, t)
        noise = rng.normal(0.0, noise_m, 3)
        flight.step(VehicleState(t, np.array([0.0, 0.0, z]) + noise, np.array([0.0, 0.0, vz])))
        if flight.phase == "touchdown":
            return t_ground, t
        t = round(t + DT_S, 9)
    return t_ground, None


def test_touchdown_on_a_5_mm_noisy_estimate_soon_after_the_ground() -> None:
    # As quick as the test allows: the reference 8 cm under the vehicle (0.4 s at 0.2 m/s)
    # and the confirmation (0.5 s). On these 20 noise draws 0.88-0.92 s after the vehicle
    # met the ground (before: 0.88-2.58 s, 7 of them later than 1.2 s).
    late = []
    for seed in range(20):
        t_ground, t_touch = _noisy_landing(0.005, seed, ground_z_m=0.2)
        if t_touch is None or t_touch - t_ground > 1.2:
            late.append((seed, t_ground, t_touch))
        else:
            assert t_touch >= t_ground + 0.8 * TOUCHDOWN_CONFIRM_S
    assert not late, late


def test_no_touchdown_on_a_noisy_estimate_while_the_vehicle_still_sinks() -> None:
    # The other side: the same noise in the air, following the descent (no ground).
    for seed in range(5):
        _, t_touch = _noisy_landing(0.005, seed, ground_z_m=-10.0, until_s=4.0)
        assert t_touch is None, seed


def test_campaign_flight_2026237_lands_and_completes() -> None:
    # Seed 2026237 of the 200 + 200 Scenario 2 campaign (docs/results.md), a clean run with
    # 4.9 mm of GPS noise: it ended "disarmed before touchdown" with the vehicle 2.0 s on
    # the ground at 0.94 x the hover thrust (the companion's touchdown never came; with
    # the SITL's disarm waiting for a low thrust, it came 3.1 s after contact).
    spec = RunSpec(seed=2026237, object_kind=None, object_size_m=0.238, object_y_m=0.586,
                   brightness=0.511, noise_std=0.470, blur_px=0.056, wind_speed_m_s=0.148,
                   wind_dir_rad=5.782, gust_std_m_s=0.379, gps_noise_m=0.004897)
    result, _ = fly_spec(spec, camera_perception, InspectionConfig())
    assert result.outcome is not None
    assert result.outcome.reason == "landed and disarmed", result.outcome
    assert result.completed and result.landed and result.disarmed
    touchdown = next(r["time_s"] for r in result.rows if r["phase"] == "touchdown")
    ground = next(r["time_s"] for r in result.rows
                  if r["phase"] == "descend" and r["true_z"] <= 1e-9)
    assert ground < touchdown < ground + 2.0  # well before 0.5 m of tracking error
