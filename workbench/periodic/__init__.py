"""Periodic orbits: certified Newton shooting (``shooting``), Floquet multipliers with
their resolution (``floquet``), continuation with fold and period-doubling detection
(``continuation``), the Fig. 4.5 boundary of the reduced pendulum Eq. 4.12 (one solver,
the quarter-orbit fold curve ``fold_curve``, behind ``boundary.k1_max``; the simulation
criterion and the heteroclinic connection as cross-checks in ``global_bifurcation``)
and the Chaplygin fish's forward-swimming cycle (``sleigh_orbit``).

Flow maps with exact sensitivities live in :mod:`workbench.numeric` (``FlowMap``,
``IntegratorOptions``; re-exported here).
"""

from .boundary import (
    K1_MAX_METHODS,
    K1MaxResult,
    fold_boundary_by_continuation,
    k1_max,
    k1_max_by_cycle_family,
    k1_max_map,
)
from .continuation import (
    BIFURCATION_KINDS,
    Bifurcation,
    Branch,
    BranchPoint,
    ContinuationOptions,
    continue_periodic_orbit,
)
from .floquet import DEFAULT_RESOLUTION_RTOL, FloquetResult, floquet_analysis
from .flow import FlowMap, IntegratorOptions
from .fold_curve import (
    MELNIKOV_SLOPE,
    FoldCurveOptions,
    FoldPoint,
    boundary_from_fold_curve,
    fold_by_quarter_orbits,
    fold_curve,
    quarter_fold_function,
)
from .global_bifurcation import (
    BoundaryOptions,
    a_star,
    boundary_by_continuation,
    eq_4_15_flow,
    k1_max_by_connection,
    k1_max_by_simulation,
    pendulum_flow,
    spins_from_origin,
    splitting_function,
)
from .shooting import (
    OrbitCertificate,
    ShootingOptions,
    ShootingResult,
    ShootingSystem,
    as_flow_map,
    certify_orbit,
    limit_cycle_by_shooting,
)
from .sleigh_orbit import (
    LongSimulationResult,
    OrbitStatistics,
    SleighCycle,
    cycle_by_long_simulation,
    forward_swimming_cycle,
    orbit_statistics,
    sleigh_flow,
)

__all__ = [
    "BIFURCATION_KINDS",
    "Bifurcation",
    "BoundaryOptions",
    "Branch",
    "BranchPoint",
    "ContinuationOptions",
    "DEFAULT_RESOLUTION_RTOL",
    "FloquetResult",
    "FlowMap",
    "FoldCurveOptions",
    "FoldPoint",
    "IntegratorOptions",
    "K1MaxResult",
    "K1_MAX_METHODS",
    "LongSimulationResult",
    "MELNIKOV_SLOPE",
    "OrbitCertificate",
    "OrbitStatistics",
    "ShootingOptions",
    "ShootingResult",
    "ShootingSystem",
    "SleighCycle",
    "a_star",
    "as_flow_map",
    "boundary_by_continuation",
    "boundary_from_fold_curve",
    "certify_orbit",
    "continue_periodic_orbit",
    "cycle_by_long_simulation",
    "eq_4_15_flow",
    "floquet_analysis",
    "fold_boundary_by_continuation",
    "fold_by_quarter_orbits",
    "fold_curve",
    "forward_swimming_cycle",
    "k1_max",
    "k1_max_by_connection",
    "k1_max_by_cycle_family",
    "k1_max_by_simulation",
    "k1_max_map",
    "limit_cycle_by_shooting",
    "orbit_statistics",
    "pendulum_flow",
    "quarter_fold_function",
    "sleigh_flow",
    "spins_from_origin",
    "splitting_function",
]
