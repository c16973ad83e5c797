"""The learned candidate judge (``companion.vision.judge``) and its training
(``python -m companion.vision.train_scorer --judge``, ``companion.vision.train_judge``)."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import detect
from companion.vision.imageline import ImageLine
from companion.vision.judge import FEATURES, combine, default_judge, load_judge
from companion.vision.lines import centre_wiggle_px
from companion.vision.params import VisionParams
from companion.vision.profiles import ProfileFit
from companion.vision.train_judge import Example, _logit, confidences

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "real_photos"


def _image(name: str) -> np.ndarray:
    img = cv2.imread(str(DATA / "ttpla" / "images" / f"{name}.jpg"))
    assert img is not None
    return img


@pytest.mark.parametrize("name", ["04_2220", "06_5355"])
def test_the_pipeline_judges_as_the_training_combines(name: str) -> None:
    img = _image(name)
    p = VisionParams(objects=False)
    hand = detect(img, replace(p, judge=False), judge_features=True)
    judged = detect(img, p)
    assert len(hand.judge_features) == len(hand.candidates) > 0
    assert len(judged.judge_features) == len(judged.candidates) == len(hand.candidates)
    x = np.array(hand.judge_features)
    # The hand-written confidence is the first feature; the judge's, combined with it.
    np.testing.assert_allclose(x[:, 0], [d.confidence for d in hand.candidates])
    j = default_judge()
    expect = combine(x, j.probability(x))
    got = {(round(d.x1, 6), round(d.y1, 6), d.polarity): d.confidence for d in judged.candidates}
    for d, c in zip(hand.candidates, expect.tolist(), strict=True):
        assert got[(round(d.x1, 6), round(d.y1, 6), d.polarity)] == pytest.approx(c, abs=1e-12)
    # The confidence never rises above the hand-written one (a veto).
    assert np.all(expect <= x[:, 0] + 1e-12)
    # The training's operating point is the shipped bias: its shift of a probability of
    # the veto onto min_confidence gives the same confidences.
    veto = json.loads((ROOT / "companion" / "vision" / "line_judge.json").read_text())["veto"]
    unshifted = replace(j, bias=j.bias - float(_logit(p.min_confidence) - _logit(veto)))
    e = Example(source="s", name=name, has_wire=True, x=x, hits=None,
                centre_dist=np.zeros(len(x)), fold=0)
    np.testing.assert_allclose(confidences(e, unshifted.probability(x), veto, p), expect,
                               atol=1e-9)


def test_a_tracked_frame_never_meets_the_judge() -> None:
    img = _image("04_2220")
    p = VisionParams(objects=False)
    acq = detect(img, p)
    assert acq.lines
    prior = acq.lines[0].line
    on = detect(img, p, prior=prior)
    off = detect(img, replace(p, judge=False), prior=prior)
    assert on.judge_features == off.judge_features == ()
    assert [(d.line, d.confidence) for d in on.lines] == [(d.line, d.confidence)
                                                          for d in off.lines]


def test_load_judge_refuses_a_file_that_does_not_fit(tmp_path: Path) -> None:
    d = json.loads((ROOT / "companion" / "vision" / "line_judge.json").read_text())
    assert d["features"] == list(FEATURES)
    for bad, match in (({"features": list(FEATURES)[:-1]}, "features"),
                       ({"weights": [math.nan] * len(FEATURES)}, "weights"),
                       ({"scale": [0.0] * len(FEATURES)}, "scale"),
                       ({"bias": "x"}, "bias")):
        f = tmp_path / "j.json"
        f.write_text(json.dumps({**d, **bad}))
        with pytest.raises(ValueError, match=match):
            load_judge(f)


def test_the_trainer_runs_on_a_tiny_set(tmp_path: Path) -> None:
    # Two TTPLA images (masks), their wire-free crops' stand-in (a crop of each, named as
    # tools/make_wirefree_crops.py names them), eight renderer frames, and a few
    # presence-labelled frames.
    masks = tmp_path / "ttpla"
    (masks / "images").mkdir(parents=True)
    (masks / "cable_masks").mkdir()
    crops = tmp_path / "crops"
    (crops / "images").mkdir(parents=True)
    rows = []
    for name in ("04_2220", "08_1890"):
        shutil.copy(DATA / "ttpla" / "images" / f"{name}.jpg", masks / "images")
        shutil.copy(DATA / "ttpla" / "cable_masks" / f"{name}.png", masks / "cable_masks")
        crop = f"{name}_960_0_0.png"
        cv2.imwrite(str(crops / "images" / crop), _image(name)[:200, :320])
        rows.append((crop, 0))
    with (crops / "labels.csv").open("w", newline="") as f:
        csv.writer(f).writerows([("file", "has_power_line"), *rows])
    presence = tmp_path / "presence"
    (presence / "images").mkdir(parents=True)
    src = DATA / "yetgin_gerek"
    with (src / "labels.csv").open(newline="") as f:
        picked = list(csv.DictReader(f))[:3] + list(csv.DictReader(
            (src / "labels.csv").open(newline="")))[-3:]
    with (presence / "labels.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("file", "has_power_line"))
        for r in picked:
            shutil.copy(src / "images" / r["file"], presence / "images")
            w.writerow((r["file"], r["has_power_line"]))
    render = tmp_path / "render"
    subprocess.run([sys.executable, "tools/make_render_frames.py", str(render), "--frames", "8"],
                   check=True, cwd=ROOT, capture_output=True)
    assert len(list((render / "images").iterdir())) == 8
    out = tmp_path / "judge.json"
    from companion.vision.train_scorer import main
    assert main(["--judge", str(masks), str(render), str(crops), str(presence),
                 "--out", str(out)]) == 0
    j = load_judge(out)
    info = json.loads(out.read_text())
    assert info["veto"] == 0.5 and "hand-written" in info["cross_validated"]
    assert set(info["cross_validated"]["hand-written"]) >= {"ttpla (masks)", "crops (crops)",
                                                           "render (masks)"}
    # It judges the pipeline's candidates (finite probabilities in 0..1).
    x = np.array(detect(_image("04_2220"), VisionParams(objects=False, judge=False),
                        judge_features=True).judge_features)
    p = j.probability(x)
    assert np.all(np.isfinite(p)) and np.all((p >= 0.0) & (p <= 1.0))
    assert main(["--judge", str(tmp_path / "nothing"), "--out", str(out)]) == 2


def _wiggle_fit(w: int, h: int, width_px: float, polarity: int = 1) -> ProfileFit:
    line = ImageLine.from_points((20.0, 0.5 * h), (w - 20.0, 0.5 * h), w, h)
    assert line is not None
    return ProfileFit(line=line, polarity=polarity, width_px=width_px, contrast=40.0,
                      noise=2.0, snr=20.0, coverage=1.0, residual_px=0.0,
                      core_bgr=(0.0, 0.0, 0.0), flank_bgr=(0.0, 0.0, 0.0),
                      segment=(20.0, 0.5 * h, w - 20.0, 0.5 * h))


def _drawn(w: int, h: int, centre_y, width_px: float, contrast: float,
           seed: int = 5) -> np.ndarray:
    """A grey frame with noise and a ridge of that width (a Gaussian profile) whose centre
    at column x is centre_y(x)."""
    rng = np.random.default_rng(seed)
    ys = np.arange(h, dtype=np.float64)[:, None]
    cy = np.asarray([centre_y(x) for x in range(w)], np.float64)[None, :]
    sigma = max(0.6, width_px / 2.35)
    img = 100.0 + contrast * np.exp(-0.5 * ((ys - cy) / sigma) ** 2)
    return (img + rng.normal(0.0, 2.0, img.shape)).astype(np.float32)


@pytest.mark.parametrize("width_px", [1.5, 3.0, 8.0])
def test_a_straight_or_sagging_wire_hardly_wiggles(width_px: float) -> None:
    w, h = 640, 200
    fit = _wiggle_fit(w, h, width_px)
    straight = centre_wiggle_px(_drawn(w, h, lambda x: 100.0, width_px, 40.0), fit)
    # A catenary's sag (6 px over the frame) is the parabola, not a wiggle.
    sag = centre_wiggle_px(_drawn(w, h, lambda x: 100.0 + 6.0 * ((x - 320) / 300) ** 2 - 3.0,
                                  width_px, 40.0), fit)
    assert straight < 0.3 and sag < 0.3
    # The same at the other polarity (a dark wire), measured as one.
    dark = centre_wiggle_px(_drawn(w, h, lambda x: 100.0, width_px, -40.0),
                            replace(fit, polarity=-1))
    assert dark < 0.3


def test_a_wandering_line_wiggles_and_a_bundle_does_not() -> None:
    w, h = 640, 200
    fit = _wiggle_fit(w, h, 2.0)
    # A branch or a crack: its centre wanders by a pixel and more along it.
    rng = np.random.default_rng(2)
    offsets = np.cumsum(rng.normal(0.0, 0.35, w))
    offsets -= np.linspace(offsets[0], offsets[-1], w)  # (no straight trend)
    wander = centre_wiggle_px(_drawn(w, h, lambda x: 100.0 + offsets[x], 2.0, 40.0), fit)
    assert wander > 0.6
    # A bundle of two sub-conductors 4 px apart, measured along one of them: each station's
    # centre stays on that one (the search is near the fitted line).
    bundle = (_drawn(w, h, lambda x: 100.0, 2.0, 40.0, seed=6)
              + _drawn(w, h, lambda x: 104.0, 2.0, 40.0, seed=7) - 100.0)
    assert centre_wiggle_px(bundle, fit) < 0.3


def test_the_wiggle_is_measured_in_the_pixels_of_the_plane_given() -> None:
    # A fit of a 320 px image measured on the same frame at 640 px (scale 2).
    w, h = 640, 200
    big = _drawn(w, h, lambda x: 100.0, 3.0, 40.0)
    small_fit = replace(_wiggle_fit(w, h, 3.0), segment=(10.0, 50.0, 310.0, 50.0),
                        width_px=1.5)
    assert centre_wiggle_px(big, small_fit, 2.0) < 0.3
    # Off the wire by 6 px (at 640): no ridge near the line, a wandering noise centre.
    off = replace(small_fit, segment=(10.0, 53.0, 310.0, 53.0))
    assert centre_wiggle_px(big, off, 2.0) > 0.5
    # Too short a segment to say: infinite.
    short = replace(small_fit, segment=(10.0, 50.0, 15.0, 50.0))
    assert centre_wiggle_px(big, short, 2.0) == math.inf


def test_the_shipped_judge_vetoes_wandering_lines() -> None:
    j = default_judge()
    assert j.weights[FEATURES.index("log_wiggle")] < 0.0
