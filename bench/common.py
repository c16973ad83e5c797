"""What the benchmarks share: a pose path along the inspection leg, a frame timer."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from missions.frames import quat_from_euler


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
