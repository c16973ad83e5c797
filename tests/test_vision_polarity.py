"""A conductor whose contrast changes sign along it: found whole, and tracked across.

A mid-grey conductor (bare aluminium in flat light, a weathered cable) is brighter than
dark ground and darker than light ground: where it crosses from concrete onto grass
its cross profile changes sign (``line_kernels.ridge_profiles``' mixed fits). Seen
before the change: one polarity over the whole chord, so a wire half over each ground
had half its stations "absent" and its median contrast nil: not found at acquisition,
and the tracker (which keeps a track's polarity) dropped it for ``lost_after`` frames
while the border swept across (10 of 31 frames here).

The frames are synthetic (QVGA, the ground two flat shades with sensor noise, the wire
anti-aliased 2.5 px wide): the case isolated from everything else a real frame holds.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from companion.vision import LineTracker, VisionParams, detect
from companion.vision.imageline import ImageLine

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
