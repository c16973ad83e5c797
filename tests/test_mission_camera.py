"""Camera and gimbal commands carried out by both pilots (missions.camera_commands): the
SITL's AUTO.MISSION (in process and over MAVLink, CAMERA_IMAGE_CAPTURED with the file it
rendered) and the companion flying a corridor scan with its vision in lockstep."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from urllib.parse import urlparse

import cv2
import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from missions.camera_commands import (
    MISSION_IMAGE_INDEX0,
    CameraCapability,
    CameraScheduler,
    camera_findings,
)
from missions.corridor import (
    beside_the_line_mission,
    corridor_scan_from_conductor,
    regenerate_corridor,
)
from missions.frames import DEFAULT_ORIGIN as ORIGIN
from missions.mission import Frame, MissionItem
from missions.mission_io import check_mission, load_mission
from missions.world import load_world, world_path
from tests.mavlink_peer import gcs_peer
from tests.sitl_process import REPO

M = mavlink2
PEERS = Path(__file__).parent / "data" / "peer_missions"
WORLD = load_world(world_path("scenario2"))
HOME = tuple(WORLD.spawn.position_m)  # the pad top beside the line, (0.25, 0, 0.3)
TRIGGER_M = 0.5


def corridor_mission(*, shift_m: float = 0.0, extra: tuple[MissionItem, ...] = ()):
    """The Scenario 2 conductor's corridor (camera every 0.5 m), its line ``shift_m`` east
    of the conductor (a planning error the vision corrects); ``extra`` items after the
    first waypoint."""
    corridor = corridor_scan_from_conductor(
        WORLD, origin=ORIGIN, home_enu_m=HOME, clearance_m=0.9, start_distance_m=1.75,
        end_distance_m=3.25, trigger_distance_m=TRIGGER_M, spacing_m=1.0)
    if shift_m:
        line = [ORIGIN.enu_to_geodetic(np.array([1.2 + shift_m, y, 0.0]))[:2]
                for y in (0.0, 1.5)]
        corridor = regenerate_corridor(corridor, origin=ORIGIN, polyline=line)
    mission = beside_the_line_mission(corridor, world=WORLD, origin=ORIGIN, speed_m_s=0.2)
    if extra:
        items = list(mission.items)
        mission = mission.with_items([*items[:3], *extra, *items[3:]])
    return mission


def mount(pitch_deg: float, *, yaw_deg: float = 0.0, mode: float = 2.0) -> MissionItem:
    return MissionItem(command=205, frame=Frame.MISSION, param1=pitch_deg, param2=0.0,
                       param3=yaw_deg, param4=0.0, x=0.0, y=0.0, z=mode)


def check_spacing(positions: list[np.ndarray]) -> None:
    """Distance captures: the first at the trigger's start, then each at least the
    trigger distance (horizontally) from the one before, at most 2 cm further."""
    for a, b in itertools.pairwise(positions):
        d = math.hypot(*(b[:2] - a[:2]))
        assert TRIGGER_M - 1e-9 <= d < TRIGGER_M + 0.02


# --- the shared scheduler ------------------------------------------------------------------


def test_scheduler_carries_out_each_command() -> None:
    cam = CameraScheduler(CameraCapability(pitch_range_deg=(-90.0, 0.0)))
    here = np.zeros(3)
    shoot = MissionItem(command=203, frame=Frame.MISSION, x=1.0)
    assert [c.item_index for c in cam.command(4, shoot, 0.0, here)] == [4]
    assert cam.command(5, replace(shoot, x=0.0), 0.0, here) == []  # "ignore": no shot
    burst = MissionItem(command=2000, frame=Frame.MISSION, param2=2.0, param3=3.0)
    assert len(cam.command(6, burst, 10.0, here)) == 1  # the first at once
    taken = [c.time_s for t in np.arange(10.0, 20.0, 0.5) for c in cam.update(t, here)]
    assert taken == [12.0, 14.0]  # three in all, 2 s apart
    cam.command(7, MissionItem(command=206, frame=Frame.MISSION, param1=1.0), 20.0, here)
    moved = [c.pos_enu_m[1] for y in np.arange(0.0, 3.05, 0.1)
             for c in cam.update(21.0, np.array([0.0, y, 5.0]))]
    np.testing.assert_allclose(moved, [1.0, 2.0, 3.0], atol=1e-9)  # param3 0: none at once
    cam.command(8, MissionItem(command=206, frame=Frame.MISSION, param1=0.0), 22.0, here)
    assert cam.update(23.0, np.array([0.0, 9.0, 5.0])) == []  # stopped
    cam.command(9, mount(-45.0), 24.0, here)
    assert cam.pitch_deg == -45.0
    cam.command(10, mount(20.0), 24.0, here)
    assert cam.pitch_deg == 0.0  # clipped to the range
    assert [c.sequence for c in cam.command(11, shoot, 25.0, here)] == [cam.captures - 1]


def test_findings_list_what_a_camera_cannot_do() -> None:
    items = [MissionItem(command=203, frame=Frame.MISSION, x=1.0), mount(-30.0, yaw_deg=45.0),
             mount(-30.0, mode=0.0), MissionItem(command=531, frame=Frame.MISSION),
             MissionItem(command=1000, frame=Frame.MISSION, param1=-120.0, param2=math.nan)]
    moving = CameraCapability(pitch_range_deg=(-90.0, 0.0))
    assert [(f.index, f.reason.split(": ", 1)[1]) for f in camera_findings(items, moving)] == [
        (1, "yaw 45 deg not carried out (the camera has no yaw axis)"),
        (2, "mount mode 0 not carried out (only 2, MAVLINK_TARGETING: the camera stays where "
            "it is)"),
        (3, "SET_CAMERA_ZOOM: the camera has no zoom"),
        (4, "pitch -120 deg outside the camera's [-90, 0] deg: clipped")]
    blind = CameraCapability(captures=False, capture_reason="no stream")
    assert [f.reason for f in camera_findings(items[:1], blind)] == [
        "item 0 (DO_DIGICAM_CONTROL): no image is taken (no stream)"]


@pytest.mark.parametrize(("name", "fixed", "moving"), [
    # MAVSDK's digicam sample: DO_DIGICAM_CONTROL shoot 1, carried out by any camera
    ("mavsdk/qgroundcontrol_sample_with_digicam_control.plan", [], []),
    # QGC's SectionTest: DO_MOUNT_CONTROL pitch 0 (targeting): a fixed camera lists it
    ("qgroundcontrol/SectionTest.plan", ["DO_MOUNT_CONTROL"], []),
])
def test_peer_files_camera_items_checked(name: str, fixed: list[str],
                                         moving: list[str]) -> None:
    mission = load_mission(PEERS / name)
    for capability, expected in ((CameraCapability(), fixed),
                                 (CameraCapability(pitch_range_deg=(-90.0, 0.0)), moving)):
        skips = [f.reason for f in check_mission(mission, camera=capability)
                 if f.severity == "skip" and f.index is not None
                 and mission.items[f.index].command in (203, 205, 206, 2000, 1000)]
        assert [r.split("(")[1].split(")")[0] for r in skips] == expected


def test_companion_items_act_at_the_leg_before_them_and_wait_for_the_gimbal() -> None:
    from companion.mission_camera import GIMBAL_SETTLE_S, FlightCamera
    from companion.trajectory import Leg

    shoot = MissionItem(command=203, frame=Frame.MISSION, x=1.0)
    one = MissionItem(command=2000, frame=Frame.MISSION, param2=0.0, param3=1.0)
    wp = MissionItem(command=16, frame=Frame.GLOBAL_RELATIVE_ALT)
    items = [MissionItem(command=22, frame=Frame.GLOBAL_RELATIVE_ALT), mount(-45.0), one,
             wp, shoot]
    legs = [Leg((0.0, 0.0, 1.0), 0.2, label="item 0"), Leg((0.0, 2.0, 1.0), 0.2,
                                                           label="item 3")]
    camera = FlightCamera.for_mission(corridor_mission().with_items(items), legs,
                                      CameraCapability(pitch_range_deg=(-90.0, 0.0)))
    rest, moving = np.zeros(3), np.array([0.0, 0.2, 0.0])
    top, far = np.array([0.0, 0.0, 1.0]), np.array([0.0, 2.0, 1.0])
    assert camera.step(0.0, np.zeros(3), rest, np.zeros(3)) == []  # still on the ground
    assert camera.step(5.0, top, moving, top) == []  # passing the target is not reaching it
    assert camera.step(6.0, top, rest, top, gimbal_ready=False) == []
    assert camera.pitch_changes == [-45.0]  # asked of the autopilot; the image waits
    assert camera.step(7.0, top, rest, top, gimbal_ready=True) == []  # settling
    shots = camera.step(7.0 + GIMBAL_SETTLE_S, top, rest, top)
    assert [(c.item_index, c.sequence) for c in shots] == [(2, 0)]
    assert camera.step(9.0, far - 0.5, moving, far - 0.5) == []
    assert [c.item_index for c in camera.step(20.0, far, rest, far)] == [4]
    assert camera.step(21.0, far, rest, far) == []  # each item acts once


# --- the SITL's AUTO.MISSION ---------------------------------------------------------------


def fly_auto(mission, folder: Path):
    from sitl.autopilot import Autopilot, FlightMode
    from sitl.mission_camera import take_pending
    from sitl.params import ParamStore
    from sitl.render import Renderer

    ap = Autopilot(ParamStore(), origin=ORIGIN, spawn_enu_m=HOME,
                   ground_height_m=WORLD.ground_height_m)
    ap.camera.available = True
    ap.set_mission(list(mission.items))
    renderer = Renderer(WORLD)
    assert ap.set_mode(FlightMode.MISSION).ok and ap.arm().ok
    saved, pitches = [], []
    for _ in range(250 * 45):
        ap.tick()
        if ap.camera.pending:
            truth = ap.vehicle.truth()
            take_pending(ap.camera, renderer, folder, pos_enu_m=truth.pos_enu_m,
                         q_wxyz=truth.q_wxyz)
            pitches.append(renderer.tilt_rad)
        saved += list(ap.camera.saved_images)
        ap.camera.saved_images.clear()
        if not ap.armed:
            break
    assert not ap.armed
    return saved, pitches, ap


def test_sitl_auto_mission_captures_along_the_corridor(tmp_path: Path) -> None:
    saved, pitches, ap = fly_auto(corridor_mission(extra=(mount(-60.0),)), tmp_path)
    assert len(saved) >= math.ceil(1.5 / TRIGGER_M)  # QGC's CameraShots for this corridor
    positions = [s.capture.pos_enu_m for s in saved]
    # at the entry (the cascade accepts it 0.1 m early, settling after the slanted climb)
    np.testing.assert_allclose(positions[0], (1.2, 0.0, 1.5), atol=0.025)
    check_spacing(positions)
    assert all(abs(p[0] - 1.2) < 0.01 and 1.49 < p[2] < 1.51 for p in positions[1:])
    for s in saved:
        path = Path(urlparse(s.file_url).path)
        assert s.ok and path.stat().st_size > 1000 and cv2.imread(str(path)) is not None
        side = json.loads(path.with_suffix(".json").read_text())
        assert side["sequence"] == s.capture.sequence and side["pitch_deg"] == -60.0
    assert pitches[0] == pytest.approx(math.radians(30.0))  # 30 deg forward of straight down
    assert ap.camera.pitch_deg == -60.0


def test_sitl_lists_camera_items_it_cannot_do_at_upload() -> None:
    from sitl.autopilot import Autopilot
    from sitl.params import ParamStore

    ap = Autopilot(ParamStore(), origin=ORIGIN, spawn_enu_m=HOME)  # no renderer: no images
    roi = MissionItem(command=197, frame=Frame.MISSION)  # DO_SET_ROI_NONE: passed over
    ap.set_mission(list(corridor_mission(extra=(mount(-30.0, yaw_deg=90.0), roi)).items))
    assert [t.text for t in ap.texts] == ["Item 3 DO_MOUNT_CONTROL: not all done",
                                          "Item 4 DO_SET_ROI_NONE: passed over",
                                          "Item 5 DO_SET_CAM_TRIGG_DIST: not all done",
                                          "Item 7 DO_SET_CAM_TRIGG_DIST: not all done"]


@pytest.mark.integration
def test_sitl_auto_mission_announces_captures_over_mavlink(start_sitl, tmp_path) -> None:
    """The SITL process with its camera: the corridor flown in AUTO.MISSION, every capture
    announced with CAMERA_IMAGE_CAPTURED and saved where its file URL says; a gimbal
    COMMAND_LONG points the camera (and a yaw is refused: no yaw axis)."""
    sitl = start_sitl("--world", "scenario2", "--speedup", "3", "--captures", str(tmp_path))
    mission = corridor_mission()
    with gcs_peer(sitl.ports) as gcs:
        items = [M.MAVLink_mission_item_int_message(1, 1, *w) for w in mission.to_wire()]
        assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED
        ack = gcs.command(M.MAV_CMD_DO_MOUNT_CONTROL, -80.0, 0.0, 0.0, 0, 0, 0,
                          M.MAV_MOUNT_MODE_MAVLINK_TARGETING)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ack = gcs.command(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -90.0, 30.0)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        assert gcs.command(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -90.0).result == \
            M.MAV_RESULT_ACCEPTED
        since = gcs.mark()
        assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        shots = []
        for _ in range(3):
            index, entry = gcs.wait_entry("CAMERA_IMAGE_CAPTURED", since=since, timeout_s=60)
            shots.append(entry.msg)
            since = index + 1
    positions = []
    for k, msg in enumerate(shots):
        assert (msg.image_index, msg.capture_result) == (MISSION_IMAGE_INDEX0 + k, 1)
        path = Path(urlparse(msg.file_url).path)
        assert path.parent == tmp_path.resolve() and path.stat().st_size > 1000
        positions.append(ORIGIN.geodetic_to_enu(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3))
        assert msg.relative_alt == pytest.approx(1200, abs=15)  # 1.2 m above the pad
    np.testing.assert_allclose(positions[0], (1.2, 0.0, 1.5), atol=0.02)
    check_spacing(positions)


# --- the companion flying a corridor scan with its vision -----------------------------------


@pytest.mark.usefixtures("vision_compiled")
def test_companion_flies_a_corridor_scan_with_vision_and_captures(tmp_path: Path) -> None:
    """The corridor planned 8 cm east of the conductor, flown in lockstep by the companion:
    the vision pulls the reference onto the line, the object is detected, inspected and
    passed, the mission's camera items take their images, and it lands."""
    from lockstep.camera_perception import LockstepCamera, camera_perception
    from lockstep.runner import fly_finite_time
    from lockstep.scenes import scene_from_world

    camera = LockstepCamera(WORLD, tmp_path)
    result = fly_finite_time(corridor_mission(shift_m=0.08), scene_from_world(WORLD),
                             perception=camera_perception(WORLD), camera=camera,
                             max_time_s=90.0)
    assert result.completed, result.outcome
    texts = [text for _, text in result.events]
    assert sum(t.endswith(": APPROACH") for t in texts) == 1
    assert "State: RESUME past the object" in texts
    assert len(result.inspection.captures) == 4  # the protocol's four headings
    x, y, z = (result.column(f"true_{a}") for a in "xyz")
    phase = np.array([r["phase"] for r in result.rows])
    before = (phase == "inspect") & (z > 1.4) & (y > 0.3) & (y < 0.6)
    assert before.sum() > 20
    assert abs(float(np.mean(x[before])) - 1.2) < 0.03  # on the conductor, not at 1.28
    shots = result.captures
    assert len(shots) >= math.ceil(1.5 / TRIGGER_M) and result.camera_findings == []
    check_spacing([s.capture.pos_enu_m for s in shots])
    for s in shots:
        assert s.ok and Path(urlparse(s.file_url).path).stat().st_size > 1000


