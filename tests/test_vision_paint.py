"""The painted-band test (``companion.vision.paint``): a road marking is a resolved
plateau, a wire an unresolved peak; yellow paint is yellower than the asphalt beside it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import detect
from companion.vision.imageline import ImageLine
from companion.vision.paint import marking_score, plateau_ratios, yellow_score
from companion.vision.params import VisionParams

W, H = 960, 540
#: A real wire-free crop of a TTPLA frame: parking stripes over blue-grey asphalt and a
#: wooden pole (tests/data/real_photos/ttpla_wirefree).
STRIPES_CROP = (Path(__file__).resolve().parent / "data" / "real_photos" / "ttpla_wirefree"
                / "images" / "04_3420_1280_1920_720.jpg")


def _along(lines: Sequence, a: tuple[float, float], b: tuple[float, float],
           shape: tuple[int, ...], angle_tol_rad: float, dist_px: float) -> list:
    """The lines (``DetectedLine``) along the one through a and b in an image of that
    shape: its direction within angle_tol_rad, both ends within dist_px of it."""
    ref = ImageLine.from_points(a, b, shape[1], shape[0])
    assert ref is not None
    return [ln for ln in lines if abs(ln.line.angle_rad - ref.angle_rad) < angle_tol_rad
            and max(abs(ref.signed_distance_px(ln.x1, ln.y1)),
                    abs(ref.signed_distance_px(ln.x2, ln.y2))) < dist_px]


def _asphalt(rng: np.random.Generator) -> np.ndarray:
    g = 70.0 + rng.normal(0.0, 3.0, (H, W))
    return cv2.GaussianBlur(g, (0, 0), 1.0)


def _band(img: np.ndarray, x0: float, width_px: float, level: float) -> None:
    """A vertical band [x0, x0 + width) of the given level, area-weighted at its edges,
    then the camera's blur (sigma 0.7 px)."""
    xs = np.arange(img.shape[1], dtype=np.float64)
    cover = np.clip(np.minimum(xs + 1.0, x0 + width_px) - np.maximum(xs, x0), 0.0, 1.0)
    img[:] = img * (1.0 - cover[None, :]) + level * cover[None, :]


def _blur(img: np.ndarray) -> np.ndarray:
    return np.clip(cv2.GaussianBlur(img, (0, 0), 0.7), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("width_px", "paint"), [(1.2, False), (2.0, False), (8.0, True),
                                                 (10.0, True)])
def test_a_marking_is_a_plateau_a_wire_a_peak(width_px: float, paint: bool) -> None:
    # Whatever the contrast: a thin wire of the marking's brightness is still a peak.
    rng = np.random.default_rng(11)
    img = _asphalt(rng)
    _band(img, 400.3, width_px, 240.0)
    grey = _blur(img).astype(np.float32)
    ratio, fwhm = plateau_ratios(grey, np.array([[400.3 + 0.5 * width_px, 10.0,
                                                  400.3 + 0.5 * width_px, 530.0]]),
                                 half_range_px=16.0)[0]
    score = marking_score(ratio, fwhm / W, VisionParams())
    assert (score == 1.0) if paint else (score == 0.0), (ratio, fwhm)
    # A band wider than marking_max_fwhm_frac of the width (a kerb, a path) is not tested.
    p = VisionParams()
    assert marking_score(ratio, 1.5 * p.marking_max_fwhm_frac, p) == 0.0


def test_yellow_paint_over_brown_asphalt_but_not_a_grey_wire() -> None:
    p = VisionParams()
    asphalt = (86.0, 64.0, 51.0)  # BGR: bluish asphalt in shade, saturated in HSV terms
    assert yellow_score((104.0, 144.0, 154.0), asphalt, p) == 1.0  # yellow paint blended
    assert yellow_score((160.0, 160.0, 165.0), asphalt, p) == 0.0  # grey metal
    assert yellow_score((40.0, 40.0, 42.0), asphalt, p) == 0.0  # black insulation
    assert yellow_score((np.nan, 0.0, 0.0), asphalt, p) == 0.0


def test_a_wire_beside_a_parallel_marking_is_reported_first() -> None:
    # A solid white edge line (8 px, far brighter) under the camera and a grey wire
    # (1.5 px) 170 px beside it, both vertical, over asphalt: the wire ranks first and
    # the marking is not reported; without the test the marking ranks first.
    rng = np.random.default_rng(12)
    img = _asphalt(rng)
    _band(img, 476.0, 8.0, 245.0)
    _band(img, 310.0, 1.5, 150.0)
    bgr = cv2.cvtColor(_blur(img), cv2.COLOR_GRAY2BGR)
    det = detect(bgr, VisionParams(objects=False))
    assert det.lines
    assert abs(0.5 * (det.lines[0].x1 + det.lines[0].x2) - 310.75) < 3.0
    assert all(abs(0.5 * (ln.x1 + ln.x2) - 480.0) > 8.0 for ln in det.lines)
    off = detect(bgr, VisionParams(objects=False, marking_penalty=0.0))
    assert abs(0.5 * (off.lines[0].x1 + off.lines[0].x2) - 480.0) < 4.0


