"""Chaplygin-fish benchmarks (ch. 4), each ratio measured side by side in one run.

1. The forward-swimming cycle to a periodicity error of 1e-8: Newton shooting
   with CVODES sensitivities vs simulating until the return map settles, for a
   strongly attracting cycle (defaults) and a weakly attracting one (d = 0.05:
   the speed relaxes slowly, nontrivial multiplier ~0.9).
2. The Fig. 4.5 boundary K1_max(K2) at k1_tol = 1e-5: the solver (the fold curve
   g(a sqrt(K2)) by quarter orbits, ``k1_max_map``) vs the dissertation's simulation
   criterion with bisection (goal >= 100x at equal or better accuracy), the
   heteroclinic cross-check as context, all against one tight reference.
3. The monodromy over one period: the variational equations of
   ``workbench.numeric.with_sensitivities`` in one CVODES run vs CasADi's derivative
   of the integrator call.
"""

from __future__ import annotations

from benchmarks.harness import BenchRow, best_time
from workbench.models.sleigh import SleighParams
from workbench.periodic.boundary import k1_max_map
from workbench.periodic.fold_curve import FoldCurveOptions
from workbench.periodic.global_bifurcation import BoundaryOptions
from workbench.periodic.sleigh_orbit import cycle_by_long_simulation, forward_swimming_cycle


def _cycle_rows(quick: bool) -> list[BenchRow]:
    rows = []
    cases = {
        "defaults (multiplier 0.61)": SleighParams(),
        "weakly attracting, d = 0.05": SleighParams(d=0.05),
    }
    for label, prm in cases.items():
        shoot = forward_swimming_cycle(prm, warmup_periods=5.0)
        sim = cycle_by_long_simulation(prm, tol=1e-8)
        if not (shoot.success and sim.success):
            raise RuntimeError(f"{label}: shooting {shoot.message}; long simulation {sim.message}")
        rep = 1 if quick else 3
        t_shoot = best_time(lambda: forward_swimming_cycle(prm, warmup_periods=5.0), repeat=rep)
        t_sim = best_time(lambda: cycle_by_long_simulation(prm, tol=1e-8), repeat=rep)
        mult = max(abs(z) for z in shoot.shooting.floquet.nontrivial)
        rows.append(
            BenchRow(
                f"limit cycle to periodicity 1e-8, {label}",
                "Newton shooting",
                t_shoot,
                "long simulation",
                t_sim,
                note=(
                    f"shooting residual {shoot.shooting.residual_norm:.1e}, periodicity "
                    f"{shoot.shooting.periodicity_error:.1e}; simulation "
                    f"{sim.periods_simulated} periods, |lambda|max = {mult:.3f}"
                ),
            )
        )
    return rows


#: the timed fold curve runs at its defaults (Adams 1e-10, Newton 1e-9); the reference is the
#: same quarter-orbit system at BDF 1e-12 / Newton 1e-11 (the independent formulations -- the
#: half-return map and the 3x3 fold system -- agree with it to 1e-9 in the tests).
FAST_CURVE = FoldCurveOptions()
REF_CURVE = FoldCurveOptions(reltol=1e-12, multistep="bdf", newton_tol=1e-11)


def _values(cells) -> list[float]:
    if not all(c.success for c in cells):
        raise RuntimeError("; ".join(c.message for c in cells if not c.success))
    return [c.K1_max for c in cells]


