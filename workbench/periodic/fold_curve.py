"""The whole Fig. 4.5 map as one curve: the fold of cycles of Eq. 4.12 in ``s = a sqrt(K2)``.

Scaling invariant (exact).  With ``tau = sqrt(K2) t`` and ``' = d/dtau``,
``omega = dtheta/dt = sqrt(K2) theta'`` and Eq. 4.12
``theta_tt = -a omega^3 + K1 omega - K2 sin(theta)`` becomes, after division by ``K2``,

    theta'' = -(a sqrt(K2)) theta'^3 + (K1 / sqrt(K2)) theta' - sin(theta).

So the phase portrait in ``(theta, theta')`` depends on ``s = a sqrt(K2)`` and
``k = K1 / sqrt(K2)`` only, and every boundary of the ``(a, K2)`` map is one
function: ``K1_max(a, K2) = sqrt(K2) g(a sqrt(K2))``, with the amplitude
``theta_0`` unchanged and the half period ``t* = tau* / sqrt(K2)``.  The map is
therefore computed as points of the single curve ``g(s)`` (the fold of the
symmetric cycles, errata E4.8) by natural continuation in ``log s`` with a
tangent predictor and an adaptive step; cells sharing ``s`` are free.

Corrector: the 3x3 fold system of :mod:`workbench.periodic.fold_newton`
(``omega(t*) = 0``, ``theta(t*) + theta_0 = 0``, ``xi_theta(t*) + 1 = 0`` in
``z = (log(pi - theta_0), k, log t*)``), solved by a damped Newton whose residual
and Jacobian come from one CasADi call (one CVODES run with forward
sensitivities).  Early iterations integrate at ``coarse_reltol``, the last ones
at ``reltol``; a trial step is halved while it does not decrease the residual
(an iterate above the fold gain spins over the saddle and its residual blows up;
the line search keeps Newton on the librating side).  Every point carries the
certificate of :func:`~workbench.periodic.fold_newton.fold_point`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import ParameterError, check_int, check_positive
from workbench.periodic.fold_newton import (FoldPoint, _cvodes_options, _half_period_grid,
                                            fold_system_function)

__all__ = ["FoldCurveOptions", "fold_newton_damped", "fold_curve", "boundary_from_fold_curve"]


@dataclass(frozen=True)
class FoldCurveOptions:
    """Numerical settings of the fold-curve continuation.

    Parameters
    ----------
    reltol : float
        CVODES tolerance of the final Newton iterations and of the certificate
        (default 1e-11; the fold gain is then accurate to ~1e-9).
    coarse_reltol : float
        CVODES tolerance while the residual is above ``coarse_switch`` (default 1e-8).
    coarse_switch : float
        Residual infinity norm below which the fine tolerance is used (default 1e-4).
    newton_tol : float
        Residual tolerance of the certificate (default 1e-7, see
        :class:`~workbench.periodic.fold_newton.FoldOptions`).
    max_iter : int
        Newton iterations per point (default 20).
    max_backtracks : int
        Step halvings of the line search per iteration (default 10).
    h0, h_max, h_min : float
        First, largest and smallest continuation step in ``log s`` (defaults
        1, 2, 1e-3: on the Fig. 4.5 grid every step up to ``s = 1.4`` converges
        in one go; ``s = 1.4 -> 2`` is seeded afresh, measured).
    grow : float
        Step growth factor after an easy point (<= 4 iterations; default 1.5).
    check_grid : int
        Samples of the half period for the first-return certificate (default 400).
    seed_gap : float
        ``pi - theta_0`` of the seed's first guess (default 0.08 rad).
    gain_margin : float
        The predicted gain is lowered by this relative margin before the
        fixed-amplitude corrector (default 1e-5): from below the cycle's gain the
        orbit returns short of ``-theta_0`` instead of spinning over the saddle.
    return_horizon : float
        The fixed-amplitude corrector starts from the first return time of the
        orbit at the start gain, searched over this multiple of the guessed half
        period (default 1.5).
    tangent_max : float
        A tangent ``dz/d log s`` with a larger component is not used as a
        predictor (default 20; the measured tangents are O(1)).
    cycle_tol : float
        Residual tolerance of the fixed-amplitude (2x2) starter, integrated at
        ``coarse_reltol`` (default 1e-6: it only has to land in the fold Newton's basin).
    cycle_max_iter : int
        Iterations of that starter (default 12; it converges in 4-9 when it can,
        measured on the Fig. 4.5 grid).
    heteroclinic_start : bool
        Start each continuation step's gain at the heteroclinic value of the target
        (Brent on the splitting function, ~20 ms): it lies just *below* the fold
        (errata E4.8), the side from which the corrector cannot spin (default True).
    multistep, coarse_multistep : {"adams", "bdf"}
        CVODES method of the fine and of the coarse iterations (defaults ``"bdf"``
        and ``"adams"``).  Adams with functional iteration makes the residual +
        Jacobian call ~3x cheaper (Eq. 4.12 is not stiff), but its noise on the fold
        row ``xi_theta + 1`` grows near the saddle: at ``s = 2`` it stalls at 1e-4
        (1e-12) where BDF reaches 9e-8 (measured); so the certificate uses BDF
        from ``s >= adams_below_s`` on.
    seed_half_period : float
        Guessed scaled half period of the seed cycle (default 20; the first return
        is searched over ``return_horizon`` times it; the folds of Fig. 4.5 have
        8-15).
    adams_below_s : float
        Below this ``s = a sqrt(K2)`` the fine iterations use ``coarse_multistep``
        too (default 1.2: Adams certifies every fold of the Fig. 4.5 grid up to
        ``s = 1``, measured, and fails at ``s = 2``).
    """

    reltol: float = 1e-11
    coarse_reltol: float = 1e-8
    coarse_switch: float = 1e-4
    newton_tol: float = 1e-7
    max_iter: int = 20
    max_backtracks: int = 10
    h0: float = 1.0
    h_max: float = 2.0
    h_min: float = 1e-3
    grow: float = 1.5
    check_grid: int = 400
    seed_gap: float = 0.08
    gain_margin: float = 1e-5
    return_horizon: float = 1.5
    tangent_max: float = 20.0
    multistep: str = "bdf"
    coarse_multistep: str = "adams"
    adams_below_s: float = 1.2
    seed_half_period: float = 20.0
    cycle_tol: float = 1e-6
    cycle_max_iter: int = 12
    heteroclinic_start: bool = True

    def __post_init__(self) -> None:
        for name in ("reltol", "coarse_reltol", "coarse_switch", "newton_tol", "h0", "h_max",
                     "h_min", "seed_gap", "gain_margin", "return_horizon",
                     "tangent_max", "cycle_tol", "adams_below_s", "seed_half_period"):
            check_positive(name, getattr(self, name), what="a fold-curve setting")
        for name in ("max_iter", "max_backtracks", "cycle_max_iter"):
            check_int(name, getattr(self, name), minimum=1, what="a fold-curve setting")
        check_int("check_grid", self.check_grid, minimum=16, what="the half-period check grid")
        for name in ("multistep", "coarse_multistep"):
            if getattr(self, name) not in ("adams", "bdf"):
                raise ParameterError(name, f"{name} must be 'adams' or 'bdf' (got "
                                     f"{getattr(self, name)!r})", getattr(self, name))
        if not self.grow >= 1.0:
            raise ParameterError("grow", f"grow must be >= 1 (got {self.grow!r})", self.grow)
        if not self.h_min <= self.h0 <= self.h_max:
            raise ParameterError("h0", f"need h_min <= h0 <= h_max (got h_min={self.h_min!r}, "
                                 f"h0={self.h0!r}, h_max={self.h_max!r})", self.h0)


@functools.lru_cache(maxsize=None)
def _residual_and_jacobian(reltol: float, multistep: str) -> ca.Function:
    """``fold_rj(z, p) -> (r, J)`` from one CVODES run with forward sensitivities."""
    f = fold_system_function(reltol, multistep)
    z = ca.MX.sym("z", 3)
    p = ca.MX.sym("p", 2)
    r = f(z=z, p=p)["r"]
    return ca.Function("fold_rj", [z, p], [r, ca.jacobian(r, z)], ["z", "p"], ["r", "J"])


def _eval(fun: ca.Function, z: np.ndarray, p: np.ndarray):
    if not (z[0] < math.log(math.pi) and z[1] > 0 and z[2] < 8.0):
        return None, None
    try:
        out = fun(z=z, p=p)
    except RuntimeError:            # CVODES failure (e.g. an orbit far off the cycle)
        return None, None
    r = np.asarray(out["r"]).ravel()
    if not np.all(np.isfinite(r)):
        return None, None
    return r, np.asarray(out["J"])


@functools.lru_cache(maxsize=None)
def _tangent_function(reltol: float, multistep: str) -> ca.Function:
    """``fold_tangent(z, p) -> (dz_dlogs)``: the tangent of the fold curve in ``log s``,
    ``J_z dz = -s dr/ds`` (implicit function theorem on the fold system)."""
    f = fold_system_function(reltol, multistep)
    z = ca.MX.sym("z", 3)
    p = ca.MX.sym("p", 2)
    r = f(z=z, p=p)["r"]
    t = -ca.solve(ca.jacobian(r, z), p[0] * ca.jacobian(r, p)[:, 0])
    return ca.Function("fold_tangent", [z, p], [t], ["z", "p"], ["dz_dlogs"])


@functools.lru_cache(maxsize=None)
def _cycle_rj(reltol: float, multistep: str) -> ca.Function:
    """``cycle_rj(w, p) -> (r, J)``: the cycle of fixed amplitude, ``w = (K1, log t*)``,
    ``p = (a, K2, u)``; rows 1-2 of the fold system and their 2x2 Jacobian, from the
    2-state flow alone (no variational states: half the cost of the fold system)."""
    x = ca.SX.sym("x", 2)
    q = ca.SX.sym("q", 4)          # a, K1, K2, t_half
    rhs = ca.vertcat(x[1], -q[0] * x[1]**3 + q[1] * x[1] - q[2] * ca.sin(x[0]))
    integ = ca.integrator("cycle_cvodes", "cvodes", {"x": x, "p": q, "ode": q[3] * rhs},
                          0.0, 1.0, _cvodes_options(reltol, multistep))
    w = ca.MX.sym("w", 2)
    p = ca.MX.sym("p", 3)
    th0 = ca.pi - ca.exp(p[2])
    xf = integ(x0=ca.vertcat(th0, 0), p=ca.vertcat(p[0], w[0], p[1], ca.exp(w[1])))["xf"]
    r = ca.vertcat(xf[1], xf[0] + th0)
    return ca.Function("cycle_rj", [w, p], [r, ca.jacobian(r, w)], ["w", "p"], ["r", "J"])


def _eval_cycle(fun, w, p):
    if not (w[0] > 0 and w[1] < 8.0):
        return None, None
    try:
        out = fun(w=w, p=p)
    except RuntimeError:
        return None, None
    r = np.asarray(out["r"]).ravel()
    if not np.all(np.isfinite(r)):
        return None, None
    return r, np.asarray(out["J"])


def _damped_newton(coarse, fine, evaluate, z, p, options, tol=None, max_iter=None):
    """Damped Newton, residual and Jacobian from one call; coarse then fine tolerance."""
    tol = options.newton_tol if tol is None else tol
    max_iter = options.max_iter if max_iter is None else max_iter
    fun = coarse
    r, J = evaluate(fun, z, p)
    if r is None:
        return z, None, 0, "bad_start"
    it = 0
    while True:
        res = float(np.max(np.abs(r)))
        if fun is not fine and res < options.coarse_switch:
            fun = fine
            r, J = evaluate(fun, z, p)
            if r is None:
                return z, None, it, "integrator_failure"
            res = float(np.max(np.abs(r)))
        if res <= tol and fun is fine:
            return z, r, it, "converged"
        if it >= max_iter:
            return z, r, it, "max_iteration_reached"
        try:
            dz = -np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return z, r, it, "singular_jacobian"
        it += 1
        lam = 1.0
        for _ in range(options.max_backtracks):
            r_t, J_t = evaluate(fun, z + lam * dz, p)
            if r_t is not None and np.max(np.abs(r_t)) < (1.0 - 1e-4 * lam) * res:
                z, r, J = z + lam * dz, r_t, J_t
                break
            lam *= 0.5
        else:
            if fun is not fine:     # stalled on the coarse tolerance's noise floor
                fun = fine
                r, J = evaluate(fun, z, p)
                if r is None:
                    return z, None, it, "integrator_failure"
                continue
            return z, r, it, "line_search_failed"


def _first_return_time(s: float, K2: float, z: np.ndarray, options: FoldCurveOptions):
    """First ``omega = 0`` return of the orbit from ``(theta_0, 0)`` at the start gain,
    sampled on ``check_grid`` points of ``return_horizon`` times the guessed half period
    (coarse tolerance) and interpolated linearly; None if it does not return."""
    th0, K1, T = math.pi - math.exp(z[0]), float(z[1]), options.return_horizon * math.exp(z[2])
    try:
        grid = _half_period_grid(options.coarse_reltol, options.check_grid,
                                  options.coarse_multistep)
        traj = np.asarray(grid(
            x0=[th0, 0, 1, 0], p=[s, K1, K2, T])["xf"])
    except RuntimeError:
        return None
    w = traj[1]
    up = np.nonzero((w >= 0.0) | (np.abs(traj[0]) > math.pi))[0]
    if not up.size or abs(traj[0, up[0]]) > math.pi or up[0] == 0:
        return None
    k = up[0]
    dt = T / options.check_grid
    t_k = (k + 1) * dt           # the grid excludes t = 0
    return float(t_k - dt * w[k] / (w[k] - w[k - 1]))


def _fine_multistep(s: float, options: FoldCurveOptions) -> str:
    return options.multistep if s >= options.adams_below_s else options.coarse_multistep


def fold_newton_damped(s: float, z0, options: FoldCurveOptions | None = None,
                       K2: float = 1.0, fixed_amplitude_first: bool = False) -> FoldPoint:
    """Fold of the symmetric cycles of Eq. 4.12 at ``(a = s, K2)`` by damped Newton.

    Parameters
    ----------
    s : float
        Cubic damping ``a`` [s] (the scaled ``a sqrt(K2)`` when ``K2 = 1``).
    z0 : array_like, shape (3,)
        Start ``(log(pi - theta_0), K1, log t*)``.
    options : FoldCurveOptions, optional
    K2 : float
        Heading gain [1/s^2] (default 1, the scaled problem).
    fixed_amplitude_first : bool
        First solve the 2x2 cycle system at the amplitude of ``z0`` (well
        conditioned; a gain start below the cycle's gain returns short of
        ``-theta_0`` instead of spinning), then the 3x3 fold system from that
        cycle (default False).

    Returns
    -------
    FoldPoint
        ``success`` only with the certificate (fine-tolerance residual below
        ``newton_tol``, a first half return of a librating cycle).
    """
    options = options or FoldCurveOptions()
    check_positive("a", s, what="cubic damping (a sqrt(K2) in the scaled problem)")
    check_positive("K2", K2, what="heading gain in 1/s^2, Eq. 4.12")
    z = np.asarray(z0, dtype=float).copy()
    if not (z.shape == (3,) and np.all(np.isfinite(z)) and z[0] < math.log(math.pi)
            and z[1] > 0 and z[2] < 8.0):
        return FoldPoint(False, "bad_start", f"the start z0={z.tolist()} is not admissible "
                         "(need log(pi - theta_0) < log(pi), K1 > 0, log t* < 8)",
                         math.nan, math.nan, math.nan, math.inf, 0)
    it0 = 0
    if fixed_amplitude_first:
        pc = np.array([s, K2, z[0]])
        t_ret = _first_return_time(s, K2, z, options)
        if t_ret is not None:
            z[2] = math.log(t_ret)
        cyc = _cycle_rj(options.coarse_reltol, options.coarse_multistep)
        w, rc, it0, st = _damped_newton(cyc, cyc, _eval_cycle, z[1:], pc, options,
                                        tol=options.cycle_tol, max_iter=options.cycle_max_iter)
        if st != "converged":
            res = float(np.max(np.abs(rc))) if rc is not None else math.inf
            return FoldPoint(False, st, f"no cycle of amplitude {math.pi - math.exp(z[0]):.6g}: "
                             f"residual {res:.2e} ({st} after {it0} iterations)",
                             math.nan, math.nan, math.nan, res, it0)
        z[1:] = w
    p = np.array([s, K2])
    fine_method = _fine_multistep(s * math.sqrt(K2), options)
    z, r, it, status = _damped_newton(
        _residual_and_jacobian(options.coarse_reltol, options.coarse_multistep),
        _residual_and_jacobian(options.reltol, fine_method), _eval, z, p, options)
    it += it0
    res = float(np.max(np.abs(r))) if r is not None else math.inf
    th0, K1, T = math.pi - math.exp(z[0]), float(z[1]), math.exp(z[2])
    why = []
    if status != "converged":
        why.append(f"residual {res:.2e} > newton_tol {options.newton_tol:.1e} ({status} after "
                   f"{it} iterations)")
    else:
        # at the fine tolerance: next to the saddle (s = 2) the coarse Adams orbit errs
        # enough to flip the sign of omega at the grid points next to t* (measured)
        grid = _half_period_grid(options.reltol, options.check_grid, fine_method)
        traj = np.asarray(grid(
            x0=[th0, 0, 1, 0], p=[s, K1, K2, T])["xf"])
        if np.any(traj[1] >= 0.0) or np.any(np.abs(traj[0]) > math.pi):
            why.append("not a first half return (omega changes sign or |theta| > pi "
                       "before t*: the zero belongs to a spinning or multi-turn orbit)")
    ok = not why
    msg = (f"fold K1={K1:.10g} at theta0={th0:.8g}, t*={T:.6g} s; residual {res:.1e} "
           f"after {it} damped Newton iterations") if ok else "; ".join(why)
    return FoldPoint(ok, status, msg, K1, th0, T, res, it)


def _z(fp: FoldPoint) -> np.ndarray:
    return np.array([math.log(math.pi - fp.theta0), fp.K1, math.log(fp.t_half)])


def _predict(z0: np.ndarray, t0, step: float) -> np.ndarray:
    """Linear tangent predictor in ``log s``.  ``g`` is concave in ``log s`` here, so the
    predicted gain lies below the fold's (the safe side: a log-log predictor overshoots
    the cycle's gain at the predicted amplitude and the corrector fails, measured)."""
    return z0.copy() if t0 is None else z0 + step * t0


def _tangent(s: float, fp: FoldPoint, options: FoldCurveOptions):
    """Tangent ``dz/d log s`` at a converged fold (None if the solve fails)."""
    try:
        tan = _tangent_function(options.reltol, _fine_multistep(s, options))
        t = np.asarray(tan(z=_z(fp), p=[s, 1.0])["dz_dlogs"]).ravel()
    except RuntimeError:
        return None
    # a tangent this steep means the fold system is nearly singular there: no prediction
    return t if np.all(np.isfinite(t)) and np.max(np.abs(t)) < options.tangent_max else None


def _heteroclinic(s: float, guess: float, options: FoldCurveOptions) -> float:
    """Heteroclinic gain of the scaled Eq. 4.12 at ``s`` to ``gain_margin / 2`` relative
    (the start then lies below it after the margin is taken off); the guess itself if
    the connection is not found."""
    from workbench.periodic.global_bifurcation import BoundaryOptions, k1_max_by_connection

    tol = 0.5 * options.gain_margin * guess
    try:
        return k1_max_by_connection(s, 1.0, BoundaryOptions(k1_tol=tol, bracket_rel=0.02),
                                    k1_guess=guess if guess > 0 else None)
    except (RuntimeError, ValueError):
        return guess


def _seed(s: float, options: FoldCurveOptions) -> FoldPoint:
    """A fold at ``s`` from scratch.

    Fast path: the heteroclinic gain (just below the fold, errata E4.8) at the
    amplitude ``pi - seed_gap``, the first return found on a grid of
    ``return_horizon * seed_half_period``, then the 2x2 starter and the fold Newton.
    Fallback: the cycle of that amplitude by the bracketed half-return Newton
    (:func:`~workbench.periodic.cycle_fold.cycle_gain`), then the fold Newton.
    """
    from workbench.periodic.cycle_fold import NoReturnError, cycle_gain, half_return
    from workbench.periodic.global_bifurcation import BoundaryOptions, k1_max_by_connection

    bopts = BoundaryOptions()
    th = math.pi - options.seed_gap
    try:
        k_het = k1_max_by_connection(s, 1.0, BoundaryOptions(k1_tol=1e-7))
    except RuntimeError as exc:
        return FoldPoint(False, "no_seed", f"no heteroclinic gain at s={s:g}: {exc}",
                         math.nan, math.nan, math.nan, math.inf, 0)
    fast = fold_newton_damped(s, [math.log(options.seed_gap), k_het * (1 - options.gain_margin),
                                  math.log(options.seed_half_period)], options,
                              fixed_amplitude_first=True)
    if fast.success:
        return fast
    try:
        k1, _ = cycle_gain(s, 1.0, th, k_het, bopts, tol=1e-8)
        t_half = half_return(s, k1, 1.0, th, bopts)[3]
    except (RuntimeError, NoReturnError) as exc:
        return FoldPoint(False, "no_seed", f"no seed cycle at s={s:g}: {exc} (fast path: "
                         f"{fast.message})", math.nan, math.nan, math.nan, math.inf, 0)
    return fold_newton_damped(s, [math.log(options.seed_gap), k1, math.log(t_half)], options)


def fold_curve(s_values, options: FoldCurveOptions | None = None) -> dict[float, FoldPoint]:
    """The fold ``g(s)`` of the scaled Eq. 4.12 (``K2 = 1``, ``a = s``) at every ``s``.

    Parameters
    ----------
    s_values : iterable of float
        Scaled damping values ``a sqrt(K2) > 0`` (any order, repeats allowed).
    options : FoldCurveOptions, optional

    Returns
    -------
    dict
        ``{s: FoldPoint}`` for each distinct ``s``.  After a failed step the
        remaining targets are reported as failed with the reason (never
        extrapolated).

    Notes
    -----
    Continuation from the smallest ``s`` upward in ``log s``: tangent predictor
    (implicit function theorem on the fold system), damped Newton corrector
    started at the predicted amplitude (:func:`fold_newton_damped` with
    ``fixed_amplitude_first``).  When the first prediction of a target fails the
    target is seeded afresh (:func:`_seed`); only then is the step halved.  The
    step grows by ``grow`` after a point that took at most 4 iterations.
    """
    options = options or FoldCurveOptions()
    targets = sorted({float(s) for s in s_values})
    for s in targets:
        check_positive("s_values", s, what="a sqrt(K2), the scaled damping")
    out: dict[float, FoldPoint] = {}
    if not targets:
        return out
    first = _seed(targets[0], options)
    out[targets[0]] = first
    if not first.success:
        for s in targets[1:]:
            out[s] = FoldPoint(False, "no_seed", f"seed failed: {first.message}",
                               math.nan, math.nan, math.nan, math.inf, 0)
        return out
    hist = [(math.log(targets[0]), _z(first), _tangent(targets[0], first, options))]
    h = options.h0
    for k, s_t in enumerate(targets[1:], start=1):
        sig_t = math.log(s_t)
        fp = None
        reseeded = False
        while True:
            sig0, z0, t0 = hist[-1]
            step = min(h, sig_t - sig0)
            zp = _predict(z0, t0, step)
            k_start = zp[1]
            if options.heteroclinic_start:
                k_start = _heteroclinic(math.exp(sig0 + step), zp[1], options)
            zp = np.array([zp[0], k_start * (1.0 - options.gain_margin), zp[2]])
            trial = fold_newton_damped(math.exp(sig0 + step), zp, options,
                                       fixed_amplitude_first=True)
            if trial.success:
                last = step == sig_t - sig0 and s_t == targets[-1]   # no step follows
                tan = None if last else _tangent(math.exp(sig0 + step), trial, options)
                hist.append((sig0 + step, _z(trial), tan))
                if trial.iterations <= 4:
                    h = min(options.h_max, h * options.grow)
                if step == sig_t - sig0:
                    fp = trial
                    break
                continue
            if not reseeded:
                # a fresh start at the target (bracketed cycle, then the fold) before
                # shrinking the step
                reseeded = True
                trial = _seed(s_t, options)
                if trial.success:
                    tan = None if s_t == targets[-1] else _tangent(s_t, trial, options)
                    hist.append((sig_t, _z(trial), tan))
                    fp = trial
                    break
            h *= 0.5
            if h < options.h_min:
                fp = FoldPoint(False, "continuation_failed",
                               f"s={s_t:g}: step in log s fell below h_min={options.h_min:g} "
                               f"from s={math.exp(sig0):g} ({trial.message})",
                               math.nan, math.nan, math.nan, math.inf, 0)
                break
        out[s_t] = fp
        if not fp.success:
            for s in targets[k + 1:]:
                out[s] = FoldPoint(False, "continuation_failed", fp.message,
                                   math.nan, math.nan, math.nan, math.inf, 0)
            break
    return out


def boundary_from_fold_curve(a_values, K2_values, options: FoldCurveOptions | None = None,
                             rel_merge: float = 1e-12) -> list[dict]:
    """The Fig. 4.5 map ``K1_max(a, K2) = sqrt(K2) g(a sqrt(K2))`` from one fold curve.

    Parameters
    ----------
    a_values, K2_values : sequence of float
        Rows and columns of the map.
    options : FoldCurveOptions, optional
    rel_merge : float
        Cells whose ``s = a sqrt(K2)`` agree to this relative tolerance share one
        curve point (default 1e-12, rounding only).

    Returns
    -------
    list of dict
        Row-major cells: ``a``, ``K2``, ``s``, ``K1_fold``, ``theta0_fold``,
        ``t_half``, ``residual``, ``iterations``, ``success``, ``message``.
    """
    cells = [(float(a), float(K2)) for a in a_values for K2 in K2_values]
    for a, K2 in cells:
        check_positive("a_values", a, what="cubic damping m l^2/(b d) in s, Eq. 4.12")
        check_positive("K2_values", K2, what="heading gain in 1/s^2, Eq. 4.12")
    reps: list[float] = []
    for s in sorted(a * math.sqrt(K2) for a, K2 in cells):
        if not reps or s > reps[-1] * (1.0 + rel_merge):
            reps.append(s)
    curve = fold_curve(reps, options)

    def rep(s):
        return min(reps, key=lambda r: abs(r - s))

    out = []
    for a, K2 in cells:
        s = a * math.sqrt(K2)
        fp = curve[rep(s)]
        q = math.sqrt(K2)
        out.append({"a": a, "K2": K2, "s": s, "K1_fold": fp.K1 * q, "theta0_fold": fp.theta0,
                    "t_half": fp.t_half / q, "residual": fp.residual,
                    "iterations": fp.iterations, "success": fp.success, "message": fp.message})
    return out
