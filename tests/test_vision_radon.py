"""The line-integral candidates (``companion.vision.radon``) and their learned scorer
(``companion.vision.scorer``, trained by ``companion.vision.train_scorer``)."""

from __future__ import annotations

import csv
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import detect
from companion.vision.evaluate import evaluate, load_folder, split_half
from companion.vision.params import VisionParams
from companion.vision.radon import chroma_lines, chroma_plane, radon_lines
from companion.vision.ridges import _greedy_peaks, _oriented_hough, _peaks, ridge_candidates
from companion.vision.scorer import FEATURES, WEIGHTS_PATH, load_scorer
from companion.vision.train_scorer import main as train_main

ROOT = Path(__file__).resolve().parents[1]
YETGIN = ROOT / "tests" / "data" / "real_photos" / "yetgin_gerek"


def _distance_to(ln, p: tuple[float, float], q: tuple[float, float]) -> float:
    """Largest distance of the ends and middle of ln from the segment p-q's line."""
    (x1, y1), (x2, y2) = p, q
    n = math.hypot(x2 - x1, y2 - y1)
    pts = [(ln.x1, ln.y1), (0.5 * (ln.x1 + ln.x2), 0.5 * (ln.y1 + ln.y2)), (ln.x2, ln.y2)]
    return max(abs((x2 - x1) * (y1 - y) - (x1 - x) * (y2 - y1)) / n for x, y in pts)


def test_a_faint_wire_in_clutter_is_a_line_integral_candidate_not_a_ridge_one() -> None:
    # Blurred noise (std about 4 grey levels: foliage-like ridges everywhere) and a dark
    # wire of 6 grey levels, 2 px wide, through the whole frame.
    rng = np.random.default_rng(3)
    h = w = 320
    img = 120.0 + cv2.GaussianBlur(rng.normal(0.0, 20.0, (h, w)), (0, 0), 1.5)
    wire = np.zeros((h, w), np.uint8)
    cv2.line(wire, (40, 0), (250, 319), 255, 2)
    img[wire > 0] -= 6.0
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    params = VisionParams()
    lines = radon_lines(bgr, params)
    assert lines
    best, z, _, _ = max(lines, key=lambda c: c[1])
    assert z >= params.radon_min_z
    assert _distance_to(best, (40.0, 0.0), (250.0, 319.0)) < 6.0
    # The strongest few per cent of the ridge pixels are the clutter's.
    assert all(_distance_to(ln, (40.0, 0.0), (250.0, 319.0)) > 6.0
               for ln, _ in ridge_candidates(bgr, params))


def _field_with_a_grey_wire(seed: int) -> np.ndarray:
    """A green field whose brightness varies by +-25 % (clods, plants: chromaticity kept)
    and a grey wire 2 px wide through it of the field's mean luminance: no luminance
    contrast on average, only less colour."""
    rng = np.random.default_rng(seed)
    h = w = 320
    shade = 1.0 + cv2.GaussianBlur(rng.normal(0.0, 0.5, (h, w)), (0, 0), 1.5)
    field = np.array([60.0, 140.0, 90.0])[None, None, :] * np.clip(shade, 0.5, 1.5)[:, :, None]
    wire = np.zeros((h, w), np.uint8)
    cv2.line(wire, (30, 319), (280, 0), 255, 2)
    grey = float(np.array([60.0, 140.0, 90.0]) @ np.array([0.114, 0.587, 0.299]))
    field[wire > 0] = grey * shade[wire > 0][:, None]
    return np.clip(field + rng.normal(0.0, 2.0, field.shape), 0, 255).astype(np.uint8)


def test_chroma_plane_keeps_a_cast_shadow_and_shows_a_grey_wire_darker() -> None:
    green = np.array([[[60, 140, 90]]], np.uint8)
    shadowed = (green * 0.5).astype(np.uint8)  # every channel darkened alike
    grey = np.array([[[116, 116, 116]]], np.uint8)
    s = [int(chroma_plane(c, 48.0)[0, 0]) for c in (green, shadowed, grey)]
    assert abs(s[0] - s[1]) <= 4 and s[2] == 0 and s[0] > 100
    # Near black, noise is no colour: the floor keeps a dark pixel's chroma small.
    assert int(chroma_plane(np.array([[[2, 6, 3]]], np.uint8), 48.0)[0, 0]) < 25
    with pytest.raises(ValueError, match="radon_chroma_floor"):
        VisionParams(radon_chroma_floor=0.0)


