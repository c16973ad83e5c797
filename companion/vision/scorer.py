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
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.lines import paint_score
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


@dataclass(frozen=True)
class Scorer:
    """Logistic regression on standardised features, each first clipped to the range
    it was trained on (``lo``..``hi``): a measurement beyond anything seen in training
    (the contrast of pure noise) counts as the most extreme one seen, no more."""

    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    bias: float
    lo: np.ndarray
    hi: np.ndarray

    def probability(self, x: np.ndarray) -> np.ndarray:
        """P(wire) of each row of x (N, len(FEATURES)), or of one vector."""
        a = (np.clip(np.asarray(x, np.float64), self.lo, self.hi) - self.mean) / self.scale
        return 1.0 / (1.0 + np.exp(-(a @ self.weights + self.bias)))

    def to_json(self, **provenance: object) -> str:
        return json.dumps({"features": list(FEATURES), "mean": self.mean.tolist(),
                           "scale": self.scale.tolist(), "weights": self.weights.tolist(),
                           "bias": self.bias, "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                           **provenance}, indent=1) + "\n"


def load_scorer(path: Path = WEIGHTS_PATH) -> Scorer:
    """The scorer in path; ValueError naming the field if it does not fit FEATURES."""
    d = json.loads(Path(path).read_text())
    if d.get("features") != list(FEATURES):
        raise ValueError(f"{path}: features {d.get('features')!r} are not {list(FEATURES)!r}")
    arrays = {}
    for k in ("mean", "scale", "weights", "lo", "hi"):
        a = np.asarray(d.get(k), np.float64)
        if a.shape != (len(FEATURES),) or not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: {k} must be {len(FEATURES)} finite numbers")
        arrays[k] = a
    bias = d.get("bias")
    if not (isinstance(bias, int | float) and math.isfinite(bias)):
        raise ValueError(f"{path}: bias must be a finite number")
    if np.any(arrays["scale"] <= 0.0):
        raise ValueError(f"{path}: scale must be positive")
    if np.any(arrays["lo"] > arrays["hi"]):
        raise ValueError(f"{path}: lo must not exceed hi")
    return Scorer(mean=arrays["mean"], scale=arrays["scale"], weights=arrays["weights"],
                  bias=float(bias), lo=arrays["lo"], hi=arrays["hi"])


@functools.cache
def default_scorer() -> Scorer:
    return load_scorer()
