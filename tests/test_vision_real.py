"""The vision on real photographs (tests/data/real_photos/, licences and changes in its
NOTE.md), scored by ``companion.vision.evaluate`` against the naive pipeline and LSD.

The figures asserted are the ones this detector reaches on these copies (TTPLA top-1
9/9, precision 19/20 = 0.95 since the width test compares footprints, not the fit's
cores (``lines.footprint_px``: a shaded wire's core is its highlight), 18/20 = 0.90
since a thin line down the middle of a band of the other polarity is that band's gap
(``lines._in_band``: 04_585's double yellow stripes), 18/21 = 0.86 since a reported
conductor ends where its own evidence ends (``profiles.conductor_extent``: 04_585's
wires no longer run on through the insulator strings and the pole); 8/9, precision 16/21
= 0.76 since the line integral's lines in directions the other searches left out join
the candidates (``radon.diverse_lines``: the wires over 06_5355's verge; 7/9 and 15/20 =
0.75 before), precision 15/20 since the edge-rim test (``lines.edge_rim``; 15/21
before), after a wide best line at 640 px sent the search to 960 px
(``VisionParams.fine_width_px``; 6/9 and 15/21 before that); Yetgin-Gerek recall 0.88 at
false alarm 0.04 since the line-integral search runs on the chroma plane too
(``radon.chroma_lines``; 0.80 before), 0.86 since the centre wiggle; the wire-free crops
8/20 since the ground between a double marking's stripes is read off its profile
(``lines._between_stripes``: 06_5355's double yellow centre line), 9/20 since the judge
weighs the centre wiggle (``lines.centre_wiggle_px``), 14/20 since the learned judge,
``judge``; the crops of the same scenes seen closer, ttpla_crops/, top-1 18/24 and
precision 29/40 = 0.72 since the painted-band test spares bands that cross surfaces
(``lines.surface_changes``), 17/24 and 29/42 = 0.69 since the centre wiggle, 30/45 =
0.67 since the steady-border
test, ``VisionParams.rim_steady_penalty``: 16/24 and 28/45 before), not all of the
issue's targets (top-1 >= 0.90, precision >= 0.70, presence recall >= 0.90 at false
alarm <= 3 %): see the "Real photographs" section of docs/results.md.
"""

from __future__ import annotations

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
from companion.vision.evaluate import (
    HIT_TOL_DIAG_FRAC,
    evaluate,
    is_hit,
    load_folder,
    mask_distance,
    split_half,
)
from companion.vision.imageline import ImageLine
from companion.vision.lines import _between_stripes, edge_rim, score_lines, side_steadiness
from companion.vision.params import VisionParams
from companion.vision.profiles import ProfileFit, conductor_extent, measure_lines

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "real_photos"


@pytest.fixture(scope="module")
def ttpla() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "ttpla")).items()}


@pytest.fixture(scope="module")
def yetgin() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "yetgin_gerek")).items()}


def test_ttpla_masks_top1_and_precision_ahead_of_the_baselines(ttpla: dict) -> None:
    ours, naive, lsd = ttpla["ours"], ttpla["naive"], ttpla["lsd"]
    assert ours["masked_images"] == 9
    assert ours["top1_hit_rate"] >= 9 / 9 - 1e-9
    assert ours["top1_hit_rate"] > max(naive["top1_hit_rate"], lsd["top1_hit_rate"])
    assert ours["precision"] >= 19 / 20 - 1e-9
    assert ours["precision"] > max(naive["precision"], lsd["precision"])
    # Few lines an image, every one of them a claim (naive reports dozens).
    assert ours["lines_per_image"] <= 3 < naive["lines_per_image"]
    assert ours["presence_recall"] == 1.0