def test_a_grey_wire_over_a_coloured_field_is_a_chroma_candidate_only() -> None:
    bgr = _field_with_a_grey_wire(5)
    params = VisionParams()
    near = 6.0
    # In luminance the field's shading is the clutter and the wire has no contrast.
    assert all(_distance_to(ln, (30.0, 319.0), (280.0, 0.0)) > near
               for ln, _, _, _ in radon_lines(bgr, params))
    _, lines = chroma_lines(bgr, params)
    assert lines
    best, z, _, _ = max(lines, key=lambda c: c[1])
    assert z >= params.radon_min_z
    assert _distance_to(best, (30.0, 319.0), (280.0, 0.0)) < near
    # The detector reports it (judged by the scorer on its chroma measurements), and
    # not without the chroma search; no object scan along it (no luminance polarity).
    assert not detect(bgr, VisionParams(radon_chroma=False)).lines
    found = detect(bgr)
    assert found.lines and found.lines[0].fit.plane == "chroma"
    assert _distance_to(found.lines[0].line, (30.0, 319.0), (280.0, 0.0)) < near
    assert not found.objects_checked and found.objects == ()


def test_the_chroma_search_adds_recall_on_the_held_out_half() -> None:
    held_out = [s for s in load_folder(YETGIN) if split_half(s) == "held-out"]
    on = evaluate(held_out, ("ours",))["ours"].figures()
    off = evaluate(held_out, ("ours",), params=VisionParams(radon_chroma=False))[
        "ours"].figures()
    assert on["presence_recall"] >= off["presence_recall"] + 0.05
    assert on["false_alarm_rate"] <= off["false_alarm_rate"]


def test_ridge_peaks_each_pixel_explains_one_line_parallel_and_crossing_wires_stay() -> None:
    # Ridge centre pixels of three wires (150 each): two parallel ones 15 px apart and
    # one crossing both at 30 deg. Each pixel votes within +-5 bins of its own
    # orientation, so every line also raises a fan of weaker local maxima around its
    # own (lines through it a few degrees off): in a real frame a strong short
    # structure's fan takes the candidate budget from the wires elsewhere.
    a = [(200.0, float(x)) for x in range(10, 310, 2)]
    b = [(215.0, float(x)) for x in range(10, 310, 2)]
    th = math.radians(30.0)
    c = [(150.0 + s * math.sin(th), 160.0 + s * math.cos(th)) for s in range(-140, 160, 2)]
    ys = np.array([p[0] for p in a + b + c])
    xs = np.array([p[1] for p in a + b + c])
    angles = np.array([0.5 * math.pi] * (len(a) + len(b))
                      + [(th + 0.5 * math.pi) % math.pi] * len(c))
    n_theta, rho_max, tol = 180, 400, 5
    acc = _oriented_hough(ys, xs, angles, n_theta, rho_max, tol)
    # Local maxima alone: the fans' peaks follow the three wires.
    assert _peaks(acc, 20, 2, 3, 8).shape[0] == 5
    # Greedy: once a wire's line is taken its pixels withdraw their votes, fan and all;
    # the parallel wire and the crossing one keep theirs (less a pixel at a crossing).
    got = _greedy_peaks(acc.copy(), ys, xs, angles, n_theta, rho_max, tol, 20, 8)
    found = sorted((t, r - rho_max) for t, r, _ in got.tolist())
    assert found == [(90, 200), (90, 215), (120, 50)]
    assert all(v >= 148 for v in got[:, 2].tolist())


def test_a_frame_whose_line_the_hough_finds_never_pays_the_line_integral_search() -> None:
    # A clear wire (the renderer's frames): identical results with the search off.
    rng = np.random.default_rng(4)
    img = cv2.GaussianBlur(130.0 + rng.normal(0.0, 4.0, (240, 320)), (0, 0), 1.0)
    img[:, 158:161] -= 50.0
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    collected: list = []
    on = detect(bgr, VisionParams(objects=False), collect=collected)
    off = detect(bgr, VisionParams(objects=False, radon_candidates=False))
    assert on.lines and collected == []
    assert [ln.to_dict() for ln in on.lines] == [ln.to_dict() for ln in off.lines]


