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
from companion.vision.judge import FEATURES, combine, default_judge, load_judge
from companion.vision.params import VisionParams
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
