"""Probability of capture on approach for the zebrafish hybrid escape model (§3.4).

One approach (Figs. 3.6–3.7 of Free 2019): the predator closes at constant
speed v_p along the line of sight; the prey is frozen until the range falls
to its sensing distance l, then escapes for η seconds with a sawtooth speed
profile (linear rise to v_eff at χη, linear fall to rest at η), where
v_eff = v_t cos θ for escape angle θ (θ = 0 ≡ 2π is straight away,
§3.4.4.2). The predator strikes when r ≤ s and succeeds with probability
C(s) = 1 / (1 + exp(−ρ (s/ℓ_C − ρ0))), ℓ_C the length unit of C's argument
(millimetres for Table 3.2, while s and l are lognormal in metres).

Minimum range. From detection (r(0) = l) the range is

    phase 1 (0 ≤ τ ≤ χη):   r = l − v_p τ + v_eff τ² / (2χη),
    phase 2 (χη ≤ τ ≤ η):   ṙ = −v_p + v_eff (1 − (τ − χη)/((1−χ)η)),

so the minima on [0, η] are r1 = l − v_p² χ η / (2 v_eff) at τ* = v_p χη / v_eff
(Eq. 3.7, attained only when 0 < v_p < v_eff) and r2 = l − (v_p − v_eff/2) η
(Eq. 3.8). Both are l − k η with constant k, hence

    r_min = l − κ η,  κ = max(v_p² χ / (2 v_eff), v_p − v_eff/2) if 0 < v_p < v_eff,
                      κ = v_p − v_eff/2                       otherwise,

and P_CoA = E[C(s) 1{l − κη ≤ s}] = E_{s,η}[C(s) F_L(s + κη)], a smooth 2-D
Gauss–Hermite quadrature (:func:`p_capture_analytic`). The text's route,
Eqs. (3.9)–(3.11) with |ad − bc|, is :func:`p_capture_eq311` (adaptive
quadrature), and :func:`monte_carlo_p_capture` samples the kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import integrate, special

from workbench.pam.densities import Lognormal
from workbench.pam.quadrature import gauss_hermite_normal, legendre_nodes
from workbench.params import check_finite, check_int, check_positive, check_range
from workbench.results import Result, data_field

__all__ = [
    "StrikeSuccess",
    "ZebrafishModel",
    "ZebrafishQuadrature",
    "p_capture_analytic",
    "p_capture_eq311",
    "Eq311Result",
    "strike_distance_nodes",
    "range_after_detection",
    "min_range_kinematic",
    "MonteCarloPCoA",
    "monte_carlo_p_capture",
    "survival_analytic",
    "SurvivalSimulation",
    "simulate_repeated_approaches",
    "HybridTrajectory",
    "simulate_hybrid_trajectory",
    "first_crossing",
]


@dataclass(frozen=True)
class StrikeSuccess:
    """Strike-success probability C(s) = 1 / (1 + exp(−ρ (s/ℓ_C − ρ0))) (Table 3.2).

    Parameters
    ----------
    rho : float
        Slope ρ per unit of ℓ_C (negative: success falls with distance).
    rho0 : float
        Midpoint ρ0 in units of ℓ_C.
    length_unit : float
        ℓ_C, the length in metres of one unit of C's argument (1e-3: the
        fit of Table 3.2 takes s in millimetres).
    """

    rho: float
    rho0: float
    length_unit: float = 1e-3

    def __post_init__(self):
        check_finite("rho", self.rho, what="slope of C(s), Table 3.2")
        check_finite("rho0", self.rho0, what="midpoint of C(s), Table 3.2")
        check_positive(
            "C_length_unit", self.length_unit, what="metres per unit of the argument of C(s)"
        )

    def __call__(self, s_m):
        """C at strike distance ``s_m`` in metres."""
        return special.expit(
            self.rho * (np.asarray(s_m, dtype=float) / self.length_unit - self.rho0)
        )


@dataclass(frozen=True)
class ZebrafishModel:
    """One predator approach of the hybrid model, Table 3.2.

    Parameters
    ----------
    s, l, eta : Lognormal
        Strike distance (m), sensing distance (m), escape duration (s).
    v_p, v_t : float
        Predator speed and maximum prey speed in m/s (> 0).
    chi : float
        Fraction of η at which the prey reaches its maximum speed, in [0, 1].
    strike : StrikeSuccess
        C(s).
    escape_angle : float
        θ in rad (0 ≡ 2π: straight away from the predator); the prey's
        speed along the line of sight is v_eff = v_t cos θ (≤ 0 means it
        does not move away).
    """

    s: Lognormal
    l: Lognormal
    eta: Lognormal
    v_p: float
    v_t: float
    chi: float
    strike: StrikeSuccess
    escape_angle: float = 0.0

    def __post_init__(self):
        check_positive("v_p", self.v_p, what="predator speed in m/s, Table 3.2")
        check_positive("v_t", self.v_t, what="maximum prey speed in m/s, Table 3.2")
        check_range(
            "chi",
            self.chi,
            0.0,
            1.0,
            what="fraction of eta at which the prey reaches v_t, Table 3.2",
        )
        check_finite("escape_angle", self.escape_angle, what="escape angle in rad")

    @property
    def v_eff(self) -> float:
        """Escape speed along the line of sight, v_t cos θ (§3.4.4.2)."""
        return float(self.v_t * np.cos(self.escape_angle))

    @property
    def kappa(self) -> float:
        """Closing coefficient κ with r_min = l − κ η (see module docstring)."""
        v_e = self.v_eff
        k2 = self.v_p - 0.5 * v_e
        if 0.0 < self.v_p < v_e:
            return max(self.v_p**2 * self.chi / (2.0 * v_e), k2)
        return k2


@dataclass(frozen=True)
class ZebrafishQuadrature:
    """Quadrature of P_CoA: composite Gauss–Legendre in z_s = (ln s − μ_s)/σ_s,
    Gauss–Hermite in ln η.

    The s-rule is graded: panels of width ``panel_width`` on
    [−z_max, z_max], refined to ``sigmoid_panels`` panels across
    ±``sigmoid_halfwidth`` logistic widths around the midpoint of C(s) (a
    steep C(s) is otherwise under-resolved by any fixed rule in ln s).

    Parameters
    ----------
    z_max : float
        Half-width of the s-window in standard deviations of ln s (default 9;
        the neglected normal mass is 2e-19).
    panel_width : float
        Width of the coarse s-panels in z_s (default 0.5).
    order : int
        Gauss–Legendre nodes per s-panel (default 8).
    sigmoid_halfwidth : float
        Refined window around the midpoint of C, in logistic widths 1/``|ρ|`` (default 10).
    sigmoid_panels : int
        Panels in the refined window (default 32).
    order_eta : int
        Gauss–Hermite nodes in ln η (default 48).
    """

    z_max: float = 9.0
    panel_width: float = 0.5
    order: int = 8
    sigmoid_halfwidth: float = 10.0
    sigmoid_panels: int = 32
    order_eta: int = 48

    def __post_init__(self):
        check_positive("z_max", self.z_max)
        check_positive("panel_width", self.panel_width)
        check_int("order", self.order, minimum=1, maximum=100)
        check_positive("sigmoid_halfwidth", self.sigmoid_halfwidth)
        check_int("sigmoid_panels", self.sigmoid_panels, minimum=1)
        check_int("order_eta", self.order_eta, minimum=2, maximum=400)

    def refined(self, factor: int = 2) -> "ZebrafishQuadrature":
        """A finer rule (reference for convergence checks)."""
        return ZebrafishQuadrature(
            self.z_max + 1.0,
            self.panel_width / factor,
            self.order,
            self.sigmoid_halfwidth * 1.5,
            self.sigmoid_panels * factor,
            self.order_eta * factor,
        )


def strike_distance_nodes(
    model: ZebrafishModel, quad: ZebrafishQuadrature
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes s (m) and weights w with Σ w g(s) ≈ E[g(S)] (graded composite Gauss–Legendre)."""
    Z = quad.z_max
    edges = [np.linspace(-Z, Z, int(np.ceil(2 * Z / quad.panel_width)) + 1)]
    c = model.strike
    s_c = c.rho0 * c.length_unit
    if s_c > 0 and c.rho != 0:
        z_c = (np.log(s_c) - model.s.mu) / model.s.sigma
        width = 1.0 / (abs(c.rho) * c.rho0 * model.s.sigma)  # logistic width in z_s
        h = quad.sigmoid_halfwidth * width
        if z_c + h > -Z and z_c - h < Z:
            edges.append(np.linspace(z_c - h, z_c + h, quad.sigmoid_panels + 1))
    e = np.unique(np.clip(np.concatenate(edges), -Z, Z))
    x0, w0 = legendre_nodes(quad.order)
    half, mid = 0.5 * np.diff(e), 0.5 * (e[1:] + e[:-1])
    z = (mid[:, None] + half[:, None] * x0).ravel()
    w = (half[:, None] * w0).ravel() * np.exp(-0.5 * z**2) / np.sqrt(2 * np.pi)
    return np.exp(model.s.mu + model.s.sigma * z), w


