"""missions.numba_cache: the cache directory follows every compiled source."""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from missions import numba_cache


@pytest.fixture
def tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for package in numba_cache._PACKAGES:
        (tmp_path / package).mkdir()
    (tmp_path / "sitl" / "kernel.py").write_text("import numba\n")
    (tmp_path / "companion" / "plain.py").write_text("x = 1\n")
    monkeypatch.setattr(numba_cache, "_REPO", tmp_path)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path


def test_key_changes_with_a_compiled_source_only(tree: Path) -> None:
    first = numba_cache.cache_dir()
    assert first.parent == tree / "cache" / "powerline-inspect"
    (tree / "companion" / "plain.py").write_text("x = 2\n")  # not compiled: same key
    assert numba_cache.cache_dir() == first
    (tree / "sitl" / "kernel.py").write_text("import numba  # edited\n")
    assert numba_cache.cache_dir() != first
    (tree / "companion" / "plain.py").write_text("import numba\n")  # now compiled
    assert len({first, numba_cache.cache_dir()}) == 2


def test_configure_keeps_a_directory_already_chosen(tree: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    # (numba itself is left alone: this process's kernels keep their directory)
    monkeypatch.setattr(numba_cache, "sys", types.SimpleNamespace(modules={}))
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/else")
    numba_cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == "/somewhere/else"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    numba_cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == str(numba_cache.cache_dir())


_COMPILE = """
import os, sys
from pathlib import Path
from missions import numba_cache
numba_cache._REPO = Path(sys.argv[1]).resolve()
os.environ["NUMBA_CACHE_DIR"] = sys.argv[2]
os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = numba_cache.LOCATORS
sys.path.insert(0, sys.argv[1])
import kernel
assert kernel.add_one(1) == 2
stats = kernel.add_one.stats
print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
"""


def test_a_clone_elsewhere_loads_the_kernels_compiled_in_another(tmp_path: Path) -> None:
    """Same sources at another path (a fresh clone): numba loads, does not compile."""
    source = "import numba\n\n\n@numba.njit(cache=True)\ndef add_one(x):\n    return x + 1\n"
    cache = tmp_path / "cache"
    runs = []
    for clone in ("first", "second", "edited"):
        (tmp_path / clone).mkdir()
        text = source.replace("x + 1", "1 + x") if clone == "edited" else source
        (tmp_path / clone / "kernel.py").write_text(text)
        out = subprocess.run([sys.executable, "-c", _COMPILE, str(tmp_path / clone), str(cache)],
                             capture_output=True, text=True, check=True,
                             cwd=Path(numba_cache.__file__).parents[1]).stdout
        runs.append(tuple(int(n) for n in out.split()))
    assert runs == [(0, 1), (1, 0), (0, 1)]  # compiled, loaded, compiled (stale source)
