"""The compiled morphology and labelling give exactly OpenCV's results."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.vision.components import clean_and_label, closing, dilate, erode, label8, opening

ELEMENTS = {
    "row3": np.ones((1, 3), np.uint8),
    "cross3": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)),
    "ellipse5": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)),
    "ellipse7": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)),
    "rect3": np.ones((3, 3), np.uint8),
}


def random_masks(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        # Up to 63 columns a row is one bit set, wider masks take the general path.
        shape = (int(rng.integers(1, 70)), int(rng.integers(1, 130)))
        m = (rng.random(shape) < rng.uniform(0.02, 0.7)).astype(np.uint8)
        out.append(m)
    out += [np.zeros((5, 7), np.uint8), np.ones((6, 4), np.uint8)]
    return out


@pytest.mark.parametrize("name", sorted(ELEMENTS))
def test_morphology_matches_opencv(name: str) -> None:
    se = ELEMENTS[name]
    for m in random_masks(300, seed=len(name)):
        assert np.array_equal(erode(m, se), cv2.erode(m, se)), "erode"
        assert np.array_equal(dilate(m, se), cv2.dilate(m, se)), "dilate"
        assert np.array_equal(opening(m, se), cv2.morphologyEx(m, cv2.MORPH_OPEN, se))
        assert np.array_equal(closing(m, se), cv2.morphologyEx(m, cv2.MORPH_CLOSE, se))


def test_labels_match_opencv_including_order() -> None:
    for m in random_masks(1000, seed=7):
        n, labels, stats, cents = label8(m)
        n_cv, labels_cv, stats_cv, cents_cv = cv2.connectedComponentsWithStats(
            m, connectivity=8)
        assert n == n_cv
        assert np.array_equal(labels, labels_cv)
        # The background's box is OpenCV's only where it has pixels.
        if (m == 0).any():
            assert np.array_equal(stats, stats_cv)
            assert np.array_equal(cents, cents_cv)
        else:
            assert np.array_equal(stats[1:], stats_cv[1:])
            assert np.array_equal(cents[1:], cents_cv[1:])


def test_clean_and_label_is_the_opencv_sequence() -> None:
    rng = np.random.default_rng(3)
    for m in random_masks(300, seed=11):
        marks = rng.random(m.shape) < 0.3
        o, c, g = ELEMENTS["row3"], ELEMENTS["cross3"], ELEMENTS["ellipse5"]
        clean, n, labels, stats, _cents, n_marks, coarse, coarse_stats = clean_and_label(
            m, marks, o, c, g)
        ref = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, o), cv2.MORPH_CLOSE, c)
        assert np.array_equal(clean, ref)
        n_cv, labels_cv, stats_cv, _ = cv2.connectedComponentsWithStats(ref, connectivity=8)
        assert n == n_cv and np.array_equal(labels, labels_cv)
        assert np.array_equal(stats[1:], stats_cv[1:])
        assert np.array_equal(n_marks, np.bincount(labels_cv[marks], minlength=n_cv))
        _, coarse_cv, coarse_stats_cv, _ = cv2.connectedComponentsWithStats(
            cv2.morphologyEx(ref, cv2.MORPH_CLOSE, g), connectivity=8)
        assert np.array_equal(coarse, coarse_cv)
        assert np.array_equal(coarse_stats[1:], coarse_stats_cv[1:])