@pytest.mark.integration
def test_companion_over_mavlink_carries_out_camera_and_gimbal_items(
        start_sitl, tmp_path, vision_compiled) -> None:
    """The companion process flying OFFBOARD: the autopilot does not run the mission's
    items, so the companion does. A take-off, DO_MOUNT_CONTROL -60 deg (sent on to the
    SITL, which points its camera), IMAGE_START_CAPTURE (saved from the SITL's stream,
    announced), DO_SET_CAM_TRIGG_INTERVAL (listed before flight as not carried out)."""
    # 1.5x as the Scenario 2 end-to-end test: at 2x a 0.25 s stall of either process on a
    # loaded 2-core machine is a state 0.5 s "in the future", and the companion holds.
    sitl = start_sitl("--world", "scenario2", "--speedup", "1.5")
    lat, lon, _ = ORIGIN.enu_to_geodetic(np.array(HOME))
    items = [
        MissionItem(command=22, frame=Frame.GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=0.6),
        mount(-60.0),
        MissionItem(command=2000, frame=Frame.MISSION, param2=0.0, param3=1.0),
        MissionItem(command=214, frame=Frame.MISSION, param1=1000.0),
        MissionItem(command=21, frame=Frame.GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=0.0)]
    mission = corridor_mission().with_items(items)
    with gcs_peer(sitl.ports) as gcs:
        wire = [M.MAVLink_mission_item_int_message(1, 1, *w) for w in mission.to_wire()]
        assert gcs.upload_mission(wire) == M.MAV_MISSION_ACCEPTED
    proc = subprocess.run(
        [sys.executable, "-W", "ignore", "-m", "companion", "--connect",
         f"udpin://127.0.0.1:{sitl.ports.offboard_remote}", "--start", "--arm",
         "--camera", str(sitl.ports.camera), "--runs", str(tmp_path), "--run-id", "cam",
         "--timeout", "30"], cwd=REPO, capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = tmp_path / "cam"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["completed"], summary["outcome"]
    camera = summary["mission_camera"]
    assert (camera["captures"], camera["saved"], camera["errors"]) == (1, 1, 0)
    assert summary["items_not_done"] == camera["not_done"]
    assert camera["not_done"] == ["item 3 (DO_SET_CAM_TRIGG_INTERVAL): DO_SET_CAM_TRIGG_"
                                  "INTERVAL: not carried out (use IMAGE_START_CAPTURE's "
                                  "interval)"]
    side = json.loads((run / "captures" / "img0000_item2.json").read_text())
    assert side["pitch_deg"] == -60.0 and side["pos_enu_m"][2] == pytest.approx(0.9, abs=0.03)
    image = cv2.imread(str(run / "captures" / side["image"]))
    assert image is not None and image.shape == (240, 320, 3)
    sent, acked, announced = [], [], []
    tlog = mavutil.mavlink_connection(str(run / "flight.tlog"))
    while (msg := tlog.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_MOUNT_CONTROL:
            sent.append(msg.param1)
        elif kind == "COMMAND_ACK" and msg.command == M.MAV_CMD_DO_MOUNT_CONTROL:
            acked.append(msg.result)
        elif kind == "CAMERA_IMAGE_CAPTURED":
            announced.append(msg)
    assert sent == [-60.0] and acked == [M.MAV_RESULT_ACCEPTED]
    (shot,) = announced
    assert shot.file_url == "captures/img0000_item2.png" and shot.capture_result == 1
    assert shot.relative_alt == pytest.approx(600, abs=30)
