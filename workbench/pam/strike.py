"""Strike-success sigmoid C(s) fitted by convex logistic regression (§3.4.2).

C(s) = 1 / (1 + exp(−ρ (s − ρ0))) is a logistic regression with logit
β0 + β1 s, β1 = ρ and β0 = −ρ ρ0. The maximum-likelihood fit is the convex
problem

    maximise  Σ_i y_i (β0 + β1 s_i) − log(1 + exp(β0 + β1 s_i)) − λ β1²

solved with cvxpy (exponential-cone solver). λ ≥ 0 is an optional ridge
penalty; with λ = 0 and linearly separable data the ML estimate does not
exist and the fit is reported as failed, never clipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy import special

from workbench.params import ParameterError, check_finite, check_nonnegative, check_positive
from workbench.results import Result

__all__ = ["StrikeFit", "fit_strike_success"]


@dataclass(frozen=True)
class StrikeFit(Result):
    """Result of :func:`fit_strike_success`.

    Attributes
    ----------
    rho, rho0 : float
        Fitted slope and midpoint of C(s) (s in the units of the samples).
    success : bool
    status : str
        cvxpy status (``optimal`` on success).
    message : str
    log_likelihood : float
        Bernoulli log-likelihood at the fit.
    rho_se, rho0_se : float
        Asymptotic standard errors from the observed Fisher information
        (delta method for ρ0; nan with a penalty or on failure).
    """

    rho: float
    rho0: float
    log_likelihood: float
    rho_se: float = np.nan
    rho0_se: float = np.nan


def fit_strike_success(
    s,
    success,
    *,
    l2_penalty: float = 0.0,
    scale: float | None = None,
    solver: str = "CLARABEL",
    slope_bound: float = 1e3,
) -> StrikeFit:
    """Fit C(s) from (distance, success) samples by convex logistic regression.

    Parameters
    ----------
    s : array_like
        Strike distances (any length unit; ρ and ρ0 come out in that unit).
    success : array_like of {0, 1} or bool
        Whether each strike succeeded.
    l2_penalty : float
        λ ≥ 0, ridge penalty on the slope (in units of ``scale``); default 0.
    scale : float, optional
        Distances are divided by this before solving (conditioning); default
        the standard deviation of ``s``.
    solver : str
        cvxpy solver name (default CLARABEL).
    slope_bound : float
        Bound on ``|β0|`` and ``|β1|`` in standardised units (default 1e3: a sigmoid
        whose width is 1/1000 of the spread of the distances). A fit on the
        bound is declared non-existent (separable data: the likelihood has no
        maximiser).

    Returns
    -------
    StrikeFit
    """
    x = np.asarray(s, dtype=float)
    y = np.asarray(success)
    if x.ndim != 1 or x.size < 2:
        raise ParameterError(
            "s", f"s must be a 1-D array of at least 2 distances (got shape {x.shape})", s
        )
    check_finite("s", x, what="strike distances")
    if y.shape != x.shape:
        raise ParameterError(
            "success",
            f"success must have the same length as s (got {y.shape} vs {x.shape})",
            y.shape,
        )
    if not np.all((y == 0) | (y == 1)):
        bad = y[(y != 0) & (y != 1)][0]
        raise ParameterError(
            "success", f"success must contain only 0/1 or booleans (got {bad!r})", bad
        )
    check_nonnegative("l2_penalty", l2_penalty, what="ridge penalty on the slope")
    y = y.astype(float)
    if l2_penalty == 0 and (
        y.min() == y.max() or x[y == 0].max() < x[y == 1].min() or x[y == 1].max() < x[y == 0].min()
    ):
        return StrikeFit(
            np.nan,
            np.nan,
            np.nan,
            success=False,
            status="separable",
            message="successes and failures are separated by distance (or one "
            "class is empty): the maximum-likelihood C(s) does not exist; set "
            "l2_penalty > 0 or add samples",
        )
    sc = float(np.std(x)) if scale is None else float(scale)
    check_positive("scale", sc, what="distance scale (the distances must not all be equal)")
    xm = float(np.mean(x))
    z = (x - xm) / sc
    b = cp.Variable(2)
    logit = b[0] + b[1] * z
    ll = cp.sum(cp.multiply(y, logit) - cp.logistic(logit))
    prob = cp.Problem(
        cp.Maximize(ll - l2_penalty * cp.square(b[1])),
        [cp.abs(b[1]) <= slope_bound, cp.abs(b[0]) <= slope_bound],
    )
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        return StrikeFit(
            np.nan, np.nan, np.nan, success=False, status="solver_error", message=str(exc)
        )
    status = prob.status
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or b.value is None:
        return StrikeFit(
            np.nan, np.nan, np.nan, success=False, status=status, message=f"cvxpy status {status}"
        )
    b0, b1 = (float(v) for v in b.value)
    if max(abs(b0), abs(b1)) >= 0.999 * slope_bound:
        return StrikeFit(
            np.nan,
            np.nan,
            np.nan,
            success=False,
            status="unbounded",
            message="the samples are (nearly) separable: the maximum-likelihood "
            "C(s) does not exist without a penalty (set l2_penalty > 0)",
        )
    if b1 == 0.0:
        return StrikeFit(
            0.0,
            np.nan,
            float(ll.value),
            success=False,
            status="flat",
            message="fitted slope is zero: rho0 undefined",
        )
    rho = b1 / sc
    rho0 = xm - b0 * sc / b1
    eta = b0 + b1 * z
    llv = float(np.sum(y * eta - np.logaddexp(0.0, eta)))
    rho_se = rho0_se = np.nan
    if l2_penalty == 0:
        pr = special.expit(eta)
        X = np.stack([np.ones_like(x), x], axis=1)
        info = X.T @ (X * (pr * (1 - pr))[:, None])
        cov = np.linalg.inv(info)  # of (β0, β1) in the units of s
        g = np.array([-1.0 / rho, -rho0 / rho])  # ∂ρ0/∂(β0, β1), ρ0 = −β0/β1
        rho_se = float(np.sqrt(cov[1, 1]))
        rho0_se = float(np.sqrt(g @ cov @ g))
    return StrikeFit(
        rho,
        rho0,
        llv,
        rho_se,
        rho0_se,
        success=status == cp.OPTIMAL,
        status=status,
        message=f"cvxpy: {status}",
    )
