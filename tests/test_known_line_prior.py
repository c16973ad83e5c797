"""The surveyed line ranks the lines at acquisition (``companion.known_line_prior``).

The street campaign (``python -m lockstep.campaign --world scenario2_urban``) missed three
objects in dim scenes: at acquisition (the vehicle 0.09 m west of the conductor, 1.4 m
up) the solid road marking 0.3 m west of the line outranked the conductor, the tracker
started on it and the object scan searched along it. The companion knows the line
(``--world``) and its estimate's error: the line whose implied conductor is where the
survey says comes first; no line is dropped. (Since the renderer draws conductors as
cylinders the painted-band test rejects that marking by itself: the two conductors of
``two_conductors`` are the lines to choose between here.)
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from companion.clearance import KnownLine
from companion.estimates import ESTIMATE_POSITION_ERROR_STD_M
from companion.inspection import InspectionConfig
from companion.known_line_prior import (
    KNOWN_LINE_SURVEY_STD_M,
    SURVEY_OUTLIER_PROB,
    acquisition_sigma_m,
    implied_distance_m,
    known_line_log_prior,
)
from companion.vision import detect, line_geometry
from lockstep.camera_perception import camera_perception
from lockstep.campaign import draw_specs, fly_spec, run_row
from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import resolve_world
from sitl.render import Renderer

LINE_X_M = 1.2  # the street world's conductor: along +y at x = 1.2 m, 0.6 m up
DIM_STREET_SEED = 2026049  # a street campaign flight that flew along the marking


def _line(x_m: float) -> KnownLine:
    return KnownLine(np.array([[x_m, -2.0, 0.6]]), np.array([[x_m, 3.0, 0.6]]), np.zeros(1))


@functools.cache
def _spec(seed: int):
    return next(s for s in draw_specs(50, 50, 2026, "scenario2_urban") if s.seed == seed)


def test_sigma_is_the_estimate_and_the_survey_in_quadrature() -> None:
    assert acquisition_sigma_m(None) == KNOWN_LINE_SURVEY_STD_M
    gps = max(ESTIMATE_POSITION_ERROR_STD_M["gps"][:2])
    assert acquisition_sigma_m("gps") == pytest.approx(math.hypot(gps, KNOWN_LINE_SURVEY_STD_M))
    assert acquisition_sigma_m("mocap") == pytest.approx(KNOWN_LINE_SURVEY_STD_M, rel=1e-3)
    with pytest.raises(ValueError, match="estimate must be one of"):
        acquisition_sigma_m("dead reckoning")


@pytest.mark.parametrize(("points", "expected_m"), [
    ([[1.4, 0.0, 0.6], [1.4, 1.0, 0.6]], 0.2),  # parallel, 0.2 m east
    ([[1.2, 0.0, 0.0], [1.2, 2.0, 5.0]], 0.0),  # on it, whatever the height
    ([[0.2, 0.5, 0.6], [1.2, 0.5, 0.6], [2.2, 0.5, 0.6]], math.sqrt(2 / 3)),  # across
])
def test_implied_distance_is_horizontal_rms(points: list, expected_m: float) -> None:
    assert implied_distance_m(np.array(points), _line(LINE_X_M)) == pytest.approx(expected_m)
    nothing = KnownLine(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    assert implied_distance_m(np.array(points), nothing) == math.inf


# Two conductors in view (the bundled two_conductors world: x = 1.2 and 1.6 m, 0.6 m up),
# seen from the inspection pose over the first: two lines a survey must choose between.
TWO_AT = (np.array([1.2, 0.45, 1.5]), quat_from_euler(0.0, 0.0, math.pi / 2))
TWO_X_M = (1.2, 1.6)


@functools.cache
def _two_conductors(width_px: int) -> tuple[CameraModel, np.ndarray]:
    camera = CameraModel(width_px=width_px, height_px=width_px * 3 // 4)
    return camera, Renderer(resolve_world("two_conductors"), camera).render(
        *TWO_AT, frame_id=0).image


def _lines_by_x(camera: CameraModel, known_x_m: float, *, image: np.ndarray,
                sigma_m: float = KNOWN_LINE_SURVEY_STD_M) -> tuple[list, list]:
    """((confidence, x of its implied conductor) of each line with the prior of a line
    surveyed at ``known_x_m``, the same without a prior)."""
    pos, q = TWO_AT
    prior = known_line_log_prior(_line(known_x_m), sigma_m, camera, pos, q,
                                 line_height_m=0.6)

    def xs(det) -> list:
        return [(round(d.confidence, 6), round(line_geometry(
            d.line, camera, pos, q, line_height_m=0.6).closest_point_enu[0], 3))
            for d in det.lines]
    return xs(detect(image, log_prior=prior)), xs(detect(image))


@pytest.mark.parametrize("width_px", [320, 1280])  # as given, and downscaled by detect
@pytest.mark.parametrize("surveyed_x_m", TWO_X_M)
def test_the_surveyed_conductor_is_acquired_first(width_px: int, surveyed_x_m: float) -> None:
    """Whichever of the two conductors the survey names comes first (the prior decides,
    whatever the image's own order); the same lines with the same confidences either
    way."""
    camera, image = _two_conductors(width_px)
    with_prior, alone = _lines_by_x(camera, surveyed_x_m, image=image)
    assert sorted(x for _, x in alone) == pytest.approx(TWO_X_M, abs=0.03)
    assert sorted(with_prior) == sorted(alone)
    assert with_prior[0][1] == pytest.approx(surveyed_x_m, abs=0.03)


def test_a_survey_far_from_every_line_leaves_the_image_its_order() -> None:
    """A survey 3 m (30 sigma) off: every line is alike to the prior (its flat part), so
    the image's own order stands, nothing dropped."""
    camera, image = _two_conductors(320)
    far, alone = _lines_by_x(camera, TWO_X_M[0] + 3.0, image=image)
    assert len(alone) == 2 and far == alone


def test_the_prior_is_a_gaussian_with_a_flat_part() -> None:
    camera, image = _two_conductors(320)
    pos, q = TWO_AT
    prior = known_line_log_prior(_line(LINE_X_M), 0.1, camera, pos, q, line_height_m=0.6)
    e = SURVEY_OUTLIER_PROB
    for d in detect(image).lines:
        est = line_geometry(d.line, camera, pos, q, line_height_m=0.6)
        dist = implied_distance_m(np.array([est.start_enu, est.closest_point_enu,
                                            est.end_enu]), _line(LINE_X_M))
        expected = math.log((1 - e) * math.exp(-0.5 * (dist / 0.1) ** 2) + e)
        assert prior(d) == pytest.approx(expected)
        assert math.log(e) <= prior(d) <= 0.0
    with pytest.raises(ValueError, match="sigma_m must be positive"):
        known_line_log_prior(_line(LINE_X_M), 0.0, camera, pos, q, line_height_m=0.6)


def test_the_dim_street_flight_inspects_its_object() -> None:
    """The campaign's flight of that seed, in lockstep with the companion's vision: the
    object is detected and inspected (it was flown along the marking before)."""
    spec = _spec(DIM_STREET_SEED)
    protocol = InspectionConfig()
    result, world = fly_spec(spec, camera_perception, protocol)
    row = run_row(spec, result, world, protocol)
    assert row["triggered"] and row["landed"], row
    assert row["hover_error_m"] < 0.05
