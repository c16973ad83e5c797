"""Law + trajectory + saturation + attitude extraction, flying Scenario 1 on a point mass.

The companion runs the law at a fixed rate and holds its command in between (zero-order
hold). The point mass then accelerates exactly as the commanded thrust and attitude
would make it (inner loop assumed perfect, no drag): xi_ddot = (T/m) R e3 - g e3, which
is the saturated u. Constant acceleration over a period integrates exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.attitude_setpoint import acceleration_from_attitude, thrust_and_attitude
from companion.control_law import FiniteTimeGains, saturate_acceleration, virtual_control
from companion.trajectory import Leg, Trajectory
from missions.frames import STANDARD_GRAVITY_M_S2

G = STANDARD_GRAVITY_M_S2
MASS = 1.5
LIMITS = {"max_tilt_rad": math.radians(35.0), "min_thrust_n": 0.1 * MASS * G,
          "max_thrust_n": 2.0 * MASS * G, "mass_kg": MASS, "g": G}
START = np.array([1.2, 0.0, 0.3])
SCENARIO1 = [Leg((1.2, 0.0, 1.5), 0.2), Leg((1.2, 1.5, 1.5), 0.2), Leg((1.2, 1.5, 0.0), 0.2)]


def _fly(tr: Trajectory, gains: FiniteTimeGains, rate_hz: float, offset: np.ndarray,
         yaw_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Times, tracking errors r - xi, velocities and thrusts at every control step."""
    h = 1.0 / rate_hz
    xi, v = START - offset, np.zeros(3)
    times, errors, speeds, thrusts = [], [], [], []
    for k in range(round((tr.end_time_s + 2.0) * rate_hz)):
        t = k * h
        ref = tr.sample(t)
        u = virtual_control(ref.pos_m, ref.vel_m_s, ref.acc_m_s2, xi, v, gains)
        sp = thrust_and_attitude(saturate_acceleration(u, **LIMITS), yaw_rad, mass_kg=MASS, g=G)
        a = acceleration_from_attitude(sp.thrust_n, sp.q_wxyz, mass_kg=MASS, g=G)
        times.append(t)
        errors.append(ref.pos_m - xi)
        speeds.append(v)
        thrusts.append(sp.thrust_n)
        xi, v = xi + v * h + 0.5 * a * h * h, v + a * h
    return np.array(times), np.array(errors), np.array(speeds), np.array(thrusts)


@pytest.mark.parametrize("gains", [FiniteTimeGains.paper_formula(),
                                   FiniteTimeGains.paper_printed()], ids=["formula", "printed"])
@pytest.mark.parametrize("rate_hz", [50.0, 100.0])
@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.05, -0.08, 0.1)], ids=["on", "off"])
def test_scenario1_tracks_to_sub_millimetre(gains: FiniteTimeGains, rate_hz: float,
                                            offset: tuple) -> None:
    tr = Trajectory.from_waypoints(START, SCENARIO1)
    times, errors, speeds, thrusts = _fly(tr, gains, rate_hz, np.array(offset), 0.5 * math.pi)
    (inspect,) = [iv for iv in tr.phase_intervals() if iv.phase == "inspect"]
    horizontal = (times >= inspect.start_s) & (times <= inspect.end_s)
    assert horizontal.sum() > 0.9 * (inspect.end_s - inspect.start_s) * rate_hz
    assert np.linalg.norm(errors[horizontal], axis=1).max() < 1e-3
    # The whole flight, including the initial offset, respects the speed limits.
    assert np.all(np.abs(speeds) < np.asarray(gains.speed_limit_m_s))
    assert np.all(thrusts <= LIMITS["max_thrust_n"] + 1e-9)
    # And lands where it should, at rest.
    np.testing.assert_allclose(tr.end_pos_m - errors[-1], [1.2, 1.5, 0.0], atol=1e-4)
    assert np.abs(speeds[-1]).max() < 1e-4