def p_capture_analytic(
    model: ZebrafishModel, quad: ZebrafishQuadrature = ZebrafishQuadrature()
) -> float:
    """P_CoA = E_{s,η}[C(s) F_L(s + κη)] by a tensor quadrature.

    Parameters
    ----------
    model : ZebrafishModel
    quad : ZebrafishQuadrature

    Returns
    -------
    float
        Probability of capture on one approach (Eq. 3.11, reduced exactly
        with r_min = l − κη).
    """
    s, ws = strike_distance_nodes(model, quad)
    ze, we = gauss_hermite_normal(quad.order_eta)
    s = s[:, None]
    eta = np.exp(model.eta.mu + model.eta.sigma * ze)[None, :]
    x = s + model.kappa * eta
    pos = x > 0
    F_L = np.where(
        pos, special.ndtr((np.log(np.where(pos, x, 1.0)) - model.l.mu) / model.l.sigma), 0.0
    )
    p = float(ws @ (model.strike(s) * F_L) @ we)
    # a probability: only rounding (< 1e-12) can carry it outside [0, 1]
    return min(max(p, 0.0), 1.0) if -1e-12 < p < 1.0 + 1e-12 else p


@dataclass(frozen=True)
class Eq311Result(Result):
    """P_CoA by the text's route, Eqs. (3.9)–(3.11).

    Attributes
    ----------
    value : float
        P_CoA (nan when not applicable or not converged).
    applicable : bool
        The route needs 0 < v_p < v_eff (so that r1 of Eq. 3.7 is attained)
        and ad − bc ≠ 0.
    det : float
        ad − bc of Eq. (3.9) (negative for Table 3.2: the absolute value is
        required).
    abserr : float
        Error estimate of the outer adaptive quadrature.
    success : bool
        Applicable and converged (``status`` ``"converged"``,
        ``"not-applicable"`` or ``"not-converged"``).
    """

    value: float
    applicable: bool
    det: float
    abserr: float


