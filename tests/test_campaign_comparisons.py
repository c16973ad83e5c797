"""The comparisons section (lockstep.campaigns.comparisons) from small real campaigns, the
corner-settling metric, and the campaign files' ``base`` and ``gamma2``.

Six short Scenario 1 flights (the law, the cascade and the law with gamma2 = 0.86 on the
same two seeds, a wind of 0 and 1 m/s): the section's numbers must be the rows' numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lockstep.campaigns import comparisons as cmp
from lockstep.campaigns.flight import SETTLE_WINDOW_S, corner_settling
from lockstep.campaigns.spec import CampaignError, load_campaign
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path

LAW = """
name = "law"
scenario = "scenario1"
controller = "finite-time"
flights = 2
max_time_s = 60.0

[params]
SIM_GPS_NOISE = 0.001

[random]
wind_speed_m_s = { cycle = [0.0, 1.0] }
wind_dir_rad = { value = 1.0 }
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory
          ) -> tuple[Path, cmp.Suite, dict[str, int], str, Path]:
    examples = tmp_path_factory.mktemp("examples")
    (examples / "law.toml").write_text(LAW)
    (examples / "law-cascade.toml").write_text('base = "law.toml"\nname = "law-cascade"\n'
                                               'controller = "cascade"\n')
    (examples / "law-g086.toml").write_text('base = "law.toml"\nname = "law-g086"\n'
                                            '[random]\ngamma2 = { value = 0.86 }\n')
    suite = cmp.Suite(pairs=(cmp.Pair("Small", "law", "law-cascade", "n"),),
                    sweeps=(("wind_speed_m_s", "wind (m/s)",
                             cmp.Pair("Wind", "law", "law-cascade", "n")),),
                    gamma=(cmp.Pair("small", "law", "law-g086", "n"),),
                    examples=examples, profile="law")
    runs = tmp_path_factory.mktemp("runs")
    sizes = {"n": 2}
    cmp.fly_all(runs, sizes, suite=suite, workers=1, quiet=True)
    img = tmp_path_factory.mktemp("img")
    return runs, suite, sizes, cmp.section(runs, sizes, img, "img", suite=suite), img


def _rows(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "flights.jsonl").read_text().splitlines()]


def test_section_numbers_are_the_rows(flown) -> None:
    runs, _, _, body, img = flown
    law, cascade, g086 = (_rows(runs / n) for n in ("law", "law-cascade", "law-g086"))
    assert [r["wind_speed_m_s"] for r in cascade] == [r["wind_speed_m_s"] for r in law]
    done = [r for r in law if r["status"] == "completed"]
    done_c = [r for r in cascade if r["status"] == "completed"]
    assert done and done_c, "the small campaigns should complete in a light wind"
    assert f"- finite-time: {len(done)}/2 completed" in body
    assert f"- cascade: {len(done_c)}/2 completed" in body
    both = sorted({r["seed"] for r in done} & {r["seed"] for r in done_c})
    by_seed = {r["seed"]: r for r in law}
    by_seed_c = {r["seed"]: r for r in cascade}
    diff = np.mean([by_seed_c[s]["rmse_y_m"] - by_seed[s]["rmse_y_m"] for s in both])
    mean = np.mean([r["rmse_y_m"] for r in done])
    mean_c = np.mean([r["rmse_y_m"] for r in done_c])
    assert (f"| RMSE y (m) | {cmp._f(mean)} ({len(done)}) | {cmp._f(mean_c)} ({len(done_c)}) | "
            f"{cmp._f(diff)} (n {len(both)}) |") in body
    # gamma2 = 0.86 flew the same conditions and another law: not the same rows
    assert [r["gamma2"] for r in g086] == [0.86, 0.86]
    assert [r["rmse_y_m"] for r in g086] != [r["rmse_y_m"] for r in law]
    # the sweep: one line per wind, its figure written
    assert "| 0 | " in body and "| 1 | " in body
    assert (img / "compare_law.png").read_bytes()[:4] == \
        b"\x89PNG"
    # every figure of the profile with its source, or said to have none
    assert "| wind_speed_m_s | cycle [0.0, 1.0] | judgement, not a measurement" in body
    assert "| SIM_GPS_NOISE | 0.001 | **no source given** |" in body


