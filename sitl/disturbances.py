"""Disturbances on the airframe: wind with Dryden-type gusts, and a motor efficiency fault.

All are off by default and seeded (SIM_SEED), so a run is reproducible.

Gusts: each axis is a first-order Gauss-Markov process, the form of the Dryden
spectrum's longitudinal component Φ(ω) = σ² (2L/πV) / (1 + (Lω/V)²): a frozen
turbulence field of scale length L (SIM_GUST_L) blowing past at V (SIM_GUST_V) gives
a correlation time L/V, and the discrete update
    g[k+1] = a g[k] + σ √(1 − a²) n[k],   a = exp(−V Δt / L)
keeps the variance at σ² (SIM_GUST_STD) for any step Δt.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.params import ParamStore


class Disturbances:
    """Wind and motor fault, re-configured from the parameters when they change."""

    def __init__(self, params: ParamStore) -> None:
        self._rng = np.random.default_rng(int(params["SIM_SEED"]))
        self._gust = np.zeros(3)
        self.motor_efficiency = np.ones(4)
        self.configure(params)

    def configure(self, params: ParamStore) -> None:
        self._wind_const = np.array(
            [params["SIM_WIND_E"], params["SIM_WIND_N"], params["SIM_WIND_U"]])
        self._gust_std = params["SIM_GUST_STD"]
        self._gust_corr_time_s = params["SIM_GUST_L"] / params["SIM_GUST_V"]
        # the wind when it does not vary (no gusts): what wind_enu_m_s returns, read
        # without the call (the vehicle asks on every tick)
        self.steady_wind_enu_m_s = self._wind_const if self._gust_std <= 0.0 else None
        self.motor_efficiency = np.ones(4)
        failing = int(params["SIM_MOT_FAIL"])
        if failing:
            self.motor_efficiency[failing - 1] = params["SIM_MOT_EFF"]

    def wind_enu_m_s(self, time_s: float, dt_s: float) -> np.ndarray:
        """Wind velocity over the next dt_s (constant part plus the gust state)."""
        del time_s  # the process is stationary; kept for a time-varying profile later
        if self._gust_std <= 0.0:
            return self._wind_const
        a = math.exp(-dt_s / self._gust_corr_time_s)
        self._gust = a * self._gust + self._gust_std * math.sqrt(1.0 - a * a) * \
            self._rng.standard_normal(3)
        return self._wind_const + self._gust
