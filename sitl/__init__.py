"""The simulated vehicle: dynamics, attitude loop, PX4-like autopilot, MAVLink, camera."""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _numba_cache_dir() -> str:
    """A numba cache directory keyed by the kernel sources.

    numba's own cache only notices edits to the file of the cached function, not to the
    functions it calls from other modules (the attitude law, the frames helpers), and
    would then run stale machine code. Keying the directory by every kernel source
    makes any edit recompile.
    """
    here = Path(__file__).resolve().parent
    sources = [here / "dynamics.py", here / "attitude_control.py", here / "vehicle.py",
               here.parent / "missions" / "frames.py"]
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "powerline-inspect" / f"numba-{digest.hexdigest()[:16]}")


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
if "numba" in sys.modules:  # imported before us: make it see the directory
    sys.modules["numba"].core.config.reload_config()
