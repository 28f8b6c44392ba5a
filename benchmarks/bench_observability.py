"""Observability benchmarks (issue 6): exact vs empirical gramians, the Fig. 5.5 map.

Rows, each measured side by side in one run:

* ``LTI gramian`` — our exact gramian (forward sensitivities + Gauss–Legendre,
  Function built once) against a first-order empirical gramian of the kind a
  widely used toolbox computes (2n scipy ``solve_ivp`` simulations sampled on
  a uniform grid, left Riemann sum).  Absolute goal: relative error ≤ 1e-8 in
  under 5 ms; both errors are reported against Van Loan's analytic gramian.
* foil rows: exact vs 2n-simulation empirical at equal accuracy, and the
  100×100 short-term map (Fig. 5.5).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.harness import BenchRow, best_time
from workbench.observability import GramianEvaluator, gauss_legendre_rule, lti_gramian_van_loan

#: LTI test system: seeded random stable 4-state, 2-output system on τ = 2 s.
LTI_SEED, LTI_N, LTI_P, LTI_TAU = 2019, 4, 2, 2.0
#: Baseline's uniform sampling step [s] and perturbation.
BASELINE_DT, BASELINE_EPS = 1e-3, 1e-3


def lti_system(seed=LTI_SEED, n=LTI_N, p=LTI_P):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    A = M - (np.max(np.linalg.eigvals(M).real) + 0.5) * np.eye(n)
    return A, rng.normal(size=(p, n))


def first_order_empirical_gramian(A, C, tau, dt=BASELINE_DT, eps=BASELINE_EPS):
    """Baseline: 2n simulations on a uniform grid, Σ dt (ΔY)ᵀ(ΔY) / 4ε² (left sum)."""
    n = A.shape[0]
    t = np.arange(0.0, tau, dt)
    dY = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        ys = [C @ solve_ivp(lambda _t, x: A @ x, (0.0, tau), s * e, t_eval=t,
                            rtol=1e-8, atol=1e-10).y for s in (1.0, -1.0)]
        dY.append(ys[0] - ys[1])
    dY = np.array(dY)                                  # (n, p, T)
    return np.einsum("ipt,jpt->ij", dY, dY) * dt / (4 * eps ** 2)


def lti_rows(quick: bool) -> list[BenchRow]:
    A, C = lti_system()
    ref = lti_gramian_van_loan(A, C, LTI_TAU)
    x = ca.SX.sym("x", LTI_N)
    f = ca.Function("f", [x], [ca.DM(A) @ x], ["x"], ["xdot"])
    h = ca.Function("h", [x], [ca.DM(C) @ x], ["x"], ["y"])
    ev = GramianEvaluator(f, h, gauss_legendre_rule(LTI_TAU, 1, order=16, panels=2))
    x0 = np.zeros(LTI_N)
    err = np.linalg.norm(ev.exact(x0) - ref) / np.linalg.norm(ref)
    err_b = np.linalg.norm(first_order_empirical_gramian(A, C, LTI_TAU) - ref) / np.linalg.norm(ref)
    repeat = 3 if quick else 10
    t_ours = best_time(lambda: ev.exact(x0), repeat=repeat, number=5)
    t_base = best_time(lambda: first_order_empirical_gramian(A, C, LTI_TAU), repeat=2 if quick else 3)
    ok = err <= 1e-8 and t_ours < 5e-3
    return [BenchRow(
        name=f"LTI gramian n={LTI_N}, tau={LTI_TAU:g} s",
        ours_label="exact (variational eqs, CVODES + GL16x2)", ours_s=t_ours,
        baseline_label=f"1st-order empirical (solve_ivp, dt={BASELINE_DT:g})", baseline_s=t_base,
        note=(f"rel. err ours {err:.1e}, baseline {err_b:.1e}; absolute goal <=1e-8 in <5 ms: "
              f"{'met' if ok else 'NOT met'}"))]


def foil_gramian_row(quick: bool) -> BenchRow:
    """Exact (variational) vs empirical (2n simulations) gramian along Eq. 5.29, 20 Hz loop."""
    from workbench.models.foil import (TRACKABLE_DAMPING, FoilDynamicsParams,
                                       optimal_observability_reference)
    from workbench.observability import GramianEvaluator, sampled_rule
    from workbench.observability.foil_setup import (FoilObservabilitySetup,
                                                    closest_trailing_edge_approach,
                                                    long_term_evaluator, long_term_gramian)

    setup = FoilObservabilitySetup()
    dyn = FoilDynamicsParams(b=TRACKABLE_DAMPING)
    run = long_term_gramian(setup, dyn, optimal_observability_reference(setup.model().h))["closed_loop"]
    ev = long_term_evaluator(setup, dyn, setup.period)
    x0 = [run.phi[0], run.y_v[0], run.y_dot[0], setup.gamma]
    u = run.alpha[:ev.rule.n_intervals, None]
    kw = dict(state_scale=[1.0, 0.1, 0.01, 0.05], output_scale=setup.output_scale(ev.n_outputs))
    blk = np.ix_([0, 1, 3], [0, 1, 3])
    f, h = ev_functions(setup, dyn)
    ref_ev = GramianEvaluator(f, h, sampled_rule(setup.period, 20.0, ev.rule.n_intervals),
                              abstol=1e-13, reltol=1e-13)
    W_ref = ref_ev.exact(x0, u, **kw)[blk]
    fast = GramianEvaluator(f, h, ev.rule, abstol=1e-10, reltol=1e-10)
    # eps D_y at 2 % of the vortex's closest approach to the trailing edge (errata E5.4-4)
    eps = 0.02 * closest_trailing_edge_approach(setup, run) / 0.1
    err_ex = np.linalg.norm(fast.exact(x0, u, **kw)[blk] - W_ref) / np.linalg.norm(W_ref)
    err_em = np.linalg.norm(ev.empirical(x0, u, eps=eps, **kw)[blk] - W_ref) / np.linalg.norm(W_ref)
    rep = 2 if quick else 5
    t_ex = best_time(lambda: fast.exact(x0, u, **kw), repeat=rep)
    t_em = best_time(lambda: ev.empirical(x0, u, eps=eps, **kw), repeat=rep)
    return BenchRow(name="foil gramian along Eq. 5.29 (80 holds, n=4)",
                    ours_label="exact, variational eqs (tol 1e-10)", ours_s=t_ex,
                    baseline_label=f"empirical 2n sims (eps={eps:.2g}, tol 1e-10)", baseline_s=t_em,
                    note=f"rel. err vs tol-1e-13 exact: ours {err_ex:.1e}, empirical {err_em:.1e}")


def ev_functions(setup, dyn):
    """The plant and the (φ, y_v, γ) pressure output of the long-term evaluator."""
    import casadi as ca

    from workbench.models.foil import dynamics_function

    H = setup.model().measurement_function()
    x = ca.SX.sym("x", 4)
    a = ca.SX.sym("alpha", 1)
    h = ca.Function("h", [x, a], [H(x=ca.vertcat(x[0], x[1], x[3]), alpha=a)["dp"]], ["x", "alpha"], ["dp"])
    return dynamics_function(dyn), h


def short_term_map_row(quick: bool) -> BenchRow:
    """Fig. 5.5 at 100 x 100: exact gramians (one built evaluator) vs per-point empirical."""
    from workbench.observability.foil_setup import (FoilObservabilitySetup, short_term_evaluator,
                                                    short_term_nu_rows)
    from workbench.observability import observability_indices

    setup = FoilObservabilitySetup()
    n = 30 if quick else 100
    phis = np.linspace(-np.pi, np.pi, n, endpoint=False)
    y_v = np.linspace(-0.25, 0.08, n)
    short_term_nu_rows(setup, 0.0, y_v[:2])        # build outside the timing
    t0 = time.perf_counter()
    for p in phis:
        short_term_nu_rows(setup, p, y_v)
    t_ours = (time.perf_counter() - t0)
    ev = short_term_evaluator(setup, 0.1)
    S = setup.output_scale(ev.n_outputs)
    sub = 3
    t0 = time.perf_counter()
    for p in phis[:sub]:
        for y in y_v:
            W = ev.empirical([p, y, setup.gamma], [0.0], eps=1e-4, state_scale=setup.state_scale,
                             output_scale=S)
            observability_indices(W)
    t_base = (time.perf_counter() - t0) * n / sub
    return BenchRow(name=f"Fig. 5.5 short-term map {n}x{n} (serial, one core)",
                    ours_label="exact gramian per point", ours_s=t_ours,
                    baseline_label=f"empirical 2n sims per point ({sub} rows timed, scaled)",
                    baseline_s=t_base, note="both from one built evaluator; sweeps run it per row")


def run(quick: bool) -> list[BenchRow]:
    """All observability benchmark rows."""
    return lti_rows(quick) + [foil_gramian_row(quick), short_term_map_row(quick)]