def test_the_line_integral_search_adds_recall_on_the_held_out_half() -> None:
    held_out = [s for s in load_folder(YETGIN) if split_half(s) == "held-out"]
    on = evaluate(held_out, ("ours",))["ours"].figures()
    off = evaluate(held_out, ("ours",), params=VisionParams(radon_candidates=False))[
        "ours"].figures()
    assert on["presence_recall"] >= off["presence_recall"] + 0.15
    assert on["false_alarm_rate"] <= off["false_alarm_rate"] + 0.02


def test_pure_noise_frames_rarely_show_a_line() -> None:
    # Grey i.i.d. noise at 128 px (upscaled: blobs and ridges everywhere, of a contrast
    # beyond any real frame's): no line stands out of the frame's own clutter.
    rng = np.random.default_rng(0)
    params = VisionParams(objects=False)
    shown = sum(bool(detect(rng.integers(0, 255, (128, 128), dtype=np.uint8), params).lines)
                for _ in range(20))
    assert shown <= 3


def test_the_shipped_weights_load_and_a_bad_file_is_refused(tmp_path: Path) -> None:
    scorer = load_scorer()
    d = json.loads(WEIGHTS_PATH.read_text())
    assert d["trained_on"] == "tuning half" and d["features"] == list(FEATURES)
    p = scorer.probability(np.array(d["mean"]))
    assert 0.0 < float(p) < 1.0
    # Beyond the trained range a measurement counts as the range's end.
    far = np.array(d["hi"]) + 10.0 * np.array(d["scale"])
    assert float(scorer.probability(far)) == float(scorer.probability(np.array(d["hi"])))
    bad = dict(d, weights=d["weights"][:-1])
    (tmp_path / "w.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="weights"):
        load_scorer(tmp_path / "w.json")
    (tmp_path / "f.json").write_text(json.dumps(dict(d, features=["x"])))
    with pytest.raises(ValueError, match="features"):
        load_scorer(tmp_path / "f.json")


def test_train_scorer_uses_the_tuning_half_only(tmp_path: Path) -> None:
    rows = list(csv.DictReader((YETGIN / "labels.csv").open(newline="")))
    pick = [r for r in rows if r["has_power_line"] == "1"][:12] + [
        r for r in rows if r["has_power_line"] == "0"][:12]
    (tmp_path / "set" / "images").mkdir(parents=True)
    with (tmp_path / "set" / "labels.csv").open("w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["file", "has_power_line"])
        for r in pick:
            shutil.copy(YETGIN / "images" / r["file"], tmp_path / "set" / "images" / r["file"])
            wr.writerow([r["file"], r["has_power_line"]])
    out = tmp_path / "scorer.json"
    assert train_main([str(tmp_path / "set"), "--out", str(out)]) == 0
    info = json.loads(out.read_text())
    tuning = [s for s in load_folder(tmp_path / "set") if split_half(s) == "tuning"]
    assert info["images"] == len(tuning) < len(pick)
    assert info["folders"] == ["set"]
    scorer = load_scorer(out)
    assert scorer.weights.shape == (len(FEATURES),)
    (tmp_path / "empty").mkdir()
    assert train_main([str(tmp_path / "empty"), "--out", str(out)]) == 2


def test_the_frames_ridge_centres_serve_both_searches_unchanged() -> None:
    # The ridge search's strongest centres taken from the frame's centres (found once)
    # are _strongest's own, pixel for pixel; the line integral's are _ridge_centres'.
    from companion.vision.ridges import (
        _ridge_centres,
        _strongest,
        _top_centres,
        centres_above,
        grey_ridge_strength,
        ridge_border,
        ridge_centres,
    )
    rng = np.random.default_rng(11)
    img = cv2.GaussianBlur(rng.normal(120.0, 12.0, (180, 240)), (0, 0), 1.2)
    cv2.line(img, (0, 40), (239, 150), 160.0, 1)
    grey = np.clip(img, 0, 255).astype(np.uint8)
    p = VisionParams()
    maps = grey_ridge_strength(grey, p.ridge_sigmas_px)
    b = ridge_border(p.ridge_sigmas_px, 240, 180)
    both = ridge_centres(maps, min(p.ridge_min_strength, p.radon_min_strength), b)
    for i, turn in ((0, 0.5 * math.pi), (3, 0.0)):
        ref = _strongest(maps[i], maps[i + 1], maps[i + 2], turn, p.ridge_top_frac,
                         p.ridge_min_strength, b)
        got = _top_centres(maps[i], both[i // 3], p.ridge_top_frac, p.ridge_min_strength)
        assert ref[0].size > 50
        for a, c in zip(ref, got, strict=True):
            np.testing.assert_array_equal(a, c)
        ref = _ridge_centres(maps[i], maps[i + 1], maps[i + 2], turn, p.radon_min_strength, b)
        got = centres_above(maps[i], both[i // 3], p.radon_min_strength)
        for a, c in zip(ref, got, strict=True):
            np.testing.assert_array_equal(a, c)


def test_diverse_lines_quota_per_direction_and_lines_already_taken() -> None:
    from companion.vision.imageline import ImageLine
    from companion.vision.radon import diverse_lines
    w, h = 640, 360

    def line(rho: float, deg: float) -> ImageLine:
        ln = ImageLine.from_normal(rho, math.radians(deg), w, h)
        assert ln is not None
        return ln

    # Five strong lines of one direction (a road's markings), two weaker of another.
    road = [(line(100.0 + 40.0 * i, 10.0 + 0.5 * i), 90.0 - i, 1.0, 3.0) for i in range(5)]
    wires = [(line(300.0, 60.0), 40.0, 1.0, 2.0), (line(330.0, 61.0), 38.0, 1.0, 2.0)]
    opts = {"per_direction": 2, "direction_tol_deg": 5.0, "same_tol_px": 4.0}
    got = diverse_lines(road + wires, [], w, h, max_lines=4, **opts)
    assert [c[1] for c in got] == [90.0, 89.0, 40.0, 38.0]
    # A line a candidate already covers is not taken again (the quota counts the lines
    # chosen here, not the candidates).
    got = diverse_lines(road + wires, [road[0][0], wires[0][0]], w, h, max_lines=4, **opts)
    assert [c[1] for c in got] == [89.0, 88.0, 38.0]
    assert diverse_lines(road, [], w, h, max_lines=0, **opts) == []


def test_a_line_found_in_chroma_stays_tracked_on_the_chroma_plane() -> None:
    # TV_VL_0088 (Yetgin-Gerek): the wire is found on the chroma plane only. A sequence
    # made of it (shifted 0.5 px right and 0.25 px down a frame, as a slow pass over it
    # would) is tracked there frame after frame: its dark prior, not confirmed on grey,
    # is measured on the chroma plane. Without that, the track coasts from the second
    # frame on and is lost, and only a new acquisition finds the wire again.
    img = cv2.imread(str(YETGIN / "images" / "TV_VL_0088.png"))
    frames = [cv2.warpAffine(img, np.float32([[1, 0, 0.5 * k], [0, 1, 0.25 * k]]), (128, 128),
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
              for k in range(10)]
    from companion.vision import LineTracker

    measured = []

    def run(params: VisionParams) -> list[tuple[str, bool, str]]:
        tracker, out = LineTracker(), []
        for f in frames:
            det = detect(f, params, prior=tracker.prior, prior_polarity=tracker.prior_polarity)
            track = tracker.update(det)
            out.append((track.status, det.used_prior,
                        det.lines[0].fit.plane if det.lines else ""))
            measured.append(track.measurement)
        return out

    p = VisionParams(objects=False)
    on = run(p)
    first, last = measured[0], measured[-1]
    assert on[0] == ("tracking", False, "chroma")  # acquisition
    assert all(r == ("tracking", True, "chroma") for r in on[1:])
    off = run(replace(p, prior_chroma=False))
    assert off[0] == on[0]
    assert all(status in ("coasting", "lost") and not used for status, used, _ in off[1:])
    # The tracked line moved with the frames (4.5 px right, 2.25 px down by the last):
    # it passes through the first frame's line's middle moved so, the first line not.
    assert first is not None and last is not None
    mid = (0.5 * (first.x1 + first.x2) + 4.5, 0.5 * (first.y1 + first.y2) + 2.25)
    assert abs(first.line.signed_distance_px(*mid)) > 2.0
    assert abs(last.line.signed_distance_px(*mid)) < 1.0
