"""missions.wire: the one MAVLink vocabulary of sitl, companion and gcs.

URLs and ports, the mode tables against the SITL's own modes, item <-> message
conversion, STATUSTEXT chunks, ArduPilot's mission rules, the mission client against a
real SITL, and the companion -> GCS contract: every message through real MAVLink bytes
and back, malformed ones refused.
"""

from __future__ import annotations

import ast
import math
import time
from pathlib import Path
from typing import get_args

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import ArduPilot
from companion.dialect import Px4
from companion.inspection import State
from companion.mission_flight import FlightPhase
from companion.trajectory import Phase as TrajectoryPhase
from missions.mission import Command, Frame, Mission, MissionItem, WireItem
from missions.scenarios import scenario_path
from missions.wire import ardupilot_mission
from missions.wire import companion_gcs as gcs
from missions.wire.constants import AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4, COMPANION_COMPONENT_ID
from missions.wire.items import (
    TextIds,
    item_int_message,
    item_message,
    statustext_messages,
    wire_item,
)
from missions.wire.mission_client import MissionClient
from missions.wire.modes import CopterMode, mode_command, mode_name, px4_custom_mode
from missions.wire.ports import Ports
from missions.wire.urls import parse_url
from sitl import px4_modes
from sitl.autopilot import FlightMode
from tests.sitl_process import REPO

M = mavlink2


def received(msg: mavlink2.MAVLink_message, *, component: int = COMPANION_COMPONENT_ID
             ) -> mavlink2.MAVLink_message:
    """A message as a peer receives it from (1, component): packed and parsed back."""
    parser = M.MAVLink(None)
    (out,) = parser.parse_buffer(msg.pack(M.MAVLink(None, srcSystem=1,
                                                    srcComponent=component)))
    return out


# --- URLs and ports -------------------------------------------------------------------


@pytest.mark.parametrize(("url", "device", "kind", "baud"), [
    ("udpin://127.0.0.1:14540", "udpin:127.0.0.1:14540", "udpin", 57600),
    ("udpin://:14540", "udpin:127.0.0.1:14540", "udpin", 57600),  # empty host: loopback
    ("udp://:14550", "udpin:127.0.0.1:14550", "udpin", 57600),
    ("udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550", "udpin", 57600),  # only if written
    ("udpout://10.0.0.2:14550", "udpout:10.0.0.2:14550", "udpout", 57600),
    ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcp", 57600),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcp", 57600),
    ("tcpin://:5760", "tcpin:127.0.0.1:5760", "tcpin", 57600),
    ("serial:///dev/ttyACM0:921600", "/dev/ttyACM0", "serial", 921600),
    ("serial:/dev/ttyUSB0", "/dev/ttyUSB0", "serial", 57600),
    ("/dev/ttyUSB1", "/dev/ttyUSB1", "serial", 57600),
])
def test_one_url_parser(url: str, device: str, kind: str, baud: int) -> None:
    endpoint = parse_url(url)
    assert (endpoint.device, endpoint.kind, endpoint.baud) == (device, kind, baud)


@pytest.mark.parametrize("url", ["http://x", "tcp://host", "udpin://:0", "udpin://:99999",
                                 "serial:", "serial:///dev/x:fast", "udpin://a:b"])
def test_bad_urls_name_the_url(url: str) -> None:
    with pytest.raises(ValueError, match="connection"):
        parse_url(url)


def test_the_companion_and_the_gcs_parse_alike() -> None:
    from companion.connection import parse_url as companion_parse

    for url in ("udpin://:14540", "tcp://127.0.0.1:5760", "udpout://10.0.0.2:14550"):
        assert companion_parse(url).device == parse_url(url).device
    assert companion_parse("/dev/ttyACM0").baud == 921600  # its own serial default only


def test_port_layout_per_instance() -> None:
    base, third = Ports.for_instance(0), Ports.for_instance(3)
    assert (base.gcs_remote, base.offboard_remote, base.tcp, base.camera) == \
        (14550, 14540, 5760, 5600)
    assert third.gcs_local - base.gcs_local == 300 and third.annotated_camera == 5901
    for bad in (-1, 100):
        with pytest.raises(ValueError, match="instance"):
            Ports.for_instance(bad)


