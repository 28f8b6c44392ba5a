"""Time to capture under deviated pure pursuit, deterministic and probabilistic (§3.3).

Model (Free 2019, §3.3.3): constant predator speed v_p, non-manoeuvring prey
with speed v_t, constant pursuit angle δ; the line-of-sight range obeys

    ṙ = v_t cos θ − v_p cos δ,   θ̇ = (−v_t sin θ + v_p sin δ) / r.

Along these dynamics d/dt [r (v_p + v_t cos(θ + δ))] = −(v_p² − v_t²) cos δ,
so with v_p > v_t and cos δ > 0 the range reaches zero at the time of
Eq. (3.4),

    t_c = r0 (v_p + v_t cos(θ0 + δ)) / ((v_p² − v_t²) cos δ),

and otherwise the predator never captures (t_c = ∞). Under Table 3.1 the
event {v_p ≤ v_t} has probability ≈ 0.245 and, even given capture, t_c has
a 1/(v_p − v_t) singularity whose expectation diverges logarithmically, so
the plain E[T_c] of Eq. (3.5) does not exist. We report instead

* ``p_capture``      P(capture) = P(v_p > v_t) · P(cos δ > 0);
* ``p_within``       P(capture and T_c ≤ t_max);
* ``expected``       E[T_c | capture, T_c ≤ t_max] (the truncated conditional
  expectation);
* the median of T_c (with T_c = ∞ for no capture), finite when
  P(capture) > 1/2, and the median given capture.

Quadrature. With x = ln v_p, w = ln v_p − ln v_t, t_c = (r0/v_p) g(w, δ)
where g = (1 + e^{-w} cos(θ0+δ)) / ((1 − e^{-2w}) cos δ). Given w, x is
normal with mean m(w) and variance s², so the x-integral is closed form:

    P(x ≥ a | w) = Φ((m − a)/s),
    E[e^{-x} 1{x ≥ a} | w] = exp(−m + s²/2) Φ((m − s² − a)/s),

with a = ln(r0 g / t_max). The remaining (w, δ) integral is smooth (the
integrand vanishes faster than any power of w at w → 0⁺ and of cos δ at
cos δ → 0⁺) and is done with composite Gauss–Legendre rules in ln w and in
u = δ − μ_δ (so the von Mises weight does not depend on μ_δ and the same
nodes give exact derivatives with respect to μ_δ).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy import optimize, special, stats

from workbench.params import ParameterError, check_finite, check_int, check_positive
from workbench.pam.densities import BivariateLognormal, VonMises
from workbench.pam.quadrature import CompositeRule

__all__ = [
    "BluefishModel", "CaptureQuadrature", "CaptureStatistics", "MonteCarloCapture",
    "time_to_capture", "captures", "intercept_angle", "simulate_dpp_capture",
    "capture_statistics", "capture_cdf", "tc_median", "monte_carlo_capture",
    "PursuitAngleOptimum", "optimal_pursuit_angle_deterministic", "sample_time_to_capture",
    "truncated_expectation_function", "summarize_capture_times",
    "optimal_mean_pursuit_angle",
]


# --------------------------------------------------------------------------
# the deterministic model
# --------------------------------------------------------------------------

def captures(v_p, v_t, delta):
    """Whether DPP with constant δ captures: v_p > v_t and cos δ > 0."""
    return (np.asarray(v_p) > np.asarray(v_t)) & (np.cos(delta) > 0)


def time_to_capture(r0, theta0, v_p, v_t, delta):
    """Time to capture of deviated pure pursuit, Eq. (3.4); ∞ where no capture.

    Parameters
    ----------
    r0 : float or array
        Initial line-of-sight range r(0) in m (> 0).
    theta0 : float or array
        Initial prey bearing θ(0) from the line of sight, rad.
    v_p, v_t : float or array
        Predator and prey speeds in m/s.
    delta : float or array
        Constant pursuit angle δ in rad.

    Returns
    -------
    numpy.ndarray or float
        t_c in s; ``inf`` where v_p ≤ v_t or cos δ ≤ 0 (no capture: there the
        formula gives a negative or spurious value).

    Examples
    --------
    >>> float(time_to_capture(1.0, np.pi, 1.0, 0.5, 0.0))   # head-on: r0/(v_p+v_t)
    0.6666666666666666
    """
    r0, theta0, v_p, v_t, delta = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (r0, theta0, v_p, v_t, delta)))
    ok = captures(v_p, v_t, delta)
    num = r0 * (v_p + v_t * np.cos(theta0 + delta))
    den = (v_p**2 - v_t**2) * np.cos(delta)
    out = np.where(ok, num / np.where(ok, den, 1.0), np.inf)
    return out if out.ndim else float(out)


def intercept_angle(v_p: float, v_t: float, theta0: float) -> float:
    """The intercept (collision-course) angle: sin δ = (v_t / v_p) sin θ0.

    It is the stationary point of Eq. (3.4) in δ: dt_c/dδ ∝ v_p sin δ − v_t sin θ0.
    Needs v_p > v_t (then |v_t sin θ0 / v_p| < 1).
    """
    check_positive("v_p", v_p, what="predator speed in m/s")
    check_positive("v_t", v_t, what="prey speed in m/s")
    if v_p <= v_t:
        raise ParameterError("v_p", f"v_p must be > v_t for an intercept course (got v_p="
                             f"{v_p!r}, v_t={v_t!r})", v_p)
    return float(np.arcsin(v_t * np.sin(theta0) / v_p))


def simulate_dpp_capture(r0: float, theta0: float, v_p: float, v_t: float, delta: float,
                         *, r_stop: float = 1e-6, t_end: float = 1e3,
                         rtol: float = 1e-11, atol: float = 1e-13) -> float:
    """Capture time from a direct simulation of the planar kinematics (check of Eq. 3.4).

    Predator and prey move in the plane: the prey straight at speed v_t with
    heading λ0 + θ0, the predator at speed v_p with heading λ + δ (λ the
    current line-of-sight angle). Integrated with :func:`scipy.integrate.solve_ivp`
    (DOP853) until r = ``r_stop``; the last ``r_stop`` is closed with Eq. (3.4)
    itself, which is exact to O(r_stop).

    Returns
    -------
    float
        The capture time in s, or ``inf`` if r never reaches ``r_stop`` before ``t_end``.
    """
    from scipy.integrate import solve_ivp

    gamma_t = theta0  # line of sight initially along +x (λ0 = 0)

    def rhs(_t, z):
        xp, yp, xt, yt = z
        lam = np.arctan2(yt - yp, xt - xp)
        return [v_p * np.cos(lam + delta), v_p * np.sin(lam + delta),
                v_t * np.cos(gamma_t), v_t * np.sin(gamma_t)]

    def hit(_t, z):
        return np.hypot(z[2] - z[0], z[3] - z[1]) - r_stop
    hit.terminal = True
    hit.direction = -1

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, r0, 0.0], method="DOP853",
                    events=hit, rtol=rtol, atol=atol)
    if sol.status != 1 or not sol.t_events[0].size:
        return np.inf
    xp, yp, xt, yt = sol.y_events[0][0]
    theta = gamma_t - np.arctan2(yt - yp, xt - xp)
    remainder = time_to_capture(np.hypot(xt - xp, yt - yp), theta, v_p, v_t, delta)
    return float(sol.t_events[0][0] + (remainder if np.isfinite(remainder) else 0.0))


# --------------------------------------------------------------------------
# the probabilistic model
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class BluefishModel:
    """The random DPP engagement of Table 3.1.

    Parameters
    ----------
    delta : VonMises
        Density of the pursuit angle δ (μ_δ, κ_δ), Eq. (3.2).
    speeds : BivariateLognormal
        Joint density of (v_p, v_t) (μ_v, Σ_v), Eq. (3.3).
    r0 : float
        Initial range in m (> 0).
    theta0 : float
        Initial prey bearing from the line of sight in rad.
    """

    delta: VonMises
    speeds: BivariateLognormal
    r0: float = 1.0
    theta0: float = np.pi / 2

    def __post_init__(self):
        check_positive("r0", self.r0, what="initial range in m, Table 3.1")
        check_finite("theta0", self.theta0, what="initial prey bearing in rad, Table 3.1")

    def with_mu_delta(self, mu: float) -> "BluefishModel":
        return BluefishModel(VonMises(mu, self.delta.kappa), self.speeds, self.r0, self.theta0)

    def conditional_log_speed(self) -> tuple[float, float, float, float, float]:
        """(μ_w, σ_w, β, μ_x, s) with x | w ~ N(μ_x + β (w − μ_w), s²)."""
        mu_w, sig_w = self.speeds.log_difference()
        S = self.speeds.Sigma_array
        cov_xw = S[0, 0] - S[0, 1]
        beta = cov_xw / sig_w**2
        s = float(np.sqrt(max(S[0, 0] - cov_xw * beta, 0.0)))
        return mu_w, sig_w, beta, self.speeds.mu[0], s


@dataclass(frozen=True)
class CaptureQuadrature:
    """Quadrature settings for the capture-time expectations.

    Parameters
    ----------
    w_rule : CompositeRule
        Gauss–Legendre rule in ln w, w = ln v_p − ln v_t (default 24 × 8).
    delta_rule : CompositeRule
        Gauss–Legendre rule in u = δ − μ_δ (default 16 × 8).
    n_sigma : float
        Half-width of the integration windows in standard deviations: w up to
        μ_w + n_sigma σ_w, |u| ≤ min(π, n_sigma/√κ_δ) (default 10; the
        neglected Gaussian tail is below 1e-20).
    w_decades : float
        ln w spans ``w_decades`` decades below the upper end (default 12).
    """

    w_rule: CompositeRule = field(default_factory=lambda: CompositeRule(24, 8))
    delta_rule: CompositeRule = field(default_factory=lambda: CompositeRule(16, 8))
    n_sigma: float = 10.0
    w_decades: float = 12.0

    def __post_init__(self):
        check_positive("n_sigma", self.n_sigma, what="quadrature window in std")
        check_positive("w_decades", self.w_decades, what="decades of ln w covered")

    def refined(self, factor: int = 2) -> "CaptureQuadrature":
        """The same windows with ``factor`` times as many panels."""
        return CaptureQuadrature(CompositeRule(self.w_rule.panels * factor, self.w_rule.order),
                                 CompositeRule(self.delta_rule.panels * factor,
                                               self.delta_rule.order),
                                 self.n_sigma, self.w_decades)


def _nodes(model: BluefishModel, quad: CaptureQuadrature):
    """Product nodes (w, u) with weights including the densities of w and u."""
    mu_w, sig_w, *_ = model.conditional_log_speed()
    w_hi = max(mu_w + quad.n_sigma * sig_w, sig_w)
    lw, ww = quad.w_rule.nodes(np.log(w_hi) - quad.w_decades * np.log(10.0), np.log(w_hi))
    w = np.exp(lw)
    ww = ww * w * stats.norm.pdf(w, mu_w, sig_w)          # dw = w d(ln w)
    kappa = model.delta.kappa
    half = np.pi if kappa == 0 else min(np.pi, quad.n_sigma / np.sqrt(kappa))
    u, wu = quad.delta_rule.nodes(-half, half)
    wu = wu * np.exp(kappa * (np.cos(u) - 1.0)) / (2 * np.pi * special.i0e(kappa))
    return w[:, None], ww[:, None], u[None, :], wu[None, :]


class _NumpyOps:
    exp, log, cos = staticmethod(np.exp), staticmethod(np.log), staticmethod(np.cos)
    Phi = staticmethod(special.ndtr)

    @staticmethod
    def where(c, a, b):
        return np.where(c, a, b)


class _CasadiOps:
    exp, log, cos = staticmethod(ca.exp), staticmethod(ca.log), staticmethod(ca.cos)

    @staticmethod
    def Phi(z):
        return 0.5 * (1.0 + ca.erf(z / np.sqrt(2.0)))

    @staticmethod
    def where(c, a, b):
        return ca.if_else(c, a, b)


def _integrands(ops, mu_delta, w, u, *, r0, theta0, t_max, cond):
    """Per-node (t_c-moment, probability) integrands given (w, u)."""
    _mu_w, _sig_w, beta, mu_x, s = cond
    mu_w = cond[0]
    delta = mu_delta + u
    c0 = ops.cos(delta)
    c1 = ops.cos(theta0 + delta)
    feasible = c0 > 0
    c0s = ops.where(feasible, c0, 1.0)                  # keep the dead branch finite
    g = (1.0 + ops.exp(-w) * c1) / ((1.0 - ops.exp(-2.0 * w)) * c0s)
    a = ops.log(r0 * g / t_max)
    m = mu_x + beta * (w - mu_w)
    prob = ops.Phi((m - a) / s)
    moment = r0 * g * ops.exp(-m + 0.5 * s * s) * ops.Phi((m - s * s - a) / s)
    return ops.where(feasible, moment, 0.0), ops.where(feasible, prob, 0.0)


@dataclass(frozen=True)
class CaptureStatistics:
    """Capture-time statistics of a :class:`BluefishModel` (quadrature).

    Attributes
    ----------
    p_capture : float
        P(capture) = P(v_p > v_t) P(cos δ > 0) (closed form).
    p_speed : float
        P(v_p > v_t) = Φ(μ_w / σ_w).
    p_within : float
        P(capture, T_c ≤ t_max).
    expected : float
        E[T_c | capture, T_c ≤ t_max] in s (nan if p_within is 0).
    t_max : float
        The horizon in s.
    """

    p_capture: float
    p_speed: float
    p_within: float
    expected: float
    t_max: float

    def to_dict(self) -> dict[str, float]:
        return dict(p_capture=self.p_capture, p_speed=self.p_speed,
                    p_within=self.p_within, expected=self.expected, t_max=self.t_max)


def _circular_probability(kappa: float, a: float, b: float) -> float:
    """P(a < U < b) for U von Mises(0, κ) on the circle, with −2π < a < b ≤ a + 2π."""
    cdf = stats.vonmises(kappa).cdf
    def piece(lo, hi):                      # lo, hi within [-π, π]
        return float(cdf(hi) - cdf(lo)) if hi > lo else 0.0
    total = 0.0
    for shift in (-2 * np.pi, 0.0, 2 * np.pi):
        lo, hi = max(a + shift, -np.pi), min(b + shift, np.pi)
        total += piece(lo, hi)
    return total


def _p_capture(model: BluefishModel) -> tuple[float, float]:
    """(P(capture), P(v_p > v_t)) in closed form."""
    mu_w, sig_w = model.speeds.log_difference()
    p_speed = float(special.ndtr(mu_w / sig_w))
    k = model.delta.kappa
    if k == 0:
        p_dir = 0.5
    else:
        mu = float(np.pi - np.mod(np.pi - model.delta.mu, 2 * np.pi))   # wrap to (-π, π]
        p_dir = _circular_probability(k, -np.pi / 2 - mu, np.pi / 2 - mu)
    return p_speed * p_dir, p_speed


def capture_statistics(model: BluefishModel, t_max: float,
                       quad: CaptureQuadrature = CaptureQuadrature()) -> CaptureStatistics:
    """P(capture), P(capture, T_c ≤ t_max) and E[T_c | capture, T_c ≤ t_max].

    Parameters
    ----------
    model : BluefishModel
    t_max : float
        Horizon in s (> 0).
    quad : CaptureQuadrature
        Quadrature settings.

    Returns
    -------
    CaptureStatistics

    References
    ----------
    Eqs. (3.4), (3.5) of Free (2019), with the truncation explained in the
    module docstring.
    """
    check_positive("t_max", t_max, what="capture-time horizon in s")
    w, ww, u, wu = _nodes(model, quad)
    moment, prob = _integrands(_NumpyOps, model.delta.mu, w, u, r0=model.r0,
                               theta0=model.theta0, t_max=t_max,
                               cond=model.conditional_log_speed())
    W = ww * wu
    num, den = float((W * moment).sum()), float((W * prob).sum())
    p_cap, p_speed = _p_capture(model)
    return CaptureStatistics(p_cap, p_speed, den, num / den if den > 0 else np.nan, t_max)


def capture_cdf(model: BluefishModel, t, quad: CaptureQuadrature = CaptureQuadrature()):
    """P(capture, T_c ≤ t) for each t (vectorised over t)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    w, ww, u, wu = _nodes(model, quad)
    cond = model.conditional_log_speed()
    out = np.empty_like(t)
    for i, ti in enumerate(t):
        _, prob = _integrands(_NumpyOps, model.delta.mu, w, u, r0=model.r0,
                              theta0=model.theta0, t_max=ti, cond=cond)
        out[i] = (ww * wu * prob).sum()
    return out


