"""An estimator's sudden corrections, absorbed into what the law sees, then bled out.

An EKF corrects its position now and then by more than its velocity explains. On PX4 SIH,
EKF2's height near the ground fell 0.3 m in 0.15 s while its vertical velocity read
+0.5 m/s: the law took the step for a tracking error and answered with thrust (0.66
against a 0.5 hover), the true climb reached 1.31 m/s, and the supervision then held on
the estimated speed. PX4's own controllers shift their setpoints by the estimator's
*declared* resets; this does the same for undeclared steps:

- the part of a position change the velocity does not explain (``pos - last_pos -
  mean_vel * dt``), beyond what ``CORRECTION_MIN_M_S`` of mismatch explains in ``dt`` (an
  estimate's own noise and the velocity's lag), is added to ``offset_m``. On ten PX4 SIH
  flights the mismatch's 99th percentile was 0.2-0.7 m/s horizontally (at most 0.84)
  and 0.2-0.3 m/s vertically in a good flight; the height's corrections ran at 1.1-2.7
  m/s (one at 1.15 m/s, 0.8 m/s floor, still drove a 0.7 m/s true climb);
- the law's view of the state is the estimate less ``offset_m``;
- ``offset_m`` is bled back to zero at ``CORRECTION_BLEED_M_S`` on each axis, so the
  vehicle follows the corrected estimate, within the speed limit, not at once.

A real motion moves the velocity too and is not absorbed; a gap longer than
``MAX_CORRECTION_DT_S`` is the pilot's supervision's (stale or jumping state), not this.
With a perfect state (our SITL's default, the lockstep) nothing is ever absorbed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from companion.controller import VehicleState

CORRECTION_MIN_M_S = (0.8, 0.8, 0.4)  # E, N, U
CORRECTION_BLEED_M_S = 0.1
MAX_CORRECTION_DT_S = 0.2


@dataclass
class EstimateCorrections:
    # On Python floats: the law's view is taken on every control step, and numpy's
    # small-array overhead made it a sixth of the lockstep's step.
    _offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    absorbed_m: float = 0.0  # the sum of what was absorbed (the run summary's figure)
    largest_m: float = 0.0  # the largest offset held at once
    _last: VehicleState | None = None
    _last_pos: list[float] = field(default_factory=list)  # _last's, as floats
    _last_vel: list[float] = field(default_factory=list)

    def absorb(self, offset_m: tuple[float, float, float]) -> None:
        """Take ``offset_m`` (ENU) off the law's view from now on, bled out as the rest:
        a known difference handed over at once (the take-off's rangefinder height against
        the estimate's, ``companion.mission_flight``)."""
        self._offset = [o + a for o, a in zip(self._offset, offset_m, strict=True)]
        self.absorbed_m += math.hypot(*offset_m)
        self.largest_m = max(self.largest_m, math.hypot(*self._offset))

    @property
    def offset_m(self) -> np.ndarray:
        """What the law's view subtracts from the estimate's position (m, ENU)."""
        return np.array(self._offset)

    def view(self, state: VehicleState) -> VehicleState:
        """The state the law flies on: ``state`` less the absorbed corrections."""
        last, last_pos, last_vel = self._last, self._last_pos, self._last_vel
        pos = np.asarray(state.pos_enu_m, float).tolist()
        vel = np.asarray(state.vel_enu_m_s, float).tolist()
        self._last, self._last_pos, self._last_vel = state, pos, vel
        offset = self._offset
        if last is not None:
            dt = state.time_s - last.time_s
            if 0.0 < dt <= MAX_CORRECTION_DT_S:
                # the part of the step the mean velocity does not explain, beyond the floor
                # (per axis written out: this runs on every control step)
                (p0, p1, p2), (q0, q1, q2) = pos, last_pos
                (v0, v1, v2), (w0, w1, w2) = vel, last_vel
                x0 = p0 - q0 - 0.5 * (v0 + w0) * dt
                x1 = p1 - q1 - 0.5 * (v1 + w1) * dt
                x2 = p2 - q2 - 0.5 * (v2 + w2) * dt
                if math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2):
                    f0, f1, f2 = CORRECTION_MIN_M_S
                    # max(|x| - f dt, 0.0) as max's own comparison (the same value), a call
                    # less per axis
                    g0, g1, g2 = abs(x0) - f0 * dt, abs(x1) - f1 * dt, abs(x2) - f2 * dt
                    excess = [math.copysign(0.0 if g0 < 0.0 else g0, x0),
                              math.copysign(0.0 if g1 < 0.0 else g1, x1),
                              math.copysign(0.0 if g2 < 0.0 else g2, x2)]
                    if any(excess):
                        offset = [o + e for o, e in zip(offset, excess, strict=True)]
                        self.absorbed_m += math.hypot(*excess)
                if any(offset):
                    bleed = CORRECTION_BLEED_M_S * dt
                    offset = [o - min(max(o, -bleed), bleed) for o in offset]
                    self.largest_m = max(self.largest_m, math.hypot(*offset))
                self._offset = offset
        if not any(offset):
            return state
        return replace(state, pos_enu_m=np.array([p - o for p, o in
                                                  zip(pos, offset, strict=True)]))
