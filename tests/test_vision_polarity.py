"""A conductor whose contrast changes sign along it: found, tracked and searched across.

A mid-grey conductor (bare aluminium in flat light, a weathered cable) is brighter than
dark ground and darker than light ground: where it crosses from concrete onto grass
its cross profile changes sign (``line_kernels.ridge_profiles``' mixed fits). Seen
before the change: one polarity over the whole chord, so a wire half over each ground
had half its stations "absent" and its median contrast nil: not found at acquisition,
and the tracker (which keeps a track's polarity) dropped it for ``lost_after`` frames
while the border swept across (10 of 31 frames here).

Where the wire crosses the border, the objects' test of whether the conductor is hidden
(``object_kernels.conductor_hidden``) saw its ridge vanish (its flanks straddle the
border) or turn to the other polarity: an object "on the line" at every crossing
(20-28 frames of each sweep below), which the debouncer confirms at the crossing's
fixed place: a hover for nothing.

The frames are synthetic (QVGA, the ground two flat shades with sensor noise, the wire
anti-aliased 2.5 px wide): the case isolated from everything else a real frame holds.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from companion.vision import LineTracker, VisionParams, detect
from companion.vision.imageline import ImageLine
from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import load_world, world_path
from sitl.render import Renderer

W, H = 320, 240
LIGHT, DARK, WIRE = 190.0, 70.0, 125.0
PARAMS = replace(VisionParams(), objects=False)


def _frame(border_x: float, angle_deg: float, *, seed: int = 0, wire: float = WIRE,
           wire_below: float | None = None) -> np.ndarray:
    """Light ground left of ``border_x``, dark right of it, a wire through the centre at
    ``angle_deg`` from the x axis (grey ``wire``; ``wire_below`` below the centre row)."""
    rng = np.random.default_rng(seed)
    g = np.where(np.arange(W)[None, :] < border_x, LIGHT, DARK) * np.ones((H, 1))
    g = cv2.GaussianBlur(g + rng.normal(0.0, 6.0, (H, W)), (0, 0), 0.8)
    yy, xx = np.mgrid[0:H, 0:W]
    a = math.radians(angle_deg)
    d = (xx - W / 2) * -math.sin(a) + (yy - H / 2) * math.cos(a)
    cover = np.clip(1.25 + 0.5 - np.abs(d), 0.0, 1.0)
    shade = np.where(yy < H / 2, wire, wire if wire_below is None else wire_below)
    g = g * (1.0 - cover) + shade * cover
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _off_px_and_angle_deg(line: ImageLine, angle_deg: float) -> tuple[float, float]:
    """The line's distance from the wire at the image centre, and its angle from it."""
    a = math.radians(angle_deg)
    mx, my = 0.5 * (line.x1 + line.x2), 0.5 * (line.y1 + line.y2)
    off = (mx - W / 2) * -math.sin(a) + (my - H / 2) * math.cos(a)
    turn = abs((line.angle_rad - a + math.pi / 2) % math.pi - math.pi / 2)
    return abs(off), math.degrees(turn)


def _chord_px(angle_deg: float) -> float:
    """The wire's length in the frame (it runs through the centre)."""
    a = math.radians(angle_deg)
    return min(W / abs(math.cos(a)), H / abs(math.sin(a)))


@pytest.mark.parametrize("angle_deg", [20.0, 70.0])
@pytest.mark.parametrize("split", [0.3, 0.5, 0.7])
def test_a_wire_across_a_ground_border_is_one_line_of_both_polarities(
        angle_deg: float, split: float) -> None:
    """``split``: the fraction of the wire over the light ground."""
    half_x = 0.5 * _chord_px(angle_deg) * math.cos(math.radians(angle_deg))
    det = detect(_frame(W / 2 + (2.0 * split - 1.0) * half_x, angle_deg), PARAMS)
    assert det.lines, "the wire should be found"
    best = det.lines[0]
    off, turn = _off_px_and_angle_deg(best.line, angle_deg)
    assert off < 1.0 and turn < 0.5
    assert best.coverage >= 0.9  # both grounds' stations, not one's
    assert 0.0 < best.fit.mixed <= 0.5
    assert best.shadow_score == 0.0  # brighter than the ground over part of it
    assert best.shows(1) and best.shows(-1)
    # The reported segment is the whole wire, not the part of one polarity.
    x1, y1, x2, y2 = best.segment
    assert math.hypot(x2 - x1, y2 - y1) >= 0.9 * _chord_px(angle_deg)


def test_without_the_polarity_change_the_split_wire_is_lost() -> None:
    """The same frame with mixed fits off (``profile_flip_min_stations`` 0): the case the
    change fixed, so that the test above can fail."""
    det = detect(_frame(0.5 * W, 20.0), replace(PARAMS, profile_flip_min_stations=0))
    assert not any(_off_px_and_angle_deg(d.line, 20.0)[0] < 1.0 and d.coverage >= 0.9
                   for d in det.lines)


def test_a_line_that_changes_shade_where_it_changes_sign_is_not_one_conductor() -> None:
    """A bright line on one ground running into a dark one on the other (a conductor
    onto a shadow or a painted edge): the core changes from 230 to 20 grey levels with
    the sign, so it is no conductor of one shade: each part is measured on its own."""
    img = _frame(0.5 * W, 20.0, wire=230.0, wire_below=20.0)
    det = detect(img, PARAMS)
    assert all(d.fit.mixed == 0.0 for d in det.candidates)


