"""Observability gramians and unobservability indices (Free 2019, §5.4).

Public API (stable)
-------------------
``empirical_gramian(dynamics, output, x0, tau, *, eps, ...)``
    Eq. 5.28 with central differences, 2n simulations.
``exact_gramian(dynamics, output, x0, tau, ...)``
    The ε → 0 limit from CasADi forward sensitivities through the integrator.
``GramianEvaluator(dynamics, output, rule, ...)``
    Builds the CasADi Functions once for many evaluations (maps, sweeps,
    optimisation); ``.exact``, ``.empirical``, ``.exact_per_output``.
``HorizonGramian(dynamics, output, rule, *, path=None, states=None, ...)``
    The gramian along a parametrised input path as one CasADi graph
    (fixed-step RK4 of the state and its variational equations), its exact
    Jacobian ``∂W/∂p``, scalar objectives with gradients, and batches of
    initial states in one mapped call (maps).
``foil_horizon_gramian(setup, dynamics, tau=0.1, ...)``
    The lateral-line foil's short-horizon (φ, y_v, γ) gramian along held α or
    a tracked reference path (:mod:`workbench.observability.foil_horizon`).
``compile_function(fn, *, evaluation="auto", cache_dir=None, ...)``
    A Function and its exact Jacobian compiled to C once, cached on disk by
    content (:mod:`workbench.observability.compiled`); ``CompiledFunction``
    says how it was obtained, ``CompilationWarning`` when ``"auto"`` had to
    fall back to CasADi's virtual machine.  ``compile_functions(fns, name, ...)``:
    several Functions in one cached library, no derivatives (``CompiledLibrary``).
``gauss_legendre_rule``, ``sampled_rule``
    Continuous-time quadrature or sampled-measurement time rules.
``observability_indices``, ``unobservability_index``, ``unobservability_indices``
    ν = 1/σ_min, condition number, weakest direction, unobservable subspace;
    ν of a stack of gramians in one batched SVD (maps).
``lti_gramian_van_loan``, ``lti_gramian_lyapunov``
    Analytic finite-horizon gramians of LTI systems (references).
"""

from workbench.observability.compiled import (
    CompilationWarning,
    CompiledFunction,
    CompiledLibrary,
    compile_function,
    compile_functions,
)
from workbench.observability.empirical import empirical_gramian
from workbench.observability.evaluator import EPS_RANGE, GramianError, GramianEvaluator
from workbench.observability.exact import exact_gramian
from workbench.observability.foil_horizon import foil_horizon_gramian
from workbench.observability.horizon import OBJECTIVES, HorizonGramian, objective_and_gradient
from workbench.observability.indices import (
    ObservabilityIndices,
    observability_indices,
    unobservability_index,
    unobservability_indices,
)
from workbench.observability.lti import lti_gramian_lyapunov, lti_gramian_van_loan
from workbench.observability.quadrature import TimeRule, gauss_legendre_rule, sampled_rule

__all__ = [
    "CompilationWarning",
    "CompiledFunction",
    "CompiledLibrary",
    "EPS_RANGE",
    "GramianError",
    "GramianEvaluator",
    "HorizonGramian",
    "OBJECTIVES",
    "ObservabilityIndices",
    "TimeRule",
    "compile_function",
    "compile_functions",
    "empirical_gramian",
    "exact_gramian",
    "foil_horizon_gramian",
    "gauss_legendre_rule",
    "objective_and_gradient",
    "lti_gramian_lyapunov",
    "lti_gramian_van_loan",
    "observability_indices",
    "sampled_rule",
    "unobservability_index",
    "unobservability_indices",
]
