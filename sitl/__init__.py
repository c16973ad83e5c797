"""The simulated vehicle: dynamics, attitude loop, PX4-like autopilot, MAVLink, camera."""

from missions.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()  # before any kernel loads: see missions.numba_cache