def test_yetgin_gerek_presence_at_a_low_false_alarm_rate(yetgin: dict) -> None:
    ours, naive, lsd = yetgin["ours"], yetgin["naive"], yetgin["lsd"]
    assert ours["positives"] == 50 and ours["negatives"] == 50
    assert ours["presence_recall"] >= 0.86
    assert ours["presence_recall"] > lsd["presence_recall"]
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
    # The same candidates, found and fitted at 640 px, scaled back (their order is the
    # judge's, which measures the centre wiggle on the frame as given: 960 px for b).
    assert a.candidates and len(a.candidates) == len(b.candidates)
    k = 960 / 640
    big = sorted(((k * d.x1 + 0.5 * (k - 1), k * d.y1 + 0.5 * (k - 1), d.theta_rad, d.polarity)
                  for d in a.candidates), key=lambda t: (t[2], t[0], t[1]))
    got = sorted(((d.x1, d.y1, d.theta_rad, d.polarity) for d in b.candidates),
                 key=lambda t: (t[2], t[0], t[1]))
    for (xa, ya, ta, pa), (xb, yb, tb, pb) in zip(big, got, strict=True):
        assert abs(ta - tb) < 1e-6 and pa == pb
        assert math.hypot(xa - xb, ya - yb) < 1e-3
    assert b.lines and {d.line for d in b.lines} <= {d.line for d in b.candidates}


