"""Camera renderer throughput at QVGA on one core, with and without adverse conditions.

The vehicle flies Scenario 2's inspection leg (y from 0 to 1.5 m at 1.5 m, with a
small attitude wobble, the object in view for part of it). Reported per configuration:
the median over several runs of frames rendered per second, and the ratio against a
baseline measured in the same run: one bare cv2.warpPerspective (bilinear) of the
ground texture for the same poses, i.e. the cost of the ground alone. Target (tracker
issue 3): >= 1500 frames/s with and without adverse conditions. OpenCV is limited to
one thread.

    .venv/bin/python -m bench.bench_render [--runs 7] [--frames 1500]
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

import cv2
import numpy as np

from bench.common import condition_worlds, poses, time_frames
from missions.world import World
from sitl.render import Renderer, RenderOptions
from sitl.render_ground import ground_view


def baseline(world: World, path: list[tuple[np.ndarray, np.ndarray]]) -> Callable[[int], object]:
    """A bare bilinear warp of the full-resolution ground texture per frame."""
    r = Renderer(world)
    views = []
    for pos, q in path:
        centre, r_wc = r.camera_pose(pos, q)
        views.append(ground_view(centre, r_wc, r.k_inv, world.ground, 1, "linear", 320, 240)
                     .matrix)
    tex = r.levels[0]
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    return lambda i: cv2.warpPerspective(tex, views[i], (320, 240), flags=flags,
                                         borderMode=cv2.BORDER_REFLECT_101)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--frames", type=int, default=1500)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    path = poses(args.frames)
    worlds = condition_worlds()
    s2, clean, low = worlds["scenario2"], worlds["clean"], worlds["low light"]
    all_adverse = worlds["all adverse"]

    def renderer(world: World, *, truth: bool = True,
                 options: RenderOptions | None = None) -> Callable[[int], object]:
        r = Renderer(world, options=options)
        return lambda i: r.render(*path[i], frame_id=i, time_s=i / 30.0, with_truth=truth)

    configs: list[tuple[str, Callable[[int], object]]] = [
        ("baseline: bare warpPerspective (bilinear)", baseline(s2, path)),
        ("clean (no noise, nominal exposure)", renderer(clean)),
        ("clean, without truth", renderer(clean, truth=False)),
        ("scenario2 as bundled (noise 2)", renderer(s2)),
        ("scenario2 as bundled, without truth (as in lockstep)", renderer(s2, truth=False)),
        ("low light: exposure 0.3, gamma 1.2, noise 7, blur 2 px",
         renderer(low)),
        ("all adverse: low light + glare + shadow band", renderer(all_adverse)),
        ("low light, without truth (as streamed and in lockstep)",
         renderer(low, truth=False)),
        ("all adverse, without truth (as streamed and in lockstep)",
         renderer(all_adverse, truth=False)),
        ("clean, ground_filter=linear", renderer(clean, options=RenderOptions(
            ground_filter="linear"))),
        ("low light, ground_filter=linear", renderer(low, options=RenderOptions(
            ground_filter="linear"))),
    ]
    for _, fn in configs:  # warm up caches and allocations
        time_frames(fn, min(50, args.frames))
    results: dict[str, list[float]] = {name: [] for name, _ in configs}
    for _ in range(args.runs):  # interleaved, so that machine load hits all alike
        for name, fn in configs:
            results[name].append(time_frames(fn, args.frames))
    base = statistics.median(results[configs[0][0]])
    print(f"QVGA 320x240, one OpenCV thread, {args.frames} frames x {args.runs} runs, median")
    print(f"{'configuration':58s} {'frames/s':>9s} {'us/frame':>9s} {'vs base':>8s}")
    for name, _ in configs:
        fps = statistics.median(results[name])
        print(f"{name:58s} {fps:9.0f} {1e6 / fps:9.1f} {fps / base:8.2f}")
    # Where the adverse conditions' time goes: the per-frame effects alone, on one image.
    low_renderer = Renderer(low)
    img = low_renderer.render(*path[0], frame_id=0).image
    parts = [("  effects alone (low light: blur 2 px, noise 7)",
              lambda i: low_renderer.effects.apply(img.copy(), i)),
             ("  cv2.blur 1x2 (reference: what the compiled 2-tap blur replaces)",
              lambda i: cv2.blur(img, (1, 2))),
             ("  image copy (reference)", lambda i: img.copy())]
    for name, fn in parts:
        us = statistics.median(1e6 / time_frames(fn, args.frames) for _ in range(args.runs))
        print(f"{name:58s} {'':9s} {us:9.1f}")
    print("target: >= 1500 frames/s with and without adverse conditions (the SITL's stream "
          "and the lockstep runner render without ground truth)")


if __name__ == "__main__":
    main()
