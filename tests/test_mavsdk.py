"""MAVSDK (the native ``mavsdk`` 4.x binding, sync API) against a SITL subprocess.

MAVSDK connects where PX4's SITL sends offboard/API telemetry (UDP 14540 + 100 N), as
it would to PX4. The flight follows MAVSDK's examples: wait for health, arm, take off,
land. Durations inside the flight (the 3 s hover) are simulated time, read from the
vehicle's GLOBAL_POSITION_INT timestamps through MAVSDK's MavlinkDirect plugin, so the
check means the same at any --speedup and on a slow machine.
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mavlink_direct import MavlinkDirect  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from tests.sitl_process import SitlProcess, free_instance, wait_until  # noqa: E402

pytestmark = pytest.mark.integration

HOME = (46.948, 7.4474, 540.0)  # not the SITL's default, so that home is really read
TAKEOFF_ALT_M = 1.5  # MIS_TAKEOFF_ALT's default
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
M_PER_DEG_LAT = 111_320.0


@dataclass
class Vehicle:
    drone: object
    telemetry: Telemetry
    action: Action


SITL_ARGS = ("--speedup", "4", "--home", ",".join(str(v) for v in HOME))


@contextlib.contextmanager
def connected(sitl: SitlProcess) -> Iterator[Vehicle]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    with Mavsdk(config) as sdk:
        url = f"udpin://127.0.0.1:{sitl.ports.offboard_remote}"
        assert sdk.add_any_connection(url) == ConnectionResult.SUCCESS
        drone = sdk.first_autopilot(30.0)
        assert drone is not None, "MAVSDK discovered no autopilot"
        yield Vehicle(drone, Telemetry(drone), Action(drone))


@pytest.fixture(scope="module")
def ground_vehicle() -> Iterator[Vehicle]:
    """One vehicle for the tests that leave it on the ground, disarmed (they only read
    it, or replace its stored mission, which no other test of theirs looks at)."""
    sitl = SitlProcess(free_instance(), list(SITL_ARGS)).start()
    try:
        with connected(sitl) as vehicle:
            yield vehicle
    finally:
        sitl.stop()


@pytest.fixture
def vehicle(start_sitl) -> Iterator[Vehicle]:
    """A vehicle of the test's own, for a test that flies."""
    with connected(start_sitl(*SITL_ARGS)) as vehicle:
        yield vehicle


def wait_healthy(telemetry: Telemetry) -> None:
    """What MAVSDK's examples wait for before arming."""
    def healthy() -> bool:
        h = telemetry.health()
        return (h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and
                h.is_magnetometer_calibration_ok and h.is_local_position_ok and
                h.is_global_position_ok and h.is_home_position_ok and h.is_armable)
    wait_until("health ok and armable", healthy, timeout_s=30)


def test_discovery_telemetry_and_health(ground_vehicle):
    drone, telemetry = ground_vehicle.drone, ground_vehicle.telemetry
    assert drone.is_connected()
    assert drone.has_autopilot()
    assert drone.autopilot_type() == mavsdk.Autopilot.PX4
    assert drone.vehicle_type() == mavsdk.Vehicle.MULTICOPTER
    assert 1 in drone.component_ids()
    wait_healthy(telemetry)
    health = telemetry.health()
    assert health.is_global_position_ok and health.is_home_position_ok and health.is_armable

    wait_until("a home position", lambda: not math.isnan(telemetry.home().latitude_deg))
    home = telemetry.home()
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx(HOME[:2], abs=1e-7)
    assert home.absolute_altitude_m == pytest.approx(HOME[2], abs=0.01)
    position = telemetry.position()
    assert (position.latitude_deg, position.longitude_deg) == pytest.approx(HOME[:2], abs=1e-6)
    assert position.relative_altitude_m == pytest.approx(0.0, abs=0.05)
    assert not telemetry.armed()
    assert telemetry.flight_mode() == FlightMode.HOLD  # PX4 idles in AUTO.LOITER
    assert telemetry.landed_state() == LandedState.ON_GROUND
    assert Param(drone).get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(TAKEOFF_ALT_M)


