"""Reading and writing the project's text files safely (size-limited, atomic)."""

from __future__ import annotations

import os
from pathlib import Path

from missions.mission import MissionError

DEFAULT_MAX_BYTES = 1_000_000


def read_limited_text(path: str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES,
                      error: type[MissionError] = MissionError) -> str:
    """UTF-8 text of a file no larger than max_bytes, or ``error`` saying what is wrong."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{source}: cannot read: {exc.strerror or exc}") from exc
    if len(data) > max_bytes:
        raise error(f"{source}: file larger than the {max_bytes} byte limit")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not UTF-8 text (byte {exc.start})") from exc


def atomic_write_text(path: Path, text: str) -> None:
    """Write through a temporary file and a rename, so a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise MissionError(f"{path}: cannot write: {exc.strerror or exc}") from exc