def test_the_section_replaces_itself_and_keeps_the_rest(flown, tmp_path: Path) -> None:
    body = flown[3]
    md = tmp_path / "results.md"
    md.write_text("# Results\n\n## Tables\n\nkept\n\n## Real photographs\n\nalso kept\n")
    cmp.write_section(md, body)
    first = md.read_text()
    assert first.index("## Tables") < first.index(cmp.SECTION) < first.index("## Real photo")
    cmp.write_section(md, body)
    assert md.read_text() == first
    cmp.write_section(md, cmp.SECTION + "\n\nshorter\n")
    text = md.read_text()
    assert "shorter" in text and "RMSE y" not in text
    assert "kept" in text and "also kept" in text


def test_corner_settling_on_a_flight_that_swings_wide() -> None:
    """The planned path of Scenario 1 flown exactly, except after the second corner (the
    start of the inspection leg), where the estimate starts 5 cm off the leg and comes
    back linearly over 1 s: within 2 cm at 0.6 s, within 10 cm at once."""
    mission = load_plan(scenario_path("scenario1"))
    scene = bundled_scene("scenario1")
    from companion.trajectory import waypoints_from_mission

    start = np.asarray(scene.spawn_enu_m, dtype=float)
    legs = waypoints_from_mission(mission, scene.origin, scene.origin.alt_m + start[2], start,
                                  ground_z_m=start[2])
    points = [start] + [np.asarray(leg.target_m) for leg in legs]
    rows, t, dt = [], 0.0, 0.02
    for k in range(len(points) - 1):
        a, b = points[k], points[k + 1]
        n = int(np.linalg.norm(b - a) / (0.2 * dt))
        for i in range(n):
            p = a + (b - a) * i / n
            if k == 2:  # the inspection leg (y) with an offset in x
                p = p + np.array([0.05 * max(0.0, 1.0 - i * dt), 0.0, 0.0])
            rows.append({"time_s": t, "armed": 1, "pos_x": p[0], "pos_y": p[1], "pos_z": p[2]})
            t += dt
    out = corner_settling(rows, mission, scene)
    assert out["settle_c2_2cm_s"] == pytest.approx(0.62, abs=0.03)
    assert out["settle_c2_10cm_s"] == 0.0
    assert out["settle_c1_2cm_s"] == out["settle_c3_2cm_s"] == out["settle_c4_2cm_s"] == 0.0
    assert out["corners_unsettled_2cm"] == 0
    # never back within 2 cm: not settled (None), counted
    for r in rows:
        if abs(r["pos_z"] - 1.5) < 1e-3 and 0.1 < r["pos_y"] < 1.4:
            r["pos_x"] += 0.03
    out = corner_settling(rows, mission, scene)
    assert out["settle_c2_2cm_s"] is None and out["corners_unsettled_2cm"] == 1
    assert SETTLE_WINDOW_S > 1.0


def test_base_files_and_gamma2(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text(LAW)
    (tmp_path / "b.toml").write_text('base = "a.toml"\nflights = 5\n[params]\n'
                                     'SIM_GUST_L = 3.0\n[random]\ngamma2 = { value = 0.86 }\n')
    b = load_campaign(tmp_path / "b.toml")
    assert b.name == "b" and b.flights == 5 and b.max_time_s == 60.0
    assert b.params == {"SIM_GPS_NOISE": 0.001, "SIM_GUST_L": 3.0}
    assert [d.name for d in b.random] == ["wind_speed_m_s", "wind_dir_rad", "gamma2"]
    assert "# ---- base: a.toml" in b.source
    (tmp_path / "c.toml").write_text('base = "b.toml"\n')
    with pytest.raises(CampaignError, match="one level"):
        load_campaign(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('base = "b.toml"\n'.replace("b.toml", "a.toml") +
                                     'controller = "cascade"\n[random]\n'
                                     'gamma2 = { value = 0.86 }\n')
    with pytest.raises(CampaignError, match="gamma2: the finite-time law's"):
        load_campaign(tmp_path / "d.toml")
    (tmp_path / "e.toml").write_text('base = "a.toml"\n[random]\ngamma2 = { value = 1.5 }\n')
    with pytest.raises(CampaignError, match="gamma2"):
        load_campaign(tmp_path / "e.toml")
