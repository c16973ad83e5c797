"""Campaigns (lockstep.campaigns): files, determinism across engines, resumption, tables.

A small real campaign: Scenario 1 flown by the finite-time law with wind, gusts and GPS
noise drawn per seed. The rows flown in this process are the reference every engine,
worker count and resumed run must reproduce exactly (all but the wall-clock column).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lockstep.campaigns.flight import comparable
from lockstep.campaigns.run import replay, run_campaign
from lockstep.campaigns.spec import CampaignError, parse_campaign

CAMPAIGN = """
name = "tiny"
scenario = "scenario1"
controller = "finite-time"
flights = 4
first_seed = 100
max_time_s = 60.0
group_by = ["SIM_MOT_FAIL"]

[params]
SIM_GUST_L = 5.0

[random]
wind_speed_m_s = { uniform = [0.0, 1.5] }
wind_dir_rad = { uniform = [0.0, 6.283185307179586] }
SIM_GUST_STD = { uniform = [0.0, 0.3] }
SIM_GPS_NOISE = { normal = [0.0, 0.002], clip = [0.0, 0.005] }
SIM_MOT_FAIL = { cycle = [0, 2] }
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """The campaign flown in this process (one worker): its folder and rows."""
    folder = tmp_path_factory.mktemp("campaign") / "tiny"
    campaign = parse_campaign(CAMPAIGN)
    rows = run_campaign(campaign, folder, workers=1, quiet=True)
    return folder, rows


def _same(a: list[dict], b: list[dict]) -> bool:
    return [comparable(r) for r in a] == [comparable(r) for r in b]


# --- campaign files ------------------------------------------------------------------------


def test_draws_depend_on_seed_and_name_only() -> None:
    campaign = parse_campaign(CAMPAIGN)
    more = parse_campaign(CAMPAIGN.replace("[random]\n",
                                           "[random]\nSIM_VEL_NOISE = { uniform = [0, 0.1] }\n"))
    for seed in (100, 101, 7):
        a, b = campaign.inputs(seed), more.inputs(seed)
        assert {k: b[k] for k in a} == a  # adding a quantity changed none of the others
    assert campaign.inputs(100) != campaign.inputs(101)
    draws = [campaign.inputs(s)["SIM_GPS_NOISE"] for s in range(2000)]
    assert min(draws) >= 0.0 and max(draws) <= 0.005  # clipped into its stated range
    winds = np.array([campaign.inputs(s)["wind_speed_m_s"] for s in range(2000)])
    assert winds.min() >= 0.0 and winds.max() <= 1.5 and abs(winds.mean() - 0.75) < 0.05


@pytest.mark.parametrize(("edit", "message"), [
    (("flights = 4", "flights = 0"), "flights must be"),
    (("controller = \"finite-time\"", "controller = \"pid\""), "controller must be one of"),
    (("SIM_GUST_L = 5.0", "SIM_GUST_L = 5000.0"), "SIM_GUST_L"),
    (("SIM_GUST_L = 5.0", "NOT_A_PARAM = 1.0"), "unknown parameter"),
    (("clip = [0.0, 0.005]", "clip = [0.0, 50.0]"), "outside the parameter's range"),
    ((", clip = [0.0, 0.005]", ""), "give normal a clip"),
    (("cycle = [0, 2]", "uniform = [0, 2]"), "integer parameter"),
    (("cycle = [0, 2]", "cycle = [0, 5]"), "outside the parameter's range"),
    (("group_by = [\"SIM_MOT_FAIL\"]", "group_by = [\"SIM_GUST_STD\"]"), "group_by"),
    (("wind_speed_m_s", "wind_sped_m_s"), "neither a parameter"),
    (("max_time_s = 60.0", "max_time = 60.0"), "unknown keys"),
    (("[random]\n", "[random]\nbrightness = { value = 0.5 }\n"), "image quantities need"),
])
def test_bad_campaign_files_are_refused_with_the_reason(edit: tuple[str, str],
                                                        message: str) -> None:
    assert edit[0] in CAMPAIGN
    with pytest.raises(CampaignError, match=message):
        parse_campaign(CAMPAIGN.replace(*edit))


# --- determinism, resumption, replay, tables -----------------------------------------------


def test_same_rows_with_two_process_workers_and_on_dask(reference, tmp_path: Path) -> None:
    _folder, rows = reference
    assert [r["seed"] for r in rows] == [100, 101, 102, 103]
    assert len({json.dumps(comparable(r)) for r in rows}) == 4  # the seeds differ
    campaign = parse_campaign(CAMPAIGN)
    pool = run_campaign(campaign, tmp_path / "pool", workers=2, quiet=True)
    assert _same(pool, rows)
    pytest.importorskip("distributed")
    dask = run_campaign(campaign, tmp_path / "dask", engine="dask", workers=2, quiet=True)
    assert _same(dask, rows)
    # The files too (rows sorted by seed), not only the returned rows.
    for other in ("pool", "dask"):
        stored = [json.loads(line) for line in
                  (tmp_path / other / "flights.jsonl").read_text().splitlines()]
        assert _same(stored, rows)


