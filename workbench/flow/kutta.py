"""Kutta condition: the circulation that makes the trailing edge a stagnation point.

The total circle-plane conjugate velocity is affine in the bound circulation,
``W_T = W_0 - j Gamma_C / (2 pi (zeta - zeta0))``.  With
``u_r - j u_theta = W_T exp(j theta)`` (Eq. 5.15) at the trailing edge
``zeta_TE = zeta0 + r0 exp(j theta_TE)``, ``u_theta = 0`` gives

    Gamma_C = 2 pi r0 Im(exp(j theta_TE) W_0(zeta_TE))          (Eq. 5.16, corrected)

For the uncambered foil in the frame of Eqs. 5.1-5.13 (freestream rotated by
``-alpha``, foil along the real axis) ``theta_TE = 0``; the uniform-flow part
then gives the classical ``Gamma_C = -4 pi U r0 sin(alpha)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.numeric import Complex
from workbench.results import Result

__all__ = ["kutta_circulation", "KuttaSolveResult", "solve_kutta_numerically"]


def kutta_circulation(w0_at_te: Complex, r0: float, theta_te: float):
    """Closed-form Kutta circulation ``2 pi r0 Im(exp(j theta_TE) W_0(zeta_TE))``."""
    return 2.0 * math.pi * r0 * (w0_at_te * Complex.polar(1.0, theta_te)).im


@dataclass(frozen=True)
class KuttaSolveResult(Result):
    """Numerical solution of ``u_theta(Gamma) = 0`` at the trailing edge.

    ``status`` is ``"converged"``, ``"not_converged"`` or ``"no_bracket"``.
    """

    circulation: float
    residual: float
    iterations: int


def solve_kutta_numerically(
    tangential_velocity,
    scale: float,
    xtol: float = 1e-14,
    rtol: float = 4.0 * 2.220446049250313e-16,
    max_bracket_doublings: int = 60,
) -> KuttaSolveResult:
    """Solve ``tangential_velocity(Gamma) = 0`` by Brent's method (scipy).

    Parameters
    ----------
    tangential_velocity : callable float -> float
        ``u_theta`` at the trailing edge as a function of the bound circulation.
    scale : float
        Initial bracket half-width (m^2/s); doubled until the sign changes.
    xtol : float
        Absolute tolerance on the circulation passed to ``scipy.optimize.brentq``.
    rtol : float
        Relative tolerance passed to ``brentq`` (its minimum, 4 machine epsilons).
    max_bracket_doublings : int
        Bracket expansions allowed before reporting failure.
    """
    from scipy.optimize import brentq

    lo, hi = -scale, scale
    for _ in range(max_bracket_doublings):
        if tangential_velocity(lo) * tangential_velocity(hi) <= 0.0:
            break
        lo, hi = 2.0 * lo, 2.0 * hi
    else:
        return KuttaSolveResult(
            math.nan,
            math.nan,
            0,
            success=False,
            status="no_bracket",
            message=f"u_theta has no sign change in [{lo:g}, {hi:g}]",
        )
    root, info = brentq(tangential_velocity, lo, hi, xtol=xtol, rtol=rtol, full_output=True)
    res = abs(tangential_velocity(root))
    return KuttaSolveResult(
        float(root),
        float(res),
        int(info.iterations),
        success=bool(info.converged),
        status="converged" if info.converged else "not_converged",
        message=info.flag,
    )
