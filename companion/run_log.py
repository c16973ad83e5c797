"""Evidence of a run: ``runs/<id>/`` with telemetry.csv, events.jsonl, flight.tlog, summary.json.

One schema for the MAVLink companion and the lockstep runner, so that every report,
table and plot is produced the same way from either.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from companion.controller import ControlOutput, VehicleState

TELEMETRY_COLUMNS = (
    "time_s", "phase", "mode", "armed",
    "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz",
    "pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z",
    "err_x", "err_y", "err_z", "u_x", "u_y", "u_z",
    "thrust", "sp_qw", "sp_qx", "sp_qy", "sp_qz", "sp_roll", "sp_pitch", "sp_yaw",
    "state_age_s",  # now - state time when the setpoint was computed (vehicle time)
    # the simulator's truth, in lockstep runs only (empty over MAVLink)
    "true_x", "true_y", "true_z", "true_vx", "true_vy", "true_vz", "true_tilt_deg",
)


def new_run_id(prefix: str = "run") -> str:
    return f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{int(time.time() * 1e3) % 1000:03d}"


def telemetry_row(state: VehicleState, out: ControlOutput | None, *, phase: str, mode: str,
                  armed: bool, state_age_s: float | None = None) -> dict[str, Any]:
    # One literal per group (tolist() gives the floats): a row is built every control
    # step. The key order is the historical one (pos/vel interleaved per axis).
    px, py, pz = np.asarray(state.pos_enu_m, dtype=float).tolist()
    vx, vy, vz = np.asarray(state.vel_enu_m_s, dtype=float).tolist()
    row: dict[str, Any]
    if out is None:
        row = {"time_s": round(state.time_s, 6), "phase": phase, "mode": mode,
               "armed": int(armed), "pos_x": px, "vel_x": vx, "pos_y": py, "vel_y": vy,
               "pos_z": pz, "vel_z": vz}
    else:  # (the same keys in the same order, one literal)
        rx, ry, rz = out.ref.pos_m.tolist()
        rvx, rvy, rvz = out.ref.vel_m_s.tolist()
        ex, ey, ez = out.error_m.tolist()
        ux, uy, uz = out.u_m_s2.tolist()
        qw, qx, qy, qz = out.setpoint.q_wxyz.tolist()
        sp = out.setpoint
        row = {"time_s": round(state.time_s, 6), "phase": phase, "mode": mode,
               "armed": int(armed), "pos_x": px, "vel_x": vx, "pos_y": py, "vel_y": vy,
               "pos_z": pz, "vel_z": vz,
               "ref_x": rx, "ref_vx": rvx, "err_x": ex, "u_x": ux,
               "ref_y": ry, "ref_vy": rvy, "err_y": ey, "u_y": uy,
               "ref_z": rz, "ref_vz": rvz, "err_z": ez, "u_z": uz,
               "thrust": out.thrust, "sp_qw": qw, "sp_qx": qx, "sp_qy": qy, "sp_qz": qz,
               "sp_roll": sp.roll_rad, "sp_pitch": sp.pitch_rad, "sp_yaw": sp.yaw_rad}
    if state_age_s is not None:
        row["state_age_s"] = round(state_age_s, 6)
    return row


@dataclass
class RunLog:
    """Writes a run folder incrementally (a crash still leaves what was flown)."""

    directory: Path
    rows: list[dict[str, Any]] = field(default_factory=list)
    _csv: IO[str] | None = None
    _writer: csv.DictWriter | None = None
    _events: IO[str] | None = None

    @classmethod
    def create(cls, root: Path, run_id: str | None = None) -> RunLog:
        directory = Path(root) / (run_id or new_run_id())
        directory.mkdir(parents=True, exist_ok=False)
        log = cls(directory)
        log._csv = open(directory / "telemetry.csv", "w", newline="")  # noqa: SIM115
        log._writer = csv.DictWriter(log._csv, fieldnames=TELEMETRY_COLUMNS, restval="")
        log._writer.writeheader()
        log._events = open(directory / "events.jsonl", "w")  # noqa: SIM115
        return log

    @property
    def tlog_path(self) -> Path:
        return self.directory / "flight.tlog"

    def row(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if self._writer is not None:
            self._writer.writerow(row)

    def event(self, time_s: float, kind: str, **data: Any) -> None:
        if self._events is not None:
            self._events.write(json.dumps({"time_s": round(time_s, 6), "event": kind, **data},
                                          default=_jsonable) + "\n")
            self._events.flush()

    def summary(self, summary: dict[str, Any]) -> None:
        (self.directory / "summary.json").write_text(
            json.dumps(summary, indent=2, default=_jsonable) + "\n")

    def close(self) -> None:
        for f in (self._csv, self._events):
            if f is not None:
                f.close()
        self._csv = self._events = None


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def read_telemetry(path: Path) -> dict[str, np.ndarray]:
    """telemetry.csv as columns (numbers as float arrays, text columns as str arrays)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, np.ndarray] = {}
    for name in TELEMETRY_COLUMNS:
        values = [r.get(name, "") for r in rows]
        if name in ("phase", "mode"):
            out[name] = np.array(values, dtype=str)
        else:
            out[name] = np.array([float(v) if v not in ("", None) else np.nan for v in values])
    return out