# --- modes ----------------------------------------------------------------------------


@pytest.mark.parametrize("mode", list(FlightMode))
def test_sitl_modes_read_back_through_the_one_table(mode: FlightMode) -> None:
    custom = px4_modes.custom_mode(mode)
    assert px4_modes.mode_from_wire((custom >> 16) & 0xFF, (custom >> 24) & 0xFF) is mode
    name = mode_name(AUTOPILOT_PX4, px4_modes.base_mode(mode, armed=True), custom)
    expected = {FlightMode.HOLD: "AUTO.LOITER"}.get(mode, mode.value)
    assert name in (expected, f"AUTO.{expected}")


@pytest.mark.parametrize("autopilot", [AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT])
@pytest.mark.parametrize("action", ["offboard", "hold", "land", "return"])
def test_a_mode_command_is_the_mode_the_heartbeat_then_shows(autopilot: int,
                                                             action: str) -> None:
    command = mode_command(autopilot, action)
    custom = px4_custom_mode(command.custom_main, command.custom_sub) \
        if autopilot == AUTOPILOT_PX4 else command.custom_main
    assert command.shown_by(autopilot, custom)
    assert mode_name(autopilot, int(command.params[0]), custom) == command.name
    dialect = Px4() if autopilot == AUTOPILOT_PX4 else ArduPilot()
    heartbeat = M.MAVLink_heartbeat_message(2, autopilot, 1, custom, 4, 3)
    assert dialect.mode_name(heartbeat) == command.name
    assert dialect.is_offboard(heartbeat) == (action == "offboard")


def test_unknown_modes_are_named_alike() -> None:
    assert mode_name(AUTOPILOT_PX4, 1, px4_custom_mode(4, 7)) == "AUTO.sub 7"
    assert Px4().mode_name(M.MAVLink_heartbeat_message(2, 12, 1, 42 << 16, 4, 3)) == "main 42"
    assert ArduPilot().mode_name(M.MAVLink_heartbeat_message(2, 3, 1, 99, 4, 3)) == "mode 99"
    assert mode_name(AUTOPILOT_ARDUPILOT, 1, CopterMode.SMART_RTL) == "SMART_RTL"


# --- items and texts ------------------------------------------------------------------


def _scenario_wire() -> list[WireItem]:
    from missions.plan_file import load_plan
    return load_plan(scenario_path("scenario1")).to_wire()


