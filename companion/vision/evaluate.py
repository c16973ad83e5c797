"""``python -m companion.vision.evaluate DIR...``: score the line detector on real images.

A folder is one of (detected from what it holds):

- **masks**: images in ``DIR/images/`` (or ``DIR``) and, for each, a wire mask
  ``DIR/cable_masks/<stem>.png`` (or ``DIR/masks/<stem>.png``): non-zero where a wire is,
  any size (it is resized to the image's with nearest-neighbour). An all-zero mask is an
  image without a wire.
- **presence labels**: ``DIR/labels.csv`` with columns ``file`` and ``has_power_line``
  (1/0); the images in ``DIR/images/`` (or ``DIR``).

The metric (tracker issue 11):

- A reported line is a segment (x1, y1)-(x2, y2) in image pixels. It is a **hit** when
  at least 80 % of the points sampled along it (one per pixel of its length, at least
  2) lie within ``0.0075 x the image diagonal`` of a wire pixel of the mask (Euclidean
  distance transform of the mask). Only masked images have hits.
- **top-1 hit rate**: among the images with a wire in their mask, the fraction whose
  most confident (first reported) line is a hit (no line reported counts as a miss).
- **any-hit rate**: among the same images, the fraction with at least one hit.
- **precision**: hits among all the lines reported on the masked images.
- **presence recall**: among the images with a wire (mask non-empty or label 1), the
  fraction with at least one line reported; **false-alarm rate**: among the images
  without one (empty mask or label 0), the fraction with at least one line reported.

Three detectors run side by side on the same images, each given the image as read:

- ``ours``: ``companion.vision.detect`` with its default parameters (objects off), its
  ``lines`` best first;
- ``naive``: the paper's pipeline: the image downscaled (INTER_AREA) to at most 640 px
  wide, grey, 5x5 Gaussian blur, Canny 50/150, ``cv2.HoughLinesP`` (1 px, 1 deg) with
  the threshold, minimum length and gap of the QVGA benchmark (60 votes, 80 px, 10 px)
  scaled by width / 320; segments longest first;
- ``lsd``: OpenCV's line segment detector (``cv2.createLineSegmentDetector()``,
  default refinement) on the same grey downscaled image, segments at least as long as
  the naive pipeline's minimum, longest first.

Tuning and held-out halves: ``--halves`` adds, for each folder, the figures of its two
halves: an image is in the **tuning** half when the first byte of the SHA-1 of its file
name is even, else in the **held-out** half (``split_half``). The detector's choices were
made on the tuning halves' figures (some overlays of held-out images were looked at
too): the gap between the halves shows how much of a figure is fitted to the images.

Options: ``--json`` (one JSON object with every figure), ``--overlay DIR`` (our lines
drawn on each masked image: green a hit, red a miss, the mask in blue), ``--methods``,
``--results-md FILE`` (write the tables as the "Real photographs" section of FILE,
replacing that section if there is one, and overlays of the best and hardest masked
images as ``docs/img/real_*.png`` beside it).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from companion.vision.params import VisionParams
from companion.vision.pipeline import detect

#: Hit tolerance as a fraction of the image diagonal, and fraction of points within it.
HIT_TOL_DIAG_FRAC = 0.0075
HIT_MIN_FRACTION = 0.8
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Width the baselines work at (larger images are downscaled to it).
BASELINE_MAX_WIDTH_PX = 640

Segment = tuple[float, float, float, float]


@dataclass(frozen=True)
class Sample:
    """One image to score: a mask (wire pixels) or only a presence label."""

    path: Path
    has_wire: bool
    mask_path: Path | None = None


def _images_in(folder: Path) -> list[Path]:
    d = folder / "images" if (folder / "images").is_dir() else folder
    return sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def load_folder(folder: Path) -> list[Sample]:
    """The samples of one folder (see the module docstring); ValueError if it has
    neither masks nor labels."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    labels = folder / "labels.csv"
    if labels.is_file():
        img_dir = folder / "images" if (folder / "images").is_dir() else folder
        out = []
        with labels.open(newline="") as f:
            for i, row in enumerate(csv.DictReader(f), start=2):
                try:
                    name, flag = row["file"], row["has_power_line"].strip()
                except (KeyError, AttributeError) as e:
                    raise ValueError(f"{labels}:{i}: needs columns file, has_power_line") from e
                if flag not in ("0", "1"):
                    raise ValueError(f"{labels}:{i}: has_power_line must be 0 or 1, got {flag!r}")
                out.append(Sample(path=img_dir / name, has_wire=flag == "1"))
        return out
    for mask_dir in (folder / "cable_masks", folder / "masks"):
        if mask_dir.is_dir():
            out = []
            for img in _images_in(folder):
                m = mask_dir / f"{img.stem}.png"
                if not m.is_file():
                    raise ValueError(f"{img}: no mask {m}")
                mask = cv2.imread(str(m), cv2.IMREAD_GRAYSCALE)
                if mask is None:
                    raise ValueError(f"{m}: cannot read mask")
                out.append(Sample(path=img, has_wire=bool(mask.any()), mask_path=m))
            return out
    raise ValueError(f"{folder}: no labels.csv and no cable_masks/ or masks/ folder")


