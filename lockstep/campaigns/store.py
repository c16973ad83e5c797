"""A campaign's results folder: one file per finished flight, assembled tables.

Layout of ``OUT/<name>/``::

    campaign.toml     the campaign file as first flown (a rerun must match it)
    code.json         the code that started it (a rerun by other code is warned about)
    identity.json     what a rerun is checked against (controller, plan, world, draws)
    rows/<seed>.json  one row per finished flight, written atomically as the flight ends
    flights.jsonl     every row, sorted by seed      } rewritten at the end of each run
    flights.csv       the same rows as CSV           }
    summary.md/.csv   aggregate tables (lockstep.campaigns.tables)
    replay/seed-<seed>/  ``--replay SEED``: telemetry (and frames) of one flight

Each row is written to a temporary file, flushed to disk and renamed over its final
name, so a kill at any moment leaves every row either whole or absent: a rerun loses at
most the flights that were in progress. Rows whose status is "error" are flown again.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path
from typing import Any

from lockstep.campaigns.engines import code_fingerprint
from lockstep.campaigns.spec import Campaign, CampaignError


class ResultStore:
    def __init__(self, folder: Path, campaign: Campaign) -> None:
        self.folder = folder
        self.campaign = campaign
        self.rows_dir = folder / "rows"

    def open(self) -> None:
        """Create the folder, or check that it holds this campaign."""
        known = self.check_identity()
        self.rows_dir.mkdir(parents=True, exist_ok=True)
        for stale in self.rows_dir.glob(".*.tmp"):  # a row being written when killed
            stale.unlink(missing_ok=True)
        code = code_fingerprint()
        if not known:
            identity = json.loads(json.dumps(self.campaign.identity()))
            _atomic_write(self.folder / "campaign.toml", self.campaign.source)
            _atomic_write(self.folder / "code.json", json.dumps(code, indent=1) + "\n")
            _atomic_write(self.folder / "identity.json",
                          json.dumps(identity, indent=1, sort_keys=True) + "\n")
        else:
            try:
                first = json.loads((self.folder / "code.json").read_text())
            except (OSError, ValueError):
                first = None
            if first != code:
                # Not refused (development goes on between runs), but said: rows flown
                # by other code need not equal the ones this code would fly.
                sys.stderr.write(f"warning: {self.folder} was started by other code "
                                 f"({first}); this run's rows may not be comparable with "
                                 "its earlier ones: use a new --out to be sure\n")

    def check_identity(self) -> bool:
        """True if the folder holds this campaign, False if none; CampaignError if another."""
        identity = json.loads(json.dumps(self.campaign.identity()))
        path = self.folder / "identity.json"
        if not path.exists():
            return False
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise CampaignError(f"{path}: unreadable ({e}); move the folder away") from e
        if stored != identity:
            changed = sorted(k for k in identity if stored.get(k) != identity[k])
            raise CampaignError(
                f"{self.folder} holds another campaign (differs in {changed}): "
                "give another --out or name, or move that folder away")
        return True

    def _row_path(self, seed: int) -> Path:
        return self.rows_dir / f"{seed}.json"

    def write_row(self, row: dict[str, Any]) -> None:
        _atomic_write(self._row_path(int(row["seed"])), json.dumps(row, sort_keys=False) + "\n")

    def read_row(self, seed: int) -> dict[str, Any] | None:
        try:
            return json.loads(self._row_path(seed).read_text())
        except (OSError, ValueError):
            return None  # absent (or not ours): flown again

    def finished(self) -> dict[int, dict[str, Any]]:
        """Rows of this campaign's seeds that need no new flight (any status but error)."""
        out = {}
        seeds = self.campaign.seeds
        for path in self.rows_dir.glob("*.json"):
            if not path.stem.isdigit() or int(path.stem) not in seeds:
                continue
            row = self.read_row(int(path.stem))
            if row is not None and row.get("seed") == int(path.stem) and \
                    row.get("status") != "error":
                out[int(path.stem)] = row
        return out

    def rows(self) -> list[dict[str, Any]]:
        """Every stored row of this campaign's seeds, sorted by seed."""
        found = (self.read_row(int(p.stem)) for p in self.rows_dir.glob("*.json")
                 if p.stem.isdigit() and int(p.stem) in self.campaign.seeds)
        return sorted((r for r in found if r is not None), key=lambda r: r["seed"])

    def write_tables(self, rows: list[dict[str, Any]]) -> None:
        _atomic_write(self.folder / "flights.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
        names: list[str] = []
        for r in rows:
            names += [k for k in r if k not in names]
        tmp = self.folder / "flights.csv.tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=names, restval="")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.folder / "flights.csv")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
