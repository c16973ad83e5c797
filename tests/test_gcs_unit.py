"""Ground station units: uploaded-file validation, scene <-> mission, the state model,
the mission and command clients against scripted answers (no sockets)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs import mission_edit
from gcs.commands import AUTOPILOT, COMPANION, CommandClient
from gcs.editor import MissionEditor
from gcs.mission_client import MissionClient, ack_name
from gcs.vehicle_state import VehicleState
from missions.frames import DEFAULT_ORIGIN, enu_to_ned, quat_enu_flu_to_ned_frd
from missions.mission import Command, Frame, Mission, MissionError
from missions.mission_io import load_mission
from missions.scenarios import scenario_path
from missions.wire import companion_gcs as wire
from missions.wire.modes import mode_name
from missions.wire.urls import parse_url

M = mavlink2
ORIGIN = DEFAULT_ORIGIN
PLAN = scenario_path("scenario2")
MAV = M.MAVLink(None, srcSystem=1, srcComponent=1)


def from_(msg: mavlink2.MAVLink_message, system: int = 1,
          component: int = 1) -> mavlink2.MAVLink_message:
    """A message as if received from (system, component): packed and parsed back."""
    mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
    parser = M.MAVLink(None)
    return parser.parse_buffer(msg.pack(mav))[0]


def plan_doc() -> dict:
    return json.loads(PLAN.read_text())


# --- uploaded files -------------------------------------------------------------------


def test_bundled_plan_is_accepted() -> None:
    mission = mission_edit.mission_from_upload(PLAN.name, PLAN.read_bytes())
    assert mission == load_mission(PLAN)


def _nan_coordinate() -> bytes:
    text = PLAN.read_text()
    doc = json.loads(text)
    doc["mission"]["items"][2]["params"][4] = "NaN"
    return json.dumps(doc).replace('"NaN"', "NaN").encode()


def _doc_bytes(change) -> bytes:
    doc = plan_doc()
    change(doc)
    return json.dumps(doc).encode()


@pytest.mark.parametrize(("name", "content", "expected"), [
    ("bad.plan", b'{"fileType": "Plan", "version": 1, "mission": {', "invalid JSON"),
    ("v2.plan", _doc_bytes(lambda d: d.update(version=2)), "version: expected 1, got 2"),
    ("mission_v3.plan", _doc_bytes(lambda d: d["mission"].update(version=3)),
     "mission.version: expected 2"),
    ("big.plan", b" " * (mission_edit.UPLOAD_MAX_BYTES + 1), "byte limit"),
    ("nan.plan", _nan_coordinate(), "NaN"),
    ("null_lat.plan", _doc_bytes(lambda d: d["mission"]["items"][2]["params"].__setitem__(
        4, None)), "params[4] (latitude)"),
    ("lat.plan", _doc_bytes(lambda d: d["mission"]["items"][2]["params"].__setitem__(
        4, 123.0)), "out of range"),
    ("fast.plan", _doc_bytes(lambda d: d["mission"]["items"][1]["params"].__setitem__(
        1, 3.0)), "at or above the limit"),
    ("empty.plan", b"", "empty"),
    ("mission.kml", PLAN.read_bytes(), "unknown mission file type"),
    ("bad.waypoints", b"QGC WPL 110\n0\t1\t0\t16\n", "bad.waypoints"),
    ("latin1.plan", "{\"é\": 1}".encode("latin-1"), "not UTF-8"),
])
def test_bad_upload_is_refused_with_a_message_and_nothing_sent(
        name: str, content: bytes, expected: str) -> None:
    with pytest.raises(MissionError) as err:
        mission_edit.mission_from_upload(name, content)
    assert expected in str(err.value)
    # Through the editor, as the page does: the refusal is shown, the mission kept.
    editor = MissionEditor(ORIGIN)
    editor.load_scenario("scenario1")
    before = editor.view
    sent: list = []
    client = MissionClient(lambda m: sent.append(m) or True)
    after = editor.load_upload(name, content)
    assert after.error and expected in after.message
    assert after.mission is before.mission and after.revision == before.revision
    assert sent == [] and client.status.state == "idle"


# --- scene <-> mission ----------------------------------------------------------------

EXPECTED_ENU = {0: (0.25, 0.0, 0.5), 2: (1.2, 0.0, 1.5), 3: (1.2, 1.5, 1.5),
                4: (0.25, 1.5, 0.5), 5: (0.25, 1.5, 0.0)}  # the pad beside the line: scenarios.py


def test_items_of_scenario2_sit_at_the_papers_points() -> None:
    mission = load_mission(PLAN)
    home = mission_edit.home_alt_m(mission, vehicle_home_alt_m=None, origin=ORIGIN)
    got = {i: p for i, p in mission_edit.path_enu(mission, ORIGIN, home)}
    assert set(got) == set(EXPECTED_ENU)
    for index, enu in EXPECTED_ENU.items():
        np.testing.assert_allclose(got[index], enu, atol=1e-6)
    line = mission_edit.polyline(mission, ORIGIN, home,
                                 start_enu=ORIGIN.geodetic_to_enu(*mission.planned_home))
    np.testing.assert_allclose(line[0], (0.25, 0.0, 0.3), atol=1e-6)


def test_the_path_drawn_is_the_route_flown_from_the_vehicles_home() -> None:
    """A downloaded mission has no planned home: the path starts at the vehicle's, the
    take-off climbs straight up from it (a "here" take-off has no position of its own),
    and the landing comes down to the ground the GCS's world has there."""
    mission = load_mission(PLAN)
    items = (replace(mission.items[0], x=math.nan, y=math.nan), *mission.items[1:])
    downloaded = replace(mission.with_items(items), planned_home=None)
    editor = MissionEditor(ORIGIN)
    editor.vehicle_home_alt_m = mission.planned_home[2]
    editor.vehicle_home_enu = (0.25, 0.0, 0.3)
    editor.ground = lambda x, y: 0.1 if x > 0.0 else 0.0
    line = editor.polyline(downloaded)
    np.testing.assert_allclose(line, [(0.25, 0.0, 0.3), (0.25, 0.0, 0.5), (1.2, 0.0, 1.5),
                                      (1.2, 1.5, 1.5), (0.25, 1.5, 0.5), (0.25, 1.5, 0.1)],
                               atol=1e-6)


