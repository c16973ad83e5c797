"""Training of the candidate judge (``judge``): ``train_scorer --judge DIR...``.

Every image goes through ``detect`` at acquisition with the judge off (default
parameters, objects off); each final candidate (``FrameDetections.candidates``, with its
``judge_features``) is labelled:

- **mask folders** (TTPLA: ``cable_masks/``): a hit or a miss by ``evaluate``'s own metric
  (``evaluate.is_hit``); every image is used (there are nine: see the cross-validation);
- **presence folders** (``labels.csv``): only the **tuning half** (``evaluate.split_half``);
  the held-out halves stay for ``evaluate --halves``. A frame without a wire: every
  candidate a miss. A frame with one (no mask: which candidate is the wire is unknown):
  its ``--keep`` most probable candidates (by the judge fitted without them) positive,
  the rest left out, and the judge fitted again (multiple-instance labelling);
  wire-free crops of a masked set (``tools/make_wirefree_crops.py``, names
  ``<image>_<width>_<x>_<y>``) are grouped with their source image;
- **renderer frames**: a masks folder like any other, written by
  ``python tools/make_render_frames.py OUT`` (the renderer's frames with their known line
  geometry drawn as the mask): they keep the simulation's behaviour in the training set.

Masked images are grouped by the part of their name before ``__`` (a renderer world's
frames: ``<world>-<seed>__<frame>``), or by their whole name (a TTPLA image); crops of
a masked image of a folder given before (``tools/make_wire_crops.py``:
``<image>_<width>_<x>_<y>``) join its group, so that no fold is judged on a crop of an
image it was fitted on.

The model: a logistic regression on the standardised features (``judge.FEATURES``), L2
penalty ``--l2``, full-batch gradient descent (no randomness), each source weighted
alike (its candidates' weights summing to one: TTPLA's few real-wire candidates count as
much as the renderer's many), the two classes alike within it.

Cross-validation: nine folds grouped by source image: fold k holds the k-th TTPLA image
with every crop cut from it, and a ninth of the presence frames and of the renderer's
worlds (by the SHA-1 of their names). Each image is judged by the model fitted on the
other eight folds; the figures (``evaluate``'s: top-1, precision, recall, false alarm)
are printed for each source and kept in the weights file.

The operating point (``judge.combine``: the judge vetoes, a candidate's confidence the
smaller of its hand-written one and the judge's probability): the bias of the final
model (fitted on all the folds) is shifted so that a probability of ``--veto`` is one of
``VisionParams.min_confidence``. The cross-validated figures are printed (and kept in
the weights file) for the hand-written confidence alone and for a range of vetoes.

To train it again (after a change to the candidates, the hand-written confidence or the
line-integral scorer, which is retrained first: its probability is a feature), about two
minutes on one core::

    python tools/make_render_frames.py /tmp/judge/render
    python tools/make_wirefree_crops.py TTPLA_SAMPLES_DIR /tmp/judge/wirefree
    python -m companion.vision.train_scorer --judge tests/data/real_photos/ttpla \
        /tmp/judge/render /tmp/judge/wirefree YETGIN_GEREK_300_DIR

(TTPLA_SAMPLES_DIR: the 9 TTPLA samples at 3840x2160 with their cable masks;
YETGIN_GEREK_300_DIR: the 300 Yetgin-Gerek frames this repository's 100 come from.)
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from companion.vision.evaluate import (
    HIT_TOL_DIAG_FRAC,
    is_hit,
    load_folder,
    mask_distance,
    split_half,
)
from companion.vision.judge import FEATURES, Judge, combine
from companion.vision.params import VisionParams
from companion.vision.pipeline import detect

DEFAULT_L2 = 0.01
DEFAULT_VETO = 0.5
FOLDS = 9


@dataclass
class Example:
    """One image's candidates: features (N, F), hit labels (None: presence only), the
    distance of each from the image centre over the half diagonal, and its fold."""

    source: str
    name: str
    has_wire: bool
    x: np.ndarray
    hits: np.ndarray | None
    centre_dist: np.ndarray
    fold: int
    use: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def _fold_of(name: str) -> int:
    return hashlib.sha1(name.encode()).digest()[1] % FOLDS


def _example(img: np.ndarray, params: VisionParams, *, source: str, name: str,
             has_wire: bool, fold: int, dist: np.ndarray | None) -> Example:
    det = detect(img, params, judge_features=True)
    x = np.array(det.judge_features, np.float64).reshape(-1, len(FEATURES))
    h, w = img.shape[:2]
    half_diag = 0.5 * math.hypot(w, h)
    cd = np.array([abs(d.line.signed_distance_px(0.5 * (w - 1), 0.5 * (h - 1))) / half_diag
                   for d in det.candidates])
    hits = None
    if dist is not None:
        tol = HIT_TOL_DIAG_FRAC * math.hypot(w, h)
        hits = np.array([is_hit(d.fit.segment, dist, tol) for d in det.candidates], bool)
    elif not has_wire:
        hits = np.zeros(len(det.candidates), bool)
    return Example(source=source, name=name, has_wire=has_wire, x=x, hits=hits,
                   centre_dist=cd, fold=fold)


def collect_folders(folders: list[Path], params: VisionParams) -> list[Example]:
    """The examples of the masked images and of the tuning halves of presence folders."""
    out: list[Example] = []
    mask_folds: dict[str, int] = {}
    samples_of = [(f, load_folder(f)) for f in folders]
    # Masked images first: their folds are the ones the crops of them join.
    samples_of.sort(key=lambda fs: not any(s.mask_path is not None for s in fs[1]))
    for folder, samples in samples_of:
        masked = any(s.mask_path is not None for s in samples)
        # Crops of a masked image (``<image>_<width>_<x>_<y>``) belong to its group.
        crops = not masked and all("_".join(s.path.stem.split("_")[:-3]) in mask_folds
                                   for s in samples)
        for s in sorted(samples, key=lambda s: s.path.name):
            if not (masked or crops) and split_half(s) != "tuning":
                continue
            img = cv2.imread(str(s.path), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{s.path}: cannot read image")
            if masked:
                # (A crop of a masked image of a folder before, ``make_wire_crops``'s
                # ``<image>_<width>_<x>_<y>``, joins its image's group.)
                parent = "_".join(s.path.stem.split("_")[:-3])
                group = parent if parent in mask_folds else s.path.stem.split("__")[0]
                fold = mask_folds.setdefault(group, len(mask_folds) % FOLDS)
                dist = mask_distance(s, img.shape[:2]) if s.has_wire else None
                src = f"{folder.name} (masks)"
            else:
                parent = "_".join(s.path.stem.split("_")[:-3])
                fold = mask_folds.get(parent, _fold_of(s.path.name))
                dist = None
                src = f"{folder.name} ({'crops' if crops else 'tuning half'})"
            out.append(_example(img, params, source=src, name=s.path.name,
                                has_wire=s.has_wire, fold=fold, dist=dist))
    return out


def _standardise(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-6] = 1.0
    return mean, scale


def _fit(x: np.ndarray, y: np.ndarray, sw: np.ndarray, l2: float, iterations: int = 3000,
         step: float = 1.0) -> tuple[np.ndarray, float]:
    """Weighted logistic regression (sw sums to 1), L2 on the weights, gradient descent."""
    w = np.zeros(x.shape[1])
    b = 0.0
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
        g = sw * (p - y)
        w -= step * (x.T @ g + l2 * w)
        b -= step * float(g.sum())
    return w, b


def _weights(examples: list[Example], rows: list[tuple[int, int, float]]) -> np.ndarray:
    """Each source's rows sum to 1 (the classes alike within it), all sources alike."""
    sw = np.zeros(len(rows))
    srcs = sorted({examples[i].source for i, _, _ in rows})
    for src in srcs:
        for cls in (0.0, 1.0):
            idx = [k for k, (i, _, y) in enumerate(rows) if examples[i].source == src and y == cls]
            if idx:
                sw[idx] = 1.0 / len(idx)
    # Every source weighs alike, one with a single class (crops: all misses) too.
    for src in srcs:
        idx = [k for k, (i, _, _) in enumerate(rows) if examples[i].source == src]
        sw[idx] /= max(sw[idx].sum(), 1e-12)
    return sw / sw.sum()


