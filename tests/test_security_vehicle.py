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
