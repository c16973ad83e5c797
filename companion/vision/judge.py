"""The learned judge of line candidates at acquisition: is this candidate a wire?

Every candidate that reaches the final ranking of an acquisition frame (the Hough's,
the ridge search's and the line-integral search's alike, after ``lines.score_lines``)
is measured by a few physical quantities (``FEATURES``):

- ``hand_conf``: the hand-written confidence of ``lines.score_lines`` (ridge
  signal-to-noise, coverage, straightness, thinness, shadow, paint, edge rim,
  parallelism and width terms; for a line-integral candidate, ``scorer``'s probability);
- ``log_snr``, ``coverage``, ``width_rel`` (core width over the widest searched),
  ``residual_rel`` (straightness), ``log_contrast`` (grey levels): its cross profile;
- ``log_rim``: the edge rim (``lines.edge_rim``: how much its two sides differ, over its
  own contrast), ``paint``: its colour's saturation and yellowness over the ground's
  (``lines.paint_score``, ``paint.yellow_score``), ``texture``: ridges like it on both
  sides;
- (not its polarity nor the shadow test's score: a dark wire over grey pavement looks
  like a shadow, and the renderer's wires are bright and its shadows dark, so a judge
  that saw them would learn that dark lines are shadows; ``hand_conf`` holds the shadow
  test where a caster is in view);
- ``chord_frac``: its supported length over the image diagonal, ``companions``: how many
  other candidates run parallel to it at a distance (wires come in sets, a kerb or a
  road marking alone or in pairs), up to 3; ``radon``: 1 for a candidate only the
  line-integral search proposed (its ``hand_conf`` is ``scorer``'s probability);
- ``log_wiggle``: how far its centre strays from a parabola along it, measured on the
  frame as given (``lines.centre_wiggle_px``, in the camera's pixels, at most
  ``marking_width_px`` wide): a conductor is a catenary, straight to its pixel noise; a
  branch, a crack, a crop row or a field's edge wanders. The judge's strongest feature:
  cross-validated, it takes the wire-free crops' false alarms from 0.59 to 0.36 and the
  aircraft-video frames' recall from 0.80 to 0.85, TTPLA's figures unchanged.

A logistic regression on them (standardised, each clipped to its training range) gives
the probability that the candidate is a wire. It is a veto on the hand-written
confidence (``combine``): a candidate's confidence is the smaller of the two (the
training shifts the bias so that its veto threshold is a probability of
``VisionParams.min_confidence``), except a line-integral candidate's, already judged by
a learned model of its own (``scorer``). Not the judge's probability alone: judged by
cross-validation over the training images, alone it does no better than the hand-written
confidence, and costs presence recall on the aircraft-video frames (the figures are in
``line_judge.json``, written by ``python -m companion.vision.train_scorer --judge``).
Pure numpy at run time; tracked frames (a prior given) never use it
(``VisionParams.judge``: off, the hand-written confidence alone).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from companion.vision.imageline import angle_difference_rad
from companion.vision.lines import (
    DetectedLine,
    centre_wiggle_px,
    edge_rim,
    grey_f32,
    paint_score,
)
from companion.vision.logistic import LogisticModel, load_logistic
from companion.vision.paint import yellow_score
from companion.vision.params import VisionParams

WEIGHTS_PATH = Path(__file__).with_name("line_judge.json")

FEATURES = ("hand_conf", "log_snr", "coverage", "width_rel", "residual_rel", "log_contrast",
            "log_rim", "paint", "texture", "chord_frac", "companions", "radon", "log_wiggle")

#: ``log_wiggle``: log(this + the centre wiggle, at most _WIGGLE_MAX_PX).
_WIGGLE_FLOOR_PX = 0.05
_WIGGLE_MAX_PX = 20.0

#: Companions: parallel within this, and apart by more than this many widths (not the
#: same ridge's other edge) at the image centre's foot.
_COMPANION_TOL_DEG = 3.0
_COMPANION_MAX = 3


def features(bgr: np.ndarray, lines: list[DetectedLine] | tuple[DetectedLine, ...],
             params: VisionParams, *, radon: list[bool] | None = None,
             fine: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(len(lines), len(FEATURES)) measurements of the candidates of one processed image
    (``bgr``: the image the candidates were measured on; ``radon``: which of them the
    line-integral search proposed; ``fine``: the frame as given, in grey at most
    ``marking_width_px`` wide, and its size over bgr's, where bgr is a resized copy: the
    centre wiggle is measured there, in the camera's own pixels)."""
    n = len(lines)
    out = np.zeros((n, len(FEATURES)))
    if n == 0:
        return out
    h, w = bgr.shape[:2]
    sc = params.scale(w)
    grey = grey_f32(bgr)
    plane, k = fine if fine is not None else (grey, 1.0)
    plane = cv2.GaussianBlur(plane, (0, 0), 0.7)  # (JPEG blocks and sensor noise)
    diag = max(math.hypot(w, h), 1.0)
    cx, cy = 0.5 * (w - 1), 0.5 * (h - 1)
    tol = math.radians(_COMPANION_TOL_DEG)
    # Candidates that could be a wire at all count as companions (half the cut-off).
    strong = [d for d in lines if d.confidence >= 0.5 * params.min_confidence]
    for i, d in enumerate(lines):
        f = d.fit
        x1, y1, x2, y2 = f.segment
        companions = 0
        for o in strong:
            if o is d or abs(angle_difference_rad(o.line.angle_rad, d.line.angle_rad)) > tol:
                continue
            gap = abs(d.line.signed_distance_px(cx, cy) - o.line.signed_distance_px(cx, cy))
            if gap > 2.0 * max(d.width_px, o.width_px, 2.0 * sc):
                companions += 1
        paint = max(paint_score(f), yellow_score(f.core_bgr, f.flank_bgr, params))
        out[i] = (
            min(max(d.confidence, 0.0), 1.0), math.log(min(max(f.snr, 0.1), 1000.0)),
            f.coverage, f.width_px / max(sc, 1e-6) / params.profile_max_width_px,
            f.residual_px / max(sc, 1e-6), math.log(max(f.contrast, 0.5)),
            math.log1p(min(edge_rim(grey, f), 50.0)), paint,
            float(f.texture >= params.texture_min_ridges), math.hypot(x2 - x1, y2 - y1) / diag,
            float(min(companions, _COMPANION_MAX)),
            float(bool(radon and radon[i])),
            math.log(_WIGGLE_FLOOR_PX + min(centre_wiggle_px(plane, f, k), _WIGGLE_MAX_PX)))
    return out


