"""The vision on real photographs (tests/data/real_photos/, licences and changes in its
NOTE.md), scored by ``companion.vision.evaluate`` against the naive pipeline and LSD.

The figures asserted are the ones this detector reaches, not the issue's targets
(top-1 >= 0.90, precision >= 0.70, presence recall >= 0.90 at false alarm <= 3 %),
which it does not reach yet: see the "Real photographs" section of docs/results.md.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import detect
from companion.vision.evaluate import evaluate, is_hit, load_folder

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "real_photos"


@pytest.fixture(scope="module")
def ttpla() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "ttpla")).items()}


@pytest.fixture(scope="module")
def yetgin() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "yetgin_gerek")).items()}


def test_ttpla_masks_top1_and_precision_not_behind_the_baselines(ttpla: dict) -> None:
    ours, naive = ttpla["ours"], ttpla["naive"]
    assert ours["masked_images"] == 9
    assert ours["top1_hit_rate"] >= 0.44
    assert ours["top1_hit_rate"] > naive["top1_hit_rate"]
    assert ours["precision"] >= 0.4
    assert ours["precision"] > naive["precision"]
    # Few lines an image, every one of them a claim (naive reports dozens).
    assert ours["lines_per_image"] <= 4 < naive["lines_per_image"]
    assert ours["presence_recall"] == 1.0


def test_yetgin_gerek_presence_at_a_low_false_alarm_rate(yetgin: dict) -> None:
    ours, naive, lsd = yetgin["ours"], yetgin["naive"], yetgin["lsd"]
    assert ours["positives"] == 50 and ours["negatives"] == 50
    assert ours["presence_recall"] >= 0.3
    assert ours["false_alarm_rate"] <= 0.05
    assert ours["false_alarm_rate"] < lsd["false_alarm_rate"] < naive["false_alarm_rate"]


def test_hit_is_80_percent_of_the_segment_within_the_tolerance() -> None:
    mask = np.zeros((200, 400), np.uint8)
    cv2.line(mask, (0, 100), (399, 100), 255, 1)
    dist = cv2.distanceTransform(np.where(mask > 0, 0, 255).astype(np.uint8), cv2.DIST_L2,
                                 cv2.DIST_MASK_PRECISE)
    tol = 0.0075 * math.hypot(400, 200)  # 3.35 px
    assert is_hit((0, 101, 399, 102), dist, tol)
    assert not is_hit((0, 106, 399, 106), dist, tol)
    # Tilted: within tolerance over 3/4 of its length only: a miss.
    assert not is_hit((0, 100, 399, 100 + 4 * 3.35), dist, tol)
    assert is_hit((0, 100, 399, 100 + 1.1 * 3.35), dist, tol)


def test_large_images_are_processed_at_the_working_width_and_scaled_back() -> None:
    img = cv2.imread(str(DATA / "ttpla" / "images" / "58_00376.jpg"))
    small = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
    a, b = detect(small), detect(img)  # 960 wide: processed at 640
    assert (b.width, b.height) == (960, 540)
    assert a.lines and len(a.lines) == len(b.lines)
    k = 960 / 640
    for la, lb in zip(a.lines, b.lines, strict=True):
        assert abs(la.theta_rad - lb.theta_rad) < 1e-6
        assert math.hypot(k * la.x1 + 0.5 * (k - 1) - lb.x1,
                          k * la.y1 + 0.5 * (k - 1) - lb.y1) < 1e-3


def test_evaluate_cli_prints_the_three_detectors_and_refuses_bad_folders(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "companion.vision.evaluate",
                          str(DATA / "yetgin_gerek"), "--json"], capture_output=True,
                         text=True, check=True, cwd=ROOT).stdout
    figures = json.loads(out)[str(DATA / "yetgin_gerek")]
    assert set(figures) == {"ours", "naive", "lsd"}
    assert figures["ours"]["negatives"] == 50
    (tmp_path / "empty").mkdir()
    bad = subprocess.run([sys.executable, "-m", "companion.vision.evaluate",
                          str(tmp_path / "empty")], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "no labels.csv" in bad.stderr
