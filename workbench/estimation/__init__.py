"""State estimation for any state-space model (dissertation §2.3, §5.2, §5.5).

One protocol (``predict(u, dt)`` / ``update(z, u=None)`` / ``estimate()``) over
a shared :class:`StateSpaceModel` (any dimension, diagonal or correlated
process noise, continuous or discrete time), implemented by the
n-dimensional grid Bayesian filter, the unscented Kalman filter
(angle-aware) and the bootstrap / regularised particle filters, all built by
:func:`make_estimator` from a registry of estimator specs and a prior
(:class:`BoxPrior`, :class:`GaussianPrior`, :class:`LogDensityPrior`); a
linear-Gaussian test model with its exact Kalman reference; the
vortex-street model on the flow model of §5.1; the closed loop of Fig. 5.1;
consistency metrics and fault injection.
"""

from .closed_loop import LoopRun, LoopSettings, run_closed_loop
from .factory import (
    EstimatorSettings,
    GridSize,
    PriorBox,
    default_grid_size,
    grid_axes,
    make_estimator,
)
from .faults import FaultPlan, FaultSpec, plan_faults
from .grid import GridAxis, GridBayesFilter, GridFilterOptions, grid_memory_bytes
from .linear_gaussian import LinearGaussianSystem, kalman_reference
from .particle import ParticleFilter, ParticleOptions, resample_indices, uniform_particles
from .priors import BoxPrior, GaussianPrior, LogDensityPrior, Prior
from .protocol import Estimator, FilterCounters, StateEstimate, UpdateOutcome
from .registry import (
    ESTIMATORS,
    EstimatorRequest,
    EstimatorSpec,
    estimator_names,
    estimator_spec,
    register_estimator,
)
from .statespace import StateSpaceModel, weighted_mean, wrap_periodic
from .ukf import UKFOptions, UnscentedFilter
from .vortex_street import FoilInput, FoilPlantAdapter, vortex_street_model

__all__ = [
    "BoxPrior",
    "ESTIMATORS",
    "Estimator",
    "EstimatorRequest",
    "EstimatorSettings",
    "EstimatorSpec",
    "FaultPlan",
    "FaultSpec",
    "FilterCounters",
    "FoilInput",
    "FoilPlantAdapter",
    "GaussianPrior",
    "GridAxis",
    "GridBayesFilter",
    "GridFilterOptions",
    "GridSize",
    "LinearGaussianSystem",
    "LogDensityPrior",
    "LoopRun",
    "LoopSettings",
    "ParticleFilter",
    "ParticleOptions",
    "Prior",
    "PriorBox",
    "StateEstimate",
    "StateSpaceModel",
    "UKFOptions",
    "UnscentedFilter",
    "UpdateOutcome",
    "default_grid_size",
    "estimator_names",
    "estimator_spec",
    "grid_axes",
    "grid_memory_bytes",
    "kalman_reference",
    "make_estimator",
    "plan_faults",
    "register_estimator",
    "resample_indices",
    "run_closed_loop",
    "uniform_particles",
    "vortex_street_model",
    "weighted_mean",
    "wrap_periodic",
]
