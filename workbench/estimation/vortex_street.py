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
:class:`workbench.flow.FoilInStreet` (Eqs. 5.18-5.20), with the tensor-grid
fast path ``pressure_differences_on_grid`` for the grid filter; a state that
puts a sensor on a vortex core predicts NaN and gets zero likelihood.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ._validation import check_nonnegative, check_positive
from .statespace import StateSpaceModel

STATE_NAMES = ("phi", "y_v", "gamma")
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


def vortex_street_model(flow, cross_stream_step: CrossStreamStep, *, R_p: float,
                        diffusion: tuple[float, float, float]) -> StateSpaceModel:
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
    """
    R_p = check_positive("R_p", R_p, what="pressure-difference noise variance in Pa^2 (49, §5.5.1)")
    q = tuple(check_nonnegative(f"diffusion[{i}]", v, what="process-noise variance rate")
              for i, v in enumerate(diffusion))
    phase_rate = 2.0 * np.pi * flow.U / flow.spacing  # Eq. 5.26

    def translation(u: FoilInput, dt: float) -> np.ndarray:
        dy, _ = cross_stream_step(u.ydot_v, u.alpha, dt)
        return np.array([phase_rate * dt, dy, 0.0])

    def transition(x: np.ndarray, u: FoilInput, dt: float) -> np.ndarray:
        return x + translation(u, dt)

    def measurement(x: np.ndarray, u: FoilInput) -> np.ndarray:
        x = np.atleast_2d(x)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # vortex-core states are NaN by design
            return flow.pressure_differences(x[:, 0], x[:, 1], x[:, 2], u.alpha)

    def measurement_grid(nodes, u: FoilInput) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return flow.pressure_differences_on_grid(nodes[0], nodes[1], nodes[2], u.alpha)

    return StateSpaceModel(STATE_NAMES, (2 * np.pi, None, None), transition, measurement,
                           R_p * np.eye(flow.n_measurements), np.array(q),
                           translation=translation, measurement_grid=measurement_grid,
                           measurement_key=lambda u: float(u.alpha))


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
        return (foil.optimal_observability_reference(self.params.h) if path == 1
                else foil.karman_gait_reference(self.params.h))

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