@pytest.mark.parametrize("width", [200, 960])
def test_one_channel_images_are_measured_like_grey_ones(width: int) -> None:
    # (H, W, 1) as a camera driver may hand it, upscaled (200) or downscaled (960).
    rng = np.random.default_rng(13)
    img = _asphalt(rng)[:, :width].copy()
    _band(img, 0.4 * width, 1.5, 150.0)
    grey = _blur(img)
    a, b = detect(grey), detect(grey[:, :, None])
    assert a.lines and [ln.line for ln in a.lines] == [ln.line for ln in b.lines]


def test_a_parking_stripe_whose_blurred_edges_widen_its_fwhm_is_still_paint() -> None:
    # STRIPES_CROP: a white parking stripe over asphalt, crossing a wooden pole. Its FWHM
    # is over marking_max_fwhm_frac of the width (JPEG, downscaled: its edges roll off
    # over a few pixels) while the ridge core fitted as the line is under it: tested for
    # paint by its core, it is not reported; without the painted-band test it is.
    img = cv2.imread(str(STRIPES_CROP))

    def on_stripe(p: VisionParams) -> list:
        return _along(detect(img, p).lines, (547.0, 0.0), (201.0, 360.0), img.shape,
                      0.03, 6.0)

    p = VisionParams(objects=False)
    off = on_stripe(VisionParams(objects=False, marking_penalty=0.0))
    assert off and off[0].width_px / img.shape[1] < p.marking_max_fwhm_frac
    assert not on_stripe(p)


#: Ground patches a car park's cable crosses (BGR): asphalt, a concrete kerb, a lawn, a
#: paved path, asphalt in shade; 60 px each, across the frame.
_PATCHES_BGR = ((72.0, 70.0, 68.0), (175.0, 180.0, 182.0), (60.0, 125.0, 80.0),
                (150.0, 160.0, 170.0), (40.0, 38.0, 36.0))


@pytest.mark.parametrize("above", [True, False])
def test_a_white_band_over_changing_ground_is_no_marking(above: bool) -> None:
    # A white band 9 px wide (a plateau: paint-like at any range) down the frame, over
    # ground that changes every 60 px. One white all along (a cable above the car park)
    # it is reported; as much darker over dark ground as the ground is (paint on it,
    # seen through the same light) it is not. Without the surface test neither is.
    rng = np.random.default_rng(21)
    ground = np.zeros((H, W, 3))
    for i in range(H // 60):
        ground[i * 60:(i + 1) * 60] = _PATCHES_BGR[i % len(_PATCHES_BGR)]
    ground = cv2.GaussianBlur(ground + rng.normal(0.0, 3.0, ground.shape), (0, 0), 1.0)
    xs = np.arange(W, dtype=np.float64)
    cover = np.clip(np.minimum(xs + 1.0, 489.3) - np.maximum(xs, 480.3), 0.0, 1.0)
    core = 245.0 if above else 0.35 * ground + 150.0
    img = ground * (1.0 - cover[None, :, None]) + core * cover[None, :, None]
    bgr = np.clip(cv2.GaussianBlur(img, (0, 0), 0.7), 0, 255).astype(np.uint8)

    def on_band(p: VisionParams) -> bool:
        return any(abs(0.5 * (ln.x1 + ln.x2) - 484.8) < 6.0 for ln in detect(bgr, p).lines)

    assert on_band(VisionParams(objects=False)) == above
    # Spared by the surface test alone: with it off, the painted-band test takes it.
    off = VisionParams(objects=False, marking_cross_side_lo=1e3, marking_cross_side_hi=1e3)
    assert not on_band(off)
    for bad in ({"marking_cross_side_lo": 21.0}, {"marking_cross_ratio_hi": 2.0},
                {"marking_cross_side_lo": -1.0, "marking_cross_side_hi": -0.5}):
        with pytest.raises(ValueError, match="marking_cross"):
            VisionParams(**bad)


def test_a_parking_stripe_rejected_on_grey_is_not_taken_on_the_chroma_plane() -> None:
    # STRIPES_CROP: a white parking stripe over blue-grey asphalt, a plain bright ridge
    # on grey (judged paint there), is a dark line on the chroma plane (less saturated
    # than the asphalt), which the line-integral search used to report at 0.54. It is
    # grey's to judge.
    img = cv2.imread(str(STRIPES_CROP))
    chroma = [ln for ln in detect(img, VisionParams(objects=False)).candidates
              if ln.fit.plane == "chroma"]
    assert not _along(chroma, (629.0, 177.0), (494.0, 351.0), img.shape, 0.05, 8.0)
