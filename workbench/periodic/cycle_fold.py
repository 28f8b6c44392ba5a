"""The family of symmetric librating cycles of Eq. 4.12 and its fold.

Eq. 4.12 is symmetric under ``(theta, omega) -> (-theta, -omega)``, so a
symmetric cycle through ``(theta_0, 0)`` reaches ``(-theta_0, 0)`` after half a
period.  With the half-return map ``H`` (next ``omega = 0`` crossing) cycles are
the zeros of the displacement ``D(theta_0, K1) = H(theta_0) + theta_0``; solving
``D = 0`` for ``K1`` at each amplitude continues the family from the Hopf point
(``theta_0 -> 0``) to the heteroclinic loop (``theta_0 -> pi``).  Its largest
gain is the boundary of Fig. 4.5: a fold of cycles (``D = dD/dtheta_0 = 0``)
just above the heteroclinic value (errata E4.8), or the heteroclinic value
itself when the family does not turn back.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from workbench.periodic.fold_newton import FoldOptions, FoldPoint, fold_point
from workbench.periodic.global_bifurcation import (BoundaryOptions, boundary_by_continuation,
                                                   k1_max_by_connection, pendulum_flow)

__all__ = ["NoReturnError", "half_return", "cycle_gain", "k1_max_by_cycle_family",
           "fold_by_newton", "fold_boundary_by_continuation"]


class NoReturnError(RuntimeError):
    """The trajectory from ``(theta_0, 0)`` passes the saddle instead of returning."""


def half_return(a: float, K1: float, K2: float, theta0: float,
                options: BoundaryOptions | None = None) -> tuple[float, float, float, float]:
    """Displacement of the half-return map and its exact derivatives.

    Returns
    -------
    (D, dD_dtheta0, dD_dK1, t_half)
        ``D = theta(t*) + theta_0`` at the first return ``omega(t*) = 0``; the
        derivatives use the CVODES sensitivities and the event-time correction
        ``dt*/dq = -(d omega/dq) / omega'``.
    """
    options = options or BoundaryOptions()
    flow = pendulum_flow()
    p = np.array([a, K1, K2])
    x0 = np.array([theta0, 0.0])
    horizon = math.pi / math.sqrt(K2)
    steps = options.manifold_grid // 4
    t_base, x = 0.0, x0
    for _ in range(60):
        traj = flow.trajectory(x, p, horizon, steps)
        over = np.nonzero(traj[1:, 0] < -math.pi)[0]
        back = np.nonzero(traj[1:, 1] >= 0.0)[0] if t_base > 0 else \
            np.nonzero((traj[1:, 1] >= 0.0) & (np.arange(1, steps + 1) > 1))[0]
        if over.size and (not back.size or over[0] < back[0]):
            raise NoReturnError(f"from theta0={theta0:.6g} the orbit passes theta = -pi "
                                f"(K1={K1:.6g} is beyond this amplitude's cycle)")
        if back.size:
            k = back[0]
            dt = horizon / steps
            xk = traj[k]
            _, t = flow.section_crossing(xk, p, dt, index=1, tol=1e-14, max_iter=40)
            t_star = t_base + k * dt + t
            break
        t_base += horizon
        x = traj[-1]
    else:
        raise RuntimeError(f"half_return: no return to omega = 0 from theta0={theta0}")
    out = flow.flow_sens_p(x0=x0, p=p, tau=t_star)
    xs = np.asarray(out["xf"]).ravel()
    jx = np.asarray(out["dxf_dx0"])
    jp = np.asarray(out["dxf_dp"])
    fs = flow.f(xs, p)
    dt_dth = -jx[1, 0] / fs[1]
    dt_dk = -jp[1, 1] / fs[1]
    D = xs[0] + theta0
    return float(D), float(jx[0, 0] + fs[0] * dt_dth + 1.0), float(jp[0, 1] + fs[0] * dt_dk), \
        float(t_star)


def cycle_gain(a: float, K2: float, theta0: float, K1_guess: float,
               options: BoundaryOptions | None = None, tol: float = 1e-9,
               max_iter: int = 60, down_step: float = 1e-4) -> tuple[float, float]:
    """The gain ``K1`` whose symmetric cycle has amplitude ``theta_0`` (Newton on D = 0).

    Parameters
    ----------
    a, K2, theta0 : float
    K1_guess : float
        Start; typically the heteroclinic or a fold value, just above the gain.
    options : BoundaryOptions, optional
    tol : float
        Tolerance on ``|D|`` [rad] (default 1e-9).
    max_iter : int
        Iterations (default 60).
    down_step : float
        First relative step down from a guess whose orbit spins (default 1e-4,
        quadrupled at each further spin, at most 0.5).

    Returns
    -------
    (K1, dD_dtheta0)
        ``dD_dtheta0 = 0`` marks a fold of the family.

    Raises
    ------
    RuntimeError
        If Newton does not reduce ``|D|`` below ``tol`` (no silent last iterate).
    """
    # D > 0 (energy lost over the half cycle) below the cycle's gain, D < 0 or
    # no return (the orbit spins) above it: a bracketed, safeguarded Newton.
    K1 = float(K1_guess)
    lo, hi = 0.0, math.inf
    D = math.inf
    for _ in range(max_iter):
        try:
            D, D_th, D_k, _ = half_return(a, K1, K2, theta0, options)
        except NoReturnError:
            hi = K1
            if lo > 0:
                K1 = 0.5 * (lo + hi)
            else:
                # above the cycle's gain: the guess is usually a loop or fold value just
                # above it, so step down geometrically from a small relative step
                K1 = hi * (1.0 - down_step)
                down_step = min(4.0 * down_step, 0.5)
            continue
        if abs(D) < tol:
            return K1, D_th
        if D > 0:
            lo = K1
        else:
            hi = K1
        K1_new = K1 - D / D_k
        if not lo < K1_new < hi:
            K1_new = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * K1
        K1 = K1_new
    raise RuntimeError(f"cycle_gain: Newton on D(theta0={theta0:.6g}, K1) = 0 did not converge "
                       f"(|D| = {abs(D):.3e} after {max_iter} iterations)")


def k1_max_by_cycle_family(a: float, K2: float, options: BoundaryOptions | None = None,
                           k1_het: float | None = None) -> dict:
    """Largest ``K1`` with a desired cycle: the maximum of ``K1`` along the family.

    Parameters
    ----------
    a, K2 : float
    options : BoundaryOptions, optional
    k1_het : float, optional
        The heteroclinic value (computed by :func:`k1_max_by_connection` if not given).

    Returns
    -------
    dict
        ``K1_max`` (= max of ``K1_fold`` and ``K1_heteroclinic``), ``K1_fold``,
        ``theta0_fold`` (nan when the family has no interior maximum),
        ``K1_heteroclinic``.
    """
    options = options or BoundaryOptions()
    if k1_het is None:
        k1_het = k1_max_by_connection(a, K2, options)
    state = {"K1": k1_het}

    def neg_k1(theta0):
        k1, _ = cycle_gain(a, K2, theta0, state["K1"], options)
        state["K1"] = k1
        return -k1

    lo, hi = options.family_theta_min, math.pi - options.family_edge
    res = minimize_scalar(neg_k1, bounds=(lo, hi), method="bounded",
                          options={"xatol": options.family_xatol})
    k1_fold, th_fold = -float(res.fun), float(res.x)
    interior = th_fold < hi - 2 * options.family_xatol and k1_fold > k1_het
    if not interior:
        k1_fold, th_fold = math.nan, math.nan
    k1_max = k1_fold if interior else k1_het
    return {"K1_max": k1_max, "K1_fold": k1_fold, "theta0_fold": th_fold,
            "K1_heteroclinic": k1_het}


def fold_by_newton(a: float, K2: float, theta0_guess: float, K1_guess: float,
                   options: BoundaryOptions | None = None, tol: float = 1e-9,
                   fd_step: float = 1e-5, max_iter: int = 20) -> tuple[float, float, int]:
    """The fold of cycles: Newton on ``(D, dD/dtheta_0) = 0`` in ``(theta_0, K1)``.

    Solved in ``u = log(pi - theta_0)``; the first row of the Jacobian is exact
    (sensitivities), the second by central differences of ``dD/du`` with step
    ``fd_step`` at the first iterate and Broyden updates after.

    Returns
    -------
    (K1_fold, theta0_fold, iterations)

    Raises
    ------
    RuntimeError
        When Newton does not converge (the caller falls back to the bounded search).
    """
    options = options or BoundaryOptions()
    # Near the saddle the return map varies like log(pi - theta_0) (the passage
    # time), so Newton works in u = log(pi - theta_0), where D is nearly linear.
    def G(u, k1):
        th = math.pi - math.exp(u)
        D, D_th, D_k, _ = half_return(a, k1, K2, th, options)
        return D, -math.exp(u) * D_th, D_k

    u, k1 = math.log(math.pi - float(theta0_guess)), float(K1_guess)
    try:
        D, D_u, D_k = G(u, k1)
    except NoReturnError as exc:
        raise RuntimeError(f"fold Newton: the guess is off the family ({exc})") from None
    row2 = None
    for it in range(max_iter):
        if abs(D) < tol and abs(D_u) < 1e2 * tol:
            return k1, math.pi - math.exp(u), it
        if row2 is None:
            try:
                row2 = np.array([_difference(lambda x: G(x, k1)[1], u, D_u, fd_step),
                                 _difference(lambda x: G(u, x)[1], k1, D_u, fd_step)])
            except NoReturnError as exc:
                raise RuntimeError(f"fold Newton left the family: {exc}") from None
        A = np.array([[D_u, D_k], row2])
        step = np.linalg.solve(A, [-D, -D_u])
        D_u_old = D_u
        for _ in range(8):          # backtrack while the step leaves the family
            u_new, k1_new = u + step[0], k1 + step[1]
            if u_new < math.log(math.pi) and k1_new > 0:
                try:
                    D, D_u, D_k = G(u_new, k1_new)
                    u, k1 = u_new, k1_new
                    break
                except NoReturnError:
                    pass
            step = 0.5 * step
        else:
            raise RuntimeError("fold Newton: no admissible step (the family ends)")
        # Broyden update of the differenced row (the first row is exact each step)
        row2 = row2 + ((D_u - D_u_old) - row2 @ step) * step / (step @ step)
    raise RuntimeError(f"fold Newton did not converge in {max_iter} iterations")


def _difference(g, x: float, g_x: float, h: float) -> float:
    """Central difference of ``g`` at ``x``, one-sided where a probe leaves the family."""
    try:
        g_plus = g(x + h)
    except NoReturnError:
        return (g_x - g(x - h)) / h
    try:
        return (g_plus - g(x - h)) / (2 * h)
    except NoReturnError:
        return (g_plus - g_x) / h


def fold_boundary_by_continuation(a: float, K2_values, options: BoundaryOptions | None = None,
                                  fold_options: FoldOptions | None = None) -> list[dict]:
    """``K1_max(K2; a)`` (fold of cycles, else heteroclinic) traced along ``K2_values``.

    Natural continuation of the fold point ``(theta_0, K1)`` with a secant
    predictor and the Newton corrector :func:`fold_by_newton`; where Newton
    fails, the bounded search of :func:`k1_max_by_cycle_family`.  Once the fold
    lies within ``k1_tol`` of the heteroclinic value (the gap shrinks as ``K2``
    grows), the half-return Newton is ill-conditioned; the fold at the larger
    ``K2`` is then solved as the 3x3 system of
    :mod:`workbench.periodic.fold_newton` (half period an unknown, exact
    Jacobians) from the previous fold's amplitude.  Only when every method
    fails is the heteroclinic value used, and ``method`` says so.  The heteroclinic value is traced alongside
    by :func:`boundary_by_continuation`.

    Returns
    -------
    list of dict
        Per ``K2``: ``K1_max``, ``K1_fold``, ``theta0_fold``, ``K1_heteroclinic``, ``method``.
    """
    options = options or BoundaryOptions()
    fold_options = fold_options or FoldOptions()
    K2_values = [float(k) for k in K2_values]
    het = boundary_by_continuation(a, K2_values, options)
    out: list[dict] = []
    pts: list[tuple[float, float, float]] = []      # (K2, theta0, K1) of found folds
    merged = False          # fold within k1_tol of the loop at a previous K2
    for K2, k1h in zip(K2_values, het):
        row = None
        if out and math.isfinite(out[-1]["K1_fold"]):
            merged = merged or (out[-1]["K1_fold"] - out[-1]["K1_heteroclinic"]
                                < options.k1_tol)
        if merged:
            # the fold is within k1_tol of the loop (the gap shrinks as K2 grows) and the
            # half-return Newton loses conditioning there: solve the fold system with the
            # half period as an unknown (fold_newton), from the previous fold's amplitude
            th = pts[-1][1] if pts else math.pi - options.fold_start_gap
            fp = _fresh_fold(a, K2, th, float(k1h), options, fold_options)
            if fp.success:
                row = {"K1_max": fp.K1, "K1_fold": fp.K1, "theta0_fold": fp.theta0,
                       "K1_heteroclinic": float(k1h),
                       "method": "fold Newton (3x3 system, half period unknown)"}
        else:
            # start below the fold (no cycle exists above it): just under the
            # heteroclinic gain (known to k1_tol only), with the previous fold's
            # amplitude (or a typical one, 0.08 rad short of the saddle, at first)
            guess = (pts[-1][1] if pts else math.pi - options.fold_start_gap,
                     float(k1h) * (1.0 - 1e-4))
            try:
                k1f, thf, _ = fold_by_newton(a, K2, guess[0], guess[1], options)
                # a fold within k1_tol of the loop value (or above it) is the maximum
                if k1f >= k1h - options.k1_tol:
                    row = {"K1_max": k1f, "K1_fold": k1f, "theta0_fold": thf,
                           "K1_heteroclinic": float(k1h), "method": "fold Newton"}
            except RuntimeError:
                row = None
        if row is None:
            try:
                fam = k1_max_by_cycle_family(a, K2, options, k1_het=float(k1h))
                row = {**fam, "method": "bounded search"}
            except RuntimeError as exc:
                row = {"K1_max": float(k1h), "K1_fold": math.nan, "theta0_fold": math.nan,
                       "K1_heteroclinic": float(k1h),
                       "method": f"heteroclinic (cycle family not resolved: {exc})"}
        if math.isfinite(row["K1_fold"]):
            pts.append((K2, row["theta0_fold"], row["K1_fold"]))
        out.append(row)
    return out


def _fresh_fold(a: float, K2: float, theta0: float, K1_guess: float,
                options: BoundaryOptions, fold_options: FoldOptions) -> FoldPoint:
    """Fold Newton (:func:`~workbench.periodic.fold_newton.fold_point`) started from the
    cycle of amplitude ``theta0`` found by the bracketed Newton :func:`cycle_gain`."""
    try:
        k1, _ = cycle_gain(a, K2, theta0, K1_guess, options, tol=1e-8)
        t_half = half_return(a, k1, K2, theta0, options)[3]
    except (RuntimeError, NoReturnError) as exc:
        return FoldPoint(False, "no_cycle", f"no cycle of amplitude {theta0:.6g}: {exc}",
                         math.nan, math.nan, math.nan, math.inf, 0)
    return fold_point(a, K2, theta0, k1, t_half, fold_options)