def _ttpla_image(stem: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A TTPLA copy's image, its distance to the nearest cable pixel, the hit tolerance."""
    sample = next(s for s in load_folder(DATA / "ttpla") if s.path.stem == stem)
    img = cv2.imread(str(sample.path))
    return (img, mask_distance(sample, img.shape[:2]),
            HIT_TOL_DIAG_FRAC * math.hypot(img.shape[1], img.shape[0]))


def test_a_wide_best_line_at_640_px_sends_the_search_to_the_finer_width() -> None:
    # 08_1890: the conductors run over dry brush into a wooden pole. At 640 px the best
    # line is the pole (a bright band 13 px wide, 2 % of the width: no conductor at a safe
    # distance); at 960 px the thin conductor over the brush keeps its contrast.
    img, dist, tol = _ttpla_image("08_1890")
    p = VisionParams(objects=False)
    # (The trigger reads the hand-written best line, judge or not: the judge vetoes the
    # pole, but was trained on the frames that trigger gave.)
    coarse = detect(img, replace(p, fine_width_px=0, judge=False))
    assert coarse.lines and coarse.lines[0].width_px > p.fine_trigger_width_frac * 960
    assert not is_hit(coarse.lines[0].fit.segment, dist, tol)
    assert not detect(img, replace(p, fine_width_px=0)).lines
    fine = detect(img, p)
    assert fine.lines and fine.lines[0].width_px <= p.fine_trigger_width_frac * 960
    assert is_hit(fine.lines[0].fit.segment, dist, tol)
    # A thin best line at 640 px is kept as it is (no second search).
    thin_img = cv2.imread(str(DATA / "ttpla" / "images" / "04_2220.jpg"))
    a, b = detect(thin_img, p), detect(thin_img, replace(p, fine_width_px=0))
    assert [ln.line for ln in a.lines] == [ln.line for ln in b.lines]
    for bad in (0.0, -0.01, 1.5, float("nan")):
        with pytest.raises(ValueError, match="fine_trigger_width_frac"):
            VisionParams(fine_trigger_width_frac=bad)
    with pytest.raises(ValueError, match="fine_width_px"):
        VisionParams(fine_width_px=-1)


def test_evaluate_cli_prints_the_three_detectors_and_refuses_bad_folders(tmp_path: Path) -> None:
    # (The figures themselves are asserted in-process above: the command runs on three
    # frames of each label in each half of the Yetgin-Gerek copy.)
    source = DATA / "yetgin_gerek"
    picked: dict[tuple[str, bool], list] = {}
    for sample in load_folder(source):
        picked.setdefault((split_half(sample), sample.has_wire), []).append(sample)
    folder = tmp_path / "subset"
    (folder / "images").mkdir(parents=True)
    rows = ["file,has_power_line"]
    for group in picked.values():
        for sample in group[:3]:
            shutil.copy(sample.path, folder / "images" / sample.path.name)
            rows.append(f"{sample.path.name},{int(sample.has_wire)}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    assert len(picked) == 4 and len(rows) == 13
    out = subprocess.run([sys.executable, "-m", "companion.vision.evaluate",
                          str(folder), "--json", "--halves"],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    result = json.loads(out)
    figures = result[str(folder)]
    assert set(figures) == {"ours", "naive", "lsd"}
    assert figures["ours"]["negatives"] == 6 and figures["ours"]["positives"] == 6
    # The tuning and held-out halves split the folder.
    halves = [result[f"{folder}:{h}"]["ours"] for h in ("tuning", "held-out")]
    assert [(h["positives"], h["negatives"]) for h in halves] == [(3, 3), (3, 3)]
    (tmp_path / "empty").mkdir()
    bad = subprocess.run([sys.executable, "-m", "companion.vision.evaluate",
                          str(tmp_path / "empty")], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "no labels.csv" in bad.stderr


def _ground(rng: np.random.Generator, h: int, w: int, level: float) -> np.ndarray:
    g = level + rng.normal(0.0, 4.0, (h, w))
    return cv2.GaussianBlur(g, (0, 0), 1.0)


def test_a_ridge_among_parallel_ridges_is_texture_a_lone_wire_is_not() -> None:
    # Shingle courses (dark lines every 6 px over a brighter roof: four more within the
    # +-14 px cross profile at this width) on the left, one dark wire over plain
    # ground on the right, both vertical, at 320 x 240.
    rng = np.random.default_rng(5)
    h, w = 240, 320
    img = _ground(rng, h, w, 150.0)
    for x in range(20, 140, 6):
        img[:, x:x + 2] -= 45.0 if x == 74 else 40.0  # (the one measured a bit darker)
    img[:, 230:232] -= 40.0
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    fits = measure_lines(bgr, [ImageLine.from_points((74.5, 0.0), (74.5, 239.0), w, h),
                               ImageLine.from_points((230.5, 0.0), (230.5, 239.0), w, h)],
                         VisionParams())
    shingle, wire = fits
    assert shingle is not None and wire is not None
    assert shingle.polarity == wire.polarity == -1
    assert shingle.texture >= VisionParams().texture_min_ridges
    assert wire.texture == 0
    scored = score_lines(bgr, [(shingle.line, 1), (wire.line, 1)], VisionParams(),
                         colour=False)
    best = scored[0]
    assert abs(0.5 * (best.x1 + best.x2) - 230.5) < 2.0
    shingle_line = next(d for d in scored if abs(0.5 * (d.x1 + d.x2) - 74.5) < 4.0)
    assert shingle_line.confidence < 0.5 * best.confidence


def test_the_bright_gap_between_two_dark_wires_is_not_a_line() -> None:
    # Two dark wires 10 px apart against a bright, plain sky: the sky between them is a
    # bright ridge with dark flanks. Only dark lines are reported, the gap is not.
    rng = np.random.default_rng(6)
    h, w = 240, 320
    img = _ground(rng, h, w, 200.0)
    img[:, 150:152] -= 80.0
    img[:, 162:164] -= 80.0
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    det = detect(bgr, VisionParams(objects=False))
    assert det.lines
    assert all(ln.polarity == -1 for ln in det.lines)
    on_wire = [ln for ln in det.lines if min(abs(ln.x1 - 150.5), abs(ln.x1 - 162.5)) < 1.5
               and abs(ln.x2 - ln.x1) < 1.5]
    assert len(on_wire) == 2
    gap = [c for c in det.candidates if c.polarity > 0 and abs(0.5 * (c.x1 + c.x2) - 156.5) < 3]
    assert gap and all(c.confidence < VisionParams().min_confidence for c in gap)


def test_a_conductor_ends_where_its_evidence_ends_not_through_the_insulators() -> None:
    # A bright wire ends at x = 200 at an insulator string (discs 12 px across and 3 px
    # along, a thin rod between them) leading to a pole: the profile fit's stations find
    # a ridge on the rod and the discs' edges, so its segment runs on to the pole; the
    # conductor's own evidence (a thin ridge at nearly every pixel) ends at the wire's end.
    # The same wire across the whole frame keeps its whole segment.
    rng = np.random.default_rng(3)
    h, w = 240, 320
    p = VisionParams()
    line = ImageLine.from_points((0.0, 119.5), (319.0, 119.5), w, h)
    ends = []
    for ending in (True, False):
        img = _ground(rng, h, w, 100.0)
        img[119:121, : 200 if ending else w] += 60.0
        if ending:
            for x0 in range(200, 262, 6):
                img[114:126, x0:x0 + 3] += 90.0
                img[119:121, x0 + 3:x0 + 6] += 40.0
            img[:, 262:282] += 70.0
        bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        fit = next(f for f in measure_lines(bgr, [line], p, both_polarities=True)
                   if f is not None and f.polarity > 0)
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
        ends.append((fit.segment[2], conductor_extent(grey, fit, p)))
    (fit_end, end), (full_fit_end, full_end) = ends
    assert fit_end > 240.0  # (the fit's segment: through the insulator string)
    assert 198.0 <= end[2] <= 210.0 and end[0] < 5.0
    assert full_fit_end > 310.0 and full_end[2] == pytest.approx(full_fit_end, abs=1.0)


@pytest.mark.parametrize("beyond", ["hardware", "occluded"])
def test_a_conductor_is_cut_at_a_structure_in_line_with_it_not_at_a_gap(beyond: str) -> None:
    # A dead end, as on the TTPLA crops of 04_585: a bright wire from x = 0 to 170, an
    # insulator string (discs 14 px across, 4 px along, 2 px apart) to x = 230, then the
    # clamp and the next span's hardware, a thin bright ridge again, to x = 300. Both ends
    # are conductor-like, so trimming the ends alone kept the string inside the line; the
    # structure (no thin ridge, a wider one dominating) cuts it, the wire's side kept (the
    # most conductor-like stations). The same wire merely faint over a bright patch there
    # (no ridge, no wider one: occluded, not a structure) keeps its whole extent.
    rng = np.random.default_rng(5)
    h, w = 240, 320
    p = VisionParams()
    line = ImageLine.from_points((0.0, 119.5), (319.0, 119.5), w, h)
    img = _ground(rng, h, w, 100.0)
    img[119:121, :170] += 60.0
    img[119:121, 230:300] += 60.0
    if beyond == "hardware":
        for x0 in range(170, 230, 6):
            img[113:127, x0:x0 + 4] += 90.0
    else:
        img[100:140, 170:230] += 60.0  # a bright patch that hides the wire
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    fit = next(f for f in measure_lines(bgr, [line], p, both_polarities=True)
               if f is not None and f.polarity > 0)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    end = conductor_extent(grey, fit, p)
    assert end[0] < 5.0
    if beyond == "hardware":
        assert 165.0 <= end[2] <= 180.0, end
    else:
        assert end[2] > 290.0, end


def test_the_gap_of_a_double_stripe_is_not_a_dark_wire() -> None:
    # A double yellow centre line at 640 px (two stripes 4 px wide, 2 px apart) over grey
    # asphalt, as on TTPLA 04_585: the asphalt between the stripes is a thin dark ridge
    # with the paint for flanks, and the stripes, judged paint, are no gap's sides; the
    # band they make (10 px, a paint reject) is what is there. Without ``_in_band`` that
    # gap is the best line (0.82). A dark wire of the same width over the same asphalt
    # beside them is the one reported.
    rng = np.random.default_rng(8)
    h, w = 360, 640
    bgr = np.repeat(_ground(rng, h, w, 60.0)[:, :, None], 3, axis=2)
    for x0 in (300, 306):
        bgr[:, x0:x0 + 4] = bgr[:, x0:x0 + 4] * 0.3 + np.array([20.0, 170.0, 200.0])
    bgr[:, 450:452] -= 35.0
    det = detect(np.clip(bgr, 0, 255).astype(np.uint8), VisionParams(objects=False))
    p = VisionParams()
    gap = [c for c in det.candidates if c.polarity < 0 and abs(0.5 * (c.x1 + c.x2) - 304.5) < 2]
    assert gap and all(c.confidence < p.min_confidence for c in gap)
    assert len(det.lines) == 1 and det.lines[0].polarity < 0
    assert abs(0.5 * (det.lines[0].x1 + det.lines[0].x2) - 450.5) < 2.0


def _dark_fit(grey: np.ndarray, x: float, width_px: float, contrast: float) -> ProfileFit:
    """A dark ridge of that width and contrast fitted on the vertical line at column x of
    a grey scene."""
    h, w = grey.shape
    line = ImageLine.from_points((x, 0.0), (x, h - 1.0), w, h)
    assert line is not None
    return ProfileFit(line=line, polarity=-1, width_px=width_px, contrast=contrast,
                      noise=2.0, snr=contrast / 2.0, coverage=1.0, residual_px=0.0,
                      core_bgr=(0.0, 0.0, 0.0), flank_bgr=(0.0, 0.0, 0.0),
                      segment=(x, 0.0, x, h - 1.0))


@pytest.mark.parametrize("gap_px, stripe_px", [(4, 6), (3, 5), (6, 8)])
def test_the_ground_between_two_stripes_is_no_dark_wire(gap_px: int, stripe_px: int) -> None:
    # TTPLA 06_5355's double yellow centre line at 640 px: stripes 6 px, gap 4 px, the
    # gap a dark ridge at confidence 0.94 (a wire-free crop's false alarm) while the
    # stripes, rejected as paint, were neither a band for ``_in_band`` nor a pair of
    # sides for ``_is_gap``. ``lines._between_stripes`` reads the profile itself: the
    # ground beyond each stripe is the gap's own.
    rng = np.random.default_rng(11)
    h, w = 360, 640
    g = _ground(rng, h, w, 70.0)
    x0 = 320 - gap_px // 2 - stripe_px
    g[:, x0:x0 + stripe_px] += 120.0
    g[:, x0 + stripe_px + gap_px:x0 + 2 * stripe_px + gap_px] += 120.0
    centre = x0 + stripe_px + 0.5 * (gap_px - 1)
    assert _between_stripes(g.astype(np.float32), _dark_fit(g, centre, gap_px, 120.0), 2.0)
    bgr = cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    det = detect(bgr, VisionParams(objects=False))
    assert not [d for d in det.lines if d.polarity < 0 and abs(0.5 * (d.x1 + d.x2) - centre) < 3]


def test_a_bundle_against_the_sky_or_a_wire_beside_one_stripe_is_no_such_gap() -> None:
    rng = np.random.default_rng(12)
    h, w = 360, 640
    # Three dark wires 2 px wide, 5 px apart, against a bright sky: the middle one has
    # bright gaps on both sides, but beyond them its neighbours, then the sky again.
    sky = _ground(rng, h, w, 200.0)
    for x0 in (314, 319, 324):
        sky[:, x0:x0 + 2] -= 120.0
    assert not _between_stripes(sky.astype(np.float32), _dark_fit(sky, 319.5, 2.0, 120.0), 2.0)
    # A lone dark wire over asphalt; one beside a single bright stripe (a kerb's top).
    g = _ground(rng, h, w, 110.0)
    g[:, 200:202] -= 50.0
    g[:, 400:402] -= 50.0
    g[:, 403:410] += 100.0
    for x in (200.5, 400.5):
        assert not _between_stripes(g.astype(np.float32), _dark_fit(g, x, 2.0, 50.0), 2.0)


def test_paint_thresholds_hold_leave_one_image_out(capsys: pytest.CaptureFixture[str]) -> None:
    # The plateau threshold chosen from the other 8 TTPLA images alone scores each one
    # as the default does: 9/9 top-1 and 19/20 precision (``check_paint``; 18/20 before
    # the width test compared footprints rather than cores, 18/21 before
    # the asphalt between 04_585's double yellow stripes was taken for their gap; 8/9 and 16/21
    # before a reported conductor ended where its evidence ends (04_585's wires ran on
    # through the insulators and the pole), 7/9 and 15/20 before the line integral's
    # cross-direction candidates, 15/21 before the edge-rim test took a roof's parapet
    # off 06_5355).
    from companion.vision.check_paint import main
    assert main([str(DATA / "ttpla")]) == 0
    out = capsys.readouterr().out
    assert "leave-one-image-out: top-1 9/9" in out
    assert "precision 19/20" in out
    # And the edge-rim threshold chosen likewise (3 x the other images' wires' highest
    # rim, about 0.9 against the default 3): the same figures.
    assert "edge rim leave-one-image-out: top-1 9/9 = 1.00, precision 19/20" in out


@pytest.fixture(scope="module")
def crops() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "ttpla_crops")).items()}


def test_ttpla_crops_seen_closer_ahead_of_the_baselines(crops: dict) -> None:
    # 24 windows of the TTPLA 3840 px frames that the cables cross, at 640 px
    # (tools/make_wire_crops.py): the same scenes 2-4 times closer than ttpla/, kerbs,
    # parking stripes, poles and insulator strings filling more of the frame. Ours: top-1
    # 18/24, precision 29/40 = 0.72, top-1 under the target (0.90): what the nine
    # full frames' 9/9 does not show (17/24 and 29/42 before the painted-band test spared
    # bands that cross surfaces, 30/45 before the judge weighed the centre wiggle).
    # Asserted so that they can only rise, and ahead of both baselines (naive 7/24 and
    # 0.17, LSD 7/24 and 0.56).
    ours, naive, lsd = crops["ours"], crops["naive"], crops["lsd"]
    assert ours["masked_images"] == 24
    assert ours["top1_hit_rate"] >= 18 / 24 - 1e-9
    assert ours["precision"] >= 29 / 40 - 1e-9
    for key in ("top1_hit_rate", "precision"):
        assert ours[key] > max(naive[key], lsd[key]), key
    # The steady-border test earns its place here (its kerbs): 16/24, 27/41 without it.
    off = evaluate(load_folder(DATA / "ttpla_crops"), ("ours",),
                   params=VisionParams(rim_steady_penalty=0.0))["ours"].figures()
    assert off["top1_hit_rate"] < ours["top1_hit_rate"]
    assert off["precision"] < ours["precision"]


@pytest.fixture(scope="module")
def wirefree() -> dict:
    return {m: s.figures() for m, s in evaluate(load_folder(DATA / "ttpla_wirefree")).items()}


def test_wire_free_crops_of_urban_frames_false_alarm(wirefree: dict) -> None:
    # 20 wire-free windows of the TTPLA 3840 px frames (tools/make_wirefree_crops.py):
    # markings, kerbs, parapets, poles, cables' shadows. Ours reports a line in 8 of 20
    # (9 before the gap of a double marking was read off its profile, 14 before the
    # judge weighed the centre wiggle; 15 without the learned judge, 18 without it and
    # the edge-rim test), fewer than the naive pipeline (14), more than LSD
    # (7): the figure a recall-first detector pays on urban ground, asserted so it can
    # only fall. (The judge was trained on the 177 crops these 20 are taken from: its
    # cross-validated figure on them is 0.36, 0.62 without it, 0.59 without the wiggle.)
    ours = wirefree["ours"]
    assert ours["negatives"] == 20 and ours["positives"] == 0
    assert ours["false_alarm_rate"] <= 8 / 20 + 1e-9
    folder = load_folder(DATA / "ttpla_wirefree")
    hand = evaluate(folder, ("ours",), params=VisionParams(judge=False))["ours"].figures()
    assert hand["false_alarm_rate"] > ours["false_alarm_rate"]
    off = evaluate(folder, ("ours",), params=VisionParams(judge=False, rim_penalty=0.0))
    assert off["ours"].figures()["false_alarm_rate"] > hand["false_alarm_rate"]


def test_edge_rim_tells_a_wire_over_one_surface_from_a_border_of_two() -> None:
    h, w = 240, 320
    line = ImageLine.from_normal(159.5, 0.0, w, h)
    assert line is not None
    p = VisionParams()

    def scene(step: float, depth: float) -> np.ndarray:
        img = np.random.default_rng(3).normal(110.0, 1.0, (h, w))
        img[:, 160:] += step  # two surfaces (a road, a roof) bordering at x = 160, or one
        img[:, 159:161] -= depth  # a dark 2 px line on x = 159.5
        return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)

    # A wire over one surface; a faint dark rim along a border (the ridge filters see a
    # ridge); a strong wire right over a border (its contrast dwarfs the step).
    bgr = [scene(0.0, 8.0), scene(80.0, 8.0), scene(60.0, 40.0)]
    fits = [measure_lines(b, [line], p)[0] for b in bgr]
    assert all(f is not None and f.polarity < 0 for f in fits)
    rims = [edge_rim(cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(np.float32), f)
            for b, f in zip(bgr, fits, strict=True)]
    assert rims[0] < 0.3 and rims[1] > p.rim_hi and rims[2] < p.rim_lo
    # At acquisition the border's line loses its confidence, the wires keep theirs (the
    # rim test alone: the steady-border test, below, is off here).
    rim_only = replace(p, rim_steady_penalty=0.0)
    conf = [score_lines(b, [(line, 0)], rim_only)[0].confidence for b in bgr]
    off = [score_lines(b, [(line, 0)], replace(rim_only, rim_penalty=0.0))[0].confidence
           for b in bgr]
    assert conf[0] == off[0] >= p.min_confidence and conf[2] == off[2] >= p.min_confidence
    assert conf[1] < p.min_confidence <= off[1]
    # The steady-border test (VisionParams.rim_steady_penalty): the strong wire lying
    # right along the border for the frame's whole length looks like the border, and
    # loses part of its confidence, not all: it stays reported (ranked after a wire over
    # one ground); the wire over one surface keeps all of its.
    steady = [score_lines(b, [(line, 0)], p)[0].confidence for b in bgr]
    assert steady[0] == conf[0]
    assert p.min_confidence <= steady[2] <= (1.0 - p.rim_steady_penalty) * conf[2] + 1e-9
    for bad in ({"rim_penalty": 1.5}, {"rim_penalty": -0.1}, {"rim_lo": 5.0, "rim_hi": 4.0}):
        with pytest.raises(ValueError, match="rim_"):
            VisionParams(**bad)


