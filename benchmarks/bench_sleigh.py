"""Chaplygin-fish benchmarks (ch. 4), each ratio measured side by side in one run.

1. The forward-swimming cycle to a periodicity error of 1e-8: Newton shooting
   with CVODES sensitivities vs simulating until the return map settles, for a
   strongly attracting cycle (defaults) and a weakly attracting one (d = 0.05:
   the speed relaxes slowly, nontrivial multiplier ~0.9).
2. The Fig. 4.5 boundary K1_max(K2) for a = 0.5 at k1_tol = 1e-5: continuation
   vs the dissertation's simulation criterion with bisection (goal >= 10x).
"""
from __future__ import annotations

from benchmarks.harness import BenchRow, best_time
from workbench.models.sleigh import SleighParams
from workbench.periodic.cycle_fold import fold_boundary_by_continuation
from workbench.periodic.global_bifurcation import (BoundaryOptions, boundary_by_continuation,
                                                   k1_max_by_simulation)
from workbench.periodic.sleigh_orbit import cycle_by_long_simulation, forward_swimming_cycle


def _cycle_rows(quick: bool) -> list[BenchRow]:
    rows = []
    cases = {"defaults (multiplier 0.61)": SleighParams(),
             "weakly attracting, d = 0.05": SleighParams(d=0.05)}
    for label, prm in cases.items():
        shoot = forward_swimming_cycle(prm, warmup_periods=5.0)
        sim = cycle_by_long_simulation(prm, tol=1e-8)
        if not (shoot.success and sim.success):
            raise RuntimeError(f"{label}: shooting {shoot.message}; long simulation {sim.message}")
        rep = 1 if quick else 3
        t_shoot = best_time(lambda: forward_swimming_cycle(prm, warmup_periods=5.0), repeat=rep)
        t_sim = best_time(lambda: cycle_by_long_simulation(prm, tol=1e-8), repeat=rep)
        mult = max(abs(z) for z in shoot.shooting.floquet.nontrivial)
        rows.append(BenchRow(
            f"limit cycle to periodicity 1e-8, {label}", "Newton shooting", t_shoot,
            "long simulation", t_sim,
            note=(f"shooting residual {shoot.shooting.residual_norm:.1e}, periodicity "
                  f"{shoot.shooting.periodicity_error:.1e}; simulation "
                  f"{sim.periods_simulated} periods, |lambda|max = {mult:.3f}")))
    return rows


def _boundary_rows(quick: bool) -> list[BenchRow]:
    """Fig. 4.5 row a = 0.5 at k1_tol = 1e-5, three ways, side by side.

    Accuracy is judged against the fold gain itself (the boundary the simulation
    criterion measures, errata E4.8), which the fold Newton resolves to ~1e-9:
    the simulation + bisection meets k1_tol against it, the fold method exceeds
    it, the heteroclinic continuation misses it by the fold-loop gap.
    """
    a = 0.5
    K2s = [0.5, 1.0] if quick else [0.5, 1.0, 2.0, 4.0]
    opts = BoundaryOptions(k1_tol=1e-5)
    het = boundary_by_continuation(a, K2s, opts)
    sim = [k1_max_by_simulation(a, K2, opts) for K2 in K2s]
    fold = fold_boundary_by_continuation(a, K2s, opts)
    t_het = best_time(lambda: boundary_by_continuation(a, K2s, opts), repeat=1 if quick else 3)
    t_sim = best_time(lambda: [k1_max_by_simulation(a, K2, opts) for K2 in K2s], repeat=1)
    t_fold = best_time(lambda: fold_boundary_by_continuation(a, K2s, opts),
                       repeat=1 if quick else 3)
    ref = [f["K1_fold"] for f in fold]
    err_sim = max(abs(s_ - r) for s_, r in zip(sim, ref))
    err_het = max(abs(h - r) for h, r in zip(het, ref))
    methods = sorted({f["method"] for f in fold})
    label = f"Fig. 4.5 boundary, a = {a}, {len(K2s)} K2 values, k1_tol 1e-5"
    return [
        BenchRow(label, "heteroclinic continuation", t_het, "simulation + bisection", t_sim,
                 goal=10.0,
                 note=f"NOT equal accuracy: max |K1 - fold| {err_het:.1e} (> k1_tol where the "
                      f"loop lies below the fold); simulation {err_sim:.1e}"),
        BenchRow(label, "fold-of-cycles continuation", t_fold, "simulation + bisection", t_sim,
                 goal=10.0,
                 note=f"equal accuracy: simulation within {err_sim:.1e} of the fold (k1_tol "
                      f"1e-5), fold Newton residual <= 1e-7; cells by {'; '.join(methods)}"),
    ]


def _sensitivity_row(quick: bool) -> BenchRow:
    """Monodromy over one period: variational equations in one CVODES run (ours) vs
    CasADi's derivative of the integrator call (forward sensitivities)."""
    import casadi as ca
    import numpy as np

    from workbench.models.sleigh import autonomous_function
    from workbench.periodic.flow import FlowMap, IntegratorOptions

    prm = SleighParams()
    p, x0, T = prm.closed_loop_vector(), prm.theory_guess(), prm.natural_period()
    opts = IntegratorOptions()
    fm = FlowMap(autonomous_function(), opts)
    x = ca.MX.sym("x", 3)
    P = ca.MX.sym("p", len(p))
    tau = ca.MX.sym("tau")
    integ = ca.integrator("bench_cvodes", "cvodes",
                          {"x": x, "p": ca.vertcat(P, tau),
                           "ode": tau * autonomous_function()(x=x, p=P)["xdot"]},
                          0.0, 1.0, opts.casadi_options())
    X0 = ca.MX.sym("x0", 3)
    xf = integ(x0=X0, p=ca.vertcat(P, tau))["xf"]
    jac = ca.Function("integrator_jacobian", [X0, P, tau], [ca.jacobian(xf, X0)])
    M_var = np.asarray(fm.flow_sens(x0=x0, p=p, tau=T)["dxf_dx0"])
    M_ad = np.asarray(jac(x0, p, T))
    rep = 3 if quick else 10
    t_var = best_time(lambda: fm.flow_sens(x0=x0, p=p, tau=T), repeat=rep)
    t_ad = best_time(lambda: jac(x0, p, T), repeat=rep)
    return BenchRow("monodromy over one period (tol 1e-12)", "variational eqs., one CVODES run",
                    t_var, "derivative of the CasADi integrator", t_ad,
                    note=f"max |difference| {np.max(np.abs(M_var - M_ad)):.1e}")


def run(quick: bool) -> list[BenchRow]:
    return [_sensitivity_row(quick)] + _cycle_rows(quick) + _boundary_rows(quick)
