"""The SITL's MAVLink protocol error paths, each with its exact answer (pymavlink peers).

The tests talk to a SITL at --speedup 4 from a GCS peer on the GCS UDP port (system 255)
and, where a companion is needed, from a peer on the offboard UDP port. Tests that leave
the vehicle as they found it (on the ground, disarmed, the same parameters, streams and
mission, no transfer under way) share one SITL per module and restore what they change;
those that arm, fly or switch modes are marked ``fresh_sitl`` and get their own. Durations
inside the vehicle (offboard loss, hold, streaming rates, how promptly a command is
acknowledged) are measured in simulated time, from the telemetry's own timestamps. The
mission protocol's timeouts are the exception: they are about how fast the peer answers
and run on the wall clock, in the SITL and here. Wall-clock latencies are figures, not
tests: ``python -m bench.bench_mavlink``.
"""

from __future__ import annotations

import hashlib
import math
import struct
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from missions.frames import DEFAULT_ORIGIN
from sitl.params import PARAMS
from tests.mavlink_peer import MavPeer, gcs_peer, item_fields, mission_item
from tests.sitl_process import SitlProcess, free_instance

M = mavlink2
pytestmark = pytest.mark.integration

SPEEDUP = "4"
HOME = (DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg)
NAN = math.nan
POS_ONLY = 3576  # type_mask: position used; velocity, acceleration, yaw, yaw rate ignored


def px4_mode(main: int, sub: int = 0) -> int:
    return main << 16 | sub << 24


HOLD = px4_mode(4, 3)
LAND = px4_mode(4, 6)
OFFBOARD = px4_mode(6)


def as_int32(value: float) -> int:
    """A bytewise-encoded int parameter (PX4) back to its integer."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def as_float_bytes(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


# --- fixtures --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shared_sitl() -> Iterator[SitlProcess]:
    """One SITL for the tests that leave it as they found it."""
    proc = SitlProcess(free_instance(), ["--speedup", SPEEDUP]).start()
    yield proc
    proc.stop()


@pytest.fixture
def sitl(request, start_sitl) -> SitlProcess:
    """The module's shared SITL, or a fresh one for a test marked ``fresh_sitl``."""
    if request.node.get_closest_marker("fresh_sitl"):
        return start_sitl("--speedup", SPEEDUP)
    proc = request.getfixturevalue("shared_sitl")
    assert proc.alive, "the shared SITL died:\n" + "\n".join(proc.output[-30:])
    return proc


@pytest.fixture
def gcs(sitl) -> Iterator[MavPeer]:
    with gcs_peer(sitl.ports) as peer:
        yield peer


@pytest.fixture
def api(sitl) -> Iterator[MavPeer]:
    """A companion computer on the offboard port (system 1, component 191)."""
    with MavPeer.udp(bind_port=sitl.ports.offboard_remote, sitl_port=sitl.ports.offboard_local,
                     system_id=1, component_id=191) as peer:
        peer.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                              M.MAV_AUTOPILOT_INVALID, 0, 0,
                                              M.MAV_STATE_ACTIVE, 3))
        peer.heartbeat_of_autopilot(timeout_s=30)
        yield peer


class Streamer:
    """Sends the messages from ``make()`` at a fixed wall-clock rate, in a thread.

    At --speedup 4, 25 Hz of wall time is 6 Hz of simulated time, well above PX4's
    2 Hz minimum; a slow machine slows simulated time down, which only raises it.
    """

    def __init__(self, peer: MavPeer, make: Callable[[], list[mavlink2.MAVLink_message]], *,
                 rate_hz: float = 25.0) -> None:
        self.peer = peer
        self.make = make
        self.period_s = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            for msg in self.make():
                self.peer.send(msg)
            self._stop.wait(self.period_s)

    def __enter__(self) -> Streamer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def position_target(north: float = 0.0, east: float = 0.0, down: float = 0.0, *,
                    type_mask: int = POS_ONLY) -> mavlink2.MAVLink_message:
    # ignored fields are NaN, as MAVSDK sends them
    return M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, type_mask, north, east, down, NAN, NAN, NAN, NAN, NAN,
        NAN, NAN, NAN)


