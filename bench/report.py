"""``make bench``: run every bench/bench_*.py and write docs/benchmarks.md from their output.

Each script runs in its own interpreter; what it prints is shown as it comes and copied
into the document verbatim (a script's Markdown tables stay tables, the rest goes in a
code block), under a description of the machine taken at the time: CPU, cores, load
average before each script, Python and the numeric libraries' versions, the commit.
Nothing in the document is typed in. Exit status 1 if a script failed (the document is
written all the same, saying which). With ``--only``, those scripts' sections of an
existing document are replaced and the others kept (each section says its commit and
load); the machine section is rewritten.

    .venv/bin/python -m bench.report [--only bench_companion ...] [--out docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("numpy", "numba", "opencv-python-headless", "scipy", "dask", "distributed",
            "rotorpy")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def _commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        # Untracked files (this document among them) change no code.
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return out + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> list[str]:
    load = os.getloadavg()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    lines = [
        f"- when: {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, commit {_commit()}",
        f"- CPU: {cpu_model()}, {os.cpu_count()} logical cores"
        + (f" ({usable} usable by this process)" if usable is not None else ""),
        f"- load average at the start (1, 5, 15 min): {load[0]:.2f}, {load[1]:.2f}, "
        f"{load[2]:.2f} (a load above the core count means other work shared the cores)",
        f"- OS: {platform.platform()}",
        f"- Python {platform.python_version()} ({platform.python_implementation()})",
        "- " + ", ".join(f"{p} {_version(p)}" for p in PACKAGES),
    ]
    return lines


def run(name: str) -> tuple[int, str, float, float]:
    """(exit status, output, wall s, load average before) of bench.<name>."""
    load = os.getloadavg()[0]
    print(f"== {name}", flush=True)
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-W", "ignore", "-m", f"bench.{name}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    chunks = []
    for line in proc.stdout:
        print(line, end="", flush=True)
        chunks.append(line)
    return proc.wait(), "".join(chunks), time.perf_counter() - start, load


def _sections(path: Path) -> dict[str, list[str]]:
    """The script sections ("## bench_x") of an existing document, by script name."""
    out: dict[str, list[str]] = {}
    current: list[str] | None = None
    if path.exists():
        for line in path.read_text().splitlines():
            if line.startswith("## "):
                name = line[3:].strip()
                current = out.setdefault(name, []) if name.startswith("bench_") else None
            elif current is not None:
                current.append(line)
    return out


def as_markdown(output: str) -> list[str]:
    """Table lines stay Markdown; runs of other lines go into code blocks."""
    out: list[str] = []
    block: list[str] = []

    def flush() -> None:
        while block and not block[-1].strip():
            block.pop()
        if block:
            out.extend(["```", *block, "```", ""])
        block.clear()

    for line in output.rstrip("\n").splitlines():
        if line.startswith("|"):
            flush()
            out.append(line)
        else:
            if out and out[-1].startswith("|") and not block:
                out.append("")
            if line.strip() or block:
                block.append(line)
    flush()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="these scripts only (names without .py)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = parser.parse_args()
    names = sorted(p.stem for p in (ROOT / "bench").glob("bench_*.py"))
    if args.only:
        unknown = set(args.only) - set(names)
        if unknown:
            parser.error(f"no such bench script: {', '.join(sorted(unknown))}")
        names = [n for n in names if n in args.only]
    doc = ["# Benchmarks", "",
           "Written by `make bench` (`python -m bench.report`) from the output of every",
           "`bench/bench_*.py`; nothing here is typed in. Each script's docstring says what",
           "it measures and against which baseline of the same run.", "",
           "## The machine", "", *machine(), ""]
    failed = []
    sections = _sections(args.out) if args.only else {}
    commit = _commit()
    for name in names:
        status, output, wall_s, load = run(name)
        sections[name] = [
            f"`python -m bench.{name}` at commit {commit}: {wall_s:.0f} s, load average "
            f"{load:.2f} before it" + ("" if status == 0 else
                                       f"; FAILED with exit status {status}"), "",
            *as_markdown(output)]
        if status != 0:
            failed.append(name)
    for name in sorted(sections):
        doc += [f"## {name}", "", *sections[name]]
    args.out.write_text("\n".join(doc).rstrip("\n") + "\n")
    print(f"wrote {args.out}" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
