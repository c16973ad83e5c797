"""What the benchmarks share: a pose path along the inspection leg, the Scenario 2
worlds under each condition, a frame timer."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from missions.frames import quat_from_euler
from missions.world import Glare, Lighting, ShadowBand, World, load_world, world_path


def poses(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """n vehicle poses along Scenario 1's inspection leg, with a gentle wobble."""
    out = []
    for i in range(n):
        s = i / max(1, n - 1)
        pos = np.array([1.2 + 0.02 * math.sin(7 * s), 1.5 * s, 1.5 + 0.01 * math.cos(5 * s)])
        q = quat_from_euler(0.03 * math.sin(11 * s), -0.03 * math.cos(13 * s),
                            math.pi / 2 + 0.05 * math.sin(3 * s))
        out.append((pos, q))
    return out


def time_frames(fn: Callable[[int], object], n: int) -> float:
    """Calls per second of fn(0..n-1)."""
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - start)


def condition_worlds() -> dict[str, World]:
    """Scenario 2's world clean (no noise), as bundled, in low light, and with
    everything adverse (low light, noise, motion blur, glare and a shadow band)."""
    s2 = load_world(world_path("scenario2"))
    low = load_world(world_path("scenario2_low_light"))
    return {
        "clean": replace(s2, lighting=Lighting(noise_std=0.0)),
        "scenario2": s2,
        "low light": low,
        "all adverse": replace(low, lighting=replace(
            low.lighting, glare=Glare(centre_frac=(0.7, 0.3), radius_frac=0.2, strength=60.0),
            shadow_bands=(ShadowBand(centre_xy_m=(1.2, 0.5), angle_rad=0.3, width_m=0.4,
                                     darkness=0.5),))),
    }
