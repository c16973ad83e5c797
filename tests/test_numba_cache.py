"""missions.numba_cache: the cache directory follows every compiled source."""

from __future__ import annotations

import ast
import functools
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from missions import numba_cache

_REPO = Path(numba_cache.__file__).resolve().parents[1]
_PACKAGES = ("missions", "sitl", "companion", "gcs", "lockstep")


@pytest.fixture
def tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for package in ("sitl", "companion", "missions"):
        (tmp_path / package).mkdir()
    (tmp_path / "sitl" / "kernel.py").write_text("import numba\n")
    (tmp_path / "missions" / "algebra.py").write_text("def f(x):\n    return x\n")
    (tmp_path / "companion" / "plain.py").write_text("x = 1\n")
    monkeypatch.setattr(numba_cache, "_REPO", tmp_path)
    monkeypatch.setattr(numba_cache, "COMPILED_MODULES", ("sitl.kernel",))
    monkeypatch.setattr(numba_cache, "JIT_SOURCE_MODULES", ("missions.algebra",))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path


def test_key_changes_with_a_declared_source_only(tree: Path) -> None:
    first = numba_cache.cache_dir()
    assert first.parent == tree / "cache" / "powerline-inspect"
    (tree / "companion" / "plain.py").write_text("x = 2\n")  # not declared: same key
    assert numba_cache.cache_dir() == first
    (tree / "sitl" / "kernel.py").write_text("import numba  # edited\n")
    second = numba_cache.cache_dir()
    assert second != first
    (tree / "missions" / "algebra.py").write_text("def f(x):\n    return -x\n")
    assert numba_cache.cache_dir() not in (first, second)


@functools.cache
def _modules() -> dict[str, ast.Module]:
    """Every module of the packages, by dotted name, parsed."""
    found = {}
    for package in _PACKAGES:
        for path in sorted((_REPO / package).rglob("*.py")):
            parts = path.relative_to(_REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = ast.parse(path.read_bytes(), filename=str(path))
    return found


def _imports_numba(tree: ast.Module) -> bool:
    """True when the module imports numba, at its top level or inside a function (as
    control_law does, to build its batch kernel on first use)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(
                a.name.split(".")[0] == "numba" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "numba":
            return True
    return False


def test_compiled_modules_are_exactly_the_ones_that_import_numba() -> None:
    modules = _modules()
    # (numba_cache imports numba.core to build its locator; it compiles nothing)
    importing = {name for name, tree in modules.items()
                 if _imports_numba(tree) and name != "missions.numba_cache"}
    assert importing == set(numba_cache.COMPILED_MODULES)
    assert len(numba_cache.COMPILED_MODULES) == len(set(numba_cache.COMPILED_MODULES))


def _compiled_from_elsewhere(tree: ast.Module, modules: dict[str, ast.Module]) -> set[str]:
    """Repository modules whose functions this module hands to numba.njit / numba.jit
    (directly or through a module-level alias like ``_jit = numba.njit(cache=True)``) or
    to numba.extending.register_jitable (compiled into the functions that call them)."""
    def is_numba_jit(func: ast.expr) -> bool:
        if isinstance(func, ast.Attribute) and func.attr == "register_jitable":
            return (isinstance(func.value, ast.Attribute) and func.value.attr == "extending"
                    and isinstance(func.value.value, ast.Name)
                    and func.value.value.id == "numba")
        return (isinstance(func, ast.Attribute) and func.attr in ("njit", "jit")
                and isinstance(func.value, ast.Name) and func.value.id == "numba")

    aliases, repo_modules = set(), {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call) \
                and is_numba_jit(node.value.func):
            aliases |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if full in modules:
                    repo_modules[alias.asname or alias.name] = full
    found = set()
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and node.args and (
                is_numba_jit(node.func)
                or (isinstance(node.func, ast.Name) and node.func.id in aliases))):
            continue
        arg = node.args[0]
        if isinstance(arg, ast.Attribute) and isinstance(arg.value, ast.Name) \
                and arg.value.id in repo_modules:
            found.add(repo_modules[arg.value.id])
    return found


def test_jit_sources_are_exactly_the_modules_compiled_from_elsewhere() -> None:
    modules = _modules()
    compiled_elsewhere = set()
    for name in numba_cache.COMPILED_MODULES:
        compiled_elsewhere |= _compiled_from_elsewhere(modules[name], modules)
    assert compiled_elsewhere == set(numba_cache.JIT_SOURCE_MODULES)
    assert not any(_imports_numba(modules[m]) for m in numba_cache.JIT_SOURCE_MODULES)


def test_the_key_hashes_the_declared_files() -> None:
    paths = numba_cache._compiled_sources()
    assert [p.relative_to(_REPO).with_suffix("").as_posix().replace("/", ".") for p in paths] \
        == [*numba_cache.COMPILED_MODULES, *numba_cache.JIT_SOURCE_MODULES]
    assert all(p.is_file() for p in paths)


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
