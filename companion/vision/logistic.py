"""A logistic regression on standardised features, as the vision's learned scorers use it
(``scorer``: line-integral candidates; ``judge``: every candidate at acquisition).

Each feature is first clipped to the range it was trained on (``lo``..``hi``): a
measurement beyond anything seen in training (the contrast of pure noise) counts as the
most extreme one seen, no more. Weights travel as JSON naming their features, so a file
trained for other measurements is refused, never silently misread.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class LogisticModel:
    """P(wire) = sigmoid(((clip(x, lo, hi) - mean) / scale) . weights + bias)."""

    features: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    bias: float
    lo: np.ndarray
    hi: np.ndarray

    def probability(self, x: np.ndarray) -> np.ndarray:
        """P(wire) of each row of x (N, len(features)), or of one vector."""
        a = (np.clip(np.asarray(x, np.float64), self.lo, self.hi) - self.mean) / self.scale
        return 1.0 / (1.0 + np.exp(-(a @ self.weights + self.bias)))

    def to_json(self, **provenance: object) -> str:
        return json.dumps({"features": list(self.features), "mean": self.mean.tolist(),
                           "scale": self.scale.tolist(), "weights": self.weights.tolist(),
                           "bias": self.bias, "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                           **provenance}, indent=1) + "\n"


def load_logistic(path: Path, features: tuple[str, ...]) -> LogisticModel:
    """The model in path; ValueError naming the field if it does not fit ``features``."""
    d = json.loads(Path(path).read_text())
    if d.get("features") != list(features):
        raise ValueError(f"{path}: features {d.get('features')!r} are not {list(features)!r}")
    arrays = {}
    for k in ("mean", "scale", "weights", "lo", "hi"):
        a = np.asarray(d.get(k), np.float64)
        if a.shape != (len(features),) or not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: {k} must be {len(features)} finite numbers")
        arrays[k] = a
    bias = d.get("bias")
    if not (isinstance(bias, int | float) and math.isfinite(bias)):
        raise ValueError(f"{path}: bias must be a finite number")
    if np.any(arrays["scale"] <= 0.0):
        raise ValueError(f"{path}: scale must be positive")
    if np.any(arrays["lo"] > arrays["hi"]):
        raise ValueError(f"{path}: lo must not exceed hi")
    return LogisticModel(tuple(features), mean=arrays["mean"], scale=arrays["scale"],
                         weights=arrays["weights"], bias=float(bias), lo=arrays["lo"],
                         hi=arrays["hi"])
