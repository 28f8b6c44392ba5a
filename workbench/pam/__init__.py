"""Probabilistic analytical modeling of predator-prey pursuit (Free 2019, ch. 3).

Densities fitted to kinematics (``densities``), quadrature rules
(``quadrature``), the zebrafish probability of capture on approach P_CoA
(``zebrafish``), the bluefish capture-time statistics (``bluefish``), the
optimal pursuit angle (``pursuit_angle``), the strike-success fit
(``strike``), trial CSV input (``trials``) and the deviated-pure-pursuit fit
of a trial (``dpp_fit``), and the zebrafish escape of a recorded approach
(``escape_fit``).
"""

from .bluefish import (
    BluefishModel,
    CaptureQuadrature,
    CaptureStatistics,
    MonteCarloCapture,
    capture_cdf,
    capture_statistics,
    captures,
    intercept_angle,
    monte_carlo_capture,
    sample_time_to_capture,
    simulate_dpp_capture,
    summarize_capture_times,
    tc_median,
    time_to_capture,
)
from .densities import (
    BivariateLognormal,
    Lognormal,
    VonMises,
    fit_bivariate_lognormal,
    fit_lognormal,
    fit_von_mises,
    wrap_angle,
)
from .dpp_fit import DPPFit, DPPFitSettings, fit_dpp_trial, fit_dpp_trials
from .escape_fit import EscapeFit, fit_escape_trial, simulate_escape_trial, synthetic_escape_trials
from .pursuit_angle import (
    PursuitAngleOptimum,
    optimal_mean_pursuit_angle,
    optimal_pursuit_angle_deterministic,
    truncated_expectation_function,
)
from .quadrature import CompositeRule, composite_legendre, gauss_hermite_normal, legendre_nodes
from .strike import StrikeFit, fit_strike_success
from .trials import (
    COLUMNS,
    Trial,
    TrialKinematics,
    kinematics,
    read_trials_csv,
    simulate_dpp_trial,
    synthetic_trials,
    write_trials_csv,
)
from .zebrafish import (
    Eq311Result,
    HybridTrajectory,
    MonteCarloPCoA,
    StrikeSuccess,
    SurvivalSimulation,
    ZebrafishModel,
    ZebrafishQuadrature,
    first_crossing,
    min_range_kinematic,
    monte_carlo_p_capture,
    p_capture_analytic,
    p_capture_eq311,
    range_after_detection,
    simulate_hybrid_trajectory,
    simulate_repeated_approaches,
    strike_distance_nodes,
    survival_analytic,
)

__all__ = [
    "BivariateLognormal",
    "BluefishModel",
    "COLUMNS",
    "CaptureQuadrature",
    "CaptureStatistics",
    "CompositeRule",
    "DPPFit",
    "DPPFitSettings",
    "Eq311Result",
    "EscapeFit",
    "HybridTrajectory",
    "Lognormal",
    "MonteCarloCapture",
    "MonteCarloPCoA",
    "PursuitAngleOptimum",
    "StrikeFit",
    "StrikeSuccess",
    "SurvivalSimulation",
    "Trial",
    "TrialKinematics",
    "VonMises",
    "ZebrafishModel",
    "ZebrafishQuadrature",
    "capture_cdf",
    "capture_statistics",
    "captures",
    "composite_legendre",
    "first_crossing",
    "fit_bivariate_lognormal",
    "fit_dpp_trial",
    "fit_dpp_trials",
    "fit_escape_trial",
    "fit_lognormal",
    "fit_strike_success",
    "fit_von_mises",
    "gauss_hermite_normal",
    "intercept_angle",
    "kinematics",
    "legendre_nodes",
    "min_range_kinematic",
    "monte_carlo_capture",
    "monte_carlo_p_capture",
    "optimal_mean_pursuit_angle",
    "optimal_pursuit_angle_deterministic",
    "p_capture_analytic",
    "p_capture_eq311",
    "range_after_detection",
    "read_trials_csv",
    "sample_time_to_capture",
    "simulate_dpp_capture",
    "simulate_dpp_trial",
    "simulate_escape_trial",
    "simulate_hybrid_trajectory",
    "simulate_repeated_approaches",
    "strike_distance_nodes",
    "summarize_capture_times",
    "survival_analytic",
    "synthetic_escape_trials",
    "synthetic_trials",
    "tc_median",
    "time_to_capture",
    "truncated_expectation_function",
    "wrap_angle",
    "write_trials_csv",
]
