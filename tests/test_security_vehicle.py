"""Hostile or mistaken peers against a flying SITL: parameters, repositions, geofence.

One SITL (at 4x) is started for the module and taken off once; each test leaves it
hovering in HOLD. Every PARAM_SET here comes from a second peer (TCP) that is not the
GCS, as any program on the link could send it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.params import SPECS
from tests.mavlink_peer import MavPeer
from tests.sitl_process import SitlProcess, free_instance

M = mavlink2
pytestmark = pytest.mark.integration
HOLD = 4 << 16 | 3 << 24
TAKEOFF_ALT_M = 1.5


class Flying:
    def __init__(self, sitl: SitlProcess, gcs: MavPeer, other: MavPeer) -> None:
        self.sitl, self.gcs, self.other = sitl, gcs, other

    def position_ned(self, since: int | None = None) -> np.ndarray:
        m = self.gcs.wait("LOCAL_POSITION_NED", since=since, where=self.gcs.from_autopilot)
        return np.array([m.x, m.y, m.z])

    def track(self, duration_s: float) -> tuple[np.ndarray, float]:
        """Positions (NED, m) and the largest speed (m/s) over duration_s simulated."""
        since = self.gcs.mark()
        self.gcs.wait_sim(duration_s)
        msgs = self.gcs.received("LOCAL_POSITION_NED", since=since,
                                 where=self.gcs.from_autopilot)
        pos = np.array([[m.x, m.y, m.z] for m in msgs])
        speed = max(math.sqrt(m.vx ** 2 + m.vy ** 2 + m.vz ** 2) for m in msgs)
        return pos, speed

    def value(self, name: str) -> float:
        since = self.other.mark()
        self.other.param_read(name)
        return self.other.wait_param(name, since=since).param_value

    def set_refused(self, name: str, value: float) -> str:
        """PARAM_SET from the other peer: answered by the old value and a reason."""
        old = self.value(name)
        since = self.other.mark()
        self.other.param_set(name, value)
        answer = self.other.wait_param(name, since=since)
        assert answer.param_value == pytest.approx(old), f"{name} {value} took"
        return self.other.wait_text(name, since=since)

    def set_accepted(self, name: str, value: float) -> None:
        since = self.other.mark()
        self.other.param_set(name, value)
        assert self.other.wait_param(name, since=since).param_value == pytest.approx(value)


@pytest.fixture(scope="module")
def flying() -> Iterator[Flying]:
    sitl = SitlProcess(free_instance(), ["--speedup", "4"]).start()
    p = sitl.ports
    try:
        with MavPeer.udp(bind_port=p.gcs_remote, sitl_port=p.gcs_local) as gcs, \
                MavPeer.tcp(p.tcp, system_id=42, component_id=190) as other:
            gcs.heartbeat()
            gcs.heartbeat_of_autopilot(timeout_s=30)
            other.heartbeat()
            vehicle = Flying(sitl, gcs, other)
            _disarmed_rules(vehicle)
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
                M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == \
                M.MAV_RESULT_ACCEPTED
            gcs.wait_text("Takeoff complete", timeout_s=60)
            gcs.heartbeat_of_autopilot(since=gcs.mark(), where=lambda m: m.custom_mode == HOLD)
            yield vehicle
    finally:
        sitl.stop()
    assert not [line for line in sitl.output if "Traceback" in line]


def _disarmed_rules(v: Flying) -> None:
    """On the ground: the model may change, but never into a vehicle that cannot fly."""
    v.set_accepted("SIH_MASS", 2.0)
    v.set_accepted("SIH_MASS", 1.5)
    assert "SIH_ROT_MIN" in v.set_refused("SIH_ROT_MIN", 1000.0)  # idle thrust lifts it
    assert "SIH_MASS" in v.set_refused("SIH_MASS", 20.0)  # cannot hover
    assert "MPC_THR_MIN" in v.set_refused("MPC_THR_MIN", 0.5)  # above the hover thrust
    assert "MPC_THR_HOVER" in v.set_refused("MPC_THR_HOVER", 0.95)  # PX4's range: 0.1..0.8
    assert "MPC_XY_CRUISE" in v.set_refused("MPC_XY_CRUISE", 1.0)  # above MPC_XY_VEL_MAX


# Each of these flew the vehicle into harm when accepted in flight (issue 12).
IN_FLIGHT = [("SIH_ROT_MIN", 1000.0), ("MPC_THR_HOVER", 0.95), ("SIH_MASS", 20.0),
             ("MPC_XY_VEL_MAX", 20.0), ("SIH_MASS", 1.6), ("MPC_THR_HOVER", 0.5),
             ("MPC_TILTMAX_AIR", 80.0), ("SIH_KF", 2e-5)]


def test_in_flight_parameter_sets_that_would_change_the_flight_are_refused(flying):
    v = flying
    hover = v.position_ned()
    before = {name: v.value(name) for name, _ in IN_FLIGHT}
    for name, value in IN_FLIGHT:
        assert name in v.set_refused(name, value)
    assert {name: v.value(name) for name, _ in IN_FLIGHT} == before
    positions, speed = v.track(4.0)
    assert np.abs(positions - hover).max() < 0.05, positions
    assert speed < 0.1
    v.gcs.heartbeat_of_autopilot(since=v.gcs.mark(), where=lambda m: m.custom_mode == HOLD)
    # a limit may be tightened in flight, and loosened again only on the ground
    v.set_accepted("MPC_XY_VEL_MAX", 0.3)
    assert "MPC_XY_VEL_MAX" in v.set_refused("MPC_XY_VEL_MAX",
                                             SPECS["MPC_XY_VEL_MAX"].default)


def _here(v: Flying) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and altitude AMSL (m) of the vehicle now."""
    m = v.gcs.wait("GLOBAL_POSITION_INT", since=v.gcs.mark(), where=v.gcs.from_autopilot)
    return m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3


