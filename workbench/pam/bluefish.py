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

import casadi as ca
import numpy as np
from scipy import optimize, special, stats

from workbench.pam.densities import BivariateLognormal, VonMises, wrap_angle
from workbench.pam.quadrature import CompositeRule, legendre_nodes
from workbench.params import ParameterError, check_finite, check_int, check_positive
from workbench.results import Result

__all__ = [
    "BluefishModel",
    "CaptureQuadrature",
    "CaptureStatistics",
    "MonteCarloCapture",
    "time_to_capture",
    "captures",
    "intercept_angle",
    "simulate_dpp_capture",
    "capture_statistics",
    "capture_cdf",
    "tc_median",
    "monte_carlo_capture",
    "sample_time_to_capture",
    "summarize_capture_times",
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
        *(np.asarray(a, dtype=float) for a in (r0, theta0, v_p, v_t, delta))
    )
    ok = captures(v_p, v_t, delta)
    num = r0 * (v_p + v_t * np.cos(theta0 + delta))
    den = (v_p**2 - v_t**2) * np.cos(delta)
    out = np.where(ok, num / np.where(ok, den, 1.0), np.inf)
    return out if out.ndim else float(out)


def intercept_angle(v_p: float, v_t: float, theta0: float) -> float:
    """The intercept (collision-course) angle: sin δ = (v_t / v_p) sin θ0.

    It is the stationary point of Eq. (3.4) in δ: dt_c/dδ ∝ v_p sin δ − v_t sin θ0.
    Needs v_p > v_t (then ``|v_t sin θ0 / v_p|`` < 1).
    """
    check_positive("v_p", v_p, what="predator speed in m/s")
    check_positive("v_t", v_t, what="prey speed in m/s")
    if v_p <= v_t:
        raise ParameterError(
            "v_p", f"v_p must be > v_t for an intercept course (got v_p={v_p!r}, v_t={v_t!r})", v_p
        )
    return float(np.arcsin(v_t * np.sin(theta0) / v_p))


