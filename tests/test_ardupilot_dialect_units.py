"""companion.ardupilot's pure parts, on what the real ArduCopter SITL (V4.7.0-dev) returned.

The end-to-end checks against the real autopilot are tests/real_autopilot/
test_ardupilot_dialect.py; these run everywhere, in milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.ardupilot import ArduPilot
from companion.dialect import Px4
from missions.frames import DEFAULT_ORIGIN, quat_from_euler
from missions.mission import Command, Frame, Mission, MissionItem, WireItem

# Scenario 1 as ArduCopter SITL answered MISSION_REQUEST_INT after a QGC-style upload
# (home first): recorded from flight.tlog of a tests/real_autopilot run, before the pad
# moved beside the line (the paper's path: PAPER_SCENARIO1 below).
ARDUCOPTER_DOWNLOAD = [
    WireItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977420, 85455940, 488.0999755859375, 0),
    WireItem(1, 3, 22, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977420, 85456099, 1.1999999284744263, 0),
    WireItem(2, 0, 178, 0, 1, 1.0, 0.20000000298023224, -1.0, 0.0, 0, 0, 0.0, 0),
    WireItem(3, 3, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977420, 85456099, 1.1999999284744263, 0),
    WireItem(4, 3, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977555, 85456099, 1.1999999284744263, 0),
    WireItem(5, 3, 21, 0, 1, 0.0, 0.0, 0.0, 1.0, 473977555, 85456099, -0.29999998211860657, 0),
]


def paper_scenario1() -> Mission:
    """The uploaded mission: take-off at (1.2, 0) to 1.2 m, speed 0.2 m/s, (1.2, 0, 1.2),
    (1.2, 1.5, 1.2), land at (1.2, 1.5); altitudes relative to the 0.3 m pad."""
    def at(x: float, y: float, z: float, command: Command) -> MissionItem:
        lat, lon, _ = DEFAULT_ORIGIN.enu_to_geodetic(np.array([x, y, 0.0]))
        return MissionItem(command=command, frame=Frame.GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=z)
    return Mission(items=(
        at(1.2, 0.0, 1.2, Command.NAV_TAKEOFF),
        MissionItem(command=Command.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0,
                    param2=0.2, param3=-1.0),
        at(1.2, 0.0, 1.2, Command.NAV_WAYPOINT), at(1.2, 1.5, 1.2, Command.NAV_WAYPOINT),
        at(1.2, 1.5, -0.3, Command.NAV_LAND)))


def test_mission_as_arducopter_returns_it_reads_as_planned() -> None:
    flown = Mission.from_wire(ArduPilot().mission_items(ARDUCOPTER_DOWNLOAD))
    planned = paper_scenario1()
    assert [i.command for i in flown.items] == [i.command for i in planned.items]
    for a, b in zip(flown.items, planned.items, strict=True):
        if b.has_position:
            assert a.frame == Frame.GLOBAL_RELATIVE_ALT_INT
            assert a.x == pytest.approx(b.x, abs=1e-7) and a.y == pytest.approx(b.y, abs=1e-7)
        else:  # DO_CHANGE_SPEED: frame 0 on the wire, no position
            assert a.frame == Frame.MISSION
            assert a.param2 == pytest.approx(0.2)


def test_motors_live_after_arming_delay_and_spool() -> None:
    d = ArduPilot()
    assert not d.motors_live(12.49, 10.0) and d.motors_live(12.5, 10.0)  # 2 s + 0.5 s
    d.configure({"GUID_OPTIONS": 8.0, "ARMING_DELAY_SEC": 0.0, "MOT_SPOOL_TIME": 0.25})
    assert d.motors_live(10.25, 10.0) and not d.motors_live(10.2, 10.0)
    d.configure({"ARMING_DELAY_SEC": float("nan"), "MOT_SPOOL_TIME": -1.0})  # unreadable
    assert (d.arming_delay_s, d.spool_time_s) == (2.0, 0.5)
    assert Px4().motors_live(10.0, 10.0)


def test_thrust_sent_against_the_angle_boost() -> None:
    d = ArduPilot()
    level = quat_from_euler(0.0, 0.0, 1.0)
    tilted = quat_from_euler(math.radians(20.0), 0.0, 1.0)
    assert d.boosted_thrust(0.5, level) == pytest.approx(0.5)
    # ArduCopter multiplies by 1/cos(tilt): 0.5 cos 20 arrives as 0.5
    assert d.boosted_thrust(0.5, tilted) == pytest.approx(0.5 * math.cos(math.radians(20)))
    assert d.boosted_thrust(0.5, quat_from_euler(math.radians(89.0), 0.0, 0.0)) == \
        pytest.approx(0.05)  # its clamp: cos >= 0.1
    d.configure({"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0})
    assert d.boosted_thrust(0.5, tilted) == pytest.approx(0.5)


def test_takeoff_command_on_ardupilot_with_either_setpoint_kind() -> None:
    d = ArduPilot()
    d.configure(0.0)  # the older call: GUID_OPTIONS alone
    command, params = d.takeoff_command(0.4)
    assert command == 22 and params[6] == 0.4 and len(params) == 7
    d.configure({"GUID_OPTIONS": 8.0})  # thrust targets: its own take-off too
    thrust_command, thrust_params = d.takeoff_command(0.4)
    assert thrust_command == 22 and thrust_params[6] == 0.4
    assert Px4().takeoff_command(0.4) is None


def test_rates_asked_and_required() -> None:
    d = ArduPilot()
    asked = d.stream_rates_hz(50.0)
    assert asked[32] == 50.0 and asked[245] > 0  # LOCAL_POSITION_NED, EXTENDED_SYS_STATE
    floor = d.required_rates_hz(50.0)
    assert floor[32] == pytest.approx(40.0) and np.all(np.array(list(floor.values())) > 0)


def test_ready_to_fly_waits_for_live_motors_and_the_take_off() -> None:
    on_ground, in_air = 1, 2  # MAV_LANDED_STATE
    for guid in (8.0, 0.0):  # thrust or acceleration targets
        d = ArduPilot()
        d.configure({"GUID_OPTIONS": guid})
        assert not d.ready_to_fly(12.4, 10.0, in_air)  # motors not live yet
        assert not d.ready_to_fly(20.0, 10.0, on_ground)  # NAV_TAKEOFF not done yet
        assert d.ready_to_fly(20.0, 10.0, in_air)
    assert Px4().ready_to_fly(10.0, 10.0, on_ground)
