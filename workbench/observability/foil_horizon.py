"""The foil's gramian along a tracked path, with exact gradients (controllers, path NLP).

The plant is the foil of §5.3, state ``(φ, y_v, ẏ_v, γ)``, angle of attack α
held over each controller period (20 Hz sample-and-hold, §5.3.3) and known to
the estimator; the outputs are the pressure differences ``H((φ, y_v, γ), α)``
(§5.1–5.2).  :func:`foil_horizon_gramian` returns a
:class:`~workbench.observability.horizon.HorizonGramian` of the estimated
block ``(φ, y_v, γ)`` over a horizon τ (default 0.1 s, the short-term horizon
of Fig. 5.5), scaled like every gramian of the workbench (states / state
scales, pressures / √R_p), whose path parameters are either

* the held angles of attack themselves (``path=None``: ``p = (α_0 … α_{N−1})``), or
* the coefficients ``c`` of a reference ``y_ref(φ; c)`` (a
  :class:`~workbench.optimize.fourier_path.FourierPath` or any object with
  ``n_coefficients`` and ``derivative(c, phi, order)``) tracked by the
  sample-and-hold Eq. 5.27 loop from the initial state
  (:func:`tracking_alpha_function`).

Either way ``gramian(x0, p)``, ``jacobian(x0, p)`` (exact ``∂W/∂p``) and
``objective(x0, p, kind)`` are one call each, and ``gramian_function`` embeds
in an NLP.  The tracking law is the unsaturated Eq. 5.27: a caller that
optimises over it constrains ``|α| ≤ α_max`` (as ``observability-path`` does).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from workbench.observability.horizon import DEFAULT_RK4_STEPS, HorizonGramian
from workbench.observability.quadrature import gauss_legendre_rule, sampled_rule
from workbench.params import ParameterError

__all__ = [
    "plant_output",
    "sample_and_hold",
    "tracking_alpha_function",
    "foil_horizon_gramian",
    "ESTIMATED",
    "plant_state_scale",
]

#: Indices of the estimated (φ, y_v, γ) in the plant state (φ, y_v, ẏ_v, γ).
ESTIMATED = (0, 1, 3)


def plant_output(setup) -> ca.Function:
    """``H_of_plant_state: (x[4], alpha[1]) -> dp``: the pressures of the plant state."""
    H = setup.model().measurement_function()
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha", 1)
    return ca.Function(
        "H_of_plant_state",
        [x, alpha],
        [H(x=ca.vertcat(x[0], x[1], x[3]), alpha=alpha)["dp"]],
        ["x", "alpha"],
        ["dp"],
    )


def plant_state_scale(setup) -> np.ndarray:
    """Scales of (φ, y_v, ẏ_v, γ): the setup's three, 1 m/s for the (unreported) ẏ_v."""
    s = setup.state_scale
    return np.array([s[0], s[1], 1.0, s[2]])


def _n_holds(tau: float, control_rate: float) -> int:
    n = tau * control_rate
    if not (math.isfinite(n) and n >= 1 - 1e-9 and abs(n - round(n)) <= 1e-9 * max(1.0, n)):
        raise ParameterError(
            "control_rate",
            f"tau * control_rate must be a positive integer "
            f"number of holds (got {tau!r} s x {control_rate!r} Hz)",
            control_rate,
        )
    return int(round(n))


def sample_and_hold(dynamics, reference, x0, n_holds: int, hold: float, *, substeps: int = 1):
    """The §5.3 closed loop with Eq. 5.27 sampled and held, on numbers or CasADi symbols.

    α_k is Eq. 5.27 (unsaturated) at the sample ``t_k = kΔ`` on the state
    there; over the hold the cross-stream motion is the exact solution of
    Eq. 5.25 with α_k constant (``workbench.models.foil.cross_stream_step``).

    Parameters
    ----------
    dynamics : workbench.models.foil.FoilDynamicsParams
    reference
        ``value(phi)``, ``rate(phi, phi_dot)``, ``acceleration(phi, phi_dot)``
        (a ``FourierReference`` with symbolic coefficients works).
    x0 : sequence of 4
        ``(φ, y_v, ẏ_v, γ)`` at t = 0 (numbers or symbols).
    n_holds : int
        Number of holds N.
    hold : float
        Controller period Δ [s].
    substeps : int
        Nodes per hold returned (the state at ``t_k + jΔ/substeps``).

    Returns
    -------
    dict
        ``phi``, ``y``, ``v`` (lists of ``N·substeps + 1`` node values) and
        ``alpha`` (``N·substeps`` held values, one per node of each hold, and
        ``alpha_holds``, the N commands).
    """
    from workbench.models.foil import cross_stream_step, feedback_linearising_alpha, phase_rate

    w = phase_rate(dynamics)
    phi0, y, v = x0[0], x0[1], x0[2]
    out = {"phi": [phi0], "y": [y], "v": [v], "alpha": [], "alpha_holds": []}
    dt = hold / substeps
    for k in range(n_holds):
        phi_k = phi0 + w * k * hold
        a_k = feedback_linearising_alpha(phi_k, y, v, reference, dynamics)
        out["alpha_holds"].append(a_k)
        for j in range(substeps):
            y, v = cross_stream_step(y, v, a_k, dt, dynamics)
            out["phi"].append(phi0 + w * (k * hold + (j + 1) * dt))
            out["y"].append(y)
            out["v"].append(v)
            out["alpha"].append(a_k)
    return out


