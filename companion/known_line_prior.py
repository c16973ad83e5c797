"""Which line in the first frame is the conductor: the surveyed line as a prior.

At acquisition the vision ranks the lines of one image by their own evidence, and in a
dim street a solid road marking 0.3 m beside the conductor can outrank it (lockstep,
street world: marking 0.83, conductor 0.74); the tracker then starts on the marking and
the vehicle is steered along it. The operator knows where the line is (``--world``,
``clearance.KnownLine``) and how wrong the estimate may be (``--estimate``), so each line
the image shows implies a conductor position (``vision.line_geometry`` at the surveyed
height), and that position has a likelihood given the known line: a Gaussian in its
horizontal distance from the nearest surveyed conductor, of standard deviation
``acquisition_sigma_m`` (the declared estimate's horizontal error and the survey's, in
quadrature), mixed with a flat part (``SURVEY_OUTLIER_PROB``: the survey or the estimate
may be wrong by more than that): beyond about 2.5 sigma every line is alike to the
prior and the image alone orders them. The distance is the RMS over the implied
segment's start, the point nearest the vehicle and its end, so a line crossing the
conductor under the camera (a perpendicular marking) is far from it too.

It only re-orders (``vision.detect``'s ``log_prior``): no line is dropped and no
confidence changed, and a conductor several sigma from the survey is ranked among the
other far lines by the image, so a wrong world file costs the prior's help, not the
line. What it cannot do: where the estimate is off by more than its
declared error, a marking nearer the expected position wins, as the clearance rule's
coverage is exceeded then too.
"""

from __future__ import annotations

import math

import numpy as np

from companion.clearance import KnownLine
from companion.estimates import ESTIMATE_POSITION_ERROR_STD_M
from companion.vision import DetectedLine, line_geometry
from companion.vision.pipeline import LogPrior
from missions.camera import CameraModel
from missions.collision import point_segment_distances_m

#: How far (m, 1 sigma, horizontal) a surveyed conductor may be from where the world file
#: puts it: a survey of the line to a decimetre (its sag, its pylons' positions). The floor
#: of the prior's width with a perfect estimate (mocap, the lockstep's built-in campaign).
KNOWN_LINE_SURVEY_STD_M = 0.10
#: The prior's flat part: the probability that the conductor is not where the survey and
#: the declared estimate put it (a wrong world file, an estimate off by more than it
#: declares). 0.05: a line 2.5 sigma off or further weighs about as little as any other.
SURVEY_OUTLIER_PROB = 0.05


def acquisition_sigma_m(estimate: str | None) -> float:
    """The prior's standard deviation (m) for a declared kind of estimate (None: the
    survey's alone): the estimate's larger horizontal error and the survey's."""
    if estimate is None:
        return KNOWN_LINE_SURVEY_STD_M
    if estimate not in ESTIMATE_POSITION_ERROR_STD_M:
        raise ValueError(f"estimate must be one of {', '.join(ESTIMATE_POSITION_ERROR_STD_M)}"
                         f", got {estimate!r}")
    horizontal = max(ESTIMATE_POSITION_ERROR_STD_M[estimate][:2])
    return math.hypot(horizontal, KNOWN_LINE_SURVEY_STD_M)


def implied_distance_m(points_enu_m: np.ndarray, line: KnownLine) -> float:
    """RMS horizontal distance (m) of points (n, 3) from the nearest surveyed conductor's
    axis (inf without conductors)."""
    if line.empty:
        return math.inf
    flat = np.array([1.0, 1.0, 0.0])
    d = point_segment_distances_m(np.asarray(points_enu_m, float) * flat,
                                  line.starts * flat, line.ends * flat)
    nearest = d[:, int(np.argmin(d.sum(axis=0)))]  # one conductor for all the points
    return float(np.sqrt(np.mean(nearest**2)))


def known_line_log_prior(line: KnownLine, sigma_m: float, camera: CameraModel,
                         pos_enu_m: np.ndarray, q_wxyz: np.ndarray, *,
                         line_height_m: float) -> LogPrior:
    """``detect``'s ``log_prior`` for one frame seen from the estimated pose: log((1 - e)
    exp(-0.5 (d / sigma)^2) + e), e = ``SURVEY_OUTLIER_PROB``, for a line implying a
    conductor at RMS distance d from the surveyed one; log(e) for a line that implies
    none (not on the conductor's plane)."""
    if not (math.isfinite(sigma_m) and sigma_m > 0.0):
        raise ValueError(f"sigma_m must be positive, got {sigma_m}")

    def log_prior(d: DetectedLine) -> float:
        est = line_geometry(d.line, camera, pos_enu_m, q_wxyz, line_height_m=line_height_m)
        e = SURVEY_OUTLIER_PROB
        if est is None:
            return math.log(e)
        points = np.array([est.start_enu, est.closest_point_enu, est.end_enu])
        z = implied_distance_m(points, line) / sigma_m
        return math.log((1.0 - e) * math.exp(-0.5 * z * z) + e)

    return log_prior
