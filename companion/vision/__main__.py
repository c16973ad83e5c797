"""``python -m companion.vision IMAGE... [--json] [--overlay DIR]``: detect conductors and
foreign objects in image files (any resolution, no intrinsics needed).

With ``--json`` each image gives one line of JSON on stdout:
``{"image", "width", "height", "lines": [{"x1", "y1", "x2", "y2", "confidence"}],
"objects": [{"x", "y", "w", "h", "on_line", "confidence"}]}`` in pixels, lines best
first. An image that cannot be read gives an ``error:`` line on stderr, the others are
still processed, and the exit status is 1.

``--camera-info FILE`` (OpenCV or ROS camera calibration YAML, see
``companion.vision.camera_info``): each image is first undistorted onto the ideal
pinhole camera of the calibration (square pixels, centred principal point, the mean
focal length), and the lines are in that undistorted image's pixels. With
``--height-m H`` too (the camera's height above the conductor, the vehicle level and
facing east, the camera looking straight down, as ``geometry.line_geometry`` defines
the signs), each line also gets ``lateral_offset_m`` and ``heading_error_rad``,
computed with the calibration's intrinsics. Without these options the output is as
before.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from companion.vision.camera_info import Undistorter, load_camera_info
from companion.vision.geometry import DEFAULT_LINE_HEIGHT_M, line_geometry
from companion.vision.overlay import draw_overlay
from companion.vision.params import VisionParams
from companion.vision.pipeline import FrameDetections, detect


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m companion.vision",
        description="Find power-line conductors (image lines with a confidence) and foreign "
                    "objects near them in image files.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, ...)")
    p.add_argument("--json", action="store_true", help="one JSON object per image per line")
    p.add_argument("--overlay", type=Path, metavar="DIR",
                   help="write annotated copies (<name>_overlay.png) into DIR")
    p.add_argument("--max-lines", type=int, default=VisionParams().max_lines, metavar="N",
                   help="report at most N lines (default %(default)s)")
    p.add_argument("--min-confidence", type=float, default=VisionParams().min_confidence,
                   metavar="C", help="report lines from this confidence (default %(default)s)")
    p.add_argument("--no-objects", action="store_true", help="skip the foreign-object search")
    p.add_argument("--camera-info", type=Path, metavar="FILE",
                   help="OpenCV / ROS camera calibration YAML: undistort each image first")
    p.add_argument("--height-m", type=float, metavar="H",
                   help="with --camera-info: camera height above the conductor (level, "
                        "downward): adds lateral_offset_m and heading_error_rad per line")
    return p


def _with_geometry(det: FrameDetections, hfov_deg: float, height_m: float) -> dict:
    """The JSON object with each line's lateral offset and heading error for a level
    downward camera ``height_m`` above the conductor (vehicle facing east)."""
    from missions.camera import CameraModel

    cam = CameraModel(width_px=det.width, height_px=det.height, hfov_deg=hfov_deg)
    pos = np.array([0.0, 0.0, DEFAULT_LINE_HEIGHT_M + height_m])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    out = det.to_dict()
    for rec, ln in zip(out["lines"], det.lines, strict=True):
        est = line_geometry(ln.line, cam, pos, q)
        rec["lateral_offset_m"] = None if est is None else est.lateral_offset_m
        rec["heading_error_rad"] = None if est is None else est.heading_error_rad
    return out


def _summary(path: str, det: FrameDetections) -> str:
    parts = [f"{path}: {det.width}x{det.height}"]
    if det.lines:
        for i, ln in enumerate(det.lines, start=1):
            parts.append(f"line #{i} ({ln.x1:.1f},{ln.y1:.1f})-({ln.x2:.1f},{ln.y2:.1f}) "
                         f"confidence {ln.confidence:.2f}")
    else:
        parts.append("no line")
    for o in det.objects:
        parts.append(f"object {o.w}x{o.h} at ({o.x},{o.y}) {'on' if o.on_line else 'off'} "
                     f"the line, confidence {o.confidence:.2f}")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_lines < 1:
        print("error: --max-lines must be >= 1", file=sys.stderr)
        return 2
    if not 0.0 <= args.min_confidence <= 1.0:
        print("error: --min-confidence must be in [0, 1]", file=sys.stderr)
        return 2
    if args.height_m is not None and (args.camera_info is None or not
                                      (math.isfinite(args.height_m) and args.height_m > 0)):
        print("error: --height-m needs --camera-info and a height > 0", file=sys.stderr)
        return 2
    undistort = None
    if args.camera_info is not None:
        try:
            info = load_camera_info(args.camera_info)
        except ValueError as e:
            print(f"error: --camera-info {e}", file=sys.stderr)
            return 2
        undistort = Undistorter(info)
        hfov_deg = math.degrees(2.0 * math.atan(0.5 * info.width_px / info.focal_px))
    params = replace(VisionParams(), max_lines=args.max_lines,
                     min_confidence=args.min_confidence, objects=not args.no_objects)
    if args.overlay is not None:
        try:
            args.overlay.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            print(f"error: --overlay {args.overlay}: {e.strerror or e}", file=sys.stderr)
            return 2
    failed = 0
    for path in args.images:
        image = cv2.imread(path, cv2.IMREAD_COLOR) if Path(path).is_file() else None
        if image is None:
            reason = "no such file" if not Path(path).exists() else "cannot read image"
            print(f"error: {path}: {reason}", file=sys.stderr)
            failed += 1
            continue
        try:
            if undistort is not None:
                image = undistort(image)
            det = detect(image, params)
        except ValueError as e:
            print(f"error: {path}: {e}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            rec = (_with_geometry(det, hfov_deg, args.height_m) if args.height_m is not None
                   else det.to_dict())
            print(json.dumps({"image": path, **rec}), flush=True)
        else:
            print(_summary(path, det), flush=True)
        if args.overlay is not None:
            out = args.overlay / f"{Path(path).stem}_overlay.png"
            if not cv2.imwrite(str(out), draw_overlay(image, det)):
                print(f"error: {out}: cannot write overlay", file=sys.stderr)
                failed += 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