def attitude_target(q: tuple[float, float, float, float], thrust: float,
                    ) -> mavlink2.MAVLink_message:
    mask = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE |
            M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE |
            M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), 0, 0, 0, thrust)


def rel_alt_m(peer: MavPeer, *, since: int | None = None) -> float:
    return peer.wait("GLOBAL_POSITION_INT", since=since,
                     where=peer.from_autopilot).relative_alt / 1e3


def wait_altitude(peer: MavPeer, above_m: float, *, timeout_s: float = 60.0) -> None:
    peer.wait("GLOBAL_POSITION_INT", timeout_s=timeout_s,
              where=lambda m: peer.from_autopilot(m) and m.relative_alt / 1e3 > above_m,
              what=f"above {above_m} m")


def fly_offboard(gcs: MavPeer, altitude_m: float) -> None:
    """With a setpoint stream running: OFFBOARD, arm, climb near altitude_m and settle."""
    gcs.wait_sim(0.5)  # let the stream be seen as alive
    assert gcs.set_mode(6).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    wait_altitude(gcs, altitude_m - 0.05)
    gcs.wait_sim(3.0)


def old_mission() -> list[mavlink2.MAVLink_message]:
    lat, lon = HOME
    return [mission_item(0, lat, lon, 1.5, command=M.MAV_CMD_NAV_TAKEOFF),
            mission_item(1, lat + 1e-5, lon, 1.5),
            mission_item(2, lat + 1e-5, lon + 1e-5, 1.5)]


def store_old_mission(gcs: MavPeer) -> list[tuple]:
    items = old_mission()
    assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED
    stored = [item_fields(m) for m in gcs.download_mission()]
    assert stored == [item_fields(m) for m in items]
    return stored


# --- mission protocol ---------------------------------------------------------------


def test_mission_round_trip_keeps_every_field(gcs):
    store_old_mission(gcs)


def test_stray_mission_messages_get_their_error(gcs):
    old = store_old_mission(gcs)
    cases = [
        (M.MAVLink_mission_request_int_message(1, 1, 99, 0), M.MAV_MISSION_INVALID_SEQUENCE),
        (mission_item(0, LAT, LON, 2.0), M.MAV_MISSION_DENIED),  # no upload under way
        (M.MAVLink_mission_count_message(1, 1, 2, 7), M.MAV_MISSION_UNSUPPORTED),  # bad type
        (M.MAVLink_mission_request_list_message(1, 1, 9), M.MAV_MISSION_UNSUPPORTED),
    ]
    for msg, expected in cases:
        since = gcs.mark()
        gcs.send(msg)
        ack = gcs.wait("MISSION_ACK", since=since, what=f"for {msg.get_type()}")
        assert ack.type == expected, msg
    assert [item_fields(m) for m in gcs.download_mission()] == old


def test_out_of_sequence_item_cancels_upload_and_keeps_old_mission(gcs):
    old = store_old_mission(gcs)
    lat, lon = HOME
    new = [mission_item(i, lat + 2e-5 * i, lon, 2.0) for i in range(3)]
    since = gcs.mark()
    gcs.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    gcs.wait("MISSION_REQUEST_INT", since=since, where=lambda m: m.seq == 0)
    gcs.send(new[1])  # seq 1 where 0 was asked for
    ack = gcs.wait("MISSION_ACK", since=since)
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert (ack.target_system, ack.target_component) == (255, 190)
    gcs.wait_sim(1.0)
    assert len(gcs.received("MISSION_ACK", since=since)) == 1
    assert [m.seq for m in gcs.received("MISSION_REQUEST_INT", since=since)] == [0]
    assert [item_fields(m) for m in gcs.download_mission()] == old


