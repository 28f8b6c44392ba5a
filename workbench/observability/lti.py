"""Analytic finite-horizon observability gramian of an LTI system (reference).

For ``ẋ = A x``, ``y = C x``:  ``W(τ) = ∫₀^τ e^{Aᵀt} CᵀC e^{At} dt``.

* :func:`lti_gramian_van_loan` — Van Loan's block matrix exponential:
  ``expm([[−Aᵀ, CᵀC], [0, A]] τ) = [[F11, F12], [0, F22]]`` gives
  ``W(τ) = F22ᵀ F12``.  Valid for any A.
* :func:`lti_gramian_lyapunov` — for Hurwitz A, the infinite-horizon gramian
  ``W∞`` solves ``AᵀW∞ + W∞A + CᵀC = 0`` and
  ``W(τ) = W∞ − e^{Aᵀτ} W∞ e^{Aτ}`` (the Lyapunov differential equation
  ``Ẇ = AᵀW + WA + CᵀC`` integrated in closed form).

Two independent references for the LTI agreement tests and the benchmark.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

from workbench.params import ParameterError

__all__ = ["lti_gramian_van_loan", "lti_gramian_lyapunov"]


def _check(A, C, tau):
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if A.shape[0] != A.shape[1] or C.shape[1] != A.shape[0]:
        raise ParameterError("A", f"A must be n×n and C p×n (got A {A.shape}, C {C.shape})")
    if not (np.isfinite(tau) and tau > 0):
        raise ParameterError(
            "tau", f"tau must be > 0 (got {tau!r}); tau is the gramian horizon in s"
        )
    return A, C, float(tau)


def lti_gramian_van_loan(A, C, tau: float) -> np.ndarray:
    """Finite-horizon observability gramian by Van Loan's matrix exponential.

    Examples
    --------
    >>> import numpy as np
    >>> np.round(lti_gramian_van_loan([[0, 1], [-1, 0]], [[1, 0]], np.pi), 6)
    array([[1.570796, 0.      ],
           [0.      , 1.570796]])
    """
    A, C, tau = _check(A, C, tau)
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A.T
    M[:n, n:] = C.T @ C
    M[n:, n:] = A
    F = expm(M * tau)
    W = F[n:, n:].T @ F[:n, n:]
    return 0.5 * (W + W.T)


def lti_gramian_lyapunov(A, C, tau: float) -> np.ndarray:
    """Finite-horizon gramian ``W∞ − e^{Aᵀτ} W∞ e^{Aτ}`` for Hurwitz A."""
    A, C, tau = _check(A, C, tau)
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise ParameterError(
            "A",
            "A must be Hurwitz (all eigenvalues with negative real part) "
            f"for the Lyapunov form (got eigenvalues {np.linalg.eigvals(A)})",
        )
    W_inf = solve_continuous_lyapunov(A.T, -C.T @ C)
    E = expm(A * tau)
    W = W_inf - E.T @ W_inf @ E
    return 0.5 * (W + W.T)
