"""Estimators for the vortex street (dissertation §2.3, §5.2, §5.5).

One protocol (``predict(u, dt)`` / ``update(z, u=None)`` / ``estimate()``) over
a shared :class:`StateSpaceModel`, implemented by the n-dimensional grid
Bayesian filter, filterpy's unscented Kalman filter (angle-aware) and the
bootstrap / regularised particle filters; a linear-Gaussian test model with
its exact Kalman reference; the vortex-street model on the flow model of
§5.1; the closed loop of Fig. 5.1; consistency metrics and fault injection.
"""

from .closed_loop import LoopRun, LoopSettings, run_closed_loop
from .factory import ESTIMATORS, EstimatorSettings, GridSize, PriorBox, make_estimator
from .faults import FaultPlan, FaultSpec, plan_faults
from .grid import GridAxis, GridBayesFilter, GridFilterOptions, grid_memory_bytes
from .linear_gaussian import LinearGaussianSystem, kalman_reference
from .particle import ParticleFilter, ParticleOptions, resample_indices, uniform_particles
from .protocol import Estimator, FilterCounters, StateEstimate, UpdateOutcome
from .statespace import StateSpaceModel, weighted_mean, wrap_periodic
from .ukf import UKFOptions, UnscentedFilter
from .vortex_street import FoilInput, FoilPlantAdapter, vortex_street_model

__all__ = [
    "ESTIMATORS", "Estimator", "EstimatorSettings", "FaultPlan", "FaultSpec", "FilterCounters",
    "FoilInput", "FoilPlantAdapter", "GridAxis", "GridBayesFilter", "GridFilterOptions", "GridSize",
    "LinearGaussianSystem", "LoopRun", "LoopSettings", "ParticleFilter", "ParticleOptions", "PriorBox",
    "StateEstimate", "StateSpaceModel", "UKFOptions", "UnscentedFilter", "UpdateOutcome",
    "grid_memory_bytes", "kalman_reference", "make_estimator", "plan_faults", "resample_indices",
    "run_closed_loop", "uniform_particles", "vortex_street_model", "weighted_mean", "wrap_periodic",
]