def _north(lat_deg: float, metres: float) -> float:
    return lat_deg + math.degrees(metres / 6_378_137.0)


def _reposition(v: Flying, lat: float, lon: float, alt: float) -> mavlink2.MAVLink_message:
    return v.gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, alt)


def test_reposition_keeps_altitude_when_none_is_given_and_never_targets_the_ground(flying):
    v = flying
    lat, lon, alt = _here(v)
    start = v.position_ned()
    ack = _reposition(v, _north(lat, 1.0), lon, math.nan)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    positions, speed = v.track(8.0)
    assert np.abs(positions[:, 2] - start[2]).max() < 0.1  # altitude kept all the way
    assert speed < 0.35  # at the cruise speed, under the (lowered) MPC_XY_VEL_MAX
    assert positions[-1, 0] - start[0] == pytest.approx(1.0, abs=0.1)  # 1 m north
    # a target (or path) below the ground or too near it: refused, nothing moves
    here = v.position_ned()
    for target_alt in (alt - TAKEOFF_ALT_M - 5.0, alt - TAKEOFF_ALT_M + 0.2):
        since = v.gcs.mark()
        assert _reposition(v, _north(lat, 3.0), lon, target_alt).result == \
            M.MAV_RESULT_DENIED
        assert "ground" in v.gcs.wait_text("Reposition denied", since=since)
    # far away: outside GF_MAX_HOR_DIST; nor may home (the fence's centre) move there
    since = v.gcs.mark()
    assert _reposition(v, _north(lat, 500.0), lon, math.nan).result == M.MAV_RESULT_DENIED
    assert "home" in v.gcs.wait_text("Reposition denied", since=since)
    assert v.gcs.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, _north(lat, 500.0), lon,
                         alt).result == M.MAV_RESULT_DENIED
    assert _reposition(v, _north(lat, 500.0), lon, math.nan).result == M.MAV_RESULT_DENIED
    positions, _ = v.track(2.0)
    assert np.abs(positions - here).max() < 0.05
    # COMMAND_INT with x/y unset (INT32_MAX) and a relative altitude: climbs on the spot
    since = v.gcs.mark()
    v.gcs.command_int(M.MAV_CMD_DO_REPOSITION, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                      params=(-1, 0, 0, math.nan), x=2**31 - 1, y=2**31 - 1, z=2.0)
    assert v.gcs.wait("COMMAND_ACK", since=since, where=lambda m: m.command ==
                      M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    positions, _ = v.track(6.0)
    assert -positions[-1, 2] == pytest.approx(2.0, abs=0.1)
    assert np.abs(positions[:, :2] - here[:2]).max() < 0.05


def _item(seq: int, lat: float, lon: float, z: float,
          frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> mavlink2.MAVLink_message:
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                              0, 0, 0, math.nan, round(lat * 1e7),
                                              round(lon * 1e7), z, M.MAV_MISSION_TYPE_MISSION)


def test_absurd_mission_items_are_refused_at_upload_with_the_field_at_fault(flying):
    v = flying
    lat, lon, _ = _here(v)
    good = _item(0, lat, lon, 1.5)
    cases = [
        (_item(1, lat, lon, 1e30), M.MAV_MISSION_INVALID_PARAM7),  # was flown: climbed away
        (_item(1, lat, lon, 45.0), M.MAV_MISSION_INVALID_PARAM7),  # above GF_MAX_VER_DIST
        (_item(1, _north(lat, 500.0), lon, 1.5), M.MAV_MISSION_INVALID_PARAM5_X),  # fence
        (_item(1, 95.0, lon, 1.5), M.MAV_MISSION_INVALID_PARAM5_X),
        (_item(1, lat, lon, -3.0), M.MAV_MISSION_INVALID_PARAM7),  # below the ground
    ]
    for bad, result in cases:
        since = v.gcs.mark()
        assert v.gcs.upload_mission([good, bad]) == result, (bad, v.gcs.texts(since=since))
    assert v.gcs.download_mission() == []  # nothing stored
    assert v.gcs.upload_mission([good, _item(1, _north(lat, 1.0), lon, 1.5)]) == \
        M.MAV_MISSION_ACCEPTED


def _fence_circle(seq: int, lat: float, lon: float, radius_m: float, *,
                  inclusion: bool) -> mavlink2.MAVLink_message:
    command = 5003 if inclusion else 5004
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL, command, 0, 1,
                                              radius_m, 0, 0, 0, round(lat * 1e7),
                                              round(lon * 1e7), 0, M.MAV_MISSION_TYPE_FENCE)


