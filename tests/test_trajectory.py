"""Reference trajectory: continuity, limits, phases, Scenario 1, replanning, missions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.trajectory import LAND_BELOW_GROUND_M, Leg, Trajectory, waypoints_from_mission
from missions.frames import DEFAULT_ORIGIN
from missions.mission import Command, Frame, Mission, MissionError, MissionItem

M = np.array([0.5, 0.5, 0.5])
A_MAX = 0.5
START = (1.2, 0.0, 0.3)
SCENARIO1 = [Leg((1.2, 0.0, 1.5), 0.2), Leg((1.2, 1.5, 1.5), 0.2), Leg((1.2, 1.5, 0.0), 0.2)]


def _ramp_s(speed: float, a_max: float = A_MAX) -> float:
    """Ramp time of the minimum-jerk speed profile: peak acceleration 1.875 V / T_r."""
    return 1.875 * speed / a_max


def _dense(tr: Trajectory, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    times = np.arange(tr.t0_s, tr.end_time_s + 0.5, dt)
    samples = [tr.sample(float(t)) for t in times]
    return (times, np.array([s.pos_m for s in samples]), np.array([s.vel_m_s for s in samples]),
            np.array([s.acc_m_s2 for s in samples]))


def _assert_continuous(tr: Trajectory, v_max: float, a_max: float, j_max: float,
                       dt: float = 1e-3) -> None:
    """No step in pos/vel/acc larger than the rate bound allows, and derivatives agree."""
    _, pos, vel, acc = _dense(tr, dt)
    steps = [np.linalg.norm(np.diff(x, axis=0), axis=1) for x in (pos, vel, acc)]
    for step, rate in zip(steps, (v_max, a_max, j_max), strict=True):
        assert step.max() <= rate * dt * (1.0 + 1e-6) + 1e-12
    # vel and acc are the derivatives of pos and vel (central differences).
    np.testing.assert_allclose((pos[2:] - pos[:-2]) / (2 * dt), vel[1:-1], atol=j_max * dt**2)
    np.testing.assert_allclose((vel[2:] - vel[:-2]) / (2 * dt), acc[1:-1], atol=j_max * dt)


# --- Scenario 1 ---------------------------------------------------------------------------


@pytest.mark.parametrize("a_max", [0.25, 0.5, 1.0])
def test_scenario1_phases_and_durations(a_max: float) -> None:
    tr = Trajectory.from_waypoints(START, SCENARIO1, a_max_m_s2=a_max)
    t_r = _ramp_s(0.2, a_max)
    expected = [("takeoff", 1.2 / 0.2 + t_r), ("inspect", 1.5 / 0.2 + t_r),
                ("descend", 1.5 / 0.2 + t_r)]
    intervals = tr.phase_intervals()
    assert [iv.phase for iv in intervals] == [p for p, _ in expected]
    t = 0.0
    for iv, (_, duration) in zip(intervals, expected, strict=True):
        assert iv.start_s == pytest.approx(t)
        assert iv.end_s - iv.start_s == pytest.approx(duration)
        t = iv.end_s
    assert tr.duration_s == pytest.approx(t)
    # Corners are reached exactly, at rest.
    for iv, corner in zip(intervals, [(1.2, 0.0, 1.5), (1.2, 1.5, 1.5), (1.2, 1.5, 0.0)],
                          strict=True):
        s = tr.sample(iv.end_s - 1e-12)
        np.testing.assert_allclose(s.pos_m, corner, atol=1e-9)
        np.testing.assert_allclose(s.vel_m_s, 0.0, atol=1e-9)
    # Cruise in the middle of each phase at the requested 0.2 m/s along the right axis.
    for iv, axis, sign in zip(intervals, (2, 1, 2), (1, 1, -1), strict=True):
        s = tr.sample(0.5 * (iv.start_s + iv.end_s))
        assert s.phase == iv.phase
        assert s.vel_m_s[axis] == pytest.approx(sign * 0.2)
    done = tr.sample(tr.end_time_s + 3.0)
    assert done.phase == "done" and done.segment_index == 2
    np.testing.assert_allclose(done.pos_m, (1.2, 1.5, 0.0))
    assert not done.vel_m_s.any() and not done.acc_m_s2.any()
    before = tr.sample(-1.0)
    np.testing.assert_allclose(before.pos_m, START)
    assert before.phase == "takeoff" and before.segment_index == 0


@pytest.mark.parametrize("a_max", [0.25, 0.5, 1.0])
def test_scenario1_is_continuous_and_within_limits(a_max: float) -> None:
    tr = Trajectory.from_waypoints(START, SCENARIO1, a_max_m_s2=a_max)
    # Jerk of the ramp peaks at (10/sqrt 3) V / T_r^2; the test uses a looser 6 V / T_r^2.
    j_max = 6.0 * 0.2 / _ramp_s(0.2, a_max) ** 2
    _assert_continuous(tr, v_max=0.2, a_max=a_max, j_max=j_max)
    _, _, vel, acc = _dense(tr, 1e-2)
    assert np.all(np.abs(vel) < M)
    assert np.abs(vel).max() == pytest.approx(0.2)
    assert np.linalg.norm(acc, axis=1).max() == pytest.approx(a_max, rel=1e-3)
    assert np.linalg.norm(acc, axis=1).max() <= a_max * (1 + 1e-12)


def test_scenario1_stays_on_its_segments() -> None:
    tr = Trajectory.from_waypoints(START, SCENARIO1)
    for t in np.linspace(0.0, tr.end_time_s, 2001):
        s = tr.sample(float(t))
        assert s.pos_m[0] == pytest.approx(1.2, abs=1e-12)
        if s.phase == "inspect":
            assert s.pos_m[2] == pytest.approx(1.5, abs=1e-12)
        else:
            assert s.pos_m[1] in (pytest.approx(0.0, abs=1e-12), pytest.approx(1.5, abs=1e-12))


# --- speed limits --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("target", "speed"),
    [((1.0, 2.0, 0.0), 0.5), ((1.0, 2.0, 0.0), 0.8), ((4.0, 3.0, 0.0), 0.71),
     ((1.0, 0.0, -2.0), 0.5)],
)
def test_speed_at_or_above_the_limit_is_rejected(target: tuple, speed: float) -> None:
    with pytest.raises(ValueError, match="not below the limit"):
        Trajectory.from_waypoints((0.0, 0.0, 0.0), [Leg((1.0, 0.0, 0.0), 0.2),
                                                     Leg(target, speed, label="bad")])


def test_diagonal_leg_below_per_axis_limit_is_allowed() -> None:
    # 0.6 m/s along a 45 degree diagonal is 0.424 m/s per axis.
    tr = Trajectory.from_waypoints((0.0, 0.0, 0.0), [Leg((3.0, 3.0, 0.0), 0.6)])
    _, _, vel, _ = _dense(tr, 1e-2)
    assert np.abs(vel).max() == pytest.approx(0.6 / math.sqrt(2.0))
    assert tr.phase_intervals()[0].phase == "inspect"


@pytest.mark.parametrize("v0", [(0.5, 0.0, 0.0), (0.0, -0.6, 0.0)])
def test_start_velocity_at_the_limit_is_rejected(v0: tuple) -> None:
    with pytest.raises(ValueError, match="start velocity"):
        Trajectory.from_waypoints((0.0, 0.0, 1.0), SCENARIO1, start_vel_m_s=v0)


@pytest.mark.parametrize("leg", [{"speed_m_s": 0.0}, {"speed_m_s": math.nan},
                                 {"hold_s": -1.0}, {"target_m": (0.0, math.inf, 0.0)}])
def test_bad_legs_are_rejected(leg: dict) -> None:
    with pytest.raises(ValueError):
        Leg(**{"target_m": (0.0, 0.0, 1.0), "speed_m_s": 0.2, **leg})


@pytest.mark.parametrize("length", [0.001, 0.02, 0.05])
def test_short_leg_peaks_below_the_requested_speed(length: float) -> None:
    tr = Trajectory.from_waypoints((0.0, 0.0, 1.0), [Leg((0.0, length, 1.0), 0.2)])
    peak = math.sqrt(length * A_MAX / 1.875)
    assert peak < 0.2
    _, pos, vel, acc = _dense(tr, 1e-3)
    assert np.abs(vel).max() == pytest.approx(peak, rel=1e-4)
    assert np.linalg.norm(acc, axis=1).max() <= A_MAX * (1 + 1e-9)
    np.testing.assert_allclose(pos[-1], (0.0, length, 1.0), atol=1e-12)
    _assert_continuous(tr, v_max=peak, a_max=A_MAX, j_max=6.0 * A_MAX**2 / (1.875**2 * peak))


# --- holds and replanning ------------------------------------------------------------------


def test_hold_hovers_and_counts_in_the_duration() -> None:
    tr = Trajectory.from_waypoints((0.0, 0.0, 1.5), [Leg((0.0, 1.0, 1.5), 0.2, hold_s=4.0),
                                                      Leg((0.0, 1.5, 1.5), 0.2)])
    line1 = 1.0 / 0.2 + _ramp_s(0.2)
    assert tr.duration_s == pytest.approx(line1 + 4.0 + 0.5 / 0.2 + _ramp_s(0.2))
    for t in np.linspace(line1, line1 + 4.0, 9):
        s = tr.sample(float(t))
        np.testing.assert_allclose(s.pos_m, (0.0, 1.0, 1.5), atol=1e-12)
        assert not s.vel_m_s.any() and s.phase == "inspect"
    assert [iv.phase for iv in tr.phase_intervals()] == ["inspect"]


@pytest.mark.parametrize("t_switch", [7.0, 8.0, 10.3, 14.6])
def test_replanned_detour_continues_the_running_reference(t_switch: float) -> None:
    """Interruption protocol: from the running reference, hover aside, then resume."""
    nominal = Trajectory.from_waypoints(START, SCENARIO1)
    now = nominal.sample(t_switch)
    assert now.phase == "inspect"
    hover = (now.pos_m[0] - 0.3, now.pos_m[1], now.pos_m[2])
    detour = Trajectory.from_waypoints(
        now.pos_m,
        [Leg(hover, 0.2, hold_s=5.0), Leg((1.2, float(now.pos_m[1]), 1.5), 0.2),
         Leg((1.2, 1.5, 1.5), 0.2), Leg((1.2, 1.5, 0.0), 0.2)],
        start_vel_m_s=now.vel_m_s, start_acc_m_s2=now.acc_m_s2, t0_s=t_switch,
        initial_phase=now.phase,
    )
    first = detour.sample(t_switch)
    for a, b in ((first.pos_m, now.pos_m), (first.vel_m_s, now.vel_m_s),
                 (first.acc_m_s2, now.acc_m_s2)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    stop = detour.segments[0]
    j_max = max(detour.max_jerk_m_s3, nominal.max_jerk_m_s3)
    _assert_continuous(detour, v_max=0.2 + 1e-9, a_max=A_MAX, j_max=j_max)
    # Continuity across the switch itself, on one time line.
    before = nominal.sample(t_switch - 1e-3)
    after = detour.sample(t_switch + 1e-3)
    assert np.linalg.norm(after.pos_m - before.pos_m) <= 2e-3 * 0.2 + 1e-12
    assert np.linalg.norm(after.vel_m_s - before.vel_m_s) <= 2e-3 * A_MAX + 1e-12
    assert np.linalg.norm(after.acc_m_s2 - before.acc_m_s2) <= 2e-3 * j_max + 1e-12
    assert stop.phase == "inspect"
    np.testing.assert_allclose(detour.end_pos_m, (1.2, 1.5, 0.0), atol=1e-12)
    assert [iv.phase for iv in detour.phase_intervals()] == ["inspect", "descend"]


@pytest.mark.parametrize(
    ("v0", "a0"),
    [((0.3, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, 0.45, -0.2), (0.0, 0.3, 0.0)),
     ((-0.2, 0.1, 0.0), (0.8, 0.0, 0.0)), ((0.0, 0.0, 0.0), (0.0, -0.4, 0.1))],
)
def test_stop_from_any_state_is_smooth_and_within_limits(v0: tuple, a0: tuple) -> None:
    tr = Trajectory.from_waypoints((0.0, 0.0, 1.0), [Leg((0.0, 1.0, 1.0), 0.2)],
                                   start_vel_m_s=v0, start_acc_m_s2=a0, t0_s=100.0)
    s = tr.sample(100.0)
    np.testing.assert_allclose(s.vel_m_s, v0, atol=1e-12)
    np.testing.assert_allclose(s.acc_m_s2, a0, atol=1e-12)
    _, _, vel, acc = _dense(tr, 1e-3)
    assert np.all(np.abs(vel) < M)
    a_bound = max(A_MAX, float(np.linalg.norm(a0)))
    assert np.linalg.norm(acc, axis=1).max() <= a_bound * (1 + 1e-6)
    _assert_continuous(tr, v_max=float(np.abs(vel).max() * math.sqrt(3)) + 1e-9,
                       a_max=a_bound, j_max=tr.max_jerk_m_s3)
    np.testing.assert_allclose(tr.end_pos_m, (0.0, 1.0, 1.0), atol=1e-12)


def test_stop_that_would_exceed_the_limit_is_rejected() -> None:
    with pytest.raises(ValueError, match="cannot bring"):
        Trajectory.from_waypoints((0.0, 0.0, 1.0), [], start_vel_m_s=(0.49, 0.0, 0.0),
                                  start_acc_m_s2=(5.0, 0.0, 0.0))


def test_empty_trajectory_is_done_at_the_start() -> None:
    tr = Trajectory.from_waypoints((1.0, 2.0, 3.0), [])
    assert tr.duration_s == 0.0 and tr.phase_intervals() == ()
    s = tr.sample(5.0)
    assert s.phase == "done"
    np.testing.assert_allclose(s.pos_m, (1.0, 2.0, 3.0))


# --- from a mission ------------------------------------------------------------------------


def _global_item(command: int, enu: tuple[float, float, float], **kwargs) -> MissionItem:
    lat, lon, alt = DEFAULT_ORIGIN.enu_to_geodetic(np.array(enu))
    return MissionItem(command=command, frame=Frame.GLOBAL_RELATIVE_ALT_INT, x=lat, y=lon,
                       z=alt - DEFAULT_ORIGIN.alt_m, **kwargs)


def _scenario1_mission(frame: str) -> Mission:
    if frame == "global":
        items = [
            MissionItem(command=Command.NAV_TAKEOFF, frame=Frame.GLOBAL_RELATIVE_ALT_INT,
                        x=math.nan, y=math.nan, z=1.5),
            MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0,
                        param2=0.2),
            _global_item(Command.NAV_WAYPOINT, (1.2, 0.0, 1.5)),
            _global_item(Command.NAV_WAYPOINT, (1.2, 1.5, 1.5)),
            MissionItem(command=Command.NAV_LAND, frame=Frame.GLOBAL_RELATIVE_ALT_INT,
                        x=0.0, y=0.0, z=0.0),
        ]
    else:
        items = [
            MissionItem(command=Command.NAV_TAKEOFF, frame=Frame.LOCAL_ENU, x=1.2, y=0.0, z=1.5),
            MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, x=1.2, y=1.5,
                        z=1.5),
            MissionItem(command=Command.NAV_LAND, frame=Frame.LOCAL_ENU, x=1.2, y=1.5, z=0.0),
        ]
    return Mission(items=tuple(items))


@pytest.mark.parametrize("frame", ["global", "local"])
def test_scenario1_from_a_mission(frame: str) -> None:
    legs = waypoints_from_mission(_scenario1_mission(frame), DEFAULT_ORIGIN,
                                  DEFAULT_ORIGIN.alt_m, START, ground_z_m=0.0)
    targets = [leg.target_m for leg in legs]
    # The first waypoint of the global mission repeats the take-off point: zero length.
    # The descent aims below the ground, to meet it while still sinking.
    below = -LAND_BELOW_GROUND_M
    expected = [(1.2, 0.0, 1.5), (1.2, 0.0, 1.5), (1.2, 1.5, 1.5), (1.2, 1.5, below)]
    if frame == "local":
        expected = expected[1:]
    np.testing.assert_allclose(targets, expected, atol=1e-6)
    assert all(leg.speed_m_s == 0.2 for leg in legs)
    tr = Trajectory.from_waypoints(START, legs)
    reference = Trajectory.from_waypoints(START, [*SCENARIO1[:2], Leg((1.2, 1.5, below), 0.2)])
    got, want = tr.phase_intervals(), reference.phase_intervals()
    assert [iv.phase for iv in got] == [iv.phase for iv in want]
    for a, b in zip(got, want, strict=True):  # to the geodetic round-off (curvature)
        assert (a.start_s, a.end_s) == pytest.approx((b.start_s, b.end_s), abs=1e-5)


def test_camera_gimbal_and_jump_items_are_flown_past() -> None:
    # QGC and Mission Planner plans carry them between waypoints; the flight check
    # reports them per item, the trajectory is the one without them.
    plain = _scenario1_mission("local")
    extra = (MissionItem(command=206, frame=Frame.MISSION, param1=0.5),  # trigger distance
             MissionItem(command=205, frame=Frame.MISSION, param1=-90.0),  # gimbal down
             MissionItem(command=2000, frame=Frame.MISSION, param3=1.0),  # one image
             MissionItem(command=177, frame=Frame.MISSION, param1=1.0, param2=2.0))  # jump
    items = (plain.items[0], *extra, *plain.items[1:])
    with_extra = waypoints_from_mission(Mission(items=items), DEFAULT_ORIGIN,
                                        DEFAULT_ORIGIN.alt_m, START, ground_z_m=0.0)
    without = waypoints_from_mission(plain, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, START,
                                     ground_z_m=0.0)
    assert [leg.target_m for leg in with_extra] == [leg.target_m for leg in without]


def test_mission_speeds_holds_and_horizontal_land() -> None:
    items = (
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1, param2=0.3),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=2, param2=0.1),
        MissionItem(command=Command.NAV_TAKEOFF, frame=Frame.LOCAL_ENU, z=2.0),
        MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, param1=3.0,
                    x=0.0, y=2.0, z=2.0),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1, param2=-1),
        MissionItem(command=Command.NAV_LOITER_TIME, frame=Frame.LOCAL_ENU, param1=2.0,
                    x=1.0, y=2.0, z=2.0),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1, param2=-2),
        MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, x=1.0, y=2.0, z=2.5),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=3, param2=0.15),
        MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, x=1.0, y=2.0, z=1.5),
        MissionItem(command=Command.NAV_LAND, frame=Frame.LOCAL_ENU, x=1.0, y=3.0),
    )
    legs = waypoints_from_mission(Mission(items=items), DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m,
                                  (0.0, 0.0, 0.0), ground_z_m=0.1)
    got = [(leg.target_m, leg.speed_m_s, leg.hold_s) for leg in legs]
    assert got == [
        # take-off at the vehicle's take-off speed (PX4 MPC_TKO_SPEED), not the climb's
        ((0.0, 0.0, 2.0), 0.2, 0.0),
        ((0.0, 2.0, 2.0), 0.3, 3.0),   # waypoint hold time
        ((1.0, 2.0, 2.0), 0.3, 2.0),   # -1: no change; loiter time
        ((1.0, 2.0, 2.5), 0.1, 0.0),  # a climbing waypoint: the climb speed (param1 2)
        ((1.0, 2.0, 1.5), 0.15, 0.0),  # a descending one: the descent speed (param1 3)
        ((1.0, 3.0, 1.5), 0.2, 0.0),   # -2: back to the default; fly over the land point
        # then descend into the ground at the vehicle's landing speed (MPC_LAND_SPEED)
        ((1.0, 3.0, 0.1 - LAND_BELOW_GROUND_M), 0.2, 0.0),
    ]
    tr = Trajectory.from_waypoints((0.0, 0.0, 0.0), legs)
    assert [iv.phase for iv in tr.phase_intervals()][:2] == ["takeoff", "inspect"]
    assert tr.phase_intervals()[-1].phase == "descend"


@pytest.mark.parametrize(
    ("items", "match"),
    [
        ((MissionItem(command=Command.NAV_RETURN_TO_LAUNCH, frame=Frame.MISSION),), "item 0"),
        ((MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param2=0.0),),
         "param2"),
        ((MissionItem(command=Command.NAV_LAND, frame=Frame.LOCAL_ENU),
          MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, z=1.0)),
         "item 1: positional item after NAV_LAND"),
        ((MissionItem(command=Command.NAV_TAKEOFF, frame=Frame.GLOBAL_RELATIVE_ALT_INT,
                      z=math.nan),), "altitude"),
        ((MissionItem(command=183, frame=Frame.MISSION),), "not supported"),
    ],
)
def test_bad_missions_name_the_item(items: tuple, match: str) -> None:
    with pytest.raises(MissionError, match=match):
        waypoints_from_mission(Mission(items=items), DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m,
                               (0.0, 0.0, 0.0))


def test_mission_speed_above_the_limit_fails_when_planned() -> None:
    items = (MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1,
                         param2=5.0),
             MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_ENU, x=0, y=5, z=1))
    legs = waypoints_from_mission(Mission(items=items), DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m,
                                  (0.0, 0.0, 1.0), in_air=True)
    with pytest.raises(ValueError, match=r"leg 0 \(item 1\)"):
        Trajectory.from_waypoints((0.0, 0.0, 1.0), legs)


def test_a_take_off_leg_is_a_take_off_whatever_its_geometry() -> None:
    # PX4 SIH (the tier's Scenario 2, twice): EKF2 drifted 0.2 m up and 8 cm aside with
    # the vehicle on the pad, the mission's reference started there at lift-off, and the
    # short take-off leg left to its target was level: labelled "inspect" by its geometry,
    # it started the protocol's line tracking at the pad, which searched and landed.
    from missions.plan_file import load_plan
    from missions.scenarios import scenario_path
    mission = load_plan(scenario_path("scenario2"))
    home = np.zeros(3)
    legs = waypoints_from_mission(mission, DEFAULT_ORIGIN, DEFAULT_ORIGIN.alt_m, home,
                                  ground_z_m=0.0)
    assert legs[0].phase == "takeoff" and all(leg.phase is None for leg in legs[1:])
    drifted = np.array(legs[0].target_m) + np.array([-0.08, -0.03, -0.03])
    trajectory = Trajectory.from_waypoints(drifted, legs, start_vel_m_s=(0.0, 0.0, 0.13))
    assert trajectory.sample(trajectory.t0_s).phase == "takeoff"
    assert [s.phase for s in trajectory.segments][:3] == ["takeoff"] * 3
