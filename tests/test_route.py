"""missions.route: DO_CHANGE_SPEED, "here" and the climb before a first item that is not
a take-off mean one thing to the companion, the SITL and the GCS's drawing.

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
                                    DEFAULT_ORIGIN.alt_m, START, in_air=True)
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
                                    DEFAULT_ORIGIN.alt_m, current, in_air=True)
    np.testing.assert_allclose(leg.target_m, want, atol=1e-6)


def test_the_flight_check_knows_the_same_speed_types() -> None:
    from missions.mission_io import SPEED_TYPES
    from missions.route import SPEED_TYPE_AXIS

    assert set(SPEED_TYPES) == set(SPEED_TYPE_AXIS)


# --- one mission, three readers: AUTO.MISSION, the companion, the GCS's drawing ------------


def _global(x: float, y: float, z: float, command: int = Command.NAV_WAYPOINT) -> MissionItem:
    """An item at world ENU (x, y) and z above home (home on the origin), as QGC writes it;
    NaN x, y: "here"."""
    lat, lon = (math.nan, math.nan) if math.isnan(x) else \
        DEFAULT_ORIGIN.enu_to_geodetic(np.array([x, y, 0.0]))[:2]
    return MissionItem(command=command, frame=Frame.GLOBAL_RELATIVE_ALT_INT, x=lat, y=lon, z=z)


#: take off, fast level leg, slow climb "here", slanted descent at the descent speed,
#: back to the default speed, land beside
SPEED_MISSION = Mission(items=(
    _global(math.nan, math.nan, 1.0, Command.NAV_TAKEOFF),
    speed(1, 0.3), _global(0.0, 1.0, 1.0),
    speed(2, 0.1), _global(math.nan, math.nan, 1.5),
    speed(3, 0.15), _global(1.0, 1.0, 0.8),
    speed(1, -2), _global(1.0, 2.0, 0.0, Command.NAV_LAND),
))


def _fly_auto_mission(items: list[MissionItem], *, dt_s: float = 0.02, until_s: float = 120.0,
                      params: dict[str, float] | None = None,
                      start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      path: list[np.ndarray] | None = None,
                      ) -> tuple[dict[int, np.ndarray], dict[int, tuple[float, float]], set[int]]:
    """The SITL's AUTO.MISSION with a vehicle that is where its setpoint says: the position
    at which each item was reached, each item's peak (horizontal, vertical) setpoint
    speed, and the items during which it says it is landing. Started on the ground (home
    at the origin) unless ``start_enu_m`` is above it; ``path`` collects the positions."""
    pos = np.array(start_enu_m, dtype=float)
    ctx = NavContext(ParamStore(params), DEFAULT_ORIGIN, np.zeros(3), landed=pos[2] <= 0.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    reached: dict[int, np.ndarray] = {}
    peaks: dict[int, tuple[float, float]] = {}
    landing: set[int] = set()  # the items during which it says LANDING
    runner = MissionRunner(items, 0, EstimatedState(0.0, pos.copy(), np.zeros(3), q, np.zeros(3)),
                           ctx, 0.0, on_current=lambda s: None,
                           on_reached=lambda s: reached.setdefault(s, pos.copy()))
    for t in np.arange(0.0, until_s, dt_s):
        sp = runner.setpoint(EstimatedState(float(t), pos.copy(), np.zeros(3), q, np.zeros(3)),
                             ctx)
        if runner.done:
            break
        if sp is None:
            continue
        vel = np.zeros(3) if sp.vel_enu_m_s is None else sp.vel_enu_m_s
        if runner.landing:
            landing.add(runner.seq)
        h, v = peaks.get(runner.seq, (0.0, 0.0))
        peaks[runner.seq] = (max(h, float(np.hypot(*vel[:2]))), max(v, abs(float(vel[2]))))
        target = np.where(np.isfinite(sp.pos_enu_m), sp.pos_enu_m, pos + vel * dt_s)
        pos = np.array([target[0], target[1], max(target[2], 0.0)])  # the ground stops it
        if path is not None:
            path.append(pos.copy())
        ctx.landed = pos[2] <= 0.0 and vel[2] <= 0.0
    assert runner.done, f"AUTO.MISSION still at item {runner.seq} after {until_s} s"
    return reached, peaks, landing


def _check_reached(legs, reached, peaks) -> None:
    """The SITL's AUTO.MISSION reached every item's last leg end at the legs' speeds."""
    for item in {leg.item for leg in legs}:
        mine = [leg for leg in legs if leg.item == item]
        np.testing.assert_allclose(reached[item], mine[-1].target_enu_m, atol=0.06,
                                   err_msg=f"item {item}")  # NAV_ACC_RAD 0.05 m
        h = max(leg.horizontal_speed_m_s for leg in mine)
        v = max(abs(leg.vertical_speed_m_s) for leg in mine)
        np.testing.assert_allclose(peaks[item], (h, v), atol=1e-4,  # geodetic round-off
                                   err_msg=f"item {item}")