def tracking_alpha_function(
    dynamics, path, n_holds: int, *, control_rate: float = 20.0
) -> ca.Function:
    """``alpha_of_path: (x0[4], c[n_c]) -> alpha[1 × N]``: the loop's commands along ``y_ref(φ; c)``.

    ``path`` has ``n_coefficients`` and ``derivative(c, phi, order)`` (e.g.
    ``FourierPath``); the commands are those of :func:`sample_and_hold`.
    """
    from workbench.optimize.fourier_path import FourierReference

    x0 = ca.SX.sym("x0", 4)
    c = ca.SX.sym("c", path.n_coefficients)
    run = sample_and_hold(
        dynamics, FourierReference(path, c), [x0[i] for i in range(4)], n_holds, 1.0 / control_rate
    )
    return ca.Function(
        "alpha_of_path", [x0, c], [ca.horzcat(*run["alpha_holds"])], ["x0", "c"], ["alpha"]
    )


def foil_horizon_gramian(
    setup,
    dynamics,
    tau: float = 0.1,
    *,
    control_rate: float = 20.0,
    sample_rate: float | None = None,
    quadrature_order: int = 8,
    quadrature_panels: int = 1,
    path=None,
    rk4_steps: int = DEFAULT_RK4_STEPS,
    expand: bool = True,
) -> HorizonGramian:
    """The scaled (φ, y_v, γ) gramian of the foil over ``[0, τ]`` with exact ``∂W/∂p``.

    Parameters
    ----------
    setup : FoilObservabilitySetup
        Flow model, noise R_p and state scales.
    dynamics : workbench.models.foil.FoilDynamicsParams
        Plant (its U and a must equal the setup's).
    tau : float
        Horizon [s] (default 0.1 s, §5.4.1's short-term horizon).
    control_rate : float
        α hold rate [Hz] (20 Hz, §5.3.3); ``τ · control_rate`` holds.
    sample_rate : float, optional
        Pressures sampled at this rate [Hz] (a multiple of ``control_rate``);
        default the continuous integral by Gauss–Legendre.
    quadrature_order, quadrature_panels : int
        Gauss–Legendre nodes per panel and panels per hold (continuous rule).
    path : FourierPath-like, optional
        ``None``: ``p`` is the N held α [rad]; otherwise ``p`` is the
        reference's coefficients [m], tracked by the sample-and-hold Eq. 5.27
        from ``x0`` (start on the reference for the §5.4.1 convention).
    rk4_steps : int
        RK4 steps between output nodes.
    expand : bool
        Expand the graph to SX (see :class:`~workbench.observability.HorizonGramian`).

    Returns
    -------
    HorizonGramian
        ``x0`` is the plant state ``(φ, y_v, ẏ_v, γ)``; the gramian is 3 × 3.

    Examples
    --------
    >>> from workbench.models.foil import FoilDynamicsParams
    >>> from workbench.observability.foil_setup import FoilObservabilitySetup
    >>> g = foil_horizon_gramian(FoilObservabilitySetup(), FoilDynamicsParams(b=1.5))
    >>> W, dW = g.jacobian([0.4, -0.03, 0.0, 0.0605], [0.05, -0.02])
    >>> W.shape, dW.shape
    ((3, 3), (3, 3, 2))
    """
    from workbench.models.foil import dynamics_function

    if abs(dynamics.U - setup.U) > 1e-12 or abs(dynamics.a - setup.spacing) > 1e-12:
        raise ParameterError(
            "dynamics",
            f"foil dynamics U, a = ({dynamics.U}, {dynamics.a}) must "
            f"equal the flow model's ({setup.U}, {setup.spacing})",
        )
    n_holds = _n_holds(float(tau), float(control_rate))
    if sample_rate is None:
        rule = gauss_legendre_rule(tau, n_holds, order=quadrature_order, panels=quadrature_panels)
    else:
        rule = sampled_rule(tau, sample_rate, n_holds)
    fn = (
        None
        if path is None
        else tracking_alpha_function(dynamics, path, n_holds, control_rate=control_rate)
    )
    out = plant_output(setup)
    return HorizonGramian(
        dynamics_function(dynamics),
        out,
        rule,
        path=fn,
        states=ESTIMATED,
        state_scale=plant_state_scale(setup),
        output_scale=setup.output_scale(out.size1_out(0)),
        rk4_steps=rk4_steps,
        expand=expand,
    )