#: s-rule of the Eqs. 3.9-3.11 route: coarser than the default (its inner integrals are adaptive)
EQ311_S_RULE = ZebrafishQuadrature(panel_width=1.0, sigmoid_panels=16)


def p_capture_eq311(
    model: ZebrafishModel,
    quad: ZebrafishQuadrature = EQ311_S_RULE,
    *,
    order_panel: int = 8,
    tail_decades: float = 14.0,
    epsabs: float = 1e-12,
    epsrel: float = 1e-10,
    limit: int = 1000,
) -> Eq311Result:
    """P_CoA through the joint density of (r1, r2), Eqs. (3.9)–(3.11).

    f_{R1R2}(r1, r2) = f_H((d r1 − b r2)/D) f_L((−c r1 + a r2)/D) / ``|D|`` with
    a = −v_p²χ/(2v_eff), b = 1, c = v_eff/2 − v_p, d = 1, D = ad − bc
    (Eq. 3.9 with the absolute value); f_R(r) = ∫_r^∞ f_{R1R2}(r, w) +
    f_{R1R2}(w, r) dw (Eq. 3.10, the density of min(r1, r2), Eq. 2.15);
    F_R(s) = ∫_{-∞}^s f_R; P_CoA = E[C(s) F_R(s)] (Eq. 3.11).

    Numerics: the s-expectation uses the s-nodes of :func:`strike_distance_nodes`;
    F_R at the sorted nodes is accumulated from Gauss–Legendre panels of
    ``order_panel`` nodes between consecutive nodes plus a lower tail in
    log-distance spanning ``tail_decades`` decades; f_R at all those points
    comes from one vectorised adaptive :func:`scipy.integrate.quad_vec` in
    v = ln((w − r)/``|D|``) with at most ``limit`` subintervals (if that is not
    enough the result says so and carries no value).
    """
    v_e = model.v_eff
    if not (0.0 < model.v_p < v_e):
        return Eq311Result(
            np.nan,
            False,
            np.nan,
            np.nan,
            success=False,
            status="not-applicable",
            message="Eqs. 3.9-3.11 need 0 < v_p < v_eff (r1 of Eq. 3.7 is attained "
            "only then); use p_capture_analytic",
        )
    a, b = -(model.v_p**2) * model.chi / (2.0 * v_e), 1.0
    c, d = 0.5 * v_e - model.v_p, 1.0
    D = a * d - b * c
    if D == 0:
        return Eq311Result(
            np.nan,
            False,
            0.0,
            np.nan,
            success=False,
            status="not-applicable",
            message="ad - bc = 0: r1 and r2 coincide; use p_capture_analytic",
        )
    fH, fL = model.eta.pdf, model.l.pdf

    def f12(r1, r2):  # Eq. (3.9) with |ad - bc|
        return fH((d * r1 - b * r2) / D) * fL((-c * r1 + a * r2) / D) / abs(D)

    s, ws = strike_distance_nodes(model, quad)  # increasing
    xg, wg = special.roots_legendre(order_panel)
    lo, hi = s[:-1], s[1:]
    r_pan = (0.5 * (lo + hi))[:, None] + (0.5 * (hi - lo))[:, None] * xg[None, :]
    w_pan = (0.5 * (hi - lo))[:, None] * wg[None, :]
    # lower tail (-inf, s0]: r = s0 - y, y = exp(v); the density of r1 = l + a eta
    # has support down to -inf through eta, so cover many decades of y
    y_hi = abs(a) * np.exp(model.eta.mu + 12 * model.eta.sigma) + s[0]
    # y spans from tail_decades below the smaller of (s0, y_hi): f_R(s0 - y) ~ f_R(s0)
    # for y << s0, so the missing sliver is ~ f_R(s0) s0 10^-tail_decades
    v_hi = np.log(y_hi)
    v_lo = np.log(min(s[0], y_hi)) - tail_decades * np.log(10.0)
    edges = np.linspace(v_lo, v_hi, int(np.ceil(v_hi - v_lo)) + 1)
    vm, vh = 0.5 * (edges[1:] + edges[:-1]), 0.5 * np.diff(edges)
    v = (vm[:, None] + vh[:, None] * xg[None, :]).ravel()
    w_tail = (vh[:, None] * wg[None, :]).ravel() * np.exp(v)
    r_tail = s[0] - np.exp(v)
    r_all = np.concatenate([r_pan.ravel(), r_tail])

    # Eq. (3.10) with the change of variables w = r + |D| e^v: along either line
    # of integration the argument of f_H is then exactly e^v, so the v-range
    # mu_eta ± 12 sigma_eta holds all of the mass however wide the densities are
    def integrand(v):
        x = abs(D) * np.exp(v)
        return (f12(r_all, r_all + x) + f12(r_all + x, r_all)) * x

    v_lo = model.eta.mu - 12.0 * model.eta.sigma
    v_hi = model.eta.mu + 12.0 * model.eta.sigma
    f_R, err, info = integrate.quad_vec(
        integrand,
        v_lo,
        v_hi,
        epsabs=epsabs,
        epsrel=epsrel,
        norm="max",
        limit=limit,
        full_output=True,
    )
    if info.status != 0:
        return Eq311Result(
            np.nan,
            True,
            float(D),
            float(err),
            success=False,
            status="not-converged",
            message=f"Eqs. 3.9-3.11: adaptive inner integral stopped after {limit} "
            f"subintervals (status {info.status}, error {err:.1e}); not converged",
        )
    n_pan = r_pan.size
    F0 = float(w_tail @ f_R[n_pan:])
    F_R = np.concatenate(
        [[F0], F0 + np.cumsum((w_pan * f_R[:n_pan].reshape(r_pan.shape)).sum(axis=1))]
    )
    value = float(ws @ (model.strike(s) * F_R))
    return Eq311Result(
        value,
        True,
        float(D),
        float(err),
        status="converged",
        message="Eqs. 3.9-3.11 with |ad - bc|",
    )


