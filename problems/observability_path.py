"""Observability-optimal reference path (issue 6, beyond Free 2019 §5.4.2).

Optimises ``y_ref(φ)`` as a K-harmonic Fourier series with IPOPT (exact
derivatives through CasADi), maximising λ_min of the scaled (φ, y_v, γ)
gramian of the 20 Hz pressures along the closed loop of §5.3, under the
walls, a minimum sensor-to-vortex distance, no vortex through the foil or
near its trailing edge, and no α saturation.  Warm start: the best
admissible sinusoid on a grid; further starts perturb it (seeded rng).
The optimum's ν is also reported at 200 Hz (aliasing check) and checked
against the CVODES gramian along the 20 Hz sample-and-hold closed loop.

Every ν: states / (1 rad, 0.1 m, 0.05 m²/s), pressures / √R_p, in seconds,
at the stated sampling rate over ``n_periods`` street periods.

Validation (``validation/observability-path.toml``): the dissertation optimises
no path beyond the sinusoids of Fig. 5.4 and prints no ν, so the optimum has no
published value; the catalogue holds §5.4.1's finding that observability-optimal
paths bring the vortices close to the sensors, checked as "a vortex-proximity
constraint is active at the optimum".  The foil damping defaults to
``TRACKABLE_DAMPING`` (errata E5.4-3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from problems._lateral_line import MAX_SAMPLES, LateralLineParams
from workbench.params import ParameterError, check_int, check_positive, check_range, check_size
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Constraint families that keep the vortices away from the sensors and the foil.
VORTEX_PROXIMITY = frozenset({"sensor_vortex", "vortex_body", "vortex_trailing_edge"})

#: Coefficient step [m] of the central differences of nu in the hold-error estimate
#: (truncation ~step^2 relative, far below the 1e-3-level effects it estimates).
HOLD_GRADIENT_STEP = 1e-5
#: The hold-error cross-check's tolerance: at least this relative difference ...
HOLD_RTOL_FLOOR = 0.03
#: ... or this multiple of the first-order prediction |grad_c ln nu| max|e| (the error is a
#: first harmonic only after the start-up transient; measured ratio 0.77-1.03, errata E5.4-3).
HOLD_PREDICTION_FACTOR = 2.0

#: Quick mode: harmonics, starts, sinusoid grid, constraint rate [Hz].
QUICK = {"n_harmonics": 2, "n_starts": 2, "n_A0": 6, "n_phi0": 12, "constraint_rate": 40.0}
#: Size limits: IPOPT starts and iterations, gramians of the sinusoid grid, constraint
#: nodes of the NLP and samples of the check-rate gramian over the optimisation horizon.
MAX_STARTS = 1000
MAX_ITER = 100_000
MAX_GRID_CELLS = 10_000
MAX_CONSTRAINT_NODES = 100_000


@dataclass(frozen=True)
class ObservabilityPathParams(LateralLineParams):
    """Parameters of the path optimisation (shared fields: :class:`LateralLineParams`;
    ``sample_rate`` is also the controller's rate)."""

    check_rate: float = 200.0  #: rate at which the optimum is re-evaluated, Hz
    n_harmonics: int = 4  #: K, harmonics of y_ref(phi)
    wall_half_width: float = 0.125  #: test-section half width, m (§5.5.1)
    wall_margin: float = 0.01  #: clearance kept from the walls, m (foil half thickness)
    min_sensor_vortex_distance: float = 0.02  #: m (~ the Joukowski displacement r0 - t/2, §5.1.2)
    min_vortex_body_clearance: float = 0.005  #: m, outside the foil's circle
    min_vortex_trailing_edge_distance: float = 0.02  #: m, Kutta singularity
    constraint_rate: float = 80.0  #: constraint nodes per second, Hz
    n_starts: int = 3  #: IPOPT starts (warm start + perturbations)
    start_spread: float = 0.01  #: std of the start perturbations, m
    A0_max: float = 0.12  #: sinusoid grid amplitude bound, m
    n_A0: int = 12  #: sinusoid grid amplitudes
    n_phi0: int = 24  #: sinusoid grid phase offsets
    objective: str = "lambda_min"  #: "lambda_min" (epigraph) or "log_det"
    ipopt_tol: float = 1e-8  #: IPOPT convergence tolerance
    #: IPOPT Hessian: "limited-memory" (L-BFGS on exact CasADi gradients and Jacobians) or
    #: "exact" (CasADi's exact Lagrangian Hessian; quick case: 99 vs 37 iterations, 30 s vs 6 s;
    #: the problem is non-convex and the two may stop at different local optima)
    ipopt_hessian: str = "limited-memory"
    ipopt_max_iter: int = 150  #: IPOPT iteration cap (the warm start converges in ~40)
    #: later starts from the first converged start's multipliers (IPOPT warm_start_init_point)
    warm_start_multipliers: bool = True
    #: how the NLP evaluates the gramian and its Jacobian: "auto" (compiled C when a C compiler
    #: exists, cached on disk), "compiled" or "virtual-machine"; the numbers are the same
    gramian_evaluation: str = "auto"
    seed: int = 2019  #: seed of the start perturbations

    def __post_init__(self):
        super().__post_init__()
        for name in ("check_rate", "constraint_rate", "wall_half_width", "A0_max", "ipopt_tol"):
            check_positive(name, getattr(self, name), what="see the field's comment")
        for name in (
            "wall_margin",
            "min_sensor_vortex_distance",
            "min_vortex_body_clearance",
            "min_vortex_trailing_edge_distance",
            "start_spread",
        ):
            check_range(name, getattr(self, name), 0.0, None, what="a distance in m")
        if self.wall_margin >= self.wall_half_width:
            raise ParameterError(
                "wall_margin",
                f"wall_margin must be < wall_half_width "
                f"(got {self.wall_margin!r} >= {self.wall_half_width!r})",
            )
        check_int("n_harmonics", self.n_harmonics, minimum=1, maximum=32, what="K")
        check_int("n_starts", self.n_starts, minimum=1, maximum=MAX_STARTS, what="IPOPT starts")
        check_int(
            "ipopt_max_iter",
            self.ipopt_max_iter,
            minimum=1,
            maximum=MAX_ITER,
            what="an iteration cap",
        )
        sub = self.constraint_rate / self.sample_rate
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ParameterError(
                "constraint_rate",
                f"constraint_rate must be an integer multiple of "
                f"sample_rate (got {self.constraint_rate!r} Hz and "
                f"{self.sample_rate!r} Hz): the constraint nodes "
                "subdivide the controller's holds",
                self.constraint_rate,
            )
        check_int("n_A0", self.n_A0, minimum=2, maximum=MAX_GRID_CELLS, what="a grid size")
        check_int("n_phi0", self.n_phi0, minimum=2, maximum=MAX_GRID_CELLS, what="a grid size")
        check_size(
            "n_A0 x n_phi0",
            self.n_A0 * self.n_phi0,
            MAX_GRID_CELLS,
            limit_name="MAX_GRID_CELLS",
            unit="gramians",
            what="use a coarser grid",
        )
        horizon = self.n_periods * self.spacing / self.U
        check_size(
            "constraint_rate",
            self.constraint_rate * horizon,
            MAX_CONSTRAINT_NODES,
            limit_name="MAX_CONSTRAINT_NODES",
            unit="constraint nodes",
            what="the NLP's path constraints over the horizon; lower constraint_rate",
        )
        check_size(
            "check_rate",
            self.check_rate * horizon,
            MAX_SAMPLES,
            limit_name="MAX_SAMPLES",
            unit="samples",
            what="the check-rate gramian over the horizon; lower check_rate",
        )
        check_int("seed", self.seed, minimum=0, what="the rng seed")
        if self.ipopt_hessian not in ("limited-memory", "exact"):
            raise ParameterError(
                "ipopt_hessian",
                f"ipopt_hessian must be one of ['limited-memory', "
                f"'exact'] (got {self.ipopt_hessian!r})",
                self.ipopt_hessian,
            )
        if not isinstance(self.warm_start_multipliers, bool):
            raise ParameterError(
                "warm_start_multipliers",
                f"warm_start_multipliers must be true or "
                f"false (got {self.warm_start_multipliers!r})",
                self.warm_start_multipliers,
            )
        from workbench.observability.compiled import EVALUATIONS

        if self.gramian_evaluation not in EVALUATIONS:
            raise ParameterError(
                "gramian_evaluation",
                f"gramian_evaluation must be one of "
                f"{list(EVALUATIONS)} (got "
                f"{self.gramian_evaluation!r})",
                self.gramian_evaluation,
            )
        if self.objective not in ("lambda_min", "log_det"):
            raise ParameterError(
                "objective",
                f"objective must be one of ['lambda_min', 'log_det'] (got {self.objective!r})",
                self.objective,
            )


def solve(params: ObservabilityPathParams, ctx: RunContext) -> ProblemResult:
    from workbench.observability import observability_indices
    from workbench.observability.foil_setup import long_term_gramian
    from workbench.optimize.fourier_path import FourierReference
    from workbench.optimize.observability_path import (
        PathObservabilityModel,
        best_admissible_sinusoid,
        optimize_path,
    )
    from workbench.optimize.path_constraints import PathGeometry

    setup, dyn = params.setup(), params.dynamics()
    K = QUICK["n_harmonics"] if ctx.quick else params.n_harmonics
    n_starts = min(QUICK["n_starts"], params.n_starts) if ctx.quick else params.n_starts
    nA, nP = (QUICK["n_A0"], QUICK["n_phi0"]) if ctx.quick else (params.n_A0, params.n_phi0)
    quick_rate = QUICK["constraint_rate"] / params.sample_rate
    c_rate = (
        QUICK["constraint_rate"]
        if ctx.quick and abs(quick_rate - round(quick_rate)) < 1e-9 and quick_rate >= 1
        else params.constraint_rate
    )
    geo = PathGeometry.from_model(
        setup.model(),
        wall_half_width=params.wall_half_width,
        wall_margin=params.wall_margin,
        min_sensor_vortex_distance=params.min_sensor_vortex_distance,
        min_vortex_body_clearance=params.min_vortex_body_clearance,
        min_vortex_trailing_edge_distance=params.min_vortex_trailing_edge_distance,
        alpha_max=params.alpha_max,
    )
    model = PathObservabilityModel(
        setup,
        dyn,
        geo,
        n_harmonics=K,
        n_periods=params.n_periods,
        sample_rate=params.sample_rate,
        constraint_rate=c_rate,
        evaluation=params.gramian_evaluation,
    )
    search = best_admissible_sinusoid(
        model,
        np.linspace(0.0, params.A0_max, nA),
        np.linspace(-math.pi, math.pi, nP, endpoint=False),
    )
    if search.best is None:
        # No admissible sinusoid: start from the least-violating one; IPOPT decides feasibility.
        i, j = np.unravel_index(int(np.argmin(search.violation)), search.violation.shape)
        from workbench.optimize.fourier_path import sinusoid_coefficients

        start = sinusoid_coefficients(
            search.A0[i], search.phi0[j], offset=-0.5 * geo.h, n_harmonics=K
        )
    else:
        start = search.coefficients_best
    rng = np.random.default_rng(params.seed)
    res = optimize_path(
        model,
        start,
        n_starts=n_starts,
        start_spread=params.start_spread,
        rng=rng,
        objective=params.objective,
        warm_start_multipliers=params.warm_start_multipliers,
        ipopt_options={
            "tol": params.ipopt_tol,
            "max_iter": params.ipopt_max_iter,
            "hessian_approximation": params.ipopt_hessian,
        },
    )
    c = res.coefficients
    # the objective's loop (20 Hz holds) with the pressures sampled at check_rate: aliasing check
    nu_check = model.nu(c, params.check_rate)
    dense_violation = model.violation_at_rate(c, 4 * c_rate)
    nu_sin_check = model.nu(start, params.check_rate) if search.best is not None else math.inf
    # independent checks: CVODES gramians along the sample-and-hold closed loop simulated
    # without the NLP's graph, at the experiment's 20 Hz (the NLP's objective: must agree to
    # the RK4 error) and at check_rate (where the hold error, first order in the period, is
    # small enough to validate the ideal-tracking on-reference model, errata E5.4-3)
    ref_c = FourierReference(model.path, c)
    zoh = long_term_gramian(
        setup,
        dyn,
        ref_c,
        n_periods=params.n_periods,
        sample_rate=params.sample_rate,
        control_rate=params.sample_rate,
    )
    nu_zoh = zoh["indices"].nu
    zoh_fast = long_term_gramian(
        setup,
        dyn,
        ref_c,
        n_periods=params.n_periods,
        sample_rate=params.check_rate,
        control_rate=params.check_rate,
    )
    nu_zoh_fast = zoh_fast["indices"].nu

    def nu_on_reference(coef):
        return observability_indices(model.on_reference_gramian(coef, params.check_rate)).nu

    nu_on_ref = nu_on_reference(c)
    # first-order effect of the loop's hold tracking error e on nu (errata E5.4-3):
    # |grad_c ln nu| * max|e|, central differences of the explicit on-reference nu
    grad = [
        (nu_on_reference(c + HOLD_GRADIENT_STEP * e) - nu_on_reference(c - HOLD_GRADIENT_STEP * e))
        / (2 * HOLD_GRADIENT_STEP * nu_on_ref)
        for e in np.eye(c.size)
    ]
    e_max = float(np.max(np.abs(zoh_fast["closed_loop"].error)))
    hold_effect = float(np.linalg.norm(grad) * e_max)
    hold_rtol = max(HOLD_RTOL_FLOOR, HOLD_PREDICTION_FACTOR * hold_effect)
    nlp_vs_cvodes = abs(res.nu / nu_zoh - 1.0) if np.isfinite(nu_zoh) and nu_zoh > 0 else math.inf
    beats = bool(res.success and search.best is not None and res.nu < search.nu_best)
    success = bool(res.success and search.best is not None)
    phi = np.linspace(-math.pi, math.pi, 400)
    proximity = sorted(set(res.active_constraints) & VORTEX_PROXIMITY)
    values = {
        "nu_optimized": res.nu,
        "nu_best_sinusoid": search.nu_best,
        "ipopt_status": res.ipopt_status,
        "constraint_violation": res.constraint_violation,
        "ipopt_iterations": res.iterations,
        "ipopt_time_s": res.solve_time,
        "active_constraints": res.active_constraints,
        "coefficients": c.tolist(),
        "n_harmonics": K,
        "best_sinusoid": None
        if search.best is None
        else {"A0": search.best[0], "phi0": search.best[1]},
        "nu_optimized_check_rate": nu_check,
        "nu_optimized_on_reference_check_rate": nu_on_ref,
        "nlp_vs_cvodes_rel_dev": nlp_vs_cvodes,
        "n_starts_converged": res.n_starts_converged,
        "n_starts": len(res.solves),
        "nu_best_sinusoid_check_rate": nu_sin_check,
        "check_rate_hz": params.check_rate,
        "nu_optimized_closed_loop_zoh": nu_zoh,
        "nu_optimized_closed_loop_check_rate": nu_zoh_fast,
        "hold_error_max_check_rate_m": e_max,
        "hold_error_nu_effect_predicted": hold_effect,
        "closed_loop_saturated_fraction": zoh["closed_loop"].saturated_fraction,
        "closed_loop_tracking_rms_m": zoh["closed_loop"].tail_rms_error(1.0),
        "improvement_factor": search.nu_best / res.nu if res.nu > 0 else math.nan,
        "starts": [
            {
                "nu": s.nu,
                "ipopt_status": s.ipopt_status,
                "iterations": s.iterations,
                "time_s": s.solve_time,
                "warm_start": s.warm_start,
            }
            for s in res.solves
        ],
        "gramian_evaluation": model.compiled.evaluation,
        "gramian_evaluation_note": model.compiled.message,
        "gramian_compile_s": model.compiled.compile_s,
        "nu_scaling": (
            f"sampled at {params.sample_rate:g} Hz over {params.n_periods} period(s); "
            f"{setup.scaling_note()}"
        ),
        "constraint_violation_dense_grid": dense_violation,
        "active_vortex_proximity_constraints": proximity,
        "b": params.b,
        "constraint_violation_units": "scaled: walls / half width, alpha / alpha_max, "
        "squared distances / squared minimum",
    }
    # a tolerance for the dense grid: between NLP nodes a vortex moves by
    # U / (4 c_rate), which can shave a squared-distance constraint by ~2 U/(c_rate d)
    dense_tol = 4 * params.U / (c_rate * max(params.min_sensor_vortex_distance, 1e-3))
    comparisons = [
        Comparison(
            "optimum limited by a vortex-proximity constraint (active: %s)"
            % (", ".join(proximity) or "none"),
            {"ours": bool(res.success and proximity)},
            published="optimal_paths_bring_vortices_to_sensors",
        ),
        Comparison(
            "constraint violation between NLP nodes (4x denser grid, scaled)",
            {"ours": dense_violation, "bound": 0.0},
            reference="bound",
            atol=dense_tol,
            note="bounded by the node spacing; refine constraint_rate to tighten",
        ),
        Comparison(
            "optimised path beats the best admissible sinusoid on nu",
            {"ours": beats, "required (issue 6)": True},
            reference="required (issue 6)",
        ),
        Comparison(
            f"nu of the optimum: NLP objective (RK4 + variational eqs in the graph) vs "
            f"CVODES along the {params.sample_rate:g} Hz sample-and-hold closed loop",
            {"NLP (in-graph)": res.nu, "closed loop (CVODES, ZOH)": nu_zoh},
            reference="closed loop (CVODES, ZOH)",
            rtol=1e-6,
            note="the same loop and gramian, two integrators: fixed-step RK4 "
            f"({model.rk4_steps} steps per hold) vs CVODES at tolerance 1e-10",
        ),
        Comparison(
            f"nu of the optimum at {params.check_rate:g} Hz: on-reference model vs CVODES "
            f"along the {params.check_rate:g} Hz sample-and-hold closed loop",
            {"on-reference model": nu_on_ref, "closed loop (CVODES, ZOH)": nu_zoh_fast},
            reference="on-reference model",
            rtol=hold_rtol,
            note="the two differ by the hold tracking error (first order in the period, "
            "max %.2g mm); tolerance max(%g, %g x |grad ln nu| max|e| = %.2g); at "
            "20 Hz the loop's nu is nu_optimized_closed_loop_zoh"
            % (1e3 * e_max, HOLD_RTOL_FLOOR, HOLD_PREDICTION_FACTOR, hold_effect),
        ),
        Comparison(
            "constraint violation of the optimum (scaled)",
            {"ours": res.constraint_violation, "bound": 0.0},
            reference="bound",
            atol=1e-6,
        ),
    ]
    data = {
        "phi": phi,
        "y_opt": model.path.values(c, phi),
        "y_sin": model.path.values(start, phi),
        "h": geo.h,
        "walls": (
            -0.5 * geo.h - params.wall_half_width + params.wall_margin,
            -0.5 * geo.h + params.wall_half_width - params.wall_margin,
        ),
        "search": search,
    }
    return ProblemResult(
        values=values, comparisons=comparisons, data=data, success=success, message=res.message
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import observability_plots as op

    d = result.data
    h = d["h"]
    paths = {
        "optimised (Fourier)": (d["y_opt"], "C3-"),
        "best admissible sinusoid": (d["y_sin"], "k--"),
        "Eq. 5.29": (0.5 * h * np.cos(d["phi"]) - 0.5 * h, "0.6"),
    }
    s = d["search"]
    return {
        "optimized_path": op.path_comparison(d["phi"], paths, walls=d["walls"]),
        "sinusoid_search": op.long_term_map(
            s.A0,
            s.phi0,
            np.where(s.violation == 0, s.nu, np.nan),
            minima=[] if s.best is None else [s.best],
            scaling_note="s",
        ),
    }


PROBLEM = Problem(
    name="observability-path",
    summary="Observability-optimal Fourier reference path by IPOPT under walls and vortex-distance constraints",
    section="§5.4 (extension of Eqs. 5.28-5.30)",
    Params=ObservabilityPathParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "constraint_rate",
        "n_starts",
        "start_spread",
        "n_A0",
        "n_phi0",
        "A0_max",
        "ipopt_tol",
        "ipopt_max_iter",
        "ipopt_hessian",
        "seed",
        "check_rate",
        "n_harmonics",
        "objective",
        "warm_start_multipliers",
        "gramian_evaluation",
    ),
)
