"""Vision throughput at QVGA on one core, with and without adverse conditions.

Frames are rendered once (Scenario 2's inspection leg at 1.5 m with a small attitude
wobble, the object in view for part of it; clean, the low-light world, and everything
adverse: low light, noise, motion blur, glare and a shadow band), then timed:

- ``tracked``: the flight loop's path, ``detect(frame, prior=tracker.prior)`` and
  ``tracker.update`` (the Hough searches a strip around the tracked line), every frame
  of the run: the first (and any after the track was lost) is an acquisition;
- ``tracking``: the same run's frames that had a track to search around (the loop's
  steady state: its acquisitions, one in every run at least, left out; ``acq/run``
  counts them). Since the vision learned real photographs an acquisition costs 15-20
  times what it did (the ridge and line-integral searches, ~22 ms at QVGA), about
  0.07 ms a frame over a 300-frame run: ``tracked`` carries it, ``tracking`` does not;
- ``full``: ``detect(frame)`` without a prior (acquisition: the whole frame);
- ``lines only``: ``detect`` with the object search off, tracked.

Reported: the median over runs of frames per second, and the ratio against a
baseline measured in the same run on the same frames: grayscale, Gaussian blur,
``cv2.Canny`` and ``cv2.HoughLinesP`` alone (the paper's pipeline with nothing
after it). Target (tracker issue 5): >= 2000 frames/s. OpenCV is limited to one
thread.

    .venv/bin/python -m bench.bench_vision [--runs 7] [--frames 300]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from bench.common import condition_worlds, poses
from companion.vision import LineTracker, VisionParams, detect
from missions.world import World
from sitl.render import Renderer

TARGET_FPS = 2000.0


def frames(world: World, n: int) -> list[np.ndarray]:
    r = Renderer(world)
    return [r.render(p, q, frame_id=i, with_truth=False).image for i, (p, q) in enumerate(poses(n))]


def baseline(img: np.ndarray) -> object:
    g = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (5, 5), 0)
    e = cv2.Canny(g, 50, 150)
    return cv2.HoughLinesP(e, 1, math.pi / 180, 60, minLineLength=80, maxLineGap=10)


def run_full(imgs: list[np.ndarray], params: VisionParams) -> None:
    for img in imgs:
        detect(img, params)


def run_tracked(imgs: list[np.ndarray], params: VisionParams) -> tuple[int, float]:
    """As the companion flies it (``companion.perception``): the tracker's line and its
    polarity as the prior. (frames that had a track, the seconds they took)."""
    tracker = LineTracker()
    tracking, tracking_s = 0, 0.0
    for img in imgs:
        prior = tracker.prior
        t0 = time.perf_counter()
        tracker.update(detect(img, params, prior=prior,
                              prior_polarity=tracker.prior_polarity))
        if prior is not None:
            tracking += 1
            tracking_s += time.perf_counter() - t0
    return tracking, tracking_s


def tracked_fps(imgs: list[np.ndarray], params: VisionParams,
                runs: int) -> tuple[float, float, float]:
    """(every frame's fps, the tracking frames' fps, acquisitions a run), medians."""
    every, tracking, acquisitions = [], [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        n, n_s = run_tracked(imgs, params)
        every.append(len(imgs) / (time.perf_counter() - t0))
        tracking.append(n / n_s if n_s > 0.0 else math.nan)
        acquisitions.append(len(imgs) - n)
    return (statistics.median(every), statistics.median(tracking),
            statistics.median(acquisitions))


def fps(fn: Callable[[], None], n: int, runs: int) -> float:
    rates = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    worlds = condition_worlds()
    full = VisionParams()
    lines_only = replace(full, objects=False)
    n = args.frames
    print(f"vision at QVGA, one OpenCV thread, {n} frames x {args.runs} runs (median)\n")
    print("| frames | baseline fps | tracked fps | ratio | tracking fps | ratio | acq/run "
          "| full fps | ratio | lines only fps | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    worst = math.inf
    for name, world in worlds.items():
        imgs = frames(world, n)
        run_tracked(imgs[:20], full)  # warm-up (imports, caches)
        base = fps(lambda imgs=imgs: [baseline(i) for i in imgs], n, args.runs)
        tr, ti, acq = tracked_fps(imgs, full, args.runs)
        fu = fps(lambda imgs=imgs: run_full(imgs, full), n, args.runs)
        lo = fps(lambda imgs=imgs: run_tracked(imgs, lines_only), n, args.runs)
        worst = min(worst, tr)
        print(f"| {name} | {base:.0f} | {tr:.0f} | {tr / base:.2f} | {ti:.0f} | {ti / base:.2f} "
              f"| {acq:g} | {fu:.0f} | {fu / base:.2f} | {lo:.0f} | {lo / base:.2f} |")
    verdict = "meets" if worst >= TARGET_FPS else "misses"
    print(f"\nslowest tracked configuration: {worst:.0f} frames/s, {verdict} the "
          f"{TARGET_FPS:.0f} frames/s target")


if __name__ == "__main__":
    main()