def _boundary_rows(quick: bool) -> list[BenchRow]:
    """Fig. 4.5 at k1_tol = 1e-5, side by side, every method judged against one tight
    reference (the boundary the simulation criterion measures is the fold, errata E4.8).

    * row a = 0.5 (4 K2 values; 2 in quick mode): simulation + bisection (the
      dissertation's criterion, per cell) vs the fold curve; the heteroclinic continuation
      as context (faster than simulation but not the fold: not equal accuracy);
    * the whole 3 x 4 map (full run only): simulation + bisection per cell vs one fold curve.

    "Equal accuracy": the simulation criterion's error (~3e-6 at k1_tol 1e-5, bounded below
    by the slow passage near the fold over a finite horizon) is far above the fold curve's
    (~1e-10), so the comparison favours the baseline.
    """
    a = 0.5
    K2s = [0.5, 1.0] if quick else [0.5, 1.0, 2.0, 4.0]
    opts = BoundaryOptions(k1_tol=1e-5)
    rep = 1 if quick else 3
    ref = _values(k1_max_map([a], K2s, options=REF_CURVE))

    def run(method, options, a_values=(a,), K2_values=K2s):
        return _values(k1_max_map(list(a_values), K2_values, method, options))

    het, sim, curve = (
        run("heteroclinic", opts),
        run("simulation", opts),
        run("fold_curve", FAST_CURVE),
    )
    # the same best-of-n for every method (a best-of-3 against one run would flatter ours)
    t_het = best_time(lambda: run("heteroclinic", opts), repeat=rep)
    t_sim = best_time(lambda: run("simulation", opts), repeat=rep)
    t_curve = best_time(lambda: run("fold_curve", FAST_CURVE), repeat=rep)

    def err(vals, reference):
        return max(abs(v - r) for v, r in zip(vals, reference))

    cells = k1_max_map([a], K2s, options=FAST_CURVE)
    label = f"Fig. 4.5 boundary, a = {a}, {len(K2s)} K2 values, k1_tol 1e-5"
    rows = [
        BenchRow(
            label,
            "heteroclinic continuation (cross-check)",
            t_het,
            "simulation + bisection",
            t_sim,
            note=f"NOT equal accuracy: max |K1 - ref| {err(het, ref):.1e} (the loop lies "
            f"below the fold); simulation {err(sim, ref):.1e}",
        ),
        BenchRow(
            label,
            "fold curve g(a sqrt(K2)), quarter orbits",
            t_curve,
            "simulation + bisection",
            t_sim,
            goal=10.0,
            note=f"max |K1 - ref|: curve {err(curve, ref):.1e}, simulation "
            f"{err(sim, ref):.1e}; Newton iterations per point "
            f"{[c.iterations for c in cells]}",
        ),
    ]
    if not quick:
        a_vals, K2_all = [0.1, 0.5, 1.0], [0.5, 1.0, 2.0, 4.0]
        ref_map = run("fold_curve", REF_CURVE, a_vals, K2_all)
        sim_map = run("simulation", opts, a_vals, K2_all)
        t_sim_map = best_time(lambda: run("simulation", opts, a_vals, K2_all), repeat=1)
        curve_map = run("fold_curve", FAST_CURVE, a_vals, K2_all)
        t_curve_map = best_time(lambda: run("fold_curve", FAST_CURVE, a_vals, K2_all), repeat=3)
        rows.append(
            BenchRow(
                "Fig. 4.5 map, 3 a x 4 K2 (12 cells, 10 distinct s), k1_tol 1e-5",
                "fold curve g(s), quarter orbits",
                t_curve_map,
                "simulation + bisection",
                t_sim_map,
                goal=100.0,
                note=f"max |K1 - ref|: curve {err(curve_map, ref_map):.1e}, simulation "
                f"{err(sim_map, ref_map):.1e}; all certified (curve best of 3, simulation "
                f"one run: its cells take seconds each)",
            )
        )
    return rows


def _sensitivity_row(quick: bool) -> BenchRow:
    """Monodromy over one period: variational equations in one CVODES run (ours, through
    ``with_sensitivities``) vs CasADi's derivative of the integrator call."""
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
    integ = ca.integrator(
        "bench_cvodes",
        "cvodes",
        {"x": x, "p": ca.vertcat(P, tau), "ode": tau * autonomous_function()(x=x, p=P)["xdot"]},
        0.0,
        1.0,
        opts.casadi_options(),
    )
    X0 = ca.MX.sym("x0", 3)
    xf = integ(x0=X0, p=ca.vertcat(P, tau))["xf"]
    jac = ca.Function("integrator_jacobian", [X0, P, tau], [ca.jacobian(xf, X0)])
    M_var = np.asarray(fm.flow_sens(x0=x0, p=p, tau=T)["dxf_dx0"])
    M_ad = np.asarray(jac(x0, p, T))
    rep = 3 if quick else 10
    t_var = best_time(lambda: fm.flow_sens(x0=x0, p=p, tau=T), repeat=rep)
    t_ad = best_time(lambda: jac(x0, p, T), repeat=rep)
    return BenchRow(
        "monodromy over one period (tol 1e-12)",
        "variational eqs., one CVODES run",
        t_var,
        "derivative of the CasADi integrator",
        t_ad,
        note=f"max |difference| {np.max(np.abs(M_var - M_ad)):.1e}",
    )


def run(quick: bool) -> list[BenchRow]:
    return [_sensitivity_row(quick)] + _cycle_rows(quick) + _boundary_rows(quick)
