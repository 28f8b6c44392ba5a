"""The whole Fig. 4.5 map as one curve: the fold of cycles of Eq. 4.12 in ``s = a sqrt(K2)``.

Scaling invariant (exact).  With ``tau = sqrt(K2) t`` and ``' = d/dtau``,
``omega = dtheta/dt = sqrt(K2) theta'`` and Eq. 4.12
``theta_tt = -a omega^3 + K1 omega - K2 sin(theta)`` becomes, after division by ``K2``,

    theta'' = -(a sqrt(K2)) theta'^3 + (K1 / sqrt(K2)) theta' - sin(theta).

So the phase portrait in ``(theta, theta')`` depends on ``s = a sqrt(K2)`` and
``k = K1 / sqrt(K2)`` only, and every boundary of the ``(a, K2)`` map is one
function: ``K1_max(a, K2) = sqrt(K2) g(a sqrt(K2))``, with the amplitude
``theta_0`` unchanged and the half period ``t* = tau* / sqrt(K2)``.  The map is
computed as points of the single curve ``g(s)`` (the fold of the symmetric
cycles, errata E4.8) by natural continuation in ``log s``.

Fold system (quarter orbits).  A symmetric cycle with turning point
``(theta_0, 0)`` is made of two quarter orbits that start there: forward in time
to the crossing ``theta = 0`` (``omega = omega_f < 0``) and backward in time to
the crossing ``theta = 0`` (``omega = omega_b > 0``); by the symmetry
``(theta, omega) -> (-theta, -omega)`` the cycle closes iff ``omega_f + omega_b = 0``.
Eq. 4.12 is planar, so the nontrivial Floquet multiplier of a cycle is
``exp(oint div f dt)`` with ``div f = K1 - 3 a omega^2``, and the fold of cycles
(multiplier 1) is ``oint div f dt = 0`` -- on the symmetric cycle, twice the sum
of the two quarter integrals.  With the unknowns
``z = (log(pi - theta_0), K1, log T_f, log T_b)`` the fold is the regular zero of

    theta_f(T_f) = 0,  theta_b(T_b) = 0,  omega_f + omega_b = 0,
    (q_f + q_b) / K1 = 0,     q = integral of div f over each quarter,

four smooth equations whose Jacobian needs first-order sensitivities only
(variational equations integrated as states by
:func:`~workbench.numeric.sensitivity.with_sensitivities`, docs/numerics.md; Eq.
4.12 itself is the sleigh model's ``pendulum_function``).  Both quarter orbits
*leave* the saddle's neighbourhood and end at a transversal crossing, so the
system is well conditioned in ``log(pi - theta_0)`` (the half-return
formulation, kept as a reference method in ``tests/periodic_references.py``,
ends next to the opposite saddle and needs second-order sensitivities).  In
reverse time the cubic damping is a cubic anti-damping whose solutions blow up
in finite time past the crossing, so the backward quarter runs in the time
``sigma`` with ``dtau/dsigma = 1/(1 + a omega^2)`` (same orbit, bounded growth);
its physical duration is integrated alongside.

Seed: for ``s -> 0`` the fold tends to the separatrix of the pendulum and the
Melnikov balance ``K1 oint omega^2 dt = a oint omega^4 dt`` on it gives
``g(s) ~ 8 s / 3``; the curve is seeded there, at ``min(s, seed_s)``, with the
quarter period of the conservative pendulum (``K(sin^2(theta_0/2))``) as the
durations, and continued upward with the tangent predictor of the implicit
function theorem (``J_z dz = -s dr/ds``, from the same call as the residual).
Every point carries a certificate (residual, both quarters monotone with a first
crossing, ``0 < theta < theta_0 < pi``).

Range (measured): every point from ``s = 1e-3`` to ``s = 17`` is certified; the
Jacobian's condition number grows from 40-200 (``s <= 2``) to ~2e6 (``s = 16``, fold
0.032 rad short of the saddle) and beyond ``s ~ 19`` the corrector fails, which is
reported as a failed point (the Fig. 4.5 grid has ``s <= 2``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.special import ellipk

from workbench.models.sleigh import pendulum_function
from workbench.numeric.sensitivity import MULTISTEP_METHODS, cvodes_options, with_sensitivities
from workbench.params import ParameterError, check_int, check_positive
from workbench.results import Result

__all__ = [
    "FoldCurveOptions",
    "FoldPoint",
    "quarter_fold_function",
    "fold_by_quarter_orbits",
    "fold_curve",
    "boundary_from_fold_curve",
    "MELNIKOV_SLOPE",
]

#: ``g(s) / s`` as ``s -> 0``: ``oint omega^4 dt / oint omega^2 dt`` on the separatrix
#: ``omega = 2 cos(theta/2)`` of the scaled pendulum, ``(64/3) / 8``.
MELNIKOV_SLOPE = 8.0 / 3.0


@dataclass(frozen=True)
class FoldCurveOptions:
    """Numerical settings of the fold-curve continuation.

    Parameters
    ----------
    reltol : float
        CVODES relative and absolute tolerance (default 1e-10; the fold gain is
        then accurate to ~1e-10 over the Fig. 4.5 grid, measured against 1e-12).
    multistep : {"adams", "bdf"}
        CVODES method (default ``"adams"`` with functional iteration: Eq. 4.12 is
        not stiff and Adams is ~1.2x cheaper per call than BDF at 1e-10, measured).
    max_num_steps : int
        CVODES step limit per call (default 5000; a trial point whose quarter
        orbit would need more is rejected by the line search).
    newton_tol : float
        Infinity-norm tolerance on the four residuals (default 1e-9).
    max_iter : int
        Newton iterations per point (default 15; 2-5 are used on the grid).
    max_backtracks : int
        Step halvings of the line search per iteration (default 10).
    log_time_max : float
        Largest admissible ``log T`` of a quarter orbit (default 6: ``T < 403``
        scaled time units; the folds of Fig. 4.5 have ``T`` of 4-10).
    h_max, h_min : float
        Largest and smallest continuation step in ``log s`` (defaults 2 and 1e-3).
    grow : float
        Step growth factor after a successful step (default 2).
    seed_s : float
        The curve is seeded at ``min(s_min, seed_s)`` from ``g ~ 8 s / 3`` (default
        0.1, where that estimate is 2.4 % above the fold, inside Newton's basin).
    seed_gap : float
        ``pi - theta_0`` of the seed (default 0.08 rad; the folds lie 0.05-0.09 rad
        short of the saddle for ``s <= 2``).
    seed_retries : int
        Halvings of the seed's ``s`` when its Newton fails (default 4).
    check_grid : int
        Samples per quarter orbit of the certificate (default 200).
    """

    reltol: float = 1e-10
    multistep: str = "adams"
    max_num_steps: int = 5000
    newton_tol: float = 1e-9
    max_iter: int = 15
    max_backtracks: int = 10
    log_time_max: float = 6.0
    h_max: float = 2.0
    h_min: float = 1e-3
    grow: float = 2.0
    seed_s: float = 0.1
    seed_gap: float = 0.08
    seed_retries: int = 4
    check_grid: int = 200

    def __post_init__(self) -> None:
        for name in (
            "reltol",
            "newton_tol",
            "log_time_max",
            "h_max",
            "h_min",
            "seed_s",
            "seed_gap",
        ):
            check_positive(name, getattr(self, name), what="a fold-curve setting")
        for name in ("max_num_steps", "max_iter", "max_backtracks"):
            check_int(name, getattr(self, name), minimum=1, what="a fold-curve setting")
        check_int("seed_retries", self.seed_retries, minimum=0, what="a fold-curve setting")
        check_int("check_grid", self.check_grid, minimum=16, what="the certificate grid")
        if self.multistep not in MULTISTEP_METHODS:
            raise ParameterError(
                "multistep",
                f"multistep must be one of {list(MULTISTEP_METHODS)} (got {self.multistep!r})",
                self.multistep,
            )
        if not self.grow >= 1.0:
            raise ParameterError("grow", f"grow must be >= 1 (got {self.grow!r})", self.grow)
        if not self.h_min <= self.h_max:
            raise ParameterError(
                "h_min",
                f"need h_min <= h_max (got h_min={self.h_min!r}, h_max={self.h_max!r})",
                self.h_min,
            )
        if not self.seed_gap < math.pi:
            raise ParameterError(
                "seed_gap", f"seed_gap must be in (0, pi) (got {self.seed_gap!r})", self.seed_gap
            )


@dataclass(frozen=True)
class FoldPoint(Result):
    """One point of the fold curve (:func:`fold_by_quarter_orbits`, :func:`fold_curve`).

    Attributes
    ----------
    success : bool
        Converged and certified (module docstring).
    status, message : str
        Newton's outcome and a human-readable account.
    K1, theta0, t_half : float
        Fold gain [1/s], amplitude [rad] and half period [s].
    residual : float
        Infinity norm of the four residuals at the returned point.
    iterations : int
        Damped Newton iterations.
    """

    K1: float
    theta0: float
    t_half: float
    residual: float
    iterations: int


def _quarter_field() -> ca.Function:
    """Both quarter orbits as one vector field ``quarters(y, q) -> ydot`` on ``s in [0, 1]``.

    ``y = (theta_f, omega_f, q_f, theta_b, omega_b, q_b)``, ``q = (a, K1, K2, T_f, T_b)``;
    Eq. 4.12 is the sleigh model's :func:`~workbench.models.sleigh.pendulum_function` and
    ``div f`` its Jacobian's trace (CasADi AD).  The forward quarter runs in
    ``tau = T_f s``; the backward one in ``sigma = T_b s`` with ``dtau/dsigma =
    -1/(1 + a omega^2)`` (no finite-time blow-up in reverse time).
    """
    pend = pendulum_function()
    x2 = ca.SX.sym("x", 2)
    prm = ca.SX.sym("prm", 3)
    f2 = pend(x2, prm)
    div = ca.Function("pendulum_divergence", [x2, prm], [ca.trace(ca.jacobian(f2, x2))])
    y, q = ca.SX.sym("y", 6), ca.SX.sym("q", 5)
    a, T_f, T_b = q[0], q[3], q[4]
    xf, xb, pq = y[0:2], y[3:5], q[0:3]
    c = T_b / (1 + a * xb[1] ** 2)
    ydot = ca.vertcat(T_f * pend(xf, pq), T_f * div(xf, pq), -c * pend(xb, pq), c * div(xb, pq))
    return ca.Function("quarters", [y, q], [ydot], ["x", "p"], ["xdot"])


@functools.lru_cache(maxsize=None)
def _quarter_sensitivities():
    """The two quarters with d/d theta_0 (one seeded direction), d/dK1 and d/da, and the
    backward quarter's physical duration as a quadrature."""
    field = _quarter_field()
    y, q = ca.SX.sym("y", 6), ca.SX.sym("q", 5)
    duration = ca.Function("backward_duration", [y, q], [q[4] / (1 + q[0] * y[4] ** 2)])
    return with_sensitivities(field, n_directions=1, wrt_p=[1, 0], quadrature=duration)


def _quarter_cvodes_options(reltol: float, multistep: str, max_num_steps: int) -> dict:
    """CVODES options of both quarter-orbit integrators: a rejected Newton trial may fail
    to integrate, so the step limit is low and CVODES' own warnings are off."""
    return cvodes_options(
        reltol=reltol, multistep=multistep, max_num_steps=max_num_steps, quiet=True
    )


@functools.lru_cache(maxsize=None)
def quarter_fold_function(
    reltol: float = 1e-10, multistep: str = "adams", max_num_steps: int = 5000
) -> ca.Function:
    """``quarter_fold(z, p) -> (r, J, dr_da, t_half)``, built once per setting.

    ``z = (log(pi - theta_0), K1, log T_f, log T_b)``, ``p = (a, K2)``; ``r`` the four
    residuals of the module docstring, ``J = dr/dz`` and ``dr_da`` exact (variational
    equations of both quarters, :func:`~workbench.numeric.sensitivity.with_sensitivities`,
    integrated in one CVODES run), ``t_half`` the physical half period ``T_f + tau_b``.
    """
    sens = _quarter_sensitivities()
    integ = sens.integrator(
        "quarter_fold_cvodes", 1.0, _quarter_cvodes_options(reltol, multistep, max_num_steps)
    )
    z, p = ca.MX.sym("z", 4), ca.MX.sym("p", 2)
    gap = ca.exp(z[0])
    th0, k1, tf, tb = ca.pi - gap, z[1], ca.exp(z[2]), ca.exp(z[3])
    q = ca.vertcat(p[0], k1, p[1], tf, tb)
    seed = ca.DM([1, 0, 0, 1, 0, 0])
    zf = integ(x0=sens.initial(ca.vertcat(th0, 0, 0, th0, 0, 0), seed), p=q)["xf"]
    y, S, P = sens.split(zf)  # S: d/dtheta_0; P: d/dK1, d/da
    tau_b = sens.integrals(zf)[0]
    # d(end state)/d(log T) is the normalised field at the end (autonomous flow)
    d_logT = sens.rhs(y, q)
    D = ca.horzcat(-gap * S, P[:, 0])  # d y / d(log gap, K1)
    D_f = ca.horzcat(D[0:3, :], d_logT[0:3], ca.DM.zeros(3, 1))
    D_b = ca.horzcat(D[3:6, :], ca.DM.zeros(3, 1), d_logT[3:6])
    qsum = y[2] + y[5]
    r = ca.vertcat(y[0], y[3], y[1] + y[4], qsum / k1)
    dq = D_f[2, :] + D_b[2, :]
    J = ca.vertcat(
        D_f[0, :], D_b[0, :], D_f[1, :] + D_b[1, :], dq / k1 - ca.horzcat(0, qsum / k1**2, 0, 0)
    )
    da = P[:, 1]
    dr_da = ca.vertcat(da[0], da[3], da[1] + da[4], (da[2] + da[5]) / k1)
    return ca.Function(
        "quarter_fold", [z, p], [r, J, dr_da, tf + tau_b], ["z", "p"], ["r", "J", "dr_da", "t_half"]
    )


@functools.lru_cache(maxsize=None)
def _quarter_grid(reltol: float, multistep: str, n: int, max_num_steps: int) -> ca.Function:
    """Both quarter orbits (without sensitivities) on ``n - 1`` interior grid points."""
    field = _quarter_field()
    y, q = ca.SX.sym("y", 6), ca.SX.sym("q", 5)
    grid = list(np.linspace(0.0, 1.0, n + 1)[1:-1])
    return ca.integrator(
        "quarter_check",
        "cvodes",
        {"x": y, "p": q, "ode": field(y, q)},
        0.0,
        grid,
        _quarter_cvodes_options(reltol, multistep, max_num_steps),
    )


def _admissible(z: np.ndarray, options: FoldCurveOptions) -> bool:
    return bool(
        np.all(np.isfinite(z))
        and z[0] < math.log(math.pi)
        and z[1] > 0
        and z[2] < options.log_time_max
        and z[3] < options.log_time_max
    )


def _evaluate(z, p, options):
    """``(r, J, dr_da, t_half)`` at ``z``, or None (inadmissible, CVODES failure, non-finite)."""
    if not _admissible(z, options):
        return None
    fun = quarter_fold_function(options.reltol, options.multistep, options.max_num_steps)
    try:
        out = fun(z=z, p=p)
    except RuntimeError:  # CVODES failure (a trial far off the cycle)
        return None
    r = np.asarray(out["r"]).ravel()
    J = np.asarray(out["J"])
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        return None
    return r, J, np.asarray(out["dr_da"]).ravel(), float(out["t_half"])


def _certify(z, p, options) -> str | None:
    """None if both quarters are first crossings of a librating cycle, else the reason."""
    th0 = math.pi - math.exp(z[0])
    grid = _quarter_grid(
        options.reltol, options.multistep, options.check_grid, options.max_num_steps
    )
    try:
        traj = np.asarray(
            grid(x0=[th0, 0, 0, th0, 0, 0], p=[p[0], z[1], p[1], math.exp(z[2]), math.exp(z[3])])[
                "xf"
            ]
        )
    except RuntimeError as exc:
        return f"certificate integration failed ({str(exc).splitlines()[-1][:120]})"
    fwd_ok = np.all(traj[0] > 0) and np.all(traj[1] < 0)
    bwd_ok = np.all(traj[3] > 0) and np.all(traj[4] > 0)
    if not (fwd_ok and bwd_ok):
        return (
            "not a first crossing (a quarter orbit reaches theta = 0 or turns before "
            "its end: the zero belongs to another orbit)"
        )
    return None


def _newton(z, p, options):
    """Damped Newton from ``z``: ``(z, evaluation, iterations, status)``."""
    ev = _evaluate(z, p, options)
    if ev is None:
        return z, None, 0, "bad_start"
    for it in range(options.max_iter + 1):
        res = float(np.max(np.abs(ev[0])))
        if res <= options.newton_tol:
            return z, ev, it, "converged"
        if it == options.max_iter:
            break
        try:
            dz = -np.linalg.solve(ev[1], ev[0])
        except np.linalg.LinAlgError:
            return z, ev, it, "singular_jacobian"
        lam = 1.0
        for _ in range(options.max_backtracks):
            trial = _evaluate(z + lam * dz, p, options)
            if trial is not None and np.max(np.abs(trial[0])) < (1.0 - 1e-4 * lam) * res:
                z, ev = z + lam * dz, trial
                break
            lam *= 0.5
        else:
            return z, ev, it, "line_search_failed"
    return z, ev, options.max_iter, "max_iteration_reached"


def fold_by_quarter_orbits(
    a: float, K2: float, z0, options: FoldCurveOptions | None = None
) -> tuple[FoldPoint, np.ndarray, tuple | None]:
    """The fold of the symmetric cycles of Eq. 4.12 at ``(a, K2)`` from the start ``z0``.

    Parameters
    ----------
    a, K2 : float
        Cubic damping [s] and heading gain [1/s^2] of Eq. 4.12 (the scaled problem is
        ``a = s``, ``K2 = 1``).
    z0 : array_like, shape (4,)
        Start ``(log(pi - theta_0), K1, log T_f, log T_b)`` (quarter durations, the
        backward one in the reparametrised time).
    options : FoldCurveOptions, optional

    Returns
    -------
    (FoldPoint, z, evaluation)
        ``FoldPoint.success`` only with the certificate; ``z`` the last iterate;
        ``evaluation`` ``(r, J, dr_da, t_half)`` there (None if it failed).
    """
    options = options or FoldCurveOptions()
    check_positive("a", a, what="cubic damping m l^2/(b d) in s, Eq. 4.12")
    check_positive("K2", K2, what="heading gain in 1/s^2, Eq. 4.12")
    z = np.asarray(z0, dtype=float).copy()
    if z.shape != (4,) or not _admissible(z, options):
        return (
            FoldPoint(
                math.nan,
                math.nan,
                math.nan,
                math.inf,
                0,
                success=False,
                status="bad_start",
                message=f"the start z0={np.ravel(z).tolist()} is not admissible "
                "(need shape (4,), log(pi - theta_0) < log(pi), K1 > 0, "
                f"log T < log_time_max={options.log_time_max:g})",
            ),
            z,
            None,
        )
    p = np.array([a, K2], dtype=float)
    z, ev, it, status = _newton(z, p, options)
    res = float(np.max(np.abs(ev[0]))) if ev is not None else math.inf
    why = None
    if status != "converged":
        why = (
            f"residual {res:.2e} > newton_tol {options.newton_tol:.1e} ({status} after "
            f"{it} damped Newton iterations)"
        )
    else:
        why = _certify(z, p, options)
    th0, K1 = math.pi - math.exp(z[0]), float(z[1])
    t_half = ev[3] if ev is not None else math.nan
    if why is None:
        msg = (
            f"fold K1={K1:.10g} at theta0={th0:.8g}, t*={t_half:.6g} s; residual "
            f"{res:.1e} after {it} damped Newton iterations"
        )
        return FoldPoint(K1, th0, t_half, res, it, status=status, message=msg), z, ev
    return FoldPoint(K1, th0, t_half, res, it, success=False, status=status, message=why), z, ev


def _seed_start(s: float, options: FoldCurveOptions) -> np.ndarray:
    gap = options.seed_gap
    t_quarter = float(ellipk(math.sin(0.5 * (math.pi - gap)) ** 2))
    return np.array([math.log(gap), MELNIKOV_SLOPE * s, math.log(t_quarter), math.log(t_quarter)])


def _tangent(s: float, ev) -> np.ndarray | None:
    """``dz/d log s = -J^-1 s dr/da`` at a converged point (scaled problem, ``a = s``)."""
    try:
        t = -np.linalg.solve(ev[1], s * ev[2])
    except np.linalg.LinAlgError:
        return None
    return t if np.all(np.isfinite(t)) else None


def _failed(msg: str) -> FoldPoint:
    return FoldPoint(
        math.nan,
        math.nan,
        math.nan,
        math.inf,
        0,
        success=False,
        status="continuation_failed",
        message=msg,
    )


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
        ``{s: FoldPoint}`` for each distinct ``s``.  After a failed step the remaining
        targets are reported as failed with the reason (never extrapolated).

    Notes
    -----
    Seeded at ``min(s_min, seed_s)`` (module docstring), then natural continuation
    upward in ``log s``: tangent predictor, damped Newton corrector, the step halved
    after a failed corrector (down to ``h_min``) and grown by ``grow`` after a success.
    """
    options = options or FoldCurveOptions()
    targets = sorted({float(s) for s in s_values})
    for s in targets:
        check_positive("s_values", s, what="a sqrt(K2), the scaled damping")
        if not math.isfinite(s):
            raise ParameterError("s_values", f"s_values must be finite (got {s!r})", s)
    out: dict[float, FoldPoint] = {}
    if not targets:
        return out
    s0 = min(targets[0], options.seed_s)
    for _ in range(options.seed_retries + 1):
        fp, z, ev = fold_by_quarter_orbits(s0, 1.0, _seed_start(s0, options), options)
        if fp.success:
            break
        s0 *= 0.5
    if not fp.success:
        for s in targets:
            out[s] = _failed(f"no seed down to s={s0:g}: {fp.message}")
        return out
    sig, tan = math.log(s0), _tangent(s0, ev)
    if s0 == targets[0]:
        out[s0] = fp
    h = options.h_max
    for k, s_t in enumerate(targets):
        if s_t in out:
            continue
        sig_t = math.log(s_t)
        while sig < sig_t:
            step = min(h, sig_t - sig)
            s_new = s_t if step == sig_t - sig else math.exp(sig + step)
            zp = z + step * tan if tan is not None else z
            trial, z_new, ev_new = fold_by_quarter_orbits(s_new, 1.0, zp, options)
            if trial.success:
                sig, z, ev, fp = (sig_t if s_new == s_t else sig + step), z_new, ev_new, trial
                tan = _tangent(s_new, ev)
                h = min(options.h_max, step * options.grow)
                continue
            h = 0.5 * step
            if h < options.h_min:
                fp = _failed(
                    f"s={s_t:g}: step in log s fell below h_min={options.h_min:g} "
                    f"from s={math.exp(sig):g} ({trial.message})"
                )
                break
        out[s_t] = fp
        if not fp.success:
            for s in targets[k + 1 :]:
                out[s] = _failed(fp.message)
            break
    return out


def boundary_from_fold_curve(
    a_values, K2_values, options: FoldCurveOptions | None = None, rel_merge: float = 1e-12
) -> list[dict]:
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
        out.append(
            {
                "a": a,
                "K2": K2,
                "s": s,
                "K1_fold": fp.K1 * q,
                "theta0_fold": fp.theta0,
                "t_half": fp.t_half / q,
                "residual": fp.residual,
                "iterations": fp.iterations,
                "success": fp.success,
                "message": fp.message,
            }
        )
    return out
