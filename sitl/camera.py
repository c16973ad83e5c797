"""Render one camera frame of a world from a pose: ``python -m sitl.camera``.

    python -m sitl.camera --world scenario2 --pose 1.2,0.9,1.5,0,0,90 -o frame.png --truth

``--world`` takes a world file or the name of a bundled world; ``--pose`` is
x,y,z (ENU, m), roll,pitch,yaw (degrees, Z-Y-X, yaw from East counter-clockwise) of the
vehicle; ``--truth`` prints the frame's ground truth as JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import cv2
import numpy as np

from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import WorldError, resolve_world
from sitl.render import Renderer


def _pose(text: str) -> tuple[np.ndarray, np.ndarray]:
    parts = text.split(",")
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(f"expected x,y,z,roll,pitch,yaw, got {text!r}")
    try:
        v = [float(p) for p in parts]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from exc
    if not all(map(math.isfinite, v)):
        raise argparse.ArgumentTypeError(f"pose must be finite: {text!r}")
    q = quat_from_euler(*(math.radians(a) for a in v[3:]))
    return np.array(v[:3]), q


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.camera", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", required=True, help="world .toml file or bundled world name")
    ap.add_argument("--pose", required=True, type=_pose,
                    help="x,y,z,roll,pitch,yaw (m, degrees)")
    ap.add_argument("-o", "--output", help="image file to write (.png, .jpg)")
    ap.add_argument("--truth", action="store_true", help="print the ground truth as JSON")
    ap.add_argument("--frame-id", type=int, default=0, help="frame id (selects the noise)")
    ap.add_argument("--seed", type=int, default=None, help="override the world's seed")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--hfov-deg", type=float, default=70.0)
    args = ap.parse_args(argv)
    if args.output is None and not args.truth:
        ap.error("nothing to do: give -o FILE and/or --truth")
    try:
        world = resolve_world(args.world)
        camera = CameraModel(width_px=args.width, height_px=args.height, hfov_deg=args.hfov_deg)
    except (WorldError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    pos, q = args.pose
    frame = Renderer(world, camera, seed=args.seed).render(pos, q, frame_id=args.frame_id)
    if args.output is not None and not cv2.imwrite(args.output, frame.image):
        print(f"error: cannot write {args.output}", file=sys.stderr)
        return 1
    if args.truth and frame.truth is not None:
        print(json.dumps(frame.truth.to_dict(), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
