"""The tracked conductor against its own shadow (issue 15: objects ON the conductor judged
"off the line").

Scenario 2's conductor (light grey, 0.6 m up) casts a dark shadow 0.3 m east of it on
the ground. Seen from the sun's side the two pass through each other in the image (the
camera about 0.45 m west of the line at 1.5 m); a track lagging the conductor then lay
on the shadow, the prior's fit measured the shadow alone (no caster beside it to be
judged against) and the tracker followed it: the object on the conductor was "off the
line". Real renders, the real detector and tracker; the flight is a seed of the outdoor
campaign (GPS-grade estimate) that failed so.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.inspection import InspectionConfig
from companion.perception import PerceptionConfig, PerceptionPipeline
from companion.vision import LineTracker, detect, line_geometry
from companion.vision.imageline import ImageLine
from lockstep.campaigns import flight as campaign_flight
from lockstep.campaigns.spec import load_campaign
from lockstep.runner import Link, fly_finite_time
from lockstep.scenes import scene_from_world
from missions.camera import CameraModel, project_points
from missions.frames import quat_from_euler
from missions.plan_file import parse_plan
from missions.world import conductor_points_enu, load_world, world_path
from sitl.render import Renderer

WORLD = load_world(world_path("scenario2"))
CAMERA = CameraModel()
NORTH = quat_from_euler(0.0, 0.0, math.radians(90.0))  # level, along the line
LINE_X_M = 1.2  # the conductor (x = 1.2, z = 0.6)
OUTDOOR = Path(__file__).resolve().parents[1] / "lockstep/campaigns/examples/scenario2-outdoor.toml"


def _shadow_line(pos: np.ndarray) -> ImageLine:
    """The conductor's shadow in the image, from the world's sun (as the renderer casts it)."""
    li = WORLD.lighting
    run = 1.0 / math.tan(li.sun_elevation_rad)
    away = np.array([-math.cos(li.sun_direction_rad), -math.sin(li.sun_direction_rad)]) * run
    pts = conductor_points_enu(WORLD.conductors[0], 64)
    ground = np.column_stack([pts[:, :2] + pts[:, 2:3] * away, np.zeros(len(pts))])
    px, _ = project_points(ground[[20, 30]], pos, NORTH, CAMERA)  # about y -0.1 .. 0.7
    line = ImageLine.from_points(tuple(px[0]), tuple(px[1]), CAMERA.width_px, CAMERA.height_px)
    assert line is not None
    return line


def _x_on_line_plane(line: ImageLine, pos: np.ndarray) -> float:
    g = line_geometry(line, CAMERA, pos, NORTH)
    assert g is not None
    return g.closest_point_enu[0]


@pytest.mark.parametrize("camera_x_m", [0.88, 1.2])
def test_a_prior_on_the_shadow_finds_the_conductor_of_the_tracked_polarity(
        camera_x_m: float) -> None:
    # 0.88: the shadow 12 px beside the conductor (where the flight lost it); 1.2: above.
    pos = np.array([camera_x_m, 0.3, 1.5])
    image = Renderer(WORLD, CAMERA).render(pos, NORTH, frame_id=0).image
    shadow = _shadow_line(pos)
    # The cause: measured alone, the shadow is a confident line.
    alone = detect(image, prior=shadow)
    assert alone.lines and alone.lines[0].polarity < 0
    assert abs(_x_on_line_plane(alone.lines[0].line, pos) - LINE_X_M) > 0.04
    # Told the track is bright, the detector looks around the prior and finds its caster.
    det = detect(image, prior=shadow, prior_polarity=+1)
    assert det.lines[0].polarity > 0
    assert _x_on_line_plane(det.lines[0].line, pos) == pytest.approx(LINE_X_M, abs=0.01)


def test_the_tracker_takes_no_line_of_the_other_polarity() -> None:
    pos = np.array([0.88, 0.3, 1.5])
    image = Renderer(WORLD, CAMERA).render(pos, NORTH, frame_id=0).image
    tracker = LineTracker()
    track = tracker.update(detect(image))
    assert track.status == "tracking" and track.polarity > 0 and tracker.prior_polarity > 0
    conductor = track.line
    assert conductor is not None
    # Only the shadow this frame (as the prior's fit alone returned it), inside the gate.
    shadow = detect(image, prior=_shadow_line(pos))
    assert shadow.lines[0].polarity < 0
    for misses in range(1, 4):
        track = tracker.update(shadow)
        assert track.status == "coasting" and track.misses == misses
        assert track.line == conductor
    # A track of the other polarity may start once this one is lost (a conductor whose
    # contrast changed sign over other ground is found again).
    dark = LineTracker()
    assert dark.update(shadow).polarity < 0


def test_objects_are_searched_only_along_a_line_of_the_tracked_polarity() -> None:
    pos = np.array([1.2, 0.9, 1.5])  # above the object
    image = Renderer(WORLD, CAMERA).render(pos, NORTH, frame_id=0).image
    det = detect(image)
    assert det.objects and det.objects[0].on_line and det.objects_checked
    same = detect(image, prior=det.lines[0].line, prior_polarity=+1)
    assert len(same.objects) == len(det.objects) and same.objects[0].on_line
    assert np.allclose(same.objects[0].centre_px, det.objects[0].centre_px, atol=1.0)
    # A dark track: the bright conductor in view is not its line; nothing checked along it.
    other = detect(image, prior=det.lines[0].line, prior_polarity=-1)
    assert other.lines and all(d.polarity > 0 for d in other.lines)
    assert other.objects == () and not other.objects_checked


def test_a_track_older_than_max_gap_is_no_prior() -> None:
    pos = np.array([1.2, 0.3, 1.5])
    det = detect(Renderer(WORLD, CAMERA).render(pos, NORTH, frame_id=0).image)
    tracker = LineTracker()
    for k in range(3):
        tracker.update(det, time_s=10.0 + k / 30.0)
    assert tracker.track.hits == 3
    gap_s = tracker.params.max_gap_s
    assert tracker.prior_at(10.1)[0] is not None
    assert tracker.prior_at(10.1 + gap_s) == (None, 0)  # frames not looked at meanwhile
    track = tracker.update(det, time_s=10.1 + gap_s)
    assert track.status == "tracking" and track.hits == 1  # started over


def test_outdoor_scenario2_seed_5_tracks_the_conductor_and_inspects_its_object() -> None:
    # Lockstep, GPS-grade estimate (scenario2-outdoor seed 5): the estimate 0.4 m off
    # took the approach 0.45 m west of the line, where the shadow crossed the conductor;
    # before: "lost during approach", then the object three times "off the line", no
    # capture; and after RESUME (no frames while hovering) 9 frames on the old line.
    campaign = load_campaign(OUTDOOR)
    seed = 5
    inputs = campaign.inputs(seed)
    world = campaign_flight.build_world(campaign, seed, inputs)
    pipeline = PerceptionPipeline(PerceptionConfig(ground_z_m=0.0))
    renderer = Renderer(world, pipeline.config.camera)
    off_conductor: list[tuple[float, float]] = []  # (time, x of the tracked line)
    frame_ids = iter(range(10**6))  # the image noise's, as the campaign's camera numbers them

    def perceive(ap):
        truth = ap.vehicle.truth()
        frame = renderer.render(truth.pos_enu_m, truth.q_wxyz, frame_id=next(frame_ids),
                                time_s=ap.time_s, with_truth=False)
        result = pipeline.process(frame.image, ap.time_s, ap.est.pos_enu_m, ap.est.q_wxyz)
        if result.track.valid and result.track.line is not None:
            # Where the tracked image line is, seen from the TRUE pose.
            g = line_geometry(result.track.line, pipeline.config.camera, truth.pos_enu_m,
                              truth.q_wxyz)
            if g is not None and abs(g.closest_point_enu[0] - LINE_X_M) > 0.05:
                off_conductor.append((ap.time_s, g.closest_point_enu[0]))
        return result.perception

    link = Link.symmetric(float(inputs["link_delay_s"]), jitter_s=float(inputs["link_jitter_s"]),
                          loss=float(inputs["link_loss"]), seed=seed)
    result = fly_finite_time(parse_plan(campaign.plan_text, source="scenario2-outdoor"),
                             scene_from_world(world), params=campaign_flight.flight_params(
                                 campaign, seed, inputs),
                             perception=perceive, protocol=InspectionConfig(), max_time_s=42.0,
                             link=link)
    texts = [e.text for e in result.pilot_events if e.kind.value == "protocol"]
    assert not [t for t in texts if "off the line" in t or "lost during" in t], texts
    assert "State: INSPECT at the hover point" in texts
    assert "State: RESUME past the object" in texts
    assert texts.index("State: RESUME past the object") < len(texts) - 1  # frames after it
    assert not off_conductor, off_conductor[:5]
