"""The peer mission files through MAVSDK itself (the native ``mavsdk`` binding).

MAVSDK's own importer (MissionRaw.import_qgroundcontrol_mission / _mission_planner_)
reads the files of tests/data/peer_missions; our readers' MISSION_ITEM_INT must equal
MAVSDK's field by field (x, y are degE7 integers, so coordinates agree to 1e-7 degree).
Then MAVSDK uploads MAVSDK's items to the SITL, whose mission server now accepts the
camera items as items it passes over, and downloads them back unchanged. MAVSDK refuses
a corridor scan (it imports only surveys): our items for it go up through MAVSDK instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw, MissionRawError  # noqa: E402

from missions.mission import Frame  # noqa: E402
from missions.mission_io import load_mission  # noqa: E402
from tests.sitl_process import SitlProcess, free_instance  # noqa: E402

pytestmark = pytest.mark.integration

DATA = Path(__file__).resolve().parent / "data" / "peer_missions"
#: MISSION_ITEM_INT carries our frames 0/3 as their _INT twins; MAVSDK keeps the file's.
INT_FRAME = {Frame.GLOBAL: Frame.GLOBAL_INT, Frame.GLOBAL_RELATIVE_ALT:
             Frame.GLOBAL_RELATIVE_ALT_INT, Frame.GLOBAL_TERRAIN_ALT: Frame.GLOBAL_TERRAIN_ALT_INT}
FIELDS = ("seq", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
          "x", "y", "z", "mission_type")


def fields(item: object) -> tuple:
    """Comparable fields: floats as float32 (MAVSDK's), NaN as a marker."""
    out = []
    for name in FIELDS:
        value = getattr(item, name)
        if isinstance(value, float):
            value = "NaN" if math.isnan(value) else float(np.float32(value))
        out.append(value)
    return tuple(out)


@pytest.fixture(scope="module")
def mission_raw() -> Iterator[MissionRaw]:
    """One SITL and one MAVSDK for the module: every test uploads a whole mission. The
    peers' files lie anywhere on Earth: the geofence (100 m around home by default) is
    off, as a GCS testing its mission protocol would have it."""
    sitl = SitlProcess(free_instance(), ["--speedup", "4", "--param", "GF_MAX_HOR_DIST=0",
                                         "--param", "GF_MAX_VER_DIST=0"]).start()
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        with Mavsdk(config) as sdk:
            url = f"udpin://127.0.0.1:{sitl.ports.offboard_remote}"
            assert sdk.add_any_connection(url) == ConnectionResult.SUCCESS
            drone = sdk.first_autopilot(30.0)
            assert drone is not None, "MAVSDK discovered no autopilot"
            yield MissionRaw(drone)
    finally:
        sitl.stop()


#: (file, whether the SITL accepts its upload): the two QGC test plans carry altitudes QGC
#: never calculated (null, NaN on the wire) and a terrain frame, which the SITL refuses;
#: Mission Planner's sample flies at 15 m AMSL (frame GLOBAL) under a home at 488 m:
#: refused as below the ground.
FILES = [("mavsdk/qgroundcontrol_sample_with_survey.plan", True),
         ("mavsdk/qgroundcontrol_sample_with_digicam_control.plan", True),
         ("mavsdk/mission_planner_sample.txt", False),
         ("qgroundcontrol/PX4SITL-PX4-MultiRotor.plan", False),
         ("qgroundcontrol/ArduPilotSITL-ArduCopter.plan", False)]


def test_our_items_equal_mavsdks_and_survive_an_upload(mission_raw: MissionRaw) -> None:
    for name, accepted in FILES:
        path = DATA / name
        if path.suffix == ".plan":
            theirs = mission_raw.import_qgroundcontrol_mission(str(path)).mission_items
        else:
            theirs = mission_raw.import_mission_planner_mission(str(path)).mission_items
        mission = load_mission(path)
        ours = mission.to_wire()
        assert [fields(w) for w in ours] == [fields(t) for t in theirs], name
        # frames: ours is the _INT twin of the file's (and MAVSDK's) frame
        assert [w.frame for w in ours] == [int(INT_FRAME.get(t.frame, t.frame))
                                           for t in theirs], name
        if name.endswith("digicam_control.plan"):
            assert theirs[0].x == ours[0].x == 1  # not 10000, not 1e7
        if not accepted:
            with pytest.raises(MissionRawError):
                mission_raw.upload_mission(theirs)
            continue
        mission_raw.upload_mission(theirs)  # raises MissionRawError unless accepted
        assert [fields(d) for d in mission_raw.download_mission()] == [
            fields(t) for t in theirs], name


@pytest.mark.parametrize(("name", "accepted"), [("constructed/corridor_scan.plan", True),
                                              ("qgroundcontrol/SectionTest.plan", False)])
def test_files_mavsdk_refuses_go_up_as_our_items(mission_raw: MissionRaw, name: str,
                                                 accepted: bool) -> None:
    # MAVSDK imports only surveys (not corridor scans) and only geofence version 2.
    # SectionTest lies near Seattle, 8000 km from this vehicle's home: refused (its
    # altitudes, seen from Zurich, are kilometres under the ground), as a real vehicle
    # should; the items still go out as ours.
    path = DATA / name
    with pytest.raises(MissionRawError, match="FAILED_TO_PARSE_QGC_PLAN"):
        mission_raw.import_qgroundcontrol_mission(str(path))
    ours = load_mission(path).to_wire()
    if not accepted:
        with pytest.raises(MissionRawError):
            mission_raw.upload_mission([MissionItem(*w) for w in ours])
        return
    mission_raw.upload_mission([MissionItem(*w) for w in ours])
    assert [fields(d) for d in mission_raw.download_mission()] == [fields(w) for w in ours]