@pytest.mark.parametrize("answered", [0, 2])
def test_stalled_upload_is_retried_then_cancelled_and_old_mission_kept(gcs, answered):
    old = store_old_mission(gcs)
    lat, lon = HOME
    new = [mission_item(i, lat + 3e-5 * i, lon, 2.0) for i in range(4)]
    since = gcs.mark()
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(new), 0))
    for seq in range(answered):
        gcs.wait("MISSION_REQUEST_INT", since=since, where=lambda m, s=seq: m.seq == s)
        gcs.send(new[seq])
    # then silence: the SITL asks again (5 retries) and gives up
    _, entry = gcs.wait_entry("MISSION_REQUEST_INT", since=since,
                              where=lambda m: m.seq == answered)
    _, ack_entry = gcs.wait_entry("MISSION_ACK", since=since, timeout_s=30)
    ack = ack_entry.msg
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    requests = gcs.received("MISSION_REQUEST_INT", since=since)
    assert [m.seq for m in requests] == [*range(answered), *[answered] * 6]
    # wall clock: 1.5 s per try for the first item, 0.25 s for later ones, 6 tries
    per_try_s = 1.5 if answered == 0 else 0.25
    assert ack_entry.wall_s - entry.wall_s >= 5 * per_try_s * 0.9
    gcs.wait_sim(1.0)
    assert len(gcs.received("MISSION_REQUEST_INT", since=since)) == len(requests)
    assert len(gcs.received("MISSION_ACK", since=since)) == 1
    assert [item_fields(m) for m in gcs.download_mission()] == old


def test_too_many_items_is_no_space(gcs):
    old = store_old_mission(gcs)
    since = gcs.mark()
    gcs.send(M.MAVLink_mission_count_message(1, 1, 10_000, 0))
    assert gcs.wait("MISSION_ACK", since=since).type == M.MAV_MISSION_NO_SPACE
    gcs.wait_sim(0.5)
    assert not gcs.received("MISSION_REQUEST_INT", since=since)
    assert [item_fields(m) for m in gcs.download_mission()] == old


def _legacy_item(seq: int, lat: float, lon: float, alt: float) -> mavlink2.MAVLink_message:
    return M.MAVLink_mission_item_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                          M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, NAN, lat, lon,
                                          alt, 0)


