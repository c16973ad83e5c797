"""Straight-line setpoint profiles for the autopilot's own auto modes.

A segment from rest to rest: trapezoidal speed (constant acceleration, cruise,
constant deceleration), or triangular when the segment is too short to reach cruise.
The speed along a segment is ``missions.route.segment_speed_m_s``'s (the companion's too).
The position controller gets position, velocity and acceleration feedforward from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class LineProfile:
    start_enu_m: np.ndarray
    end_enu_m: np.ndarray
    speed_m_s: float
    accel_m_s2: float

    def __post_init__(self) -> None:
        if self.speed_m_s <= 0.0 or self.accel_m_s2 <= 0.0:
            raise ValueError("speed and acceleration must be positive")

    @cached_property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_enu_m - self.start_enu_m))

    @cached_property
    def _peak_speed_m_s(self) -> float:
        return min(self.speed_m_s, math.sqrt(self.length_m * self.accel_m_s2))

    @cached_property
    def duration_s(self) -> float:
        if self.length_m < 1e-9:
            return 0.0
        v = self._peak_speed_m_s
        return self.length_m / v + v / self.accel_m_s2

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (world ENU) at t_s after the start."""
        length = self.length_m
        if length < 1e-9 or t_s >= self.duration_s:
            return self.end_enu_m.copy(), np.zeros(3), np.zeros(3)
        t = max(t_s, 0.0)
        u = (self.end_enu_m - self.start_enu_m) / length
        v, a = self._peak_speed_m_s, self.accel_m_s2
        t_ramp = v / a
        t_total = self.duration_s
        if t < t_ramp:
            s, ds, dds = 0.5 * a * t * t, a * t, a
        elif t < t_total - t_ramp:
            s, ds, dds = 0.5 * a * t_ramp**2 + v * (t - t_ramp), v, 0.0
        else:
            rem = t_total - t
            s, ds, dds = length - 0.5 * a * rem * rem, a * rem, -a
        return self.start_enu_m + s * u, ds * u, dds * u