def _check_legs(legs, want) -> None:
    """legs against (kind, item, end, horizontal speed, vertical speed) rows."""
    got = [(leg.kind, leg.item, leg.target_enu_m, leg.horizontal_speed_m_s,
            leg.vertical_speed_m_s) for leg in legs]
    assert [g[:2] for g in got] == [w[:2] for w in want]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose([*g[2], *g[3:]], [*w[2], *w[3:]], atol=1e-6,
                                   err_msg=str(w[:2]))


def test_a_do_change_speed_mission_flies_the_same_everywhere() -> None:
    from gcs.mission_edit import polyline
    from missions.route import DEFAULT_TAKEOFF_ALT_M, LegKind, mission_legs, route_points

    start = np.zeros(3)
    legs = mission_legs(SPEED_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, start,
                        takeoff_alt_m=DEFAULT_TAKEOFF_ALT_M)
    # what it means, decided once: the route's legs and their per-axis speeds
    want = [  # kind, item, end, horizontal speed, vertical speed
        (LegKind.TAKEOFF, 0, (0.0, 0.0, 1.0), 0.0, 0.2),  # the take-off speed
        (LegKind.WAYPOINT, 2, (0.0, 1.0, 1.0), 0.3, 0.0),  # ground speed 0.3
        (LegKind.WAYPOINT, 4, (0.0, 1.0, 1.5), 0.0, 0.1),  # "here", climb speed 0.1
        (LegKind.WAYPOINT, 6, (1.0, 1.0, 0.8), 0.15 / 0.7, -0.15),  # descent speed binds
        (LegKind.APPROACH, 8, (1.0, 2.0, 0.8), 0.2, 0.0),  # back to the default
        (LegKind.LAND, 8, (1.0, 2.0, 0.0), 0.0, -0.2),  # the landing speed
    ]
    _check_legs(legs, want)

    # the companion flies those legs (its landing aims below the ground, to meet it sinking)
    companion = waypoints_from_mission(SPEED_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m,
                                       start, ground_z_m=0.0)
    assert [(c.label, c.speed_m_s, c.hold_s) for c in companion] == \
        [(r.label, r.speed_m_s, r.hold_s) for r in legs]
    np.testing.assert_allclose([c.target_m for c in companion[:-1]],
                               [r.target_enu_m for r in legs[:-1]], atol=1e-9)
    assert companion[-1].target_m[:2] == legs[-1].target_enu_m[:2]

    # the SITL's AUTO.MISSION reaches every leg's end at the leg's speeds
    reached, peaks, landing = _fly_auto_mission(list(SPEED_MISSION.items))
    assert landing == {8}  # EXTENDED_SYS_STATE's LANDING: in the land item's descent only
    _check_reached(legs, reached, peaks)

    # the GCS draws that path: from home, the "here" climb and the approach included
    drawn = polyline(SPEED_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, start_enu=start)
    np.testing.assert_allclose(drawn, route_points(start, legs), atol=1e-9)
    np.testing.assert_allclose(drawn, [start, *(leg.target_enu_m for leg in legs)], atol=1e-6)


def test_the_vehicle_speeds_have_one_source() -> None:
    """The SITL's MPC_* defaults are missions.route.DEFAULT_SPEEDS, the companion's too."""
    from missions.route import DEFAULT_SPEEDS
    from sitl.navigator import vehicle_speeds

    assert vehicle_speeds(ParamStore()) == DEFAULT_SPEEDS
    assert vehicle_speeds(ParamStore({"MPC_TKO_SPEED": 0.3})).takeoff_m_s == 0.3


@pytest.mark.parametrize("takeoff_m_s", [0.2, 0.15])
def test_the_take_off_climbs_at_the_take_off_speed_on_both_sides(takeoff_m_s: float) -> None:
    """MPC_TKO_SPEED on the SITL, FlightSpeeds.takeoff_m_s for the companion: the same
    climb (a climb-speed item before the take-off changes neither)."""
    from dataclasses import replace as with_field

    from missions.route import DEFAULT_SPEEDS

    items = [speed(2, 0.1), _global(math.nan, math.nan, 1.0, Command.NAV_TAKEOFF),
             _global(0.0, 0.5, 1.0)]
    _, peaks, _ = _fly_auto_mission(items, params={"MPC_TKO_SPEED": takeoff_m_s})
    legs = waypoints_from_mission(Mission(items=tuple(items)), DEFAULT_ORIGIN,
                                  DEFAULT_ORIGIN.alt_m, np.zeros(3),
                                  speeds=with_field(DEFAULT_SPEEDS, takeoff_m_s=takeoff_m_s))
    assert legs[0].label == "item 1" and legs[0].speed_m_s == pytest.approx(takeoff_m_s)
    assert peaks[1][1] == pytest.approx(takeoff_m_s, abs=1e-6)


