"""Score the vision pipeline against the renderer's ground truth.

    .venv/bin/python -m lockstep.vision_score [--frames N] [--out scores.csv]

For each bundled world and pose set, renders N frames along the inspection path
(y from 0 to 1.5 m at 1.5 m; "level": over the line, level, facing +y; "perturbed":
a smooth wobble of up to 0.12 m sideways, 3 deg of roll and pitch, 6 deg of yaw and
5 cm of height), runs ``detect`` per frame ("frame": no prior) and with the
``LineTracker`` prior ("tracked": the detection the tracker associated), and compares
with the truth of conductor 0 (the one under the path):

- line angle error (deg) and offset error (px: the larger distance of the truth
  segment's two ends from the detected line), median and 95th percentile, and the
  share of frames within the stated tolerances (3 px and 2 deg);
- lateral offset and heading error of ``line_geometry`` (true pose, line height
  0.6 m) against the geometric truth, median and 95th percentile;
- foreign objects: a detection is a true positive when its box overlaps a visible
  truth object's silhouette box with IoU >= 0.3 (truth objects whose visible box is
  under 8 px on a side are not counted either way); precision, recall, and the share
  of true positives with the right on-line decision.

This is a script (it imports the SITL renderer), not flight code.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.vision.geometry import line_geometry
from companion.vision.imageline import ImageLine, angle_difference_rad
from companion.vision.objects import DetectedObject
from companion.vision.pipeline import detect
from companion.vision.tracking import LineTracker
from missions.frames import quat_from_euler, quat_to_rotmat

WORLDS = ("scenario1", "scenario2", "scenario2_off_line", "scenario2_low_light", "sagging",
          "two_conductors")
POSE_SETS = ("level", "perturbed")
LINE_TOL_PX = 3.0
LINE_TOL_DEG = 2.0
IOU_MIN = 0.3
MIN_TRUTH_SIDE_PX = 8.0


def path_poses(n: int, pose_set: str, *, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Vehicle poses (position ENU, quaternion wxyz) along the inspection leg.

    "level": over the line at 1.5 m, level, facing +y. "perturbed": a smooth wobble
    (random phases from ``seed``) of up to 0.12 m sideways, 5 cm in height, 3 deg of
    roll and pitch and 6 deg of yaw, as a vehicle holding the line would fly.
    """
    if pose_set not in POSE_SETS:
        raise ValueError(f"unknown pose set {pose_set!r}")
    ph = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, 5)
    out = []
    for i in range(n):
        s = i / max(1, n - 1)
        pos = np.array([1.2, 1.5 * s, 1.5])
        roll = pitch = 0.0
        yaw = math.pi / 2
        if pose_set == "perturbed":
            pos[0] += 0.12 * math.sin(2 * math.pi * 1.1 * s + ph[0])
            pos[2] += 0.05 * math.sin(2 * math.pi * 0.7 * s + ph[1])
            roll = math.radians(3.0) * math.sin(2 * math.pi * 1.7 * s + ph[2])
            pitch = math.radians(3.0) * math.sin(2 * math.pi * 1.3 * s + ph[3])
            yaw += math.radians(6.0) * math.sin(2 * math.pi * 0.9 * s + ph[4])
        out.append((pos, quat_from_euler(roll, pitch, yaw)))
    return out


