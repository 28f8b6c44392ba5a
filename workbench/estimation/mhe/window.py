"""The window problem of the moving-horizon estimator: options, NLP, certificate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.params import ParameterError, check_choice, check_int, check_positive

from .model import SymbolicModel, _cse_measurement

__all__ = ["MHEOptions", "SOLVERS", "DEFAULT_HORIZON"]

#: Window length in nodes: about 1 s at the 20 Hz of §5.5.1.
DEFAULT_HORIZON = 20
#: Nonlinear-programming solvers of the window problem.
SOLVERS = ("sqpmethod", "ipopt")


@dataclass(frozen=True)
class MHEOptions:
    """Numerical settings of the moving-horizon estimator.

    Parameters
    ----------
    horizon : int
        ``N``, nodes in the window (default 20: 1 s at 20 Hz).
    solver : {"sqpmethod", "ipopt"}
        CasADi SQP with ``qrqp`` and the Gauss--Newton Hessian (default), or
        IPOPT with the same Hessian.
    max_iter : int
        Iteration cap of one solve (warm-started solves need 2-6).
    tol : float
        Stationarity tolerance of the solver: the infinity norm of the
        Lagrangian gradient in variables scaled by the predicted posterior
        standard deviation (the cost is one half of a sum of squares of
        unit-variance residuals, so 1e-4 is a hundredth of a percent of a
        standard deviation along a well-determined direction).
    decrement_tol : float
        Convergence certificate of a solve: the Gauss--Newton decrement
        ``g_F^T (J^T J)_FF^-1 g_F`` over the variables off their bounds (twice
        the cost reduction a further full step would bring, in units of the
        unit-variance residuals' half sum of squares), which does not depend
        on the scaling.  A solve is used only when it holds, whatever the
        solver's own status (a status other than success that passes it is
        counted as the ``"certified"`` fallback).  ``sqrt(decrement)`` is the
        distance to the window's optimum in posterior standard deviations:
        1e-4 keeps it within 1% of one.
    max_consecutive_failures : int
        Failed solves in a row after which the window is re-initialised from
        the arrival mean (``"restart"`` fallback).
    credible_mass : float
        Mass of the reported Gaussian intervals (0.95).
    """

    horizon: int = DEFAULT_HORIZON
    solver: str = "sqpmethod"
    max_iter: int = 30
    tol: float = 1e-4
    decrement_tol: float = 1e-4
    max_consecutive_failures: int = 3
    credible_mass: float = 0.95

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, minimum=1, what="nodes in the MHE window")
        check_choice("solver", self.solver, SOLVERS, what="the MHE's NLP solver")
        check_int("max_iter", self.max_iter, minimum=1, what="iterations per MHE solve")
        check_positive("tol", self.tol, what="stationarity tolerance of the MHE solve")
        check_positive(
            "decrement_tol",
            self.decrement_tol,
            what="Gauss-Newton decrement that certifies an MHE solve",
        )
        check_int(
            "max_consecutive_failures",
            self.max_consecutive_failures,
            minimum=1,
            what="failed solves before the window is re-initialised",
        )
        if not 0.0 < self.credible_mass < 1.0:
            raise ParameterError(
                "credible_mass",
                f"credible_mass must be in (0, 1) (got {self.credible_mass!r})",
                self.credible_mass,
            )


# --------------------------------------------------------------------------- the window NLP
@dataclass(frozen=True, eq=False)
class _WindowProblem:
    """The window NLP, built once per (model parts, horizon, options)."""

    solver: ca.Function
    gn: ca.Function  # (xi, p) -> (J^T J, J^T r)  (scaled variables)
    n_params: int


def _wrap_residual(d, periods):
    parts = []
    for i, per in enumerate(periods):
        parts.append(d[i] if per is None else (per / math.pi) * ca.sin(math.pi * d[i] / per))
    return ca.vertcat(*parts)


@lru_cache(maxsize=64)
def _window_problem(
    sym: SymbolicModel, periods: tuple, m: int, N: int, translation: bool, options: MHEOptions
) -> _WindowProblem:
    """The window NLP for up to ``N`` nodes, built once.

    A window of ``L < N`` nodes (while it fills) occupies the last ``L`` slots;
    the first ``N - L`` slots are inactive: each is pinned to a given value by
    a unit residual and linked to nothing, and the arrival cost sits on the
    first active slot (one-hot ``a``).  The active and inactive variables are
    then decoupled, so the solution and the covariance of the active nodes
    are those of an ``L``-node problem, with one build.
    """
    n = len(periods)
    kh, kf = sym.n_measurement_parameters, sym.n_transition_parameters
    xi = ca.SX.sym("xi", n, N)
    scale = ca.SX.sym("scale", n)
    xbar = ca.SX.sym("xbar", n)
    LPi = ca.SX.sym("LPi", n, n)
    Z = ca.SX.sym("z", m, N)
    M = ca.SX.sym("M", m, m * N)
    Ph = ca.SX.sym("ph", kh, N)
    Wm = ca.SX.sym("w", N)  # 1 at nodes with a measurement (h is not evaluated elsewhere)
    arrival = ca.SX.sym("a", N)  # one-hot: the first active slot
    pin = ca.SX.sym("pin", N)  # 1 at inactive slots
    xi_pin = ca.SX.sym("xi_pin", n, N)
    link = ca.SX.sym("link", N - 1) if N > 1 else ca.SX.sym("link", 0)
    X = ca.diag(scale) @ xi
    h = _cse_measurement(sym).map(N)
    H = h(X, Ph) if kh else h(X)
    res = []
    for j in range(N):
        res.append(
            ca.if_else(arrival[j], LPi @ _wrap_residual(X[:, j] - xbar, periods), ca.SX.zeros(n))
        )
        res.append(pin[j] * (xi[:, j] - xi_pin[:, j]))
    params = [
        scale,
        xbar,
        ca.vec(LPi),
        ca.vec(Z),
        ca.vec(M),
        ca.vec(Ph),
        Wm,
        arrival,
        pin,
        ca.vec(xi_pin),
        link,
    ]
    if N > 1:
        LQi = ca.SX.sym("LQi", n, n * (N - 1))
        if translation:
            S = ca.SX.sym("s", n, N - 1)
            pred = X[:, :-1] + S
            params += [ca.vec(S)]
        else:
            Pf = ca.SX.sym("pf", kf, N - 1)
            f = sym.transition.map(N - 1)
            pred = f(X[:, :-1], Pf) if kf else f(X[:, :-1])
            params += [ca.vec(Pf)]
        params += [ca.vec(LQi)]
        for j in range(N - 1):
            r_w = LQi[:, j * n : (j + 1) * n] @ _wrap_residual(X[:, j + 1] - pred[:, j], periods)
            res.append(ca.if_else(link[j], r_w, ca.SX.zeros(n)))
    for j in range(N):
        res.append(
            ca.if_else(Wm[j], M[:, j * m : (j + 1) * m] @ (Z[:, j] - H[:, j]), ca.SX.zeros(m))
        )
    r = ca.vertcat(*res)
    x = ca.vec(xi)
    p = ca.vertcat(*params)
    J = ca.cse(ca.jacobian(r, x))
    JtJ = ca.cse(J.T @ J)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", 0)
    hess = lam_f * JtJ
    nlp = {"x": x, "p": p, "f": 0.5 * ca.sumsqr(r)}
    if options.solver == "sqpmethod":
        hess_fn = ca.Function(
            "nlp_hess_l",
            [x, p, lam_f, lam_g],
            [hess],
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
        )
        opts = {
            "expand": True,
            "hess_lag": hess_fn,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "max_iter": options.max_iter,
            "tol_du": options.tol,
            "tol_pr": options.tol,
            "error_on_fail": False,
        }
        solver = ca.nlpsol(f"mhe_{N}", "sqpmethod", nlp, opts)
    else:
        hess_fn = ca.Function(
            "nlp_hess_l",
            [x, p, lam_f, lam_g],
            [ca.triu(hess)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        opts = {
            "expand": True,
            "hess_lag": hess_fn,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": options.tol,
                "max_iter": options.max_iter,
                "warm_start_init_point": "yes",
                "mu_init": 1e-4,
            },
        }
        solver = ca.nlpsol(f"mhe_{N}", "ipopt", nlp, opts)
    gn = ca.Function("gauss_newton", [x, p], [JtJ, J.T @ r], ["xi", "p"], ["JtJ", "g"])
    return _WindowProblem(solver, gn, int(p.numel()))


def _inv_chol(A: np.ndarray) -> np.ndarray:
    """``L^-1`` for ``A = L L^T`` (whitening: ``|L^-1 d|^2 = d^T A^-1 d``)."""
    # numpy, not scipy.linalg.solve_triangular: on 2-3 dimensional matrices the latter
    # costs milliseconds on a loaded machine (BLAS threading), numpy microseconds
    return np.linalg.inv(np.linalg.cholesky(0.5 * (A + A.T)))


def _gauss_newton_decrement(A: np.ndarray, g: np.ndarray, free: np.ndarray) -> float:
    """``g_F^T A_FF^-1 g_F`` (inf if ``A_FF`` is not positive definite)."""
    if not free.any():
        return 0.0
    Af, gf = A[np.ix_(free, free)], g[free]
    try:
        C = np.linalg.cholesky(0.5 * (Af + Af.T))
    except np.linalg.LinAlgError:
        return math.inf
    w = np.linalg.solve(C, gf)
    return float(w @ w)