# --- from the ground without a take-off item: PX4's inserted take-off, for all three ------

#: no take-off item: a ground-speed and a climb-speed item (the climb ignores both: it
#: is a take-off), a first waypoint off the pad and below the take-off altitude, a level
#: leg, a landing beneath the last waypoint
NO_TAKEOFF_MISSION = Mission(items=(
    speed(1, 0.3), speed(2, 0.1),
    _global(0.6, 0.0, 1.0), _global(0.6, 0.8, 1.0),
    _global(0.6, 0.8, 0.0, Command.NAV_LAND),
))


@pytest.mark.parametrize("takeoff_alt_m", [1.5, 2.0])
def test_a_mission_without_a_take_off_flies_the_same_everywhere(takeoff_alt_m: float) -> None:
    """From the ground, the first waypoint comes after a vertical climb to the take-off
    altitude (the SITL's MIS_TAKEOFF_ALT, the companion's and the GCS's takeoff_alt_m),
    not along a slant across the ground: in the route, the companion's legs, the SITL's
    AUTO.MISSION and the GCS's drawing alike."""
    from gcs.mission_edit import polyline
    from missions.route import LegKind, mission_legs, route_points

    start = np.zeros(3)
    legs = mission_legs(NO_TAKEOFF_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, start,
                        takeoff_alt_m=takeoff_alt_m)
    drop_m = takeoff_alt_m - 1.0  # from the top of the climb down to the first waypoint
    want = [  # kind, item, end, horizontal speed, vertical speed
        (LegKind.TAKEOFF, 2, (0.0, 0.0, takeoff_alt_m), 0.0, 0.2),  # the take-off speed
        (LegKind.WAYPOINT, 2, (0.6, 0.0, 1.0), min(0.3, 0.2 * 0.6 / drop_m),
         -min(0.2, 0.3 * drop_m / 0.6)),  # slanted down: the slower axis binds
        (LegKind.WAYPOINT, 3, (0.6, 0.8, 1.0), 0.3, 0.0),
        (LegKind.LAND, 4, (0.6, 0.8, 0.0), 0.0, -0.2),
    ]
    _check_legs(legs, want)

    companion = waypoints_from_mission(NO_TAKEOFF_MISSION, DEFAULT_ORIGIN,
                                       DEFAULT_ORIGIN.alt_m, start, ground_z_m=0.0,
                                       takeoff_alt_m=takeoff_alt_m)
    assert [(c.label, c.speed_m_s, c.hold_s) for c in companion] == \
        [(r.label, r.speed_m_s, r.hold_s) for r in legs]
    np.testing.assert_allclose([c.target_m for c in companion[:-1]],
                               [r.target_enu_m for r in legs[:-1]], atol=1e-9)

    path: list[np.ndarray] = []
    reached, peaks, _ = _fly_auto_mission(list(NO_TAKEOFF_MISSION.items), path=path,
                                          params={"MIS_TAKEOFF_ALT": takeoff_alt_m})
    _check_reached(legs, reached, peaks)
    heights = np.array([p[2] for p in path])
    top = int(np.argmax(heights >= takeoff_alt_m - 1e-6))
    assert heights[top] >= takeoff_alt_m - 1e-6 and heights.max() <= takeoff_alt_m + 1e-6
    assert max(math.hypot(p[0], p[1]) for p in path[:top + 1]) < 1e-6  # straight up first

    drawn = polyline(NO_TAKEOFF_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, start_enu=start,
                     takeoff_alt_m=takeoff_alt_m)
    np.testing.assert_allclose(drawn, route_points(start, legs), atol=1e-9)
    np.testing.assert_allclose(drawn, [start, *(leg.target_enu_m for leg in legs)], atol=1e-6)


