"""Renderer frames with known line geometry, as a masks folder (``companion.vision.evaluate``).

    python tools/make_render_frames.py OUT_DIR [--frames 240 --seed 11]

Writes ``OUT_DIR/images/<world>-<seed>__<k>.png`` (the renderer's QVGA BGR frame, PNG)
and ``OUT_DIR/cable_masks/<same>.png`` (each visible conductor of the frame's truth drawn
as its polyline, its rendered width, at least 1 px; all zero where none is in view).
Eight frames a drawn world: the bundled worlds in turn (Scenario 1 and 2, low light,
two conductors, sagging, off-line), each with drawn image conditions (brightness 0.35 to
1.2, sensor noise 0 to 6 grey levels, motion blur 0 to 1.5 px: the campaigns' ranges)
and its own texture seed, seen from drawn poses: over the line, a little or far beside
it (the ground alone), 0.9 to 2.2 m up, yaw around the line's direction, a little tilt.
For the candidate judge's training (``python -m companion.vision.train_scorer --judge``):
exact labels that keep the simulation's frames in its training set. Deterministic for a
given seed.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import load_world, world_path
from sitl.render import Renderer

WORLDS = ("scenario2", "scenario2_low_light", "scenario1", "two_conductors", "sagging",
          "scenario2_off_line")
FRAMES_PER_WORLD = 8


def make(out: Path, frames: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "cable_masks").mkdir(parents=True, exist_ok=True)
    written = 0
    for k in range(0, frames, FRAMES_PER_WORLD):
        name = WORLDS[(k // FRAMES_PER_WORLD) % len(WORLDS)]
        base = load_world(world_path(name))
        wseed = int(rng.integers(1, 2**31 - 1))
        lighting = replace(base.lighting, brightness=float(rng.uniform(0.35, 1.2)),
                           noise_std=float(rng.uniform(0.0, 6.0)),
                           motion_blur_px=float(rng.uniform(0.0, 1.5)))
        world = replace(base, lighting=lighting, seed=wseed)
        r = Renderer(world, CameraModel())
        line_x = world.conductors[0].start_m[0]
        for j in range(min(FRAMES_PER_WORLD, frames - k)):
            off = float(rng.choice([0.0, 0.0, 0.3, 0.8, 2.5])) * float(rng.choice([-1.0, 1.0]))
            pos = np.array([line_x + off + rng.normal(0.0, 0.05), rng.uniform(-0.5, 2.0),
                            rng.uniform(0.9, 2.2)])
            q = quat_from_euler(rng.normal(0.0, 0.05), rng.normal(0.0, 0.05),
                                math.pi / 2 + rng.normal(0.0, 0.3))
            fr = r.render(pos, q, frame_id=j)
            h, w = fr.image.shape[:2]
            mask = np.zeros((h, w), np.uint8)
            for c in fr.truth.conductors:
                if c.visible and len(c.polyline_px) >= 2:
                    pts = np.round(np.array(c.polyline_px)).astype(np.int32)
                    cv2.polylines(mask, [pts], False, 255, max(1, round(c.width_px or 1.0)))
            stem = f"{name}-{wseed}__{j}"
            cv2.imwrite(str(out / "images" / f"{stem}.png"), fr.image)
            cv2.imwrite(str(out / "cable_masks" / f"{stem}.png"), mask)
            written += 1
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args(argv)
    if args.frames < 1:
        print("error: --frames must be positive", file=sys.stderr)
        return 2
    n = make(args.out, args.frames, args.seed)
    print(f"wrote {n} frames to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
