"""The vortex-street estimation model of §5.2 as a :class:`StateSpaceModel`.

State ``X = (phi, y_v, gamma)`` (Eq. 5.23 and §5.2.5): street phase
(periodic, ``[-pi, pi)``), cross-stream position of the primary vortex
relative to the foil (m) and vortex strength (m^2/s). Input
:class:`FoilInput` ``(alpha, ydot_v)``: the angle of attack held over the
step and in effect when the measurement is taken, and the rate ``dy_v/dt``
at the start of the step, which the foil knows from its own motion (the
street does not move cross-stream, so ``dy_v/dt = -dy_foil/dt``).

Dynamics (§5.3): ``phi`` advances at ``2 pi U / a`` (Eq. 5.26), ``gamma`` is
constant, and ``y_v`` moves by the foil's known displacement over the step,
supplied by ``cross_stream_step(ydot_v, alpha, dt) -> (dy_v, ydot_v_end)``
(the foil dynamics Eqs. 5.24-5.25 of :mod:`workbench.models.foil`). The
transition is therefore a uniform translation, which the grid filter
shifts exactly. Measurements are the pressure differences of
:class:`workbench.flow.FoilInStreet` (Eqs. 5.18-5.20), evaluated at any
batch of states (and on a tensor grid) by the compiled
:class:`workbench.flow.batched.BatchedMeasurement` of the flow's CasADi ``H``;
a state that puts a sensor on a vortex core predicts NaN and gets zero
likelihood.

Given ``alpha_max``, the model also offers a ``measurement_table``: on a
fixed grid ``H`` is tabulated once over ``|alpha| <= alpha_max``
(:mod:`workbench.estimation.alpha_table`), so the closed loop, whose angle
of attack changes every step, does not re-evaluate the flow on the grid.
A moving grid (point-mass remedy) cannot use it: its nodes move by
``2 pi U dt / a`` in ``phi`` and by the foil's displacement in ``y_v``, real
numbers that put them on no fixed lattice, and a table over ``(phi, y_v)``
would reintroduce the interpolation error the moving grid exists to avoid.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np

from workbench.flow.batched import BatchedMeasurement
from workbench.params import check_nonnegative, check_positive

from .alpha_table import DEFAULT_N_ALPHA, AlphaTable, QuadraticAxisExpansion
from .statespace import StateSpaceModel

STATE_NAMES = ("phi", "y_v", "gamma")
#: Default accepted error of the H table, in units of sqrt(R_p) (0.07 Pa at 49 Pa^2).
DEFAULT_TABLE_ATOL_SIGMA = 0.01
CrossStreamStep = Callable[[float, float, float], tuple[float, float]]


@dataclass(frozen=True)
class FoilInput:
    """Known input of one step.

    Attributes
    ----------
    alpha : float
        Angle of attack (rad), held over the step and in effect at the measurement.
    ydot_v : float
        ``dy_v/dt`` at the start of the step (m/s), known from the foil's own motion.
    """

    alpha: float
    ydot_v: float = 0.0


def vortex_street_model(
    flow,
    cross_stream_step: CrossStreamStep,
    *,
    R_p: float,
    diffusion: tuple[float, float, float],
    alpha_max: float | None = None,
    n_alpha: int = DEFAULT_N_ALPHA,
    table_atol_sigma: float = DEFAULT_TABLE_ATOL_SIGMA,
) -> StateSpaceModel:
    """Build the §5.2 model on a flow model and the foil's cross-stream step.

    Parameters
    ----------
    flow : workbench.flow.FoilInStreet
        Measurement model (pressure differences between consecutive sensors).
    cross_stream_step : callable ``(ydot_v, alpha, dt) -> (dy_v, ydot_v_end)``
        Exact change of ``y_v`` and its rate over ``dt`` with ``alpha`` held
        (from the foil dynamics Eqs. 5.24-5.25).
    R_p : float
        Variance of each pressure-difference channel, Pa^2 (49 Pa^2, §5.5.1);
        ``R = R_p I`` (the text's ``R = diag(R_p ... R_p)``).
    diffusion : (q_phi, q_y_v, q_gamma)
        Process-noise variance rates (rad^2/s, m^2/s, m^4/s^3), the blur of §5.2.4.
    alpha_max : float, optional
        Saturation limit of the angle of attack (rad). Given, the model offers
        a ``measurement_table``: ``H`` tabulated on a fixed grid at ``n_alpha``
        angles over ``[-alpha_max, alpha_max]`` and three ``gamma`` values
        (exact: ``H`` is quadratic in ``gamma``), interpolated cubically in ``alpha``.
    n_alpha : int
        Tabulated angles (default ``DEFAULT_N_ALPHA``).
    table_atol_sigma : float
        Accepted table error in units of ``sqrt(R_p)`` (default 0.01, i.e.
        0.07 Pa at R_p = 49 Pa^2); nodes above it are evaluated directly.

    Every evaluation of ``H`` (the truth, sigma points, particles, moving grid
    nodes, the table) goes through one compiled kernel of the flow's CasADi
    ``H`` (:class:`~workbench.flow.batched.BatchedMeasurement`).
    """
    R_p = check_positive("R_p", R_p, what="pressure-difference noise variance in Pa^2 (49, §5.5.1)")
    q = tuple(
        check_nonnegative(f"diffusion[{i}]", v, what="process-noise variance rate")
        for i, v in enumerate(diffusion)
    )
    phase_rate = 2.0 * np.pi * flow.U / flow.spacing  # Eq. 5.26

    def translation(u: FoilInput, dt: float) -> np.ndarray:
        dy, _ = cross_stream_step(u.ydot_v, u.alpha, dt)
        return np.array([phase_rate * dt, dy, 0.0])

    def transition(x: np.ndarray, u: FoilInput, dt: float) -> np.ndarray:
        return x + translation(u, dt)

    H = flow.measurement_function()  # CasADi H(x, alpha), built once by the flow model
    batched = BatchedMeasurement(flow)  # that H compiled for batches (on first use)

    def measurement(x: np.ndarray, u: FoilInput) -> np.ndarray:
        return batched(np.atleast_2d(x), u.alpha)  # a sensor on a vortex core: NaN

    def measurement_grid(nodes, u: FoilInput) -> np.ndarray:
        return batched.on_grid(nodes[0], nodes[1], nodes[2], u.alpha)

    table = None
    if alpha_max is not None:
        alpha_max = check_positive(
            "alpha_max", alpha_max, what="angle-of-attack limit of the H table, rad"
        )
        table_atol_sigma = check_positive(
            "table_atol_sigma",
            table_atol_sigma,
            what="accepted H-table error in units of sqrt(R_p)",
        )
        table = _CachedTables(
            partial(
                _alpha_table,
                batched,
                alpha_max=alpha_max,
                n_alpha=n_alpha,
                atol=table_atol_sigma * np.sqrt(R_p),
            )
        )

    return StateSpaceModel(
        STATE_NAMES,
        (2 * np.pi, None, None),
        transition,
        measurement,
        R_p * np.eye(flow.n_measurements),
        np.array(q),
        translation=translation,
        measurement_grid=measurement_grid,
        measurement_key=lambda u: float(u.alpha),
        measurement_table=table,
        casadi_measurement=(H, lambda u: [float(u.alpha)]),
    )


def _alpha_table(
    batched: BatchedMeasurement,
    nodes,
    max_bytes: float,
    *,
    alpha_max: float,
    n_alpha: int,
    atol: float,
):
    """``u -> H`` on the fixed grid ``nodes`` from an :class:`AlphaTable` at three ``gamma`` values."""
    phi, y_v, gamma = (np.asarray(x, float) for x in nodes)
    g3 = np.array(
        [gamma[0], 0.5 * (gamma[0] + gamma[-1]), gamma[-1]]
    )  # spans the axis: well conditioned

    def evaluate(alpha):
        return batched.on_grid(phi, y_v, g3, alpha)

    def evaluate_subset(alpha, index):
        i, j = index
        x = np.column_stack(
            [np.repeat(phi[i], g3.size), np.repeat(y_v[j], g3.size), np.tile(g3, i.size)]
        )
        return batched(x, alpha).reshape(i.size, g3.size, -1)

    def evaluate_subset_batch(alphas, index):
        return np.stack([evaluate_subset(float(a), index) for a in np.asarray(alphas, float)])

    tab = AlphaTable(
        evaluate,
        alpha_max,
        n_alpha,
        max_bytes,
        atol=atol,
        n_lead=2,
        evaluate_subset=evaluate_subset,
        evaluate_subset_batch=evaluate_subset_batch,
        expand=QuadraticAxisExpansion(g3, gamma, axis=2),
    )
    return TabulatedMeasurement(tab)


class _CachedTables:
    """Build each grid's table once per model: filters on the same grid (seeds of a
    benchmark, the runs of a sweep worker) share it (it is read-only)."""

    def __init__(self, build) -> None:
        self._build = build
        self._tables: dict = {}

    def __call__(self, nodes, max_bytes: float):
        key = (tuple(np.asarray(x, float).tobytes() for x in nodes), float(max_bytes))
        if key not in self._tables:
            self._tables[key] = self._build(nodes, max_bytes)
        return self._tables[key]


@dataclass(frozen=True, eq=False)
class TabulatedMeasurement:
    """``u -> H`` on a fixed grid from an angle-of-attack table (``u.alpha``)."""

    table: AlphaTable

    def __call__(self, u: FoilInput) -> np.ndarray:
        return self.table(u.alpha)

    def factored(self, u: FoilInput) -> tuple[np.ndarray, np.ndarray]:
        """``(v, L)`` with ``H[..., g, c] = sum_t L[t, g] v[..., t, c]``: the table's values at the
        three tabulated ``gamma`` and the quadratic Lagrange basis onto the full ``gamma`` axis
        (the last grid axis), so the grid filter can fuse the expansion into its update."""
        return self.table.raw(u.alpha), self.table.expand.basis


def phase_rate(flow) -> float:
    """``dphi/dt = 2 pi U / a`` (Eq. 5.26), rad/s."""
    return 2.0 * np.pi * flow.U / flow.spacing


def initial_phase(phi: np.ndarray, t: np.ndarray, flow) -> np.ndarray:
    """``phi_0 = phi(t) - 2 pi U t / a`` (Eq. 5.31), wrapped to ``[-pi, pi)``."""
    return (np.asarray(phi) - phase_rate(flow) * np.asarray(t) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class FoilPlantAdapter:
    """The foil dynamics of :mod:`workbench.models.foil` as the loop's ``FoilPlant``.

    Parameters
    ----------
    params : workbench.models.foil.FoilDynamicsParams
        Mass, damping, lift area, gains (Eqs. 5.24-5.27).
    """

    params: object

    def _ref(self, path: int):
        from workbench.models import foil

        return (
            foil.optimal_observability_reference(self.params.h)
            if path == 1
            else foil.karman_gait_reference(self.params.h)
        )

    def cross_stream_step(self, ydot_v: float, alpha: float, dt: float) -> tuple[float, float]:
        """Exact ``(dy_v, ydot_v_end)`` of Eq. 5.25 with ``alpha`` held over ``dt``."""
        from workbench.models.foil import cross_stream_step

        dy, v = cross_stream_step(0.0, ydot_v, alpha, dt, self.params)
        return float(dy), float(v)

    def control(self, phi: float, y_v: float, ydot_v: float, path: int) -> float:
        """Unsaturated Eq. 5.27 for reference ``path``."""
        from workbench.models.foil import feedback_linearising_alpha

        return float(feedback_linearising_alpha(phi, y_v, ydot_v, self._ref(path), self.params))

    def reference(self, phi: np.ndarray, path: int) -> np.ndarray:
        """``y_v,ref(phi)``, Eq. 5.29 (path 1) or 5.30 (path 2)."""
        return self._ref(path).value(np.asarray(phi, float))
