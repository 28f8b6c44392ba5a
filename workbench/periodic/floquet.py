"""Floquet multipliers of a periodic orbit, with their resolution.

For an autonomous system the flow direction ``f(x_0)`` is an eigenvector of
the monodromy matrix ``M`` with eigenvalue exactly 1 (the trivial multiplier);
the others decide orbital stability (all ``|lambda| < 1``: stable).

Resolution.  ``M`` comes from an integration with finite tolerance, so an
eigenvalue below its error is noise (a true ``1e-37`` reads as anything in
``+-1e-14``).  With an estimate ``E`` of ``||M - M_true||_2`` (from a second
integration at a looser tolerance, and never below the measured trivial
residual ``|M f - f| / |f|`` or rounding), first-order perturbation theory
bounds each simple eigenvalue's error by ``kappa_i E``, ``kappa_i`` its
condition number (``||y|| ||x|| / |y^H x|``, left and right eigenvectors).
A multiplier is *resolved* when that bound is below ``resolution_rtol`` of its
modulus; an unresolved one is reported as the bound ``|lambda| <= |lambda~| +
kappa E`` and its value as ``nan``, never as a number.

Liouville.  ``det M = exp(integral of tr f_x dt)`` exactly; the integral,
``log_product``, is integrated alongside the monodromy.  For a planar orbit
the nontrivial multiplier is therefore ``exp(log_product)`` however small
(``log_nontrivial``); in higher dimensions a single unresolved real multiplier
is recovered the same way from the resolved ones.

References
----------
Seydel, *Practical Bifurcation and Stability Analysis* (2010), §7.4;
Golub & Van Loan, *Matrix Computations* (2013), §7.2.2 (eigenvalue condition).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from workbench.params import ParameterError, check_positive
from workbench.results import Result, data_field, encoded_field

__all__ = ["FloquetResult", "floquet_analysis", "DEFAULT_RESOLUTION_RTOL"]

#: A multiplier is resolved when its error bound is below this fraction of its modulus
#: (one significant digit).
DEFAULT_RESOLUTION_RTOL = 0.1


@dataclass(frozen=True)
class FloquetResult(Result):
    """Floquet multipliers of one orbit (trivial one first, the rest by decreasing modulus).

    Attributes
    ----------
    multipliers : ndarray (complex)
        The multipliers; ``nan`` where not resolved (see ``modulus_bounds``).  In
        :meth:`to_dict`: resolved ones as ``[re, im]``, unresolved ones as
        ``{"modulus_at_most": bound}`` (the problems' JSON convention,
        :func:`multiplier_entries`).
    trivial : complex
        The multiplier whose eigenvector is the flow direction (raw eigenvalue;
        ``[re, im]`` in :meth:`to_dict`).
    trivial_error : float
        ``|trivial - 1|``.
    eigvec_residual : float
        ``|M f - f| / |f|`` at the orbit's first point.
    nontrivial : ndarray (complex)
        ``multipliers[1:]`` (kept out of :meth:`to_dict`: ``multipliers`` has them).
    max_nontrivial_modulus : float
        Largest nontrivial modulus, an unresolved one counted at its bound.
    stable : bool
        ``max_nontrivial_modulus < 1`` (certified: bounds included).
    resolved : ndarray (bool)
        One flag per multiplier.
    error_bounds : ndarray (float)
        ``kappa_i E``: bound on each multiplier's error.
    modulus_bounds : ndarray (float)
        ``|lambda_i| + error_bounds[i]``: the upper bound reported for an
        unresolved multiplier.
    monodromy_error : float
        The estimate ``E`` of ``||M - M_true||_2``.
    log_product : float
        ``integral of tr f_x dt`` over the period (``log det M``, Liouville);
        ``nan`` if not supplied.
    log_nontrivial : float or None
        ``log`` of the nontrivial multiplier for a planar orbit (``n = 2``):
        ``log_product``; None otherwise.
    eigenvalues : ndarray (complex)
        The raw eigenvalues of ``M`` in the order of ``multipliers`` (noise
        where unresolved; kept out of :meth:`to_dict`).
    """

    multipliers: np.ndarray = encoded_field(lambda fl: multiplier_entries(fl, pairs=True))
    trivial: complex = encoded_field(lambda fl: [fl.trivial.real, fl.trivial.imag])
    trivial_error: float
    eigvec_residual: float
    nontrivial: np.ndarray = data_field()
    max_nontrivial_modulus: float
    stable: bool
    resolved: np.ndarray
    error_bounds: np.ndarray
    modulus_bounds: np.ndarray
    monodromy_error: float
    log_product: float
    log_nontrivial: float | None
    eigenvalues: np.ndarray = data_field()


def multiplier_entries(fl: FloquetResult, pairs: bool = False) -> list:
    """The multipliers for JSON: a resolved real one as a float (or ``[re, 0]`` with
    ``pairs``), a complex one as a complex (or ``[re, im]``), an unresolved one as
    ``{"modulus_at_most": bound}``."""
    out: list = []
    for z, ok, bound in zip(fl.multipliers, fl.resolved, fl.modulus_bounds):
        if not ok:
            out.append({"modulus_at_most": float(bound)})
        elif pairs:
            out.append([float(z.real), float(z.imag)])
        else:
            out.append(float(z.real) if z.imag == 0.0 else complex(z))
    return out


def floquet_analysis(
    monodromy: np.ndarray,
    f0: np.ndarray,
    *,
    monodromy_error: float | None = None,
    log_product: float | None = None,
    log_product_error: float = 0.0,
    resolution_rtol: float = DEFAULT_RESOLUTION_RTOL,
) -> FloquetResult:
    """Multipliers of ``monodromy`` with the trivial one identified and their resolution.

    Parameters
    ----------
    monodromy : (n, n) array
        ``d phi_T / d x_0`` at the orbit point ``x_0``.
    f0 : (n,) array
        Vector field at ``x_0`` (the trivial eigenvector).
    monodromy_error : float, optional
        Estimate of ``||M - M_true||_2`` (e.g. the difference to a looser
        integration); default: the trivial residual ``|M f - f| / |f|``, which
        is a lower bound.  Never taken below rounding ``n eps ||M||``.
    log_product : float, optional
        ``integral of tr f_x dt`` over the period (Liouville).
    log_product_error : float
        Estimate of the absolute error of ``log_product`` (default 0).
    resolution_rtol : float
        A multiplier is resolved when its error bound is at most this fraction
        of its modulus (default 0.1).

    Returns
    -------
    FloquetResult

    Examples
    --------
    >>> import numpy as np
    >>> M = np.array([[1.0, 0.3], [0.0, 1e-30]])     # true multipliers 1 and 1e-30
    >>> fl = floquet_analysis(M, [1.0, 0.0], monodromy_error=1e-14)
    >>> bool(fl.resolved[1]), bool(fl.modulus_bounds[1] < 1e-13)
    (False, True)
    >>> fl = floquet_analysis(M, [1.0, 0.0], monodromy_error=1e-14,
    ...                       log_product=np.log(1e-30))
    >>> bool(fl.resolved[1]), f"{fl.multipliers[1].real:.6g}"
    (True, '1e-30')
    """
    M = np.asarray(monodromy, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ParameterError(
            "monodromy", f"monodromy must be a square matrix (got shape {M.shape})", M.shape
        )
    n = M.shape[0]
    f0 = np.asarray(f0, dtype=float).ravel()
    if f0.shape != (n,):
        raise ParameterError(
            "f0", f"f0 must have {n} entries like the monodromy (got {f0.shape})", f0.shape
        )
    check_positive("resolution_rtol", resolution_rtol, what="the resolution threshold")
    lam, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    f_norm = float(np.linalg.norm(f0))
    if f_norm > 0:
        align = np.abs(vr.conj().T @ f0) / (np.linalg.norm(vr, axis=0) * f_norm)
        # the flow direction's eigenvector; ties (near-Jordan blocks) go to the value near 1
        k = int(np.argmax(align - 1e-9 * np.abs(lam - 1.0)))
        res = float(np.linalg.norm(M @ f0 - f0) / f_norm)
    else:  # f0 = 0: an equilibrium, no trivial eigenvector
        k = int(np.argmin(np.abs(lam - 1.0)))
        res = math.inf
    order = [k] + sorted((i for i in range(n) if i != k), key=lambda i: -abs(lam[i]))
    lam, vl, vr = lam[order], vl[:, order], vr[:, order]
    floor = n * np.finfo(float).eps * max(float(np.linalg.norm(M, 2)), 1.0)
    E = max(
        floor,
        res if math.isfinite(res) else 0.0,
        float(monodromy_error) if monodromy_error is not None else 0.0,
    )
    denom = np.abs(np.sum(vl.conj() * vr, axis=0))
    kappa = np.where(
        denom > 0,
        np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0) / np.maximum(denom, 1e-300),
        np.inf,
    )
    err = kappa * E
    values = lam.astype(complex)
    resolved = err <= resolution_rtol * np.abs(lam)
    log_p = math.nan if log_product is None else float(log_product)
    log_nontrivial = None
    if math.isfinite(log_p) and n >= 2:
        values, err, resolved = _liouville(
            values, err, resolved, log_p, float(log_product_error), resolution_rtol
        )
        if n == 2:
            log_nontrivial = log_p
    resolved[0] = True  # the trivial multiplier is judged by trivial_error
    mod_bounds = np.abs(np.where(resolved, values, lam)) + err
    shown = np.where(resolved, values, complex(math.nan, math.nan))
    nontrivial_mod = np.where(resolved[1:], np.abs(values[1:]), mod_bounds[1:])
    max_mod = float(np.max(nontrivial_mod)) if n > 1 else 0.0
    return FloquetResult(
        shown,
        complex(lam[0]),
        float(abs(lam[0] - 1.0)),
        res,
        shown[1:],
        max_mod,
        bool(max_mod < 1.0),
        resolved,
        err,
        mod_bounds,
        E,
        log_p,
        log_nontrivial,
        eigenvalues=lam,
        status="resolved" if resolved.all() else "partly_resolved",
        message=_message(lam, resolved, err, E),
    )


def _liouville(values, err, resolved, log_p, log_err, rtol):
    """Replace the one unresolved nontrivial multiplier (real, or the planar one) by
    ``exp(log_p) / prod(others)``; error from the others' relative errors."""
    unresolved = [i for i in range(1, len(values)) if not resolved[i]]
    if len(values) == 2:
        unresolved = [1]
    if len(unresolved) != 1:
        return values, err, resolved
    i = unresolved[0]
    others = [j for j in range(1, len(values)) if j != i]
    prod = np.prod(values[others]) if others else 1.0 + 0j
    if abs(prod.imag) > 1e-12 * abs(prod) or prod == 0:
        return values, err, resolved
    sign = math.copysign(1.0, prod.real)
    mag = math.exp(log_p - math.log(abs(prod.real)))
    # relative error: the others', the trivial multiplier's distance from 1 (the orbit's
    # own accuracy) and the quadrature's (exp of an absolute error)
    rel = (
        sum(err[j] / abs(values[j]) for j in others)
        + abs(values[0] - 1.0)
        + math.expm1(abs(log_err))
    )
    values, err, resolved = values.copy(), err.copy(), resolved.copy()
    values[i] = sign * mag
    err[i] = rel * mag
    resolved[i] = bool(rel <= rtol)
    return values, err, resolved


def _message(lam, resolved, err, E) -> str:
    bad = [i for i in range(1, len(lam)) if not resolved[i]]
    if not bad:
        return f"all multipliers resolved (monodromy error estimate {E:.1e})"
    return (
        f"{len(bad)} multiplier(s) below the monodromy's resolution (error estimate "
        f"{E:.1e}): |lambda| <= " + ", ".join(f"{abs(lam[i]) + err[i]:.1e}" for i in bad)
    )