def test_a_steady_border_is_not_a_wire_a_wire_over_textured_ground_is() -> None:
    # (VisionParams.rim_steady_penalty, see there.) A dark 2 px line on x = 159.5
    # at 320 x 240 with an edge rim of 1 to 3 (under rim_lo: the rim ramp alone lets it
    # through): once along the border of two surfaces (the right side 16 levels
    # brighter, and greener, all along: a roof's edge), once over textured ground whose
    # patches make either side brighter by turns (rocks).
    h, w = 240, 320
    line = ImageLine.from_normal(159.5, 0.0, w, h)
    assert line is not None
    p = VisionParams()

    def scene(patches: bool) -> np.ndarray:
        rng = np.random.default_rng(4)
        img = rng.normal(110.0, 1.0, (h, w, 3))
        if patches:
            for y0 in range(0, h, 12):  # 12 px patches: one side 16 levels over the other
                s = rng.choice([-8.0, 8.0])
                img[y0:y0 + 12, :159] += s
                img[y0:y0 + 12, 161:] -= s
                img[y0:y0 + 12, 159:161] -= 16.0 + abs(s)  # 16 under the darker side
        else:
            img[:, 160:] += (16.0, 24.0, 16.0)  # BGR: brighter and greener
            img[:, 159:161] -= 16.0
        return np.clip(img, 0, 255).astype(np.uint8)

    border, rocks = scene(False), scene(True)
    lab = [cv2.cvtColor(b.astype(np.float32) / 255.0, cv2.COLOR_BGR2Lab) for b in (border, rocks)]
    fits = [measure_lines(b, [line], p)[0] for b in (border, rocks)]
    assert all(f is not None and f.polarity < 0 for f in fits)
    grey = [cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(np.float32) for b in (border, rocks)]
    rims = [edge_rim(g, f) for g, f in zip(grey, fits, strict=True)]
    assert all(p.rim_steady_min <= r < p.rim_lo for r in rims), rims
    steady = [side_steadiness(la, f) for la, f in zip(lab, fits, strict=True)]
    assert steady[0] > p.rim_steady_z_hi and steady[1] < p.rim_steady_z_lo, steady
    # At acquisition the border loses the test's full factor, the wire over rocks none.
    conf = [score_lines(b, [(line, 0)], p)[0].confidence for b in (border, rocks)]
    off = [score_lines(b, [(line, 0)], VisionParams(rim_steady_penalty=0.0))[0].confidence
           for b in (border, rocks)]
    assert conf[0] == pytest.approx((1.0 - p.rim_steady_penalty) * off[0])
    assert conf[1] == off[1] >= p.min_confidence
    for bad in ({"rim_steady_min": -1.0}, {"rim_steady_z_lo": 5.0, "rim_steady_z_hi": 4.0},
                {"rim_steady_penalty": 1.5}, {"rim_steady_penalty": -0.1}):
        with pytest.raises(ValueError, match="rim_steady"):
            VisionParams(**bad)


