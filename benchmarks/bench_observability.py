"""Observability benchmarks (issue 6): exact vs empirical gramians, the Fig. 5.5 map.

Rows, each measured side by side in one run:

* ``LTI gramian`` — our exact gramian (forward sensitivities + Gauss–Legendre,
  Function built once) against a first-order empirical gramian of the kind a
  widely used toolbox computes (2n scipy ``solve_ivp`` simulations sampled on
  a uniform grid, left Riemann sum).  Absolute goal: relative error ≤ 1e-8 in
  under 5 ms; both errors are reported against Van Loan's analytic gramian.
* foil rows: exact vs 2n-simulation empirical at equal accuracy along Eq. 5.29;
  the Fig. 5.5 short-term map as one batched evaluation against per-point
  empirical gramians (goal ≥ 10×); a 400×400 map in tiles on 2 processes
  (goal < 60 s, identical to serial); the Fig. 5.4 closed-loop gramians
  batched against CVODES per path; the controller's short-horizon
  objective + exact gradient (goal ≤ 5 ms) against central differences of
  CVODES gramians; and the whole ``observability-path`` solve against the
  pre-issue-15 formulation (``benchmarks/_baseline_observability_path.py``,
  goal ≥ 5×).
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
        ys = [
            C @ solve_ivp(lambda _t, x: A @ x, (0.0, tau), s * e, t_eval=t, rtol=1e-8, atol=1e-10).y
            for s in (1.0, -1.0)
        ]
        dY.append(ys[0] - ys[1])
    dY = np.array(dY)  # (n, p, T)
    return np.einsum("ipt,jpt->ij", dY, dY) * dt / (4 * eps**2)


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
    t_base = best_time(
        lambda: first_order_empirical_gramian(A, C, LTI_TAU), repeat=2 if quick else 3
    )
    ok = err <= 1e-8 and t_ours < 5e-3
    return [
        BenchRow(
            name=f"LTI gramian n={LTI_N}, tau={LTI_TAU:g} s",
            ours_label="exact (variational eqs, CVODES + GL16x2)",
            ours_s=t_ours,
            baseline_label=f"1st-order empirical (solve_ivp, dt={BASELINE_DT:g})",
            baseline_s=t_base,
            note=(
                f"rel. err ours {err:.1e}, baseline {err_b:.1e}; absolute goal <=1e-8 in <5 ms: "
                f"{'met' if ok else 'NOT met'}"
            ),
        )
    ]


def foil_gramian_row(quick: bool) -> BenchRow:
    """Exact (variational) vs empirical (2n simulations) gramian along Eq. 5.29, 20 Hz loop."""
    from workbench.models.foil import (
        TRACKABLE_DAMPING,
        FoilDynamicsParams,
        optimal_observability_reference,
    )
    from workbench.observability import GramianEvaluator, sampled_rule
    from workbench.observability.foil_setup import (
        FoilObservabilitySetup,
        closest_trailing_edge_approach,
        long_term_evaluator,
        long_term_gramian,
    )

    setup = FoilObservabilitySetup()
    dyn = FoilDynamicsParams(b=TRACKABLE_DAMPING)
    run = long_term_gramian(setup, dyn, optimal_observability_reference(setup.model().h))[
        "closed_loop"
    ]
    ev = long_term_evaluator(setup, dyn, setup.period)
    x0 = [run.phi[0], run.y_v[0], run.y_dot[0], setup.gamma]
    u = run.alpha[: ev.rule.n_intervals, None]
    kw = dict(state_scale=[1.0, 0.1, 0.01, 0.05], output_scale=setup.output_scale(ev.n_outputs))
    blk = np.ix_([0, 1, 3], [0, 1, 3])
    f, h = ev_functions(setup, dyn)
    ref_ev = GramianEvaluator(
        f, h, sampled_rule(setup.period, 20.0, ev.rule.n_intervals), abstol=1e-13, reltol=1e-13
    )
    W_ref = ref_ev.exact(x0, u, **kw)[blk]
    fast = GramianEvaluator(f, h, ev.rule, abstol=1e-10, reltol=1e-10)
    # eps D_y at 2 % of the vortex's closest approach to the trailing edge (errata E5.4-4)
    eps = 0.02 * closest_trailing_edge_approach(setup, run) / 0.1
    err_ex = np.linalg.norm(fast.exact(x0, u, **kw)[blk] - W_ref) / np.linalg.norm(W_ref)
    err_em = np.linalg.norm(ev.empirical(x0, u, eps=eps, **kw)[blk] - W_ref) / np.linalg.norm(W_ref)
    rep = 2 if quick else 5
    t_ex = best_time(lambda: fast.exact(x0, u, **kw), repeat=rep)
    t_em = best_time(lambda: ev.empirical(x0, u, eps=eps, **kw), repeat=rep)
    return BenchRow(
        name="foil gramian along Eq. 5.29 (80 holds, n=4)",
        ours_label="exact, variational eqs (tol 1e-10)",
        ours_s=t_ex,
        baseline_label=f"empirical 2n sims (eps={eps:.2g}, tol 1e-10)",
        baseline_s=t_em,
        note=f"rel. err vs tol-1e-13 exact: ours {err_ex:.1e}, empirical {err_em:.1e}",
    )


def ev_functions(setup, dyn):
    """The plant and the (φ, y_v, γ) pressure output of the long-term evaluator."""
    import casadi as ca

    from workbench.models.foil import dynamics_function

    H = setup.model().measurement_function()
    x = ca.SX.sym("x", 4)
    a = ca.SX.sym("alpha", 1)
    h = ca.Function(
        "h", [x, a], [H(x=ca.vertcat(x[0], x[1], x[3]), alpha=a)["dp"]], ["x", "alpha"], ["dp"]
    )
    return dynamics_function(dyn), h


def short_term_map_row(quick: bool) -> BenchRow:
    """Fig. 5.5: one batched evaluation of the whole grid vs per-point empirical gramians.

    Equal accuracy: both use the map's rule (Gauss–Legendre, 8 nodes on 0.1 s), so the
    batched exact gramian's error is the rule's alone while the empirical one adds its
    O(ε²) + O(tol/ε) remainder; both errors are measured against a 64-node rule.
    """
    from workbench.observability import observability_indices, unobservability_indices
    from workbench.observability.foil_setup import (
        FoilObservabilitySetup,
        short_term_evaluator,
        short_term_gramian,
        short_term_nu_map,
    )

    setup = FoilObservabilitySetup()
    n = 40 if quick else 100
    phis = np.linspace(-np.pi, np.pi, n, endpoint=False)
    y_v = np.linspace(-0.25, 0.08, n)
    short_term_nu_map(setup, phis[:1], y_v)  # build outside the timing
    t0 = time.perf_counter()
    short_term_nu_map(setup, phis, y_v)
    t_ours = time.perf_counter() - t0
    ev = short_term_evaluator(setup, 0.1)
    S = setup.output_scale(ev.n_outputs)
    sub = 2 if quick else 3
    pts = [(p, y) for p in phis[:sub] for y in y_v]
    t0 = time.perf_counter()
    W_emp = []
    for p, y in pts:
        W_emp.append(
            ev.empirical(
                [p, y, setup.gamma], [0.0], eps=1e-4, state_scale=setup.state_scale, output_scale=S
            )
        )
        observability_indices(W_emp[-1])
    t_base = (time.perf_counter() - t0) * n / sub
    X0 = np.array([[p, y, setup.gamma] for p, y in pts])
    W_ours = short_term_gramian(setup, 0.1).batch(X0, [0.0])
    W_ref = short_term_gramian(setup, 0.1, quadrature_order=16, quadrature_panels=4).batch(
        X0, [0.0]
    )

    def med_err(W):
        e = np.linalg.norm(W - W_ref, axis=(1, 2)) / np.linalg.norm(W_ref, axis=(1, 2))
        return float(np.nanmedian(e))

    nu_ok = np.allclose(
        unobservability_indices(W_ours),
        unobservability_indices(np.array(W_emp)),
        rtol=1e-4,
        equal_nan=True,
    )
    return BenchRow(
        name=f"Fig. 5.5 short-term map {n}x{n} (serial, one core)",
        ours_label="exact, one batched RK4 graph",
        ours_s=t_ours,
        baseline_label=f"empirical 2n sims per point ({sub} rows timed, scaled)",
        baseline_s=t_base,
        goal=10.0,
        note=(
            f"median rel. err vs 64-node rule: ours {med_err(W_ours):.1e}, "
            f"empirical {med_err(np.array(W_emp)):.1e}; nu agree 1e-4: {nu_ok}"
        ),
    )


def long_term_map_row(quick: bool) -> BenchRow:
    """Fig. 5.4: the sinusoids' closed-loop gramians in one batched evaluation vs CVODES per path."""
    import math

    from workbench.models.foil import TRACKABLE_DAMPING, FoilDynamicsParams, SinusoidalReference
    from workbench.observability.foil_setup import (
        FoilObservabilitySetup,
        long_term_gramian,
        long_term_nu_batch,
    )

    setup, dyn = FoilObservabilitySetup(), FoilDynamicsParams(b=TRACKABLE_DAMPING)
    nA, nP = (5, 8) if quick else (13, 24)
    refs = [
        SinusoidalReference(a, p, -0.5 * setup.h)
        for a in np.linspace(0.0, 0.12, nA)
        for p in np.linspace(-math.pi, math.pi, nP, endpoint=False)
    ]
    long_term_nu_batch(setup, dyn, refs[:2])  # build outside the timing
    t0 = time.perf_counter()
    nu, _ = long_term_nu_batch(setup, dyn, refs)
    t_ours = time.perf_counter() - t0
    sub = refs[:: max(1, len(refs) // 12)]
    t0 = time.perf_counter()
    ref_nu = [long_term_gramian(setup, dyn, r)["indices"].nu for r in sub]
    t_base = (time.perf_counter() - t0) * len(refs) / len(sub)
    dev = np.nanmax(np.abs(nu[:: max(1, len(refs) // 12)] / np.array(ref_nu) - 1))
    return BenchRow(
        name=f"Fig. 5.4 long-term map {nA}x{nP} (serial, one core)",
        ours_label="one batched RK4 graph (16 steps/hold)",
        ours_s=t_ours,
        baseline_label=f"CVODES per path ({len(sub)} timed, scaled)",
        baseline_s=t_base,
        note=f"max rel. nu deviation {dev:.1e} (CVODES 1e-10 itself errs 1.6e-5 on "
        "the path through the vortices)",
    )


def large_map_row(quick: bool) -> BenchRow:
    """A 400x400 short-term map in tiles on 2 processes (run_sweep), absolute time + load."""
    import os
    from functools import partial

    from workbench.observability.foil_setup import (
        FoilObservabilitySetup,
        map_tiles,
        short_term_nu_tile,
    )
    from workbench.sweeps import run_sweep

    setup = FoilObservabilitySetup()
    n = 100 if quick else 400
    phis = np.linspace(-np.pi, np.pi, n, endpoint=False)
    y_v = np.linspace(-0.25, 0.08, n)
    tiles = map_tiles(phis, n, 4000)
    worker = partial(short_term_nu_tile, setup=setup, y_v=y_v)
    t0 = time.perf_counter()
    parallel = np.vstack(run_sweep(worker, tiles, executor="processes:2", progress=False))
    t_par = time.perf_counter() - t0
    t0 = time.perf_counter()
    serial = np.vstack(run_sweep(worker, tiles[:2], executor="serial", progress=False))
    t_ser = (time.perf_counter() - t0) * len(tiles) / 2
    same = bool(np.array_equal(parallel[: serial.shape[0]], serial, equal_nan=True))
    load = os.getloadavg()[0]
    return BenchRow(
        name=f"short-term map {n}x{n} in {len(tiles)} tiles",
        ours_label="run_sweep processes:2",
        ours_s=t_par,
        baseline_label="serial (2 tiles timed, scaled)",
        baseline_s=t_ser,
        note=(
            f"{t_par:.1f} s on 2 cores at load {load:.1f} (goal < 60 s for 400x400); "
            f"tiles identical to serial: {same}"
        ),
    )


def short_horizon_row(quick: bool) -> BenchRow:
    """The controller's call: log det of the 0.1 s gramian and its gradient in the held α."""
    from workbench.models.foil import TRACKABLE_DAMPING, FoilDynamicsParams, dynamics_function
    from workbench.observability import GramianEvaluator, foil_horizon_gramian, gauss_legendre_rule
    from workbench.observability.foil_horizon import ESTIMATED, plant_output, plant_state_scale
    from workbench.observability.foil_setup import FoilObservabilitySetup

    setup, dyn = FoilObservabilitySetup(), FoilDynamicsParams(b=TRACKABLE_DAMPING)
    g = foil_horizon_gramian(setup, dyn, 0.1)
    x0, p = np.array([0.4, -0.03, 0.01, setup.gamma]), np.array([0.05, -0.02])
    g.objective(x0, p)
    t_ours = best_time(lambda: g.objective(x0, p, "log_det"), repeat=3 if quick else 10, number=5)
    ev = GramianEvaluator(
        dynamics_function(dyn), plant_output(setup), gauss_legendre_rule(0.1, 2, order=8, panels=1)
    )
    blk = np.ix_(ESTIMATED, ESTIMATED)
    kw = dict(state_scale=plant_state_scale(setup), output_scale=setup.output_scale(3))

    def logdet(q):
        return np.linalg.slogdet(ev.exact(x0, q[:, None], **kw)[blk])[1]

    def central():
        return logdet(p), [(logdet(p + 1e-6 * e) - logdet(p - 1e-6 * e)) / 2e-6 for e in np.eye(2)]

    t_base = best_time(central, repeat=2 if quick else 5)
    J, grad = g.objective(x0, p, "log_det")
    err = float(np.max(np.abs(grad - np.array(central()[1]))) / np.max(np.abs(grad)))
    return BenchRow(
        name="short-horizon gramian tau=0.1 s + gradient (2 holds of alpha)",
        ours_label="HorizonGramian.objective (exact dW/dp)",
        ours_s=t_ours,
        baseline_label="CVODES gramian, central differences (5 calls)",
        baseline_s=t_base,
        note=f"gradients agree to {err:.1e}; absolute goal <= 5 ms: "
        f"{'met' if t_ours <= 5e-3 else 'NOT met'}",
    )


def path_solve_row(quick: bool) -> BenchRow:
    """observability-path: the whole solve (build, sinusoid search, IPOPT starts), new vs old.

    The new formulation runs first with an empty compile cache (the C compilation of the
    gramian and its Jacobian counted in its time), then again with the library found in the
    cache, and once on CasADi's virtual machine (a machine without a C compiler); the
    baseline is the frozen pre-issue-15 code (model, search and driver).
    """
    import math
    import tempfile

    from benchmarks import _baseline_observability_path as old
    from workbench.models.foil import TRACKABLE_DAMPING, FoilDynamicsParams
    from workbench.observability.foil_setup import FoilObservabilitySetup
    from workbench.optimize import observability_path as new
    from workbench.optimize.path_constraints import PathGeometry

    setup, dyn = FoilObservabilitySetup(), FoilDynamicsParams(b=TRACKABLE_DAMPING)
    geo = PathGeometry.from_model(
        setup.model(),
        wall_half_width=0.125,
        wall_margin=0.01,
        min_sensor_vortex_distance=0.02,
        min_vortex_body_clearance=0.005,
        min_vortex_trailing_edge_distance=0.02,
        alpha_max=dyn.alpha_max,
    )
    K, starts, c_rate, nA, nP = (2, 2, 40.0, 6, 12) if quick else (4, 3, 80.0, 12, 24)

    def run(module, **model_options):
        t0 = time.perf_counter()
        model = module.PathObservabilityModel(
            setup, dyn, geo, n_harmonics=K, constraint_rate=c_rate, **model_options
        )
        s = module.best_admissible_sinusoid(
            model, np.linspace(0.0, 0.12, nA), np.linspace(-math.pi, math.pi, nP, endpoint=False)
        )
        res = module.optimize_path(
            model,
            s.coefficients_best,
            n_starts=starts,
            rng=np.random.default_rng(2019),
            ipopt_options={"max_iter": 150},
        )
        return time.perf_counter() - t0, res, model

    # one-off flow-model Functions both formulations use, built before either is timed
    setup.model().measurement_function()
    setup.model().measurement_jacobian_function()
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as cache:
        t_cold, r_new, m_cold = run(new, cache_dir=cache)
        t_warm, r_warm, _ = run(new, cache_dir=cache)
    t_vm, r_vm, _ = run(new, evaluation="virtual-machine")
    t_old, r_old, _ = run(old)
    conv = lambda r: sum(s.success for s in r.solves)  # noqa: E731
    iters = lambda r: "+".join(str(s.iterations) for s in r.solves)  # noqa: E731
    same = r_warm.nu == r_new.nu and r_vm.nu == r_new.nu
    return BenchRow(
        name=f"observability-path solve (K={K}, {starts} starts, {c_rate:g} Hz nodes)",
        ours_label="loop in the graph, compiled C (cold cache: compile counted)",
        ours_s=t_cold,
        baseline_label="pre-issue-15 on-reference MX formulation",
        baseline_s=t_old,
        goal=5.0,
        note=(
            f"compile {m_cold.compiled.compile_s:.1f} s of it; cached library "
            f"{t_warm:.1f} s ({t_old / t_warm:.1f}x), virtual machine {t_vm:.1f} s "
            f"({t_old / t_vm:.1f}x), same nu: {same}; iterations {iters(r_new)} vs "
            f"{iters(r_old)}; converged starts {conv(r_new)}/{starts} vs "
            f"{conv(r_old)}/{starts}; nu {r_new.nu:.4g} (20 Hz loop) vs "
            f"{r_old.nu:.4g} (on-reference)"
        ),
    )


def run(quick: bool) -> list[BenchRow]:
    """All observability benchmark rows."""
    return lti_rows(quick) + [
        foil_gramian_row(quick),
        short_term_map_row(quick),
        large_map_row(quick),
        long_term_map_row(quick),
        short_horizon_row(quick),
        path_solve_row(quick),
    ]
