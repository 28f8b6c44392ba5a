"""Chaplygin-fish benchmarks (ch. 4), each ratio measured side by side in one run.

1. The forward-swimming cycle to a periodicity error of 1e-8: Newton shooting
   with CVODES sensitivities vs simulating until the return map settles, for a
   strongly attracting cycle (defaults) and a weakly attracting one (d = 0.05:
   the speed relaxes slowly, nontrivial multiplier ~0.9).
2. The Fig. 4.5 boundary K1_max(K2) at k1_tol = 1e-5: continuation (per-cell
   fold Newton, heteroclinic, and the single fold curve g(a sqrt(K2)) by quarter
   orbits) vs the dissertation's simulation criterion with bisection (goal >= 10x),
   all against one tight reference.
"""
from __future__ import annotations

from benchmarks.harness import BenchRow, best_time
from workbench.models.sleigh import SleighParams
from workbench.periodic.cycle_fold import fold_boundary_by_continuation
from workbench.periodic.fold_curve import FoldCurveOptions, boundary_from_fold_curve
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


#: the timed fold curve runs at its defaults (Adams 1e-10, Newton 1e-9); the reference is the
#: same quarter-orbit system at BDF 1e-12 / Newton 1e-11, and the per-cell half-return fold
#: Newton (second-order sensitivities, an independent formulation) is timed and judged too.
FAST_CURVE = FoldCurveOptions()
REF_CURVE = FoldCurveOptions(reltol=1e-12, multistep="bdf", newton_tol=1e-11)


def _boundary_rows(quick: bool) -> list[BenchRow]:
    """Fig. 4.5 at k1_tol = 1e-5, side by side, every method judged against one tight
    reference (the boundary the simulation criterion measures is the fold, errata E4.8).

    * row a = 0.5 (4 K2 values): simulation + bisection (the dissertation's criterion,
      per cell) vs the per-cell fold Newton (cycle_fold), vs the heteroclinic continuation
      (not equal accuracy), vs the fold curve g(s) at s = a sqrt(K2) (quarter orbits);
    * the whole 3 x 4 map (full run only): simulation + bisection per cell vs one fold curve.

    "Equal accuracy": the simulation criterion's error (~3e-6 at k1_tol 1e-5, bounded below
    by the slow passage near the fold over a finite horizon) is far above the fold curve's
    (~1e-10), so the comparison favours the baseline.
    """
    a = 0.5
    K2s = [0.5, 1.0] if quick else [0.5, 1.0, 2.0, 4.0]
    opts = BoundaryOptions(k1_tol=1e-5)
    rep = 1 if quick else 3
    ref = [r["K1_fold"] for r in boundary_from_fold_curve([a], K2s, REF_CURVE)]
    het = boundary_by_continuation(a, K2s, opts)
    sim = [k1_max_by_simulation(a, K2, opts) for K2 in K2s]
    fold = fold_boundary_by_continuation(a, K2s, opts)
    curve = boundary_from_fold_curve([a], K2s, FAST_CURVE)
    t_het = best_time(lambda: boundary_by_continuation(a, K2s, opts), repeat=rep)
    # the same best-of-n for every method (a best-of-3 against one run would flatter ours)
    t_sim = best_time(lambda: [k1_max_by_simulation(a, K2, opts) for K2 in K2s], repeat=rep)
    t_fold = best_time(lambda: fold_boundary_by_continuation(a, K2s, opts), repeat=rep)
    t_curve = best_time(lambda: boundary_from_fold_curve([a], K2s, FAST_CURVE), repeat=rep)

    def err(vals):
        return max(abs(v - r) for v, r in zip(vals, ref))

    err_sim, err_het = err(sim), err(het)
    err_fold = err([f["K1_fold"] for f in fold])
    err_curve = err([c["K1_fold"] for c in curve])
    ok_curve = all(c["success"] for c in curve)
    methods = sorted({f["method"] for f in fold})
    label = f"Fig. 4.5 boundary, a = {a}, {len(K2s)} K2 values, k1_tol 1e-5"
    rows = [
        # context rows (no goal): the loop is not the boundary; the per-cell fold Newton is
        # the independent formulation the curve is checked against
        BenchRow(label, "heteroclinic continuation", t_het, "simulation + bisection", t_sim,
                 note=f"NOT equal accuracy: max |K1 - ref| {err_het:.1e} (the loop lies below "
                      f"the fold); simulation {err_sim:.1e}"),
        BenchRow(label, "fold Newton per cell (cycle_fold)", t_fold, "simulation + bisection",
                 t_sim,
                 note=f"max |K1 - ref|: fold {err_fold:.1e}, simulation {err_sim:.1e} "
                      f"(k1_tol 1e-5); cells by {'; '.join(methods)}"),
        BenchRow(label, "fold curve g(a sqrt(K2)), quarter orbits", t_curve,
                 "simulation + bisection", t_sim, goal=10.0,
                 note=f"max |K1 - ref|: curve {err_curve:.1e}, simulation {err_sim:.1e}; "
                      f"all certified: {ok_curve}; Newton iterations per point "
                      f"{[c['iterations'] for c in curve]}"),
    ]
    if not quick:
        a_vals, K2_all = [0.1, 0.5, 1.0], [0.5, 1.0, 2.0, 4.0]
        ref_map = [r["K1_fold"] for r in boundary_from_fold_curve(a_vals, K2_all, REF_CURVE)]
        cells = [(aa, kk) for aa in a_vals for kk in K2_all]
        sim_map = [k1_max_by_simulation(aa, kk, opts) for aa, kk in cells]
        t_sim_map = best_time(lambda: [k1_max_by_simulation(aa, kk, opts) for aa, kk in cells],
                              repeat=1)
        curve_map = boundary_from_fold_curve(a_vals, K2_all, FAST_CURVE)
        t_curve_map = best_time(lambda: boundary_from_fold_curve(a_vals, K2_all, FAST_CURVE),
                                repeat=3)
        e_s = max(abs(x - r) for x, r in zip(sim_map, ref_map))
        e_c = max(abs(c["K1_fold"] - r) for c, r in zip(curve_map, ref_map))
        rows.append(BenchRow(
            "Fig. 4.5 map, 3 a x 4 K2 (12 cells, 10 distinct s), k1_tol 1e-5",
            "fold curve g(s), quarter orbits", t_curve_map, "simulation + bisection",
            t_sim_map, goal=10.0,
            note=f"max |K1 - ref|: curve {e_c:.1e}, simulation {e_s:.1e}; all certified: "
                 f"{all(c['success'] for c in curve_map)} (curve best of 3, simulation one "
                 f"run: its cells take seconds each)"))
    return rows


def _sensitivity_row(quick: bool) -> BenchRow:
    """Monodromy over one period: variational equations in one CVODES run (ours) vs
    CasADi's derivative of the integrator call (forward sensitivities)."""
    import casadi as ca
    import numpy as np

    from workbench.models.sleigh import autonomous_function
    from workbench.numeric.flow_map import FlowMap, IntegratorOptions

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