LAT, LON = HOME
BAD_ITEMS = {
    "body frame": (mission_item(1, LAT, LON, 2.0, frame=M.MAV_FRAME_BODY_NED),
                   M.MAV_MISSION_UNSUPPORTED_FRAME),
    "servo command": (mission_item(1, LAT, LON, 0.0, command=M.MAV_CMD_DO_SET_SERVO,
                                   frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED),
    "NaN altitude": (mission_item(1, LAT, LON, NAN), M.MAV_MISSION_INVALID_PARAM7),
    "latitude 95": (mission_item(1, 95.0, LON, 2.0), M.MAV_MISSION_INVALID_PARAM5_X),
    "longitude 190": (mission_item(1, LAT, 190.0, 2.0), M.MAV_MISSION_INVALID_PARAM6_Y),
    "NaN loiter time": (mission_item(1, LAT, LON, 2.0, command=M.MAV_CMD_NAV_LOITER_TIME,
                                     params=(NAN, 0, 0, NAN)), M.MAV_MISSION_INVALID_PARAM1),
    "legacy NaN latitude": (_legacy_item(1, NAN, LON, 2.0), M.MAV_MISSION_INVALID_PARAM5_X),
    "legacy NaN longitude": (_legacy_item(1, LAT, NAN, 2.0), M.MAV_MISSION_INVALID_PARAM6_Y),
    "legacy NaN altitude": (_legacy_item(1, LAT, LON, NAN), M.MAV_MISSION_INVALID_PARAM7),
}


@pytest.mark.parametrize("case", list(BAD_ITEMS))
def test_invalid_item_is_rejected_with_its_error_and_old_mission_kept(gcs, case):
    bad, expected = BAD_ITEMS[case]
    old = store_old_mission(gcs)
    first = mission_item(0, LAT, LON, 2.0) if bad.get_type() == "MISSION_ITEM_INT" else \
        _legacy_item(0, LAT, LON, 2.0)
    since = gcs.mark()
    gcs.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    gcs.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST"), since=since, where=lambda m: m.seq == 0)
    gcs.send(first)
    gcs.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST"), since=since, where=lambda m: m.seq == 1)
    gcs.send(bad)
    ack = gcs.wait("MISSION_ACK", since=since)
    assert ack.type == expected, f"{case}: got {ack.type}, texts {gcs.texts(since=since)}"
    assert any("Mission upload failed" in t for t in gcs.texts(since=since))
    gcs.wait_sim(0.5)
    assert len(gcs.received("MISSION_ACK", since=since)) == 1
    assert [item_fields(m) for m in gcs.download_mission()] == old


# --- parameter protocol -------------------------------------------------------------


def test_param_list_is_complete_and_indexed(gcs):
    since = gcs.mark()
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    n = len(PARAMS)
    gcs.wait("PARAM_VALUE", since=since, where=lambda m: m.param_index == n - 1)
    values = gcs.received("PARAM_VALUE", since=since)
    assert sorted(m.param_index for m in values) == list(range(n))
    assert {m.param_count for m in values} == {n}
    assert [m.param_id for m in sorted(values, key=lambda m: m.param_index)] == \
        [p.name for p in PARAMS]


def test_unknown_parameter_gets_no_value_but_a_statustext(gcs):
    since = gcs.mark()
    gcs.param_set("NO_SUCH_PARAM", 1.0)
    assert "NO_SUCH_PARAM" in gcs.wait_text("NO_SUCH_PARAM", since=since)
    read_since = gcs.mark()
    gcs.param_read("NOT_A_PARAM_X")
    assert "NOT_A_PARAM_X" in gcs.wait_text("NOT_A_PARAM_X", since=read_since)
    gcs.wait_sim(1.0)
    assert not gcs.received("PARAM_VALUE", since=since)


@pytest.mark.parametrize(("name", "value", "param_type", "unchanged"), [
    ("MIS_TAKEOFF_ALT", 1000.0, M.MAV_PARAM_TYPE_REAL32, 1.5),
    ("MPC_XY_P", NAN, M.MAV_PARAM_TYPE_REAL32, 0.95),
    ("COM_OBL_ACT", as_float_bytes(7), M.MAV_PARAM_TYPE_INT32, 1),
    ("COM_OBL_ACT", 1.5, M.MAV_PARAM_TYPE_REAL32, 1),
])
def test_rejected_parameter_is_answered_with_unchanged_value_and_reason(
        gcs, name, value, param_type, unchanged):
    since = gcs.mark()
    gcs.param_set(name, value, param_type)
    answer = gcs.wait_param(name, since=since)
    got = as_int32(answer.param_value) if answer.param_type == M.MAV_PARAM_TYPE_INT32 \
        else answer.param_value
    assert got == pytest.approx(unchanged)
    assert name in gcs.wait_text(name, since=since)
    gcs.wait_sim(0.5)
    assert len(gcs.received("PARAM_VALUE", since=since)) == 1


def set_int_param(gcs: MavPeer, name: str, value: int) -> mavlink2.MAVLink_message:
    since = gcs.mark()
    gcs.param_set(name, as_float_bytes(value), M.MAV_PARAM_TYPE_INT32)
    return gcs.wait_param(name, since=since)


def test_int_parameters_travel_bytewise(gcs):
    since = gcs.mark()
    gcs.param_read("COM_OBL_ACT")
    first = gcs.wait_param("COM_OBL_ACT", since=since)
    assert first.param_type == M.MAV_PARAM_TYPE_INT32
    assert as_int32(first.param_value) == 1
    try:
        echo = set_int_param(gcs, "COM_OBL_ACT", 2)
        assert (echo.param_type, as_int32(echo.param_value)) == (M.MAV_PARAM_TYPE_INT32, 2)
        since = gcs.mark()
        gcs.param_read("COM_OBL_ACT")
        assert as_int32(gcs.wait_param("COM_OBL_ACT", since=since).param_value) == 2
    finally:  # the SITL is shared: leave the parameter as it was
        assert as_int32(set_int_param(gcs, "COM_OBL_ACT", 1).param_value) == 1
    since = gcs.mark()
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", len(PARAMS) - 1))  # by index
    last = gcs.wait("PARAM_VALUE", since=since)
    assert (last.param_id, as_int32(last.param_value)) == ("MAV_SYS_ID", 1)


# --- commands -----------------------------------------------------------------------


def test_unsupported_command_is_acked_once_as_unsupported(gcs):
    since = gcs.mark()
    gcs.command_long(M.MAV_CMD_USER_1, 1, 2, 3)
    ack = gcs.wait("COMMAND_ACK", since=since, where=lambda m: m.command == M.MAV_CMD_USER_1)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    gcs.wait_sim(1.0)
    assert len(gcs.received("COMMAND_ACK", since=since)) == 1


# (command, params, expected result) for a disarmed vehicle on the ground
COMMANDS = [
    (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_REQUEST_MESSAGE, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_REQUEST_MESSAGE, (9999,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_GET_HOME_POSITION, (), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_HEARTBEAT, 0), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_GET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE,), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_DO_SET_MODE, (1, 4, 3), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_DO_SET_MODE, (1, NAN, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MODE, (1, 42, 0), M.MAV_RESULT_UNSUPPORTED),
    (M.MAV_CMD_DO_CHANGE_SPEED, (1, NAN, -1), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_REPOSITION, (-1, 0, 0, NAN, NAN, NAN, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 95.0, 8.5, 488.0), M.MAV_RESULT_DENIED),
    # an altitude GLOBAL_POSITION_INT cannot carry once it is home (this killed the SITL)
    (M.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 47.39, 8.54, 1e30), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 47.39, 8.54, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_HOME, (1,), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (0, NAN), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (2,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_MISSION_START, (0, 0), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MISSION_CURRENT, (5,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MISSION_CURRENT, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_NAV_LOITER_UNLIM, (), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, (0,), M.MAV_RESULT_ACCEPTED),
    (M.MAV_CMD_DO_SET_SERVO, (1, 1500), M.MAV_RESULT_UNSUPPORTED),
    (M.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 0, 0, 0), M.MAV_RESULT_UNSUPPORTED),
]


# PX4 answers a command within 0.5 s (MAVSDK retries after that): here a deadline on the
# vehicle's clock, so that a loaded machine, which slows simulated time, cannot fail it.
ACK_DEADLINE_SIM_S = 0.5


@pytest.mark.fresh_sitl
def test_every_command_is_acked_exactly_once_and_promptly(sitl, gcs):
    since_all = gcs.mark()
    for command, params, expected in COMMANDS:
        since = gcs.mark()
        gcs.command_long(command, *params)
        _, entry = gcs.wait_within_sim("COMMAND_ACK", since=since, within_s=ACK_DEADLINE_SIM_S,
                                       where=lambda m, c=command: m.command == c,
                                       what=f"for command {command} {params}")
        assert entry.msg.result == expected, (command, params, gcs.texts(since=since))
        assert gcs.from_autopilot(entry.msg)
    for command, params, expected in (
            (M.MAV_CMD_DO_REPOSITION, dict(x=round(LAT * 1e7), y=round(LON * 1e7), z=2.0,
                                           frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
             M.MAV_RESULT_DENIED),
            (M.MAV_CMD_DO_SET_HOME, dict(x=round(LAT * 1e7), y=round(LON * 1e7), z=488.0,
                                         frame=M.MAV_FRAME_GLOBAL_INT), M.MAV_RESULT_ACCEPTED),
            (M.MAV_CMD_USER_2, {}, M.MAV_RESULT_UNSUPPORTED)):
        since = gcs.mark()
        gcs.command_int(command, **params)
        _, entry = gcs.wait_within_sim("COMMAND_ACK", since=since, within_s=ACK_DEADLINE_SIM_S,
                                       where=lambda m, c=command: m.command == c,
                                       what=f"for COMMAND_INT {command}")
        assert entry.msg.result == expected, (command, gcs.texts(since=since))
    gcs.wait_sim(1.0)
    acks = gcs.received("COMMAND_ACK", since=since_all)
    assert len(acks) == len(COMMANDS) + 3
    assert sitl.alive
    home = gcs.wait("HOME_POSITION", timeout_s=30)  # still streamed, and sane
    assert (home.latitude, home.longitude) == (round(LAT * 1e7), round(LON * 1e7))


@pytest.mark.parametrize("request_kind", ["REQUEST_MESSAGE", "REQUEST_AUTOPILOT_CAPABILITIES"])
def test_autopilot_version_announces_mission_int(gcs, request_kind):
    since = gcs.mark()
    if request_kind == "REQUEST_MESSAGE":
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    else:
        ack = gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    version = gcs.wait("AUTOPILOT_VERSION", since=since, where=gcs.from_autopilot)
    for capability in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                       M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                       M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                       M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                       M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                       M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert version.capabilities & capability, capability
    assert version.flight_sw_version >> 24 == 1  # PX4 v1.x


def test_timesync_is_answered_with_simulated_time(gcs):
    since = gcs.mark()
    gcs.send(M.MAVLink_timesync_message(0, 123_456_789))
    reply = gcs.wait("TIMESYNC", since=since, where=gcs.from_autopilot)
    assert reply.ts1 == 123_456_789
    sim_s = gcs.sim_time_s()
    assert reply.tc1 / 1e9 == pytest.approx(sim_s, abs=1.0)
    # a TIMESYNC that is itself an answer (tc1 != 0) is not answered again
    since = gcs.mark()
    gcs.send(M.MAVLink_timesync_message(5, 6))
    gcs.wait_sim(0.5)
    assert not gcs.received("TIMESYNC", since=since, where=gcs.from_autopilot)


# --- arming and offboard --------------------------------------------------------------


@pytest.mark.fresh_sitl
def test_arming_in_offboard_without_setpoints_is_denied_with_reason(gcs, api):
    with Streamer(api, lambda: [position_target()]):
        gcs.wait_sim(0.5)
        assert gcs.set_mode(6).result == M.MAV_RESULT_ACCEPTED
    gcs.wait_sim(1.5)  # stream gone; disarmed, so no failsafe: still OFFBOARD
    gcs.heartbeat_of_autopilot(where=lambda m: m.custom_mode == OFFBOARD)
    since = gcs.mark()
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "no offboard setpoints" in gcs.wait_text("Arming denied", since=since)
    gcs.wait_sim(0.5)
    assert not gcs.heartbeat_of_autopilot().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.fresh_sitl
def test_arming_in_land_mode_is_denied_with_reason(gcs):
    assert gcs.set_mode(4, 6).result == M.MAV_RESULT_ACCEPTED
    since = gcs.mark()
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
    assert "LAND" in gcs.wait_text("Arming denied", since=since)


@pytest.mark.fresh_sitl
def test_offboard_needs_a_setpoint_stream_faster_than_2_hz(gcs, api):
    since = gcs.mark()
    assert gcs.set_mode(6).result == M.MAV_RESULT_DENIED
    gcs.wait_text("Offboard denied", since=since)
    # 1 Hz of simulated time: paced by the vehicle's clock, not by the wall clock
    for _ in range(3):
        api.send(position_target())
        gcs.wait_sim(1.0)
    assert gcs.set_mode(6).result == M.MAV_RESULT_DENIED
    with Streamer(api, lambda: [position_target()]):
        gcs.wait_sim(0.5)
        assert gcs.set_mode(6).result == M.MAV_RESULT_ACCEPTED
        gcs.heartbeat_of_autopilot(where=lambda m: m.custom_mode == OFFBOARD)


@pytest.mark.fresh_sitl
def test_offboard_loss_holds_then_lands_and_says_so(gcs, api):
    since = gcs.mark()
    gcs.param_set("COM_OBL_LAND_T", 1.0)
    assert gcs.wait_param("COM_OBL_LAND_T", since=since).param_value == 1.0
    with Streamer(api, lambda: [position_target(down=-1.0)]):
        fly_offboard(gcs, 1.0)
        since = gcs.mark()
    lost = gcs.wait_text("offboard setpoints lost", since=since)
    i_hold, _ = gcs.wait_entry("HEARTBEAT", since=since,
                               where=lambda m: gcs.from_autopilot(m) and m.custom_mode == HOLD)
    gcs.wait_text("holding", since=since)
    land_text = gcs.wait_text("landing", since=since, timeout_s=30)
    i_land, _ = gcs.wait_entry("HEARTBEAT", since=since,
                               where=lambda m: gcs.from_autopilot(m) and m.custom_mode == LAND)
    assert i_hold < i_land
    holding = gcs.received("GLOBAL_POSITION_INT", since=i_hold, until=i_land,
                           where=gcs.from_autopilot)
    assert holding, "no telemetry while holding"
    assert all(abs(m.relative_alt / 1e3 - 1.0) < 0.1 for m in holding), (lost, land_text)
    gcs.wait("EXTENDED_SYS_STATE", since=i_land, timeout_s=60,
             where=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
    gcs.heartbeat_of_autopilot(since=i_land, timeout_s=60,
                               where=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


BAD_ATTITUDE = [
    attitude_target((NAN, 0.0, 0.0, 0.0), 0.5),
    attitude_target((1.0, 0.0, 0.0, 0.0), NAN),
    attitude_target((1.0, 0.0, 0.0, 0.0), math.inf),
]
BAD_POSITION = [
    position_target(math.inf, 0.0, -1.0),
    position_target(0.0, 0.0, NAN),
    position_target(0.0, -math.inf, -1.0),
]


@pytest.mark.fresh_sitl
def test_nan_and_inf_setpoints_never_reach_the_motors(gcs, api):
    # The stream is paced by the wall clock: on a loaded machine a stall of the
    # streaming thread longer than COM_OF_LOSS_T / speedup (0.25 s) would end OFFBOARD
    # early. This test is about what the valid stream keeps up, so the timeout is long.
    since = gcs.mark()
    gcs.param_set("COM_OF_LOSS_T", 5.0)
    assert gcs.wait_param("COM_OF_LOSS_T", since=since).param_value == 5.0
    bad: list[mavlink2.MAVLink_message] = []
    valid = [position_target(down=-1.0)]
    with Streamer(api, lambda: valid + bad):
        fly_offboard(gcs, 1.0)
        start = gcs.mark()
        bad[:] = BAD_ATTITUDE
        assert "q[0] is nan" in gcs.wait_text("Attitude setpoint rejected", since=start)
        gcs.wait_sim(1.5)
        mid = gcs.mark()
        bad[:] = BAD_POSITION
        text = gcs.wait_text("Position setpoint rejected", since=mid)
        assert "inf" in text or "nan" in text
        gcs.wait_sim(1.5)
        # still flying the valid setpoint, in OFFBOARD
        gcs.heartbeat_of_autopilot(since=gcs.mark(), where=lambda m: m.custom_mode == OFFBOARD)
        # now only garbage: the stream must not count as alive
        lost_since = gcs.mark()
        valid.clear()
        bad[:] = BAD_ATTITUDE + BAD_POSITION
        gcs.wait_text("offboard setpoints lost", since=lost_since, timeout_s=30)
        gcs.heartbeat_of_autopilot(since=lost_since, where=lambda m: m.custom_mode == HOLD)
        gcs.wait_sim(1.0)
    attitudes = gcs.received("ATTITUDE", since=start, where=gcs.from_autopilot)
    positions = gcs.received("GLOBAL_POSITION_INT", since=start, where=gcs.from_autopilot)
    assert len(attitudes) > 20 and len(positions) > 20
    assert max(max(abs(m.roll), abs(m.pitch)) for m in attitudes) < 0.05
    assert all(abs(m.relative_alt / 1e3 - 1.0) < 0.1 for m in positions)


# --- streams --------------------------------------------------------------------------


def rate_hz(peer: MavPeer, kind: str, *, window_s: float = 2.0) -> float:
    """Messages per simulated second, from their own timestamps."""
    t0 = peer.sim_time_s() + 0.2
    since = peer.mark()
    peer.wait_sim(window_s + 0.6)
    stamps = [m.time_boot_ms / 1e3 for m in peer.received(kind, since=since,
                                                            where=peer.from_autopilot)]
    return sum(t0 <= t < t0 + window_s for t in stamps) / window_s


def test_set_message_interval_changes_the_rate_on_that_link_only(gcs, api):
    att = M.MAVLINK_MSG_ID_ATTITUDE
    try:
        assert rate_hz(gcs, "ATTITUDE") == pytest.approx(20, abs=2)
        assert rate_hz(api, "ATTITUDE") == pytest.approx(10, abs=1.5)

        assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 200_000).result == \
            M.MAV_RESULT_ACCEPTED
        assert rate_hz(gcs, "ATTITUDE") == pytest.approx(5, abs=1)
        assert rate_hz(api, "ATTITUDE") == pytest.approx(10, abs=1.5)
        since = gcs.mark()
        assert gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att).result == M.MAV_RESULT_ACCEPTED
        answer = gcs.wait("MESSAGE_INTERVAL", since=since)
        assert (answer.message_id, answer.interval_us) == (att, 200_000)

        assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20_000).result == \
            M.MAV_RESULT_ACCEPTED
        assert rate_hz(gcs, "ATTITUDE") == pytest.approx(50, abs=5)

        assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1).result == M.MAV_RESULT_ACCEPTED
        assert rate_hz(gcs, "ATTITUDE") == 0
        since = gcs.mark()
        gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att)
        assert gcs.wait("MESSAGE_INTERVAL", since=since).interval_us == -1
        assert rate_hz(api, "ATTITUDE") == pytest.approx(10, abs=1.5)

        assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0).result == M.MAV_RESULT_ACCEPTED
        assert rate_hz(gcs, "ATTITUDE") == pytest.approx(20, abs=2)
    finally:  # the SITL is shared: the GCS link back to its default rate
        gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)