@pytest.mark.parametrize("frame", [Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL,
                                   Frame.GLOBAL_RELATIVE_ALT_INT, Frame.LOCAL_ENU,
                                   Frame.LOCAL_NED])
@pytest.mark.parametrize("target", [(1.2, 0.9, 1.5), (-3.0, 4.25, 0.1), (0.0, 0.0, 12.0)])
def test_moving_an_item_in_the_scene_and_back(frame: int, target: tuple) -> None:
    mission = load_mission(PLAN)
    home = mission_edit.home_alt_m(mission, vehicle_home_alt_m=None, origin=ORIGIN)
    item = replace(mission.items[3], frame=frame)
    moved = mission_edit.item_at_enu(item, target, ORIGIN, home)
    assert moved.frame == frame and moved.command == item.command
    np.testing.assert_allclose(mission_edit.item_enu(moved, ORIGIN, home), target, atol=1e-6)
    if frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
        # above the pad top (1e-5: Earth curvature over a few metres)
        assert moved.z == pytest.approx(target[2] - 0.3, abs=1e-5)


def test_editor_refuses_a_bad_edit_and_keeps_the_mission() -> None:
    editor = MissionEditor(ORIGIN)
    editor.load_scenario("scenario2")
    before = editor.view
    assert editor.set_speed(1, 0.6).error  # at or above M = 0.5 m/s
    assert editor.move(3, (math.nan, 1.0, 1.5)).error
    assert editor.move(1, (0.0, 0.0, 1.0)).error  # DO_CHANGE_SPEED has no position
    assert editor.view.mission is before.mission
    view = editor.move(3, (1.2, 2.0, 1.5))
    assert not view.error and view.modified and view.revision == before.revision + 1
    np.testing.assert_allclose(editor.item_enu(view.mission, 3), (1.2, 2.0, 1.5), atol=1e-6)
    assert editor.set_speed(1, 0.3).mission.items[1].param2 == 0.3


