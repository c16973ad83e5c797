"""``python -m companion.vision.train_scorer DIR...``: train the line-integral scorer.

Trains ``scorer``'s logistic regression on the **tuning half** only
(``evaluate.split_half``) of folders of real photographs with presence labels
(``labels.csv``, as ``evaluate`` reads them), and writes its weights
(``companion/vision/line_scorer.json`` unless ``--out``):

1. Each image goes through ``detect`` (default parameters, objects off). Only the
   images where nothing but the line-integral search could find a line have its
   candidates measured (``detect(..., collect=...)``): the scorer never sees the others
   at run time either.
2. Every candidate is labelled with its image's label and a logistic regression (the
   features standardised, L2 penalty ``--l2``, full-batch gradient descent: no
   randomness) fitted; then, as a wire image holds a few wires among its clutter, only
   the ``--keep`` most probable candidates of each wire image stay positive (the rest
   of them dropped) and it is fitted again.
3. The operating point: an image is reported when its most probable candidate reaches
   the threshold; the lowest threshold whose own false alarms on the tuning half (line-
   free images the rest of the detector left line-free, reported through the scorer)
   stay within ``--false-alarm`` of its line-free images.
   The bias is shifted so that this threshold is a probability of
   ``VisionParams.min_confidence`` (the scorer's probability is a line's confidence).

The range of each feature over the training candidates is kept too: the scorer clips
to it (no extrapolation beyond what it was trained on). The held-out halves stay for
``evaluate --halves`` to report.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from companion.vision import train_judge
from companion.vision.evaluate import load_folder, split_half
from companion.vision.judge import WEIGHTS_PATH as JUDGE_WEIGHTS_PATH
from companion.vision.params import VisionParams
from companion.vision.pipeline import detect
from companion.vision.scorer import FEATURES, WEIGHTS_PATH, RadonMeasure, Scorer


def _fit(x: np.ndarray, y: np.ndarray, l2: float, iterations: int = 4000,
         step: float = 0.5) -> tuple[np.ndarray, float]:
    w = np.zeros(x.shape[1])
    b = 0.0
    n = max(len(y), 1)
    pos = max(float(y.sum()), 1.0)
    # Classes weighted equally (wire images' candidates are fewer or more by chance).
    cw = np.where(y > 0, 0.5 * n / pos, 0.5 * n / max(n - pos, 1.0))
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
        g = cw * (p - y)
        w -= step * (x.T @ g / n + l2 * w)
        b -= step * float(g.mean())
    return w, b


def collect(folders: list[Path], params: VisionParams) -> list[tuple[bool, bool,
                                                                     list[RadonMeasure]]]:
    """(has wire, reported without the scorer, measured candidates) of each tuning-half
    image."""
    out = []
    for folder in folders:
        samples = load_folder(folder)
        if any(s.mask_path is not None for s in samples):
            raise ValueError(f"{folder}: the scorer trains on presence labels (labels.csv)")
        for s in samples:
            if split_half(s) != "tuning":
                continue
            img = cv2.imread(str(s.path), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{s.path}: cannot read image")
            without = detect(img, replace(params, radon_candidates=False))
            measured: list[RadonMeasure] = []
            if not without.lines:
                detect(img, params, collect=measured)
            out.append((s.has_wire, bool(without.lines), measured))
    return out


def train(data: list[tuple[bool, bool, list[RadonMeasure]]], *, l2: float, keep: int,
          false_alarm: float, min_confidence: float) -> tuple[Scorer, dict]:
    rows = [(i, m.features) for i, (_, _, ms) in enumerate(data) for m in ms]
    if not rows:
        raise ValueError("no candidates to train on")
    img = np.array([i for i, _ in rows])
    x_raw = np.stack([f for _, f in rows])
    y_img = np.array([d[0] for d in data], bool)
    mean = x_raw.mean(axis=0)
    scale = x_raw.std(axis=0)
    scale[scale < 1e-6] = 1.0
    x = (x_raw - mean) / scale
    y = y_img[img].astype(np.float64)
    w, b = _fit(x, y, l2)
    # Only the most probable candidates of a wire image stay positive.
    p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
    use = np.ones(len(y), bool)
    for i in np.flatnonzero(y_img):
        idx = np.flatnonzero(img == i)
        use[idx[np.argsort(-p[idx])[keep:]]] = False
    w, b = _fit(x[use], y[use], l2)
    p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
    best = np.zeros(len(data))
    np.maximum.at(best, img, p)
    neg = [i for i, d in enumerate(data) if not d[0]]
    already = sum(1 for i in neg if data[i][1])
    # The scorer's own false alarms (images the rest of the detector leaves line-free).
    allowed = math.floor(false_alarm * len(neg) + 1e-9)
    cand = sorted((best[i] for i in neg if not data[i][1]), reverse=True)
    # The lowest threshold above all but `allowed` of the line-free images' best.
    thr = cand[allowed] + 1e-6 if 0 <= allowed < len(cand) else (
        1.0 - 1e-6 if allowed < 0 else 0.5)
    thr = min(max(thr, 1e-6), 1.0 - 1e-6)
    b += math.log(min_confidence / (1.0 - min_confidence)) - math.log(thr / (1.0 - thr))
    pos = [i for i, d in enumerate(data) if d[0]]
    found = sum(1 for i in pos if data[i][1] or best[i] >= thr)
    fa = already + sum(1 for i in neg if not data[i][1] and best[i] >= thr)
    info = {"trained_on": "tuning half", "images": len(data), "candidates": len(y),
            "tuning_recall": found / max(len(pos), 1),
            "tuning_false_alarm": fa / max(len(neg), 1), "l2": l2, "keep": keep,
            "false_alarm_target": false_alarm}
    return Scorer(FEATURES, mean=mean, scale=scale, weights=w, bias=float(b),
                  lo=x_raw.min(axis=0), hi=x_raw.max(axis=0)), info


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m companion.vision.train_scorer",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, metavar="DIR")
    parser.add_argument("--out", type=Path, default=None,
                        help="weights file (default: line_scorer.json, or line_judge.json "
                             "with --judge)")
    parser.add_argument("--l2", type=float, default=None,
                        help=f"L2 penalty (default 0.1; {train_judge.DEFAULT_L2} with --judge)")
    parser.add_argument("--keep", type=int, default=2)
    parser.add_argument("--false-alarm", type=float, default=0.0,
                        help="false-alarm target of the operating point")
    parser.add_argument("--veto", type=float, default=train_judge.DEFAULT_VETO,
                        help="--judge: the judge's probability that is min_confidence")
    parser.add_argument("--judge", action="store_true",
                        help="train the candidate judge (``judge``) instead: "
                             "see companion/vision/train_judge.py")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    if args.judge:
        return train_judge.run(args.folders, out=args.out or JUDGE_WEIGHTS_PATH,
                               l2=train_judge.DEFAULT_L2 if args.l2 is None else args.l2,
                               veto=args.veto, keep=args.keep)
    params = VisionParams(objects=False, judge=False)
    try:
        data = collect(args.folders, params)
        scorer, info = train(data, l2=0.1 if args.l2 is None else args.l2, keep=args.keep,
                             false_alarm=args.false_alarm,
                             min_confidence=params.min_confidence)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    info["folders"] = [f.name for f in args.folders]
    out = args.out or WEIGHTS_PATH
    out.write_text(scorer.to_json(**info))
    print(f"{out}: {info}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
