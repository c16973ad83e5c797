"""README's layout section names every module of every package it ships, and nothing else.

The section is a code block of entries: a folder at the start of a line (``sitl/``), or
indented by two (``  vision/``) for a subpackage of the folder above, followed by text
that names its modules (``dynamics.py``) and folders (``scenarios/``). For the packages
pyproject.toml ships, every module (but ``__init__.py`` and ``__main__.py``) and every
subpackage must be named in its folder's entry; in every entry, every file or folder
named must exist. A module added, renamed or removed without its line fails here.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
_ENTRY = re.compile(r"^( {0,2})([A-Za-z_][\w.-]*)/(?=\s|$)")
_FILE = re.compile(r"(?<![\w/.*-])([A-Za-z_][\w-]*\.(?:py|md|toml|plan|csv))\b")
_FOLDER = re.compile(r"(?<![\w/.*-])([A-Za-z_][\w-]*)/(?=[\s,;:)*]|$)")


def layout_entries() -> dict[Path, str]:
    """Folder (relative to the repository) -> the text of its entry."""
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]
    block = section.split("```", 2)[1]
    entries: dict[Path, str] = {}
    top: Path | None = None
    current: Path | None = None
    for line in block.splitlines():
        match = _ENTRY.match(line)
        if match:
            indent, name = match.groups()
            if indent:
                assert top is not None, f"README layout: {line!r} under no folder"
                current = top / name
            else:
                current = top = Path(name)
            entries[current] = line[match.end():]
        elif current is not None:
            entries[current] += "\n" + line
    return entries


def shipped_packages() -> list[Path]:
    """Every package (folder with __init__.py) that pyproject.toml's setuptools ships."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["packages"]["find"]["include"]
    found = []
    for init in REPO.rglob("__init__.py"):
        package = init.parent.relative_to(REPO)
        dotted = ".".join(package.parts)
        if ".venv" not in package.parts and any(fnmatch.fnmatch(dotted, p) for p in patterns):
            found.append(package)
    return sorted(found)


def named(text: str) -> tuple[set[str], set[str]]:
    """(files, folders) an entry's text names."""
    return set(_FILE.findall(text)), set(_FOLDER.findall(text))


def test_every_shipped_module_and_subpackage_is_named() -> None:
    entries = layout_entries()
    missing = []
    for package in shipped_packages():
        if package not in entries:
            missing.append(f"{package}/ (no entry)")
            continue
        files, _ = named(entries[package])
        for module in sorted(package.glob("*.py")):
            if module.name not in ("__init__.py", "__main__.py") and module.name not in files:
                missing.append(str(module))
    assert not missing, "README.md's layout does not name: " + ", ".join(missing)


def test_everything_named_exists() -> None:
    absent = []
    for folder, text in layout_entries().items():
        if not (REPO / folder).is_dir():
            absent.append(f"{folder}/")
            continue
        files, folders = named(text)
        absent += [str(folder / f) for f in sorted(files) if not (REPO / folder / f).is_file()]
        absent += [f"{folder / d}/" for d in sorted(folders) if not (REPO / folder / d).is_dir()]
    assert not absent, "README.md's layout names what does not exist: " + ", ".join(absent)