def test_downloaded_frames_go_back_to_the_plan_file_frames() -> None:
    mission = load_mission(PLAN)
    downloaded = Mission.from_wire(mission.to_wire())
    assert downloaded.items[0].frame == Frame.GLOBAL_RELATIVE_ALT_INT
    back = mission_edit.for_file(downloaded)
    assert [it.frame for it in back.items] == [it.frame for it in mission.items]


# --- the state model ------------------------------------------------------------------


def test_state_from_hand_built_messages() -> None:
    state = VehicleState(ORIGIN)
    px4_hold = (4 << 16) | (3 << 24)
    state.handle(from_(M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 1 | 128, px4_hold, M.MAV_STATE_ACTIVE, 3)),
        wall_s=100.0)
    enu = np.array([1.2, 0.5, 1.5])
    lat, lon, alt = ORIGIN.enu_to_geodetic(enu)
    state.handle(from_(M.MAVLink_global_position_int_message(
        5000, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 1200, 0, 0, 0, 9000)),
        wall_s=100.1)
    q_enu = np.array([math.cos(0.4), 0.0, 0.0, math.sin(0.4)])
    state.handle(from_(M.MAVLink_attitude_quaternion_message(
        5000, *quat_enu_flu_to_ned_frd(q_enu), 0, 0, 0)), wall_s=100.1)
    state.handle(from_(M.MAVLink_sys_status_message(0, 0, 0, 150, 16400, 1200, 87, 0, 0, 0, 0,
                                                    0, 0)), wall_s=100.2)
    state.handle(from_(M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 70, 100, 0, 0, 12)),
                 wall_s=100.2)
    state.handle(from_(M.MAVLink_statustext_message(6, b"Phase: inspect"), component=191),
                 wall_s=100.3)
    state.handle(from_(M.MAVLink_heartbeat_message(
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), component=191),
        wall_s=100.3)
    for axis, value in zip("xyz", (0.01, -0.02, 0.005), strict=True):
        state.handle(from_(M.MAVLink_named_value_float_message(5000, f"err_{axis}".encode(),
                                                               value), component=191))
    view = state.snapshot(now_wall_s=101.0)
    assert view.mode == "AUTO.LOITER" and view.armed and view.connected
    assert view.heartbeat_age_s == pytest.approx(1.0)
    np.testing.assert_allclose(view.position_enu, enu, atol=0.02)  # degE7 / mm rounding
    np.testing.assert_allclose(view.q_wxyz, q_enu, atol=1e-6)
    assert (view.battery_v, view.battery_pct, view.battery_a) == (16.4, 87, 12.0)
    assert (view.gps_fix, view.gps_sats) == (3, 12)
    assert view.companion_phase == "inspect" and view.companion_age_s == pytest.approx(0.7)
    rows = state.errors()
    np.testing.assert_allclose(rows, [[5.0, 0.01, -0.02, 0.005]], atol=1e-6)
    np.testing.assert_allclose(state.reference_trail()[-1], enu + np.array([0.01, -0.02, 0.005]),
                               atol=0.02)
    assert not state.snapshot(now_wall_s=104.0).connected  # 3 s without heartbeat


def _px4_heartbeat(system: int, component: int = 1) -> mavlink2.MAVLink_message:
    return from_(M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 1, (4 << 16) | (3 << 24),
        M.MAV_STATE_STANDBY, 3), system=system, component=component)


