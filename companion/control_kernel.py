"""``controller.step_floats`` compiled with numba: control_step's arithmetic for the
lockstep runner and campaigns (``controller.use_compiled_core``).

One source: numba compiles ``step_floats`` itself and, inlined into it, the very functions
it calls in Python (the law's ``_law_axis``, ``govern_axis``, ``saturate_floats``,
``thrust_attitude_floats`` and the frames' scalar rotations), made callable from compiled
code with ``register_jitable`` (which leaves them plain Python for everybody else).
tests/test_float_paths.py holds the twin equal to the Python function. The MAVLink
companion keeps the Python one: a setpoint stream must not wait for a compiler.

The cache is the stack's (``missions.numba_cache``): this module, controller, control_law,
attitude_setpoint and frames are in its key, so an edit to any of them recompiles.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from missions.numba_cache import configure

configure()  # the stack's cache directory, before numba loads

import numba  # noqa: E402
import numba.extending  # noqa: E402

from companion import attitude_setpoint, controller  # noqa: E402
from companion.control_law import _law_axis, govern_axis, saturate_floats  # noqa: E402
from missions import frames  # noqa: E402

_compiled: Any = None


def compiled_step_floats() -> Callable[..., Any]:
    """``controller.step_floats`` compiled (built once per process, loaded from the cache
    when the sources have not changed, and run once so that no flight waits for it)."""
    global _compiled
    if _compiled is None:
        for leaf in (_law_axis, govern_axis, saturate_floats):
            numba.extending.register_jitable(leaf)
        numba.extending.register_jitable(attitude_setpoint.thrust_attitude_floats)
        numba.extending.register_jitable(frames.thrust_axis_yaw_xy_scalars)
        numba.extending.register_jitable(frames.rotmat_to_quat_scalars)
        numba.extending.register_jitable(frames.quat_to_euler_scalars)
        kernel = numba.njit(controller.step_floats, cache=True)
        kernel(0.0, 0.0, 1.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0,
               0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.25, 0.25, 0.25), (2.5e-4, 2.5e-4, 2.5e-4),
               (2.89, 2.11, 0.78, 0.8764, 2.0), (0.4, 0.4, 0.4), 2.0, 0.5, 0.5, 27.0, 9.80665)
        _compiled = kernel
    return _compiled
