"""companion.ardupilot against the real ArduCopter SITL: what the dialect assumes, checked.

One SITL boot, the test peer flying with the dialect's own messages:
- the mission as ArduPilot returns it (home at seq 0, frame 3, DO_* with frame 0) reads
  back, through ``ArduPilot.mission_items``, as the mission uploaded;
- acceleration targets alone never lift a landed ArduCopter (GUIDED's ground handling);
  ``takeoff_command`` does, and acceleration targets then hold the vehicle;
- thrust targets lift it only once ``motors_live`` says so (ARMING_DELAY_SEC +
  MOT_SPOOL_TIME after the accepted arm command, in vehicle time).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import GUIDED, LAND, TYPE_MASK_ACCELERATION, ArduPilot
from missions.frames import quat_enu_flu_to_ned_frd, quat_from_euler
from missions.mission import RELATIVE_ALT_FRAMES, Frame, Mission, WireItem
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from tests.real_autopilot.autopilots import (
    HOME_ALT_M,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    ArduCopterSitl,
    ardupilot_unavailable_reason,
)
from tests.real_autopilot.flight import AutopilotPeer, scenario1_items, wait_until

M = mavlink2
pytestmark = pytest.mark.integration


def _wire(msg) -> WireItem:
    return WireItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                    msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z,
                    msg.mission_type)


def _stream(peer: AutopilotPeer, duration_s: float, make) -> tuple[float, float]:
    """Send make() every 10 ms of wall time for duration_s of vehicle time."""
    t0 = peer.vehicle_time_s()
    while (now := peer.vehicle_time_s()) - t0 < duration_s:
        peer.send(make())
        time.sleep(0.01)
    return t0, now


def _arm_in_guided(peer: AutopilotPeer, keep_alive) -> float:
    """GUIDED, then arm (retried until the EKF and GPS allow it); the vehicle time of the
    accepted arm command's ack."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        _stream(peer, 0.2, keep_alive)
        if peer.cmd(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED) == 0:
            since = peer.mark()
            if peer.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED:
                ack = next(i for i in range(since, len(peer.log))
                           if peer.log[i].msg.get_type() == "COMMAND_ACK"
                           and peer.log[i].msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
                return max(e.msg.time_boot_ms for e in peer.log[:ack]
                           if hasattr(e.msg, "time_boot_ms") and peer.from_autopilot(e.msg)
                           ) * 1e-3
        time.sleep(0.5)
    raise AssertionError("ArduCopter never armed in GUIDED")


def test_ardupilot_dialect_on_arducopter_sitl(netns, tmp_path) -> None:
    reason = ardupilot_unavailable_reason()
    if reason:
        pytest.skip(reason)
    sitl = ArduCopterSitl(netns, tmp_path / "ardupilot", speedup=5.0)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                peer = netns.run_inside(lambda: AutopilotPeer.tcp(sitl.ports.serial0))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        with peer:
            peer.wait_autopilot()
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE,
                           M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
                assert peer.interval(msg_id, 50.0) == M.MAV_RESULT_ACCEPTED
            dialect = ArduPilot()

            # 1. The mission as ArduPilot returns it.
            home = (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)
            assert peer.upload(scenario1_items(ardupilot_home=home)) == M.MAV_MISSION_ACCEPTED
            returned = [_wire(m) for m in peer.download_mission()]
            assert returned[0].seq == 0 and returned[0].command == M.MAV_CMD_NAV_WAYPOINT
            speed = next(w for w in returned if w.command == M.MAV_CMD_DO_CHANGE_SPEED)
            assert speed.frame == M.MAV_FRAME_GLOBAL  # ArduPilot keeps no frame for DO_*
            assert {w.frame for w in returned[1:] if w.command != M.MAV_CMD_DO_CHANGE_SPEED} \
                == {M.MAV_FRAME_GLOBAL_RELATIVE_ALT}
            flown = Mission.from_wire(dialect.mission_items(returned))
            planned = load_plan(scenario_path("scenario1"))
            assert [i.command for i in flown.items] == [i.command for i in planned.items]
            for a, b in zip(flown.items, planned.items, strict=True):
                if b.has_position:  # same place, altitude relative to home as planned
                    assert a.frame in RELATIVE_ALT_FRAMES and b.frame in RELATIVE_ALT_FRAMES
                    assert abs(a.x - b.x) < 2e-7 and abs(a.y - b.y) < 2e-7, (a, b)
                    if b.command != M.MAV_CMD_NAV_LAND:  # ArduPilot ignores its altitude
                        assert abs(a.z - b.z) < 1e-4, (a, b)
                else:
                    assert a.frame == b.frame == Frame.MISSION, (a, b)
                    assert (a.param1, a.param2) == pytest.approx((b.param1, b.param2))

            # 2. Acceleration targets (GUID_OPTIONS bit 3 clear): grounded until NAV_TAKEOFF.
            peer.set_param("GUID_OPTIONS", 0.0)
            dialect.configure({"GUID_OPTIONS": 0.0})
            nan = math.nan

            def accel(up_m_s2: float):
                return lambda: M.MAVLink_set_position_target_local_ned_message(
                    int(peer.vehicle_time_s() * 1e3), *peer.target, M.MAV_FRAME_LOCAL_NED,
                    TYPE_MASK_ACCELERATION, nan, nan, nan, nan, nan, nan, 0.0, 0.0,
                    -up_m_s2, nan, nan)

            armed_at = _arm_in_guided(peer, accel(0.0))
            live_s = dialect.arming_delay_s + dialect.spool_time_s
            a, b = _stream(peer, live_s + 1.5, accel(1.0))
            grounded = peer.truth("ArduPilot").window(a, b)
            assert np.abs(grounded.pos_enu_m[:, 2] - grounded.pos_enu_m[0, 2]).max() < 0.02
            assert peer.latest("EXTENDED_SYS_STATE").landed_state == \
                M.MAV_LANDED_STATE_ON_GROUND
            command, params = dialect.takeoff_command(0.4)
            assert command == M.MAV_CMD_NAV_TAKEOFF
            assert peer.cmd(command, *params) == M.MAV_RESULT_ACCEPTED
            wait_until("airborne after NAV_TAKEOFF", lambda: peer.latest(
                "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR, 10.0)
            t0 = peer.vehicle_time_s()  # let ArduPilot's take-off finish, sending nothing
            wait_until("the take-off", lambda: peer.vehicle_time_s() - t0 > 4.0, 10.0)
            a, b = _stream(peer, 3.0, accel(0.0))  # the targets take over and hold
            held = peer.truth("ArduPilot").window(a, b)
            assert held.pos_enu_m[:, 2].min() > 0.25 and held.pos_enu_m[:, 2].max() < 0.6
            assert np.abs(held.vel_enu_m_s).max() < 0.2
            assert peer.cmd(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            LAND) == M.MAV_RESULT_ACCEPTED
            wait_until("disarmed after LAND", lambda: not peer.armed(), 20.0)
            assert armed_at > 0

            # 3. Thrust targets (bit 3 set): the motors follow only once motors_live.
            peer.set_param("GUID_OPTIONS", 8.0)
            dialect.configure({"GUID_OPTIONS": 8.0})
            q = [float(v) for v in quat_enu_flu_to_ned_frd(quat_from_euler(0.0, 0.0,
                                                                           math.pi / 2))]

            def thrust(value: float):
                return lambda: M.MAVLink_set_attitude_target_message(
                    int(peer.vehicle_time_s() * 1e3), *peer.target, 7, q, 0, 0, 0, value)

            armed_at = _arm_in_guided(peer, thrust(0.0))
            a, b = _stream(peer, 4.0, thrust(0.55))  # above hover: climbs once live
            climb = peer.truth("ArduPilot").window(armed_at, b)
            rising = climb.time_s[climb.vel_enu_m_s[:, 2] > 0.05]
            assert len(rising), "never climbed"
            first_s = float(rising[0])
            assert not dialect.motors_live(first_s - 0.1, armed_at), (first_s - armed_at)
            assert dialect.motors_live(first_s, armed_at) or \
                first_s - armed_at > live_s - 0.1, (first_s - armed_at)
            assert first_s - armed_at < live_s + 0.3, (first_s - armed_at)
            print(f"ArduCopter climbed {first_s - armed_at:.3f} s after the arm ack "
                  f"(motors_live: {live_s:.2f} s)")
            peer.cmd(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND)
    finally:
        sitl.stop()