def test_state_follows_the_first_autopilot_heard_whatever_its_system_id() -> None:
    """PX4 SITL instance 2 is system 3: the station must show it, not wait for system 1;
    a second vehicle heard later, a GCS or a companion first, do not take its place."""
    state = VehicleState(ORIGIN)
    state.handle(from_(M.MAVLink_heartbeat_message(  # another ground station, first
        M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), system=255, component=190),
        wall_s=99.0)
    assert state.system_id is None
    state.handle(_px4_heartbeat(3), wall_s=100.0)
    state.handle(from_(M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 70, 100, 0, 0, 12),
                       system=3), wall_s=100.1)
    state.handle(_px4_heartbeat(1), wall_s=100.2)  # a second vehicle on the same link
    state.handle(from_(M.MAVLink_gps_raw_int_message(0, 2, 0, 0, 0, 70, 100, 0, 0, 5),
                       system=1), wall_s=100.3)
    view = state.snapshot(now_wall_s=100.5)
    assert state.system_id == 3 and view.connected and view.mode == "AUTO.LOITER"
    assert (view.gps_fix, view.gps_sats) == (3, 12)  # system 1's report ignored
    pinned = VehicleState(ORIGIN, system_id=1)
    pinned.handle(_px4_heartbeat(3), wall_s=100.0)
    assert not pinned.snapshot(now_wall_s=100.1).connected and pinned.system_id == 1


def test_detections_and_captures() -> None:
    state = VehicleState(ORIGIN)
    state.handle(_px4_heartbeat(1))  # the vehicle first: its companion is system 1 too
    obj = np.array([1.2, 0.9, 0.6])
    state.handle(from_(M.MAVLink_debug_vect_message(b"obj1", 7_000_000, *enu_to_ned(obj)),
                       component=191))
    state.handle(from_(M.MAVLink_statustext_message(6, b"Detected obj1: vegetation on line"),
                       component=191))
    lat, lon, alt = ORIGIN.enu_to_geodetic(np.array([1.2, 0.9, 1.5]))
    state.handle(from_(M.MAVLink_camera_image_captured_message(
        7100, 0, 0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 1200,
        [1, 0, 0, 0], 3, 1, b"img_0003.jpg"), component=191))
    view = state.snapshot()
    (det,) = view.detections
    assert det.ident == "obj1" and det.label == "vegetation on line"
    np.testing.assert_allclose(det.position_enu, obj, atol=1e-6)
    (cap,) = view.captures
    assert cap.index == 3 and cap.success and cap.file_url == "img_0003.jpg"
    assert cap.sim_s == pytest.approx(7.1)
    np.testing.assert_allclose(cap.position_enu, (1.2, 0.9, 1.5), atol=0.02)


def test_trail_restarts_on_arming_and_on_vehicle_restart() -> None:
    state = VehicleState(ORIGIN)

    def position(t_ms: int, north: float) -> None:
        lat, lon, alt = ORIGIN.enu_to_geodetic(np.array([1.2, north, 1.0]))
        state.handle(from_(M.MAVLink_global_position_int_message(
            t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0, 0, 0, 0, 0)))

    def heartbeat(armed: bool) -> None:
        state.handle(from_(M.MAVLink_heartbeat_message(2, 12, 1 | (128 if armed else 0), 0,
                                                       4, 3)))
    heartbeat(False)
    for k in range(10):
        position(1000 + 100 * k, 0.1 * k)
    assert state.snapshot().trail_len == 10
    heartbeat(True)
    assert state.snapshot().trail_len == 0
    position(3000, 0.0)
    position(3100, 0.0)  # not moved: no new point
    assert state.snapshot().trail_len == 1
    position(200, 0.5)  # the clock went back: a restarted vehicle
    view = state.snapshot()
    assert view.restarts == 1 and view.trail_len == 1


