"""Named estimator configurations for the vortex street (the benchmark's strategies).

Each name builds one filter on the same model and prior box, so a problem
or test can loop over them and demand comparable answers:

``grid``              the dissertation's fixed grid, order-1 shift, node likelihood
``grid-tempered``     the same with ``R`` inflated by ``tempering``
``grid-cell``         fixed grid, cell-averaged likelihood (R + in-cell variance)
``grid-moving``       grid moving with the dynamics (no interpolation), node likelihood
``grid-moving-cell``  moving grid and cell-averaged likelihood
``grid-fine``         moving grid on the fine grid (default 100 x 100 x 50)
``ukf``               filterpy UKF from the prior box's mean and covariance
``ukf-local``         the same UKF started near the truth (an informative prior: mean drawn
                      from ``N(truth, diag(local_prior_sd^2))``, covariance ``diag(local_prior_sd^2)``)
                      -- the UKF's local performance, not a fair global competitor
``particle``          bootstrap (SIR) filter, systematic resampling
``particle-regularised``  regularised filter (Liu--West-shrunk kernel roughening)
``particle-progressive``  regularised filter with progressive correction of sharp likelihoods
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import ParameterError, check_choice, check_int, check_positive
from .grid import GridAxis, GridBayesFilter, GridFilterOptions
from .particle import ParticleFilter, ParticleOptions, uniform_particles
from .protocol import DEFAULT_GATE_SIGMA
from .statespace import StateSpaceModel
from .ukf import UKFOptions, UnscentedFilter

ESTIMATORS = ("grid", "grid-tempered", "grid-cell", "grid-moving", "grid-moving-cell",
              "grid-fine", "ukf", "ukf-local", "particle", "particle-regularised",
              "particle-progressive")


@dataclass(frozen=True)
class GridSize:
    """Grid sizes of the Bayesian filter, ``(m_phi, m_y, m_gamma)`` (30 x 30 x 15, §5.5.1)."""

    m_phi: int = 30    #: nodes on the periodic phase axis
    m_y: int = 30      #: nodes on the cross-stream axis
    m_gamma: int = 15  #: nodes on the strength axis

    def __post_init__(self) -> None:
        for name in ("m_phi", "m_y", "m_gamma"):
            check_int(name, getattr(self, name), 2, what="grid nodes on this axis")

    @property
    def sizes(self) -> tuple[int, int, int]:
        return (self.m_phi, self.m_y, self.m_gamma)


@dataclass(frozen=True)
class PriorBox:
    """The uniform prior over ``phi in [-pi, pi)``, ``y_v`` and ``gamma`` ranges (§5.2.2)."""

    y_v_min: float
    y_v_max: float
    gamma_min: float
    gamma_max: float

    def __post_init__(self) -> None:
        if not (self.y_v_min < self.y_v_max):
            raise ParameterError("prior.y_v_min", f"prior.y_v_min must be < prior.y_v_max "
                                 f"(got {self.y_v_min!r} >= {self.y_v_max!r})", self.y_v_min)
        if not (0.0 < self.gamma_min < self.gamma_max):
            raise ParameterError("prior.gamma_min", f"prior needs 0 < gamma_min < gamma_max "
                                 f"(got {self.gamma_min!r}, {self.gamma_max!r})", self.gamma_min)

    @property
    def lower(self) -> np.ndarray:
        return np.array([-np.pi, self.y_v_min, self.gamma_min])

    @property
    def upper(self) -> np.ndarray:
        return np.array([np.pi, self.y_v_max, self.gamma_max])

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Per-state flags: ``x`` is inside the box (phi always is)."""
        x = np.asarray(x, float)
        return (x >= self.lower) & (x <= self.upper) | np.array([True, False, False])

    def axes(self, sizes: tuple[int, int, int]) -> list[GridAxis]:
        """Grid axes of the box with ``sizes = (m_phi, m_y, m_gamma)``."""
        return [GridAxis("phi", -np.pi, np.pi, sizes[0], periodic=True),
                GridAxis("y_v", self.y_v_min, self.y_v_max, sizes[1]),
                GridAxis("gamma", self.gamma_min, self.gamma_max, sizes[2])]


@dataclass(frozen=True)
class EstimatorSettings:
    """Numerical settings shared by the named estimators.

    Parameters
    ----------
    grid : (m_phi, m_y, m_gamma)
        Coarse grid (30 x 30 x 15, §5.5.1).
    fine_grid : (m_phi, m_y, m_gamma)
        Grid of ``grid-fine``.
    tempering : float
        ``R`` multiplier of ``grid-tempered``.
    n_particles : int
    gate_sigma : float or None
        Innovation gate, predictive standard deviations.
    max_bytes : float
        Memory budget of a grid.
    local_prior_sd : (phi, y_v, gamma)
        Prior standard deviations of ``ukf-local`` (rad, m, m^2/s).
    """

    grid: tuple[int, int, int] = (30, 30, 15)
    fine_grid: tuple[int, int, int] = (100, 100, 50)
    tempering: float = 4.0
    n_particles: int = 1000
    gate_sigma: float | None = DEFAULT_GATE_SIGMA
    max_bytes: float = 1.0e9
    local_prior_sd: tuple[float, float, float] = (0.3, 0.02, 0.01)

    def __post_init__(self) -> None:
        for name in ("grid", "fine_grid"):
            sizes = getattr(self, name)
            if len(sizes) != 3:
                raise ParameterError(name, f"{name} must be (m_phi, m_y, m_gamma) (got {sizes!r})", sizes)
            for s in sizes:
                check_int(f"{name} size", s, 2, what="grid nodes per axis")
        check_positive("tempering", self.tempering, what="R inflation of grid-tempered")
        check_int("n_particles", self.n_particles, 2, what="number of particles")


def make_estimator(name: str, model: StateSpaceModel, prior: PriorBox,
                   settings: EstimatorSettings, rng: np.random.Generator,
                   truth: np.ndarray | None = None):
    """Build the estimator called ``name`` (one of ``ESTIMATORS``); ``ukf-local`` needs ``truth``."""
    check_choice("estimator", name, ESTIMATORS, what="which filter runs in the loop")
    gate = dict(gate_sigma=settings.gate_sigma)
    if name.startswith("grid"):
        sizes = settings.fine_grid if name == "grid-fine" else settings.grid
        opts = GridFilterOptions(
            forecast="moving" if ("moving" in name or name == "grid-fine") else "interpolate",
            likelihood="cell" if name.endswith("cell") else "point",
            tempering=settings.tempering if name == "grid-tempered" else 1.0,
            max_bytes=settings.max_bytes)
        return GridBayesFilter(model, prior.axes(sizes), opts, **gate)
    if name == "ukf-local":
        if truth is None:
            raise ParameterError("estimator", "estimator 'ukf-local' needs the truth to centre its prior")
        sd = np.asarray(settings.local_prior_sd, float)
        mean = model.wrap(np.asarray(truth, float) + sd * rng.standard_normal(3))
        return UnscentedFilter(model, mean, np.diag(sd ** 2), UKFOptions(), **gate)
    if name == "ukf":
        mean = 0.5 * (prior.lower + prior.upper)
        var = (prior.upper - prior.lower) ** 2 / 12.0  # variance of the uniform prior box
        return UnscentedFilter(model, mean, np.diag(var), UKFOptions(), **gate)
    opts = ParticleOptions(n_particles=settings.n_particles, regularise=name != "particle",
                           progressive=name == "particle-progressive")
    x0 = uniform_particles(prior.lower, prior.upper, settings.n_particles, rng)
    return ParticleFilter(model, x0, rng, opts, **gate)
