"""docs/ARCHITECTURE.md's walks name modules, folders and functions that exist.

Every code span that is a path (``companion/pilot.py``, ``companion/vision/``) must exist;
a bare ``wpl_file.py`` must sit in the folder of the path named before it; a name right
after a module (``companion/pilot.py`` ``Pilot``, ``sitl/autopilot.py``
``Autopilot.tick``) must be defined there (a top-level def, class or assignment, and the
attribute in the class's body). A module renamed or a function moved without its walk
fails here.
"""

from __future__ import annotations

import ast
import functools
import itertools
import re
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "ARCHITECTURE.md"
_SPAN = re.compile(r"`([^`\n]+)`")
_PATH = re.compile(r"^[\w.-]+(?:/[\w.-]+)*/?$")
_SUFFIXES = {".py", ".md", ".toml", ".plan", ".waypoints", ".csv", ".json", ".xml"}
_NAME = re.compile(r"^([A-Za-z_]\w*)(?:\.([A-Za-z_]\w*))?$")


def _spans() -> list[tuple[str, str]]:
    """(span, the text between it and the next span) in the document's order."""
    text = DOC.read_text()
    matches = list(_SPAN.finditer(text))
    return [(m.group(1), text[m.end():matches[k + 1].start()] if k + 1 < len(matches) else "")
            for k, m in enumerate(matches)]


def _is_path(span: str) -> bool:
    """A folder (``sitl/``) or a file (``docs/DESIGN.md``, ``route.py``); not
    ``err_x/y/z`` or ``Pilot.step``."""
    return bool(_PATH.match(span)) and not span.startswith(".") and \
        (span.endswith("/") or Path(span).suffix in _SUFFIXES)


@functools.cache
def _defined(module: Path) -> dict[str, set[str]]:
    """Top-level names of a module -> the names its class body defines (empty if none)."""
    tree = ast.parse(module.read_text())
    names: dict[str, set[str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            body = set()
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef):
                    body.add(sub.name)
                elif isinstance(sub, ast.AnnAssign) and isinstance(sub.target, ast.Name):
                    body.add(sub.target.id)
                elif isinstance(sub, ast.Assign):
                    body |= {t.id for t in sub.targets if isinstance(t, ast.Name)}
            names[node.name] = body
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names[node.name] = set()
        elif isinstance(node, ast.Assign):
            names.update({t.id: set() for t in node.targets if isinstance(t, ast.Name)})
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = set()
        elif isinstance(node, ast.ImportFrom):
            names.update({a.asname or a.name: set() for a in node.names})
    return names


def test_every_path_the_walks_name_exists() -> None:
    absent = []
    folder: Path | None = None
    for span, _ in _spans():
        if not _is_path(span):
            continue
        if "/" not in span:  # a module of the folder named just before
            if folder is None or not (REPO / folder / span).is_file():
                absent.append(f"{span} (after {folder}/)")
            continue
        path = REPO / span
        if not (path.is_dir() if span.endswith("/") else path.exists()):
            absent.append(span)
        folder = Path(span.rstrip("/")) if span.endswith("/") else Path(span).parent
    assert not absent, "docs/ARCHITECTURE.md names what does not exist: " + ", ".join(absent)


def test_every_name_after_a_module_is_defined_there() -> None:
    spans = _spans()
    checked, missing = 0, []
    for (span, between), (following, _) in itertools.pairwise(spans):
        if not (span.endswith(".py") and "/" in span and between == " "):
            continue
        name = _NAME.match(following)
        module = REPO / span
        if name is None or not module.is_file():
            continue
        top, attribute = name.groups()
        defined = _defined(module)
        checked += 1
        if top not in defined:
            missing.append(f"{span} {top}")
        elif attribute is not None and attribute not in defined[top]:
            missing.append(f"{span} {top}.{attribute}")
    assert checked >= 10, f"only {checked} module-name pairs found: has the format changed?"
    assert not missing, "docs/ARCHITECTURE.md names what its module does not define: " + \
        ", ".join(missing)


_METHOD = re.compile(r"^([A-Z]\w*)\.([A-Za-z_]\w*)(?:\(.*\))?$")
_PACKAGES = ("missions", "sitl", "companion", "gcs", "lockstep")


def test_every_class_attribute_named_is_defined_somewhere() -> None:
    """``Pilot.step(state, ...)``, ``Autopilot.tick``: some class of that name in the
    packages defines it."""
    named = {m.groups() for span, _ in _spans() if (m := _METHOD.match(span))}
    assert len(named) >= 5, f"only {len(named)} Class.attribute spans: has the format changed?"
    classes: dict[str, set[str]] = {}
    for package in _PACKAGES:
        for module in (REPO / package).rglob("*.py"):
            for top, body in _defined(module).items():
                if body:
                    classes.setdefault(top, set()).update(body)
    missing = sorted(f"{c}.{a}" for c, a in named if a not in classes.get(c, set()))
    assert not missing, "docs/ARCHITECTURE.md names methods no class defines: " + \
        ", ".join(missing)
