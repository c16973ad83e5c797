"""Disturbances: off by default, seeded, and of the configured size."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from missions.frames import DEFAULT_ORIGIN, quat_to_euler
from sitl.autopilot import Autopilot, FlightMode
from sitl.disturbances import Disturbances
from sitl.params import PARAMS, ParamStore, load_param_file
from sitl.sensors import StateEstimator
from sitl.vehicle import Vehicle
from tests.sitl_process import REPO


def test_everything_off_by_default() -> None:
    d = Disturbances(ParamStore())
    assert np.all(d.wind_enu_m_s(0.0, 0.004) == 0.0)
    assert np.all(d.motor_efficiency == 1.0)
    vehicle = Vehicle(ParamStore(), spawn_enu_m=(0.0, 0.0, 1.0))
    est = StateEstimator(ParamStore()).estimate(vehicle.truth(), 0.0, 0.004)
    assert np.array_equal(est.pos_enu_m, vehicle.truth().pos_enu_m)


def gust_series(seed: int, n: int = 20000, dt: float = 0.004) -> np.ndarray:
    d = Disturbances(ParamStore({"SIM_GUST_STD": 1.5, "SIM_GUST_L": 5.0, "SIM_GUST_V": 1.0,
                                 "SIM_WIND_E": 2.0, "SIM_SEED": seed}))
    return np.array([d.wind_enu_m_s(i * dt, dt).copy() for i in range(n)])


def test_dryden_gusts_have_the_configured_intensity_and_correlation() -> None:
    wind = gust_series(3, n=200000)
    gust = wind - np.array([2.0, 0.0, 0.0])
    assert gust.mean(axis=0) == pytest.approx(0.0, abs=0.15)
    assert gust.std(axis=0) == pytest.approx(1.5, rel=0.15)
    # correlation time L/V = 5 s: autocorrelation at lag 5 s is about exp(-1)
    lag = round(5.0 / 0.004)
    x = gust[:, 0]
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.12)


def test_gusts_are_reproducible_by_seed() -> None:
    assert np.array_equal(gust_series(5, n=500), gust_series(5, n=500))
    assert not np.array_equal(gust_series(5, n=500), gust_series(6, n=500))


def test_gps_noise_has_the_configured_size() -> None:
    params = ParamStore({"SIM_GPS_NOISE": 0.02, "SIM_VEL_NOISE": 0.05, "SIM_SEED": 2})
    vehicle = Vehicle(params, spawn_enu_m=(0.0, 0.0, 0.0))
    estimator = StateEstimator(params)
    samples = np.array([estimator.estimate(vehicle.truth(), 0.0, 0.004).pos_enu_m
                        for _ in range(5000)])
    assert samples.std(axis=0) == pytest.approx(0.02, rel=0.1)
    assert samples.mean(axis=0) == pytest.approx(0.0, abs=0.002)


def test_attitude_noise_has_the_configured_size() -> None:
    params = ParamStore({"SIM_ATT_NOISE": 0.01, "SIM_SEED": 4})
    vehicle = Vehicle(params)
    estimator = StateEstimator(params)
    rolls = [quat_to_euler(estimator.estimate(vehicle.truth(), 0.0, 0.004).q_wxyz)[0]
             for _ in range(4000)]
    assert np.std(rolls) == pytest.approx(0.01, rel=0.1)


def hover_with(**params: float) -> Autopilot:
    ap = Autopilot(ParamStore(params), origin=DEFAULT_ORIGIN)
    ap.arm()
    ap.takeoff()
    for _ in range(250 * 20):
        ap.tick()
    return ap


def test_constant_wind_is_rejected_by_the_position_loop() -> None:
    ap = hover_with(SIM_WIND_E=3.0)
    assert ap.mode == FlightMode.HOLD
    # the integrator holds position against the drag of a 3 m/s wind
    assert np.linalg.norm(ap.vehicle.truth().pos_enu_m[:2]) < 0.05
    roll, pitch, _ = quat_to_euler(ap.vehicle.truth().q_wxyz)
    assert abs(roll) + abs(pitch) > math.radians(0.5)  # leaning into the wind


def test_motor_fault_is_survived_with_a_steady_tilt() -> None:
    ap = hover_with(SIM_MOT_FAIL=1, SIM_MOT_EFF=0.85)
    truth = ap.vehicle.truth()
    assert abs(truth.pos_enu_m[2] - 1.5) < 0.05
    assert ap.armed


def test_params_are_declared_once_with_units_and_ranges() -> None:
    names = [p.name for p in PARAMS]
    assert len(names) == len(set(names))
    for p in PARAMS:
        assert p.min <= p.default <= p.max, p.name
        assert p.description, p.name


def test_param_file_errors_name_the_line(tmp_path) -> None:
    path = tmp_path / "bad.params"
    path.write_text("# comment\nMPC_XY_P 1.2\nMPC_Z_P 99\n")
    with pytest.raises(ValueError, match=r"bad.params:3: MPC_Z_P: 99.0 outside"):
        load_param_file(path)
    path.write_text("NOT_A_PARAM 1\n")
    with pytest.raises(ValueError, match=r":1: unknown parameter 'NOT_A_PARAM'"):
        load_param_file(path)
    path.write_text("1\t1\tMPC_XY_P\t1.25\t9\n")  # QGroundControl's format
    assert load_param_file(path) == {"MPC_XY_P": 1.25}


def test_cli_documents_every_option() -> None:
    out = subprocess.run([sys.executable, "-m", "sitl", "--help"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    for option in ("--instance", "--home", "--speedup", "--world", "--params", "--param",
                   "--spawn", "--rate", "--host", "--list-params"):
        assert option in out
    listing = subprocess.run([sys.executable, "-m", "sitl", "--list-params"], cwd=REPO,
                             capture_output=True, text=True, check=True).stdout
    assert len(listing.splitlines()) == len(PARAMS)
    assert "MIS_TAKEOFF_ALT" in listing and "[m]" in listing
    bad = subprocess.run([sys.executable, "-m", "sitl", "--param", "MPC_Z_P=99"], cwd=REPO,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "outside" in bad.stderr