def tc_median(model: BluefishModel, *, given_capture: bool = False,
              quad: CaptureQuadrature = CaptureQuadrature(), xtol: float = 1e-12) -> float:
    """Median of T_c (T_c = ∞ without capture), or the median given capture.

    Solves P(capture, T_c ≤ t) = q with q = 1/2 (or P(capture)/2) by Brent's
    method on the quadrature distribution function. Returns ``inf`` when
    P(capture) ≤ 1/2 for the unconditional median.
    """
    p_cap, _ = _p_capture(model)
    q = 0.5 * p_cap if given_capture else 0.5
    if p_cap <= q or p_cap == 0:
        return np.inf
    def f(lt):
        return capture_cdf(model, np.exp(lt), quad)[0] - q
    lo, hi = np.log(1e-6 * model.r0), np.log(1e6 * model.r0)
    if f(hi) < 0:
        return np.inf
    return float(np.exp(optimize.brentq(f, lo, hi, xtol=xtol)))


@dataclass(frozen=True)
class MonteCarloCapture:
    """Monte Carlo estimates of the capture-time statistics.

    Attributes
    ----------
    n : int
        Number of samples.
    p_capture, p_capture_se : float
        Fraction of captures and its standard error.
    p_within, p_within_se : float
        Fraction with capture and T_c ≤ t_max, and its standard error.
    expected, expected_se : float
        Mean of T_c over captures with T_c ≤ t_max, and its standard error.
    median : float
        Sample median of T_c (∞ for no capture).
    median_given_capture : float
    """

    n: int
    p_capture: float
    p_capture_se: float
    p_within: float
    p_within_se: float
    expected: float
    expected_se: float
    median: float
    median_given_capture: float

    def to_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def sample_time_to_capture(model: BluefishModel, n: int, rng: np.random.Generator):
    """Draw n engagements and return their capture times (∞ for no capture)."""
    v_p, v_t = model.speeds.sample(rng, n)
    delta = model.delta.sample(rng, n)
    return time_to_capture(model.r0, model.theta0, v_p, v_t, delta)


