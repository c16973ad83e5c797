"""One numba cache directory for the stack, keyed by every compiled source file.

numba's own cache notices edits to the file of a cached function, not to the functions
it calls from other modules (the SITL's kernel calls the attitude law and the frames
helpers; the vision's band scan calls the band kernels and the morphology), and would
then run stale machine code. A directory keyed by the sources of every module that
mentions numba (the ones compiled, or compiled from elsewhere like ``frames``) makes
any edit to them recompile. ``NUMBA_CACHE_DIR`` is per process, so the SITL and the
companion packages both call ``configure`` before their kernels load: whichever comes
first, the key is the same.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]
_PACKAGES = ("missions", "sitl", "companion", "lockstep")


def _compiled_sources() -> list[Path]:
    """The packages' modules that mention numba, in a fixed order."""
    found = []
    for package in _PACKAGES:
        for path in sorted((_REPO / package).rglob("*.py")):
            if b"numba" in path.read_bytes():
                found.append(path)
    return found


def cache_dir() -> Path:
    """The cache directory for the current sources (under XDG_CACHE_HOME or ~/.cache)."""
    digest = hashlib.sha256()
    for path in _compiled_sources():
        digest.update(path.relative_to(_REPO).as_posix().encode())
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "powerline-inspect" / f"numba-{digest.hexdigest()[:16]}"


def configure() -> None:
    """Point numba at ``cache_dir()`` unless NUMBA_CACHE_DIR is set already (a parent
    process's choice, or the user's)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    if "numba" in sys.modules:  # imported before us: make it see the directory
        sys.modules["numba"].core.config.reload_config()
