"""The law on a real estimate, in lockstep (simulated time): Scenario 1 flown on the SITL
with an EKF-like estimator error (sitl.sensors.ESTIMATOR_PROFILES, matched to PX4 SIH)
and with a wrong hover thrust. What a real PX4 or ArduPilot showed and our perfect state
hid: the gain jumping to 1000 at every noisy crossing of M, a z offset from the hover
thrust, a tip-over at touchdown."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from companion.controller import ControllerConfig, VehicleState, control_step, ramp_output
from companion.state_predictor import StatePredictor
from companion.trajectory import Trajectory
from lockstep.campaigns.flight import fly_seed
from lockstep.campaigns.spec import load_campaign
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


GPS_SEEDS = (1, 2, 3)


@functools.cache
def _gps_flight(seed: int) -> RunResult:
    return _fly({**ESTIMATOR_PROFILES["gps"], "SIM_SEED": seed})


def _true_speeds(result: RunResult, axis: str) -> np.ndarray:
    flying = result.column("armed") > 0.5
    return np.abs(result.column(f"true_v{axis}")[flying])


@pytest.mark.parametrize("seed", GPS_SEEDS)
def test_gps_grade_estimate_flies_lands_and_keeps_its_speed_limit(seed: int) -> None:
    result = _gps_flight(seed)
    assert result.landed and result.disarmed
    # The autopilot may disarm during the thrust ramp (its land detector): landed too.
    phases = _phases(result)
    assert phases[:4] == ["takeoff", "inspect", "descend", "touchdown"]
    assert phases[4:] in ([], ["landed"])
    # The true speed within the limit although the estimate's own velocity is off by up
    # to ~0.3 m/s, which no controller can see (PX4's own controller on PX4 SIH's
    # estimate reached 0.54-0.69 m/s at a 0.2 m/s command): the governor holds M less 3
    # sigma of that error (0.37-0.47 m/s true on these seeds; up to 0.55 with M - 0.1).
    for axis in "xyz":
        true_speed = _true_speeds(result, axis)
        assert true_speed.max() < 0.5, (axis, true_speed.max())
    # No limit cycle: the commanded tilt stays far from the 30 degree limit (the paper's
    # unbounded gain drove it to the limit at 1.3 Hz on this estimate).
    assert _max_tilt_deg(result) < 15.0
    # Level on the ground: nothing but a level attitude once touchdown is detected.
    phase = np.array([r["phase"] for r in result.rows])
    on_ground = np.isin(phase, ["touchdown", "landed"])
    assert np.abs(result.column("sp_roll")[on_ground]).max() < 1e-9
    assert np.abs(result.column("sp_pitch")[on_ground]).max() < 1e-9


def test_gps_grade_estimate_goes_over_the_speed_limit_rarely() -> None:
    # Above 0.5 m/s true: rare over the flights (a seed alone may meet a stretch of the
    # estimate's drift: 0-2.8 % of one flight's samples over seeds 1-35, on any code).
    for axis in "xyz":
        speeds = np.concatenate([_true_speeds(_gps_flight(seed), axis) for seed in GPS_SEEDS])
        assert np.mean(speeds > 0.5) < 0.01, axis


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


@pytest.mark.parametrize(("hover_error", "max_rise_m_s", "max_overshoot_m"), [
    (-0.15, 0.25, 0.05), (-0.05, 0.25, 0.05), (0.0, 0.25, 0.05), (0.05, 0.25, 0.05),
    # a vehicle 15 % and 20 % lighter than configured (no payload; the outdoor campaigns'
    # mass range): before TAKEOFF_TRUST_LOW 0.75 the lift-off taught 0.95 x and it climbed
    # at 0.35 / 0.51 m/s true, 0.23 / 0.51 m past the reference (held)
    (0.15, 0.25, 0.05), (0.25, 0.25, 0.05),
    # 23 % lighter: it lifts below TAKEOFF_MIN_LIFT, the ramp pauses and the rise, still
    # accelerating at the held thrust, is the lift-off
    (0.3, 0.4, 0.15)])
def test_take_off_finds_the_hover_thrust_without_a_jump(
        hover_error: float, max_rise_m_s: float, max_overshoot_m: float) -> None:
    # The configured hover thrust off (MOT_THST_HOVER 0.39 against ~0.37 flown is 5 %):
    # the take-off ramp lifts off gently, and the thrust at lift-off tells the hover
    # thrust, before the mission's reference starts. (Before the ramp: 15 % low never left
    # the ground, 15 % high climbed at 0.58 m/s and 0.34 m past the reference.)
    true_hover = 0.3576
    config = ControllerConfig(hover_thrust=true_hover * (1.0 + hover_error))
    result = _fly({}, config)
    assert result.completed and result.landed and result.disarmed
    takeoff = np.array([r["phase"] == "takeoff" for r in result.rows])
    rise = result.column("true_vz")[takeoff]
    assert rise.max() < max_rise_m_s  # the take-off leg climbs at 0.2 m/s
    overshoot = (result.column("true_z") - result.column("ref_z"))[takeoff]
    assert overshoot.max() < max_overshoot_m
    assert result.hover_thrust_learned == pytest.approx(true_hover, rel=0.02)
    assert result.corrections_absorbed_m == 0.0  # a perfect state: nothing to absorb


@pytest.mark.parametrize("drift_m_s", [0.05, 0.08])
def test_a_height_estimate_drifting_up_on_the_ground_is_not_a_lift_off(drift_m_s: float) -> None:
    # PX4 SIH (a bench run at low load): EKF2's height rose 5 cm at 0.07 m/s while the
    # vehicle sat on the ground at 0.92 x the hover thrust; read as a lift-off, the law
    # took over with the vehicle still sitting, tilted it 9 degrees on its legs against
    # EKF2's drifting horizontal estimate, and it left the ground at 0.70 m/s true. A
    # lift-off is now the estimate rising at 0.1 m/s, not 5 cm up: a slow drift keeps the
    # ramp going until the vehicle really lifts. (Before: 0.05 m/s climbed at 0.29 m/s
    # true; 0.08 m/s never left the ground.) Once off the pad the estimate takes its
    # climb back within seconds (SIM_EKF_Z_TAU), and the law, flying on it, climbs the
    # faster meanwhile: 0.29 / 0.33 m/s true against the take-off leg's 0.2 m/s.
    true_hover = 0.3576
    result = _fly({"SIM_EKF_GND_VZ": drift_m_s})
    assert result.completed and result.landed and result.disarmed
    takeoff = np.array([r["phase"] == "takeoff" for r in result.rows])
    assert result.column("true_vz")[takeoff].max() < 0.4
    for axis in "xy":
        assert np.abs(result.column(f"true_v{axis}")[takeoff]).max() < 0.25
    assert result.hover_thrust_learned == pytest.approx(true_hover, rel=0.02)


def test_white_noise_on_the_pad_is_not_a_lift_off() -> None:
    # 5 mm of white noise on the estimate (SIM_GPS_NOISE 0.005, the campaigns' top): its
    # low-passed speed crossed the 0.1 m/s lift-off with the vehicle on the pad (this
    # seed, and campaign seed 47), teaching a hover thrust 7 % low; the flight was held.
    # The rise is now a slope over 0.3 s (LIFTOFF_WINDOW_S).
    result = _fly({"SIM_GPS_NOISE": 0.005, "SIM_SEED": 8})
    assert result.completed and result.landed and result.disarmed
    assert result.hover_thrust_learned == pytest.approx(0.3576, rel=0.02)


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


@pytest.mark.parametrize("drift_m_s", [0.2, 0.3])
def test_a_rangefinder_tells_a_lift_off_from_an_estimate_climbing_on_the_pad(
        drift_m_s: float) -> None:
    # PX4 SIH (session 9's bench, its log beside SIH's truth): EKF2's height climbed at
    # 0.15-0.33 m/s, 0.3-1.1 m, with the vehicle still on the pad at 0.85-0.9 x the hover
    # thrust (its IMU's vibration noise under thrust; the baro deadzone EKF2 applies in
    # ground effect), no estimate-based rule can tell that from a lift-off, and the
    # flights sat and were held, or lurched up at 0.63 m/s true. SIH's downward
    # rangefinder read 0.00 m throughout. Without one the ramp is fooled here too (the
    # flight sits and is held); with one it lifts off at the true hover thrust.
    true_hover = 0.3576
    blind = _fly({"SIM_EKF_GND_VZ": drift_m_s})
    assert not blind.completed  # the hazard is real in this model
    result = _fly({"SIM_EKF_GND_VZ": drift_m_s, "SIM_RNG_MAX": 10.0})
    assert result.completed and result.landed and result.disarmed
    assert result.hover_thrust_learned == pytest.approx(true_hover, rel=0.02)
    takeoff = np.array([r["phase"] == "takeoff" for r in result.rows])
    assert result.column("true_vz")[takeoff].max() < 0.4
    for axis in "xyz":
        assert _true_speeds(result, axis).max() < 0.5, axis
    # and flown on it: the true height follows the take-off's reference, not the
    # estimate's climb (on the estimate it started 0.6-0.9 m up: PX4 SIH fell back onto
    # the pad that way, tests' note at mission_flight.TAKEOFF_RANGE_HANDOVER_M)
    pad_z = result.column("true_z")[0]
    airborne = takeoff & (result.column("true_z") > pad_z + 0.05)
    assert airborne.any()
    assert np.abs((result.column("true_z") - result.column("ref_z"))[airborne]).max() < 0.1


OUTDOOR_S1 = (Path(__file__).resolve().parents[1] / "lockstep" / "campaigns" / "examples" /
              "scenario1-outdoor.toml")


@pytest.mark.parametrize("seed", [3, 14, 19])
def test_outdoor_flights_keep_the_true_speed_under_the_limit(seed: int) -> None:
    # Seeds of the outdoor campaign (GPS-grade estimate, wind, mass +-20 %, link delay)
    # whose TRUE speed passed M = 0.5 m/s with the governor at M - 0.1 m/s on the
    # estimate's velocity: 0.599 m/s (seed 3, along the leg), 0.571 (14, the slanted
    # descent) and 0.542 (19, take-off and descent). The estimate's velocity is off the
    # truth by 0.08 m/s std (0.3 at the peaks): the governor now holds the velocity the law
    # flies on below M - 3 x that (ControllerConfig.speed_margin_m_s), the velocity taken
    # where the acceleration already commanded will carry it (predict_governed).
    row = fly_seed(load_campaign(OUTDOOR_S1), seed)
    assert row["status"] == "completed", row.get("outcome")
    for axis in "xyz":
        assert row[f"max_true_v_{axis}_m_s"] < 0.5, (axis, row[f"max_true_v_{axis}_m_s"])


SWEEP_LATENCY = OUTDOOR_S1.with_name("sweep-latency.toml")


@pytest.mark.parametrize(("seed", "delay_s"), [(23, 0.1), (34, 0.15)])
def test_a_late_link_does_not_hide_the_take_offs_climb(seed: int, delay_s: float) -> None:
    # The latency sweep's seeds at 0.1 and 0.15 s one way: with the ramp telling the
    # predictor it commanded no acceleration, the climb the delay hides was missing at
    # hand-over and the take-off reached 0.589 / 0.606 m/s true (7 of 50 flights above
    # 0.5 m/s vertically; 2 now, seeds 29 and 38 at 0.546 and 0.515: the ramp's thrust is
    # predicted as the acceleration it gives off the ground).
    row = fly_seed(load_campaign(SWEEP_LATENCY), seed)
    assert row["link_delay_s"] == pytest.approx(delay_s)
    assert row["status"] == "completed", row.get("outcome")
    assert row["max_true_v_z_m_s"] < 0.5, row["max_true_v_z_m_s"]


# --- the take-off ramp in wind ---------------------------------------------------------

CROSSWIND_M_S = 6.0  # steady, from the West (SIM_WIND_E), no gusts; a perfect estimate


@functools.cache
def _crosswind_take_off(takeoff_tilt_deg: float) -> tuple[float, float]:
    """(largest true horizontal speed in the 2 s after the vehicle left the ground, its
    largest drift from the pad in the 3 s after), Scenario 1's take-off in the wind."""
    config = ControllerConfig(hover_thrust=0.3576,
                              takeoff_max_tilt_rad=math.radians(takeoff_tilt_deg))
    result = fly_finite_time(MISSION, SCENE, params={"SIM_WIND_E": CROSSWIND_M_S,
                                                     "SIM_GUST_STD": 0.0},
                             config=config, max_time_s=12.0)
    t, z = result.column("time_s"), result.column("true_z")
    left_s = float(t[np.argmax(z > z[0] + 0.002)])
    assert left_s < 10.0, "never left the ground"
    speed = np.hypot(result.column("true_vx"), result.column("true_vy"))
    drift = np.hypot(result.column("true_x") - result.column("true_x")[0],
                     result.column("true_y") - result.column("true_y")[0])
    return (float(speed[(t >= left_s) & (t <= left_s + 2.0)].max()),
            float(drift[t <= left_s + 3.0].max()))