# --- routing --------------------------------------------------------------------------


def test_gcs_and_companion_talk_through_the_vehicle(gcs, api):
    companion = (1, 191)
    since = gcs.mark()
    api.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                         0, 0, M.MAV_STATE_ACTIVE, 3))
    hb = gcs.wait("HEARTBEAT", since=since,
                  where=lambda m: (m.get_srcSystem(), m.get_srcComponent()) == companion)
    assert hb.type == M.MAV_TYPE_ONBOARD_CONTROLLER

    gcs_since, api_since = gcs.mark(), api.mark()
    gcs.command_long(M.MAV_CMD_USER_3, 7, target=companion)
    cmd = api.wait("COMMAND_LONG", since=api_since, where=lambda m: m.command == M.MAV_CMD_USER_3)
    assert (cmd.target_system, cmd.target_component, cmd.param1) == (1, 191, 7)
    assert (cmd.get_srcSystem(), cmd.get_srcComponent()) == (255, 190)
    api.send(M.MAVLink_command_ack_message(M.MAV_CMD_USER_3, M.MAV_RESULT_ACCEPTED, 0, 0, 255,
                                           190))
    ack = gcs.wait("COMMAND_ACK", since=gcs_since)
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == companion
    gcs.wait_sim(1.0)
    acks = gcs.received("COMMAND_ACK", since=gcs_since)
    assert len(acks) == 1, "the autopilot must not answer a command for the companion"

    # and what is addressed to the autopilot stays with the autopilot
    api_since = api.mark()
    gcs.param_read("MIS_TAKEOFF_ALT")
    gcs.wait_param("MIS_TAKEOFF_ALT", since=gcs_since)
    gcs.wait_sim(0.5)
    assert not api.received("PARAM_REQUEST_READ", since=api_since)


@pytest.mark.integration
def test_signing_accepts_only_signed_peers(start_sitl) -> None:
    """--signing-passphrase: signed peers are answered, unsigned ones are ignored."""
    sitl = start_sitl("--speedup", "4", "--signing-passphrase", "inspection")
    key = hashlib.sha256(b"inspection").digest()
    with MavPeer.udp(bind_port=sitl.ports.gcs_remote, sitl_port=sitl.ports.gcs_local) as peer:
        peer.heartbeat()
        beat = peer.heartbeat_of_autopilot(timeout_s=20)
        assert beat.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED  # incompat_flags: signed
        unsigned = peer.mark()
        peer.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        peer.wait_sim(1.0)  # a signed SITL answers within a pass: 1 s of its time is ample
        assert not peer.received("COMMAND_ACK", since=unsigned)
        peer.mav.signing.secret_key = key
        peer.mav.signing.sign_outgoing = True
        peer.mav.signing.link_id = 7
        peer.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        ack = peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
