"""Size of the unsteady Bernoulli term neglected by Eq. 5.17 (analysis, not the model).

In the foil frame the street advects past the foil, so the flow is unsteady and
Bernoulli reads ``p + rho dPhi/dt + rho |W|^2 / 2 = const``.  Eq. 5.17 drops
``rho dPhi/dt``.  Between consecutive sensors the neglected part of the
measurement is

    dp_k^unsteady = -rho d/dt [Phi(z_k) - Phi(z_{k+1})],

with ``d/dt = phi' d/dphi + y_v' d/dy_v`` (the state moves; ``alpha`` held).
The potential difference is single-valued along the surface arc between the
two sensors that does not pass the trailing edge (where the wake cut of a
time-varying bound circulation would lie):

    Phi(z_k) - Phi(z_{k+1}) = -int_{theta_k}^{theta_{k+1}} Re(W_T(zeta) dzeta/dtheta) dtheta,

``zeta = zeta0 + r0 e^{j theta}`` (``W dz = W_T dzeta`` is conformally
invariant).  The integral uses Gauss-Legendre nodes (numpy), the state
derivatives central differences; both are named parameters.

A time-varying ``Gamma_C`` strictly needs a shed wake (Kelvin), which the
model lacks, so this is an order-of-magnitude estimate of the neglected term
rather than a consistent unsteady model.
"""

from __future__ import annotations

import numpy as np

from .model import FoilInStreet

__all__ = ["sensor_potential_differences", "unsteady_pressure_differences"]


def sensor_potential_differences(
    model: FoilInStreet, phi, y_v, gamma, alpha, n_nodes: int = 64
) -> np.ndarray:
    """``Phi(z_k) - Phi(z_{k+1})`` along the surface, m^2/s, shape ``broadcast + (n_p,)``.

    Parameters
    ----------
    model : FoilInStreet
    phi, y_v, gamma, alpha : float or array_like
    n_nodes : int
        Gauss-Legendre nodes per sensor-to-sensor arc (default 64).
    """
    x, wts = np.polynomial.legendre.leggauss(int(n_nodes))
    th = np.mod(np.asarray(model.sensor_angles), 2.0 * np.pi)  # arcs never cross theta_TE = 0
    lo, hi = th[:-1], th[1:]
    half = 0.5 * (hi - lo)
    nodes = 0.5 * (hi + lo)[:, None] + half[:, None] * x[None, :]  # (n_p, n_nodes)
    f = model.foil
    zeta = f.zeta0 + f.r0 * np.exp(1j * nodes)
    dzeta = 1j * f.r0 * np.exp(1j * nodes)
    phi, y_v, gamma, alpha = (
        np.asarray(v, dtype=float)[..., None, None] for v in (phi, y_v, gamma, alpha)
    )
    w = model.conjugate_velocity_circle_plane(zeta, phi, y_v, gamma, alpha)
    integral = np.sum((w * dzeta).real * wts, axis=-1) * half  # int_lo^hi Re(W dzeta)
    return -integral


def unsteady_pressure_differences(
    model: FoilInStreet,
    phi,
    y_v,
    gamma,
    alpha,
    *,
    phi_dot: float,
    y_v_dot=0.0,
    n_nodes: int = 64,
    dphi: float = 1e-5,
    dy: float = 1e-6,
) -> np.ndarray:
    """Neglected ``-rho d/dt [Phi(z_k) - Phi(z_{k+1})]``, Pa, shape ``broadcast + (n_p,)``.

    Parameters
    ----------
    phi_dot : float
        Phase rate, rad/s (Eq. 5.26: ``2 pi U / a``).
    y_v_dot : float or array_like
        Cross-stream rate of the street relative to the foil, m/s.
    n_nodes : int
        Gauss-Legendre nodes per arc.
    dphi, dy : float
        Central-difference steps in ``phi`` (rad) and ``y_v`` (m).
    """

    def dpot(dp_, dy_):
        return sensor_potential_differences(
            model, np.asarray(phi) + dp_, np.asarray(y_v) + dy_, gamma, alpha, n_nodes
        )

    d_dphi = (dpot(dphi, 0.0) - dpot(-dphi, 0.0)) / (2.0 * dphi)
    d_dy = (dpot(0.0, dy) - dpot(0.0, -dy)) / (2.0 * dy)
    rate = phi_dot * d_dphi + np.asarray(y_v_dot, dtype=float)[..., None] * d_dy
    return -model.rho * rate