def test_the_phase_recovers_from_a_lost_change() -> None:
    """A link that loses the change to "landed" (its STATUSTEXT and the state sent with
    it): the state's next periodic sending shows it; nothing sent before it does."""
    state = VehicleState(ORIGIN)
    state.handle(_px4_heartbeat(1))

    def companion(message: wire.CompanionMessage) -> None:
        for msg in message.encode():
            state.handle(from_(msg, component=191))

    def changed_to(phase: str, boot_ms: int) -> list[wire.CompanionMessage]:
        return [wire.CompanionPhase(phase), wire.PhaseState(boot_ms, phase)]  # as sent

    for message in [*changed_to("touchdown", 9_000), wire.PhaseState(9_500, "touchdown")]:
        companion(message)
    assert state.snapshot().companion_phase == "touchdown"
    lost = changed_to("landed", 9_700)  # never received
    assert lost[0].text == "Phase: landed"
    companion(wire.TrackingError(9_800, (0.0, 0.0, 0.0)))
    assert state.snapshot().companion_phase == "touchdown"
    companion(wire.PhaseState(10_000, "landed"))  # the next periodic one
    assert state.snapshot().companion_phase == "landed"
    # a value out of the table changes nothing; counted, logged once
    for _ in range(3):
        state.handle(from_(M.MAVLink_named_value_int_message(10_500, b"phase", 42),
                           component=191))
    view = state.snapshot()
    assert view.companion_phase == "landed" and view.companion_refused == 3
    assert [line.text for line in view.log if "refused" in line.text] == [
        "GCS: refused NAMED_VALUE_INT phase 42 (a value this GCS does not know)"]


def test_malformed_values_do_not_break_the_model() -> None:
    state = VehicleState(ORIGIN)
    state.handle(from_(M.MAVLink_attitude_quaternion_message(1, math.nan, 0, 0, 0, 0, 0, 0)))
    state.handle(from_(M.MAVLink_named_value_float_message(1, b"err_x", math.inf),
                       component=191))
    state.handle(from_(M.MAVLink_debug_vect_message(b"obj2", 1, math.nan, 0, 0),
                       component=191))
    view = state.snapshot()
    assert view.q_wxyz is None and view.error_rows == 0 and view.detections == ()


@pytest.mark.parametrize(("autopilot", "base", "custom", "name"), [
    (12, 1, (4 << 16) | (3 << 24), "AUTO.LOITER"), (12, 1, (4 << 16) | (6 << 24), "AUTO.LAND"),
    (12, 1, (4 << 16) | (5 << 24), "AUTO.RTL"), (12, 129, 6 << 16, "OFFBOARD"),
    (3, 1, 9, "LAND"), (3, 1, 4, "GUIDED"),
])
def test_mode_names(autopilot: int, base: int, custom: int, name: str) -> None:
    assert mode_name(autopilot, base, custom) == name


@pytest.mark.parametrize(("url", "device", "kind"), [
    ("udpin://127.0.0.1:14550", "udpin:127.0.0.1:14550", "udpin"),
    ("udp://127.0.0.1:14650", "udpin:127.0.0.1:14650", "udpin"),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcp"),
    ("udpout://10.0.0.2:14550", "udpout:10.0.0.2:14550", "udpout"),
    ("serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0", "serial"),
])
def test_connection_urls(url: str, device: str, kind: str) -> None:
    endpoint = parse_url(url)
    assert (endpoint.device, endpoint.kind) == (device, kind)


@pytest.mark.parametrize("url", ["http://x", "tcp://host", "udpin://:99999", "serial:"])
def test_bad_connection_urls(url: str) -> None:
    with pytest.raises(ValueError, match="connection"):
        parse_url(url)


# --- protocol clients against scripted answers ------------------------------------------