def fit_judge(examples: list[Example], *, l2: float, keep: int) -> Judge:
    """The judge fitted on examples (module docstring), bias not yet placed."""
    labelled = [(i, j, float(e.hits[j])) for i, e in enumerate(examples) if e.hits is not None
                for j in range(len(e.x))]
    if not labelled:
        raise ValueError("no labelled candidates to train on")
    x_all = np.concatenate([e.x for e in examples if len(e.x)])
    mean, scale = _standardise(x_all)
    lo, hi = x_all.min(axis=0), x_all.max(axis=0)

    def matrix(rows: list[tuple[int, int, float]]) -> tuple[np.ndarray, np.ndarray]:
        x = np.stack([(np.clip(examples[i].x[j], lo, hi) - mean) / scale for i, j, _ in rows])
        return x, np.array([y for _, _, y in rows])

    x, y = matrix(labelled)
    w, b = _fit(x, y, _weights(examples, labelled), l2)
    # Presence-only wire frames: their most probable candidates are taken for the wire.
    mil = []
    for i, e in enumerate(examples):
        if e.hits is None and len(e.x):
            p = 1.0 / (1.0 + np.exp(-(((np.clip(e.x, lo, hi) - mean) / scale) @ w + b)))
            mil += [(i, int(j), 1.0) for j in np.argsort(-p)[:keep]]
    if mil:
        rows = labelled + mil
        x, y = matrix(rows)
        w, b = _fit(x, y, _weights(examples, rows), l2)
    return Judge(FEATURES, mean=mean, scale=scale, weights=w, bias=float(b), lo=lo, hi=hi)


def _logit(p: np.ndarray | float) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), 1e-9, 1.0 - 1e-9)
    return np.log(q / (1.0 - q))