@pytest.mark.parametrize(("start", "items", "kinds"), [
    # in the air, below the take-off altitude: straight to the item (PX4 inserts no climb)
    ((0.0, 0.0, 0.5), (_global(0.6, 0.0, 0.8),), ["waypoint"]),
    # on the ground, a landing first: it lands where it stands, nothing climbs
    ((0.0, 0.0, 0.0), (_global(math.nan, math.nan, 0.0, Command.NAV_LAND),), ["land"]),
])
def test_no_climb_in_the_air_nor_before_a_landing(start: tuple[float, float, float],
                                                  items: tuple[MissionItem, ...],
                                                  kinds: list[str]) -> None:
    from missions.route import DEFAULT_TAKEOFF_ALT_M, mission_legs

    here = np.array(start)
    in_air = bool(here[2] > 0.0)
    mission = Mission(items=items)
    legs = mission_legs(mission, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, here,
                        takeoff_alt_m=DEFAULT_TAKEOFF_ALT_M, in_air=in_air)
    assert [leg.kind.value for leg in legs] == kinds
    highest = max([here[2], *(leg.target_enu_m[2] for leg in legs)])
    assert highest < DEFAULT_TAKEOFF_ALT_M
    companion = waypoints_from_mission(mission, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, here,
                                       in_air=in_air)
    assert [(c.label, c.speed_m_s) for c in companion] == [(r.label, r.speed_m_s) for r in legs]
    assert max(c.target_m[2] for c in companion) <= highest
    path: list[np.ndarray] = []
    reached, _, _ = _fly_auto_mission(list(items), start_enu_m=start, path=path)
    assert max((p[2] for p in path), default=here[2]) <= highest + 1e-9
    np.testing.assert_allclose(reached[len(items) - 1], legs[-1].target_enu_m, atol=0.06)


@pytest.mark.parametrize("takeoff_alt_m", [0.0, 0.1, 150.0, math.nan, math.inf])
def test_a_take_off_altitude_outside_its_range_is_refused(takeoff_alt_m: float) -> None:
    from missions.route import mission_legs

    with pytest.raises(ValueError, match="takeoff_alt_m"):
        mission_legs(NO_TAKEOFF_MISSION, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, np.zeros(3),
                     takeoff_alt_m=takeoff_alt_m)


def test_from_the_ground_both_pilots_climb_straight_up_before_the_first_waypoint() -> None:
    """Flown for real in lockstep (the SITL's rigid body and inner loop; AUTO.MISSION's
    cascade, then the companion's pilot core in OFFBOARD): the true path rises off the
    pad to the take-off altitude before it moves across, then reaches the first item.
    Read as a slant from the pad, at 0.75 m up it would already be 0.3 m across."""
    from lockstep.runner import Scene, fly_auto_mission, fly_finite_time
    from missions.route import DEFAULT_TAKEOFF_ALT_M

    first = (0.6, 0.0, 1.0)
    mission = Mission(items=(_global(*first), _global(0.6, 0.0, 0.0, Command.NAV_LAND)))
    for name, fly in (("AUTO.MISSION", fly_auto_mission), ("companion", fly_finite_time)):
        result = fly(mission, Scene(), max_time_s=60.0)
        assert result.landed and result.crash is None, name
        x, y, z = (result.column(f"true_{axis}") for axis in "xyz")
        top = int(np.argmax(z >= DEFAULT_TAKEOFF_ALT_M - 0.05))
        assert z[top] >= DEFAULT_TAKEOFF_ALT_M - 0.05 and z.max() < DEFAULT_TAKEOFF_ALT_M + 0.1, \
            (name, z.max())
        across = float(np.max(np.hypot(x[:top + 1], y[:top + 1])))
        assert across < 0.05, (name, across)  # straight up first
        miss = float(np.min(np.linalg.norm(np.c_[x, y, z] - first, axis=1)))
        assert miss < 0.1, (name, miss)


def test_the_companions_takeoff_alt_reaches_its_plan_and_its_command_line_checks_it(
        capsys: pytest.CaptureFixture[str]) -> None:
    """--takeoff-alt is the companion's takeoff_alt_m: its plan climbs that high first;
    outside TAKEOFF_ALT_RANGE_M the command line refuses it before connecting."""
    from companion.__main__ import main
    from companion.controller import ControllerConfig
    from companion.estimates import ESTIMATE_VELOCITY_ERROR_STD_M_S
    from companion.mission_flight import plan_flight

    # The mission's 0.3 m/s leg: above what the governor holds on a GPS-grade estimate
    # (0.245 m/s), within it on an RTK-grade one (0.464 m/s).
    rtk_grade = ControllerConfig(velocity_error_std_m_s=ESTIMATE_VELOCITY_ERROR_STD_M_S["rtk"])
    plans = {alt: plan_flight(NO_TAKEOFF_MISSION, origin=DEFAULT_ORIGIN,
                              home_alt_amsl_m=DEFAULT_ORIGIN.alt_m, home_enu_m=np.zeros(3),
                              start_enu_m=np.zeros(3), config=rtk_grade,
                              takeoff_alt_m=alt) for alt in (1.5, 2.5)}
    for alt, plan in plans.items():
        assert plan.legs[0].target_m == pytest.approx((0.0, 0.0, alt)), alt
    assert main(["--takeoff-alt", "0.05"]) == 2
    assert "--takeoff-alt" in capsys.readouterr().err
