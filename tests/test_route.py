"""missions.route: DO_CHANGE_SPEED and "here" mean one thing to the companion and the SITL.

PX4's SPEED_TYPE (param1): 0/1 horizontal, 2 climb, 3 descent. The companion's legs
(``companion.trajectory``) and the SITL's AUTO.MISSION (``sitl.navigator``) are both
asked; a climb-speed item must not change the horizontal speed in either (it did in
the SITL).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.trajectory import waypoints_from_mission
from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Frame, Mission, MissionError, MissionItem
from missions.route import MissionSpeeds, target_enu
from sitl.navigator import MissionRunner, NavContext
from sitl.params import ParamStore
from sitl.sensors import EstimatedState

START = np.array([0.0, 0.0, 1.0])


def speed(param1: float, param2: float) -> MissionItem:
    return MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=param1,
                       param2=param2)


def waypoint(x: float, y: float, z: float) -> MissionItem:
    return MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, x=x, y=y, z=z)


@pytest.mark.parametrize(("items", "expected"), [
    ((speed(0, 0.3),), MissionSpeeds(horizontal_m_s=0.3)),
    ((speed(1, 0.3),), MissionSpeeds(horizontal_m_s=0.3)),
    ((speed(2, 0.1),), MissionSpeeds(climb_m_s=0.1)),
    ((speed(3, 0.15),), MissionSpeeds(descent_m_s=0.15)),
    ((speed(1, 0.3), speed(1, -1)), MissionSpeeds(horizontal_m_s=0.3)),
    ((speed(1, 0.3), speed(1, math.nan)), MissionSpeeds(horizontal_m_s=0.3)),
    ((speed(1, 0.3), speed(2, 0.1), speed(1, -2)), MissionSpeeds(climb_m_s=0.1)),
])
def test_speed_types_as_px4_names_them(items: tuple, expected: MissionSpeeds) -> None:
    speeds = MissionSpeeds()
    for item in items:
        speeds = speeds.after(item)
    assert speeds == expected


@pytest.mark.parametrize(("item", "field"), [
    (speed(7, 0.3), "param1"), (speed(math.nan, 0.3), "param1"), (speed(1, 0.0), "param2"),
    (speed(1, -3.0), "param2"), (speed(1, math.inf), "param2"),
])
def test_speeds_that_mean_nothing_name_the_field(item: MissionItem, field: str) -> None:
    with pytest.raises(MissionError) as caught:
        MissionSpeeds().after(item)
    assert caught.value.field == field


def _sitl_peak_speeds(items: list[MissionItem]) -> tuple[float, float]:
    """(peak horizontal, peak vertical) speed of the SITL's setpoints for the first leg."""
    ctx = NavContext(ParamStore(), DEFAULT_ORIGIN, np.zeros(3), landed=False)
    est = EstimatedState(0.0, START.copy(), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    runner = MissionRunner(items, 0, est, ctx, 0.0, on_current=lambda s: None,
                           on_reached=lambda s: None)
    horizontal = vertical = 0.0
    for t in np.arange(0.0, 20.0, 0.05):
        sp = runner.setpoint(EstimatedState(float(t), START.copy(), np.zeros(3),
                                            est.q_wxyz, np.zeros(3)), ctx)
        if sp is not None and sp.vel_enu_m_s is not None:
            horizontal = max(horizontal, float(np.hypot(*sp.vel_enu_m_s[:2])))
            vertical = max(vertical, abs(float(sp.vel_enu_m_s[2])))
    return horizontal, vertical


def test_a_climb_speed_leaves_the_horizontal_speed_alone_on_both_sides() -> None:
    items = [speed(1, 0.3), speed(2, 0.1), waypoint(0.0, 1.0, 1.0)]
    horizontal, _ = _sitl_peak_speeds(items)
    assert horizontal == pytest.approx(0.3, abs=1e-6)  # was 0.1: param1 2 taken as horizontal
    (leg,) = waypoints_from_mission(Mission(items=tuple(items)), DEFAULT_ORIGIN,
                                    DEFAULT_ORIGIN.alt_m, START)
    assert leg.speed_m_s == pytest.approx(0.3)


def test_climb_and_descent_speeds_reach_the_sitl() -> None:
    _, up = _sitl_peak_speeds([speed(2, 0.1), waypoint(0.0, 0.0, 2.0)])
    _, down = _sitl_peak_speeds([speed(3, 0.15), speed(2, 0.1), waypoint(0.0, 0.0, 0.5)])
    assert up == pytest.approx(0.1, abs=1e-6) and down == pytest.approx(0.15, abs=1e-6)


@pytest.mark.parametrize(("x", "y", "z", "expected"), [
    (math.nan, math.nan, 2.0, (0.5, -0.5, 2.0)),  # NaN lat/lon: here, at the item's altitude
    (0.0, 0.0, 2.0, (0.5, -0.5, 2.0)),  # (0, 0), as QGroundControl writes "here"
    (None, None, math.nan, None),  # NaN altitude: the current one
])
def test_here_in_one_place(x: float | None, y: float | None, z: float,
                           expected: tuple | None) -> None:
    current = np.array([0.5, -0.5, 1.25])
    lat, lon, _ = DEFAULT_ORIGIN.enu_to_geodetic(np.array([3.0, 4.0, 0.0]))
    item = MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL_RELATIVE_ALT_INT,
                       x=lat if x is None else x, y=lon if y is None else y, z=z)
    pos = target_enu(item, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, current)
    want = np.array(expected if expected is not None else (3.0, 4.0, 1.25))
    np.testing.assert_allclose(pos, want, atol=1e-6)
    # the companion's legs and the SITL's targets use the same rule
    (leg,) = waypoints_from_mission(Mission(items=(item,)), DEFAULT_ORIGIN,
                                    DEFAULT_ORIGIN.alt_m, current)
    np.testing.assert_allclose(leg.target_m, want, atol=1e-6)


def test_the_flight_check_knows_the_same_speed_types() -> None:
    from missions.mission_io import SPEED_TYPES
    from missions.route import SPEED_TYPE_AXIS

    assert set(SPEED_TYPES) == set(SPEED_TYPE_AXIS)
