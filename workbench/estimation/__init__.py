"""Estimators for the vortex street (dissertation §2.3, §5.2, §5.5).

One protocol (``predict(u, dt)`` / ``update(z, u=None)`` / ``estimate()``) over
a shared :class:`StateSpaceModel`, implemented by the n-dimensional grid
Bayesian filter, filterpy's unscented Kalman filter (angle-aware) and the
bootstrap / regularised particle filters; a linear-Gaussian test model with
its exact Kalman reference; consistency metrics and fault injection.
"""

from .grid import GridAxis, GridBayesFilter, GridFilterOptions, grid_memory_bytes
from .linear_gaussian import LinearGaussianSystem, kalman_reference
from .particle import ParticleFilter, ParticleOptions, resample_indices, uniform_particles
from .protocol import Estimator, FilterCounters, StateEstimate, UpdateOutcome
from .statespace import StateSpaceModel, weighted_mean, wrap_periodic
from .ukf import UKFOptions, UnscentedFilter

__all__ = [
    "Estimator", "FilterCounters", "GridAxis", "GridBayesFilter", "GridFilterOptions",
    "LinearGaussianSystem", "ParticleFilter", "ParticleOptions", "StateEstimate",
    "StateSpaceModel", "UKFOptions", "UnscentedFilter", "UpdateOutcome", "grid_memory_bytes",
    "kalman_reference", "resample_indices", "uniform_particles", "weighted_mean", "wrap_periodic",
]
