"""The learned scorer of line-integral candidates (``radon``): is this faint line a wire?

A logistic regression over a few measurements of each candidate (``FEATURES``): its
line-integral evidence (``profiles.integral_evidence``), its vote excess and its
direction's anisotropy (``radon.radon_lines``), and the cross-profile fit's contrast,
noise, coverage, width, texture and paint. Trained by ``companion.vision.train_scorer``
(on the tuning half only of a set of real photographs with presence labels); the
weights, the standardisation and the training's provenance are in ``line_scorer.json``
beside this file. Pure numpy at run time, nothing downloaded.

Its probability is the candidate's confidence (where above the per-station one): the
training places the bias so that a probability of ``VisionParams.min_confidence`` is its
chosen operating point (a false-alarm rate on the training images).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.lines import paint_score
from companion.vision.logistic import LogisticModel, load_logistic
from companion.vision.params import VisionParams
from companion.vision.profiles import IntegralFit, ProfileFit, integral_evidence, measure_lines

WEIGHTS_PATH = Path(__file__).with_name("line_scorer.json")

FEATURES = ("log_t", "positive_frac", "log_z", "log_anisotropy", "log_snr", "coverage",
            "log_contrast", "log_noise", "width_rel", "texture", "paint", "polarity",
            "residual_rel", "chord_frac", "log_standing")


@dataclass(frozen=True)
class RadonMeasure:
    """One line-integral candidate measured (one polarity): its fit, its evidence and
    its feature vector."""

    fit: ProfileFit
    integral: IntegralFit
    z: float
    features: np.ndarray


def feature_vector(fit: ProfileFit, ev: IntegralFit, z: float, anisotropy: float,
                   standing: float, width: int, height: int,
                   params: VisionParams) -> np.ndarray:
    """The candidate's measurements in ``FEATURES`` order (sizes relative to the image;
    z, anisotropy and standing as ``radon.radon_lines``)."""
    sc = params.scale(width)
    x1, y1, x2, y2 = ev.segment
    return np.array([
        math.log(max(ev.t_stat, 1.0)), ev.positive_frac, math.log(max(z, 1.0)),
        math.log(min(max(anisotropy, 0.1), 100.0)), math.log(max(fit.snr, 0.1)), fit.coverage,
        math.log(max(fit.contrast, 0.5)), math.log(max(fit.noise, 0.5)),
        fit.width_px / max(sc, 1e-6) / params.profile_max_width_px,
        float(fit.texture >= params.texture_min_ridges), paint_score(fit),
        float(fit.polarity), fit.residual_px / max(sc, 1e-6),
        math.hypot(x2 - x1, y2 - y1) / max(math.hypot(width, height), 1.0),
        math.log(min(max(standing, 0.1), 100.0))])


def measure_radon(bgr: np.ndarray, lines: list[tuple[ImageLine, float, float, float]],
                  params: VisionParams, *, colour: bool = True) -> list[RadonMeasure]:
    """Fit, integral evidence and features of each (line, z, anisotropy, standing) of
    ``radon.radon_lines``, both polarities (the ones that could be measured)."""
    h, w = bgr.shape[:2]
    fits = measure_lines(bgr, [ln for ln, _, _, _ in lines], params, colour=colour,
                         both_polarities=True)
    pairs = [(f, lines[i // 2]) for i, f in enumerate(fits) if f is not None]
    evidence = integral_evidence(bgr, [f for f, _ in pairs], params)
    out = []
    for (fit, (_, z, an, st)), ev in zip(pairs, evidence, strict=True):
        if ev is not None:
            out.append(RadonMeasure(fit=fit, integral=ev, z=z, features=feature_vector(
                fit, ev, z, an, st, w, h, params)))
    return out


Scorer = LogisticModel  # (companion.vision.logistic)


def load_scorer(path: Path = WEIGHTS_PATH) -> LogisticModel:
    """The model in path; ValueError naming the field if it does not fit FEATURES."""
    return load_logistic(path, FEATURES)


@functools.cache
def default_scorer() -> LogisticModel:
    return load_scorer()
