"""The fold of symmetric cycles of Eq. 4.12 as one Newton system (CasADi rootfinder).

The boundary of Fig. 4.5 is a fold (saddle-node) of the symmetric librating
cycles (errata E4.8).  A symmetric cycle through ``(theta_0, 0)`` reaches
``(-theta_0, 0)`` at its half period ``t*``; at the fold the half-return
displacement ``D = theta(t*) + theta_0`` also has ``dD/dtheta_0 = 0``.  Because
``theta' = omega = 0`` at the return, the event-time correction of
``dD/dtheta_0`` vanishes and the fold is the regular zero of three smooth
equations in three unknowns, with the half period an unknown instead of an
event:

    omega(t*)        = 0        (half return)
    theta(t*) + theta_0 = 0     (symmetric cycle)
    xi_theta(t*) + 1  = 0       (fold: dD/dtheta_0 = 0)

where ``xi = dx/dtheta_0`` solves the variational equation from ``(1, 0)``.
The unknowns are ``u = log(pi - theta_0)`` (near the saddle the return map
varies like ``log(pi - theta_0)``), ``K1`` and ``log t*``.  State and
variational equation are integrated together by one CVODES run on the
normalised time ``s in [0, 1]``; CasADi's ``rootfinder`` (Newton with the exact
Jacobian, i.e. second-order sensitivities of that run) solves the system.
Everything is built once per process and reused for every ``(a, K2)``.

A zero of the system is accepted only with a certificate: residual below the
tolerance, ``0 < theta_0 < pi`` and ``omega < 0`` on the whole open half period
(the return at ``t*`` is the *first* one, not a later crossing of a trajectory
that spun over the saddle).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import check_int, check_positive

__all__ = ["FoldOptions", "FoldPoint", "fold_system_function", "fold_point"]


@dataclass(frozen=True)
class FoldOptions:
    """Numerical settings of the fold-point Newton.

    Parameters
    ----------
    reltol : float
        CVODES relative and absolute tolerance of the state + variational run
        (default 1e-11; the fold gain is then accurate to ~1e-9).
    newton_tol : float
        Infinity-norm tolerance on the three residuals (default 1e-7).  The
        residual ``xi_theta + 1`` has a noise floor of ~1e-9..3e-8 at
        ``reltol = 1e-11`` (the variational solution is amplified by the
        passage near the saddle), while ``K1`` is then already converged to
        ~1e-12 (quadratic convergence, the gain is the well-conditioned unknown).
    max_iter : int
        Newton iterations per fold (default 15).
    check_grid : int
        Samples of the half period on which ``omega < 0`` is verified (default 400).
    start_gap : float
        ``pi - theta_0`` of the first guess when none is given (default 0.08 rad;
        the folds of Fig. 4.5 lie 0.01-0.09 rad short of the saddle).
    """

    reltol: float = 1e-11
    newton_tol: float = 1e-7
    max_iter: int = 15
    check_grid: int = 400
    start_gap: float = 0.08

    def __post_init__(self) -> None:
        check_positive("reltol", self.reltol, what="the CVODES tolerance of the fold Newton")
        check_positive("newton_tol", self.newton_tol, what="the fold Newton tolerance")
        check_int("max_iter", self.max_iter, minimum=1, what="the fold Newton iterations")
        check_int("check_grid", self.check_grid, minimum=16, what="the half-period check grid")
        check_positive("start_gap", self.start_gap, what="pi - theta_0 of the first guess")


@dataclass(frozen=True)
class FoldPoint:
    """Result of :func:`fold_point`.

    Attributes
    ----------
    success : bool
        Converged and certified (see module docstring).
    status, message : str
        Rootfinder status and a human-readable account.
    K1, theta0, t_half : float
        Fold gain [1/s], amplitude [rad] and half period [s].
    residual : float
        Infinity norm of the three residuals at the returned point.
    iterations : int
        Newton iterations reported by the rootfinder.
    """

    success: bool
    status: str
    message: str
    K1: float
    theta0: float
    t_half: float
    residual: float
    iterations: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _augmented_ode():
    y = ca.SX.sym("y", 4)          # theta, omega, xi_theta, xi_omega
    q = ca.SX.sym("q", 4)          # a, K1, K2, t_half
    th, w, xt, xw = y[0], y[1], y[2], y[3]
    a, K1, K2, T = q[0], q[1], q[2], q[3]
    rhs = ca.vertcat(w, -a * w**3 + K1 * w - K2 * ca.sin(th),
                     xw, (-3 * a * w**2 + K1) * xw - K2 * ca.cos(th) * xt)
    return y, q, T * rhs


MULTISTEP_METHODS = ("bdf", "adams")


def _cvodes_options(reltol: float, multistep: str) -> dict:
    """CVODES options: BDF with Newton iteration, or Adams with functional iteration (the
    pendulum is not stiff: Adams is ~3x cheaper per residual + Jacobian at 1e-11, measured
    in benchmarks/bench_sleigh.py)."""
    if multistep not in MULTISTEP_METHODS:
        raise ValueError(f"multistep must be one of {MULTISTEP_METHODS} (got {multistep!r})")
    return {"reltol": reltol, "abstol": reltol, "max_num_steps": 20_000,
            "linear_multistep_method": multistep,
            "nonlinear_solver_iteration": "newton" if multistep == "bdf" else "functional"}


@functools.lru_cache(maxsize=None)
def fold_system_function(reltol: float = 1e-11, multistep: str = "bdf") -> ca.Function:
    """The residual ``fold_residual(z, p) -> (r)`` with ``z = (u, K1, log t*)``, ``p = (a, K2)``.

    ``multistep`` is the CVODES method, ``"bdf"`` or ``"adams"``.
    """
    y, q, ode = _augmented_ode()
    opts = _cvodes_options(reltol, multistep)
    integ = ca.integrator("fold_cvodes", "cvodes", {"x": y, "p": q, "ode": ode}, 0.0, 1.0,
                          opts)
    z = ca.MX.sym("z", 3)
    p = ca.MX.sym("p", 2)
    th0 = ca.pi - ca.exp(z[0])
    yf = integ(x0=ca.vertcat(th0, 0, 1, 0),
               p=ca.vertcat(p[0], z[1], p[1], ca.exp(z[2])))["xf"]
    r = ca.vertcat(yf[1], yf[0] + th0, yf[2] + 1)
    return ca.Function("fold_residual", [z, p], [r], ["z", "p"], ["r"])


@functools.lru_cache(maxsize=None)
def _fold_solver(reltol: float, newton_tol: float, max_iter: int) -> ca.Function:
    return ca.rootfinder("fold_newton", "newton", fold_system_function(reltol),
                         {"abstol": newton_tol, "max_iter": int(max_iter),
                          "error_on_fail": False})


@functools.lru_cache(maxsize=None)
def _half_period_grid(reltol: float, n: int, multistep: str = "bdf") -> ca.Function:
    y, q, ode = _augmented_ode()
    opts = _cvodes_options(reltol, multistep)
    grid = list(np.linspace(0.0, 1.0, n + 1)[1:-1])
    return ca.integrator("fold_check", "cvodes", {"x": y, "p": q, "ode": ode}, 0.0, grid, opts)


def fold_point(a: float, K2: float, theta0_guess: float, K1_guess: float,
               t_half_guess: float, options: FoldOptions | None = None) -> FoldPoint:
    """Fold of the symmetric cycles of Eq. 4.12 at ``(a, K2)`` by Newton.

    Parameters
    ----------
    a, K2 : float
        Cubic damping [s] and heading gain [1/s^2] of Eq. 4.12.
    theta0_guess, K1_guess, t_half_guess : float
        Starting amplitude [rad], gain [1/s] and half period [s].
    options : FoldOptions, optional

    Returns
    -------
    FoldPoint
        ``success`` is false (with the reason) when Newton did not converge
        or the zero is not a first half return of a librating cycle.
    """
    options = options or FoldOptions()
    check_positive("a", a, what="cubic damping m l^2/(b d) in s, Eq. 4.12")
    check_positive("K2", K2, what="heading gain in 1/s^2, Eq. 4.12")
    if not 0.0 < theta0_guess < math.pi:
        raise ValueError(f"theta0_guess must be in (0, pi) (got {theta0_guess!r})")
    z0 = np.array([math.log(math.pi - theta0_guess), K1_guess, math.log(t_half_guess)])
    p = np.array([a, K2])
    solver = _fold_solver(options.reltol, options.newton_tol, options.max_iter)
    try:
        z = np.asarray(solver(z0, p)).ravel()
        stats = solver.stats()
    except RuntimeError as exc:          # CVODES failure inside an iterate
        return FoldPoint(False, "integrator_failure", str(exc).splitlines()[-1][:200],
                         math.nan, math.nan, math.nan, math.inf, 0)
    status = str(stats.get("return_status", "unknown"))
    iters = int(stats.get("iter_count", stats.get("n_iter", -1)))
    r = np.asarray(fold_system_function(options.reltol)(z=z, p=p)["r"]).ravel()
    res = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else math.inf
    th0, K1, T = math.pi - math.exp(z[0]), float(z[1]), math.exp(z[2])
    why = []
    if not res <= options.newton_tol:
        why.append(f"residual {res:.2e} > newton_tol {options.newton_tol:.1e} ({status})")
    if not (0.0 < th0 < math.pi and K1 > 0 and math.isfinite(T)):
        why.append(f"off the admissible set (theta0={th0:.6g}, K1={K1:.6g})")
    if not why:
        traj = np.asarray(_half_period_grid(options.reltol, options.check_grid)(
            x0=[th0, 0, 1, 0], p=[a, K1, K2, T])["xf"])
        if np.any(traj[1] >= 0.0) or np.any(np.abs(traj[0]) > math.pi):
            why.append("not a first half return (omega changes sign or |theta| > pi "
                       "before t*: the zero belongs to a spinning or multi-turn orbit)")
    ok = not why
    msg = (f"fold K1={K1:.10g} at theta0={th0:.8g}, t*={T:.6g} s; residual {res:.1e} "
           f"after {iters} Newton iterations") if ok else "; ".join(why)
    return FoldPoint(ok, status, msg, K1, th0, T, res, iters)