# --------------------------------------------------------------------------
# exact piecewise kinematics
# --------------------------------------------------------------------------


def range_after_detection(model: ZebrafishModel, r_e, eta, tau):
    """Exact range r(τ) after detection at range ``r_e`` (τ ≥ 0, in s).

    Closed-form piecewise quadratic of Figs. 3.6–3.7: phase 1 (prey
    accelerating), phase 2 (decelerating), then prey at rest (τ > η) while
    the predator keeps closing at v_p. Vectorised over all arguments.
    """
    r_e, eta, tau = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (r_e, eta, tau)))
    v_p, v_e, chi = model.v_p, model.v_eff, model.chi
    t1 = chi * eta
    t2 = (1.0 - chi) * eta
    tau1 = np.minimum(tau, t1)
    # prey displacement: ∫ v_e τ/t1 = v_e τ²/(2 t1) on phase 1 (0 if t1 == 0)
    x1 = np.where(t1 > 0, v_e * tau1**2 / (2.0 * np.where(t1 > 0, t1, 1.0)), 0.0)
    tau2 = np.clip(tau - t1, 0.0, t2)
    x2 = np.where(t2 > 0, v_e * (tau2 - tau2**2 / (2.0 * np.where(t2 > 0, t2, 1.0))), 0.0)
    return r_e - v_p * tau + x1 + x2


