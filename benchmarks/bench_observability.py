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
        ours_label="exact (CVODES sens. + GL16x2)", ours_s=t_ours,
        baseline_label=f"1st-order empirical (solve_ivp, dt={BASELINE_DT:g})", baseline_s=t_base,
        note=(f"rel. err ours {err:.1e}, baseline {err_b:.1e}; absolute goal <=1e-8 in <5 ms: "
              f"{'met' if ok else 'NOT met'}"))]


def run(quick: bool) -> list[BenchRow]:
    """All observability benchmark rows."""
    return lti_rows(quick)