@pytest.mark.parametrize("angle_deg", [20.0, 70.0])
def test_the_tracker_follows_a_wire_while_the_ground_border_sweeps_across(
        angle_deg: float) -> None:
    tracker = LineTracker()
    polarities = []
    for i, border_x in enumerate(range(-20, W + 21, 12)):
        det = detect(_frame(border_x, angle_deg, seed=i), PARAMS, prior=tracker.prior,
                     prior_polarity=tracker.prior_polarity)
        track = tracker.update(det)
        assert track.status == "tracking", f"frame {i} (border at x = {border_x})"
        off, turn = _off_px_and_angle_deg(track.line, angle_deg)
        assert off < 1.5 and turn < 1.0, f"frame {i}: {off:.1f} px, {turn:.1f} deg"
        assert i == 0 or det.used_prior  # held by the prior, never re-acquired
        polarities.append(track.polarity)
    assert polarities[0] == 1 and polarities[-1] == -1  # dark ground first, then light


@pytest.mark.parametrize("angle_deg", [20.0, 45.0, 70.0])
def test_a_ground_border_crossing_the_wire_is_no_object_on_it(angle_deg: float) -> None:
    tracker = LineTracker()
    for i, border_x in enumerate(range(-20, W + 21, 12)):
        det = detect(_frame(border_x, angle_deg, seed=i), prior=tracker.prior,
                     prior_polarity=tracker.prior_polarity)
        tracker.update(det)
        assert det.objects_checked, f"frame {i}"
        # (A view cut by the image border never confirms an object on its own, the
        # debouncer wants a whole one: where the crossing leaves the view, one of these
        # 93 frames has such a view, its box at the image's top.)
        on_line = [o.centre_px for o in det.objects if o.on_line and not o.clipped]
        assert not on_line, f"frame {i} (border at x = {border_x}): objects at {on_line}"


# The ball on the minority ground at 20 deg: there the border crosses the objects' band
# obliquely and the minority ground, across the band and anomalous against each
# column's background, joins the ball: the wire's interruption spans the band (taken
# for a path across it, ``object_kernels.wire_interruptions``) and the colour blob is a
# region too big for an object. Open: a background model that follows a border.
_ON_MINORITY = pytest.mark.xfail(strict=True, reason="ball on the minority ground of an "
                                 "oblique border: joined to it, too wide for an object")
_OBJECT_CASES = [pytest.param(a, s, t, marks=_ON_MINORITY if (a, s, t) in {
    (20.0, 0.3, -0.5), (20.0, 0.7, 0.5)} else ())
    for a in (20.0, 45.0) for s in (0.3, 0.5, 0.7) for t in (-0.5, 0.5)]


@pytest.mark.parametrize(("angle_deg", "split", "along"), _OBJECT_CASES)
def test_an_object_on_a_wire_that_changes_sign_is_found_on_it(
        angle_deg: float, split: float, along: float) -> None:
    """An orange ball 20 px across on the wire, ``along`` the half chord from the centre
    (over either ground). Not at 70 deg: there the border crosses the objects' band
    nearly along it, each band column is half one ground and half the other, and the
    one-background-per-column model (``objects``) misses a ball on the minority ground
    (2 of these 6 cases; before the change 12 of 18 here were missed or misplaced)."""
    a = math.radians(angle_deg)
    half_x = 0.5 * _chord_px(angle_deg) * math.cos(a)
    img = _frame(W / 2 + (2.0 * split - 1.0) * half_x, angle_deg, seed=5)
    ox = W / 2 + along * half_x
    oy = H / 2 + (ox - W / 2) * math.tan(a)
    cv2.circle(img, (round(ox), round(oy)), 10, (40, 110, 230), -1)
    det = detect(img)
    assert det.lines and det.lines[0].fit.mixed > 0.0
    on_line = [o for o in det.objects if o.on_line]
    assert on_line
    assert min(math.hypot(o.centre_px[0] - ox, o.centre_px[1] - oy) for o in on_line) <= 8.0


@functools.cache
def _crossing_renderer(with_object: bool) -> Renderer:
    world = load_world(world_path("scenario2_crossing"))
    if not with_object:
        world = dataclasses.replace(world, objects=())
    return Renderer(world, CameraModel())


def _level_at(y_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The inspection pose over the line at y_m (1.5 m up, facing +y)."""
    return np.array([1.2, y_m, 1.5]), quat_from_euler(0.0, 0.0, math.pi / 2)


@pytest.mark.parametrize("y_m", [0.0, 0.2, 0.35, 0.5, 1.15, 1.5])
def test_paths_across_the_line_are_no_objects_on_it(y_m: float) -> None:
    """The rendered world with two paths across the line (``scenario2_crossing``, its
    object removed): where the bright conductor fades over a path, its interruption
    was an object on the line (at y = 0.2, 0.35, 0.5 and 1.15 m here); the anomaly
    through the wire spans the objects' band across, wider than any object."""
    for frame_id in range(3):
        fr = _crossing_renderer(False).render(*_level_at(y_m), frame_id=frame_id)
        det = detect(fr.image)
        assert det.lines and det.objects_checked
        assert not [o for o in det.objects if o.on_line], (frame_id, det.objects)


@pytest.mark.parametrize("y_m", [0.75, 0.9, 1.15])
def test_an_object_beside_a_path_across_the_line_is_found_on_it(y_m: float) -> None:
    """The world's 0.15 m branch on the conductor at y = 0.9, 0.1 m from the asphalt
    path's edge (y = 1.0): found on the line, where it is."""
    fr = _crossing_renderer(True).render(*_level_at(y_m), frame_id=0)
    (truth,) = fr.truth.objects
    assert truth.visible and truth.fully_in_image
    on_line = [o for o in detect(fr.image).objects if o.on_line]
    assert on_line
    x0, y0, x1, y1 = truth.silhouette_bbox_px
    assert any(x0 <= o.centre_px[0] <= x1 and y0 <= o.centre_px[1] <= y1 for o in on_line)