def truth_line_pose(start_m: tuple[float, float, float], end_m: tuple[float, float, float],
                    pos: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """True (lateral offset m, heading error rad) of a vehicle from a straight line, with
    the conventions of ``companion.vision.geometry``."""
    a = np.array(start_m[:2])
    d = np.array(end_m[:2]) - a
    d = d / np.linalg.norm(d)
    fwd = quat_to_rotmat(q)[:, 0][:2]
    if float(d @ fwd) < 0:
        d = -d
    right = np.array([d[1], -d[0]])
    offset = float((pos[:2] - a) @ right)
    heading = angle_difference_rad(math.atan2(d[1], d[0]), math.atan2(fwd[1], fwd[0]))
    return offset, heading


def line_errors(line: ImageLine, p0: tuple[float, float],
                p1: tuple[float, float], truth_angle_rad: float) -> tuple[float, float]:
    """(offset error px, angle error rad) of a detected line against a truth segment."""
    off = max(abs(line.signed_distance_px(*p0)), abs(line.signed_distance_px(*p1)))
    return off, abs(angle_difference_rad(truth_angle_rad, line.angle_rad))


def iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """IoU of boxes (u0, v0, u1, v1)."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@dataclass
class Tally:
    frames: int = 0
    found: int = 0
    within: int = 0
    angle_deg: list[float] | None = None
    offset_px: list[float] | None = None
    lateral_cm: list[float] | None = None
    heading_deg: list[float] | None = None
    tp: int = 0
    fp: int = 0
    fn: int = 0
    on_line_ok: int = 0

    def __post_init__(self) -> None:
        self.angle_deg, self.offset_px, self.lateral_cm, self.heading_deg = [], [], [], []


def score_frame(t: Tally, line: ImageLine | None, objects: tuple[DetectedObject, ...], truth,
                world, pos: np.ndarray, q: np.ndarray, camera) -> None:
    """Accumulate one frame's line and object scores."""
    t.frames += 1
    c0 = truth.conductors[0]
    if line is not None and c0.visible:
        t.found += 1
        off, ang = line_errors(line, c0.p0_px, c0.p1_px, c0.angle_rad)
        t.offset_px.append(off)
        t.angle_deg.append(math.degrees(ang))
        if off <= LINE_TOL_PX and math.degrees(ang) <= LINE_TOL_DEG:
            t.within += 1
        est = line_geometry(line, camera, pos, q, line_height_m=0.6)
        if est is not None:
            cond = world.conductors[0]
            lat, head = truth_line_pose(cond.start_m, cond.end_m, pos, q)
            t.lateral_cm.append(100.0 * abs(est.lateral_offset_m - lat))
            t.heading_deg.append(math.degrees(abs(angle_difference_rad(
                head, est.heading_error_rad))))
    truths = []
    for o in truth.objects:
        b = o.silhouette_bbox_px
        if o.visible and b is not None:
            big = (b[2] - b[0]) >= MIN_TRUTH_SIDE_PX and (b[3] - b[1]) >= MIN_TRUTH_SIDE_PX
            truths.append((b, o.on_line, big))
    used = set()
    for d in objects:
        box = (d.x - 0.5, d.y - 0.5, d.x + d.w - 0.5, d.y + d.h - 0.5)
        best_i, best_iou = None, 0.0
        for i, (b, _on, _big) in enumerate(truths):
            v = iou(box, b)
            if v > best_iou and i not in used:
                best_i, best_iou = i, v
        if best_i is not None and best_iou >= IOU_MIN:
            used.add(best_i)
            if truths[best_i][2]:
                t.tp += 1
                t.on_line_ok += int(d.on_line == truths[best_i][1])
        elif best_i is None or truths[best_i][2] or best_iou == 0.0:
            t.fp += 1
    t.fn += sum(1 for i, (_b, _on, big) in enumerate(truths) if big and i not in used)


def _pct(v: list[float], p: float) -> float:
    return float(np.percentile(v, p)) if v else math.nan


def summarise(name: str, mode: str, t: Tally) -> dict:
    prec = t.tp / (t.tp + t.fp) if t.tp + t.fp else math.nan
    rec = t.tp / (t.tp + t.fn) if t.tp + t.fn else math.nan
    return {
        "condition": name, "mode": mode, "frames": t.frames,
        "line_found_pct": 100.0 * t.found / max(t.frames, 1),
        "within_tol_pct": 100.0 * t.within / max(t.frames, 1),
        "angle_err_med_deg": _pct(t.angle_deg, 50), "angle_err_p95_deg": _pct(t.angle_deg, 95),
        "offset_err_med_px": _pct(t.offset_px, 50), "offset_err_p95_px": _pct(t.offset_px, 95),
        "lateral_err_med_cm": _pct(t.lateral_cm, 50), "lateral_err_p95_cm": _pct(t.lateral_cm, 95),
        "heading_err_med_deg": _pct(t.heading_deg, 50),
        "heading_err_p95_deg": _pct(t.heading_deg, 95),
        "obj_tp": t.tp, "obj_fp": t.fp, "obj_fn": t.fn, "obj_precision": prec,
        "obj_recall": rec,
        "obj_on_line_ok_pct": 100.0 * t.on_line_ok / t.tp if t.tp else math.nan,
    }


def run_condition(world_name: str, pose_set: str, n: int) -> Iterator[dict]:
    from missions.world import load_world, world_path
    from sitl.render import Renderer

    world = load_world(world_path(world_name))
    renderer = Renderer(world)
    frame_tally, tracked_tally = Tally(), Tally()
    tracker = LineTracker()
    seed = zlib.crc32(f"{world_name}/{pose_set}".encode()) % 10_000
    for k, (pos, q) in enumerate(path_poses(n, pose_set, seed=seed)):
        fr = renderer.render(pos, q, frame_id=k)
        det = detect(fr.image)
        best = det.best.line if det.best is not None else None
        score_frame(frame_tally, best, det.objects, fr.truth, world, pos, q, renderer.camera)
        det_t = detect(fr.image, prior=tracker.prior, prior_polarity=tracker.prior_polarity)
        track = tracker.update(det_t)
        # The tracker's measurement (the detection it associated, searched around its
        # prior); while coasting, its smoothed line.
        line = (track.measurement.line if track.measurement is not None
                else track.line if track.valid else None)
        score_frame(tracked_tally, line, det_t.objects, fr.truth, world, pos, q,
                    renderer.camera)
    yield summarise(f"{world_name}/{pose_set}", "frame", frame_tally)
    yield summarise(f"{world_name}/{pose_set}", "tracked", tracked_tally)


COLUMNS = [
    ("condition", "condition", "{}"), ("mode", "mode", "{}"), ("frames", "frames", "{}"),
    ("line_found_pct", "line %", "{:.0f}"), ("within_tol_pct", "in tol %", "{:.0f}"),
    ("angle_err_med_deg", "angle med °", "{:.2f}"), ("angle_err_p95_deg", "angle p95 °", "{:.2f}"),
    ("offset_err_med_px", "offset med px", "{:.2f}"),
    ("offset_err_p95_px", "offset p95 px", "{:.2f}"),
    ("lateral_err_med_cm", "lateral med cm", "{:.2f}"),
    ("lateral_err_p95_cm", "lateral p95 cm", "{:.2f}"),
    ("heading_err_med_deg", "heading med °", "{:.2f}"),
    ("heading_err_p95_deg", "heading p95 °", "{:.2f}"),
    ("obj_precision", "obj precision", "{:.2f}"), ("obj_recall", "obj recall", "{:.2f}"),
    ("obj_tp", "TP", "{}"), ("obj_fp", "FP", "{}"), ("obj_fn", "FN", "{}"),
    ("obj_on_line_ok_pct", "on-line ok %", "{:.0f}"),
]


def markdown(rows: list[dict]) -> str:
    head = "| " + " | ".join(c[1] for c in COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for key, _title, fmt in COLUMNS:
            v = r[key]
            cells.append("–" if isinstance(v, float) and math.isnan(v) else fmt.format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lockstep.vision_score",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per condition")
    parser.add_argument("--worlds", nargs="*", default=list(WORLDS))
    parser.add_argument("--poses", nargs="*", default=list(POSE_SETS))
    parser.add_argument("--out", type=Path, help="also write the table as CSV here")
    args = parser.parse_args(argv)
    import cv2

    cv2.setNumThreads(1)
    rows: list[dict] = []
    for w in args.worlds:
        for p in args.poses:
            rows.extend(run_condition(w, p, args.frames))
    print(f"Vision scores: {args.frames} frames per condition; tolerances "
          f"{LINE_TOL_PX:g} px and {LINE_TOL_DEG:g} deg; objects IoU >= {IOU_MIN:g}\n")
    print(markdown(rows))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=[c[0] for c in COLUMNS])
            wr.writeheader()
            wr.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
