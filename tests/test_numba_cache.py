"""missions.numba_cache: the cache directory follows every compiled source."""

from __future__ import annotations

import os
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