def test_the_take_off_ramp_holds_the_vehicle_against_a_wind_from_when_it_may_be_light() -> None:
    # Level on thrust alone until the lift-off was read (0.6-0.8 s after the vehicle
    # left), the ramp let a 6 m/s wind blow it to 0.44 m/s (M is 0.5) and 0.5 m off the
    # pad; held horizontally from TAKEOFF_RAMP_SLOW_FROM on, tilted at most 8 degrees,
    # 0.27 m/s and 0.36 m. (Tilt 0 is the level ramp.)
    level_speed, level_drift = _crosswind_take_off(0.0)
    held_speed, held_drift = _crosswind_take_off(8.0)
    assert level_speed > 0.4 and level_drift > 0.45
    assert held_speed < 0.32 and held_drift < 0.42


def test_the_ramps_setpoint_keeps_its_thrust_upward_and_tilts_at_most_the_limit() -> None:
    config = ControllerConfig(hover_thrust=0.4, takeoff_max_tilt_rad=math.radians(2.0))
    held = control_step(VehicleState(0.0, np.array([0.3, 0.0, 0.0]), np.zeros(3), True),
                        Trajectory.from_waypoints(np.zeros(3), []), 0.0, config)
    assert held.u_m_s2[0] < -0.4  # 0.3 m off: the law asks for more than 2 degrees
    ramp = 0.9 * config.hover_thrust
    out = ramp_output(held, ramp, 0.0, config)
    roll, pitch = out.setpoint.roll_rad, out.setpoint.pitch_rad
    tilt = math.acos(math.cos(roll) * math.cos(pitch))
    assert tilt == pytest.approx(math.radians(2.0), rel=1e-6)
    assert out.thrust * math.cos(tilt) == pytest.approx(ramp, rel=1e-9)  # the ramp's lift
    assert out.u_m_s2[0] < 0.0 and out.u_m_s2[1] == pytest.approx(0.0, abs=1e-12)
    still = control_step(VehicleState(0.0, np.zeros(3), np.zeros(3), True),
                         Trajectory.from_waypoints(np.zeros(3), []), 0.0, config)
    level = ramp_output(still, ramp, 0.0, config)
    assert level.thrust == pytest.approx(ramp, rel=1e-12)
    assert level.setpoint.roll_rad == 0.0 and level.setpoint.pitch_rad == 0.0