def min_range_kinematic(model: ZebrafishModel, r_e, eta):
    """min_{0≤τ≤η} r(τ) from the kinematics (candidates: τ = 0, the phase-1
    stationary point when it lies in phase 1, the phase junction, τ = η).

    Independent of the κ formula: it evaluates :func:`range_after_detection`.
    """
    r_e, eta = np.broadcast_arrays(np.asarray(r_e, float), np.asarray(eta, float))
    cands = [
        r_e,
        range_after_detection(model, r_e, eta, model.chi * eta),
        range_after_detection(model, r_e, eta, eta),
    ]
    if model.v_eff > 0:
        t_star = model.v_p * model.chi * eta / model.v_eff
        inside = t_star <= model.chi * eta
        cands.append(np.where(inside, range_after_detection(model, r_e, eta, t_star), np.inf))
    return np.minimum.reduce(cands)


@dataclass(frozen=True)
class MonteCarloPCoA(Result):
    """Monte Carlo estimate of P_CoA with its convergence curve (Fig. 3.9).

    Attributes
    ----------
    p, stderr : float
        Capture fraction and its binomial standard error √(p(1−p)/n).
    n : int
    curve_n, curve_p, curve_se : numpy.ndarray
        Running estimate after curve_n[i] trials, with its standard error.
    """

    p: float
    stderr: float
    n: int
    curve_n: np.ndarray = data_field(repr=False)
    curve_p: np.ndarray = data_field(repr=False)
    curve_se: np.ndarray = data_field(repr=False)