def test_fence_plan_refuses_repositions_outside_and_a_breach_holds(flying):
    v = flying
    lat, lon, _ = _here(v)
    fence = M.MAV_MISSION_TYPE_FENCE
    polygon_of_two = [M.MAVLink_mission_item_int_message(
        1, 1, i, M.MAV_FRAME_GLOBAL, 5001, 0, 1, 2, 0, 0, 0, round(_north(lat, i) * 1e7),
        round(lon * 1e7), 0, fence) for i in range(2)]
    assert v.gcs.upload_mission(polygon_of_two, mission_type=fence) == \
        M.MAV_MISSION_INVALID_PARAM1
    assert v.gcs.upload_mission([_fence_circle(0, lat, lon, 3.0, inclusion=True)],
                                mission_type=fence) == M.MAV_MISSION_ACCEPTED
    since = v.gcs.mark()
    assert _reposition(v, _north(lat, 5.0), lon, math.nan).result == M.MAV_RESULT_DENIED
    assert "inclusion" in v.gcs.wait_text("Reposition denied", since=since)
    # a fence that puts the vehicle outside: GF_ACTION 2 (PX4's default), hold
    since = v.gcs.mark()
    assert v.gcs.upload_mission([_fence_circle(0, lat, lon, 1.0, inclusion=False)],
                                mission_type=fence) == M.MAV_MISSION_ACCEPTED
    assert "exclusion" in v.gcs.wait_text("Geofence breached", since=since)
    v.gcs.wait_text("Failsafe: holding", since=since)
    v.gcs.heartbeat_of_autopilot(since=v.gcs.mark(), where=lambda m: m.custom_mode == HOLD)
    since = v.gcs.mark()
    v.gcs.send(M.MAVLink_mission_clear_all_message(1, 1, fence))
    assert v.gcs.wait("MISSION_ACK", since=since).type == M.MAV_MISSION_ACCEPTED