HALVES = ("tuning", "held-out")


def split_half(sample: Sample) -> str:
    """"tuning" or "held-out": by the parity of the first byte of the SHA-1 of the
    image's file name (stable, independent of the folder and of the order)."""
    return HALVES[hashlib.sha1(sample.path.name.encode()).digest()[0] & 1]


def _working(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Grey image downscaled to at most BASELINE_MAX_WIDTH_PX wide, and the factor
    from it back to the image."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    w = grey.shape[1]
    if w <= BASELINE_MAX_WIDTH_PX:
        return grey, 1.0
    k = BASELINE_MAX_WIDTH_PX / w
    small = cv2.resize(grey, (BASELINE_MAX_WIDTH_PX, max(1, round(grey.shape[0] * k))),
                       interpolation=cv2.INTER_AREA)
    return small, w / BASELINE_MAX_WIDTH_PX


def _longest_first(segs: np.ndarray | None, back: float, min_len: float) -> list[Segment]:
    if segs is None:
        return []
    s = segs.reshape(-1, 4).astype(np.float64)
    length = np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1])
    keep = length >= min_len
    s, length = s[keep], length[keep]
    order = np.argsort(-length, kind="stable")
    # Work pixel centre i covers image pixels [k i, k i + k): centre k i + (k - 1) / 2.
    half = 0.5 * (back - 1.0)
    return [tuple(float(v) * back + half for v in s[i]) for i in order]  # type: ignore[misc]


def naive_lines(image: np.ndarray) -> list[Segment]:
    """The paper's pipeline (grey, blur, Canny, HoughLinesP), longest first."""
    grey, back = _working(image)
    s = grey.shape[1] / 320.0
    edges = cv2.Canny(cv2.GaussianBlur(grey, (5, 5), 0), 50, 150)
    segs = cv2.HoughLinesP(edges, 1, math.pi / 180, max(1, round(60 * s)),
                           minLineLength=80 * s, maxLineGap=10 * s)
    return _longest_first(segs, back, 0.0)


_LSD: list[cv2.LineSegmentDetector] = []


def lsd_lines(image: np.ndarray) -> list[Segment]:
    """OpenCV's LSD, segments at least the naive pipeline's minimum length, longest first."""
    if not _LSD:
        _LSD.append(cv2.createLineSegmentDetector())
    grey, back = _working(image)
    segs = _LSD[0].detect(grey)[0]
    return _longest_first(segs, back, 80.0 * grey.shape[1] / 320.0)


def ours_lines(image: np.ndarray, params: VisionParams | None = None) -> list[Segment]:
    """``detect``'s lines, best first, as the CLI's JSON reports them."""
    p = replace(params or VisionParams(), objects=False)
    return [(d["x1"], d["y1"], d["x2"], d["y2"]) for d in detect(image, p).to_dict()["lines"]]


