"""Empirical observability gramian, Eq. 5.28 with central differences (§5.4).

``W_o(i, j) = 1/(4ε²) ∫₀^τ (Y⁺ⁱ − Y⁻ⁱ)ᵀ (Y⁺ʲ − Y⁻ʲ) dt`` where ``Y^{±i}`` is
the output from the initial state ``x0 ± ε·D_i·e_i`` (D the state scales).
The dissertation prints the second factor as ``Y⁺ʲ − Y⁺ʲ``, which is
identically zero (errata, §5.4).  For a linear system the central difference
is exact for every ε; for a nonlinear one the error is O(ε²) (the odd terms
of the Taylor expansion cancel), which tests/test_observability_gramians.py
measures.
"""

from __future__ import annotations

import numpy as np

from workbench.observability._api_common import DEFAULTS, build_evaluator

__all__ = ["empirical_gramian"]


def empirical_gramian(
    dynamics,
    output,
    x0,
    tau,
    *,
    eps,
    u=None,
    n_intervals=DEFAULTS["n_intervals"],
    quadrature_order=DEFAULTS["quadrature_order"],
    quadrature_panels=DEFAULTS["quadrature_panels"],
    sample_rate=DEFAULTS["sample_rate"],
    state_scale=None,
    output_scale=None,
    integrator=DEFAULTS["integrator"],
    abstol=DEFAULTS["abstol"],
    reltol=DEFAULTS["reltol"],
) -> np.ndarray:
    """Empirical observability gramian from 2n perturbed simulations.

    Parameters
    ----------
    dynamics, output, x0, tau, u, n_intervals, quadrature_order, quadrature_panels, sample_rate,
    state_scale, output_scale, integrator, abstol, reltol
        As for :func:`~workbench.observability.exact_gramian`.
    eps : float
        Dimensionless perturbation ε in ``[1e-8, 1]``: state i is perturbed
        by ``±ε·state_scale[i]``.  Truncation error is O(ε²), integrator
        error amplification O(tol/ε); ε ≈ 1e-3 balances them at the
        default tolerance 1e-10.

    Returns
    -------
    numpy.ndarray, shape (n, n)
        Symmetric positive semi-definite gramian.

    References
    ----------
    Free (2019), Eq. 5.28 (with the typo ``Y⁺ʲ − Y⁺ʲ`` corrected).

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(x[1], -x[0])], ["x"], ["xdot"])
    >>> h = ca.Function("h", [x], [x[0]], ["x"], ["y"])
    >>> np.round(empirical_gramian(f, h, [1.0, 0.0], np.pi, eps=0.1), 6)
    array([[1.570796, 0.      ],
           [0.      , 1.570796]])
    """
    if n_intervals is None and u is not None and np.ndim(u) == 2:
        n_intervals = int(np.shape(u)[0])  # one hold interval per row of u
    ev = build_evaluator(
        dynamics,
        output,
        tau,
        n_intervals=n_intervals,
        quadrature_order=quadrature_order,
        quadrature_panels=quadrature_panels,
        sample_rate=sample_rate,
        integrator=integrator,
        abstol=abstol,
        reltol=reltol,
    )
    return ev.empirical(x0, u, eps=eps, state_scale=state_scale, output_scale=output_scale)