Judge = LogisticModel  # (companion.vision.logistic)


def load_judge(path: Path = WEIGHTS_PATH) -> LogisticModel:
    """The model in path; ValueError naming the field if it does not fit FEATURES."""
    return load_logistic(path, FEATURES)


@functools.cache
def default_judge() -> LogisticModel:
    return load_judge()


def combine(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The confidence of candidates of features x and judge probabilities p: the smaller
    of their hand-written confidence and p, except a line-integral candidate's (its
    hand-written confidence is ``scorer``'s probability already)."""
    hand = x[:, FEATURES.index("hand_conf")]
    radon = x[:, FEATURES.index("radon")] > 0.5
    return np.where(radon, hand, np.minimum(hand, p))


def rank_key(d: DetectedLine, width: int, height: int, params: VisionParams) -> float:
    """``lines.score_lines``' ranking: the confidence (capped) minus the centre weight
    times the line's distance from the image centre over the half diagonal."""
    dist = abs(d.line.signed_distance_px(0.5 * (width - 1), 0.5 * (height - 1)))
    return (min(d.confidence, params.rank_confidence_cap)
            - params.centre_weight * dist / (0.5 * math.hypot(width, height)))


def judge_lines(bgr: np.ndarray, lines: list[DetectedLine], params: VisionParams,
                judge: Judge | None = None, *, radon: list[bool] | None = None,
                fine: tuple[np.ndarray, float] | None = None,
                ) -> tuple[list[DetectedLine], np.ndarray]:
    """The candidates with their confidence ``combine``d with the judge's probability,
    ranked again (best first), and their features in that order (``features``)."""
    x = features(bgr, lines, params, radon=radon, fine=fine)
    if not lines:
        return [], x
    p = combine(x, (judge or default_judge()).probability(x))
    h, w = bgr.shape[:2]
    judged = [replace(d, confidence=float(pi)) for d, pi in zip(lines, p.tolist(), strict=True)]
    judged = [replace(d, rank_score=rank_key(d, w, h, params)) for d in judged]
    order = sorted(range(len(judged)), key=lambda i: -judged[i].rank_score)
    return [judged[i] for i in order], x[order]
