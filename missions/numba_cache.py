"""One numba cache directory for the stack, keyed by every compiled source file.

numba's own cache notices edits to the file of a cached function, not to the functions
it calls from other modules (the SITL's kernel calls the attitude law and the frames
helpers; the vision's band scan calls the object kernels and the morphology), and would
then run stale machine code. A directory keyed by the sources of every compiled module
(``COMPILED_MODULES``, the ones that import numba, and ``JIT_SOURCE_MODULES``, plain
Python that those compile, like ``frames``) makes any edit to them recompile; a test
(tests/test_numba_cache.py) holds the two lists equal to what the tree imports.
``NUMBA_CACHE_DIR`` is per process, so the SITL and the companion packages both call
``configure`` before their kernels load: whichever comes first, the key is the same.

Inside that directory numba names each source's folder by its absolute path, so a fresh
clone elsewhere (as CI makes one per run) would compile everything again from the same
sources: about 40 s for the vision kernels on a 2-core machine. ``RepoCacheLocator``
names it by the folder's place in the repository instead; numba's own per-file stamp
(the file's content, from numba 0.68 on) and the directory's key keep stale code out.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]
#: The modules that compile with numba (they import it), in a fixed order. A new
#: compiled module goes here (the test fails until it does).
COMPILED_MODULES = (
    "companion.control_kernel",
    "companion.control_law",
    "companion.vision.band_scan",
    "companion.vision.components",
    "companion.vision.line_kernels",
    "companion.vision.object_kernels",
    "companion.vision.ridges",
    "lockstep.oracle",
    "sitl.attitude_control",
    "sitl.dynamics",
    "sitl.render_conductor",
    "sitl.render_effects",
    "sitl.render_scene",
    "sitl.vehicle",
)
#: Plain-Python modules (no numba import) whose functions a compiled module compiles,
#: e.g. ``numba.njit(frames.quat_multiply)`` in sitl.dynamics, or makes callable from
#: compiled code (``numba.extending.register_jitable(frames.quat_to_euler_scalars)``).
JIT_SOURCE_MODULES = ("companion.attitude_setpoint", "companion.controller", "missions.frames")
# numba's locators in its own order, ours first (NUMBA_CACHE_LOCATOR_CLASSES replaces the
# list; numba before 0.68 ignores it and keeps its own)
LOCATORS = ",".join(["missions.numba_cache.RepoCacheLocator", "UserProvidedCacheLocator",
                     "InTreeCacheLocator", "UserWideCacheLocator", "IPythonCacheLocator",
                     "ZipCacheLocator"])


def module_path(module: str, repo: Path | None = None) -> Path:
    """The source file of a dotted module name of the repository."""
    base = (repo or _REPO).joinpath(*module.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def _compiled_sources() -> list[Path]:
    """The files of the declared compiled modules, in a fixed order."""
    return [module_path(m) for m in (*COMPILED_MODULES, *JIT_SOURCE_MODULES)]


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
    os.environ.setdefault("NUMBA_CACHE_LOCATOR_CLASSES", LOCATORS)
    if "numba" in sys.modules:  # imported before us: make it see the directory
        sys.modules["numba"].core.config.reload_config()


def _repo_cache_locator() -> type:
    from numba.core import config
    from numba.core.caching import UserProvidedCacheLocator

    class RepoCacheLocator(UserProvidedCacheLocator):
        """numba's NUMBA_CACHE_DIR locator for the repository's own files, with the
        folder named by its path inside the repository rather than on disk."""

        def __init__(self, py_func: object, py_file: str) -> None:
            super().__init__(py_func, py_file)
            folder = Path(py_file).resolve().parent.relative_to(_REPO).as_posix()
            digest = hashlib.sha1(folder.encode()).hexdigest()
            self._cache_path = os.path.join(config.CACHE_DIR,
                                            f"repo_{Path(folder).name}_{digest}")

        @classmethod
        def from_function(cls, py_func: object, py_file: str) -> RepoCacheLocator | None:
            if not Path(py_file).resolve().is_relative_to(_REPO):
                return None  # someone else's function: numba's next locator
            return super().from_function(py_func, py_file)

    return RepoCacheLocator


def __getattr__(name: str) -> type:
    # built on first use, so that importing this module does not import numba
    if name == "RepoCacheLocator":
        globals()[name] = _repo_cache_locator()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
