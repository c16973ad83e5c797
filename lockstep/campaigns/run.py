"""Run a campaign file into its results folder (resumable), or replay one of its flights."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import IO, Any

from lockstep.campaigns.engines import run_flights
from lockstep.campaigns.flight import comparable, fly_seed
from lockstep.campaigns.plots import write_plots
from lockstep.campaigns.spec import Campaign, CampaignError
from lockstep.campaigns.store import ResultStore
from lockstep.campaigns.tables import summary_tables


class Progress:
    """One line: flown/total, errors, rate, elapsed and time left (from this run's rate)."""

    def __init__(self, name: str, total: int, already: int, stream: IO[str] = sys.stderr,
                 every_s: float = 5.0) -> None:
        self.name, self.total, self.already = name, total, already
        self.stream, self.every_s = stream, every_s
        self.tty = stream.isatty()
        self.started = time.monotonic()
        self.last = -1e9
        self.flown = self.errors = 0

    def update(self, row: dict[str, Any]) -> None:
        self.flown += 1
        self.errors += row.get("status") == "error"
        now = time.monotonic()
        if self.tty or now - self.last >= self.every_s or self.done:
            self.last = now
            end = "\n" if self.done or not self.tty else ""
            self.stream.write(("\r" if self.tty else "") + self.line(now) + end)
            self.stream.flush()

    @property
    def done(self) -> bool:
        return self.already + self.flown >= self.total

    def line(self, now: float) -> str:
        elapsed = now - self.started
        rate = self.flown / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.already - self.flown) / rate if rate > 0 else float("nan")
        done = (self.already + self.flown) / self.total if self.total else 1.0
        bar = "#" * int(20 * done) + "-" * (20 - int(20 * done))
        return (f"{self.name} [{bar}] {self.already + self.flown}/{self.total} flights "
                f"({self.errors} errors this run), {rate * 60:.1f} flights/min, "
                f"elapsed {_hms(elapsed)}, ~{_hms(left)} left")


def _hms(s: float) -> str:
    if s != s:  # nan
        return "?"
    s = round(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def run_campaign(campaign: Campaign, folder: Path, *, engine: str = "process",
                 workers: int | None = None, scheduler: str | None = None,
                 quiet: bool = False) -> list[dict[str, Any]]:
    """Fly the campaign's unfinished seeds into ``folder``; return every row, by seed."""
    store = ResultStore(folder, campaign)
    store.open()
    finished = store.finished()
    todo = [s for s in campaign.seeds if s not in finished]
    out = sys.stderr
    if not quiet:
        out.write(f"{campaign.name}: {len(finished)} of {campaign.flights} flights already "
                  f"in {folder}, {len(todo)} to fly ({engine} engine)\n")
    progress = Progress(campaign.name, campaign.flights, len(finished),
                        stream=out if not quiet else _Null())
    try:
        for row in run_flights(campaign, todo, engine=engine, workers=workers,
                               scheduler=scheduler):
            store.write_row(row)
            progress.update(row)
    finally:  # also after Ctrl-C: the tables of what has been flown
        rows = store.rows()
        store.write_tables(rows)
        markdown, table_csv = summary_tables(campaign, rows)
        (folder / "summary.md").write_text(markdown)
        (folder / "summary.csv").write_text(table_csv)
        write_plots(campaign, rows, folder / "plots")
    return rows


def replay(campaign: Campaign, folder: Path, seed: int, *, frames: int = 0) -> Path:
    """Fly one seed again with its full telemetry (and every ``frames``-th camera frame,
    0: none) in replay/seed-N/.

    The row is compared with the campaign's stored row for that seed when there is one.
    """
    if seed not in campaign.seeds:
        sys.stderr.write(f"note: seed {seed} is outside this campaign's seeds "
                         f"{campaign.seeds.start}..{campaign.seeds.stop - 1}\n")
    store = ResultStore(folder, campaign)
    store.check_identity()  # the stored row is compared with: it must be this campaign's
    target = folder / "replay" / f"seed-{seed}"
    if target.exists():
        raise CampaignError(f"{target} exists: move it away to replay again")
    row = fly_seed(campaign, seed, replay_dir=target, frames=frames)
    target.mkdir(parents=True, exist_ok=True)
    (target / "row.json").write_text(json.dumps(row, indent=1) + "\n")
    stored = store.read_row(seed)
    if stored is not None:
        same = comparable(stored) == comparable(json.loads(json.dumps(row)))
        sys.stderr.write(f"seed {seed}: row {'identical to' if same else 'DIFFERS from'} the "
                         "campaign's stored row\n")
    return target


class _Null:
    def write(self, _: str) -> None:
        pass

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False
