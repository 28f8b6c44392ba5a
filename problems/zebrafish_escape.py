"""Zebrafish escape: probability of capture on approach and survival (Free 2019, §3.4).

* P_CoA by the reduced analytic quadrature E[C(s) F_L(s + κη)] (exact
  reduction of Eqs. 3.7–3.11, see :mod:`workbench.pam.zebrafish`), by the
  text's route Eqs. 3.9–3.11 (with |ad − bc|), and by a vectorised Monte
  Carlo of the exact piecewise kinematics (≥ 10⁶ approaches, Fig. 3.9);
* P_SnA(n), n = 1…20, by Eq. 3.12 and by simulating repeated approaches with
  s, l, η redrawn on every approach;
* the perturbation analysis of Fig. 3.10 (s, l, η, v_t, χ, escape angle θ).

Units: s and l are lognormal in metres (e^−4.98 m ≈ 6.9 mm) while the fit of
C(s) (ρ = −0.573, ρ0 = 5.20) takes s in millimetres: ``C_length_unit`` =
1e-3 m (docs/errata.md). Monte Carlo batches and the perturbation grid run
through the run's executor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache, partial

import numpy as np

from workbench.pam.densities import Lognormal
from workbench.pam.zebrafish import (
    StrikeSuccess,
    ZebrafishModel,
    ZebrafishQuadrature,
    min_range_kinematic,
    p_capture_analytic,
    p_capture_eq311,
    simulate_hybrid_trajectory,
    simulate_repeated_approaches,
    survival_analytic,
)
from workbench.params import (
    ParameterError,
    check_finite,
    check_increasing,
    check_int,
    check_positive,
    check_range,
    check_size,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Quick-mode sizes: Monte Carlo approaches, simulated prey.
QUICK_MC = 1_000_000
QUICK_PREY = 20_000

#: The five behavioural parameters compared for "sensing range matters most" (§3.4.4).
BEHAVIOURAL = ("s", "l", "eta", "v_t", "chi")

#: Work limits (1000x the published sizes): Monte Carlo approaches and simulated prey
#: run at ~10^6-10^7 per core-second, so the limits are hours, not years.
MAX_MONTE_CARLO = 2 * 10**9
MAX_PREY = 2 * 10**8
MAX_STRIKE_SAMPLES = 10**8
MAX_PERTURBATIONS = 1000
#: Upper estimates of the float64 arrays alive at once, per Monte Carlo approach of a batch
#: (draws, kinematics, masks), per simulated prey, per strike sample and per node of the
#: (s, ln eta) quadrature grid; with ``max_memory_bytes`` they bound every allocation.
BYTES_PER_APPROACH = 8 * 32
BYTES_PER_PREY = 8 * 16
BYTES_PER_STRIKE = 8 * 8
BYTES_PER_QUAD_NODE = 8 * 8
#: z_s half-window and refined panels of the s-rule (workbench.pam.zebrafish.ZebrafishQuadrature).
QUAD_Z_MAX, QUAD_SIGMOID_PANELS = 9.0, 32


@dataclass(frozen=True)
class ZebrafishParams:
    """Parameters of the zebrafish hybrid model (defaults: Table 3.2)."""

    mu_s: float = -4.980  #: mean of ln s, s strike distance in m (Table 3.2)
    sigma_s: float = 0.448  #: std of ln s (Table 3.2)
    mu_l: float = -4.546  #: mean of ln l, l sensing distance in m (Table 3.2)
    sigma_l: float = 0.587  #: std of ln l (Table 3.2)
    mu_eta: float = -1.369  #: mean of ln eta, eta escape duration in s (Table 3.2)
    sigma_eta: float = 0.552  #: std of ln eta (Table 3.2)
    v_p: float = 0.13  #: predator speed, m/s (Table 3.2)
    v_t: float = 0.4  #: maximum prey speed, m/s (Table 3.2)
    chi: float = 0.2  #: fraction of eta at which v_t is reached (Table 3.2)
    rho: float = -0.573  #: slope of C(s) per mm (Table 3.2)
    rho0: float = 5.20  #: midpoint of C(s), mm (Table 3.2)
    C_length_unit: float = 1e-3  #: metres per unit of the argument of C(s) (mm; errata)
    theta_escape: float = 2 * math.pi  #: escape angle, rad; 2*pi = straight away (§3.4.4.2)
    n_monte_carlo: int = 2_000_000  #: Monte Carlo approaches (>= 1e6, Fig. 3.9)
    seed: int = 20190311  #: seed of every random draw
    mc_batch: int = 250_000  #: approaches per Monte Carlo batch (one sweep item)
    n_approaches: int = 20  #: approaches for P_SnA(n), n = 1..n_approaches (Eq. 3.12)
    n_prey: int = 200_000  #: simulated prey for the repeated-approach check
    perturbation_fractions: tuple[float, ...] = tuple(np.round(np.linspace(-0.4, 0.4, 17), 3))
    #: relative changes of the parameter means for Fig. 3.10
    quad_panel_width: float = 0.5  #: coarse Gauss-Legendre panel width in (ln s - mu_s)/sigma_s
    quad_order: int = 8  #: Gauss-Legendre nodes per s-panel
    order_eta: int = 48  #: Gauss-Hermite nodes in ln eta
    n_strike_samples: int = 2000  #: synthetic (s, success) strikes for the C(s) refit check
    max_memory_bytes: float = 2e9  #: memory budget of the largest arrays of one process, bytes

    def __post_init__(self):
        for name, what in (
            ("mu_s", "mean of ln s (s in m), Table 3.2"),
            ("mu_l", "mean of ln l (l in m), Table 3.2"),
            ("mu_eta", "mean of ln eta (eta in s), Table 3.2"),
            ("rho", "slope of C(s), Table 3.2"),
            ("rho0", "midpoint of C(s), Table 3.2"),
            ("theta_escape", "escape angle in rad"),
        ):
            check_finite(name, getattr(self, name), what=what)
        for name, what in (
            ("sigma_s", "std of ln s, Table 3.2"),
            ("sigma_l", "std of ln l, Table 3.2"),
            ("sigma_eta", "std of ln eta, Table 3.2"),
            ("v_p", "predator speed in m/s, Table 3.2"),
            ("v_t", "maximum prey speed in m/s, Table 3.2"),
            ("C_length_unit", "metres per unit of the argument of C(s)"),
        ):
            check_positive(name, getattr(self, name), what=what)
        check_range("chi", self.chi, 0.0, 1.0, what="fraction of eta at which v_t is reached")
        check_int(
            "n_monte_carlo",
            self.n_monte_carlo,
            minimum=1000,
            maximum=MAX_MONTE_CARLO,
            what="number of Monte Carlo approaches",
        )
        check_int("seed", self.seed, minimum=0, what="random seed")
        check_int(
            "mc_batch",
            self.mc_batch,
            minimum=1000,
            maximum=MAX_MONTE_CARLO,
            what="approaches per batch",
        )
        check_int("n_approaches", self.n_approaches, minimum=1, maximum=1000)
        check_int("n_prey", self.n_prey, minimum=100, maximum=MAX_PREY, what="simulated prey")
        check_int(
            "n_strike_samples",
            self.n_strike_samples,
            minimum=50,
            maximum=MAX_STRIKE_SAMPLES,
            what="synthetic strikes for the C(s) refit",
        )
        check_positive("quad_panel_width", self.quad_panel_width, what="panel width in z_s")
        check_int("quad_order", self.quad_order, minimum=1, maximum=100)
        check_int("order_eta", self.order_eta, minimum=2, maximum=400)
        check_positive("max_memory_bytes", self.max_memory_bytes, what="the memory budget in bytes")
        fix = "lower it or raise max_memory_bytes"
        budget = dict(limit=self.max_memory_bytes, limit_name="max_memory_bytes", unit="B")
        check_size(
            "mc_batch",
            min(self.mc_batch, self.n_monte_carlo) * BYTES_PER_APPROACH,
            what=f"a Monte Carlo batch; {fix}",
            **budget,
        )
        check_size(
            "n_prey", self.n_prey * BYTES_PER_PREY, what=f"the simulated prey; {fix}", **budget
        )
        check_size(
            "n_strike_samples",
            self.n_strike_samples * BYTES_PER_STRIKE,
            what=f"the strike samples; {fix}",
            **budget,
        )
        s_nodes = (
            math.ceil(2 * QUAD_Z_MAX / self.quad_panel_width) + QUAD_SIGMOID_PANELS
        ) * self.quad_order
        check_size(
            "quad_panel_width",
            s_nodes * self.order_eta * BYTES_PER_QUAD_NODE,
            what=f"the (s, ln eta) quadrature grid of {s_nodes} x {self.order_eta} "
            f"nodes; widen the panels or raise max_memory_bytes",
            **budget,
        )
        fr = self.perturbation_fractions
        if not 3 <= len(fr) <= MAX_PERTURBATIONS:
            raise ParameterError(
                "perturbation_fractions",
                f"perturbation_fractions needs 3 to {MAX_PERTURBATIONS} values (got {len(fr)})",
                fr,
            )
        check_increasing("perturbation_fractions", fr)
        if not (fr[0] > -1.0 and fr[0] < 0.0 < fr[-1]):
            raise ParameterError(
                "perturbation_fractions",
                f"perturbation_fractions must lie in (-1, inf) and bracket 0 (got {list(fr)!r})",
                fr,
            )

    def model(self) -> ZebrafishModel:
        return _model(self)

    def quadrature(self) -> ZebrafishQuadrature:
        return ZebrafishQuadrature(
            panel_width=self.quad_panel_width, order=self.quad_order, order_eta=self.order_eta
        )


@lru_cache(maxsize=32)
def _model(p: ZebrafishParams) -> ZebrafishModel:
    return ZebrafishModel(
        Lognormal(p.mu_s, p.sigma_s, "s"),
        Lognormal(p.mu_l, p.sigma_l, "l"),
        Lognormal(p.mu_eta, p.sigma_eta, "eta"),
        p.v_p,
        p.v_t,
        p.chi,
        StrikeSuccess(p.rho, p.rho0, p.C_length_unit),
        p.theta_escape,
    )


def perturbed_model(model: ZebrafishModel, name: str, fraction: float) -> ZebrafishModel:
    """The model with the mean of ``name`` changed by ``fraction`` (Fig. 3.10).

    Lognormal means are shifted through μ (§3.2 step 5); v_t and χ are scaled;
    the escape angle θ is changed by ``fraction`` of its nominal 2π.
    """
    f = 1.0 + fraction
    if name in ("s", "l", "eta"):
        return replace(model, **{name: getattr(model, name).shifted_mean(f)})
    if name in ("v_t", "chi"):
        return replace(model, **{name: getattr(model, name) * f})
    if name == "theta":
        return replace(model, escape_angle=2 * np.pi * f)
    raise ParameterError(
        "name", f"unknown perturbed parameter {name!r}; one of s, l, eta, v_t, chi, theta", name
    )


# ------------------------------------------------------------------ sweep workers
def mc_batch_worker(item, *, params: ZebrafishParams) -> np.ndarray:
    """Captures of one Monte Carlo batch, bit-packed (picklable sweep worker)."""
    from workbench.pam.zebrafish import sample_captures

    n, seed_seq = item
    return np.packbits(sample_captures(params.model(), n, np.random.default_rng(seed_seq)))


def perturbation_worker(item, *, params: ZebrafishParams) -> float:
    """P_SnA(1) = 1 − P_CoA for one (parameter, fraction) (picklable sweep worker)."""
    name, fraction = item
    if name == "chi" and params.chi * (1.0 + fraction) > 1.0:
        return math.nan  # chi > 1 lies outside the model (Fig. 3.6): not evaluated
    m = perturbed_model(params.model(), name, fraction)
    return 1.0 - p_capture_analytic(m, params.quadrature())


def monte_carlo(params: ZebrafishParams, n: int, ctx: RunContext):
    """Monte Carlo P_CoA over ``n`` approaches in batches on the run's executor.

    Returns (p, stderr, curve_n, curve_p, curve_se); the result does not
    depend on the executor (one spawned seed per batch).
    """
    sizes = [params.mc_batch] * (n // params.mc_batch)
    if n % params.mc_batch:
        sizes.append(n % params.mc_batch)
    seeds = np.random.SeedSequence(params.seed).spawn(len(sizes))
    packed = ctx.sweep(
        partial(mc_batch_worker, params=params),
        list(zip(sizes, seeds)),
        desc="zebrafish Monte Carlo",
    )
    caps = np.concatenate([np.unpackbits(b, count=s).astype(bool) for b, s in zip(packed, sizes)])
    p = float(caps.mean())
    marks = np.unique(np.geomspace(10, n, 80).astype(np.int64))
    cp_ = np.cumsum(caps)[marks - 1] / marks
    return p, math.sqrt(p * (1 - p) / n), marks, cp_, np.sqrt(cp_ * (1 - cp_) / marks)


def _reverses(fr, surv) -> bool:
    """Interior minimum with survival rising on both sides (the 'trend reversal')."""
    i = int(np.argmin(surv))
    return 0 < i < len(surv) - 1 and surv[0] > surv[i] and surv[-1] > surv[i]


def solve(params: ZebrafishParams, ctx: RunContext) -> ProblemResult:
    model = params.model()
    quad = params.quadrature()
    p = p_capture_analytic(model, quad)
    p_ref = p_capture_analytic(model, quad.refined(4))
    eq311 = p_capture_eq311(model)
    n_mc = min(params.n_monte_carlo, QUICK_MC) if ctx.quick else params.n_monte_carlo
    p_mc, se, curve_n, curve_p, curve_se = monte_carlo(params, n_mc, ctx)

    n_prey = min(params.n_prey, QUICK_PREY) if ctx.quick else params.n_prey
    rng = np.random.default_rng(np.random.SeedSequence([params.seed, 1]))
    surv_eq = survival_analytic(p, params.n_approaches)
    sim = simulate_repeated_approaches(model, n_prey, params.n_approaches, rng)
    sim_carry = simulate_repeated_approaches(
        model, n_prey, params.n_approaches, rng, carry_range=True
    )

    fr = np.asarray(params.perturbation_fractions, float)
    names = BEHAVIOURAL + ("theta",)
    items = [(n, float(f)) for n in names for f in fr]
    vals = ctx.sweep(
        partial(perturbation_worker, params=params),
        items,
        desc="Fig. 3.10 perturbation",
        chunksize=16,
    )
    surv = {n: np.array(vals[i * fr.size : (i + 1) * fr.size]) for i, n in enumerate(names)}
    i0 = int(np.argmin(np.abs(fr)))
    spread = {n: float(np.nanmax(np.abs(surv[n] - surv[n][i0]))) for n in names}
    most = max(BEHAVIOURAL, key=lambda n: spread[n])
    sensing_most = most == "l" and float(surv["l"][0]) == min(
        float(surv[n][0]) for n in BEHAVIOURAL
    )
    reverses = _reverses(fr, surv["s"])

    rng_chk = np.random.default_rng(np.random.SeedSequence([params.seed, 2]))
    l_chk, eta_chk = model.l.sample(rng_chk, 1000), model.eta.sample(rng_chk, 1000)
    r_kin = float(np.mean(min_range_kinematic(model, l_chk, eta_chk)))
    r_formula = float(np.mean(l_chk - model.kappa * eta_chk))

    values = {
        "p_capture_analytic": p,
        "p_capture_monte_carlo": p_mc,
        "p_capture_mc_stderr": se,
        "p_capture_eq311": eq311.value if np.isfinite(eq311.value) else None,
        "p_capture_reference_quadrature": p_ref,
        "eq311_determinant": eq311.det,
        "kappa_closing": model.kappa,
        "v_eff": model.v_eff,
        "n_monte_carlo": n_mc,
        "survival": surv_eq.tolist(),  # P_SnA(n), n = 1..n_approaches, Eq. 3.12
        "survival_simulated": {
            "n": list(range(1, params.n_approaches + 1)),
            "survival": sim.survival.tolist(),
            "stderr": sim.stderr.tolist(),
            "carry_range": sim_carry.survival.tolist(),
            "n_prey": n_prey,
        },
        "perturbation": {
            "fractions": fr.tolist(),
            "survival_one_approach": {n: surv[n].tolist() for n in names},
            "max_abs_change": spread,
            "most_important_behavioural": most,
        },
        "sensing_range_most_important": sensing_most,
        "strike_distance_trend_reverses": reverses,
        "strike_distance_minimum_fraction": float(fr[int(np.argmin(surv["s"]))]),
    }
    p_n = float(surv_eq[-1])
    se_sim = math.sqrt(max(p_n * (1 - p_n), 0.0) / n_prey) + 1.0 / (4 * n_prey)
    comparisons = [
        Comparison(
            "P_CoA",
            {"analytic (reduced Eq. 3.11)": p, "Monte Carlo": p_mc},
            published="p_capture",
            note="0.07 is printed to two decimals; ours 0.0651 rounds to 0.07",
        ),
        Comparison(
            "P_CoA analytic vs Monte Carlo",
            {"analytic": p, "Monte Carlo": p_mc},
            reference="analytic",
            atol=4 * math.sqrt(max(p * (1 - p), 0.0) / n_mc) + 1.0 / n_mc,
            note=f"4 binomial standard errors at the analytic p ({n_mc} approaches)",
        ),
        Comparison(
            "P_CoA quadrature convergence",
            {"chosen rule": p, "4x refined rule": p_ref},
            reference="4x refined rule",
            atol=1e-8,
        ),
        Comparison(
            "P_SnA(n_max) simulated vs Eq. 3.12",
            {"Eq. 3.12": float(surv_eq[-1]), "simulated": float(sim.survival[-1])},
            reference="Eq. 3.12",
            atol=4 * se_sim,
            note=f"4 standard errors of {n_prey} simulated prey",
        ),
        Comparison(
            "mean r_min: piecewise kinematics vs l - kappa*eta",
            {"kinematics": r_kin, "l - kappa*eta": r_formula},
            reference="kinematics",
            atol=1e-14,
            unit="m",
            note="1000 sampled (l, eta); exact to rounding",
        ),
        Comparison(
            "Sensing range matters most to survival",
            {"perturbation": sensing_most},
            published="sensing_range_most_important",
        ),
        Comparison(
            "Strike distance reverses its trend",
            {"perturbation": reverses},
            published="strike_distance_reverses",
        ),
    ]
    values["eq311_message"] = eq311.message
    if eq311.applicable and np.isfinite(eq311.value):
        comparisons.insert(
            2,
            Comparison(
                "P_CoA: Eqs. 3.9-3.11 route vs reduced",
                {"reduced": p, "Eqs. 3.9-3.11": eq311.value},
                reference="reduced",
                atol=1e-8,
                note="adaptive inner integrals, rel. tol. 1e-10",
            ),
        )
    # C(s) from (distance, success) samples by convex logistic regression (§3.4.2)
    from workbench.pam.strike import fit_strike_success

    rng_c = np.random.default_rng(np.random.SeedSequence([params.seed, 4]))
    s_mm = model.s.sample(rng_c, params.n_strike_samples) / params.C_length_unit
    hits = rng_c.random(s_mm.size) < model.strike(s_mm * params.C_length_unit)
    cfit = fit_strike_success(s_mm, hits)
    values["strike_fit"] = {
        "rho": cfit.rho,
        "rho0": cfit.rho0,
        "rho_se": cfit.rho_se,
        "rho0_se": cfit.rho0_se,
        "status": cfit.status,
        "n": params.n_strike_samples,
    }
    if cfit.success:
        comparisons += [
            Comparison(
                "C(s) slope refit from synthetic strikes (cvxpy)",
                {"Table 3.2": params.rho, "logistic regression": cfit.rho},
                reference="Table 3.2",
                atol=4 * cfit.rho_se,
                unit="1/mm",
                note="4 asymptotic standard errors (Fisher information)",
            ),
            Comparison(
                "C(s) midpoint refit from synthetic strikes (cvxpy)",
                {"Table 3.2": params.rho0, "logistic regression": cfit.rho0},
                reference="Table 3.2",
                atol=4 * cfit.rho0_se,
                unit="mm",
                note="4 asymptotic standard errors (delta method)",
            ),
        ]
    traj = simulate_hybrid_trajectory(
        model,
        np.random.default_rng(np.random.SeedSequence([params.seed, 3])),
        n_max=params.n_approaches,
    )
    values["sample_trajectory"] = {
        "captured": traj.captured,
        "escapes": int(traj.escape_times.size),
        "strikes": [list(x) for x in traj.strikes],
    }
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data={
            "trajectory": traj,
            "curve": (curve_n, curve_p, curve_se, p),
            "survival": (sim, sim_carry, surv_eq),
            "perturbation": (fr, surv),
        },
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import pam_plots

    d = result.data
    return {
        "fig3_9_convergence": pam_plots.mc_convergence(*d["curve"]),
        "fig3_10_perturbation": pam_plots.zebrafish_perturbation(*d["perturbation"]),
        "eq3_12_survival": pam_plots.survival(*d["survival"]),
        "fig3_8_trajectory": pam_plots.hybrid_trajectory(d["trajectory"]),
    }


PROBLEM = Problem(
    name="zebrafish-escape",
    summary="Probability of capture on approach and survival of escaping zebrafish larvae",
    section="§3.4 (Eqs. 3.7-3.12, Figs. 3.9-3.10, Table 3.2)",
    Params=ZebrafishParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "n_monte_carlo",
        "seed",
        "mc_batch",
        "n_approaches",
        "n_prey",
        "max_memory_bytes",
        "perturbation_fractions",
        "quad_panel_width",
        "quad_order",
        "order_eta",
        "n_strike_samples",
    ),
)
