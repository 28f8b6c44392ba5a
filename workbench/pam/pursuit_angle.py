"""Time-optimal pursuit angles (Free 2019, §3.3.4, Fig. 3.5b), solved with CasADi/IPOPT.

* Deterministic: minimise Eq. (3.4) over δ; the closed form is the intercept
  angle sin δ = (v_t/v_p) sin θ0 (:func:`workbench.pam.bluefish.intercept_angle`).
* Probabilistic: minimise E[T_c | capture, T_c ≤ t_max] over the mean
  pursuit angle μ_δ with exact derivatives of the quadrature of
  :mod:`workbench.pam.bluefish`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.pam.bluefish import (
    BluefishModel,
    CaptureQuadrature,
    _CasadiOps,
    _delta_nodes,
    _integrands,
    _NumpyOps,
    _von_mises_weight,
    _w_nodes,
)
from workbench.params import ParameterError
from workbench.results import Result

__all__ = [
    "PursuitAngleOptimum",
    "optimal_pursuit_angle_deterministic",
    "truncated_expectation_function",
    "optimal_mean_pursuit_angle",
]


# --------------------------------------------------------------------------


@dataclass(frozen=True)
class PursuitAngleOptimum(Result):
    """Result of a pursuit-angle minimisation (scipy OptimizeResult-like).

    Attributes
    ----------
    x : float
        Optimal angle in rad.
    fun : float
        Objective at the optimum (s).
    success : bool
        IPOPT reported ``Solve_Succeeded`` (or an acceptable level).
    status : str
        IPOPT return status.
    message : str
    iterations : int
    grad : float
        Objective derivative at the optimum (the stationarity certificate).
    """

    x: float
    fun: float
    iterations: int
    grad: float


_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _ipopt_1d(f_expr, x, x0, lb, ub, tol) -> PursuitAngleOptimum:
    solver = ca.nlpsol(
        "pursuit_angle",
        "ipopt",
        {"x": x, "f": f_expr},
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol},
    )
    sol = solver(x0=x0, lbx=lb, ubx=ub)
    stats_ = solver.stats()
    grad = ca.Function("grad_f", [x], [ca.gradient(f_expr, x)])
    xs = float(sol["x"])
    status = stats_["return_status"]
    return PursuitAngleOptimum(
        xs,
        float(sol["f"]),
        int(stats_["iter_count"]),
        float(grad(xs)),
        success=status in _IPOPT_OK,
        status=status,
        message=f"IPOPT: {status}",
    )


def optimal_pursuit_angle_deterministic(
    r0: float, theta0: float, v_p: float, v_t: float, *, tol: float = 1e-12
) -> PursuitAngleOptimum:
    """Minimise Eq. (3.4) over δ ∈ (−π/2, π/2) with CasADi/IPOPT.

    The closed-form answer is :func:`intercept_angle`; this solve is the
    independent numerical check of it.
    """
    if v_p <= v_t:
        raise ParameterError(
            "v_p",
            f"v_p must be > v_t for capture to be possible (got v_p={v_p!r}, v_t={v_t!r})",
            v_p,
        )
    d = ca.SX.sym("delta")
    tc = r0 * (v_p + v_t * ca.cos(theta0 + d)) / ((v_p**2 - v_t**2) * ca.cos(d))
    edge = 1e-6
    return _ipopt_1d(tc, d, 0.0, -np.pi / 2 + edge, np.pi / 2 - edge, tol)


def truncated_expectation_function(
    model: BluefishModel, t_max: float, quad: CaptureQuadrature = CaptureQuadrature()
) -> ca.Function:
    """CasADi Function ``mu_delta -> (expected, p_within)`` of the quadrature.

    The δ-nodes cover the whole capture interval (−π/2, π/2) and do not move
    with μ_δ; only the von Mises weights depend on μ_δ. The w-integrals at
    each δ-node are precomputed, so the Function is a short sum over δ-nodes
    and its AD derivatives are the exact derivatives of this quadrature.
    """
    w, ww = _w_nodes(model, quad)
    d, wd = _delta_nodes(model.delta.kappa, quad, None)
    mom, prob = _integrands(
        _NumpyOps,
        d,
        w,
        r0=model.r0,
        theta0=model.theta0,
        t_max=t_max,
        cond=model.conditional_log_speed(),
    )
    A = ca.DM((ww * mom).sum(axis=0) * wd[0])
    B = ca.DM((ww * prob).sum(axis=0) * wd[0])
    mu = ca.MX.sym("mu_delta")
    f = _von_mises_weight(_CasadiOps, ca.DM(d[0]), mu, model.delta.kappa)
    num, den = ca.dot(A, f), ca.dot(B, f)
    return ca.Function(
        "truncated_expectation", [mu], [num / den, den], ["mu_delta"], ["expected", "p_within"]
    )


def optimal_mean_pursuit_angle(
    model: BluefishModel,
    t_max: float,
    quad: CaptureQuadrature = CaptureQuadrature(),
    *,
    x0: float | None = None,
    tol: float = 1e-10,
) -> PursuitAngleOptimum:
    """Minimise E[T_c | capture, T_c ≤ t_max] over μ_δ with CasADi/IPOPT.

    Exact first and second derivatives of the quadrature (AD through
    :func:`truncated_expectation_function`). Starts from the intercept
    angle of the mean speeds unless ``x0`` is given.
    """
    F = truncated_expectation_function(model, t_max, quad)
    mu = ca.MX.sym("mu")
    f = F(mu_delta=mu)["expected"]
    if x0 is None:
        vbar = model.speeds.mean()
        x0 = (
            float(np.arcsin(np.clip(vbar[1] * np.sin(model.theta0) / vbar[0], -1, 1)))
            if vbar[0] > vbar[1]
            else 0.0
        )
    return _ipopt_1d(f, mu, x0, -np.pi / 2, np.pi / 2, tol)