def test_mission_upload_answers_each_request_and_reports_the_ack() -> None:
    sent: list = []
    client = MissionClient(lambda m: sent.append(m) or True)
    mission = load_mission(PLAN)
    assert client.upload(mission) and not client.upload(mission)  # one at a time
    assert sent[0].get_type() == "MISSION_COUNT" and sent[0].count == 6
    for seq in range(6):
        client.handle(from_(M.MAVLink_mission_request_int_message(255, 190, seq, 0)))
        assert sent[-1].get_type() == "MISSION_ITEM_INT" and sent[-1].seq == seq
    assert [tuple(sent[k + 1].x for k in range(6))] == [tuple(w.x for w in mission.to_wire())]
    client.handle(from_(M.MAVLink_mission_ack_message(255, 190, M.MAV_MISSION_ACCEPTED, 0)))
    status = client.status
    assert (status.state, status.result, status.fraction) == ("done", "MAV_MISSION_ACCEPTED",
                                                               1.0)


def test_mission_upload_reports_a_refusal_by_name_and_times_out() -> None:
    sent: list = []
    client = MissionClient(lambda m: sent.append(m) or True, timeout_s=0.0, retries=2)
    client.upload(load_mission(PLAN))
    client.handle(from_(M.MAVLink_mission_ack_message(255, 190, M.MAV_MISSION_INVALID_PARAM5_X,
                                                      0)))
    assert client.status.result == "MAV_MISSION_INVALID_PARAM5_X" == ack_name(
        M.MAV_MISSION_INVALID_PARAM5_X)
    sent.clear()
    client.upload(load_mission(PLAN))
    for _ in range(3):
        client.tick()
    assert client.status.result == "timeout"
    assert [m.get_type() for m in sent] == ["MISSION_COUNT"] * 3


def test_mission_download_builds_the_mission() -> None:
    mission = load_mission(PLAN)
    wire = mission.to_wire()
    sent: list = []
    client = MissionClient(lambda m: sent.append(m) or True)
    client.download()
    client.handle(from_(M.MAVLink_mission_count_message(255, 190, len(wire), 0)))
    while sent[-1].get_type() == "MISSION_REQUEST_INT":
        w = wire[sent[-1].seq]
        client.handle(from_(M.MAVLink_mission_item_int_message(255, 190, *w)))
    assert sent[-1].get_type() == "MISSION_ACK"
    status = client.status
    assert status.state == "done" and status.mission is not None
    back = mission_edit.for_file(status.mission)
    assert [it.frame for it in back.items] == [it.frame for it in mission.items]
    got = status.mission.to_wire()  # exact on the wire: degE7 integers, float32 altitudes
    assert [(w.seq, w.command, w.frame, w.x, w.y) for w in got] == \
        [(w.seq, w.command, w.frame, w.x, w.y) for w in wire]
    np.testing.assert_allclose([w.z for w in got], [w.z for w in wire], atol=1e-6)


def test_commands_wait_for_the_targets_ack_and_retry() -> None:
    sent: list = []
    client = CommandClient(lambda m: sent.append(m) or True, timeout_s=0.0, tries=3)
    client.send("Start inspection", M.MAV_CMD_MISSION_START, target=COMPANION)
    assert (sent[0].target_system, sent[0].target_component) == COMPANION
    client.handle(from_(M.MAVLink_command_ack_message(M.MAV_CMD_MISSION_START, 0, 0, 0, 255,
                                                      190)))  # from the autopilot: not it
    assert client.latest().state == "waiting"
    client.handle(from_(M.MAVLink_command_ack_message(M.MAV_CMD_MISSION_START,
                                                      M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190),
                        component=191))
    assert client.latest().text == "Start inspection: MAV_RESULT_ACCEPTED"
    client.send("Arm", M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=AUTOPILOT)
    for _ in range(3):
        client.tick()
    assert client.latest().text == "Arm: timeout"
    assert [m.confirmation for m in sent[1:]] == [0, 1, 2]
    assert Command.NAV_LAND == 21  # the mission vocabulary the GCS shows by name