def confidences(e: Example, p: np.ndarray, veto: float, params: VisionParams) -> np.ndarray:
    """The candidates' confidences as ``judge.combine`` gives them once the bias is
    placed so that a probability of veto is one of min_confidence."""
    if not len(p):
        return p
    shift = float(_logit(params.min_confidence) - _logit(veto))
    return combine(e.x, 1.0 / (1.0 + np.exp(-(_logit(p) + shift))))


def reported(e: Example, conf: np.ndarray, params: VisionParams) -> np.ndarray:
    """Indices of the lines the image reports, best first (as ``judge.judge_lines``
    ranks them)."""
    ok = np.flatnonzero(conf >= params.min_confidence)
    rank = (np.minimum(conf[ok], params.rank_confidence_cap)
            - params.centre_weight * e.centre_dist[ok])
    return ok[np.argsort(-rank, kind="stable")][: params.max_lines]


def figures(examples: list[Example], confs: list[np.ndarray],
            params: VisionParams) -> dict[str, dict[str, float | int | None]]:
    """``evaluate``'s figures per source for these confidences."""
    out: dict[str, dict] = {}
    for e, c in zip(examples, confs, strict=True):
        f = out.setdefault(e.source, {"images": 0, "masked": 0, "top1": 0, "lines": 0, "hits": 0,
                                      "pos": 0, "found": 0, "neg": 0, "fa": 0})
        r = reported(e, c, params) if len(c) else np.zeros(0, int)
        f["images"] += 1
        if e.has_wire and e.hits is not None:
            f["masked"] += 1
            f["top1"] += bool(len(r) and e.hits[r[0]])
            f["lines"] += len(r)
            f["hits"] += int(e.hits[r].sum()) if len(r) else 0
        if e.has_wire:
            f["pos"] += 1
            f["found"] += bool(len(r))
        else:
            f["neg"] += 1
            f["fa"] += bool(len(r))
    for f in out.values():
        f["top1_hit_rate"] = f["top1"] / f["masked"] if f["masked"] else None
        f["precision"] = f["hits"] / f["lines"] if f["lines"] else None
        f["presence_recall"] = f["found"] / f["pos"] if f["pos"] else None
        f["false_alarm_rate"] = f["fa"] / f["neg"] if f["neg"] else None
    return out


def cross_validate(examples: list[Example], *, l2: float, keep: int) -> list[np.ndarray]:
    """Each example's candidates' probabilities by the judge fitted without its fold."""
    probs: list[np.ndarray] = [np.zeros(0)] * len(examples)
    for k in range(FOLDS):
        train = [e for e in examples if e.fold != k]
        test = [i for i, e in enumerate(examples) if e.fold == k]
        if not test:
            continue
        j = fit_judge(train, l2=l2, keep=keep)
        for i in test:
            probs[i] = j.probability(examples[i].x) if len(examples[i].x) else np.zeros(0)
    return probs


_KEYS = ("top1_hit_rate", "precision", "presence_recall", "false_alarm_rate")


def _summary(figs: dict[str, dict]) -> dict[str, dict[str, float]]:
    return {src: {k: round(f[k], 4) for k in _KEYS if f[k] is not None}
            for src, f in figs.items()}


VETO_GRID = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


def run(folders: list[Path], *, out: Path, l2: float, veto: float, keep: int) -> int:
    params = VisionParams(objects=False, judge=False)
    t0 = time.perf_counter()
    try:
        examples = collect_folders(folders, params)
        t1 = time.perf_counter()
        probs = cross_validate(examples, l2=l2, keep=keep)
        hand = [e.x[:, 0] if len(e.x) else np.zeros(0) for e in examples]
        table = {"hand-written": _summary(figures(examples, hand, params))}
        for v in sorted({*VETO_GRID, veto}):
            table[f"veto {v:g}"] = _summary(figures(
                examples, [confidences(e, p, v, params) for e, p in zip(examples, probs,
                                                                        strict=True)], params))
        judge = fit_judge(examples, l2=l2, keep=keep)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    bias = judge.bias + float(_logit(params.min_confidence) - _logit(veto))
    judge = dataclasses.replace(judge, bias=bias)
    info = {"trained_on": [f.name for f in folders],
            "presence_folders": "tuning half only (crops of a masked image: all)",
            "candidates": int(sum(len(e.x) for e in examples)), "images": len(examples),
            "l2": l2, "keep": keep, "veto": veto,
            "cross_validated": table}
    out.write_text(judge.to_json(**info))
    print(f"{len(examples)} images, {info['candidates']} candidates, collected in "
          f"{t1 - t0:.0f} s")
    print(f"cross-validated ({FOLDS} folds by source image; top-1, precision, recall, "
          "false alarm):")
    for name, figs in table.items():
        print(f"  {name}:")
        for src, f in figs.items():
            print(f"    {src}: " + ", ".join(f"{k} {v:.2f}" for k, v in f.items()))
    print("weights (standardised features): "
          + ", ".join(f"{n} {w:+.2f}" for n, w in zip(FEATURES, judge.weights, strict=True)))
    print(f"wrote {out}")
    return 0
