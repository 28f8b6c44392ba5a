"""Bernoulli pressures and the quadratic-in-gamma structure (Eqs. 5.17-5.18).

Steady Bernoulli relative to the freestream:
``p - p_inf = rho (U^2 - |W|^2) / 2``; between sensors
``dp_k = p(z_k) - p(z_{k+1}) = rho (|W_{k+1}|^2 - |W_k|^2) / 2`` (Eq. 5.18).

Because the conjugate velocity is affine in the vortex strength,
``W = (A + gamma B)/z'``, the squared speed is the quadratic
``|W|^2 = c0 + c1 gamma + c2 gamma^2`` with
``c0 = |A|^2/|z'|^2``, ``c1 = 2 Re(A conj B)/|z'|^2``, ``c2 = |B|^2/|z'|^2``.
"""

from __future__ import annotations

import numpy as np

from workbench.numeric import Complex

__all__ = ["gauge_pressure", "speed_squared_coefficients", "differences_on_gamma_axis"]


def gauge_pressure(speed_squared, U: float, rho: float):
    """``p - p_inf = rho (U^2 - |W|^2) / 2``, Pa (Eq. 5.17)."""
    return 0.5 * rho * (U * U - speed_squared)


def speed_squared_coefficients(a_part: Complex, b_part: Complex, inv_dz2):
    """``(c0, c1, c2)`` of ``|W|^2 = c0 + c1 gamma + c2 gamma^2``; ``inv_dz2 = 1/|dz/dzeta|^2``."""
    c0 = a_part.abs2() * inv_dz2
    c1 = 2.0 * (a_part.re * b_part.re + a_part.im * b_part.im) * inv_dz2
    c2 = b_part.abs2() * inv_dz2
    return c0, c1, c2


def differences_on_gamma_axis(c0, c1, c2, gamma: np.ndarray, rho: float) -> np.ndarray:
    """Consecutive-sensor differences on a ``gamma`` axis from the speed coefficients.

    Parameters
    ----------
    c0, c1, c2 : numpy.ndarray, shape (..., n_sensors)
        Coefficients per state (leading axes) and sensor (last axis).
    gamma : numpy.ndarray, shape (m_gamma,)
    rho : float

    Returns
    -------
    numpy.ndarray, shape (..., m_gamma, n_sensors - 1)
        ``dp_k = rho/2 (|W_{k+1}|^2 - |W_k|^2)``: the coefficients are
        differenced once, then expanded in ``gamma`` with one batched matrix
        product ``[1, g, g^2] @ D``.
    """
    coef = np.stack(np.broadcast_arrays(c0, c1, c2), axis=-2)  # (..., 3, n_s)
    diff = (0.5 * rho) * (coef[..., 1:] - coef[..., :-1])  # (..., 3, n_p)
    powers = np.stack([np.ones_like(gamma), gamma, gamma * gamma], axis=1)  # (m_g, 3)
    lead = diff.shape[:-2]
    out = np.matmul(powers, diff.reshape((-1,) + diff.shape[-2:]))  # (N, m_g, n_p)
    return out.reshape(lead + (gamma.size, diff.shape[-1]))
