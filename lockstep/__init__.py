"""Lockstep: SITL vehicle and companion in one process (runner, campaigns, scoring)."""

from missions.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()  # see missions.numba_cache