def sample_captures(model: ZebrafishModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """Simulate ``n`` independent approaches; True where the prey is captured."""
    s = model.s.sample(rng, n)
    l = model.l.sample(rng, n)
    eta = model.eta.sample(rng, n)
    strike = min_range_kinematic(model, l, eta) <= s
    return strike & (rng.random(n) < model.strike(s))


def monte_carlo_p_capture(
    model: ZebrafishModel,
    n: int,
    rng: np.random.Generator,
    *,
    chunk: int = 1_000_000,
    curve_points: int = 60,
) -> MonteCarloPCoA:
    """Vectorised Monte Carlo of P_CoA over ``n`` simulated approaches.

    Parameters
    ----------
    model : ZebrafishModel
    n : int
        Number of approaches (≥ 1e6 for the published check, Fig. 3.9).
    rng : numpy.random.Generator
    chunk : int
        Approaches simulated per vectorised batch.
    curve_points : int
        Log-spaced checkpoints of the running estimate.
    """
    check_int("n_monte_carlo", n, minimum=10, what="number of Monte Carlo approaches")
    check_int("chunk", chunk, minimum=1)
    check_int("curve_points", curve_points, minimum=2)
    marks = np.unique(np.geomspace(10, n, curve_points).astype(np.int64))
    counts = np.empty(marks.size)
    total, done = 0, 0
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        c = sample_captures(model, m, rng)
        csum = np.cumsum(c) + total
        sel = (marks > done) & (marks <= done + m)
        counts[sel] = csum[marks[sel] - done - 1]
        total = int(csum[-1])
        done += m
    p = total / n
    cp = counts / marks
    return MonteCarloPCoA(
        p, float(np.sqrt(p * (1 - p) / n)), n, marks, cp, np.sqrt(cp * (1 - cp) / marks)
    )


# --------------------------------------------------------------------------
# repeated approaches (Eq. 3.12)
# --------------------------------------------------------------------------


def survival_analytic(p_coa: float, n_max: int = 20) -> np.ndarray:
    """P_SnA(n) = (1 − P_CoA)^n for n = 1 … n_max, Eq. (3.12)."""
    check_range("p_capture", p_coa, 0.0, 1.0, what="probability of capture on approach")
    return (1.0 - p_coa) ** np.arange(1, n_max + 1)


@dataclass(frozen=True)
class SurvivalSimulation(Result):
    """Survival after repeated simulated approaches.

    Attributes
    ----------
    n : numpy.ndarray
        Approach numbers 1 … n_max.
    survival, stderr : numpy.ndarray
        Fraction of prey alive after n approaches and its standard error.
    n_prey : int
    carry_range : bool
        Whether each approach started from the range where the previous ended.
    """

    n: np.ndarray
    survival: np.ndarray
    stderr: np.ndarray
    n_prey: int
    carry_range: bool


def simulate_repeated_approaches(
    model: ZebrafishModel,
    n_prey: int,
    n_max: int,
    rng: np.random.Generator,
    *,
    carry_range: bool = False,
) -> SurvivalSimulation:
    """Simulate the hybrid system of Fig. 3.7 for ``n_max`` approaches per prey.

    On every approach s, l and η are redrawn. With ``carry_range=False``
    (the assumption behind Eq. 3.12) each approach starts when the range
    first falls to l. With ``carry_range=True`` the predator resumes from
    the range where the previous escape ended: if that is already inside the
    new sensing range the prey flees at once from there, so approaches are no
    longer independent (an extension beyond the text).
    """
    check_int("n_prey", n_prey, minimum=1)
    check_int("n_max", n_max, minimum=1)
    alive = np.ones(n_prey, bool)
    r_prev = np.full(n_prey, np.inf)
    surv = np.empty(n_max)
    for k in range(n_max):
        s = model.s.sample(rng, n_prey)
        l = model.l.sample(rng, n_prey)
        eta = model.eta.sample(rng, n_prey)
        r_e = np.minimum(l, r_prev) if carry_range else l
        struck = min_range_kinematic(model, r_e, eta) <= s
        caught = struck & (rng.random(n_prey) < model.strike(s))
        alive &= ~caught
        r_prev = range_after_detection(model, r_e, eta, eta)
        surv[k] = alive.mean()
    return SurvivalSimulation(
        np.arange(1, n_max + 1), surv, np.sqrt(surv * (1 - surv) / n_prey), n_prey, carry_range
    )


# --------------------------------------------------------------------------
# one prey through repeated approaches, in time (Fig. 3.8)
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class HybridTrajectory(Result):
    """A time history of the hybrid system of Fig. 3.7 for one prey.

    Attributes
    ----------
    t, r, prey_speed : numpy.ndarray
        Sample times (s), range (m) and prey speed along the line of sight (m/s).
    approach : numpy.ndarray
        Approach number a_n of each sample.
    escape_times : numpy.ndarray
        Times at which an escape begins (a_n increments).
    strikes : list of (float, float, bool)
        (time, range, success) of each strike.
    captured : bool
    """

    t: np.ndarray = data_field(repr=False)
    r: np.ndarray = data_field(repr=False)
    prey_speed: np.ndarray = data_field(repr=False)
    approach: np.ndarray = data_field(repr=False)
    escape_times: np.ndarray
    strikes: list
    captured: bool


def _prey_speed(model: ZebrafishModel, eta, tau):
    t1, t2 = model.chi * eta, (1.0 - model.chi) * eta
    rise = model.v_eff * tau / t1 if t1 > 0 else model.v_eff
    fall = model.v_eff * (1.0 - (tau - t1) / t2) if t2 > 0 else 0.0
    return np.where(tau <= t1, rise, np.where(tau <= eta, fall, 0.0))


def first_crossing(
    model: ZebrafishModel, r_e: float, eta: float, s: float, n_scan: int
) -> float | None:
    """First τ in [0, η] with r(τ) ≤ s (bracketed on a scan, refined by Brent).

    ``r_e`` is the range at detection, m; ``eta`` the pursuit duration, s;
    ``s`` the strike distance, m; ``n_scan`` the number of scan intervals.
    Returns ``None`` when the range stays above ``s``.
    """
    from scipy.optimize import brentq

    if r_e <= s:
        return 0.0
    tau = np.linspace(0.0, eta, n_scan + 1)
    # the local minimum of phase 1 is a candidate a coarse scan could step over
    if model.v_eff > 0:
        tau = np.union1d(tau, [min(model.v_p * model.chi * eta / model.v_eff, eta)])
    g = range_after_detection(model, r_e, eta, tau) - s
    idx = np.flatnonzero(g <= 0)
    if idx.size == 0:
        return None
    k = idx[0]
    return float(
        brentq(
            lambda x: float(range_after_detection(model, r_e, eta, x)) - s,
            tau[k - 1],
            tau[k],
            xtol=1e-15,
        )
    )


def simulate_hybrid_trajectory(
    model: ZebrafishModel,
    rng: np.random.Generator,
    *,
    r_start: float = 0.05,
    n_max: int = 20,
    dt: float = 1e-3,
    n_scan: int = 2000,
) -> HybridTrajectory:
    """Simulate one prey through up to ``n_max`` approaches (Figs. 3.7–3.8).

    Each approach redraws s, l, η. The predator closes at v_p from the
    current range; the prey stays frozen until r ≤ l, then escapes with the
    sawtooth profile; the predator strikes the first time r ≤ s (also while
    the prey is frozen, if s > l) and succeeds with probability C(s). After a
    failed strike or a completed escape the next approach starts from the
    range reached at the end of the escape. Between events the range is the
    closed-form piecewise quadratic (no time stepping); ``dt`` only sets the
    output sampling.

    Parameters
    ----------
    model : ZebrafishModel
    rng : numpy.random.Generator
    r_start : float
        Initial range in m (> 0).
    n_max : int
        Maximum number of approaches.
    dt : float
        Output sample spacing in s.
    n_scan : int
        Scan points per escape used to bracket the strike time before Brent's method.
    """
    check_positive("r_start", r_start, what="initial range in m")
    check_int("n_max", n_max, minimum=1)
    check_positive("dt", dt, what="output sample spacing in s")
    check_int("n_scan", n_scan, minimum=10)
    ts, rs, vs, ns, esc, strikes = [], [], [], [], [], []
    t0, r_a, captured = 0.0, float(r_start), False
    for n in range(1, n_max + 1):
        s, l, eta = (float(d.sample(rng, 1)[0]) for d in (model.s, model.l, model.eta))
        trigger = max(l, s)
        if r_a > trigger:  # frozen approach
            T = (r_a - trigger) / model.v_p
            tt = np.arange(0.0, T, dt)
            ts.append(t0 + tt)
            rs.append(r_a - model.v_p * tt)
            vs.append(np.zeros_like(tt))
            ns.append(np.full(tt.size, n))
            t0, r_a = t0 + T, trigger
        struck = False  # one strike per approach
        if s >= r_a and s > l:  # strike before detection
            ok = bool(rng.random() < model.strike(s))
            strikes.append((t0, r_a, ok))
            struck = True
            if ok:
                captured = True
                break
        esc.append(t0)  # escape from r_e = r_a
        r_e = r_a
        tau_s = None if struck else first_crossing(model, r_e, eta, s, n_scan)
        tt = np.arange(0.0, eta, dt)
        if tau_s is not None:
            ok = bool(rng.random() < model.strike(s))
            strikes.append((t0 + tau_s, float(range_after_detection(model, r_e, eta, tau_s)), ok))
            if ok:
                tt = tt[tt < tau_s]
                ts.append(t0 + tt)
                rs.append(range_after_detection(model, r_e, eta, tt))
                vs.append(_prey_speed(model, eta, tt))
                ns.append(np.full(tt.size, n))
                t0 += tau_s
                captured = True
                break
        ts.append(t0 + tt)
        rs.append(range_after_detection(model, r_e, eta, tt))
        vs.append(_prey_speed(model, eta, tt))
        ns.append(np.full(tt.size, n))
        t0, r_a = t0 + eta, float(range_after_detection(model, r_e, eta, eta))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)
    return HybridTrajectory(
        cat(ts), cat(rs), cat(vs), cat(ns).astype(int), np.array(esc), strikes, captured
    )
