"""A lossy, late link between the vehicle and the companion, in simulated time.

The lockstep runner's own link is perfect (one control period of latency). Real links are
not: a telemetry radio or a WiFi bridge adds tens to hundreds of milliseconds one way,
jitter that reorders, and loss. ``LinkModel`` carries messages one way with a constant
delay, a uniform jitter and independent loss, all seeded, so a flight over a bad link is
as reproducible as any other lockstep flight.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class LinkQuality:
    """One direction of a link: delay_s + U(0, jitter_s) late, lost with probability loss."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")

    @property
    def perfect(self) -> bool:
        return self.delay_s == 0.0 and self.jitter_s == 0.0 and self.loss == 0.0


@dataclass
class LinkModel(Generic[T]):
    """Messages in at ``send(t, msg)``, out at ``receive(t)`` once due (arrival order)."""

    quality: LinkQuality = field(default_factory=LinkQuality)
    seed: int = 0
    sent: int = 0
    lost: int = 0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._queue: list[tuple[float, int, T]] = []
        self._order = itertools.count()

    def send(self, time_s: float, message: T) -> None:
        self.sent += 1
        q = self.quality
        if q.loss and self._rng.random() < q.loss:
            self.lost += 1
            return
        late = q.delay_s + (self._rng.uniform(0.0, q.jitter_s) if q.jitter_s else 0.0)
        heapq.heappush(self._queue, (time_s + late, next(self._order), message))

    def receive(self, time_s: float) -> list[T]:
        out = []
        while self._queue and self._queue[0][0] <= time_s + 1e-12:
            out.append(heapq.heappop(self._queue)[2])
        return out
