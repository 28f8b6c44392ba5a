"""Exact local observability gramian from forward sensitivities (§5.4).

``W_o = ∫₀^τ Φ(t)ᵀ H_x(t)ᵀ H_x(t) Φ(t) dt`` with ``Φ = ∂x(t)/∂x0`` — the limit
ε → 0 of the empirical gramian of Eq. 5.28.  The forward sensitivities Φ are
integrated through the CasADi integrator (CVODES by default) as the
variational equations ``Φ̇ = f_x Φ`` alongside the state, with error control;
``∂y(t)/∂x0 = H_x Φ`` uses CasADi's AD Jacobians; the time integral is a
composite Gauss–Legendre rule (or the sampled-measurement sum).
"""

from __future__ import annotations

import numpy as np

from workbench.observability._api_common import DEFAULTS, build_evaluator

__all__ = ["exact_gramian"]


def exact_gramian(
    dynamics,
    output,
    x0,
    tau,
    *,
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
    """Exact local observability gramian on ``[0, τ]``.

    Parameters
    ----------
    dynamics : casadi.Function
        ``f(x) -> ẋ`` or ``f(x, u) -> ẋ``.
    output : casadi.Function
        ``h(x) -> y`` or ``h(x, u) -> y`` (e.g. the foil's ``H(x, α)``).
    x0 : array_like, shape (n,)
        Initial state (units of the model).
    tau : float
        Horizon τ [s].
    u : array_like, optional
        Known input: shape ``(n_u,)`` (constant) or ``(n_intervals, n_u)``,
        held constant on each of ``n_intervals`` equal intervals of ``[0, τ]``.
    n_intervals : int, optional
        Number of hold intervals (default: the rows of a 2-D ``u``, else 1,
        or one per sample when ``sample_rate`` is given).
    quadrature_order : int, optional
        Gauss–Legendre nodes per panel (default 8).
    quadrature_panels : int, optional
        Gauss–Legendre panels per hold interval (default 4).
    sample_rate : float, optional
        If given [Hz], the gramian of sampled measurements
        ``(1/f_s) Σ_k`` at ``t_k = k/f_s``, ``k = 0 … τ·f_s − 1`` instead of
        the continuous integral.
    state_scale : array_like, shape (n,), optional
        State scales D: the result is the gramian of ``x / D`` (``D W D``).
    output_scale : array_like, shape (n_y,), optional
        Output scales S (e.g. noise standard deviations): outputs divided by S.
    integrator : {"cvodes", "erk", "rk"}, optional
        CasADi integrator plugin (default ``"cvodes"``).
    abstol, reltol : float, optional
        Integrator tolerances (default 1e-10).

    Returns
    -------
    numpy.ndarray, shape (n, n)
        Symmetric positive semi-definite gramian.

    Notes
    -----
    The CasADi Functions are built on every call; for many evaluations
    (maps, sweeps) build one :class:`~workbench.observability.GramianEvaluator`
    and call :meth:`~workbench.observability.GramianEvaluator.exact`.

    References
    ----------
    Free (2019), §5.4, Eq. 5.28 (its ε → 0 limit); Krener & Ide (2009).

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(x[1], -x[0])], ["x"], ["xdot"])
    >>> h = ca.Function("h", [x], [x[0]], ["x"], ["y"])
    >>> np.round(exact_gramian(f, h, [1.0, 0.0], np.pi), 6)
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
    return ev.exact(x0, u, state_scale=state_scale, output_scale=output_scale)