METHODS: dict[str, Callable[[np.ndarray], list[Segment]]] = {
    "ours": ours_lines, "naive": naive_lines, "lsd": lsd_lines}


def is_hit(seg: Segment, dist_px: np.ndarray, tol_px: float) -> bool:
    """At least HIT_MIN_FRACTION of the points along seg within tol_px of a wire pixel
    (dist_px: distance transform of the mask, same size as the image)."""
    h, w = dist_px.shape
    x1, y1, x2, y2 = seg
    n = max(2, math.ceil(math.hypot(x2 - x1, y2 - y1)) + 1)
    t = np.linspace(0.0, 1.0, n)
    u = np.clip(np.rint(x1 + t * (x2 - x1)), 0, w - 1).astype(np.intp)
    v = np.clip(np.rint(y1 + t * (y2 - y1)), 0, h - 1).astype(np.intp)
    return float(np.mean(dist_px[v, u] <= tol_px)) >= HIT_MIN_FRACTION


@dataclass
class Score:
    """Counts of one method over a set of samples."""

    masked_wire: int = 0  # images with a non-empty mask
    top1_hits: int = 0
    any_hits: int = 0
    lines_on_masked: int = 0
    hits: int = 0
    positives: int = 0
    detected_positives: int = 0
    negatives: int = 0
    false_alarms: int = 0
    seconds: float = 0.0
    images: int = 0
    per_image: list[dict] = field(default_factory=list)

    @staticmethod
    def _rate(a: int, b: int) -> float | None:
        return a / b if b else None

    def figures(self) -> dict[str, float | int | None]:
        return {
            "top1_hit_rate": self._rate(self.top1_hits, self.masked_wire),
            "any_hit_rate": self._rate(self.any_hits, self.masked_wire),
            "precision": self._rate(self.hits, self.lines_on_masked),
            "presence_recall": self._rate(self.detected_positives, self.positives),
            "false_alarm_rate": self._rate(self.false_alarms, self.negatives),
            "lines_per_image": self._rate(self.lines_on_masked, self.masked_wire),
            "masked_images": self.masked_wire, "positives": self.positives,
            "negatives": self.negatives,
            "ms_per_image": 1000.0 * self.seconds / self.images if self.images else None,
        }


