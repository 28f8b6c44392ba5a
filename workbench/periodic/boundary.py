"""The Fig. 4.5 boundary ``K1_max(a, K2)``: one solver, two cross-checks, one result type.

``K1_max`` is the largest rate gain for which Eq. 4.12 keeps the desired
librating cycle: the fold of cycles just above the heteroclinic loop (errata
E4.8).  It is computed by

* ``"fold_curve"`` (the solver): the quarter-orbit fold system continued in
  ``s = a sqrt(K2)`` (:mod:`workbench.periodic.fold_curve`), exact scaling
  ``K1_max = sqrt(K2) g(a sqrt(K2))``;

and cross-checked by

* ``"simulation"``: the dissertation's criterion (§4.1.3) with bisection in
  ``K1`` (:func:`~workbench.periodic.global_bifurcation.k1_max_by_simulation`),
  accurate to ``k1_tol`` and ~100x slower;
* ``"heteroclinic"``: the root of the splitting function
  (:func:`~workbench.periodic.global_bifurcation.k1_max_by_connection`): the
  heteroclinic loop, a *lower bound* that lies up to 5e-4 (relative) below the
  fold.

A point that fails is reported as failed (``success`` false, ``K1_max`` nan,
the reason in ``message``); nothing falls back to another method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.params import ParameterError, check_positive
from workbench.periodic.fold_curve import FoldCurveOptions, boundary_from_fold_curve
from workbench.periodic.global_bifurcation import (
    BoundaryOptions,
    boundary_by_continuation,
    k1_max_by_connection,
    k1_max_by_simulation,
)
from workbench.results import Result

__all__ = [
    "K1_MAX_METHODS",
    "K1MaxResult",
    "k1_max",
    "k1_max_map",
    "k1_max_by_cycle_family",
    "fold_boundary_by_continuation",
]

#: Methods of :func:`k1_max`: the solver first, then the cross-checks.
K1_MAX_METHODS = ("fold_curve", "simulation", "heteroclinic")


@dataclass(frozen=True)
class K1MaxResult(Result):
    """``K1_max`` at one ``(a, K2)`` by one method.

    Attributes
    ----------
    a, K2 : float
        Cubic damping [s] and heading gain [1/s^2] of Eq. 4.12.
    K1_max : float
        The boundary gain [1/s] (nan on failure); for ``"heteroclinic"`` the
        loop's gain, a lower bound of the fold.
    method : str
        One of :data:`K1_MAX_METHODS`.
    theta0, t_half : float
        Amplitude [rad] and half period [s] of the fold cycle (``"fold_curve"``;
        nan otherwise).
    residual : float
        Newton residual of the fold system (``"fold_curve"``; nan otherwise).
    iterations : int
        Newton iterations of the curve point (``"fold_curve"``), 0 otherwise.
    k1_tol : float
        Bracket width the value was converged to (``"simulation"``,
        ``"heteroclinic"``); nan for the fold curve, whose accuracy is set by its
        CVODES tolerance (~1e-10 in ``K1`` at the default 1e-10, measured).
    """

    a: float
    K2: float
    K1_max: float
    method: str
    theta0: float = math.nan
    t_half: float = math.nan
    residual: float = math.nan
    iterations: int = 0
    k1_tol: float = math.nan


def _check_method(method: str, options):
    if method not in K1_MAX_METHODS:
        raise ParameterError(
            "method", f"method must be one of {list(K1_MAX_METHODS)} (got {method!r})", method
        )
    want = FoldCurveOptions if method == "fold_curve" else BoundaryOptions
    if options is None:
        return want()
    if not isinstance(options, want):
        raise ParameterError(
            "options",
            f"method {method!r} takes {want.__name__} options (got {type(options).__name__})",
            options,
        )
    return options


def k1_max(a: float, K2: float, method: str = "fold_curve", options=None) -> K1MaxResult:
    """``K1_max(a, K2)``, the Fig. 4.5 boundary, by one method.

    Parameters
    ----------
    a : float
        Cubic damping ``m l^2 / (b d)`` [s], > 0 (Eq. 4.12).
    K2 : float
        Heading gain [1/s^2], > 0.
    method : {"fold_curve", "simulation", "heteroclinic"}
        The solver (default) or a cross-check (module docstring).
    options : FoldCurveOptions or BoundaryOptions, optional
        ``FoldCurveOptions`` for ``"fold_curve"``, ``BoundaryOptions`` otherwise.

    Returns
    -------
    K1MaxResult
        ``success`` false (with the reason) when the method failed.

    Examples
    --------
    >>> r = k1_max(0.5, 0.5)
    >>> r.success, round(r.K1_max, 7)       # errata E4.8: fold 0.5453457
    (True, 0.5453457)
    """
    return k1_max_map([a], [K2], method, options)[0]


def k1_max_map(a_values, K2_values, method: str = "fold_curve", options=None) -> list[K1MaxResult]:
    """``K1_max`` on the grid ``a_values x K2_values`` (row-major), by one method.

    The fold curve computes the whole map as points of one curve ``g(s)``; the
    heteroclinic cross-check continues its root along each row; the simulation
    criterion bisects every cell.
    """
    options = _check_method(method, options)
    a_values = [
        check_positive("a_values", a, what="cubic damping m l^2/(b d) in s, Eq. 4.12")
        for a in a_values
    ]
    K2_values = [
        check_positive("K2_values", k, what="heading gain in 1/s^2, Eq. 4.12") for k in K2_values
    ]
    if method == "fold_curve":
        return [
            K1MaxResult(
                c["a"],
                c["K2"],
                c["K1_fold"] if c["success"] else math.nan,
                method,
                c["theta0_fold"],
                c["t_half"],
                c["residual"],
                c["iterations"],
                success=c["success"],
                status="certified" if c["success"] else "failed",
                message=c["message"],
            )
            for c in boundary_from_fold_curve(a_values, K2_values, options)
        ]
    out = []
    for a in a_values:
        if method == "heteroclinic":
            try:
                row = [float(k) for k in boundary_by_continuation(a, K2_values, options)]
                out += [
                    K1MaxResult(
                        a,
                        K2,
                        k,
                        method,
                        k1_tol=options.k1_tol,
                        status="converged",
                        message=f"heteroclinic loop at K1 = {k:.8g} (a lower bound "
                        "of the fold, errata E4.8)",
                    )
                    for K2, k in zip(K2_values, row)
                ]
            except RuntimeError as exc:
                out += [_failed(a, K2, method, exc) for K2 in K2_values]
            continue
        for K2 in K2_values:
            try:
                k = k1_max_by_simulation(a, K2, options)
            except RuntimeError as exc:
                out.append(_failed(a, K2, method, exc))
                continue
            out.append(
                K1MaxResult(
                    a,
                    K2,
                    k,
                    method,
                    k1_tol=options.k1_tol,
                    status="converged",
                    message=f"bisection on the simulation criterion to k1_tol "
                    f"{options.k1_tol:g}: K1 = {k:.8g}",
                )
            )
    return out


def _failed(a: float, K2: float, method: str, exc: Exception) -> K1MaxResult:
    return K1MaxResult(
        a,
        K2,
        math.nan,
        method,
        success=False,
        status="failed",
        message=f"{method} failed at a={a:g}, K2={K2:g}: {exc}",
    )


# -- names kept for existing callers: both are the fold curve ------------------------------
def k1_max_by_cycle_family(
    a: float, K2: float, options: BoundaryOptions | None = None, k1_het: float | None = None
) -> dict:
    """The largest ``K1`` along the family of cycles (the fold), as a dict.

    Kept for existing callers; computed by the fold curve (:func:`k1_max`).
    ``K1_heteroclinic`` is ``k1_het`` or the connection root.

    Returns
    -------
    dict
        ``K1_max``, ``K1_fold``, ``theta0_fold``, ``K1_heteroclinic``.

    Raises
    ------
    RuntimeError
        If the fold curve fails at this point.
    """
    r = k1_max(a, K2)
    if not r.success:
        raise RuntimeError(r.message)
    if k1_het is None:
        k1_het = k1_max_by_connection(a, K2, options)
    return {
        "K1_max": r.K1_max,
        "K1_fold": r.K1_max,
        "theta0_fold": r.theta0,
        "K1_heteroclinic": float(k1_het),
    }


def fold_boundary_by_continuation(
    a: float, K2_values, options: BoundaryOptions | None = None
) -> list[dict]:
    """``K1_max(K2; a)`` along ``K2_values`` as dicts, the heteroclinic value alongside.

    Kept for existing callers; the fold is the fold curve (:func:`k1_max_map`), a
    failed cell has ``K1_max`` nan and its reason in ``method``.

    Returns
    -------
    list of dict
        Per ``K2``: ``K1_max``, ``K1_fold``, ``theta0_fold``, ``K1_heteroclinic``, ``method``.
    """
    options = options or BoundaryOptions()
    K2_values = [float(k) for k in K2_values]
    folds = k1_max_map([a], K2_values)
    het = boundary_by_continuation(a, K2_values, options)
    return [
        {
            "K1_max": r.K1_max,
            "K1_fold": r.K1_max,
            "theta0_fold": r.theta0,
            "K1_heteroclinic": float(h),
            "method": (
                f"fold curve g(a sqrt(K2)), quarter orbits (residual {r.residual:.1e}, "
                f"{r.iterations} Newton iterations)"
            )
            if r.success
            else f"fold curve FAILED: {r.message}",
        }
        for r, h in zip(folds, het)
    ]
