"""The finite-time law: sig, the law itself, its singularity handling, convergence, limits."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from companion.control_law import (
    FiniteTimeGains,
    govern_speed,
    homogeneous_gamma2,
    saturate_acceleration,
    settling_time_bound_s,
    sig,
    virtual_control,
    virtual_control_terms,
)
from companion.controller import VehicleState
from companion.state_predictor import StatePredictor
from missions.frames import STANDARD_GRAVITY_M_S2

G = STANDARD_GRAVITY_M_S2
MASS = 1.5

# --- sig ---------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [0.0, 0.5, 0.78, 0.8764, 1.0, 2.0])
@pytest.mark.parametrize("a", [1e-9, 0.3, 1.0, 2.5, 1e3])
def test_sig_sign_and_odd_symmetry(a: float, k: float) -> None:
    assert sig(a, k) > 0.0
    assert sig(-a, k) == -sig(a, k)
    assert sig(a, k) == pytest.approx(a**k, rel=1e-15)


@pytest.mark.parametrize("k", [0.0, 0.78, 1.0, 3.0])
def test_sig_of_zero_is_zero(k: float) -> None:
    assert sig(0.0, k) == 0.0
    assert sig(-0.0, k) == 0.0


def test_sig_k1_is_identity_and_vectorised() -> None:
    a = np.linspace(-3.0, 3.0, 61).reshape(61, 1) * np.ones((1, 3))
    np.testing.assert_array_equal(sig(a, 1.0), a)
    assert sig(a, 0.5).shape == a.shape


def test_sig_rejects_negative_exponent() -> None:
    with pytest.raises(ValueError, match="exponent"):
        sig(1.0, -0.5)


# --- gains ---------------------------------------------------------------------------------


def test_gain_variants() -> None:
    formula, printed = FiniteTimeGains.paper_formula(), FiniteTimeGains.paper_printed()
    assert FiniteTimeGains() == formula
    assert formula.gamma2 == pytest.approx(2 * 0.78 / 1.78)
    assert round(formula.gamma2, 4) == 0.8764
    assert printed.gamma2 == 0.86
    assert formula.is_homogeneous and not printed.is_homogeneous
    for g in (formula, printed):
        assert (g.alpha1, g.alpha2, g.gamma1) == (2.89, 2.11, 0.78)
        assert g.speed_limit_m_s == (0.5, 0.5, 0.5)


@pytest.mark.parametrize(
    "kwargs",
    [{"alpha1": 0.0}, {"alpha2": -1.0}, {"gamma1": 1.0}, {"gamma2": 0.0},
     {"speed_limit_m_s": (0.5, 0.0, 0.5)}, {"speed_limit_m_s": (0.5, 0.5)},
     {"denominator_floor": 0.0}, {"denominator_floor": 1.0}],
)
def test_gain_validation(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        FiniteTimeGains(**kwargs)


# --- the law per axis ---------------------------------------------------------------------


def _hand_law(r, rd, rdd, x, v, m, a1, a2, g1, g2, k_max=math.inf) -> float:
    """The paper's formula for one axis, written out with math (no numpy), its velocity
    gain capped at k_max (inf: the paper's)."""
    e, ed = r - x, rd - v
    s1 = math.copysign(abs(e) ** g1, e) if e != 0 else 0.0
    s2 = math.copysign(abs(ed) ** g2, ed) if ed != 0 else 0.0
    return rdd + a1 * s1 + a2 * min((m * m - rd * rd) / abs(m * m - v * v), k_max) * s2


@pytest.mark.parametrize("gains", [FiniteTimeGains.paper_formula(),
                                   FiniteTimeGains.paper_printed(),
                                   FiniteTimeGains.paper_unbounded(),
                                   FiniteTimeGains(speed_limit_m_s=(0.5, 0.8, 0.3)),
                                   FiniteTimeGains(speed_limit_m_s=(0.5, 0.8, 0.3),
                                                   gain_limit=math.inf)])
@pytest.mark.parametrize(
    "state",
    [  # r, r_dot, r_ddot, xi, xi_dot: one row per axis
        ((1.0, 2.0, 1.5), (0.2, 0.0, -0.1), (0.0, 0.3, -0.2), (0.9, 2.3, 1.5), (0.1, -0.2, 0.25)),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((-3.0, 0.5, 10.0), (-0.1, 0.29, 0.05), (1.0, 0.0, 0.0), (-1.0, 0.0, 12.0),
         (-0.2, 0.1, -0.2)),
    ],
)
def test_law_matches_hand_computation(gains: FiniteTimeGains, state: tuple) -> None:
    r, rd, rdd, x, v = (np.array(s) for s in state)
    u = virtual_control(r, rd, rdd, x, v, gains)
    for i in range(3):
        expected = _hand_law(r[i], rd[i], rdd[i], x[i], v[i], gains.speed_limit_m_s[i],
                             gains.alpha1, gains.alpha2, gains.gamma1, gains.gamma2,
                             gains.gain_limit)
        assert u[i] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_law_broadcasts_over_many_states() -> None:
    rng = np.random.default_rng(1)
    x, v = rng.uniform(-1, 1, (50, 3)), rng.uniform(-0.4, 0.4, (50, 3))
    zeros = np.zeros(3)
    many = virtual_control(zeros, zeros, zeros, x, v)
    for k in range(50):
        np.testing.assert_allclose(many[k], virtual_control(zeros, zeros, zeros, x[k], v[k]))


@pytest.mark.parametrize("r_dot", [0.0, 0.2, -0.45])
def test_gain_saturates_at_the_limit_and_only_brakes(r_dot: float) -> None:
    gains = FiniteTimeGains.paper_unbounded()
    m, eps = 0.5, gains.denominator_floor
    speeds = np.linspace(0.0, 3.0 * m, 3001)
    gains_seen = []
    for sign in (1.0, -1.0):
        v = sign * speeds
        terms = virtual_control_terms(
            np.zeros((len(v), 3)), np.full((len(v), 3), r_dot), np.zeros((len(v), 3)),
            np.zeros((len(v), 3)), np.stack([v, v, v], axis=1), gains,
        )
        gain = terms.gain[:, 0]
        gains_seen.append(gain)
        # Non-decreasing in |v|, equal to the maximum from |v| = M sqrt(1 - eps) on.
        assert np.all(np.diff(gain) >= -1e-12)
        g_max = (m * m - r_dot * r_dot) / (eps * m * m)
        past = speeds >= m * math.sqrt(1.0 - eps)
        np.testing.assert_allclose(gain[past], g_max)
        assert np.all(terms.gain_at_max[past, 0]) and not np.any(terms.gain_at_max[~past, 0])
        # At or beyond the limit the damping term opposes the velocity.
        beyond = np.abs(v) >= m
        damping = gains.alpha2 * gain * sig(terms.e_dot_m_s[:, 0], gains.gamma2)
        assert np.all(damping[beyond] * v[beyond] < 0.0)
    # Inside the limits the paper's formula holds exactly.
    inside = speeds < m * math.sqrt(1.0 - eps)
    np.testing.assert_allclose(
        gains_seen[0][inside], (m * m - r_dot**2) / np.abs(m * m - speeds[inside] ** 2)
    )


@pytest.mark.parametrize("r_dot", [(0.5, 0.0, 0.0), (0.0, -0.7, 0.0), (0.0, 0.0, 0.5000001)])
def test_reference_at_the_speed_limit_is_rejected(r_dot: tuple) -> None:
    z = np.zeros(3)
    with pytest.raises(ValueError, match=r"axis [xyz]"):
        virtual_control(z, np.array(r_dot), z, z, z)


@pytest.mark.parametrize("bad", ["r", "r_dot", "r_ddot", "xi", "xi_dot"])
def test_non_finite_input_is_named(bad: str) -> None:
    args = {name: np.zeros(3) for name in ("r", "r_dot", "r_ddot", "xi", "xi_dot")}
    args[bad] = np.array([0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match=f"^{bad} must be finite"):
        virtual_control(**args)


# --- closed loop on the double integrator -------------------------------------------------

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
# Per axis: x still, y constant velocity, z sinusoid of this peak speed.
_REF_SPEEDS = {"slow": (0.0, 0.2, 0.3), "reverse": (0.0, -0.3, 0.15), "fast": (0.0, -0.45, 0.45)}


def _reference(kind: str, n: int) -> tuple[Reference, np.ndarray]:
    """A reference for n rows x 3 axes: x still, y constant speed, z sinusoid.

    Returns the function and the per-axis maximum reference speed.
    """
    speed = _REF_SPEEDS[kind]
    omega = 0.8

    def ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = np.array([1.0, speed[1] * t, speed[2] / omega * math.sin(omega * t)])
        rd = np.array([0.0, speed[1], speed[2] * math.cos(omega * t)])
        rdd = np.array([0.0, 0.0, -speed[2] * omega * math.sin(omega * t)])
        return (np.broadcast_to(r, (n, 3)), np.broadcast_to(rd, (n, 3)),
                np.broadcast_to(rdd, (n, 3)))

    return ref, np.abs(np.array(speed))


def _fly_double_integrator(
    ref: Reference, e0: np.ndarray, edot0: np.ndarray, gains: FiniteTimeGains,
    t_end: float, dt: float, *, settled_for_s: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RK4 of xi_ddot = u (the continuous-time law). Returns times, errors, velocities.

    Stops early once every |e| has stayed below 1e-9 for settled_for_s seconds.
    """
    r, rd, _ = ref(0.0)
    x, v = r - e0, rd - edot0

    def acc(t: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        r, rd, rdd = ref(t)
        return virtual_control(r, rd, rdd, x, v, gains)

    steps = round(t_end / dt)
    errors, speeds = [e0], [v]
    settled_since = math.inf
    for k in range(steps):
        t = k * dt
        a1 = acc(t, x, v)
        x2, v2 = x + 0.5 * dt * v, v + 0.5 * dt * a1
        a2 = acc(t + 0.5 * dt, x2, v2)
        x3, v3 = x + 0.5 * dt * v2, v + 0.5 * dt * a2
        a3 = acc(t + 0.5 * dt, x3, v3)
        x4, v4 = x + dt * v3, v + dt * a3
        a4 = acc(t + dt, x4, v4)
        x = x + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        error = ref(t + dt)[0] - x
        errors.append(error)
        speeds.append(v)
        if np.abs(error).max() < 1e-9:
            settled_since = min(settled_since, t + dt)
            if t + dt - settled_since >= settled_for_s:
                break
        else:
            settled_since = math.inf
    return np.arange(len(errors)) * dt, np.array(errors), np.array(speeds)


# Initial (e, e_dot) per row; e_dot keeps |v(0)| = |r_dot(0) - e_dot| < M on every axis.
_INITIAL = np.array([[0.6, 0.0], [-0.6, 0.04], [0.3, -0.04], [0.05, 0.02], [-0.2, 0.0]])


@pytest.mark.parametrize("kind", ["slow", "reverse"])
def test_finite_time_convergence_within_the_bound(kind: str) -> None:
    gains = FiniteTimeGains()
    n = len(_INITIAL)
    ref, speed_max = _reference(kind, n)
    e0 = np.repeat(_INITIAL[:, :1], 3, axis=1)
    edot0 = np.repeat(_INITIAL[:, 1:], 3, axis=1)
    bounds = np.array([settling_time_bound_s(e0[k], edot0[k], gains,
                                             ref_speed_max_m_s=speed_max) for k in range(n)])
    assert np.all(np.isfinite(bounds)) and np.all(bounds > 0.0)
    # Fly until the bound, or until every error has been below 1e-9 for 3 s (from there
    # on the state sits on the equilibrium of an autonomous error system).
    times, errors, _ = _fly_double_integrator(ref, e0, edot0, gains, bounds.max(), 2e-3,
                                              settled_for_s=3.0)
    big = np.abs(errors) >= 1e-6
    assert not big[-1].any()
    # Last time each (row, axis) error was >= 1e-6: after it, it stays below until the end.
    last = times[big.shape[0] - 1 - np.argmax(big[::-1], axis=0)]
    assert np.all(last < bounds), (last, bounds)
    # A genuine zero, not a slow decay: far below 1e-6 at the end.
    assert np.abs(errors[-1]).max() < 1e-9


def test_settling_bound_properties() -> None:
    gains = FiniteTimeGains()
    assert np.all(settling_time_bound_s(0.0, 0.0, gains) == 0.0)
    small, large = settling_time_bound_s(0.01, 0.0, gains), settling_time_bound_s(1.0, 0.0, gains)
    assert np.all(small < large)
    np.testing.assert_allclose(settling_time_bound_s(1.0, 0.1), settling_time_bound_s(-1.0, -0.1))
    with pytest.raises(ValueError, match="gamma2"):
        settling_time_bound_s(1.0, 0.0, FiniteTimeGains.paper_printed())
    with pytest.raises(ValueError, match="limit"):
        settling_time_bound_s(1.0, 0.0, gains, ref_speed_max_m_s=0.5)
    assert homogeneous_gamma2(0.78) == gains.gamma2


_E0_GRID = np.array([-2.0, -0.5, 0.0, 0.5, 2.0])
_V0_GRID = np.array([-0.49, -0.25, 0.0, 0.25, 0.49])


_UNBOUNDED_PRINTED = FiniteTimeGains(gamma2=0.86, gain_limit=math.inf)


@pytest.mark.parametrize(
    ("gains", "kind"),
    [(FiniteTimeGains.paper_unbounded(), "slow"), (FiniteTimeGains.paper_unbounded(), "fast"),
     (_UNBOUNDED_PRINTED, "fast")],
)
def test_velocity_constraint_never_crossed(gains: FiniteTimeGains, kind: str) -> None:
    """The paper's own barrier (unbounded gain) on the ideal double integrator."""
    ref, _ = _reference(kind, len(_E0_GRID) * len(_V0_GRID))
    _, rd0, _ = ref(0.0)
    e0 = np.repeat(np.repeat(_E0_GRID, len(_V0_GRID))[:, None], 3, axis=1)
    v0 = np.repeat(np.tile(_V0_GRID, len(_E0_GRID))[:, None], 3, axis=1)
    _, _, speeds = _fly_double_integrator(ref, e0, rd0 - v0, gains, 8.0, 1e-3)
    assert np.all(np.abs(speeds) < np.asarray(gains.speed_limit_m_s))
    if kind == "fast":
        # 2 m behind a 0.45 m/s reference: the vehicle rides the barrier, above |v(0)|.
        assert np.abs(speeds[1:]).max() > 0.495


def _fly_lagged_noisy(gains: FiniteTimeGains, *, safe: bool, seed: int,
                     e0_m: float = 2.0, ref_speed_m_s: float = 0.4, t_end_s: float = 20.0,
                     noise_m_s: float = 0.2) -> tuple[np.ndarray, np.ndarray, float]:
    """One axis at 50 Hz: the acceleration follows u through the attitude loop's lag
    (0.12 s), the velocity is seen with white noise (a GPS-grade estimate), u is clipped
    to the tilt limit (g tan 30 deg). ``safe``: the companion's chain (velocity filtered
    by the StatePredictor, speed governor). Returns true speeds, commands, final error."""
    rng = np.random.default_rng(seed)
    dt, tau, a_max = 0.02, 0.12, G * math.tan(math.radians(30.0))
    x, v, a = -e0_m, 0.0, 0.0
    speeds, commands = [], []
    predictor = StatePredictor()
    for k in range(round(t_end_s / dt)):
        t = k * dt
        r, rd = ref_speed_m_s * t, ref_speed_m_s
        v_seen = v + noise_m_s * rng.standard_normal()
        if safe:
            predictor.update(VehicleState(t, np.array([x, 0.0, 0.0]),
                                          np.array([v_seen, 0.0, 0.0])))
            v_seen = float(predictor.predict(0.0)[1][0])
        u = float(virtual_control([r, 0, 0], [rd, 0, 0], [0, 0, 0], [x, 0, 0],
                                  [v_seen, 0, 0], gains)[0])
        if safe:
            u = float(govern_speed([u, 0, 0], [v_seen, 0, 0], limit_m_s=(0.4, 0.4, 0.4),
                                   rate_1_s=2.0)[0])
        u = min(max(u, -a_max), a_max)
        predictor.command(t, np.array([u, 0.0, 0.0]))
        for _ in range(20):  # 1 ms physics
            a += (u - a) * (1.0 - math.exp(-0.001 / tau))
            v += a * 0.001
            x += v * 0.001
        speeds.append(v)
        commands.append(u)
    return np.array(speeds), np.array(commands), ref_speed_m_s * t_end_s - x


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_bounded_gain_and_governor_keep_the_true_speed_on_a_noisy_estimate(seed: int) -> None:
    # The paper's unbounded gain: the noisy speed crosses M, the gain jumps to 1000 and
    # the command bangs between the tilt limits; the true speed breaks the constraint.
    speeds, commands, _ = _fly_lagged_noisy(FiniteTimeGains.paper_unbounded(), safe=False,
                                            seed=seed)
    a_max = G * math.tan(math.radians(30.0))
    assert np.abs(speeds).max() > 0.6 and np.mean(np.abs(commands) > 0.99 * a_max) > 0.2
    # Bounded gain, filtered velocity, governor: below M all along, no bang-bang, with the
    # reference at the fastest speed a mission may ask (M - the 0.1 m/s margin).
    speeds, commands, _ = _fly_lagged_noisy(FiniteTimeGains(), safe=True, seed=seed)
    assert np.abs(speeds).max() < 0.5
    assert np.mean(np.abs(commands) > 0.99 * a_max) == 0.0
    # And it catches up: 2 m behind a 0.2 m/s reference (the scenarios'), within 5 cm in 20 s.
    speeds, _, error = _fly_lagged_noisy(FiniteTimeGains(), safe=True, seed=seed,
                                         ref_speed_m_s=0.2)
    assert np.abs(speeds).max() < 0.5 and abs(error) < 0.05


def test_govern_speed_is_a_bounded_clip() -> None:
    limit = (0.45, 0.45, 0.45)
    inside = govern_speed([0.1, -0.2, 0.3], [0.2, 0.0, -0.1], limit_m_s=limit, rate_1_s=2.0)
    np.testing.assert_array_equal(inside, [0.1, -0.2, 0.3])
    at = govern_speed([5.0, -5.0, 5.0], [0.45, -0.45, 0.6], limit_m_s=limit, rate_1_s=2.0)
    np.testing.assert_allclose(at, [0.0, 0.0, -0.3])  # no push past L, excess braked
    with pytest.raises(ValueError, match="rate_1_s"):
        govern_speed([0, 0, 0], [0, 0, 0], limit_m_s=limit, rate_1_s=0.0)


# --- saturation ---------------------------------------------------------------------------

_SAT = {"max_tilt_rad": math.radians(35.0), "min_thrust_n": 0.1 * MASS * G,
        "max_thrust_n": 2.0 * MASS * G, "mass_kg": MASS, "g": G}


def _tilt_and_thrust(u: np.ndarray) -> tuple[float, float]:
    f = u + np.array([0.0, 0.0, G])
    return math.atan2(math.hypot(f[0], f[1]), f[2]), MASS * float(np.linalg.norm(f))


@pytest.mark.parametrize("seed", range(5))
def test_saturation_respects_tilt_and_thrust(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for u in rng.normal(0.0, 15.0, (200, 3)):
        out = saturate_acceleration(u, **_SAT)
        tilt, thrust = _tilt_and_thrust(out)
        assert tilt <= _SAT["max_tilt_rad"] + 1e-12
        assert _SAT["min_thrust_n"] - 1e-9 <= thrust <= _SAT["max_thrust_n"] + 1e-9
        h_in, h_out = u[:2], out[:2]
        if np.linalg.norm(h_out) > 1e-9:  # direction of the horizontal part is kept
            cos = h_in @ h_out / (np.linalg.norm(h_in) * np.linalg.norm(h_out))
            assert cos == pytest.approx(1.0)
        fz = u[2] + G
        if _SAT["min_thrust_n"] / MASS <= fz <= _SAT["max_thrust_n"] / MASS:
            assert out[2] == u[2]  # vertical priority: altitude command untouched


@pytest.mark.parametrize("u", [(0.0, 0.0, 0.0), (1.0, -2.0, 0.5), (-3.0, 0.0, -1.0)])
def test_feasible_acceleration_is_unchanged(u: tuple) -> None:
    np.testing.assert_array_equal(saturate_acceleration(np.array(u), **_SAT), np.array(u))


def test_tilt_saturation_holds_altitude() -> None:
    out = saturate_acceleration(np.array([30.0, 40.0, 0.0]), **_SAT)
    assert out[2] == 0.0
    assert _tilt_and_thrust(out)[0] == pytest.approx(_SAT["max_tilt_rad"])
    assert out[1] / out[0] == pytest.approx(40.0 / 30.0)


@pytest.mark.parametrize("bad", [{"max_tilt_rad": 0.0}, {"max_tilt_rad": math.pi / 2},
                                 {"min_thrust_n": 40.0}, {"mass_kg": 0.0}])
def test_saturation_validation(bad: dict) -> None:
    with pytest.raises(ValueError):
        saturate_acceleration(np.zeros(3), **{**_SAT, **bad})


def _random_gains(rng: np.random.Generator) -> FiniteTimeGains:
    gamma1 = rng.uniform(0.5, 0.95)
    return FiniteTimeGains(
        alpha1=rng.uniform(0.5, 5.0), alpha2=rng.uniform(0.5, 5.0), gamma1=gamma1,
        gamma2=homogeneous_gamma2(gamma1) if rng.random() < 0.5 else rng.uniform(0.5, 0.95),
        speed_limit_m_s=tuple(rng.uniform(0.2, 2.0, 3)),
        denominator_floor=10.0 ** rng.uniform(-4.0, -1.0),
        gain_limit=math.inf if rng.random() < 0.3 else rng.uniform(1.0, 10.0))


@pytest.mark.parametrize("seed", range(6))
def test_one_vehicle_and_batch_are_the_same_law(seed: int) -> None:
    """(3,) inputs run the per-axis law as Python, (n, 3) batches its numba-compiled twin
    (the same source): on random gains (the cap finite or not), states at, near and past
    M (the floor) and exact zeros they agree to 1e-12, after the speed governor too, and
    both equal the module docstring's formula written out with numpy here."""
    rng = np.random.default_rng(seed)
    gains = _random_gains(rng)
    m = np.asarray(gains.speed_limit_m_s)
    n = 300
    r = rng.normal(0.0, 1.0, (n, 3))
    r_dot = rng.uniform(-0.95, 0.95, (n, 3)) * m
    r_ddot = rng.normal(0.0, 0.5, (n, 3))
    xi = r + rng.normal(0.0, 0.05, (n, 3)) * rng.integers(0, 2, (n, 3))  # some e = 0
    xi_dot = rng.uniform(-1.5, 1.5, (n, 3)) * m
    xi_dot[::7] = m * np.sqrt(1.0 - gains.denominator_floor)  # the floor's edge
    batch = virtual_control_terms(r, r_dot, r_ddot, xi, xi_dot, gains)
    e, e_dot = r - xi, r_dot - xi_dot
    floor = gains.denominator_floor * m * m
    gain = np.minimum((m * m - r_dot**2) / np.maximum(m * m - xi_dot**2, floor),
                      gains.gain_limit)
    formula = r_ddot + gains.alpha1 * sig(e, gains.gamma1) + \
        gains.alpha2 * gain * sig(e_dot, gains.gamma2)
    np.testing.assert_allclose(batch.u_m_s2, formula, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batch.gain, gain, rtol=1e-12)
    limit, rate = tuple(0.9 * m), rng.uniform(0.5, 5.0)
    for i in range(n):
        one = virtual_control_terms(r[i], r_dot[i], r_ddot[i], xi[i], xi_dot[i], gains)
        np.testing.assert_allclose(one.u_m_s2, batch.u_m_s2[i], rtol=1e-12, atol=1e-12)
        for name in ("e_m", "e_dot_m_s", "gain", "gain_at_max"):
            np.testing.assert_array_equal(getattr(one, name), getattr(batch, name)[i])
        np.testing.assert_allclose(
            govern_speed(one.u_m_s2, xi_dot[i], limit_m_s=limit, rate_1_s=rate),
            govern_speed(batch.u_m_s2[i], xi_dot[i], limit_m_s=limit, rate_1_s=rate),
            rtol=1e-12, atol=1e-12)
    assert batch.gain_at_max.any() and not batch.gain_at_max.all()
    assert (batch.e_m == 0.0).any()