def mask_distance(sample: Sample, shape: tuple[int, int]) -> np.ndarray:
    mask = cv2.imread(str(sample.mask_path), cv2.IMREAD_GRAYSCALE)
    if mask.shape != shape:
        mask = cv2.resize(mask, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return cv2.distanceTransform(np.where(mask > 0, 0, 255).astype(np.uint8), cv2.DIST_L2,
                                 cv2.DIST_MASK_PRECISE)


def evaluate(samples: Sequence[Sample], methods: Sequence[str] = tuple(METHODS), *,
             params: VisionParams | None = None) -> dict[str, Score]:
    """Score each method on the samples (see the module docstring)."""
    scores = {m: Score() for m in methods}
    for sample in samples:
        image = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError(f"{sample.path}: cannot read image")
        h, w = image.shape[:2]
        dist = None
        if sample.mask_path is not None and sample.has_wire:
            dist = mask_distance(sample, (h, w))
        tol = HIT_TOL_DIAG_FRAC * math.hypot(w, h)
        for m in methods:
            sc = scores[m]
            t0 = time.perf_counter()
            segs = ours_lines(image, params) if m == "ours" else METHODS[m](image)
            sc.seconds += time.perf_counter() - t0
            sc.images += 1
            hits = [is_hit(s, dist, tol) for s in segs] if dist is not None else []
            if dist is not None:
                sc.masked_wire += 1
                sc.lines_on_masked += len(segs)
                sc.hits += sum(hits)
                sc.top1_hits += bool(hits and hits[0])
                sc.any_hits += any(hits)
            if sample.has_wire:
                sc.positives += 1
                sc.detected_positives += bool(segs)
            else:
                sc.negatives += 1
                sc.false_alarms += bool(segs)
            sc.per_image.append({"image": sample.path.name, "has_wire": sample.has_wire,
                                 "lines": [list(s) for s in segs], "hits": hits})
    return scores


def _fmt(v: float | int | None, pct: bool = True) -> str:
    if v is None:
        return "–"
    return f"{v:.2f}" if pct else f"{v:.1f}"


def table(name: str, scores: dict[str, Score]) -> str:
    """A Markdown table of the figures of each method."""
    rows = [f"{name}", "",
            "| detector | top-1 hit | any hit | precision | lines/image | presence recall "
            "| false alarm | ms/image |", "|---|---|---|---|---|---|---|---|"]
    for m, sc in scores.items():
        f = sc.figures()
        rows.append(f"| {m} | {_fmt(f['top1_hit_rate'])} | {_fmt(f['any_hit_rate'])} | "
                    f"{_fmt(f['precision'])} | {_fmt(f['lines_per_image'], False)} | "
                    f"{_fmt(f['presence_recall'])} | {_fmt(f['false_alarm_rate'])} | "
                    f"{_fmt(f['ms_per_image'], False)} |")
    return "\n".join(rows)


def draw_eval_overlay(image: np.ndarray, sample: Sample, record: dict) -> np.ndarray:
    """Our lines on the image (green hit, red miss, numbered by rank), mask in blue."""
    out = image.copy()
    if sample.mask_path is not None:
        mask = cv2.imread(str(sample.mask_path), cv2.IMREAD_GRAYSCALE)
        mask = cv2.resize(mask, (out.shape[1], out.shape[0]), interpolation=cv2.INTER_NEAREST)
        out[mask > 0] = (0.5 * out[mask > 0] + 0.5 * np.array([255, 80, 0])).astype(np.uint8)
    th = max(1, round(out.shape[1] / 400))
    hits = record["hits"] or [False] * len(record["lines"])
    for i, (seg, hit) in enumerate(zip(record["lines"], hits, strict=True), start=1):
        colour = (0, 220, 0) if hit else (0, 0, 255)
        p, q = (round(seg[0]), round(seg[1])), (round(seg[2]), round(seg[3]))
        cv2.line(out, p, q, colour, th, cv2.LINE_AA)
        cv2.putText(out, str(i), (int(0.5 * (p[0] + q[0])) + 2 * th, int(0.5 * (p[1] + q[1]))),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4 * th, colour, th, cv2.LINE_AA)
    return out


SECTION = "## Real photographs"
#: The folders docs/results.md's section scores (``tools/make_results.py`` runs them).
RESULTS_FOLDERS = ("tests/data/real_photos/ttpla", "tests/data/real_photos/ttpla_crops",
                   "tests/data/real_photos/yetgin_gerek", "tests/data/real_photos/ttpla_wirefree")


def write_results_section(md: Path, tables: list[str], overlays: list[str], *,
                          halves: bool = False) -> None:
    """Replace (or append) the "Real photographs" section of md; the rest is kept."""
    text = md.read_text() if md.is_file() else ""
    command = ("python -m companion.vision.evaluate " + " ".join(RESULTS_FOLDERS)
               + (" --halves" if halves else "") + " --results-md docs/results.md")
    body = [SECTION, "",
            f"Generated by `{command}` "
            "(metric in `companion/vision/evaluate.py`: a line is a hit when 80 % of it lies "
            "within 0.0075 x the diagonal of a wire pixel). Our detector reports few lines "
            "an image; the naive pipeline and LSD report every segment. "
            + ("Each folder is also scored in two halves (by the SHA-1 of the file name): "
               "the detector's choices were made on the tuning halves' figures (some "
               "overlays of held-out images were looked at too), so the held-out halves "
               "are the fairer figures, except for the painted-band thresholds below, "
               "set on all nine TTPLA images (their fair check is the leave-one-image-"
               "out one). " if halves else "")
            + "Frames are processed at 320 to 640 px wide (narrower ones "
            "upscaled, wider ones downscaled, results scaled back); where a wider frame's "
            "best line at 640 px is wider than 1.25 % of it (a pole, a painted band: a "
            "conductor at a safe distance is a pixel or two), the search "
            "runs again at up to 960 px and its lines are taken if its best one is thin "
            "(a thin wire over grass or brush keeps its contrast there; any trigger from "
            "0.8 to 1.8 % gives the same figures here). Ridge-line peaks are taken "
            "greedily, each ridge pixel explaining one line, so that a strong short "
            "structure's fan of peaks leaves the candidate budget to the wires. On the "
            "nine TTPLA frames at their original 3840x2160 (not in the repository) the "
            "detector's top-1 is 1.00 and its precision 0.95, as on these copies. "
            "A reported line's segment ends where the conductor's own evidence ends "
            "(`profiles.conductor_extent`: walked at 1 px at the 320 px reference, the "
            "ends move in to where a 16-station window is no longer 75 % a thin ridge of "
            "the conductor's polarity and width, stronger than any wider one), not at "
            "the last of the profile fit's 24 stations that found a ridge: 04_585's "
            "two top wires ran on through their insulator strings and the pole (71 % "
            "and 39 % of their length on a wire; top-1 8/9 -> 9/9, precision 16/21 -> "
            "18/21; no renderer frame's line and no presence figure changed). A thin "
            "line down the middle of a band of the other polarity three or more times "
            "its width (measured along most of it, whatever its own confidence) is that "
            "band's gap, as the sky between two dark wires is (`lines._in_band`): the "
            "asphalt between 04_585's double yellow stripes, whose stripes the paint "
            "test rejects so that they were no gap's sides, was its fourth line "
            "(precision 18/21 -> 18/20; no renderer frame's line and no presence figure "
            "changed). Where no candidate outlines the band (its stripes rejected as paint, "
            "or only one of them a candidate), the profile itself tells "
            "(`lines._between_stripes`, at acquisition): a dark ridge whose cross profile "
            "rises on both sides to a bright band no more than five of its widths wide, "
            "beyond which the ground is its own level again, is a double marking's gap (the "
            "middle wire of a dark bundle against the sky has its neighbours beyond its "
            "bright gaps, then the sky): 06_5355's double yellow centre line, a wire-free "
            "crop's false alarm at 0.94 (wire-free crops 9/20 -> 8/20, the 177 below 64 -> "
            "63; no hit and no presence figure changed). "
            "Wire-free frames of urban ground: `python tools/make_wirefree_crops.py` cuts "
            "the 16:9 windows 1280 or 960 px wide (on a 480 x 360 px grid) of those "
            "3840x2160 frames that keep 20 px or more from every cable of the mask: "
            "roads, markings, kerbs, roofs, poles, trees, cables' shadows. On all 177 of "
            "them, at full resolution (not in the repository), the detector reports a "
            "line in 32 % (58 % without the learned judge below, which was trained on "
            "them: 32 % cross-validated, 36 % before the surface test below and 59 % "
            "before the judge weighed the centre wiggle; 73 % without it and the "
            "edge-rim test); `ttpla_wirefree` is 20 "
            "of them downscaled to 640 px (the table: ours less often than the naive "
            "pipeline, more than LSD). Presence on large urban frames is far "
            "from the 3 % target. "
            "The same scenes seen from closer: `python tools/make_wire_crops.py` cuts the "
            "16:9 windows 1920, 1280 or 960 px wide (same grid) that the masked cables "
            "cross (in 60 % of the window's columns or rows): 442 windows, 2 to 4 times "
            "the scale of the 960 px copies, where kerbs, parking stripes, poles and "
            "insulator strings fill more of the frame. On all of them at full resolution "
            "(not in the repository) top-1 is 0.87 and precision 0.83 (0.84 and 0.82 "
            "before the surface test below, 0.82 and 0.78 before the judge weighed the "
            "centre wiggle, 0.77 and 0.74 before the steady-border test and the "
            "structure cut below): the nine full "
            "frames' 1.00 does not carry over to other zooms of the same scenes; "
            "`ttpla_crops` is 24 of them at 640 px (the table). A reported conductor is "
            "also cut where a structure lies in line with it (`profiles.conductor_extent`: "
            "16 or more fine stations without a thin ridge, a wider one as strong "
            "dominating: a dead-end insulator string with the next span's hardware beyond "
            "it), keeping the side with the most conductor-like stations (top-1 0.81 -> "
            "0.82, precision 0.77 -> 0.78 on the 442; no other figure here moved). The "
            "steady-border test (`lines.side_steadiness`, at "
            "acquisition): the ground a little farther out on the two sides of a kerb's "
            "top or its shaded gap differs the same way along the whole line, a wire's "
            "sides differ at random from station to station (the difference's mean over "
            "its standard error: over 8 for 0-3 % of the wires' candidates of these "
            "crops, the TTPLA and Yetgin-Gerek frames, 20-35 % of the others'); from 8 to "
            "12 it halves a candidate's confidence, a factor and not a veto, since a wire "
            "lying right along such a border looks the same and must stay reported (the "
            "renderer's `two_conductors` world: its second conductor touches a field's "
            "edge). It moved no other figure here but one Yetgin-Gerek presence "
            "(TV_VL_0848 of the 200 not in the repository, whose only line was a field's "
            "border) and none of the campaigns'. "
            "The edge-rim test (`lines.edge_rim`, at acquisition): a wire lies over one "
            "surface, so the ground a few widths out on its two sides is alike; the "
            "border of two surfaces (a roof's parapet, a kerb, a painted band's edge) "
            "that the ridge filters take for a thin ridge is not. The flanks' difference "
            "over the ridge's own contrast, from 3 (no penalty) to 10 (confidence 0), "
            "scales a candidate's confidence; the rims of the TTPLA wires reported are at "
            "most 0.3, and `check_paint` checks the threshold leave-one-image-out too "
            "(each image scored with 3 x the highest rim of the other eight's reported "
            "wires, about 0.9: top-1 9/9 and precision 19/20, as at 3). It took one "
            "line off TTPLA (a parapet: precision 15/21 -> 15/20) and none off "
            "Yetgin-Gerek. "
            "Where neither the "
            "Hough nor the ridge search finds a line, line-integral candidates "
            "(`companion/vision/radon.py`) are judged by a logistic regression "
            "(`companion/vision/scorer.py`) that `python -m companion.vision.train_scorer` "
            "trained on the tuning half of the 300 Yetgin-Gerek frames this folder's 100 "
            "were taken from (its held-out half never seen; the TTPLA images not used). "
            "The same line-integral search also runs on the image's colour-saturation "
            "plane, dark lines only, at most 3 (`radon.chroma_lines`): a grey conductor "
            "greys the ground under it whichever its brightness, and a cast shadow keeps "
            "the ground's saturation, so a wire over crops or soil that is a few grey "
            "levels in luminance is a clear groove there (on the 300 Yetgin-Gerek frames' "
            "held-out half: recall 0.68 -> 0.77 at false alarm 0.03 -> 0.04; TTPLA "
            "unchanged; never reached on the renderer's frames). "
            "Where the Hough or the ridge search has found a line, up to 4 line-integral "
            "lines in directions they left out join the candidates (`radon.diverse_lines`, "
            "at most 2 per 5 degrees; thin, seen over most of their length, over one "
            "surface): a road's markings and kerbs outvote thin wires crossing them in "
            "both searches (06_5355's verge wires got no candidate; top-1 7/9 -> 8/9, "
            "precision 15/20 -> 16/21; Yetgin-Gerek and the wire-free crops unchanged). A "
            "line found on the saturation plane is tracked on it (a grey conductor that "
            "grey alone does not confirm, `VisionParams.prior_chroma`). "
            "At acquisition every candidate (the Hough's, the ridge search's and the "
            "line-integral search's) is then judged by a second logistic regression "
            "(`companion/vision/judge.py`, 13 physical measurements: the hand-written "
            "confidence, the cross profile's signal-to-noise, coverage, width, contrast "
            "and straightness, the edge-rim and paint scores, texture, supported length, "
            "parallel companions, line-integral origin, and the centre wiggle: how far "
            "its centre strays from a parabola along it on the frame as given "
            "(`lines.centre_wiggle_px`, followed station to station so that a bundle's "
            "sub-conductors are not jumped between; a conductor is a catenary, straight "
            "to its pixel noise: the cables' candidates of the 640 px crops median "
            "0.12-0.15 px, their other lines' 0.4, the wire-free crops' 0.8; the judge's "
            "strongest feature); not polarity nor the shadow score, "
            "or the renderer's dark shadows would teach it that dark wires are shadows), "
            "used as a veto: "
            "a candidate's confidence is the smaller of its hand-written one and the "
            "judge's probability (a line-integral candidate keeps the scorer's). "
            "`python -m companion.vision.train_scorer --judge` trained it on the nine "
            "TTPLA images (candidates hit or missed by this metric), all 177 wire-free "
            "crops, the tuning half of the 300 Yetgin-Gerek frames (wire frames: their two "
            "most probable candidates taken for the wire) and 240 renderer frames with "
            "their known line geometry (`tools/make_render_frames.py`); so the TTPLA and "
            "wire-free figures below are not held out for it. Its fair figures are the "
            "9-fold cross-validation grouped by source image (a TTPLA image with its "
            "crops, a ninth of the other frames), of the judge trained again on the "
            "present candidates: TTPLA top-1 1.00 and precision 0.95 as without it, "
            "wire-free crops' false alarm 0.58 -> 0.32 (0.59 without the centre wiggle), "
            "the renderer's wire-free frames' 0.32 -> 0.30 (its top-1 0.96 kept), "
            "Yetgin-Gerek tuning half recall 0.86 -> 0.85 at false alarm 0.06 (0.80 "
            "without the centre wiggle; the trade-off of stronger vetoes is in "
            "`line_judge.json`); its probability "
            "alone, instead of the veto, did no better than the hand-written confidence. "
            "On the held-out half of those 300 frames (never trained on): recall 0.77 at "
            "false alarm 0.04, a frame fewer than without it or with the judge before the "
            "centre wiggle (0.79); on 240 renderer frames of another seed (23), top-1 "
            "0.99 either way, false alarm 0.45 -> 0.42 (the wire-free views' lines are "
            "the conductors' shadows, their caster out of view, and the take-off pad's "
            "edge). "
            "Road markings are told from bright wires by their cross profile "
            "(`companion/vision/paint.py`): a painted band 10-15 cm wide is a resolved "
            "plateau with sharp edges, a wire of 1-3 cm an unresolved peak (FWHM over "
            "edge rise), and yellow paint has a yellow core. Paint lies on one road: a "
            "band of one colour all along while the ground beside it changes (the "
            "smaller side's median CIELAB distance between stations 12 to 20 levels and "
            "3 to 6 times its core's, `lines.surface_changes`) is spared the plateau "
            "test: 54_00451's thick white cables over a car park's asphalt, kerbs, lawns "
            "and trees, which only the saturation plane's search used to report "
            "(a white band is a pale groove there); that search no longer retries a line "
            "grey shows plainly as a bright ridge (a white stripe over blue-grey asphalt): "
            "the 442 crops' top-1 0.84 -> 0.87 and precision 0.82 -> 0.83, the 177 "
            "wire-free crops' false alarm 0.36 -> 0.32, `ttpla_crops` top-1 17/24 -> 18/24 "
            "and precision 29/42 -> 29/40; TTPLA, Yetgin-Gerek, the renderer's frames of "
            "seed 23 and the campaigns unchanged; "
            "`python -m companion.vision.check_paint tests/data/real_photos/ttpla` "
            "checks the plateau threshold leave-one-image-out (each image scored with a "
            "threshold chosen from the other eight). "
            "The issue's targets "
            "(top-1 >= 0.90, precision >= 0.70, recall >= 0.90 at false alarm <= 3 %) are "
            "not all reached yet.", ""]
    for t in tables:
        body += [t, ""]
    if overlays:
        body += ["Our lines (green: hit, red: miss, numbered by rank; the cable mask in "
                 "blue):", ""]
        body += [f"![{Path(o).stem}]({o})" for o in overlays] + [""]
    start = text.find(SECTION)
    if start >= 0:
        end = text.find("\n## ", start + len(SECTION))
        rest = text[end + 1:] if end >= 0 else ""
        text = text[:start] + "\n".join(body) + ("\n" + rest if rest else "")
    else:
        text = text.rstrip("\n") + "\n\n" + "\n".join(body)
    md.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m companion.vision.evaluate",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, metavar="DIR")
    parser.add_argument("--methods", nargs="+", choices=tuple(METHODS), default=list(METHODS))
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--overlay", type=Path, metavar="DIR",
                        help="write our lines over each image into DIR")
    parser.add_argument("--results-md", type=Path, metavar="FILE",
                        help="write the tables as FILE's 'Real photographs' section")
    parser.add_argument("--halves", action="store_true",
                        help="also score the tuning and the held-out half of each folder")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    result = {}
    tables: list[str] = []
    overlays: list[str] = []
    for folder in args.folders:
        try:
            samples = load_folder(folder)
            scores = evaluate(samples, args.methods)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        result[str(folder)] = {m: sc.figures() for m, sc in scores.items()}
        tables.append(table(f"{folder.name}: {len(samples)} images", scores))
        half_tables = []
        if args.halves:
            for half in HALVES:
                part = [smp for smp in samples if split_half(smp) == half]
                if not part:
                    continue
                # (Scored again: the per-image records are the whole folder's.)
                half_scores = evaluate(part, args.methods)
                result[f"{folder}:{half}"] = {m: sc.figures() for m, sc in half_scores.items()}
                half_tables.append(table(f"{folder.name}, {half} half: {len(part)} images",
                                         half_scores))
            tables += half_tables
        if args.results_md is not None and "ours" in scores:
            img_dir = args.results_md.parent / "img"
            img_dir.mkdir(parents=True, exist_ok=True)
            masked = [(smp, rec) for smp, rec in zip(samples, scores["ours"].per_image,
                                                     strict=True) if smp.mask_path is not None]
            hits = [x for x in masked if x[1]["hits"] and x[1]["hits"][0]]
            misses = [x for x in masked if not (x[1]["hits"] and x[1]["hits"][0])]
            # The hardest misses first: no hit at all, then a hit below a wrong top line,
            # then a right top line with wrong lines among the rest (most wrong first).
            misses.sort(key=lambda x: any(x[1]["hits"]))
            misses += sorted((x for x in hits[2:] if not all(x[1]["hits"])),
                             key=lambda x: sum(x[1]["hits"]) / len(x[1]["hits"]))
            for smp, rec in hits[:2] + misses[:3]:
                name = f"real_{smp.path.stem}.png"
                img = cv2.imread(str(smp.path), cv2.IMREAD_COLOR)
                ov = draw_eval_overlay(img, smp, rec)
                if ov.shape[1] > 640:
                    ov = cv2.resize(ov, (640, round(ov.shape[0] * 640 / ov.shape[1])),
                                    interpolation=cv2.INTER_AREA)
                cv2.imwrite(str(img_dir / name), ov)
                overlays.append(f"img/{name}")
        if args.json:
            continue
        print(table(f"{folder}: {len(samples)} images", scores))
        print()
        for t in half_tables:
            print(t)
            print()
        if args.overlay is not None and "ours" in scores:
            args.overlay.mkdir(parents=True, exist_ok=True)
            for sample, rec in zip(samples, scores["ours"].per_image, strict=True):
                img = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
                cv2.imwrite(str(args.overlay / f"{sample.path.stem}_eval.png"),
                            draw_eval_overlay(img, sample, rec))
    if args.json:
        print(json.dumps(result, indent=1))
    if args.results_md is not None:
        write_results_section(args.results_md, tables, overlays, halves=args.halves)
    return 0


if __name__ == "__main__":
    sys.exit(main())