def test_resumes_after_a_kill_mid_campaign(reference, tmp_path: Path) -> None:
    _, rows = reference
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN.replace("flights = 4", "flights = 40"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "lockstep.campaign", str(path), "--out",
                             str(out), "--workers", "2", "--quiet"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows_dir = out / "tiny" / "rows"
    try:
        deadline = time.monotonic() + 120.0
        while len(list(rows_dir.glob("*.json"))) < 2:
            assert proc.poll() is None, "the campaign ended before it was killed"
            assert time.monotonic() < deadline, "no flight finished in 120 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the campaign process only: no clean-up runs
        proc.wait(timeout=10)
        # Its pool workers notice and exit instead of flying on as orphans.
        deadline = time.monotonic() + 15.0
        while _group_alive(proc.pid):
            assert time.monotonic() < deadline, "pool workers outlived the campaign process"
            time.sleep(0.1)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    kept = {int(p.stem): p.read_text() for p in rows_dir.glob("*.json")}
    assert 2 <= len(kept) < 40 and not (out / "tiny" / "flights.csv").exists()
    # Rerun with the first four seeds only: the kept rows are not flown again.
    campaign = parse_campaign(CAMPAIGN)
    resumed = run_campaign(campaign, out / "tiny", workers=1, quiet=True)
    assert _same(resumed, rows)
    for seed, text in kept.items():
        assert (rows_dir / f"{seed}.json").read_text() == text
    durations = {r["seed"]: r["duration_s"] for r in resumed}
    assert all(durations[s] == json.loads(kept[s])["duration_s"] for s in kept if s < 104)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_folder_of_another_campaign_is_refused(reference) -> None:
    folder, _ = reference
    other = parse_campaign(CAMPAIGN.replace("uniform = [0.0, 1.5]", "uniform = [0.0, 2.5]"))
    with pytest.raises(CampaignError, match="holds another campaign"):
        run_campaign(other, folder, workers=1, quiet=True)


def test_replay_from_the_seed_alone(reference) -> None:
    folder, rows = reference
    target = replay(parse_campaign(CAMPAIGN), folder, 102)
    row = json.loads((target / "row.json").read_text())
    assert comparable(row) == comparable(rows[2])
    with open(target / "telemetry" / "telemetry.csv") as f:
        telemetry = list(csv.DictReader(f))
    assert float(telemetry[-1]["time_s"]) == pytest.approx(row["flight_time_s"])
    inspect = np.array([float(t["err_x"]) for t in telemetry if t["phase"] == "inspect"])
    assert np.sqrt(np.mean(inspect**2)) == pytest.approx(row["rmse_x_m"])


def test_tables_from_the_rows(reference) -> None:
    folder, rows = reference
    with open(folder / "flights.csv") as f:
        flights = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in flights] == [100, 101, 102, 103]
    completed = [r for r in rows if r["status"] == "completed"]
    assert completed, "no flight of the small campaign completed"
    summary = (folder / "summary.md").read_text()
    assert f"{len(completed)} completed" in summary
    with open(folder / "summary.csv") as f:
        table = list(csv.DictReader(f))
    stats = {(r["section"], r["quantity"]): r for r in table if r["section"] != "group"}
    rmse = np.array([r["rmse_y_m"] for r in completed])
    assert float(stats["metric", "rmse_y_m"]["mean"]) == pytest.approx(rmse.mean())
    assert float(stats["metric", "rmse_y_m"]["max"]) == pytest.approx(rmse.max())
    assert int(stats["input", "wind_speed_m_s"]["n"]) == 4
    assert f"| rmse_y_m | {len(completed)} | {rmse.mean():.4g} |" in summary
    # The sweep's groups: seeds 100, 102 have SIM_MOT_FAIL 0, seeds 101, 103 have 2.
    assert [r["SIM_MOT_FAIL"] for r in rows] == [0, 2, 0, 2]
    for value in (0, 2):
        members = [r for r in completed if r["SIM_MOT_FAIL"] == value]
        group = [r for r in table if r["section"] == "group" and
                 r["SIM_MOT_FAIL"] == str(value) and r["quantity"] == "rmse_y_m"]
        assert len(group) == 1
        assert float(group[0]["mean"]) == pytest.approx(np.mean([r["rmse_y_m"]
                                                                 for r in members]))
    for name in ("metrics.png", "sweep_SIM_MOT_FAIL.png"):
        assert (folder / "plots" / name).read_bytes()[:4] == b"\x89PNG"


def test_compare_two_controllers_on_the_same_seeds(reference, tmp_path: Path) -> None:
    from lockstep.campaigns.compare import compare

    folder, rows = reference
    cascade = parse_campaign(CAMPAIGN.replace('controller = "finite-time"',
                                              'controller = "cascade"')).with_flights(2)
    other = run_campaign(cascade, tmp_path / "cascade", workers=1, quiet=True)
    assert [r["wind_speed_m_s"] for r in other] == [r["wind_speed_m_s"] for r in rows[:2]]
    markdown, table = compare(folder, tmp_path / "cascade")
    both = [s for s in (0, 1) if rows[s]["status"] == other[s]["status"] == "completed"]
    assert f"2 seeds in both, {len(both)} completed by both" in markdown
    lines = {r["metric"]: r for r in csv.DictReader(table.splitlines())}
    if both:
        diff = np.mean([other[s]["rmse_y_m"] - rows[s]["rmse_y_m"] for s in both])
        assert float(lines["rmse_y_m"]["mean_b_minus_a"]) == pytest.approx(diff)
    # Another wind for one seed: not the same conditions, refused.
    jsonl = tmp_path / "cascade" / "flights.jsonl"
    changed = [json.loads(line) for line in jsonl.read_text().splitlines()]
    changed[1]["wind_speed_m_s"] += 0.1
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in changed))
    with pytest.raises(SystemExit, match="different inputs"):
        compare(folder, tmp_path / "cascade")