def f32(value: float) -> float:
    """The value as MAVLink carries it (float32), so that 'identical' means identical."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _item(seq: int, command: int, north_m: float, east_m: float, alt_m: float,
          params: tuple[float, float, float, float]) -> MissionItem:
    params = tuple(f32(p) for p in params)
    lat = HOME[0] + north_m / M_PER_DEG_LAT
    lon = HOME[1] + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME[0])))
    return MissionItem(seq=seq, frame=FRAME_GLOBAL_RELATIVE_ALT_INT, command=command,
                       current=int(seq == 0), autocontinue=1, param1=params[0],
                       param2=params[1], param3=params[2], param4=params[3],
                       x=round(lat * 1e7), y=round(lon * 1e7), z=f32(alt_m), mission_type=0)


FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
          "param4", "x", "y", "z", "mission_type")


def _fields(item: MissionItem) -> tuple:
    return tuple("NaN" if isinstance(v, float) and math.isnan(v) else v
                 for v in (getattr(item, f) for f in FIELDS))


def test_mission_raw_upload_then_download_is_identical(ground_vehicle):
    vehicle = ground_vehicle
    wait_healthy(vehicle.telemetry)
    items = [
        _item(0, MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 1.5, (0.0, 0.0, 0.0, math.nan)),
        _item(1, MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 1.5, (0.0, 0.05, 0.0, math.nan)),
        _item(2, MAV_CMD_NAV_WAYPOINT, 1.0, 1.5, 1.5, (2.0, 0.05, 0.0, 90.0)),
        _item(3, MAV_CMD_NAV_WAYPOINT, 0.0, 1.5, 1.2, (0.0, 0.1, 0.0, math.nan)),
    ]
    mission = MissionRaw(vehicle.drone)
    mission.upload_mission(items)  # raises MissionRawError unless SUCCESS
    downloaded = mission.download_mission()
    assert [_fields(i) for i in downloaded] == [_fields(i) for i in items]


class AltitudeLog:
    """(simulated time s, relative altitude m, lat, lon) from GLOBAL_POSITION_INT."""

    def __init__(self, drone: object) -> None:
        self.samples: list[tuple[float, float, float, float]] = []
        self._lock = threading.Lock()
        self._direct = MavlinkDirect(drone)
        self._direct.subscribe_message("GLOBAL_POSITION_INT", self._on_message)

    def _on_message(self, message: object, _user_data: object = None) -> None:
        if (message.system_id, message.component_id) != (1, 1):
            return
        f = json.loads(message.fields_json)
        with self._lock:
            self.samples.append((f["time_boot_ms"] / 1e3, f["relative_alt"] / 1e3,
                                 f["lat"] * 1e-7, f["lon"] * 1e-7))

    def snapshot(self) -> list[tuple[float, float, float, float]]:
        with self._lock:
            return list(self.samples)

    def latest_time_s(self) -> float:
        samples = self.snapshot()
        return samples[-1][0] if samples else -math.inf


def test_takeoff_hold_land_and_auto_disarm(vehicle):
    telemetry, action = vehicle.telemetry, vehicle.action
    log = AltitudeLog(vehicle.drone)
    texts: list[str] = []
    telemetry.subscribe_status_text(lambda t, _ud=None: texts.append(t.text))
    wait_healthy(telemetry)
    assert action.get_takeoff_altitude() == pytest.approx(TAKEOFF_ALT_M)

    action.arm()
    wait_until("armed", telemetry.armed, timeout_s=10)
    action.takeoff()
    wait_until("in the air", telemetry.in_air, timeout_s=30)
    # PX4 switches from AUTO.TAKEOFF to HOLD once at the take-off altitude
    wait_until("take-off complete (HOLD)", lambda: telemetry.flight_mode() == FlightMode.HOLD,
               timeout_s=60)
    assert telemetry.position().relative_altitude_m == pytest.approx(TAKEOFF_ALT_M, abs=0.05)
    assert any("Takeoff complete" in t for t in texts), texts

    # hold for 3 s of simulated time
    start_s = log.latest_time_s()
    wait_until("3 s of simulated hover", lambda: log.latest_time_s() >= start_s + 3.0,
               timeout_s=60)
    hover = [s for s in log.snapshot() if start_s <= s[0] <= start_s + 3.0]
    assert len(hover) >= 30, "GLOBAL_POSITION_INT at 20 Hz over 3 s"
    assert hover[-1][0] - hover[0][0] >= 2.9
    altitudes = [s[1] for s in hover]
    assert max(abs(a - TAKEOFF_ALT_M) for a in altitudes) <= 0.05, altitudes
    lat0, lon0 = hover[0][2], hover[0][3]
    drift_m = max(math.hypot((lat - lat0) * M_PER_DEG_LAT,
                             (lon - lon0) * M_PER_DEG_LAT * math.cos(math.radians(lat0)))
                  for _, _, lat, lon in hover)
    assert drift_m <= 0.05

    action.land()
    wait_until("landed", lambda: telemetry.landed_state() == LandedState.ON_GROUND,
               timeout_s=90)
    assert telemetry.position().relative_altitude_m == pytest.approx(0.0, abs=0.05)
    # nobody disarms: PX4 does it COM_DISARM_LAND after touch-down
    wait_until("auto-disarm", lambda: not telemetry.armed(), timeout_s=30)
    assert any("auto disarm" in t.lower() for t in texts), texts
