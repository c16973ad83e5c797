"""The inner attitude loop with the paper's gains, closed on the full vehicle model.

Bounds stated here (small steps, hover thrust, 1 kHz): the linearised loop has
ωn = β1·√β2 = 13.6 rad/s and ζ = √β2/2 = 0.90; with the 20 ms motor lag on top we
require, for roll and pitch steps of 5-20 degrees, overshoot below 5 % and a 2 %
settling time below 0.6 s; for a 20 degree yaw step (yaw authority is small), no
overshoot beyond 5 % and settling within 2 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from missions.frames import quat_from_euler, quat_to_euler
from sitl.attitude_control import AttitudeGains, attitude_error
from sitl.params import ParamStore
from sitl.vehicle import Vehicle, attitude_setpoint_vector


def step_response(axis: int, step_rad: float, duration_s: float) -> np.ndarray:
    vehicle = Vehicle(ParamStore(), spawn_enu_m=(0.0, 0.0, 20.0))
    vehicle.state[2] = 20.0
    vehicle.state[13:17] = vehicle.model.hover_rotor_rad_s
    angles = [0.0, 0.0, 0.0]
    angles[axis] = step_rad
    sp = attitude_setpoint_vector(quat_from_euler(*angles), vehicle.model.weight_n)
    out = []
    for _ in range(round(duration_s / 1e-3)):
        vehicle.advance(sp, 1e-3, armed=True)
        out.append(quat_to_euler(vehicle.state[6:10])[axis])
    return np.array(out)


def settling_time_s(response: np.ndarray, target: float, band: float = 0.02) -> float:
    outside = np.nonzero(np.abs(response - target) > band * abs(target))[0]
    return 0.0 if outside.size == 0 else (outside[-1] + 1) * 1e-3


def test_paper_gains_and_the_loop_they_make() -> None:
    gains = AttitudeGains.from_params(ParamStore())
    assert (gains.beta1_1_s, gains.beta2) == (7.58, 3.24)
    assert gains.natural_frequency_rad_s == pytest.approx(13.64, abs=0.01)
    assert gains.damping_ratio == pytest.approx(0.90)


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("step_deg", [5.0, 10.0, 20.0])
def test_roll_pitch_step(axis: int, step_deg: float) -> None:
    target = math.radians(step_deg)
    response = step_response(axis, target, 1.5)
    overshoot = (response.max() - target) / target
    assert overshoot < 0.05
    assert settling_time_s(response, target) < 0.6
    assert response[-1] == pytest.approx(target, rel=0.01)


def test_yaw_step() -> None:
    target = math.radians(20.0)
    response = step_response(2, target, 3.0)
    assert (response.max() - target) / target < 0.05
    assert settling_time_s(response, target) < 2.0


def test_attitude_error_is_the_shortest_rotation() -> None:
    q = quat_from_euler(0.0, 0.0, math.radians(170))
    q_sp = quat_from_euler(0.0, 0.0, math.radians(-170))
    err = attitude_error(q, q_sp)
    assert err[2] == pytest.approx(math.radians(20.0))  # +20 deg, not -340 deg
    assert np.allclose(attitude_error(q, q), 0.0)
