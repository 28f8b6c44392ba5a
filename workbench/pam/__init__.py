"""Probabilistic analytical modeling of predator-prey pursuit (Free 2019, ch. 3).

Densities fitted to kinematics (``densities``), quadrature rules
(``quadrature``), the zebrafish probability of capture on approach P_CoA
(``zebrafish``), the bluefish capture-time statistics (``bluefish``), the
optimal pursuit angle (``pursuit_angle``), the strike-success fit
(``strike``), trial CSV input (``trials``) and the deviated-pure-pursuit fit
of a trial (``dpp_fit``), and the zebrafish escape of a recorded approach
(``escape_fit``).
"""

from .bluefish import (BluefishModel, capture_cdf, capture_statistics, CaptureQuadrature, captures,
                       CaptureStatistics, intercept_angle, monte_carlo_capture, MonteCarloCapture,
                       sample_time_to_capture, simulate_dpp_capture, summarize_capture_times,
                       tc_median, time_to_capture)
from .densities import (BivariateLognormal, fit_bivariate_lognormal, fit_lognormal, fit_von_mises,
                        Lognormal, VonMises, wrap_angle)
from .dpp_fit import DPPFit, DPPFitSettings, fit_dpp_trial, fit_dpp_trials
from .escape_fit import (EscapeFit, fit_escape_trial, simulate_escape_trial,
                         synthetic_escape_trials)
from .pursuit_angle import (optimal_mean_pursuit_angle, optimal_pursuit_angle_deterministic,
                            PursuitAngleOptimum, truncated_expectation_function)
from .quadrature import composite_legendre, CompositeRule, gauss_hermite_normal, legendre_nodes
from .strike import fit_strike_success, StrikeFit
from .trials import (COLUMNS, kinematics, read_trials_csv, simulate_dpp_trial, synthetic_trials,
                     Trial, TrialKinematics, write_trials_csv)
from .zebrafish import (Eq311Result, first_crossing, HybridTrajectory, min_range_kinematic,
                        monte_carlo_p_capture, MonteCarloPCoA, p_capture_analytic,
                        p_capture_eq311, range_after_detection, simulate_hybrid_trajectory,
                        simulate_repeated_approaches, strike_distance_nodes, StrikeSuccess,
                        survival_analytic, SurvivalSimulation, ZebrafishModel,
                        ZebrafishQuadrature)

__all__ = [
    "BivariateLognormal", "BluefishModel", "COLUMNS", "CaptureQuadrature", "CaptureStatistics",
    "CompositeRule", "DPPFit", "DPPFitSettings", "Eq311Result", "EscapeFit", "HybridTrajectory",
    "Lognormal", "MonteCarloCapture", "MonteCarloPCoA", "PursuitAngleOptimum", "StrikeFit",
    "StrikeSuccess", "SurvivalSimulation", "Trial", "TrialKinematics", "VonMises",
    "ZebrafishModel", "ZebrafishQuadrature", "capture_cdf", "capture_statistics", "captures",
    "composite_legendre", "first_crossing", "fit_bivariate_lognormal", "fit_dpp_trial",
    "fit_dpp_trials", "fit_escape_trial", "fit_lognormal", "fit_strike_success", "fit_von_mises",
    "gauss_hermite_normal", "intercept_angle", "kinematics", "legendre_nodes",
    "min_range_kinematic", "monte_carlo_capture", "monte_carlo_p_capture",
    "optimal_mean_pursuit_angle", "optimal_pursuit_angle_deterministic", "p_capture_analytic",
    "p_capture_eq311", "range_after_detection", "read_trials_csv", "sample_time_to_capture",
    "simulate_dpp_capture", "simulate_dpp_trial", "simulate_escape_trial",
    "simulate_hybrid_trajectory", "simulate_repeated_approaches", "strike_distance_nodes",
    "summarize_capture_times", "survival_analytic", "synthetic_escape_trials", "synthetic_trials",
    "tc_median", "time_to_capture", "truncated_expectation_function", "wrap_angle",
    "write_trials_csv",
]