def simulate_dpp_capture(
    r0: float,
    theta0: float,
    v_p: float,
    v_t: float,
    delta: float,
    *,
    r_stop: float = 1e-6,
    t_end: float = 1e3,
    rtol: float = 1e-11,
    atol: float = 1e-13,
) -> float:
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
        return [
            v_p * np.cos(lam + delta),
            v_p * np.sin(lam + delta),
            v_t * np.cos(gamma_t),
            v_t * np.sin(gamma_t),
        ]

    def hit(_t, z):
        return np.hypot(z[2] - z[0], z[3] - z[1]) - r_stop

    hit.terminal = True
    hit.direction = -1

    sol = solve_ivp(
        rhs, (0.0, t_end), [0.0, 0.0, r0, 0.0], method="DOP853", events=hit, rtol=rtol, atol=atol
    )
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
        Gauss–Legendre rule in δ: ``panels`` panels per π of the capture
        interval, ``order`` nodes each (default 16 × 8).
    n_sigma : float
        Half-width of the integration windows in standard deviations: w up to
        μ_w + n_sigma σ_w, ``|δ − μ_δ|`` ≤ n_sigma/√κ_δ when that is < π
        (default 10; the neglected tail is below 1e-20).
    w_decades : float
        ln w spans ``w_decades`` decades below the upper end (default 12).
    panel_sigma : float
        Largest panel width in units of the local scale: σ_w and the
        conditional std s of ln v_p for w-panels, 1/√κ_δ for δ-panels (default 0.5).
    log_panel_sigma : float
        Width of the log-spaced w-panels near w = 0 in units of s (default 2:
        the cut-off there is a normal CDF of width s in ln w).
    min_log_panel : float
        Smallest width of the log-spaced w-panels near w = 0 (default 0.05).
    boundary_levels : int
        Geometrically graded panels toward each capture boundary ``|δ|`` = π/2,
        where the truncation at t_max cuts the integrand off sharply (default 14).
    boundary_ratio : float
        Ratio of successive graded panel widths (default 0.3).
    """

    w_rule: CompositeRule = field(default_factory=lambda: CompositeRule(24, 8))
    delta_rule: CompositeRule = field(default_factory=lambda: CompositeRule(16, 8))
    n_sigma: float = 10.0
    w_decades: float = 12.0
    panel_sigma: float = 0.5
    log_panel_sigma: float = 2.0
    min_log_panel: float = 0.05
    boundary_levels: int = 14
    boundary_ratio: float = 0.3

    def __post_init__(self):
        check_positive("n_sigma", self.n_sigma, what="quadrature window in std")
        check_positive("w_decades", self.w_decades, what="decades of ln w covered")
        check_positive("panel_sigma", self.panel_sigma)
        check_positive("log_panel_sigma", self.log_panel_sigma)
        check_positive("min_log_panel", self.min_log_panel)
        check_int("boundary_levels", self.boundary_levels, minimum=0)
        if not 0 < self.boundary_ratio < 1:
            raise ParameterError(
                "boundary_ratio",
                f"boundary_ratio must be in (0, 1) (got {self.boundary_ratio!r})",
                self.boundary_ratio,
            )

    def refined(self, factor: int = 2) -> "CaptureQuadrature":
        """The same windows with ``factor`` times as many panels."""
        return CaptureQuadrature(
            CompositeRule(self.w_rule.panels * factor, self.w_rule.order),
            CompositeRule(self.delta_rule.panels * factor, self.delta_rule.order),
            self.n_sigma,
            self.w_decades,
            self.panel_sigma / factor,
            self.log_panel_sigma / factor,
            self.min_log_panel / factor,
            self.boundary_levels + 4 * factor,
            self.boundary_ratio,
        )


def _w_nodes(model: BluefishModel, quad: CaptureQuadrature):
    """Nodes in w = ln v_p − ln v_t > 0 with weights including the density of w.

    Linear Gauss–Legendre panels over the bulk μ_w ± n_sigma σ_w (at most
    ``panel_sigma`` · min(σ_w, s) wide, s the conditional std of ln v_p), and,
    when the bulk reaches w = 0, log-spaced panels over ``w_decades`` decades
    below it, where the truncation T_c ≤ t_max switches the integrand off.
    """
    mu_w, sig_w, _beta, _mx, s = model.conditional_log_speed()
    x0, w0 = legendre_nodes(quad.w_rule.order)
    hi = mu_w + quad.n_sigma * sig_w
    if hi <= 0:  # P(v_p > v_t) < Φ(−n_sigma): nothing to integrate
        return np.zeros((0, 1)), np.zeros((0, 1))
    lo = max(mu_w - quad.n_sigma * sig_w, 0.0)
    width = min((hi - lo) / quad.w_rule.panels, quad.panel_sigma * min(sig_w, max(s, 1e-3)))
    edges = [np.linspace(lo, hi, int(np.ceil((hi - lo) / width)) + 1)]
    if lo == 0.0:
        w_sep = edges[0][1]
        ln_hi = np.log(w_sep)
        ln_lo = ln_hi - quad.w_decades * np.log(10.0)
        lw = max(quad.log_panel_sigma * s, quad.min_log_panel)
        n_log = max(quad.w_rule.panels, int(np.ceil((ln_hi - ln_lo) / lw)))
        edges[0] = edges[0][1:]
        edges.insert(0, np.exp(np.linspace(ln_lo, ln_hi, n_log + 1)))
    e = np.unique(np.concatenate(edges))
    half, mid = 0.5 * np.diff(e), 0.5 * (e[1:] + e[:-1])
    w = (mid[:, None] + half[:, None] * x0).ravel()
    ww = (half[:, None] * w0).ravel() * stats.norm.pdf(w, mu_w, sig_w)
    return w[:, None], ww[:, None]


def _delta_nodes(kappa: float, quad: CaptureQuadrature, window):
    """Gauss–Legendre nodes in δ over the capture set |δ| < π/2 (mod 2π) ∩ window.

    ``window`` = (lo, hi) with hi − lo ≤ 2π, or None for the whole capture
    interval (−π/2, π/2). Panels are at most ``panel_sigma``/√κ wide
    and graded geometrically toward the capture boundaries, where the
    truncation at t_max cuts the integrand off over a width ~ r0/(v_p t_max).
    """
    x0, w0 = legendre_nodes(quad.delta_rule.order)
    width = np.pi / quad.delta_rule.panels
    if kappa > 0:
        width = min(width, quad.panel_sigma / np.sqrt(kappa))
    pieces = []
    for j in (0,) if window is None else (-1, 0, 1):
        b_lo, b_hi = -np.pi / 2 + 2 * np.pi * j, np.pi / 2 + 2 * np.pi * j
        lo, hi = (b_lo, b_hi) if window is None else (max(window[0], b_lo), min(window[1], b_hi))
        if hi > lo:
            pieces.append((lo, hi, lo == b_lo, hi == b_hi))
    xs, ws = [], []
    q = quad.boundary_ratio ** np.arange(1, quad.boundary_levels + 1)
    for lo, hi, grade_lo, grade_hi in pieces:
        e = np.linspace(lo, hi, max(1, int(np.ceil((hi - lo) / width))) + 1)
        extra = []
        if grade_lo:
            extra.append(lo + (e[1] - e[0]) * q)
        if grade_hi:
            extra.append(hi - (e[-1] - e[-2]) * q)
        e = np.unique(np.concatenate([e] + extra))
        half, mid = 0.5 * np.diff(e), 0.5 * (e[1:] + e[:-1])
        xs.append((mid[:, None] + half[:, None] * x0).ravel())
        ws.append((half[:, None] * w0).ravel())
    if not xs:
        return np.zeros((1, 0)), np.zeros((1, 0))
    return np.concatenate(xs)[None, :], np.concatenate(ws)[None, :]


def _von_mises_weight(ops, delta, mu, kappa):
    """Von Mises density at δ − μ, overflow-free (i0e)."""
    return ops.exp(kappa * (ops.cos(delta - mu) - 1.0)) / (2 * np.pi * special.i0e(kappa))


def _nodes(model: BluefishModel, quad: CaptureQuadrature):
    """Product nodes (w, δ) with weights including both densities (numpy path)."""
    w, ww = _w_nodes(model, quad)
    kappa, mu = model.delta.kappa, float(wrap_angle(model.delta.mu))
    half = np.pi if kappa == 0 else min(np.pi, quad.n_sigma / np.sqrt(kappa))
    d, wd = _delta_nodes(kappa, quad, (mu - half, mu + half))
    return w, ww, d, wd * _von_mises_weight(_NumpyOps, d, mu, kappa)


class _NumpyOps:
    exp, log, cos = staticmethod(np.exp), staticmethod(np.log), staticmethod(np.cos)
    Phi = staticmethod(special.ndtr)

    @staticmethod
    def where(c, a, b):
        return np.where(c, a, b)


class _CasadiOps:
    exp, cos = staticmethod(ca.exp), staticmethod(ca.cos)


def _integrands(ops, delta, w, *, r0, theta0, t_max, cond):
    """Per-node (t_c-moment, probability) integrands given (w, δ)."""
    mu_w, _sig_w, beta, mu_x, s = cond
    c0 = ops.cos(delta)
    c1 = ops.cos(theta0 + delta)
    feasible = c0 > 0
    c0s = ops.where(feasible, c0, 1.0)  # keep the dead branch finite
    g = (1.0 + ops.exp(-w) * c1) / ((1.0 - ops.exp(-2.0 * w)) * c0s)
    a = ops.log(r0 * g / t_max)
    m = mu_x + beta * (w - mu_w)
    prob = ops.Phi((m - a) / s)
    moment = r0 * g * ops.exp(-m + 0.5 * s * s) * ops.Phi((m - s * s - a) / s)
    return ops.where(feasible, moment, 0.0), ops.where(feasible, prob, 0.0)


@dataclass(frozen=True)
class CaptureStatistics(Result):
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


def _circular_probability(kappa: float, a: float, b: float) -> float:
    """P(a < U < b) for U von Mises(0, κ) on the circle, with −2π < a < b ≤ a + 2π."""
    cdf = stats.vonmises(kappa).cdf

    def piece(lo, hi):  # lo, hi within [-π, π]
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
        mu = float(np.pi - np.mod(np.pi - model.delta.mu, 2 * np.pi))  # wrap to (-π, π]
        p_dir = _circular_probability(k, -np.pi / 2 - mu, np.pi / 2 - mu)
    return p_speed * p_dir, p_speed


def capture_statistics(
    model: BluefishModel, t_max: float, quad: CaptureQuadrature = CaptureQuadrature()
) -> CaptureStatistics:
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
    moment, prob = _integrands(
        _NumpyOps,
        u,
        w,
        r0=model.r0,
        theta0=model.theta0,
        t_max=t_max,
        cond=model.conditional_log_speed(),
    )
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
        _, prob = _integrands(
            _NumpyOps, u, w, r0=model.r0, theta0=model.theta0, t_max=ti, cond=cond
        )
        out[i] = (ww * wu * prob).sum()
    return out


def tc_median(
    model: BluefishModel,
    *,
    given_capture: bool = False,
    quad: CaptureQuadrature = CaptureQuadrature(),
    xtol: float = 1e-12,
) -> float:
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
class MonteCarloCapture(Result):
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


def sample_time_to_capture(model: BluefishModel, n: int, rng: np.random.Generator):
    """Draw n engagements and return their capture times (∞ for no capture)."""
    v_p, v_t = model.speeds.sample(rng, n)
    delta = model.delta.sample(rng, n)
    return time_to_capture(model.r0, model.theta0, v_p, v_t, delta)


def monte_carlo_capture(
    model: BluefishModel, t_max: float, n: int, rng: np.random.Generator, *, chunk: int = 1_000_000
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
        n=n,
        p_capture=float(p_cap),
        p_capture_se=float(np.sqrt(p_cap * (1 - p_cap) / n)),
        p_within=float(p_in),
        p_within_se=float(np.sqrt(p_in * (1 - p_in) / n)),
        expected=mean,
        expected_se=se,
        median=float(np.median(tc)),
        median_given_capture=float(np.median(tc[cap])) if cap.any() else np.inf,
    )
