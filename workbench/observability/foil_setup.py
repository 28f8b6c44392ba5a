"""Gramians of the lateral-line foil in the Kármán street (§5.4 on §5.1–5.3).

The estimated state is ``x = (φ, y_v, γ)`` (§5.2.5) and the measurement is
the flow model's ``H(x, α)`` (pressure differences, Eq. 5.18–5.20).  The
angle of attack α is a *known input* to the estimator (§5.2.3), so the
gramians here perturb the street state only and keep α(t) fixed.

Scaling (documented once, used everywhere): states are divided by
``state_scale`` (default 1 rad, 0.1 m, 0.05 m²/s) and outputs by the
pressure-noise standard deviation ``√R_p`` (R_p = 49 Pa², §5.5.1), so the
gramian is the Fisher information of the scaled state per unit time
(continuous rule) or per ``1/f_s`` (sampled rule), and ν is in seconds.
Every reported ν states its horizon, its rule (continuous or sampled at
f_s) and this scaling.

Short-term index (Fig. 5.5): α = 0 and the foil at rest, so along the
horizon only the phase advances, ``φ̇ = 2πU/a`` (Eq. 5.26), ``ẏ_v = 0``,
``γ̇ = 0``; the gramian is taken over ``τ = 0.1 s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.flow import StreetSetup
from workbench.observability.evaluator import GramianError, GramianEvaluator
from workbench.observability.horizon import HorizonGramian
from workbench.observability.indices import observability_indices, unobservability_indices
from workbench.observability.quadrature import gauss_legendre_rule, sampled_rule
from workbench.params import ParameterError

__all__ = [
    "FoilObservabilitySetup",
    "short_term_evaluator",
    "short_term_nu_rows",
    "short_term_gramian",
    "short_term_nu_map",
    "short_term_nu_tile",
    "map_tiles",
    "long_term_horizon",
    "long_term_nu_batch",
    "LONG_TERM_RK4_STEPS",
    "long_term_evaluator",
    "long_term_gramian",
    "ESTIMATED",
    "port_positions",
    "leading_edge",
    "port_information_evaluator",
    "port_information",
    "DEFAULT_STATE_SCALE",
    "closest_trailing_edge_approach",
]

#: Scales of (φ, y_v, γ): 1 rad, 0.1 m, 0.05 m²/s (issue 6).
DEFAULT_STATE_SCALE = (1.0, 0.1, 0.05)


@dataclass(frozen=True)
class FoilObservabilitySetup(StreetSetup):
    """The §5.5.1 set-up (:class:`workbench.flow.StreetSetup`) plus the gramians' state scales.

    Frozen and hashable (a cache key of the evaluators below).

    Parameters
    ----------
    chord, thickness, U, spacing, rho, gamma, R_p, sensors
        As for :class:`workbench.flow.StreetSetup` (§5.5.1 defaults): flow
        model, nominal vortex strength γ [m²/s] of the linearisation point,
        pressure-difference noise variance R_p [Pa²], sensor positions.
    state_scale : tuple of 3 floats
        Scales of (φ, y_v, γ) [rad, m, m²/s] (default
        :data:`DEFAULT_STATE_SCALE`).
    """

    state_scale: tuple = DEFAULT_STATE_SCALE

    def __post_init__(self):
        super().__post_init__()
        if len(self.state_scale) != 3 or any(
            not (s > 0 and math.isfinite(s)) for s in self.state_scale
        ):
            raise ParameterError(
                "state_scale",
                f"state_scale must be 3 positive scales of "
                f"(phi, y_v, gamma) (got {self.state_scale!r})",
                self.state_scale,
            )
        object.__setattr__(self, "state_scale", tuple(float(v) for v in self.state_scale))

    def output_scale(self, n_outputs: int) -> np.ndarray:
        """``√R_p`` for each of ``n_outputs`` pressure differences [Pa]."""
        return np.full(n_outputs, math.sqrt(self.R_p))

    def scaling_note(self) -> str:
        """One line stating the scaling of every reported ν."""
        s = self.state_scale
        return (
            f"states / ({s[0]:g} rad, {s[1]:g} m, {s[2]:g} m^2/s), "
            f"outputs / sqrt(R_p) = {math.sqrt(self.R_p):g} Pa"
        )


@lru_cache(maxsize=8)
def short_term_evaluator(
    setup: FoilObservabilitySetup,
    tau: float = 0.1,
    *,
    sample_rate: float | None = None,
    quadrature_order: int = 8,
    quadrature_panels: int = 1,
) -> GramianEvaluator:
    """Evaluator of the short-term gramian (Fig. 5.5): α = 0, foil at rest.

    With ``sample_rate=None`` the continuous integral over ``[0, τ]``
    (Gauss–Legendre), else the sampled sum.
    """
    H = setup.model().measurement_function()
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("alpha", 1)
    f = ca.Function(
        "street_at_rest", [x, u], [ca.vertcat(setup.omega, 0.0, 0.0)], ["x", "alpha"], ["xdot"]
    )
    rule = (
        gauss_legendre_rule(tau, 1, order=quadrature_order, panels=quadrature_panels)
        if sample_rate is None
        else sampled_rule(tau, sample_rate, 1)
    )
    return GramianEvaluator(f, H, rule)


@lru_cache(maxsize=8)
def short_term_gramian(
    setup: FoilObservabilitySetup,
    tau: float = 0.1,
    *,
    sample_rate: float | None = None,
    quadrature_order: int = 8,
    quadrature_panels: int = 1,
) -> HorizonGramian:
    """Batched evaluator of the short-term gramian (Fig. 5.5): α = 0 held, foil at rest.

    A :class:`~workbench.observability.HorizonGramian` of ``(φ, y_v, γ)``
    under ``φ̇ = 2πU/a``, ``ẏ_v = γ̇ = 0`` (scaled like every foil gramian), on
    the same rule as :func:`short_term_evaluator`; its one path parameter is
    the held α (0 for the map).  RK4 integrates this constant-rate flow
    exactly, so both evaluators give the same gramian to the quadrature's
    round-off (tests/test_observability_maps.py).
    """
    H = setup.model().measurement_function()
    rule = (
        gauss_legendre_rule(tau, 1, order=quadrature_order, panels=quadrature_panels)
        if sample_rate is None
        else sampled_rule(tau, sample_rate, 1)
    )
    return HorizonGramian(
        _street_at_rest(setup),
        H,
        rule,
        state_scale=setup.state_scale,
        output_scale=setup.output_scale(H.size1_out(0)),
    )


def _street_at_rest(setup: FoilObservabilitySetup) -> ca.Function:
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("alpha", 1)
    return ca.Function(
        "street_at_rest", [x, u], [ca.vertcat(setup.omega, 0.0, 0.0)], ["x", "alpha"], ["xdot"]
    )


def short_term_nu_map(
    setup: FoilObservabilitySetup, phi, y_v, *, tau: float = 0.1, sample_rate: float | None = None
) -> np.ndarray:
    """Short-term ν on the grid ``phi × y_v`` in one batched evaluation, shape (len(phi), len(y_v)).

    Every gramian of the block is one mapped call of :func:`short_term_gramian`
    and every ν one batched SVD; a point whose pressures are not finite (a
    vortex on a sensor) gives NaN, a singular gramian ∞.  Large maps: split
    the rows into tiles and run :func:`short_term_nu_tile` through
    :func:`workbench.sweeps.run_sweep` (the values do not depend on the tiling).
    """
    phi = np.atleast_1d(np.asarray(phi, dtype=float))
    y_v = np.atleast_1d(np.asarray(y_v, dtype=float))
    g = short_term_gramian(setup, tau, sample_rate=sample_rate)
    P, Y = np.meshgrid(phi, y_v, indexing="ij")
    X0 = np.column_stack([P.ravel(), Y.ravel(), np.full(P.size, setup.gamma)])
    with np.errstate(invalid="ignore"):
        W = g.batch(X0, [0.0])
    return unobservability_indices(W).reshape(P.shape)


def short_term_nu_tile(
    phi_rows,
    *,
    setup: FoilObservabilitySetup,
    y_v,
    tau: float = 0.1,
    sample_rate: float | None = None,
) -> np.ndarray:
    """One tile of rows of the short-term map (picklable sweep worker)."""
    return short_term_nu_map(setup, phi_rows, y_v, tau=tau, sample_rate=sample_rate)


def map_tiles(values, n_columns: int, tile_points: int) -> list[np.ndarray]:
    """Split the rows ``values`` into tiles of about ``tile_points`` grid points each."""
    rows = max(1, int(tile_points) // max(1, int(n_columns)))
    values = np.asarray(values, dtype=float)
    return [values[i : i + rows] for i in range(0, values.size, rows)]


def short_term_nu_rows(
    setup: FoilObservabilitySetup,
    phi_row: float,
    y_v,
    *,
    tau: float = 0.1,
    sample_rate: float | None = None,
) -> np.ndarray:
    """Short-term ν at ``(phi_row, y_v[j])`` for every j: one row of :func:`short_term_nu_map`."""
    return short_term_nu_map(setup, [phi_row], y_v, tau=tau, sample_rate=sample_rate)[0]


# --------------------------------------------------------------------- long term
@lru_cache(maxsize=16)
def long_term_evaluator(
    setup: FoilObservabilitySetup,
    dynamics,
    tau: float,
    *,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
) -> GramianEvaluator:
    """Evaluator along a closed-loop run: plant of §5.3 with α known and held.

    The plant is ``workbench.models.foil.dynamics_function(dynamics)``, state
    ``(φ, y_v, ẏ_v, γ)``; the output is ``H((φ, y_v, γ), α)``.  α is held
    over ``1/control_rate`` (the controller's sample-and-hold, 20 Hz in
    §5.3.3) and the pressures are sampled at ``sample_rate``, a multiple of
    ``control_rate``.  The 4×4 gramian's (φ, y_v, γ) block is the gramian of
    the estimated state with the foil's own velocity known.
    """
    from workbench.models.foil import dynamics_function

    if abs(dynamics.U - setup.U) > 1e-12 or abs(dynamics.a - setup.spacing) > 1e-12:
        raise ParameterError(
            "dynamics",
            f"foil dynamics U, a = ({dynamics.U}, {dynamics.a}) must "
            f"equal the flow model's ({setup.U}, {setup.spacing})",
        )
    f = dynamics_function(dynamics)
    H = setup.model().measurement_function()
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha", 1)
    h4 = ca.Function(
        "H_of_plant_state",
        [x, alpha],
        [H(x=ca.vertcat(x[0], x[1], x[3]), alpha=alpha)["dp"]],
        ["x", "alpha"],
        ["dp"],
    )
    n_hold = tau * control_rate
    if abs(n_hold - round(n_hold)) > 1e-9 or round(n_hold) < 1:
        raise ParameterError(
            "control_rate",
            f"tau * control_rate must be a positive integer (got {tau!r} s x {control_rate!r} Hz)",
            control_rate,
        )
    return GramianEvaluator(f, h4, sampled_rule(tau, sample_rate, int(round(n_hold))))


#: RK4 steps per controller hold of the batched long-term gramian.  Paths through the
#: vortices (ν ~ 4e-8 s) amplify state errors: 16 steps agree with CVODES at tolerance 1e-13
#: to 1e-8 in ν there (4 steps: 7e-6; CVODES at its default 1e-10: 1.6e-5).
LONG_TERM_RK4_STEPS = 16


@lru_cache(maxsize=16)
def long_term_horizon(
    setup: FoilObservabilitySetup,
    dynamics,
    tau: float,
    *,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
) -> HorizonGramian:
    """Batched evaluator of the long-term gramian: the rule of :func:`long_term_evaluator`
    (α held at ``control_rate``, pressures sampled at ``sample_rate``), the scaled
    (φ, y_v, γ) block, RK4 in one graph; its path parameters are the held α."""
    from workbench.observability.foil_horizon import foil_horizon_gramian

    return foil_horizon_gramian(
        setup,
        dynamics,
        tau,
        control_rate=control_rate,
        sample_rate=sample_rate,
        rk4_steps=LONG_TERM_RK4_STEPS,
    )


def long_term_nu_batch(
    setup: FoilObservabilitySetup,
    dynamics,
    references,
    *,
    n_periods: int = 1,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
    phi_start: float = 0.0,
) -> tuple[np.ndarray, list]:
    """ν along the closed loop of each reference, all gramians in one mapped call.

    The loops are those of :func:`long_term_gramian` (started on the reference,
    Eq. 5.27 at ``control_rate`` with saturation); their applied α sequences
    are the known inputs of one :meth:`HorizonGramian.batch` call.

    Returns
    -------
    nu : numpy.ndarray, shape (K,)
        ν of each loop (NaN where the loop failed or a pressure is not finite).
    runs : list of ClosedLoopResult
    """
    from workbench.models.foil import phase_rate, simulate_closed_loop

    tau = n_periods * setup.period
    w = phase_rate(dynamics)
    g = long_term_horizon(setup, dynamics, tau, sample_rate=sample_rate, control_rate=control_rate)
    n_holds = g.n_parameters
    runs, X0, P = [], [], []
    for ref in references:
        x0 = (phi_start, float(ref.value(phi_start)), float(ref.rate(phi_start, w)), setup.gamma)
        run = simulate_closed_loop(
            dynamics, ref, t_final=tau, x0=x0, control_period=1.0 / control_rate
        )
        runs.append(run)
        X0.append(x0)
        P.append(run.alpha[:n_holds])
    with np.errstate(invalid="ignore"):
        nu = unobservability_indices(g.batch(np.array(X0), np.array(P)))
    ok = np.array([r.success for r in runs])
    return np.where(ok, nu, np.nan), runs


#: Indices of (φ, y_v, γ) in the plant state (φ, y_v, ẏ_v, γ).
ESTIMATED = np.array([0, 1, 3])


def long_term_gramian(
    setup: FoilObservabilitySetup,
    dynamics,
    reference,
    *,
    n_periods: int = 1,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
    phi_start: float = 0.0,
) -> dict:
    """Scaled (φ, y_v, γ) gramian along the closed-loop run tracking ``reference``.

    The run starts on the reference (``y_v = y_ref(φ_start)``, ``ẏ_v = ẏ_ref``)
    as in §5.4.1, the controller of Eq. 5.27 acting at ``control_rate`` with
    saturation; its applied α sequence is the known input of the gramian.

    Returns
    -------
    dict
        ``W`` (3×3), ``indices`` (:class:`ObservabilityIndices`), ``closed_loop``
        (``ClosedLoopResult``), ``success``, ``message``.
    """
    from workbench.models.foil import phase_rate, simulate_closed_loop

    tau = n_periods * setup.period
    w = phase_rate(dynamics)
    x0 = (
        phi_start,
        float(reference.value(phi_start)),
        float(reference.rate(phi_start, w)),
        setup.gamma,
    )
    run = simulate_closed_loop(
        dynamics, reference, t_final=tau, x0=x0, control_period=1.0 / control_rate
    )
    if not run.success:
        return {
            "W": np.full((3, 3), np.nan),
            "indices": observability_indices(np.full((3, 3), np.nan)),
            "closed_loop": run,
            "success": False,
            "message": run.message,
        }
    ev = long_term_evaluator(
        setup, dynamics, tau, sample_rate=sample_rate, control_rate=control_rate
    )
    scale4 = np.array([setup.state_scale[0], setup.state_scale[1], 1.0, setup.state_scale[2]])
    u = run.alpha[: ev.rule.n_intervals, None]
    try:
        W4 = ev.exact(
            np.array(x0), u, state_scale=scale4, output_scale=setup.output_scale(ev.n_outputs)
        )
    except GramianError as err:
        W = np.full((3, 3), np.nan)
        return {
            "W": W,
            "indices": observability_indices(W),
            "closed_loop": run,
            "success": False,
            "message": str(err),
        }
    W = W4[np.ix_(ESTIMATED, ESTIMATED)]
    ind = observability_indices(W)
    return {
        "W": W,
        "indices": ind,
        "closed_loop": run,
        "success": ind.success,
        "message": ind.message,
    }


def closest_trailing_edge_approach(setup: FoilObservabilitySetup, run) -> float:
    """Smallest circle-plane distance of a street vortex to the trailing edge, m.

    Taken at the closed-loop run's samples (``run.phi``, ``run.y_v``, ``run.alpha``,
    the instants at which the gramians sample the pressures when ``sample_rate``
    equals the control rate).  The Kutta circulation, and every pressure, is
    singular at the trailing edge, so this distance sets the size of the
    central-difference remainder of the empirical gramian, ``≈ C (ε D_y / d)²``
    (errata E5.4-1).
    """
    model = setup.model()
    z_te = complex(model.foil.zeta_te)
    return min(
        float(np.min(np.abs(model.street_vortices(ph, y, al, n_periods=2)[0] - z_te)))
        for ph, y, al in zip(run.phi, run.y_v, run.alpha)
    )


# ------------------------------------------------------------------ sensor ports
def port_positions(setup: FoilObservabilitySetup, fractions, sides) -> np.ndarray:
    """Foil-plane positions of surface ports at chord ``fractions`` on ``sides``."""
    from workbench.flow import JoukowskiFoil
    from workbench.numeric import Complex

    foil = JoukowskiFoil(chord=setup.chord, thickness=setup.thickness)
    theta = np.array([foil.surface_angle_at_chord_fraction(f, s) for f, s in zip(fractions, sides)])
    return foil.to_foil_plane(foil.circle_point(theta)).to_numpy()


def leading_edge(setup: FoilObservabilitySetup) -> complex:
    """Foil-plane leading edge (the reference port)."""
    from workbench.flow import JoukowskiFoil

    return complex(JoukowskiFoil(chord=setup.chord, thickness=setup.thickness).z_le)


@lru_cache(maxsize=8)
def port_information_evaluator(
    setup: FoilObservabilitySetup,
    dynamics,
    tau: float,
    *,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
) -> GramianEvaluator:
    """Evaluator whose outputs are ``p(reference) − p(port_i)`` for every candidate port.

    ``setup.sensors`` must list the reference port first, then the N candidates.
    The flow model measures consecutive differences ``dp_k = p_k − p_{k+1}``,
    so ``p_0 − p_i = Σ_{k<i} dp_k``: the outputs are ``L · H`` with L the
    lower-triangular matrix of ones (telescoping sum).
    """
    from workbench.models.foil import dynamics_function

    if setup.sensors is None or len(setup.sensors) < 2:
        raise ParameterError(
            "sensors", "setup.sensors must list the reference port and at least one candidate port"
        )
    H = setup.model().measurement_function()
    n_p = H.size1_out(0)
    L = ca.DM(np.tril(np.ones((n_p, n_p))))
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha", 1)
    y = L @ H(x=ca.vertcat(x[0], x[1], x[3]), alpha=alpha)["dp"]
    out = ca.Function("port_pressures", [x, alpha], [y], ["x", "alpha"], ["dp_ref"])
    n_hold = int(round(tau * control_rate))
    return GramianEvaluator(
        dynamics_function(dynamics), out, sampled_rule(tau, sample_rate, n_hold)
    )


def port_information(
    setup: FoilObservabilitySetup,
    dynamics,
    reference,
    *,
    n_periods: int = 1,
    sample_rate: float = 20.0,
    control_rate: float = 20.0,
) -> dict:
    """Per-port information matrices (N × 3 × 3, scaled) along the closed loop.

    Returns
    -------
    dict
        ``M`` (per-port gramians of (φ, y_v, γ), each port's difference to the
        reference divided by √R_p), ``closed_loop`` and ``success``.
    """
    from workbench.models.foil import phase_rate, simulate_closed_loop

    tau = n_periods * setup.period
    w = phase_rate(dynamics)
    x0 = (0.0, float(reference.value(0.0)), float(reference.rate(0.0, w)), setup.gamma)
    run = simulate_closed_loop(
        dynamics, reference, t_final=tau, x0=x0, control_period=1.0 / control_rate
    )
    ev = port_information_evaluator(
        setup, dynamics, tau, sample_rate=sample_rate, control_rate=control_rate
    )
    scale4 = np.array([setup.state_scale[0], setup.state_scale[1], 1.0, setup.state_scale[2]])
    u = run.alpha[: ev.rule.n_intervals, None]
    M4 = ev.exact_per_output(
        np.array(x0), u, state_scale=scale4, output_scale=setup.output_scale(ev.n_outputs)
    )
    M = M4[:, ESTIMATED][:, :, ESTIMATED]
    return {
        "M": 0.5 * (M + np.swapaxes(M, 1, 2)),
        "closed_loop": run,
        "success": bool(run.success and np.all(np.isfinite(M))),
    }
