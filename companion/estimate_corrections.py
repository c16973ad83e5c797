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

from dataclasses import dataclass, field, replace

import numpy as np

from companion.controller import VehicleState

CORRECTION_MIN_M_S = (0.8, 0.8, 0.4)  # E, N, U
CORRECTION_BLEED_M_S = 0.1
MAX_CORRECTION_DT_S = 0.2


@dataclass
class EstimateCorrections:
    offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    absorbed_m: float = 0.0  # the sum of what was absorbed (the run summary's figure)
    largest_m: float = 0.0  # the largest offset held at once
    _last: VehicleState | None = None

    def view(self, state: VehicleState) -> VehicleState:
        """The state the law flies on: ``state`` less the absorbed corrections."""
        last, self._last = self._last, state
        if last is not None:
            dt = state.time_s - last.time_s
            if 0.0 < dt <= MAX_CORRECTION_DT_S:
                explained = 0.5 * (np.asarray(last.vel_enu_m_s) +
                                   np.asarray(state.vel_enu_m_s)) * dt
                unexplained = np.asarray(state.pos_enu_m) - np.asarray(last.pos_enu_m) - \
                    explained
                excess = np.sign(unexplained) * np.maximum(
                    np.abs(unexplained) - np.asarray(CORRECTION_MIN_M_S) * dt, 0.0)
                if np.all(np.isfinite(excess)):
                    self.offset_m = self.offset_m + excess
                    self.absorbed_m += float(np.linalg.norm(excess))
                bleed = CORRECTION_BLEED_M_S * dt
                self.offset_m = self.offset_m - np.clip(self.offset_m, -bleed, bleed)
                self.largest_m = max(self.largest_m, float(np.linalg.norm(self.offset_m)))
        if not np.any(self.offset_m):
            return state
        return replace(state, pos_enu_m=np.asarray(state.pos_enu_m) - self.offset_m)
