"""The paper's finite-time outer-loop law with velocity constraints (section 3.2).

Per axis i in {x, y, z} (world ENU), with e = r - xi and e_dot = r_dot - xi_dot:

    u_i = r_ddot_i + alpha1 sig^gamma1(e_i)
                   + alpha2 (M_i^2 - r_dot_i^2) / |M_i^2 - v_i^2| sig^gamma2(e_dot_i)

u is the commanded acceleration of the centre of mass (xi_ddot = u for the point mass;
``attitude_setpoint`` turns it into thrust and attitude). With xi_ddot = u the reference
terms cancel and each axis obeys the error dynamics

    e_ddot = -alpha1 sig^gamma1(e) - alpha2 k(t) sig^gamma2(e_dot),   k = gain >= 0,

whatever r(t) is; only the gain k depends on the reference (through r_dot) and the state.

Singularity at |v_i| = M_i. The paper's gain grows without bound as |v_i| -> M_i, which is
what keeps |v_i| < M_i (the damping term then brakes arbitrarily hard), but a finite
computer, a discrete loop and a vehicle pushed past M by wind need a bounded gain. The
denominator used here is

    d_i = max(M_i^2 - v_i^2, eps M_i^2),      eps = FiniteTimeGains.denominator_floor,

equal to the paper's |M_i^2 - v_i^2| while M_i^2 - v_i^2 >= eps M_i^2, i.e. for
|v_i| <= M_i sqrt(1 - eps). Beyond that, and for any |v_i| >= M_i, the gain stays at its
maximum (M_i^2 - r_dot_i^2) / (eps M_i^2) instead of falling again as |M_i^2 - v_i^2|
grows (the paper's absolute value would make the gain *decrease* once |v_i| > M_i sqrt 2).
While |v_i| >= M_i > |r_dot_i| the sign of e_dot_i = r_dot_i - v_i is -sign(v_i), so the
damping term can only brake. References with |r_dot_i| >= M_i make the numerator <= 0
(negative damping) and are rejected with ValueError; ``trajectory`` never produces them.

Departure from the paper: a bounded gain, the constraint kept by a speed governor. On a
real estimate (GPS-grade EKF: 0.15-0.25 m of position error, velocity errors up to
0.7 m/s, as PX4 SIH shows) the estimated speed crosses M far more often than the true
one, and each time the gain above jumps by up to 1/eps = 1000: the damping term then
asks for the tilt limit, the attitude loop (lag ~0.12 s) cannot follow, and the vehicle
falls into a +-30 degree limit cycle at ~1.3 Hz with the true speed at 2-3 M. A gain the
attitude loop can hold is bounded: the damping term's incremental gain is
alpha2 k gamma2 |e_dot|^(gamma2 - 1), about 2.5 k 1/s at |e_dot| ~ 0.05 m/s, and a
velocity loop with a delay tau stays well damped for gain x tau below ~0.8, so with
tau ~ 0.15 s (attitude loop, half a control period, the link) k <= 2
(``FiniteTimeGains.gain_limit``; inf gives the paper's law, ``paper_unbounded()``). For
|v_i| < M_i sqrt(1 - (M_i^2 - r_dot_i^2)/(k_max M_i^2)) (0.38 m/s at |r_dot| = 0.2 m/s)
the law is the paper's. The velocity constraint is then not kept by the gain's barrier but by
``govern_speed`` (applied by the controller after the law, on the filtered and predicted
velocity): a control-barrier clip of u to [rate (-L - v), rate (L - v)] per axis, which
brakes any excess at a bounded rate. The finite-time bound below accounts for the cap (the
gain interval is capped too); it does not cover the governor, which is inactive near the
reference.

Departure from the paper: the constraint is kept on the TRUE speed, with a margin for the
estimate's velocity error. The paper's |v_i| < M_i is about the vehicle; the law only sees
the estimate, whose velocity (its position differentiated, ``state_predictor``) is off the
truth by sigma_v = 0.08 m/s std per horizontal axis on a GPS-grade EKF (0.28 at p99.9), an
error no controller can see. With L = M - 0.1 m/s the true speed passed M in 8 of 20
outdoor Scenario 1 flights and 8 of 20 Scenario 2 (up to 0.599 m/s): in every excursion
the law was catching up (the governed velocity 0.34-0.45 m/s against a 0.2 m/s reference)
while the estimate's error ran the same way (+0.10 to +0.25 m/s). Hence
L_i = M_i - k sigma_v,i (``ControllerConfig.speed_margin_m_s``: k =
``velocity_error_coverage`` = 3, sigma_v declared per kind of estimate,
``ESTIMATE_VELOCITY_ERROR_STD_M_S``; 0.245 / 0.245 / 0.29 m/s for GPS-grade), and
missions whose legs are faster than L are refused. Two changes make that tight a limit
flyable. The barrier is put on v + tau (a + d), the velocity the vehicle reaches once the
acceleration already commanded has come through the attitude loop (lag tau; from
``state_predictor``): its rate is u itself, so v's maxima stay below L (the plain clip let
v overshoot L by up to 0.075 m/s while the attitude loop still carried the acceleration it
had begun braking from). And
the reference's own planned acceleration passes while the vehicle is no faster than the
reference (``govern_axis``; it fades to nothing at L, so the barrier stays): without it
a limit 0.045 m/s above the leg's 0.2 m/s cut the leg's minimum-jerk start. The price is
along-track catch-up: behind the reference the vehicle gains on it at L - |r_dot| at most
(0.045 m/s on the inspection leg), so on a GPS-grade estimate the along-track RMSE against
the estimate grows (47.6 to 75.6 mm over 20 outdoor Scenario 1 flights, none above M
now, the largest true speed 0.472 m/s; k = 2.5: 59 mm and 1 of 20 above M; k = 2: 53 mm
and 8 of 20; docs/results.md), and in a 6 m/s wind the vehicle blown off in the take-off
and the climb comes back too slowly for the pilot's 0.5 m tracking bound (it holds). Hence
the reference-time governor (``reference_rate``, another departure): the mission's
reference waits for a vehicle that lags it along the path instead of running away
(outdoor Scenario 1, 20 seeds: 20 completed against 19, RMSE y against the estimate 74.8
to 65.2 mm, largest true speed 0.472 m/s both; 6 m/s wind, 20 seeds: 2 completed
against 0; of the rest, seeds 1, 5 and 12 replayed were blown to 0.2-0.4 m/s by the
take-off ramp's lift-off, level on thrust alone, before the mission's reference starts,
which no reference timing mends; since, the ramp holds the vehicle horizontally from
when it may be light and d^ learns horizontally from the lift-off: 14 of the 20,
``mission_flight.TAKEOFF_RAMP_SLOW_FROM``). A better
estimate declares a smaller sigma_v (``--estimate rtk``: L = 0.464 m/s); with a perfect
estimate the clean flights are unchanged (Table 2 to 0.1 mm).

Departure from the paper, outside this module: the position the law is given is the
estimate less its absorbed sudden corrections (``companion.estimate_corrections``, applied
by ``companion.mission_flight``): an EKF's undeclared position step is bled in at 0.1 m/s
rather than answered at once with the law's full gain.

Default gamma2. The paper states the condition gamma2 = 2 gamma1 / (1 + gamma1) (0.8764
for gamma1 = 0.78) but its simulation printed gamma2 = 0.86. The default here is the
condition (``FiniteTimeGains.paper_formula()``), because that is what makes the error
dynamics homogeneous (Bhat & Bernstein 2005) and so what the finite-time proof, and the
bound of ``settling_time_bound_s``, need. ``paper_printed()`` gives 0.86: the energy
argument below still gives asymptotic stability; near the origin the damping then
dominates (gamma1 > gamma2 / (2 - gamma2)), solutions slide along e_dot ~ -sig^{g1/g2}(e)
with g1/g2 < 1, which suggests finite time as well, but no bound is claimed for it.

Finite-time bound (``settling_time_bound_s``), for the error dynamics above with any
measurable gain k(t) in [k_lo, k_hi], k_lo > 0, and gamma2 = 2 gamma1 / (1 + gamma1).
Write a = alpha1, b = alpha2, g1 = gamma1, g2 = gamma2, x1 = e, x2 = e_dot.

1. Energy V0 = a/(1+g1) |x1|^(1+g1) + x2^2/2 has V0_dot = -b k |x2|^(1+g2) <= 0, so the
   solution stays in {V0 <= V0(0)}. At a state with velocity error x2 the speed is
   |v| in [max(0, |r_dot| - |x2|), |r_dot| + |x2|], which bounds the gain between
   k_lo(|x2|) and k_hi(|x2|), in closed form over all |r_dot| <= max|r_dot| (both move
   monotonically with |r_dot|, see ``_gain_range``); k_lo > 0 needs max|r_dot| < M.
2. The vector field is homogeneous of degree kappa = (g1 - 1)/2 < 0 for the dilation
   (x1, x2) -> (lam x1, lam^r x2), r = (1 + g1)/2, for any fixed k (the condition on
   gamma2 is exactly what puts the spring and damping terms at the same degree).
   V0 has degree 2r.
3. Strict Lyapunov function Vs = V0^q + beta x1 x2 with q = (1 + r)/(2r) > 1, which is
   C^1 and homogeneous of degree 1 + r. Along solutions
       Vs_dot = k A(x) + B(x),
       A = -q V0^(q-1) b |x2|^(1+g2) - beta b x1 sig^g2(x2),
       B = beta x2^2 - beta a |x1|^(1+g1),
   affine in k, so the worst case over the gain interval is at one of its ends. For a
   fixed interval, -Vs_dot / Vs^theta with theta = 2r/(1 + r) is homogeneous of degree
   0 (both have degree 2r); along a dilation ray |x2| grows outward, so the interval only
   widens. Hence c = inf of the worst-case ratio over {V0 <= V0(0)} is its minimum over
   the closed curve V0 = 1 with, at each point, the gain interval of the outer end of
   its ray (|x2| scaled by sqrt(V0(0))): a one-parameter set evaluated in closed form,
   no simulation. beta is chosen on a grid to maximise c keeping Vs > 0; c is taken on a
   fine grid (20001 points) of the curve and reduced by a 10 % margin for the sampling.
4. Vs_dot <= -c Vs^theta with 0 < theta < 1 gives (Bhat & Bernstein 2000, Thm 4.2)
       T <= Vs(0)^(1 - theta) / (c (1 - theta)),   1 - theta = (1 - r)/(1 + r),
   after which e = e_dot = 0 for good (Vs is non-increasing and positive definite).

The exponent 1 - theta = (1 - g1)/(3 + g1) is only 0.058 for g1 = 0.78: the bound grows
very slowly with the initial error and shrinks very slowly to zero, so in practice the
law looks almost exponential until the last few orders of magnitude of the error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from missions.frames import STANDARD_GRAVITY_M_S2

_AXES = ("x", "y", "z")


def sig(a: ArrayLike, k: float) -> np.ndarray:
    """Signed power |a|^k sign(a), element-wise; sig(0, k) = 0 for every k >= 0."""
    if not (math.isfinite(k) and k >= 0.0):
        raise ValueError(f"sig exponent k must be finite and >= 0, got {k}")
    x = np.asarray(a, dtype=float)
    return np.sign(x) * np.abs(x) ** k


def homogeneous_gamma2(gamma1: float) -> float:
    """The exponent 2 gamma1 / (1 + gamma1) that makes the law homogeneous."""
    return 2.0 * gamma1 / (1.0 + gamma1)


_GAMMA1 = 0.78


@dataclass(frozen=True)
class FiniteTimeGains:
    """Gains of the outer-loop law; defaults are the paper's (section 4.2).

    gamma2 defaults to the paper's condition 2 gamma1/(1 + gamma1) = 0.8764, not to the
    0.86 printed with its simulation: only the former makes the closed loop homogeneous,
    which the finite-time proof and ``settling_time_bound_s`` rely on (module docstring).

    ``denominator_floor`` is eps in d_i = max(M_i^2 - v_i^2, eps M_i^2): the gain is at
    most (M_i^2 - r_dot_i^2)/(eps M_i^2) <= 1/eps (1000 by default), reached from
    |v_i| = M_i sqrt(1 - eps) on (0.9995 M_i for eps = 1e-3). The floor keeps the
    barrier as long as the braking there beats the rest of u, roughly
    alpha2 (M^2 - r_dot^2)/(eps M^2) (M - |r_dot|)^gamma2 > alpha1 |e|^gamma1 + |r_ddot|:
    with M = 0.5 m/s and eps = 1e-3 that is |e| < 19 m at |r_dot| = 0.45 m/s and
    < 970 m at 0.2 m/s (eps = 0.01 would fail from |e| = 0.95 m at 0.45 m/s). Smaller
    eps means a harder barrier but a stiffer law near the limit: a discrete loop then
    brakes in bursts that only the acceleration saturation bounds.
    """

    alpha1: float = 2.89
    alpha2: float = 2.11
    gamma1: float = _GAMMA1
    gamma2: float = 2.0 * _GAMMA1 / (1.0 + _GAMMA1)
    speed_limit_m_s: tuple[float, float, float] = (0.5, 0.5, 0.5)
    denominator_floor: float = 1e-3
    gain_limit: float = 2.0  # departure from the paper: k <= gain_limit (module docstring)

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("gamma1", "gamma2"):
            value = getattr(self, name)
            if not (0.0 < value < 1.0):
                raise ValueError(f"{name} must be in (0, 1), got {value}")
        limits = tuple(float(m) for m in self.speed_limit_m_s)
        if len(limits) != 3 or not all(math.isfinite(m) and m > 0.0 for m in limits):
            raise ValueError(f"speed_limit_m_s must be 3 finite values > 0, got {limits}")
        object.__setattr__(self, "speed_limit_m_s", limits)
        if not (0.0 < self.denominator_floor < 1.0):
            raise ValueError(f"denominator_floor must be in (0, 1), got {self.denominator_floor}")
        if not self.gain_limit >= 1.0:  # k = 1 at rest on the reference; NaN fails too
            raise ValueError(f"gain_limit must be >= 1 (or inf), got {self.gain_limit}")

    @classmethod
    def paper_formula(cls) -> FiniteTimeGains:
        """The paper's gains with gamma2 = 2 gamma1/(1 + gamma1) = 0.8764 (the default)."""
        return cls()

    @classmethod
    def paper_printed(cls) -> FiniteTimeGains:
        """The paper's gains with gamma2 = 0.86 as printed in section 4.2."""
        return cls(gamma2=0.86)

    @classmethod
    def paper_unbounded(cls) -> FiniteTimeGains:
        """The paper's law literally: the velocity gain bounded only by the floor (up to
        1/eps = 1000). For analysis and tests only: unsafe on a noisy estimate."""
        return cls(gain_limit=math.inf)

    @property
    def is_homogeneous(self) -> bool:
        """True when gamma2 = 2 gamma1/(1 + gamma1) (to 1e-9)."""
        return abs(self.gamma2 - homogeneous_gamma2(self.gamma1)) < 1e-9

    @property
    def speed_limit(self) -> np.ndarray:
        return np.asarray(self.speed_limit_m_s, dtype=float)

    @property
    def speed_limit_sq(self) -> np.ndarray:
        """M_i^2 (a fresh array: callers may not modify the gains through it)."""
        return np.square(self.speed_limit_m_s)

    @cached_property
    def _law_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """(M^2, eps M^2), read-only: computed once per gains, not every control step."""
        m2 = self.speed_limit_sq
        floor = self.denominator_floor * m2
        m2.setflags(write=False)
        floor.setflags(write=False)
        return m2, floor

    @cached_property
    def _law_scalars(self) -> tuple[float, float, float, float, float]:
        """(alpha1, alpha2, gamma1, gamma2, gain_limit), as ``_law_axis`` takes them."""
        return self.alpha1, self.alpha2, self.gamma1, self.gamma2, self.gain_limit

    @cached_property
    def _law_constants_floats(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``_law_constants`` as Python floats, for the one-vehicle path."""
        m2, floor = self._law_constants
        return tuple(m2.tolist()), tuple(floor.tolist())


DEFAULT_GAINS = FiniteTimeGains()


@dataclass(frozen=True, eq=False)
class VirtualControlTerms:
    """u and the quantities it was made of (arrays of the inputs' broadcast shape)."""

    u_m_s2: np.ndarray
    e_m: np.ndarray
    e_dot_m_s: np.ndarray
    gain: np.ndarray  # (M^2 - r_dot^2) / d, the velocity-dependent damping factor
    gain_at_max: np.ndarray  # bool: the floor or gain_limit bounds the gain


def _finite(name: str, value: ArrayLike) -> np.ndarray:
    x = np.asarray(value, dtype=float)
    if not np.isfinite(x).all():
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def _axis_name(index: tuple[int, ...]) -> str:
    return _AXES[index[-1]] if index and index[-1] < 3 else str(index)


def _law_axis(r: float, r_dot: float, r_ddot: float, xi: float, xi_dot: float, m2: float,
              floor: float, a1: float, a2: float, g1: float, g2: float,
              k_max: float) -> tuple[float, float, float, float, bool]:
    """The law of the module docstring on one axis, on Python floats: the one place it is
    written. Returns (u, e, e_dot, gain, gain_at_max); m2 = M^2, floor = eps M^2.

    NaN propagates (as numpy's maximum/minimum would) for the caller to name the input.
    """
    e, e_dot = r - xi, r_dot - xi_dot
    raw = m2 - xi_dot * xi_dot
    k = (m2 - r_dot * r_dot) / (raw if raw >= floor or raw != raw else floor)
    k = k if k <= k_max or k != k else k_max
    # copysign(|a|^g, a) is sig^g(a), zero at a = 0
    u = r_ddot + a1 * math.copysign(abs(e) ** g1, e) + \
        a2 * k * math.copysign(abs(e_dot) ** g2, e_dot)
    return u, e, e_dot, k, raw <= floor or k >= k_max


def virtual_control_terms(
    r: ArrayLike,
    r_dot: ArrayLike,
    r_ddot: ArrayLike,
    xi: ArrayLike,
    xi_dot: ArrayLike,
    gains: FiniteTimeGains = DEFAULT_GAINS,
) -> VirtualControlTerms:
    """The law of the module docstring, with its intermediate terms.

    Arrays broadcast against the speed limit (shape (3,)): pass (3,) for one vehicle or
    (n, 3) for n states at once. Every element goes through ``_law_axis``: as Python for
    one vehicle, compiled by numba from the same source for a batch (tests hold the two
    equal to 1e-12). Raises ValueError for non-finite inputs and for a reference speed
    |r_dot_i| >= M_i.
    """
    r_a, r_dot_a, r_ddot_a = np.asarray(r, float), np.asarray(r_dot, float), \
        np.asarray(r_ddot, float)
    xi_a, xi_dot_a = np.asarray(xi, float), np.asarray(xi_dot, float)
    if r_a.shape == r_dot_a.shape == r_ddot_a.shape == xi_a.shape == xi_dot_a.shape == (3,):
        terms = _terms_one_vehicle(r_a, r_dot_a, r_ddot_a, xi_a, xi_dot_a, gains)
        if terms is not None:
            return terms
    m2, floor = gains._law_constants
    too_fast = r_dot_a * r_dot_a >= m2
    if too_fast.any():
        where = tuple(int(i) for i in np.argwhere(too_fast)[0])
        speed = abs(float(np.broadcast_to(r_dot_a, too_fast.shape)[where]))
        raise ValueError(
            f"reference speed |r_dot| = {speed} m/s reaches the limit "
            f"M on axis {_axis_name(where)}: the law needs |r_dot| < M"
        )
    # Broadcasting against M (3,) makes the last axis the axis x, y, z: element i of the
    # flat arrays is on axis i % 3, where the kernel finds its M^2 and floor.
    shape = np.broadcast_shapes(r_a.shape, r_dot_a.shape, r_ddot_a.shape, xi_a.shape,
                                xi_dot_a.shape, m2.shape)
    flat = [np.ascontiguousarray(a if a.shape == shape else np.broadcast_to(a, shape)).ravel()
            for a in (r_a, r_dot_a, r_ddot_a, xi_a, xi_dot_a)]
    u, e, e_dot, gain = (np.empty(flat[0].size) for _ in range(4))
    at_max = np.empty(flat[0].size, dtype=np.bool_)
    _compiled_batch()(*flat, m2, floor, *gains._law_scalars, u, e, e_dot, gain, at_max)
    u, e, e_dot, gain, at_max = (a.reshape(shape) for a in (u, e, e_dot, gain, at_max))
    if not np.isfinite(u).all():
        # Every non-finite input reaches u; name the first one (slow path only).
        inputs = {"r": r, "r_dot": r_dot, "r_ddot": r_ddot, "xi": xi, "xi_dot": xi_dot}
        for name, value in inputs.items():
            _finite(name, value)
        raise ValueError(f"u is not finite ({u}) for finite inputs: overflow")
    return VirtualControlTerms(u_m_s2=u, e_m=e, e_dot_m_s=e_dot, gain=gain,
                               gain_at_max=at_max)


# The batch twin: ``_law_axis`` itself compiled with numba, in a loop over the elements
# (n states step together in the analysis and the tests; per element in Python that is
# 30 times slower). Built on the first batch, so that one vehicle never imports numba.
_LAW_AXIS_COMPILED = None


def _law_batch(r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray, xi: np.ndarray,
               xi_dot: np.ndarray, m2: np.ndarray, floor: np.ndarray, a1: float, a2: float,
               g1: float, g2: float, k_max: float, u: np.ndarray, e: np.ndarray,
               e_dot: np.ndarray, gain: np.ndarray, at_max: np.ndarray) -> None:
    """``_law_axis`` on every element of flat arrays, into u, e, e_dot, gain, at_max;
    element i is on axis i % 3 (m2 and floor have shape (3,))."""
    for i in range(r.size):
        u[i], e[i], e_dot[i], gain[i], at_max[i] = _LAW_AXIS_COMPILED(
            r[i], r_dot[i], r_ddot[i], xi[i], xi_dot[i], m2[i % 3], floor[i % 3], a1, a2,
            g1, g2, k_max)


_law_batch_compiled = None


def _compiled_batch():  # -> numba dispatcher of _law_batch
    """``_law_batch`` compiled (once per process; loaded from the stack's numba cache)."""
    global _LAW_AXIS_COMPILED, _law_batch_compiled
    if _law_batch_compiled is None:
        from missions.numba_cache import configure

        configure()  # the stack's cache directory, before numba loads
        import numba

        _LAW_AXIS_COMPILED = numba.njit(cache=True)(_law_axis)
        _law_batch_compiled = numba.njit(cache=True)(_law_batch)
    return _law_batch_compiled


def _terms_one_vehicle(
    r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray, xi: np.ndarray,
    xi_dot: np.ndarray, gains: FiniteTimeGains,
) -> VirtualControlTerms | None:
    """``virtual_control_terms`` for (3,) inputs without the broadcasting (it costs more
    than the law on 3 axes): the same ``_law_axis`` per axis.

    None when the general path must decide: a reference too fast or a non-finite u
    (it raises with the full message).
    """
    terms = law_floats(r.tolist(), r_dot.tolist(), r_ddot.tolist(), xi.tolist(),
                       xi_dot.tolist(), gains)
    if terms is None:
        return None
    u, e, e_dot, gain, at_max = terms
    return VirtualControlTerms(u_m_s2=np.array(u), e_m=np.array(e), e_dot_m_s=np.array(e_dot),
                               gain=np.array(gain), gain_at_max=np.array(at_max))


def law_floats(
    r: list[float], r_dot: list[float], r_ddot: list[float], xi: list[float],
    xi_dot: list[float], gains: FiniteTimeGains,
) -> tuple[list[float], list[float], list[float], list[float], list[bool]] | None:
    """The law for one vehicle on Python floats (3 per argument): (u, e, e_dot, gain,
    gain_at_max), each a list of 3, through ``_law_axis``; for the controller's step,
    which stays on floats. None where ``virtual_control_terms`` must decide (it raises):
    a reference too fast, or a non-finite u.
    """
    m2s, floors = gains._law_constants_floats
    constants = gains._law_scalars
    u, e, e_dot, gain, at_max = [], [], [], [], []
    for r_i, rd_i, rdd_i, xi_i, xid_i, m2, floor in zip(
            r, r_dot, r_ddot, xi, xi_dot, m2s, floors, strict=True):
        if not rd_i * rd_i < m2:  # too fast (or NaN): the general path raises
            return None
        u_i, e_i, ed_i, k, k_at_max = _law_axis(r_i, rd_i, rdd_i, xi_i, xid_i, m2, floor,
                                                *constants)
        if not math.isfinite(u_i):
            return None
        u.append(u_i)
        e.append(e_i)
        e_dot.append(ed_i)
        gain.append(k)
        at_max.append(k_at_max)
    return u, e, e_dot, gain, at_max


def virtual_control(
    r: ArrayLike,
    r_dot: ArrayLike,
    r_ddot: ArrayLike,
    xi: ArrayLike,
    xi_dot: ArrayLike,
    gains: FiniteTimeGains = DEFAULT_GAINS,
) -> np.ndarray:
    """Commanded acceleration u (m/s^2, world ENU) of the paper's law; see the module doc."""
    return virtual_control_terms(r, r_dot, r_ddot, xi, xi_dot, gains).u_m_s2


def saturate_acceleration(
    u_m_s2: ArrayLike,
    *,
    max_tilt_rad: float,
    min_thrust_n: float,
    max_thrust_n: float,
    mass_kg: float,
    g: float = STANDARD_GRAVITY_M_S2,
) -> np.ndarray:
    """The feasible acceleration closest to u with vertical priority.

    The specific thrust f = u + g e3 is what the rotors must produce. Its vertical part
    is clipped first to [min_thrust_n, max_thrust_n] / mass_kg (so f stays upright and
    altitude is held whenever that is feasible); then the horizontal part is scaled down,
    keeping its direction, until the tilt of f from vertical is <= max_tilt_rad and
    |f| <= max_thrust_n / mass_kg. Returns f - g e3.
    """
    check_saturation(max_tilt_rad=max_tilt_rad, min_thrust_n=min_thrust_n,
                     max_thrust_n=max_thrust_n, mass_kg=mass_kg, g=g)
    u = _finite("u_m_s2", u_m_s2)
    if u.shape != (3,):
        raise ValueError(f"u_m_s2 must have shape (3,), got {u.shape}")
    ux, uy, uz = u.tolist()  # Python floats: the scalar arithmetic below is the hot part
    return np.array(saturate_floats(ux, uy, uz, max_tilt_rad=max_tilt_rad,
                                    f_min=min_thrust_n / mass_kg,
                                    f_max=max_thrust_n / mass_kg, g=g))


def check_saturation(*, max_tilt_rad: float, min_thrust_n: float, max_thrust_n: float,
                     mass_kg: float, g: float = STANDARD_GRAVITY_M_S2) -> None:
    """ValueError for limits ``saturate_acceleration`` cannot work with."""
    if not (0.0 < max_tilt_rad < 0.5 * math.pi):
        raise ValueError(f"max_tilt_rad must be in (0, pi/2), got {max_tilt_rad}")
    if not (mass_kg > 0.0 and g > 0.0):
        raise ValueError(f"mass_kg and g must be > 0, got {mass_kg}, {g}")
    if not (0.0 <= min_thrust_n < max_thrust_n and math.isfinite(max_thrust_n)):
        raise ValueError(
            f"need 0 <= min_thrust_n < max_thrust_n, got {min_thrust_n}, {max_thrust_n}"
        )


def saturate_floats(ux: float, uy: float, uz: float, max_tilt_rad: float, f_min: float,
                    f_max: float, g: float) -> tuple[float, float, float]:
    """``saturate_acceleration`` on finite floats and checked limits; f_min, f_max are the
    thrust limits per unit mass (m/s^2). (No keyword-only options: numba compiles it into
    controller.step_floats, and its argument folding does not take them.)"""
    fz = uz + g
    if not (f_min <= fz <= f_max):
        fz = min(max(fz, f_min), f_max)
        uz = fz - g
    norm_h = math.hypot(ux, uy)
    limit_h = min(fz * math.tan(max_tilt_rad), math.sqrt(max(f_max * f_max - fz * fz, 0.0)))
    if norm_h > limit_h:
        scale = limit_h / norm_h
        ux, uy = ux * scale, uy * scale
    return ux, uy, uz


# --- finite-time bound -------------------------------------------------------------------

_CURVE_POINTS = 20001
_BETA_GRID = 48
_GRID_MARGIN = 0.9


def _unit_curve(alpha1: float, gamma1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of V0 = 1 for phi in [0, pi) (V, Vs and their rates are even in (x1, x2))."""
    phi = np.linspace(0.0, math.pi, n, endpoint=False)
    c = np.cos(phi)
    x1 = np.sign(c) * ((1.0 + gamma1) / alpha1 * c * c) ** (1.0 / (1.0 + gamma1))
    x2 = math.sqrt(2.0) * np.sin(phi)
    return x1, x2


def _decay_rate(gains: FiniteTimeGains, beta: float, k_lo: np.ndarray, k_hi: np.ndarray,
                x1: np.ndarray, x2: np.ndarray) -> float:
    """min over the points of -max_k Vs_dot / Vs^theta (0 if Vs is not positive there)."""
    a, b, g1, g2 = gains.alpha1, gains.alpha2, gains.gamma1, gains.gamma2
    r = 0.5 * (1.0 + g1)
    q = (1.0 + r) / (2.0 * r)
    theta = 2.0 * r / (1.0 + r)
    vs = 1.0 + beta * x1 * x2
    if np.min(vs) <= 0.0:
        return 0.0
    damping = -q * b * np.abs(x2) ** (1.0 + g2) - beta * b * x1 * sig(x2, g2)
    rest = beta * x2 * x2 - beta * a * np.abs(x1) ** (1.0 + g1)
    worst = np.maximum(k_lo * damping + rest, k_hi * damping + rest)
    return float(np.min(-worst / vs**theta))


def _gain_range(speed_err: np.ndarray, m: float, ref_speed_max: float,
                eps: float, gain_limit: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of k = (M^2 - r_dot^2)/max(M^2 - v^2, eps M^2) over |r_dot| <= ref_speed_max
    and |v - r_dot| <= speed_err, in closed form.

    Lower: k decreases in |r_dot| for a fixed |e_dot|, so r_dot = ref_speed_max, |v| as
    small as allowed. Upper: increasing in |r_dot| until the floor takes over, where it
    decreases, so the maximum is at the |r_dot| where the floor starts (or the end).
    ``gain_limit`` caps both (min with a constant keeps the monotonicity argument).
    """
    m2, floor = m * m, eps * m * m
    v_min = np.maximum(ref_speed_max - speed_err, 0.0)
    k_lo = (m2 - ref_speed_max**2) / np.maximum(m2 - v_min**2, floor)
    r_star = np.clip(m * math.sqrt(1.0 - eps) - speed_err, 0.0, ref_speed_max)
    k_hi = (m2 - r_star**2) / np.maximum(m2 - (r_star + speed_err) ** 2, floor)
    return np.minimum(k_lo, gain_limit), np.minimum(k_hi, gain_limit)


def _certified_rate(gains: FiniteTimeGains, level: float, m: float,
                    ref_speed_max: float) -> tuple[float, float]:
    """(c, beta) with Vs_dot <= -c Vs^theta on the set V0 <= level of one axis.

    On the ray through a point x of the curve V0 = 1 the gain interval is widest at the
    outer end (|e_dot| = sqrt(level) |x2| is largest there), and the rate is homogeneous
    of degree 0 for a fixed interval, so the curve carries the whole bound.
    """

    def rate(beta: float, n: int) -> float:
        x1, x2 = _unit_curve(gains.alpha1, gains.gamma1, n)
        k_lo, k_hi = _gain_range(math.sqrt(level) * np.abs(x2), m, ref_speed_max,
                                 gains.denominator_floor, gains.gain_limit)
        return _decay_rate(gains, beta, k_lo, k_hi, x1, x2)

    x1, x2 = _unit_curve(gains.alpha1, gains.gamma1, 2001)
    beta_max = 1.0 / float(np.max(np.abs(x1 * x2)))
    betas = beta_max * np.geomspace(1e-4, 0.999, _BETA_GRID)
    rates = [rate(float(beta), 2001) for beta in betas]
    best = int(np.argmax(rates))
    if rates[best] <= 0.0:
        raise ValueError(f"no Lyapunov certificate found for level {level}")
    beta = float(betas[best])
    return _GRID_MARGIN * rate(beta, _CURVE_POINTS), beta


def settling_time_bound_s(
    e0: ArrayLike,
    edot0: ArrayLike,
    gains: FiniteTimeGains = DEFAULT_GAINS,
    *,
    ref_speed_max_m_s: ArrayLike = 0.0,
) -> np.ndarray:
    """Per-axis time (s) after which e = e_dot = 0 for good, from e(0) = e0, e_dot(0) = edot0.

    Valid for xi_ddot = u exactly (no saturation, no disturbance), any reference with
    |r_dot_i(t)| <= ref_speed_max_m_s[i] < M_i, and homogeneous gains; derivation in the
    module docstring. Inputs broadcast to shape (3,). Raises ValueError for gamma2 other
    than 2 gamma1/(1 + gamma1), where the proof does not apply.
    """
    if not gains.is_homogeneous:
        raise ValueError(
            f"settling_time_bound_s needs gamma2 = 2 gamma1/(1 + gamma1) = "
            f"{homogeneous_gamma2(gains.gamma1):.6f}, got gamma2 = {gains.gamma2}"
        )
    e = np.broadcast_to(_finite("e0", e0), (3,))
    ed = np.broadcast_to(_finite("edot0", edot0), (3,))
    rs = np.broadcast_to(np.abs(_finite("ref_speed_max_m_s", ref_speed_max_m_s)), (3,))
    m = gains.speed_limit
    if np.any(rs >= m):
        raise ValueError(f"ref_speed_max_m_s {rs} must be below the speed limit {m}")
    g1 = gains.gamma1
    r = 0.5 * (1.0 + g1)
    q = (1.0 + r) / (2.0 * r)
    one_minus_theta = (1.0 - r) / (1.0 + r)
    bounds = np.zeros(3)
    for i in range(3):
        v0 = gains.alpha1 / (1.0 + g1) * abs(e[i]) ** (1.0 + g1) + 0.5 * ed[i] ** 2
        if v0 == 0.0:
            continue
        c, beta = _certified_rate(gains, v0, float(m[i]), float(rs[i]))
        vs0 = v0**q + beta * e[i] * ed[i]
        bounds[i] = vs0**one_minus_theta / (c * one_minus_theta)
    return bounds


def govern_speed(u_m_s2: ArrayLike, vel_m_s: ArrayLike, *,
                 limit_m_s: tuple[float, float, float], rate_1_s: float,
                 ref_acc_m_s2: ArrayLike = (0.0, 0.0, 0.0),
                 ref_vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """u with each axis kept inside the governor's band (``govern_axis``).

    The velocity constraint with a bounded gain (a departure from the paper, see the
    module docstring): whatever the law asks, the commanded acceleration never drives
    the speed on an axis past L_i, and beyond L_i it brakes at rate_1_s (1/s) times the
    excess, a velocity loop of bandwidth rate_1_s that the attitude loop can follow.
    Inside the band it changes nothing; at v_i = 0 it allows +-rate L_i plus the
    reference's own acceleration (``ref_acc_m_s2``, at its velocity ``ref_vel_m_s``).
    """
    check_governor_rate(rate_1_s)
    return np.array(govern_floats(np.asarray(u_m_s2, float).tolist(),
                                  np.asarray(vel_m_s, float).tolist(),
                                  limit_m_s=limit_m_s, rate_1_s=rate_1_s,
                                  ref_acc_m_s2=np.asarray(ref_acc_m_s2, float).tolist(),
                                  ref_vel_m_s=np.asarray(ref_vel_m_s, float).tolist()))


def check_governor_rate(rate_1_s: float) -> None:
    """ValueError for a rate ``govern_speed`` cannot brake at."""
    if not (math.isfinite(rate_1_s) and rate_1_s > 0.0):
        raise ValueError(f"rate_1_s must be finite and > 0, got {rate_1_s}")


def govern_floats(u_m_s2: list[float], vel_m_s: list[float], *,
                  limit_m_s: tuple[float, float, float], rate_1_s: float,
                  ref_acc_m_s2: list[float], ref_vel_m_s: list[float]) -> list[float]:
    """``govern_speed`` on floats (3 each) and a checked rate."""
    return [govern_axis(u_i, v_i, lim, rate_1_s, a_i, r_i)
            for u_i, v_i, lim, a_i, r_i in zip(u_m_s2, vel_m_s, limit_m_s, ref_acc_m_s2,
                                                ref_vel_m_s, strict=True)]


def govern_axis(u_m_s2: float, vel_m_s: float, limit_m_s: float, rate_1_s: float,
                ref_acc_m_s2: float, ref_vel_m_s: float) -> float:
    """``govern_speed`` on one axis: u clipped to [lower, upper], with

        upper = rate (L - v) + max(a_r, 0) clip((L - v) / (L - |r_dot|), 0, 1)
        lower = rate (-L - v) + min(a_r, 0) clip((L + v) / (L - |r_dot|), 0, 1)

    a_r the reference's (feed-forward) acceleration, r_dot its velocity. The first terms
    are the control-barrier clip of h = L - |v| >= 0 at rate ``rate_1_s``; the second
    lets the reference's own planned acceleration through while the vehicle is no faster
    than the reference, fading to nothing at |v| = L (so the barrier is still there: the
    clip is a linear class-K bound of slope rate + |a_r| / (L - |r_dot|)). Without it a
    limit L close to the planned speed (L = 0.245 against a 0.2 m/s leg on a GPS-grade
    estimate) would cut the leg's minimum-jerk start, which needs 4.6/s at L = 0.245, and
    the vehicle would fall behind a reference it can fly. No such term when the reference
    is not below L (|r_dot| >= L: the plan check refuses such legs).
    """
    upper, lower = rate_1_s * (limit_m_s - vel_m_s), rate_1_s * (-limit_m_s - vel_m_s)
    room = limit_m_s - abs(ref_vel_m_s)
    if room > 0.0:
        if ref_acc_m_s2 > 0.0:
            upper += ref_acc_m_s2 * min(max((limit_m_s - vel_m_s) / room, 0.0), 1.0)
        elif ref_acc_m_s2 < 0.0:
            lower += ref_acc_m_s2 * min(max((limit_m_s + vel_m_s) / room, 0.0), 1.0)
    return upper if u_m_s2 > upper else lower if u_m_s2 < lower else u_m_s2


@dataclass(frozen=True)
class ReferenceWait:
    """Parameters of the reference-time governor (``reference_rate``), declared once here.

    - ``enabled``: off, the reference runs on the vehicle's clock (the paper's r(t)).
    - ``dead_band_m`` (m, >= 0, below ``stop_lag_m``): along-track lag the reference
      ignores (the estimate's noise, the law's ordinary tracking error: 3.6 mm on Table
      2's flights, up to 0.1-0.3 m outdoors on a GPS-grade estimate).
    - ``stop_lag_m`` (m, above ``dead_band_m``, below the supervision's 0.5 m bound): the
      lag at which the reference stops; between the two its rate falls linearly.
    - ``time_constant_s`` (s, > 0): the rate follows that target through a first-order
      lag, so its derivative, which enters the feed-forward acceleration, is continuous
      in the lag.
    - ``max_rate_change_1_s`` (1/s, > 0): |ds/dt| at most; on a 0.2 m/s leg the
      feed-forward term r_dot ds/dt is then at most 0.2 m/s^2 (the plan's a_max is 0.5).
    """

    enabled: bool = True
    dead_band_m: float = 0.10
    stop_lag_m: float = 0.25
    time_constant_s: float = 0.5
    max_rate_change_1_s: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dead_band_m) and self.dead_band_m >= 0.0):
            raise ValueError(f"dead_band_m must be finite and >= 0, got {self.dead_band_m}")
        if not (math.isfinite(self.stop_lag_m) and self.stop_lag_m > self.dead_band_m):
            raise ValueError(f"stop_lag_m must be finite and > dead_band_m "
                             f"({self.dead_band_m} m), got {self.stop_lag_m}")
        for name in ("time_constant_s", "max_rate_change_1_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")


DEFAULT_REFERENCE_WAIT = ReferenceWait()


def reference_rate(rate: float, *, along_track_lag_m: float, dt_s: float,
                   wait: ReferenceWait) -> tuple[float, float]:
    """The reference-time governor: (s, ds/dt) after dt_s seconds, from the rate s before.

    Departure from the paper, whose reference is r(t), a function of the vehicle's clock.
    The mission's reference is sampled instead at a reference time tau with
    dtau/dt = s in [0, 1] (path-following time scaling, as trajectory generators that
    wait for the vehicle do), so the law sees

        r(tau),   s r_dot(tau),   s^2 r_ddot(tau) + r_dot(tau) ds/dt

    which is what the reference's shape flown at rate s is: continuous, and never faster
    than the plan (s <= 1: every bound of the plan still holds). Why: the speed governor
    holds the vehicle below L = M - 3 sigma_v (0.245 m/s on a GPS-grade estimate), so a
    vehicle pushed behind a 0.2 m/s reference gains on it at 0.045 m/s at most, and a
    reference on the vehicle's clock runs away until the supervision's tracking bound
    holds the flight. With the rate, the reference waits for the vehicle instead.

    The target rate is 1 up to ``dead_band_m`` of along-track lag (the reference ahead of
    the vehicle along the path; a lead or a cross-track error never slows it), falls
    linearly to 0 at ``stop_lag_m``, and s follows it through a first-order lag
    (``time_constant_s``) with |ds/dt| <= ``max_rate_change_1_s``, so that neither the
    feed-forward velocity nor the acceleration jumps. With no lag, s = 1 exactly and
    ds/dt = 0 (the paper's reference, bit for bit).
    """
    if not (math.isfinite(rate) and 0.0 <= rate <= 1.0):
        raise ValueError(f"rate must be in [0, 1], got {rate}")
    if not math.isfinite(along_track_lag_m):
        raise ValueError(f"along_track_lag_m must be finite, got {along_track_lag_m}")
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
    if not wait.enabled:
        return 1.0, 0.0
    excess = (along_track_lag_m - wait.dead_band_m) / (wait.stop_lag_m - wait.dead_band_m)
    target = min(max(1.0 - excess, 0.0), 1.0)
    if target == rate:
        return rate, 0.0
    limit = wait.max_rate_change_1_s
    rate_dot = min(max((target - rate) / wait.time_constant_s, -limit), limit)
    if dt_s == 0.0:
        return rate, rate_dot
    # The first-order step, never past the target (a coarse step would overshoot it).
    step = rate_dot * dt_s
    new = min(rate + step, target) if step > 0.0 else max(rate + step, target)
    # Within a hair of the target it is the target (a first-order lag never gets there):
    # at 1 the reference is then the plan's exactly again.
    if abs(new - target) < 1e-6:
        new = target
    return new, (new - rate) / dt_s