def _as_float32(w: WireItem) -> tuple:
    """The fields as MAVLink carries them (floats in 32 bits; NaN equal to NaN)."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else
                 float(np.float32(v)) if isinstance(v, float) else v for v in w)


def test_items_round_trip_through_both_item_messages() -> None:
    local = MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.LOCAL_NED, x=1.25, y=-2.5,
                        z=-1.5).to_wire(0)
    for w in [*_scenario_wire(), local]:
        back = wire_item(received(item_int_message(w, 1, 1), component=1))
        assert _as_float32(back) == _as_float32(w)
        # the legacy message's float32 x / y: exact to float32's resolution only
        legacy = wire_item(received(item_message(w, 1, 1), component=1))
        for got, sent in ((legacy.x, w.x), (legacy.y, w.y)):
            assert abs(got - sent) <= abs(sent) * 2.0**-23 + 1
        assert _as_float32(legacy._replace(x=w.x, y=w.y)) == _as_float32(w)


def test_long_texts_go_out_in_chunks_with_one_id() -> None:
    ids = TextIds()
    text = "Mission refused: item 4: speed 0.6 m/s at or above the limit 0.5 m/s " * 2
    chunks = statustext_messages(text, 4, ids=ids)
    assert len(chunks) == 3 and {c.id for c in chunks} == {1}
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert b"".join(received(c).text.encode() for c in chunks) == text.encode()
    assert statustext_messages(text, 4, ids=ids)[0].id == 2
    (one,) = statustext_messages("é" * 30, 6)  # cut, never inside a character
    packed = one.pack(M.MAVLink(None))
    assert ("é" * 25).encode() in packed and ("é" * 25).encode() + b"\xc3" not in packed


def test_ardupilot_home_and_frames_in_one_place() -> None:
    from missions.plan_file import load_plan
    mission = load_plan(scenario_path("scenario1"))
    wire = mission.to_wire()
    sent = ardupilot_mission.items_to_upload(mission, wire)
    assert sent[0].seq == 0 and sent[0].current == 1 and [w.seq for w in sent[1:]] == \
        [w.seq + 1 for w in wire]
    # what ArduCopter returns: frame 6 as 3, a DO_* item's frame as 0
    returned = [w._replace(frame=3) if w.frame == 6 else
                w._replace(frame=0) if w.frame == 2 else w for w in sent]
    flown = ardupilot_mission.items_flown(returned)
    assert [w._replace(current=0) for w in flown] == [w._replace(current=0) for w in wire]


def test_mission_client_uploads_downloads_and_clears_on_a_real_sitl(start_sitl) -> None:
    sitl = start_sitl("--speedup", "4")
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sitl.ports.gcs_remote}",
                                      source_system=255, source_component=190,
                                      dialect="common")
    try:
        def send(msg: mavlink2.MAVLink_message) -> bool:
            conn.mav.send(msg)
            return True
        client = MissionClient(send)

        def run(start: bool) -> str:
            assert start
            deadline = time.monotonic() + 15.0
            while client.status.running and time.monotonic() < deadline:
                msg = conn.recv_match(blocking=True, timeout=0.05)
                if msg is not None:
                    client.handle(msg)
                client.tick()
            return client.status.result

        conn.wait_heartbeat(timeout=10)
        mission = Mission.from_wire(_scenario_wire())
        assert run(client.upload(mission)) == "MAV_MISSION_ACCEPTED"
        assert run(client.download()) == "MAV_MISSION_ACCEPTED"
        assert [_as_float32(w) for w in client.status.mission.to_wire()] == \
            [_as_float32(w) for w in mission.to_wire()]
        assert run(client.clear()) == "MAV_MISSION_ACCEPTED"
        assert run(client.download()) == "empty"
    finally:
        conn.close()


# --- the companion -> GCS contract ----------------------------------------------------


CONTRACT = [
    gcs.CompanionPhase("inspect_object"),
    gcs.PhaseState(12_345, "landed"),
    gcs.ProtocolState(12_345, "INSPECT"),
    gcs.TrackingError(12_340, (0.01, -0.02, 0.005)),
    gcs.Detection(7, (1.5, -0.25, -0.6), 12_000_000),
    gcs.DetectionLabel(7, "on line"),
    gcs.Capture(12_400, 47.3977419, 8.5455938, 489.25, 1.5, (0.5, 0.5, 0.5, 0.5), 701, True,
                "captures/obj7_1.png"),
]


@pytest.mark.parametrize("message", CONTRACT, ids=lambda m: type(m).__name__)
def test_every_companion_message_round_trips(message: gcs.CompanionMessage) -> None:
    decoder = gcs.Decoder()
    out = [got for msg in message.encode() for got in decoder.feed(received(msg))]
    assert len(out) == 1
    (got,) = out
    assert type(got) is type(message)
    for name, value in vars(message).items():
        back = getattr(got, name)
        if isinstance(value, float | tuple):
            assert back == pytest.approx(value, abs=1e-6), name
        else:
            assert back == value, name


def test_protocol_states_are_the_companions() -> None:
    assert tuple(s.value for s in State) == gcs.PROTOCOL_STATES


def _phases_set_in(path: Path) -> set[str]:
    """Every phase name written in a module: the constants given to ``_set_phase`` and
    as ``phase=`` / ``initial_phase=`` (a flight's, a leg's, a trajectory's)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Call):
            continue
        name = getattr(node.func, "attr", getattr(node.func, "id", ""))
        args = node.args[1:2] if name == "_set_phase" else []
        args += [k.value for k in node.keywords if k.arg in ("phase", "initial_phase")]
        found |= {a.value for a in args if isinstance(a, ast.Constant)}
    return found


def test_phases_are_the_companions() -> None:
    # The flight's phases, in the order of the wire's values; a new phase the table lacks
    # fails here, at definition time, not as a refused value in flight.
    assert get_args(FlightPhase) == gcs.PHASES
    assert set(get_args(TrajectoryPhase)) - {"done"} <= set(gcs.PHASES)  # "done": "hold"
    companion = REPO / "companion"
    named = set().union(*(_phases_set_in(f) for f in companion.glob("*.py")))
    assert {"takeoff", "touchdown", "landed", "inspect", "descend"} <= named  # (it finds them)
    assert named <= set(gcs.PHASES) | {"done"}, named - set(gcs.PHASES)


def test_a_partial_tracking_error_comes_out_with_nan_when_the_next_one_starts() -> None:
    decoder = gcs.Decoder()
    first, second = (gcs.TrackingError(t, (0.1, 0.2, 0.3)).encode() for t in (100, 200))
    assert list(decoder.feed(received(first[0]))) == []
    (partial,) = decoder.feed(received(second[0]))
    assert partial.time_boot_ms == 100 and math.isnan(partial.error_enu_m[1])
    assert not partial.complete


@pytest.mark.parametrize("msg", [
    M.MAVLink_debug_vect_message(b"obj1", 1, math.nan, 0.0, 0.0),
    M.MAVLink_debug_vect_message(b"object1", 1, 0.0, 0.0, 0.0),
    M.MAVLink_named_value_int_message(1, b"protocol", 99),
    M.MAVLink_named_value_int_message(1, b"protocol", -1),
    M.MAVLink_named_value_int_message(1, b"phase", 7),
    M.MAVLink_named_value_int_message(1, b"phase", -1),
    M.MAVLink_named_value_float_message(1, b"err_x", math.inf),
    M.MAVLink_camera_image_captured_message(1, 0, 1, 0, 0, 0, 0, [1, 0, 0, 0], 1, 1, b""),
], ids=["nan detection", "other name", "state 99", "state -1", "phase 7", "phase -1",
        "inf error", "no position"])
def test_malformed_messages_decode_to_nothing(msg: mavlink2.MAVLink_message) -> None:
    decoder = gcs.Decoder()
    assert list(decoder.feed(received(msg))) == []
    if msg.get_type() == "NAMED_VALUE_INT":  # a state out of its table: counted
        assert decoder.refused == {f"{gcs.text_of(msg.name)} {msg.value}": 1}
    else:
        assert not decoder.refused


@pytest.mark.parametrize("state", [gcs.PhaseState(1, "landed"), gcs.ProtocolState(1, "LAND")],
                         ids=lambda m: type(m).__name__)
def test_a_state_counts_from_the_companion_only(state: gcs.CompanionMessage) -> None:
    (msg,) = state.encode()
    decoder = gcs.Decoder()
    assert list(decoder.feed(received(msg, component=1))) == []
    (wrong,) = type(state)(1, "dance").encode()  # another component's own values: not ours
    assert list(decoder.feed(received(wrong, component=1))) == [] and not decoder.refused
    assert list(decoder.feed(received(msg))) == [state]


def test_an_unknown_phase_is_sent_as_nothing_readable_and_counted() -> None:
    (msg,) = gcs.PhaseState(1, "dance").encode()  # never raises in the flight loop
    decoder = gcs.Decoder()
    for _ in range(3):
        assert list(decoder.feed(received(msg))) == []
    assert decoder.refused == {"phase -1": 3}


def test_a_phase_counts_from_the_companion_only() -> None:
    (msg,) = gcs.CompanionPhase("takeoff").encode()
    assert list(gcs.Decoder().feed(received(msg, component=1))) == []
    assert list(gcs.Decoder().feed(received(msg))) == [gcs.CompanionPhase("takeoff")]


def test_an_unknown_protocol_state_is_sent_as_nothing_readable() -> None:
    (msg,) = gcs.ProtocolState(1, "DANCE").encode()  # never raises in the flight loop
    assert list(gcs.Decoder().feed(received(msg))) == []
