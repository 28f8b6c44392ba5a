"""The window problem of the moving-horizon estimator: options, NLP, certificate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.observability.compiled import EVALUATIONS, compile_functions
from workbench.params import ParameterError, check_choice, check_int, check_positive

from .model import SymbolicModel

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
    evaluation : {"auto", "compiled", "virtual-machine"}
        How the window's Functions are evaluated: compiled to C once and
        cached on disk by content when a C compiler exists (``"auto"``,
        default; :func:`workbench.observability.compiled.compile_functions`),
        always (``"compiled"``: no compiler is an error), or on CasADi's
        virtual machine.  The numbers are the same either way (the same
        operations in the same order); compiled solves are ~3x faster.
    """

    horizon: int = DEFAULT_HORIZON
    solver: str = "sqpmethod"
    max_iter: int = 30
    tol: float = 1e-4
    decrement_tol: float = 1e-4
    max_consecutive_failures: int = 3
    credible_mass: float = 0.95
    evaluation: str = "auto"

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
        check_choice(
            "evaluation", self.evaluation, EVALUATIONS, what="how the MHE's window is evaluated"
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
    evaluation: str  # "compiled" or "virtual-machine"
    message: str  # how the window's Functions are evaluated (compiler, cache, or why not)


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

    Structure: the measurement and its Jacobian are evaluated node by node
    (one per-node Function mapped over the ``N`` slots), and the residual
    algebra takes them as inputs: the value ``f = |r|^2 / 2``, the gradient
    ``J^T r`` and the Gauss--Newton Hessian ``J^T J`` are three Functions of
    ``(xi, p, h, h_x)`` whose measurement blocks are ``-M_j h_x,j D``.  The
    solver is given ``J^T r`` and ``J^T J`` as its Jacobian and Hessian
    Functions, so nothing is differentiated at run time, and the whole
    graph compiles to one small C library (``options.evaluation``; the
    per-node measurement is generated once instead of ``N`` times).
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
    Wm = ca.SX.sym("w", N)  # 1 at nodes with a measurement (h is not used elsewhere)
    arrival = ca.SX.sym("a", N)  # one-hot: the first active slot
    pin = ca.SX.sym("pin", N)  # 1 at inactive slots
    xi_pin = ca.SX.sym("xi_pin", n, N)
    link = ca.SX.sym("link", N - 1) if N > 1 else ca.SX.sym("link", 0)
    h_val = ca.SX.sym("h", m, N)  # h(X_j, ph_j), evaluated outside (per node)
    h_x = ca.SX.sym("h_x", m, n * N)  # its Jacobian d h / d X_j, block j in columns j n ..
    X_at = ca.SX.sym("X_at", n, N)  # where h_x was taken (= X; only a linearisation point)
    X = ca.diag(scale) @ xi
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
    ph_offset = sum(int(q.numel()) for q in params[:5])
    pred = LQi = None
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

    def residuals(H):
        res = []
        for j in range(N):
            res.append(
                ca.if_else(
                    arrival[j], LPi @ _wrap_residual(X[:, j] - xbar, periods), ca.SX.zeros(n)
                )
            )
            res.append(pin[j] * (xi[:, j] - xi_pin[:, j]))
        for j in range(N - 1):
            r_w = LQi[:, j * n : (j + 1) * n] @ _wrap_residual(X[:, j + 1] - pred[:, j], periods)
            res.append(ca.if_else(link[j], r_w, ca.SX.zeros(n)))
        for j in range(N):
            res.append(
                ca.if_else(Wm[j], M[:, j * m : (j + 1) * m] @ (Z[:, j] - H[:, j]), ca.SX.zeros(m))
            )
        return ca.vertcat(*res)

    x = ca.vec(xi)
    p = ca.vertcat(*params)
    r = residuals(h_val)
    # the Jacobian of r: the measurement enters linearised at X_at, h + h_x (X - X_at), whose
    # derivative in xi is h_x D whatever X_at (so J depends on neither h nor X_at)
    h_lin = ca.horzcat(
        *[h_val[:, j] + h_x[:, j * n : (j + 1) * n] @ (X[:, j] - X_at[:, j]) for j in range(N)]
    )
    J = ca.cse(ca.jacobian(residuals(h_lin), x))
    value = ca.Function("mhe_value", [x, p, ca.vec(h_val)], [0.5 * ca.sumsqr(r)])
    gradient = ca.Function(
        "mhe_gradient", [x, p, ca.vec(h_val), ca.vec(h_x)], [0.5 * ca.sumsqr(r), ca.cse(J.T @ r)]
    )
    jtj = ca.Function("mhe_jtj", [x, p, ca.vec(h_x)], [ca.cse(J.T @ J)])
    xs, ps = ca.SX.sym("x", n), ca.SX.sym("p", kh)
    hy = ca.cse(sym.measurement(xs, ps) if kh else sym.measurement(xs))
    node_h = ca.Function("mhe_node_h", [xs, ps], [hy]).map(N)
    node_hj = ca.Function("mhe_node_hj", [xs, ps], [hy, ca.cse(ca.jacobian(hy, xs))]).map(N)
    lib = compile_functions(
        [node_h, node_hj, value, gradient, jtj],
        f"mhe_window_{N}",
        evaluation=options.evaluation,
        # nlpsol builds (never calls: the solver has its Jacobian and Hessian, and
        # calc_lam_p is off) a gradient of the NLP; compiled code has no derivatives
        external_options={"enable_fd": True},
    )
    node_h, node_hj, value, gradient, jtj = lib.functions
    # the solver's Functions: MX over the (compiled) pieces
    xm, pm = ca.MX.sym("x", n * N), ca.MX.sym("p", int(p.numel()))
    Xm = ca.repmat(pm[:n], 1, N) * ca.reshape(xm, n, N)
    Phm = ca.reshape(pm[ph_offset : ph_offset + kh * N], kh, N)
    hm, hxm = node_hj(Xm, Phm)
    f_m, g_m = gradient(xm, pm, ca.vec(hm), ca.vec(hxm))
    A_m = jtj(xm, pm, ca.vec(hxm))
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", 0)
    nlp = ca.Function(
        "mhe_nlp",
        [xm, pm],
        [value(xm, pm, ca.vec(node_h(Xm, Phm))), ca.MX(0, 1)],
        ["x", "p"],
        ["f", "g"],
    )
    common = {
        "calc_lam_p": False,  # multipliers of the parameters: never used (and not free)
        "print_time": False,
        "error_on_fail": False,
    }
    if options.solver == "sqpmethod":
        opts = {
            **common,
            "hess_lag": ca.Function(
                "mhe_hess_lag",
                [xm, pm, lam_f, lam_g],
                [lam_f * A_m],
                ["x", "p", "lam_f", "lam_g"],
                ["hess_gamma_x_x"],
            ),
            "jac_fg": ca.Function(
                "mhe_jac_fg",
                [xm, pm],
                [f_m, g_m, ca.MX(0, 1), ca.MX(0, n * N)],
                ["x", "p"],
                ["f", "grad_f_x", "g", "jac_g_x"],
            ),
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": options.max_iter,
            "tol_du": options.tol,
            "tol_pr": options.tol,
        }
        solver = ca.nlpsol(f"mhe_{N}", "sqpmethod", nlp, opts)
    else:
        opts = {
            **common,
            "hess_lag": ca.Function(
                "mhe_hess_lag",
                [xm, pm, lam_f, lam_g],
                [ca.triu(lam_f * A_m)],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            ),
            "grad_f": ca.Function(
                "mhe_grad_f", [xm, pm], [f_m, g_m], ["x", "p"], ["f", "grad_f_x"]
            ),
            "jac_g": ca.Function(
                "mhe_jac_g",
                [xm, pm],
                [ca.MX(0, 1), ca.MX(0, n * N)],
                ["x", "p"],
                ["g", "jac_g_x"],
            ),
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
    gn = ca.Function("gauss_newton", [xm, pm], [A_m, g_m], ["xi", "p"], ["JtJ", "g"])
    return _WindowProblem(solver, gn, int(p.numel()), lib.evaluation, lib.message)


def _inv_chol(A: np.ndarray) -> np.ndarray:
    """``L^-1`` for ``A = L L^T`` (whitening: ``|L^-1 d|^2 = d^T A^-1 d``)."""
    # numpy, not scipy.linalg.solve_triangular: on 2-3 dimensional matrices the latter
    # costs milliseconds on a loaded machine (BLAS threading), numpy microseconds
    return np.linalg.inv(np.linalg.cholesky(0.5 * (A + A.T)))


def _gauss_newton_decrement(
    A: np.ndarray, g: np.ndarray, free: np.ndarray
) -> tuple[float, np.ndarray | None]:
    """``g_F^T A_FF^-1 g_F`` (inf if ``A_FF`` is not positive definite), and the Cholesky
    factor of ``(A + A^T) / 2`` when every variable is free (``A_FF = A``: reused for the
    covariance), else None."""
    if not free.any():
        return 0.0, None
    every = bool(free.all())
    Af, gf = (A, g) if every else (A[np.ix_(free, free)], g[free])
    try:
        C = np.linalg.cholesky(0.5 * (Af + Af.T))
    except np.linalg.LinAlgError:
        return math.inf, None
    w = np.linalg.solve(C, gf)
    return float(w @ w), (C if every else None)
