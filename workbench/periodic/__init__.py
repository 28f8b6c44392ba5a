"""Periodic orbits: flow maps with exact sensitivities (``flow``), Newton
shooting (``shooting``), Floquet multipliers (``floquet``), continuation
(``continuation``), the global bifurcation of the reduced pendulum Eq. 4.12
(``global_bifurcation``) and the Chaplygin fish's forward-swimming cycle
(``sleigh_orbit``).
"""

from .continuation import Branch, BranchPoint, ContinuationOptions, continue_periodic_orbit
from .cycle_fold import (cycle_gain, fold_boundary_by_continuation, fold_by_newton, half_return,
                         k1_max_by_cycle_family, NoReturnError)
from .floquet import floquet_analysis, FloquetResult
from .flow import FlowMap, IntegratorOptions
from .fold_curve import (boundary_from_fold_curve, fold_by_quarter_orbits, fold_curve,
                         FoldCurveOptions, MELNIKOV_SLOPE, quarter_fold_function)
from .fold_newton import fold_point, fold_system_function, FoldOptions, FoldPoint
from .global_bifurcation import (a_star, boundary_by_continuation, BoundaryOptions, eq_4_15_flow,
                                 k1_max_by_connection, k1_max_by_simulation, pendulum_flow,
                                 spins_from_origin, splitting_function)
from .shooting import limit_cycle_by_shooting, ShootingOptions, ShootingResult, ShootingSystem
from .sleigh_orbit import (cycle_by_long_simulation, forward_swimming_cycle, LongSimulationResult,
                           orbit_statistics, OrbitStatistics, sleigh_flow, SleighCycle)

__all__ = [
    "BoundaryOptions", "Branch", "BranchPoint", "ContinuationOptions", "FloquetResult", "FlowMap",
    "FoldCurveOptions", "FoldOptions", "FoldPoint", "IntegratorOptions", "LongSimulationResult",
    "MELNIKOV_SLOPE", "NoReturnError", "OrbitStatistics", "ShootingOptions", "ShootingResult",
    "ShootingSystem", "SleighCycle", "a_star", "boundary_by_continuation",
    "boundary_from_fold_curve", "continue_periodic_orbit", "cycle_by_long_simulation",
    "cycle_gain", "eq_4_15_flow", "floquet_analysis", "fold_boundary_by_continuation",
    "fold_by_newton", "fold_by_quarter_orbits", "fold_curve", "fold_point", "fold_system_function",
    "forward_swimming_cycle", "half_return", "k1_max_by_connection", "k1_max_by_cycle_family",
    "k1_max_by_simulation", "limit_cycle_by_shooting", "orbit_statistics", "pendulum_flow",
    "quarter_fold_function", "sleigh_flow", "spins_from_origin", "splitting_function",
]