def test_wire_free_crops_keep_clear_of_every_masked_wire(tmp_path: Path) -> None:
    from tools.make_wirefree_crops import CLEARANCE_PX
    src = tmp_path / "src"
    (src / "images").mkdir(parents=True)
    (src / "cable_masks").mkdir()
    img = np.full((1440, 1920, 3), 120, np.uint8)
    mask = np.zeros((1440, 1920), np.uint8)
    cv2.line(mask, (0, 300), (1919, 420), 255, 3)
    cv2.imwrite(str(src / "images" / "a.jpg"), img)
    cv2.imwrite(str(src / "cable_masks" / "a.png"), mask)
    out = tmp_path / "out"
    subprocess.run([sys.executable, "tools/make_wirefree_crops.py", str(src), str(out)],
                   check=True, cwd=ROOT, capture_output=True)
    samples = load_folder(out)
    assert samples and all(not s.has_wire for s in samples)
    dist = cv2.distanceTransform(np.where(mask > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
    for s in samples:
        cw, x, y = (int(v) for v in s.path.stem.split("_")[1:])
        assert cw in (1280, 960)
        assert dist[y:y + cw * 9 // 16, x:x + cw].min() >= CLEARANCE_PX
    # Windows below the wire are clear of it; none crosses it.
    assert any(int(s.path.stem.split("_")[3]) >= 720 for s in samples)


@pytest.mark.parametrize("sample", [0, 3])
def test_wire_crops_are_the_windows_a_wire_crosses_with_their_masks(tmp_path: Path,
                                                                    sample: int) -> None:
    from tools.make_wire_crops import CROP_WIDTHS_PX, CROSSING_FRAC
    src = tmp_path / "src"
    (src / "images").mkdir(parents=True)
    (src / "cable_masks").mkdir()
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (2160, 3840, 3), dtype=np.uint8)
    mask = np.zeros((2160, 3840), np.uint8)
    cv2.line(mask, (0, 300), (3839, 420), 255, 5)  # across the top of the frame
    img[mask > 0] = 255
    cv2.imwrite(str(src / "images" / "a.png"), img)
    cv2.imwrite(str(src / "cable_masks" / "a.png"), mask)
    out = tmp_path / "out"
    args = ["--sample", str(sample)] if sample else []
    subprocess.run([sys.executable, "tools/make_wire_crops.py", str(src), str(out), *args],
                   check=True, cwd=ROOT, capture_output=True)
    samples = load_folder(out)
    assert samples and all(s.has_wire and s.mask_path is not None for s in samples)
    if sample:
        assert len(samples) == sample
    widths = set()
    for s in samples:
        cw, x, y = (int(v) for v in s.path.stem.split("_")[1:])
        widths.add(cw)
        ch = cw * 9 // 16
        window = mask[y:y + ch, x:x + cw] > 0
        assert window.any(axis=0).mean() >= CROSSING_FRAC  # the wire crosses it
        crop = cv2.imread(str(s.path))
        crop_mask = cv2.imread(str(s.mask_path), cv2.IMREAD_GRAYSCALE)
        assert crop.shape[:2] == crop_mask.shape == ((360, 640) if sample else (ch, cw))
        if not sample:  # at full resolution: the source's pixels and mask, cropped
            assert np.array_equal(crop, img[y:y + ch, x:x + cw])
            assert np.array_equal(crop_mask > 0, window)
        else:  # downscaled: the wire still where the mask says
            assert crop_mask.any(axis=1).sum() >= 1 and crop_mask.any(axis=0).mean() > 0.95
    # Windows below the wire (y >= 720 and more) are not crossed: none of them is a crop.
    assert all(int(s.path.stem.split("_")[3]) < 420 for s in samples)
    # Every zoom (a sample takes them in turn, windows that overlap none taken first).
    assert widths == set(CROP_WIDTHS_PX) if not sample else len(widths) > 1


def test_a_faint_wire_across_a_roads_markings_becomes_a_candidate() -> None:
    # 06_5355: thin bright wires over the grass verge, beside a road whose lane edges,
    # kerbs and centre lines are long parallel lines in another direction. They outvote
    # the wires in the ridge search (no candidate on a wire at all) and in the line
    # integral (its 7th, 11th, 12th lines): the direction quota of radon.diverse_lines
    # lets the integral's wire lines through, and the wire is the frame's top line.
    img, dist, tol = _ttpla_image("06_5355")
    p = VisionParams(objects=False)
    on = detect(img, p)
    off = detect(img, replace(p, radon_cross_lines=0))
    assert not any(is_hit(c.fit.segment, dist, tol) for c in off.candidates)
    assert on.lines and is_hit(on.lines[0].fit.segment, dist, tol)
    for bad in ({"radon_cross_lines": -1}, {"radon_cross_per_direction": 1.5},
                {"radon_cross_direction_tol_deg": 0.0}, {"radon_cross_max_width_px": 0.0},
                {"radon_cross_max_rim": -1.0}):
        with pytest.raises(ValueError, match="radon_cross_"):
            VisionParams(**bad)