def monte_carlo_capture(model: BluefishModel, t_max: float, n: int,
                        rng: np.random.Generator, *, chunk: int = 1_000_000
                        ) -> MonteCarloCapture:
    """Monte Carlo of the capture-time statistics (vectorised, chunked).

    Parameters
    ----------
    model : BluefishModel
    t_max : float
        Horizon in s.
    n : int
        Number of sampled engagements.
    rng : numpy.random.Generator
    chunk : int
        Samples drawn per vectorised batch (bounds memory).
    """
    check_positive("t_max", t_max, what="capture-time horizon in s")
    check_int("n_monte_carlo", n, minimum=2, what="number of Monte Carlo samples")
    check_int("chunk", chunk, minimum=1)
    tcs = []
    left = n
    while left > 0:
        m = min(chunk, left)
        tcs.append(sample_time_to_capture(model, m, rng))
        left -= m
    return summarize_capture_times(np.concatenate(tcs), t_max)


def summarize_capture_times(tc: np.ndarray, t_max: float) -> MonteCarloCapture:
    """Monte Carlo statistics of sampled capture times (∞ = no capture)."""
    n = tc.size
    cap = np.isfinite(tc)
    within = tc <= t_max
    p_cap, p_in = cap.mean(), within.mean()
    x = tc[within]
    mean = float(x.mean()) if x.size else np.nan
    se = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else np.nan
    return MonteCarloCapture(
        n=n, p_capture=float(p_cap), p_capture_se=float(np.sqrt(p_cap * (1 - p_cap) / n)),
        p_within=float(p_in), p_within_se=float(np.sqrt(p_in * (1 - p_in) / n)),
        expected=mean, expected_se=se, median=float(np.median(tc)),
        median_given_capture=float(np.median(tc[cap])) if cap.any() else np.inf)