@pytest.mark.parametrize("tilt_rad", [-0.1, math.radians(31.0), math.nan])
def test_a_take_off_tilt_limit_out_of_range_is_refused(tilt_rad: float) -> None:
    with pytest.raises(ValueError, match="takeoff_max_tilt_rad"):
        ControllerConfig(takeoff_max_tilt_rad=tilt_rad)


def test_the_disturbance_is_learned_horizontally_from_the_lift_off() -> None:
    # A steady 1 m/s^2 push along x from t = 0, the vehicle 5 cm up (under the 0.15 m
    # from which d^ is learned vertically): before lifted_off nothing is learned, after it
    # d^_x moves toward the push and d^_z stays.
    def pushed(predictor: StatePredictor, t0_s: float, steps: int) -> None:
        for i in range(steps):
            t = t0_s + 0.02 * i
            predictor.update(VehicleState(t, np.array([0.5 * t * t, 0.0, 0.05]),
                                          np.array([t, 0.0, 0.0]), False))

    predictor = StatePredictor()
    pushed(predictor, 0.0, 25)
    assert predictor.disturbance_m_s2 == [0.0, 0.0, 0.0]
    predictor.lifted_off()
    pushed(predictor, 0.5, 50)
    assert predictor.disturbance_m_s2[0] > 0.3 and predictor.disturbance_m_s2[2] == 0.0
