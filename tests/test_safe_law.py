"""The law on a real estimate, in lockstep (simulated time): Scenario 1 flown on the SITL
with an EKF-like estimator error (sitl.sensors.ESTIMATOR_PROFILES, matched to PX4 SIH)
and with a wrong hover thrust. What a real PX4 or ArduPilot showed and our perfect state
hid: the gain jumping to 1000 at every noisy crossing of M, a z offset from the hover
thrust, a tip-over at touchdown."""

from __future__ import annotations

import numpy as np
import pytest

from companion.controller import ControllerConfig
from lockstep.runner import Link, RunResult, fly_finite_time
from lockstep.scenes import bundled_scene
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from sitl.sensors import ESTIMATOR_PROFILES

MISSION = load_plan(scenario_path("scenario1"))
SCENE = bundled_scene("scenario1")


def _fly(params: dict[str, float], config: ControllerConfig | None = None) -> RunResult:
    return fly_finite_time(MISSION, SCENE, params=params, config=config, max_time_s=90.0)


def _max_tilt_deg(result: RunResult) -> float:
    roll, pitch = result.column("sp_roll"), result.column("sp_pitch")
    ok = np.isfinite(roll) & np.isfinite(pitch)
    cos_tilt = np.cos(roll[ok]) * np.cos(pitch[ok])
    return float(np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0))).max())


def _phases(result: RunResult) -> list[str]:
    return [text.removeprefix("Phase: ") for _, text in result.events]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gps_grade_estimate_flies_lands_and_keeps_its_speed_limit(seed: int) -> None:
    result = _fly({**ESTIMATOR_PROFILES["gps"], "SIM_SEED": seed})
    assert result.landed and result.disarmed
    # The autopilot may disarm during the thrust ramp (its land detector): landed too.
    phases = _phases(result)
    assert phases[:4] == ["takeoff", "inspect", "descend", "touchdown"]
    assert phases[4:] in ([], ["landed"])
    # The true speed: the limit, up to the estimate's own velocity error, which no
    # controller can see (PX4's own controller on PX4 SIH's estimate reached 0.54-0.69
    # m/s at a 0.2 m/s command; this estimate's velocity is off by up to ~0.3 m/s).
    flying = result.column("armed") > 0.5
    for axis in "xyz":
        true_speed = np.abs(result.column(f"true_v{axis}")[flying])
        assert true_speed.max() < 0.6, (axis, true_speed.max())
        # rare and brief: seed 1 has 1.6 % (0.46 s at 0.55 m/s on y, 17.4 s in) since
        # the pad moved beside the line (the estimate's error falls elsewhere on the path)
        assert np.mean(true_speed > 0.5) < 0.02
    # No limit cycle: the commanded tilt stays far from the 30 degree limit (the paper's
    # unbounded gain drove it to the limit at 1.3 Hz on this estimate).
    assert _max_tilt_deg(result) < 15.0
    # Level on the ground: nothing but a level attitude once touchdown is detected.
    phase = np.array([r["phase"] for r in result.rows])
    on_ground = np.isin(phase, ["touchdown", "landed"])
    assert np.abs(result.column("sp_roll")[on_ground]).max() < 1e-9
    assert np.abs(result.column("sp_pitch")[on_ground]).max() < 1e-9


def test_rtk_grade_estimate_tracks_to_centimetres() -> None:
    result = _fly({**ESTIMATOR_PROFILES["rtk"], "SIM_SEED": 1})
    assert result.landed and result.disarmed and result.metrics["speed_limit_respected"]
    for axis in "xyz":
        assert result.metrics[axis]["rmse_m"] < 0.05, result.metrics


def test_a_wrong_hover_thrust_is_learned_in_flight() -> None:
    # The autopilot's hover thrust read 9 % high (as ArduCopter's MOT_THST_HOVER 0.39
    # against about 0.37 flown): with the paper's law alone z sits ~0.1 m low.
    hover = 0.3576 * 1.09
    result = _fly({}, ControllerConfig(hover_thrust=hover))
    assert result.landed and result.disarmed
    assert result.metrics["z"]["rmse_m"] < 0.01, result.metrics


@pytest.mark.parametrize(("delay_s", "loss"), [(0.1, 0.3), (0.15, 0.3)])
def test_a_late_lossy_link_is_flown_by_prediction(delay_s: float, loss: float) -> None:
    # 100-150 ms each way and 30 % of the messages lost both ways (issue: 100 ms alone
    # drove the paper's loop into 27 m/s and the ground). The companion predicts the
    # state to when its setpoint takes effect (the state's age plus the uplink's delay).
    link = Link.symmetric(delay_s, loss=loss, seed=5)
    result = fly_finite_time(MISSION, SCENE, link=link, max_time_s=90.0)
    assert result.completed and result.landed and result.disarmed
    for axis in "xyz":
        assert result.metrics[axis]["rmse_m"] < 0.03, result.metrics
        assert np.abs(result.column(f"true_v{axis}")).max() < 0.5


def test_the_report_never_prints_a_broken_speed_limit_as_kept() -> None:
    # It printed "0.888 < 0.5" for a flight that broke the limit.
    from companion.metrics import format_table2

    metrics = {"samples": 1, **{a: {"rmse_m": 0.0, "max_abs_m": 0.0, "mean_abs_m": 0.0,
                                    "max_abs_speed_m_s": 0.888 if a == "x" else 0.2,
                                    "speed_limit_m_s": 0.5} for a in "xyz"}}
    table = format_table2(metrics)
    assert "0.888 >= 0.5 (EXCEEDED)" in table and "0.200 < 0.5" in table
    assert "0.888 <" not in table