# --------------------------------------------------------------------------
# optimal pursuit angle (Fig. 3.5b)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class PursuitAngleOptimum:
    """Result of a pursuit-angle minimisation (scipy OptimizeResult-like).

    Attributes
    ----------
    x : float
        Optimal angle in rad.
    fun : float
        Objective at the optimum (s).
    success : bool
        IPOPT reported ``Solve_Succeeded`` (or an acceptable level).
    status : str
        IPOPT return status.
    message : str
    iterations : int
    grad : float
        Objective derivative at the optimum (the stationarity certificate).
    """

    x: float
    fun: float
    success: bool
    status: str
    message: str
    iterations: int
    grad: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _ipopt_1d(f_expr, x, x0, lb, ub, tol) -> PursuitAngleOptimum:
    solver = ca.nlpsol("pursuit_angle", "ipopt", {"x": x, "f": f_expr},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.tol": tol})
    sol = solver(x0=x0, lbx=lb, ubx=ub)
    stats_ = solver.stats()
    grad = ca.Function("grad_f", [x], [ca.gradient(f_expr, x)])
    xs = float(sol["x"])
    status = stats_["return_status"]
    return PursuitAngleOptimum(xs, float(sol["f"]), status in _IPOPT_OK, status,
                               f"IPOPT: {status}", int(stats_["iter_count"]),
                               float(grad(xs)))


def optimal_pursuit_angle_deterministic(r0: float, theta0: float, v_p: float, v_t: float,
                                        *, tol: float = 1e-12) -> PursuitAngleOptimum:
    """Minimise Eq. (3.4) over δ ∈ (−π/2, π/2) with CasADi/IPOPT.

    The closed-form answer is :func:`intercept_angle`; this solve is the
    independent numerical check of it.
    """
    if v_p <= v_t:
        raise ParameterError("v_p", f"v_p must be > v_t for capture to be possible (got "
                             f"v_p={v_p!r}, v_t={v_t!r})", v_p)
    d = ca.SX.sym("delta")
    tc = r0 * (v_p + v_t * ca.cos(theta0 + d)) / ((v_p**2 - v_t**2) * ca.cos(d))
    edge = 1e-6
    return _ipopt_1d(tc, d, 0.0, -np.pi / 2 + edge, np.pi / 2 - edge, tol)


def truncated_expectation_function(model: BluefishModel, t_max: float,
                                   quad: CaptureQuadrature = CaptureQuadrature()) -> ca.Function:
    """CasADi Function ``E(mu_delta) -> (expected, p_within)`` on fixed quadrature nodes.

    The nodes in (w, u = δ − μ_δ) do not move with μ_δ, so the Function and
    its AD derivatives are those of the quadrature itself (exact derivatives).
    """
    w, ww, u, wu = _nodes(model, quad)
    n_w, n_u = w.shape[0], u.shape[1]
    mu = ca.SX.sym("mu_delta")
    wn, un = ca.SX.sym("w"), ca.SX.sym("u")
    mom, prob = _integrands(_CasadiOps, mu, wn, un, r0=model.r0, theta0=model.theta0,
                            t_max=t_max, cond=model.conditional_log_speed())
    node = ca.Function("capture_node", [mu, wn, un], [mom, prob],
                       ["mu_delta", "w", "u"], ["moment", "prob"])
    W = np.repeat(w[:, 0], n_u)
    U = np.tile(u[0, :], n_w)
    weights = (ww * wu).ravel()
    mapped = node.map(n_w * n_u)
    mu_mx = ca.MX.sym("mu_delta")
    out = mapped(mu_delta=ca.repmat(mu_mx, 1, n_w * n_u), w=W[None, :], u=U[None, :])
    num = ca.mtimes(out["moment"], ca.DM(weights))
    den = ca.mtimes(out["prob"], ca.DM(weights))
    return ca.Function("truncated_expectation", [mu_mx], [num / den, den],
                       ["mu_delta"], ["expected", "p_within"])


def optimal_mean_pursuit_angle(model: BluefishModel, t_max: float,
                               quad: CaptureQuadrature = CaptureQuadrature(), *,
                               x0: float | None = None, tol: float = 1e-10
                               ) -> PursuitAngleOptimum:
    """Minimise E[T_c | capture, T_c ≤ t_max] over μ_δ with CasADi/IPOPT.

    Exact first and second derivatives of the quadrature (AD through
    :func:`truncated_expectation_function`). Starts from the intercept
    angle of the mean speeds unless ``x0`` is given.
    """
    F = truncated_expectation_function(model, t_max, quad)
    mu = ca.MX.sym("mu")
    f = F(mu_delta=mu)["expected"]
    if x0 is None:
        vbar = model.speeds.mean()
        x0 = float(np.arcsin(np.clip(vbar[1] * np.sin(model.theta0) / vbar[0], -1, 1))) \
            if vbar[0] > vbar[1] else 0.0
    return _ipopt_1d(f, mu, x0, -np.pi / 2, np.pi / 2, tol)
