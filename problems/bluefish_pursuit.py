"""Bluefish pursuit: time to capture under deviated pure pursuit (Free 2019, §3.3).

* Eq. (3.4) at the mean parameters (deterministic) and its probabilistic
  counterpart. Under Table 3.1 the prey is faster with probability ≈ 0.245
  (no capture, t_c = ∞) and, even given capture, t_c ~ 1/(v_p − v_t) has an
  infinite mean, so Eq. (3.5) does not exist; we report P(capture),
  E[T_c | capture, T_c ≤ t_max] and the median of T_c, each by quadrature and
  by Monte Carlo (batches through the run's executor).
* Fig. 3.5a: deterministic vs probabilistic perturbation of v_p, v_t, δ.
* Fig. 3.5b: the mean pursuit angle swept over (−π/2, π/2), the time-optimal
  mean angle by CasADi/IPOPT with exact derivatives of the quadrature, and
  the deterministic optimum against the closed-form intercept angle.
* The fitting pipeline of §3.3.1–3.3.2 on synthetic trials drawn from
  Table 3.1: δ* per trial by IPOPT against Eq. (3.1), then the von Mises fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache, partial

import numpy as np

from workbench.pam.bluefish import (
    BluefishModel,
    CaptureQuadrature,
    capture_statistics,
    intercept_angle,
    sample_time_to_capture,
    summarize_capture_times,
    tc_median,
    time_to_capture,
)
from workbench.pam.densities import (
    BivariateLognormal,
    VonMises,
    fit_bivariate_lognormal,
    fit_von_mises,
)
from workbench.pam.pursuit_angle import (
    optimal_mean_pursuit_angle,
    optimal_pursuit_angle_deterministic,
)
from workbench.pam.quadrature import CompositeRule
from workbench.params import (
    ParameterError,
    check_finite,
    check_increasing,
    check_int,
    check_nonnegative,
    check_positive,
    check_size,
    check_spd,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

QUICK_MC = 400_000
QUICK_TRIALS = 8

#: Work limits (1000x the published sizes): engagements, swept mean angles, fitted trials
#: (one IPOPT solve each) and perturbation fractions.
MAX_MONTE_CARLO = 2 * 10**9
MAX_DELTA_SWEEP = 10**4
MAX_TRIALS = 10**5
MAX_PERTURBATIONS = 1000
MAX_PANELS = 10**4
#: Upper estimates of the float64 arrays alive at once per Monte Carlo engagement of a batch
#: and per node of the (w, delta) capture quadrature; with ``max_memory_bytes`` they bound
#: every allocation.
BYTES_PER_ENGAGEMENT = 8 * 24
BYTES_PER_QUAD_NODE = 8 * 16


@dataclass(frozen=True)
class BluefishParams:
    """Parameters of the bluefish DPP model (defaults: Table 3.1)."""

    mu_delta: float = 0.0720  #: mean pursuit angle, rad (Table 3.1)
    kappa_delta: float = 73.8049  #: von Mises concentration (Table 3.1)
    mu_v: tuple[float, ...] = (
        0.1565,
        -0.5286,
    )  #: mean of (ln v_p, ln v_t), speeds in m/s (Table 3.1)
    Sigma_v: tuple[tuple[float, ...], ...] = ((0.2849, 0.1070), (0.1070, 0.9147))
    #: covariance of (ln v_p, ln v_t) (Table 3.1)
    r0: float = 1.0  #: initial range, m (Table 3.1)
    theta0: float = math.pi / 2  #: initial prey bearing, rad (Table 3.1)
    t_max: float = 10.0  #: horizon of the truncated expectation, s (ours: errata ch3-4)
    n_monte_carlo: int = 2_000_000  #: Monte Carlo engagements
    seed: int = 20190304  #: seed of every random draw
    mc_batch: int = 500_000  #: engagements per Monte Carlo batch (one sweep item)
    perturbation_fractions: tuple[float, ...] = tuple(np.round(np.linspace(-0.2, 0.2, 9), 3))
    #: relative changes of E[V_p], E[V_t], mu_delta for Fig. 3.5a
    n_delta_sweep: int = 33  #: mean pursuit angles on [-80, 80] deg for Fig. 3.5b
    n_trials: int = 70  #: synthetic trials for the fitting pipeline (§3.1.1: 70)
    k_gain: float = 5.0  #: DPP gain k, 1/s (not published): synthetic trials, fixed in fits
    fit_gain: bool = False  #: also fit k per trial when fitting trials_csv
    trials_csv: str | None = (
        None  #: CSV of measured trials (docs/pam_csv_format.rst) to fit instead
    )
    trial_noise: float = 0.001  #: position noise of the synthetic trials, m
    w_panels: int = 24  #: Gauss-Legendre panels in ln(ln v_p - ln v_t)
    delta_panels: int = 16  #: Gauss-Legendre panels in delta - mu_delta
    quad_order: int = 8  #: nodes per panel
    max_memory_bytes: float = 2e9  #: memory budget of the largest arrays of one process, bytes

    def __post_init__(self):
        check_finite("mu_delta", self.mu_delta, what="mean pursuit angle in rad, Table 3.1")
        check_nonnegative(
            "kappa_delta", self.kappa_delta, what="von Mises concentration (0 = uniform), Table 3.1"
        )
        if len(self.mu_v) != 2:
            raise ParameterError(
                "mu_v",
                f"mu_v must have 2 entries (got {list(self.mu_v)!r}); "
                "mean of (ln v_p, ln v_t), Table 3.1",
                self.mu_v,
            )
        check_finite("mu_v", self.mu_v, what="mean of (ln v_p, ln v_t), Table 3.1")
        if len(self.Sigma_v) != 2 or any(len(row) != 2 for row in self.Sigma_v):
            raise ParameterError(
                "Sigma_v", f"Sigma_v must be 2x2 (got {self.Sigma_v!r}); Table 3.1", self.Sigma_v
            )
        check_spd("Sigma_v", self.Sigma_v, what="covariance of (ln v_p, ln v_t), Table 3.1")
        check_positive("r0", self.r0, what="initial range in m, Table 3.1")
        check_finite("theta0", self.theta0, what="initial prey bearing in rad, Table 3.1")
        check_positive("t_max", self.t_max, what="capture-time horizon in s")
        check_int("n_monte_carlo", self.n_monte_carlo, minimum=1000, maximum=MAX_MONTE_CARLO)
        check_int("seed", self.seed, minimum=0)
        check_int("mc_batch", self.mc_batch, minimum=1000, maximum=MAX_MONTE_CARLO)
        fr = self.perturbation_fractions
        if not 3 <= len(fr) <= MAX_PERTURBATIONS:
            raise ParameterError(
                "perturbation_fractions",
                f"perturbation_fractions needs 3 to {MAX_PERTURBATIONS} values (got {len(fr)})",
                fr,
            )
        check_increasing("perturbation_fractions", fr)
        if not (-1.0 < fr[0] < 0.0 < fr[-1]):
            raise ParameterError(
                "perturbation_fractions",
                f"perturbation_fractions must lie in (-1, inf) and bracket 0 (got {list(fr)!r})",
                fr,
            )
        check_int("n_delta_sweep", self.n_delta_sweep, minimum=3, maximum=MAX_DELTA_SWEEP)
        check_int("n_trials", self.n_trials, minimum=2, maximum=MAX_TRIALS)
        check_positive("k_gain", self.k_gain, what="DPP gain in 1/s, Eq. (3.1)")
        check_nonnegative("trial_noise", self.trial_noise, what="position noise in m")
        for name in ("w_panels", "delta_panels"):
            check_int(name, getattr(self, name), minimum=1, maximum=MAX_PANELS)
        check_int("quad_order", self.quad_order, minimum=2, maximum=64)
        check_positive("max_memory_bytes", self.max_memory_bytes, what="the memory budget in bytes")
        budget = dict(limit=self.max_memory_bytes, limit_name="max_memory_bytes", unit="B")
        check_size(
            "mc_batch",
            min(self.mc_batch, self.n_monte_carlo) * BYTES_PER_ENGAGEMENT,
            what="a Monte Carlo batch; lower it or raise max_memory_bytes",
            **budget,
        )
        nodes = self.w_panels * self.delta_panels * self.quad_order**2
        check_size(
            "w_panels x delta_panels",
            nodes * BYTES_PER_QUAD_NODE,
            what=f"the capture quadrature of {nodes} nodes; use fewer panels or raise "
            "max_memory_bytes",
            **budget,
        )
        if self.trials_csv is not None:  # an input file is read before any work
            from workbench.pam.trials import read_trials_csv

            if not self.trials_csv.strip():
                raise ParameterError(
                    "trials_csv",
                    "trials_csv must name a CSV file of measured "
                    f"trials (got {self.trials_csv!r}); leave it out (null) to "
                    "fit synthetic trials",
                    self.trials_csv,
                )

            read_trials_csv(self.trials_csv)

    def model(self) -> BluefishModel:
        return _model(self)

    def quadrature(self) -> CaptureQuadrature:
        return CaptureQuadrature(
            CompositeRule(self.w_panels, self.quad_order),
            CompositeRule(self.delta_panels, self.quad_order),
        )


@lru_cache(maxsize=32)
def _model(p: BluefishParams) -> BluefishModel:
    return BluefishModel(
        VonMises(p.mu_delta, p.kappa_delta), BivariateLognormal(p.mu_v, p.Sigma_v), p.r0, p.theta0
    )


def _perturbed(model: BluefishModel, name: str, fraction: float) -> BluefishModel:
    """Shift E[V_p] or E[V_t] by ``fraction`` through μ_v, or scale μ_δ (§3.2 step 5)."""
    if name == "delta":
        return model.with_mu_delta(model.delta.mu * (1.0 + fraction))
    i = {"v_p": 0, "v_t": 1}[name]
    mu = list(model.speeds.mu)
    mu[i] += math.log1p(fraction)
    return BluefishModel(
        model.delta, BivariateLognormal(tuple(mu), model.speeds.Sigma), model.r0, model.theta0
    )


# ------------------------------------------------------------------ sweep workers
def mc_batch_worker(item, *, params: BluefishParams) -> np.ndarray:
    """Capture times of one Monte Carlo batch (picklable sweep worker)."""
    n, seed_seq = item
    return sample_time_to_capture(params.model(), n, np.random.default_rng(seed_seq))


def perturbation_worker(item, *, params: BluefishParams) -> tuple[float, float]:
    """(truncated E[T_c], deterministic t_c) for one (name, fraction) or ('sweep', mu)."""
    name, x = item
    base = params.model()
    m = base.with_mu_delta(x) if name == "sweep" else _perturbed(base, name, x)
    st = capture_statistics(m, params.t_max, params.quadrature())
    vbar = m.speeds.mean()
    det = time_to_capture(m.r0, m.theta0, vbar[0], vbar[1], m.delta.mu)
    return st.expected, float(det)


def _fit_record(trial, fit) -> dict:
    from workbench.pam.trials import kinematics

    kin = kinematics(trial)
    return {
        "trial_id": trial.trial_id,
        "delta_star": fit.delta_star,
        "k": fit.k,
        "rms": fit.rms,
        "success": fit.success,
        "status": fit.status,
        "v_p": kin.v_p,
        "v_t": kin.v_t,
        "delta": kin.delta,
    }


def trial_fit_worker(item, *, params: BluefishParams) -> dict:
    """Draw one synthetic trial from Table 3.1 and fit δ* (picklable sweep worker)."""
    from workbench.pam.dpp_fit import DPPFitSettings, fit_dpp_trial
    from workbench.pam.trials import synthetic_trials

    m = params.model()
    trials, truth = synthetic_trials(
        1,
        delta=m.delta,
        speeds=m.speeds,
        k=params.k_gain,
        rng=np.random.default_rng(item),
        r0=m.r0,
        theta0=m.theta0,
        noise=params.trial_noise,
    )
    rec = _fit_record(trials[0], fit_dpp_trial(trials[0], DPPFitSettings(k=params.k_gain)))
    rec["true_delta_star"] = float(truth["delta_star"][0])
    return rec


def csv_trial_fit_worker(trial, *, params: BluefishParams) -> dict:
    """Fit δ* of Eq. (3.1) to one measured trial (picklable sweep worker)."""
    from workbench.pam.dpp_fit import DPPFitSettings, fit_dpp_trial

    return _fit_record(
        trial, fit_dpp_trial(trial, DPPFitSettings(k=params.k_gain, fit_gain=params.fit_gain))
    )


def fitted_densities(records: list[dict]) -> dict:
    """The densities of Table 3.1 from per-trial fits (§3.3.2).

    δ*: von Mises of the per-trial fits; δ(t): von Mises of the geometric
    angle at every sample; (v_p, v_t): bivariate lognormal of the pairs at
    every sample across all trials.
    """
    ok = [r for r in records if r["success"]]
    out = {"n_trials": len(records), "n_converged": len(ok)}
    if len(ok) >= 2:
        vm = fit_von_mises([r["delta_star"] for r in ok])
        out["delta_star"] = {"mu_delta": vm.mu, "kappa_delta": vm.kappa}
    geo = fit_von_mises(np.concatenate([r["delta"] for r in records]))
    out["delta_geometric"] = {"mu_delta": geo.mu, "kappa_delta": geo.kappa}
    sp = fit_bivariate_lognormal(
        np.concatenate([r["v_p"] for r in records]), np.concatenate([r["v_t"] for r in records])
    )
    out["speeds"] = {"mu_v": list(sp.mu), "Sigma_v": [list(row) for row in sp.Sigma]}
    out["fits"] = [
        {k: r[k] for k in ("trial_id", "delta_star", "k", "rms", "status")} for r in records
    ]
    return out


def _binomial_tol(p: float, n: int) -> float:
    """4 binomial standard errors at probability p, plus one count (p near 0 or 1)."""
    return 4.0 * math.sqrt(max(p * (1.0 - p), 0.0) / n) + 1.0 / n


def solve(params: BluefishParams, ctx: RunContext) -> ProblemResult:
    model, quad = params.model(), params.quadrature()
    st = capture_statistics(model, params.t_max, quad)
    st_ref = capture_statistics(model, params.t_max, quad.refined(4))
    med = tc_median(model, quad=quad)
    med_c = tc_median(model, given_capture=True, quad=quad)

    n_mc = min(params.n_monte_carlo, QUICK_MC) if ctx.quick else params.n_monte_carlo
    sizes = [params.mc_batch] * (n_mc // params.mc_batch) + (
        [n_mc % params.mc_batch] if n_mc % params.mc_batch else []
    )
    seeds = np.random.SeedSequence(params.seed).spawn(len(sizes))
    tcs = ctx.sweep(
        partial(mc_batch_worker, params=params),
        list(zip(sizes, seeds)),
        desc="bluefish Monte Carlo",
    )
    mc = summarize_capture_times(np.concatenate(tcs), params.t_max)

    vbar = model.speeds.mean()
    tc_det = float(time_to_capture(model.r0, model.theta0, vbar[0], vbar[1], model.delta.mu))
    feasible = vbar[0] > vbar[1]
    det_opt = (
        optimal_pursuit_angle_deterministic(model.r0, model.theta0, *vbar) if feasible else None
    )
    d_int = intercept_angle(vbar[0], vbar[1], model.theta0) if feasible else math.nan
    prob_opt = optimal_mean_pursuit_angle(model, params.t_max, quad)

    fr = np.asarray(params.perturbation_fractions, float)
    names = ("v_p", "v_t", "delta")
    mus = np.linspace(-math.radians(80), math.radians(80), params.n_delta_sweep)
    items = [(n, float(f)) for n in names for f in fr] + [("sweep", float(m)) for m in mus]
    out = ctx.sweep(
        partial(perturbation_worker, params=params),
        items,
        desc="Fig. 3.5 perturbation",
        chunksize=8,
    )
    k = fr.size
    prob = {n: [out[i * k + j][0] for j in range(k)] for i, n in enumerate(names)}
    det = {n: [out[i * k + j][1] for j in range(k)] for i, n in enumerate(names)}
    sweep_e = [o[0] for o in out[3 * k :]]
    sweep_d = [o[1] for o in out[3 * k :]]

    if params.trials_csv is not None:
        from workbench.pam.trials import read_trials_csv

        trials = read_trials_csv(params.trials_csv)  # InputFileError names line/column
        records = ctx.sweep(
            partial(csv_trial_fit_worker, params=params), trials, desc="delta* fits (Eq. 3.1)"
        )
    else:
        n_trials = min(params.n_trials, QUICK_TRIALS) if ctx.quick else params.n_trials
        trial_seeds = np.random.SeedSequence([params.seed, 7]).spawn(n_trials)
        records = ctx.sweep(
            partial(trial_fit_worker, params=params), trial_seeds, desc="delta* fits (Eq. 3.1)"
        )
    dens = fitted_densities(records)
    fits_ok = dens["n_converged"] == dens["n_trials"]
    fit_d = np.array([r["delta_star"] for r in records])
    true_d = np.array([r.get("true_delta_star", np.nan) for r in records])
    dens["source"] = params.trials_csv or "synthetic trials drawn from the parameters"

    values = {
        "p_capture_feasible": st.p_capture,
        "p_speed_feasible": st.p_speed,
        "p_capture_within_t_max": st.p_within,
        "t_max": params.t_max,
        "tc_deterministic": tc_det,
        "tc_expected_truncated": st.expected,
        "tc_expected_truncated_mc": mc.expected,
        "tc_expected_truncated_mc_stderr": mc.expected_se,
        "tc_expected_plain_exists": False,
        "tc_median": med,
        "tc_median_mc": mc.median,
        "tc_median_given_capture": med_c,
        "tc_median_given_capture_mc": mc.median_given_capture,
        "p_capture_mc": mc.p_capture,
        "n_monte_carlo": n_mc,
        "mean_speeds": vbar.tolist(),
        "optimal_pursuit_angle_deterministic": det_opt.x if det_opt else None,
        "intercept_angle_closed_form": d_int,
        "optimal_pursuit_angle_deterministic_status": det_opt.status
        if det_opt
        else "infeasible: E[V_p] <= E[V_t]",
        "optimal_mean_pursuit_angle": prob_opt.x,
        "optimal_mean_pursuit_angle_status": prob_opt.status,
        "optimal_mean_pursuit_angle_tc": prob_opt.fun,
        "optimal_mean_pursuit_angle_gradient": prob_opt.grad,
        "perturbation": {
            "fractions": fr.tolist(),
            "probabilistic": prob,
            "deterministic": det,
            "delta_sweep": {
                "mu_delta": mus.tolist(),
                "expected": sweep_e,
                "deterministic": sweep_d,
            },
        },
        "fitted_densities": dens,
    }
    intercept_ok = bool(det_opt is not None and det_opt.success and abs(det_opt.x - d_int) < 1e-6)
    comparisons = [
        Comparison(
            "mean predator speed E[V_p]",
            {"lognormal mean exp(mu+Sigma/2)": vbar[0]},
            published="mean_speed_predator",
            unit="m/s",
            note="the Table 3.1 parameters give 1.348 (errata)",
        ),
        Comparison(
            "mean prey speed E[V_t]",
            {"lognormal mean exp(mu+Sigma/2)": vbar[1]},
            published="mean_speed_prey",
            unit="m/s",
            note="the Table 3.1 parameters give 0.931 (errata)",
        ),
        Comparison(
            "nominal pursuit angle",
            {"mu_delta (Table 3.1)": math.degrees(model.delta.mu)},
            published="pursuit_angle_deg",
            unit="deg",
        ),
        Comparison(
            "time-optimal pursuit angle is the intercept angle",
            {"IPOPT vs arcsin(v_t sin(theta0)/v_p)": intercept_ok},
            published="optimal_angle_is_intercept",
        ),
        Comparison(
            "P(capture)",
            {"closed form": st.p_capture, "Monte Carlo": mc.p_capture},
            reference="closed form",
            atol=_binomial_tol(st.p_capture, mc.n),
            note="4 binomial SE at the analytic p, plus 1/n",
        ),
        Comparison(
            "P(capture, T_c <= t_max)",
            {"quadrature": st.p_within, "Monte Carlo": mc.p_within},
            reference="quadrature",
            atol=_binomial_tol(st.p_within, mc.n),
            note="4 binomial SE at the analytic p, plus 1/n",
        ),
        Comparison(
            "quadrature convergence of E[T_c | ...]",
            {"default": st.expected, "4x panels": st_ref.expected},
            reference="4x panels",
            rtol=1e-6,
            unit="s",
        ),
    ]
    if params.trials_csv is None and "delta_star" in dens:
        vm_se = 1.0 / math.sqrt(max(model.delta.kappa, 1e-12) * dens["n_trials"])
        comparisons.append(
            Comparison(
                "von Mises fit of fitted delta* (synthetic trials)",
                {"true mu_delta": model.delta.mu, "fitted": dens["delta_star"]["mu_delta"]},
                reference="true mu_delta",
                atol=4 * vm_se + 0.01,
                unit="rad",
                note="4 sampling SE 1/sqrt(kappa n) plus 0.01 rad fit bias allowance",
            )
        )
        # The max over trials grows with their number and is dominated by
        # errors-in-variables (speeds differentiated from noisy positions), not
        # by the position noise alone; what matters for Table 3.1 is that the
        # fit error does not masquerade as between-trial spread. With an RMS
        # fit error e the fitted von Mises spread is sqrt(1/kappa + e^2), so
        # e <= sigma_delta / 2 inflates it by at most 12 %.
        err = np.angle(np.exp(1j * (fit_d - true_d)))
        sigma_delta = 1.0 / math.sqrt(max(model.delta.kappa, 1e-12))
        comparisons.append(
            Comparison(
                "delta* recovered per synthetic trial (RMS error)",
                {"truth": 0.0, "IPOPT fit": float(np.sqrt(np.mean(err**2)))},
                reference="truth",
                atol=0.5 * sigma_delta,
                unit="rad",
                note=f"RMS fit error <= half the delta* spread 1/sqrt(kappa) = {sigma_delta:.3g} rad "
                f"(fitted spread inflated <= 12 %); max error {np.max(np.abs(err)):.3g} rad; "
                f"position noise {params.trial_noise} m",
            )
        )
    if mc.p_within * mc.n >= 100 and np.isfinite(st.expected):
        comparisons.append(
            Comparison(
                "E[T_c | capture, T_c <= t_max]",
                {"quadrature": st.expected, "Monte Carlo": mc.expected},
                reference="quadrature",
                atol=4 * mc.expected_se,
                unit="s",
                note="4 Monte Carlo standard errors",
            )
        )
    if math.isfinite(med):
        comparisons.append(
            Comparison(
                "median of T_c (T_c = inf without capture)",
                {"quadrature": med, "Monte Carlo": mc.median},
                reference="quadrature",
                rtol=0.01,
                unit="s",
                note="sample median of n draws: relative error ~ 1/sqrt(n) << 1%",
            )
        )
    else:
        comparisons.append(
            Comparison(
                "median of T_c is infinite (P(capture) <= 1/2)",
                {"closed form": True, "Monte Carlo": bool(math.isinf(mc.median))},
                reference="closed form",
            )
        )
    success = prob_opt.success and (det_opt is None or det_opt.success) and fits_ok
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        success=success,
        message="" if success else "an IPOPT solve failed (see statuses)",
        data={
            "fractions": fr,
            "prob": prob,
            "det": det,
            "sweep": (mus, sweep_e, sweep_d),
            "optimum": (prob_opt.x, prob_opt.fun),
            "intercept": (
                d_int,
                float(time_to_capture(model.r0, model.theta0, vbar[0], vbar[1], d_int))
                if feasible
                else math.nan,
            ),
            "fits": (true_d, fit_d),
        },
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import pam_plots

    d = result.data
    return {
        "fig3_5a_perturbation": pam_plots.bluefish_perturbation(
            d["fractions"], d["prob"], d["det"]
        ),
        "fig3_5b_pursuit_angle": pam_plots.pursuit_angle_sweep(
            *d["sweep"], d["optimum"], d["intercept"]
        ),
    }


PROBLEM = Problem(
    name="bluefish-pursuit",
    summary="Time to capture of bluefish under deviated pure pursuit, and the optimal pursuit angle",
    section="§3.3 (Eqs. 3.1-3.5, Table 3.1, Fig. 3.5)",
    Params=BluefishParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "n_monte_carlo",
        "seed",
        "mc_batch",
        "perturbation_fractions",
        "max_memory_bytes",
        "n_delta_sweep",
        "n_trials",
        "k_gain",
        "trial_noise",
        "w_panels",
        "delta_panels",
        "quad_order",
        "t_max",
        "fit_gain",
    ),
)
