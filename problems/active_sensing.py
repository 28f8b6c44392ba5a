"""Active sensing: does observability-seeking control help the estimator? (beyond Free 2019, §5.3-5.5)

Over ``n_seeds`` street states drawn from the uniform prior (phase on the
circle, strength in the prior range, cross-stream position where the foil is
inside the test section), the estimator runs from the uniform prior in the
loop of Fig. 5.1 (700 steps of 20 Hz in the experiment; ``n_steps``; the foil
idle until ``control_start``, §5.5.2) under four strategies:

(a) Eq. 5.27 tracking Eq. 5.29 (the foil centre through each vortex),
(b) Eq. 5.27 tracking Eq. 5.30 (the Kármán gait),
(c) Eq. 5.27 tracking the best sinusoid of ``observability-map`` (computed
    here as that problem does, on its grid, unless given),
(d) the receding-horizon observability-seeking controller
    (:class:`workbench.control.ActiveSensingController`): every
    ``replan_period`` s it re-plans the reference over ``horizon`` s,
    maximising ``log det`` of the scaled gramian of the current estimate
    minus a tracking (to the task path, Eq. 5.30) and an effort penalty,
    under the walls and vortex-distance constraints of ``observability-path``,
    at each of ``weights``.

Each strategy runs with the best coarse-grid remedy (``grid-moving-cell``, the
estimator benchmark's most robust 30 x 30 x 15 grid) and with the MHE started
from it (:class:`workbench.estimation.mhe.GridStartedMHE`), on the same
truths and noise (paired comparisons).  Reported per strategy and estimator:
median time to converge, RMSE of phi over the second half, wrong-mode rate,
RMS tracking error against the strategy's own reference (the task path for
(d)) and RMS distance from the task path.  Top-level keys are the grid
filter's (the dissertation's estimator); ``*_mhe`` keys the MHE's; the best
weight is chosen per estimator by median convergence time, then RMSE of phi.

The dissertation has no active controller, so nothing here has a published
value except §5.5.3's qualitative finding that Eq. 5.29 gives a (mildly)
better estimate than Eq. 5.30.  The other rows are certificates: every
executed re-plan satisfies its constraints, the planner's gramian equals the
CVODES gramian along the same held commands, every run is accounted for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache, partial

import numpy as np

from problems._lateral_line import LateralLineParams
from workbench.params import (
    ParameterError,
    check_choice,
    check_finite,
    check_int,
    check_positive,
    check_range,
    check_size,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

STRATEGIES = ("eq_5_29", "eq_5_30", "best_sinusoid", "active")
ESTIMATOR_CHOICES = ("grid-moving-cell", "mhe")
#: The coarse grid of §5.5.1 (30 x 30 x 15), of the grid filter and of the MHE's initialiser.
GRID_SIZE = (30, 30, 15)
#: Quick mode: seeds, steps, control start [s], observability-map grid for the best sinusoid.
QUICK = {"n_seeds": 1, "n_steps": 140, "control_start": 2.0, "map_grid": (5, 8)}
#: Size bounds: seeds, loop steps per run, MHE window (samples), loop steps over all runs.
MAX_SEEDS = 10_000
MAX_STEPS = 10**6
MAX_MHE_HORIZON = 10_000
MAX_SEED_STEPS = 10**7


@dataclass(frozen=True)
class ActiveSensingParams(LateralLineParams):
    """Parameters of the active-sensing comparison (shared fields: :class:`LateralLineParams`)."""

    n_seeds: int = 10  #: street states drawn from the prior (paired across strategies)
    seed: int = 0  #: master seed (truths, noise)
    weights: tuple[float, ...] = (
        1.0,
        3.0,
        10.0,
    )  #: weights w of the observability term, strategy (d)
    replan_period: float = 1.0  #: s between re-plans
    horizon: float = 2.0  #: planning horizon, s
    n_steps: int = 400  #: loop steps at sample_rate (20 s: 5 s idle, 15 s controlled)
    control_start: float = 5.0  #: s, the foil idle before (§5.5.2)
    task_path: str = "eq_5_30"  #: the path (d) is asked to follow: "eq_5_30" or "eq_5_29"
    plan_harmonics: int = 3  #: free sine terms of the planned deviation (plus 2 Hermite)
    tracking_scale: float = 0.01  #: m; a planned deviation of this size costs 1
    effort_weight: float = 0.1  #: weight of mean (alpha/alpha_max)^2 in the plan
    estimators: tuple[str, ...] = ESTIMATOR_CHOICES  #: estimators in the loop
    mhe_horizon: int = 20  #: MHE window, samples (1 s at 20 Hz)
    handover_sd: tuple[float, float, float] = (
        0.15,
        0.01,
        0.005,
    )  #: grid sd (rad, m, m^2/s) at the MHE handover
    gate_sigma: float | None = (
        5.0  #: innovation gate of both estimators, predictive sd (estimator-benchmark's)
    )
    y_v_min: float = -0.25  #: prior box, m (estimator-benchmark's)
    y_v_max: float = 0.15  #: m
    gamma_min: float = 0.02  #: m^2/s
    gamma_max: float = 0.10  #: m^2/s
    diffusion: tuple[float, float, float] = (
        1e-4,
        1e-6,
        1e-9,
    )  #: process noise rates (rad^2/s, m^2/s, m^4/s^3)
    wall_half_width: float = 0.125  #: test-section half width, m (§5.5.1)
    wall_margin: float = 0.01  #: clearance kept from the walls, m
    min_sensor_vortex_distance: float = 0.02  #: m (observability-path)
    min_vortex_body_clearance: float = 0.005  #: m
    min_vortex_trailing_edge_distance: float = 0.02  #: m
    best_sinusoid_A0: float | None = None  #: m; None: computed as observability-map does
    best_sinusoid_phi0: float | None = None  #: rad
    converge_tol_phi: float = 0.3  #: rad; |MAP error| bounds for "converged"
    converge_tol_y_v: float = 0.02  #: m
    converge_tol_gamma: float = 0.01  #: m^2/s
    wrong_mode_phi: float = 0.5  #: rad; median |phi error| over the second half above this
    wrong_mode_gamma: float = 0.015  #: m^2/s

    def __post_init__(self):
        super().__post_init__()
        check_int(
            "n_seeds",
            self.n_seeds,
            minimum=1,
            maximum=MAX_SEEDS,
            what="street states drawn from the prior",
        )
        check_int("seed", self.seed, minimum=0, what="the master seed")
        if not self.weights:
            raise ParameterError(
                "weights", "weights must list at least one weight (got ())", self.weights
            )
        for w in self.weights:
            check_range("weights", w, 0.0, None, what="a weight of the observability term")
        check_positive("replan_period", self.replan_period, what="the time between re-plans in s")
        check_positive("horizon", self.horizon, what="the planning horizon in s")
        if self.replan_period > self.horizon:
            raise ParameterError(
                "replan_period",
                f"replan_period must be <= horizon "
                f"(got {self.replan_period!r} > {self.horizon!r} s)",
                self.replan_period,
            )
        n = self.horizon * self.sample_rate
        if abs(n - round(n)) > 1e-9:
            raise ParameterError(
                "horizon",
                f"horizon x sample_rate must be an integer number of "
                f"holds (got {self.horizon!r} s x {self.sample_rate!r} Hz)",
                self.horizon,
            )
        check_int("n_steps", self.n_steps, minimum=4, maximum=MAX_STEPS, what="loop steps")
        check_size(
            "n_seeds x n_steps",
            self.n_seeds * self.n_steps,
            MAX_SEED_STEPS,
            limit_name="MAX_SEED_STEPS",
            unit="loop steps per strategy and estimator",
            what="the comparison's runs; use fewer seeds or steps",
        )
        check_range(
            "control_start", self.control_start, 0.0, None, what="the controller start in s"
        )
        check_choice(
            "task_path", self.task_path, ("eq_5_30", "eq_5_29"), what="the task path of (d)"
        )
        check_int(
            "plan_harmonics",
            self.plan_harmonics,
            minimum=0,
            maximum=16,
            what="free sine terms of the planned deviation",
        )
        check_positive("tracking_scale", self.tracking_scale, what="the tracking scale in m")
        check_range("effort_weight", self.effort_weight, 0.0, None, what="the effort weight")
        if not self.estimators:
            raise ParameterError(
                "estimators",
                f"estimators must list at least one of {list(ESTIMATOR_CHOICES)} (got ())",
                self.estimators,
            )
        for e in self.estimators:
            check_choice("estimators", e, ESTIMATOR_CHOICES, what="an estimator in the loop")
        check_int(
            "mhe_horizon",
            self.mhe_horizon,
            minimum=1,
            maximum=MAX_MHE_HORIZON,
            what="the MHE window in samples",
        )
        if self.gate_sigma is not None:
            check_positive(
                "gate_sigma", self.gate_sigma, what="the innovation gate in predictive sd"
            )
        for i, s in enumerate(self.handover_sd):
            check_positive(f"handover_sd[{i}]", s, what="a standard deviation at the MHE handover")
        for name in ("y_v_min", "y_v_max", "gamma_min", "gamma_max"):
            check_finite(name, getattr(self, name), what="a bound of the prior box")
        if not self.y_v_min < self.y_v_max:
            raise ParameterError(
                "y_v_min",
                f"y_v_min must be < y_v_max (got {self.y_v_min!r}, {self.y_v_max!r})",
                self.y_v_min,
            )
        check_range(
            "gamma_min",
            self.gamma_min,
            0.0,
            self.gamma_max,
            lo_inclusive=False,
            hi_inclusive=False,
            what="the lower circulation bound in m^2/s (< gamma_max)",
        )
        for i, q in enumerate(self.diffusion):
            check_range(f"diffusion[{i}]", q, 0.0, None, what="a process-noise rate")
        check_positive("wall_half_width", self.wall_half_width, what="the half width in m")
        check_range(
            "wall_margin",
            self.wall_margin,
            0.0,
            self.wall_half_width,
            hi_inclusive=False,
            what="the clearance kept from the walls in m",
        )
        for name in (
            "min_sensor_vortex_distance",
            "min_vortex_body_clearance",
            "min_vortex_trailing_edge_distance",
        ):
            check_range(name, getattr(self, name), 0.0, None, what="a distance in m")
        for name in ("best_sinusoid_A0", "best_sinusoid_phi0"):
            if getattr(self, name) is not None:
                check_finite(name, getattr(self, name), what="a parameter of the best sinusoid")
        if (self.best_sinusoid_A0 is None) != (self.best_sinusoid_phi0 is None):
            raise ParameterError(
                "best_sinusoid_A0",
                "best_sinusoid_A0 and best_sinusoid_phi0 must be given together, or neither",
                self.best_sinusoid_A0,
            )
        for name in (
            "converge_tol_phi",
            "converge_tol_y_v",
            "converge_tol_gamma",
            "wrong_mode_phi",
            "wrong_mode_gamma",
        ):
            check_positive(name, getattr(self, name), what="a tolerance of the metrics")

    @property
    def prior(self):
        from workbench.estimation.factory import PriorBox

        return PriorBox(self.y_v_min, self.y_v_max, self.gamma_min, self.gamma_max)

    def geometry(self, flow):
        from workbench.optimize.path_constraints import PathGeometry

        return PathGeometry.from_model(
            flow,
            wall_half_width=self.wall_half_width,
            wall_margin=self.wall_margin,
            min_sensor_vortex_distance=self.min_sensor_vortex_distance,
            min_vortex_body_clearance=self.min_vortex_body_clearance,
            min_vortex_trailing_edge_distance=self.min_vortex_trailing_edge_distance,
            alpha_max=self.alpha_max,
        )


# ------------------------------------------------------------------ set-up (per process)
@lru_cache(maxsize=2)
def _model(params: ActiveSensingParams):
    from workbench.estimation.vortex_street import FoilPlantAdapter, vortex_street_model

    setup, dyn = params.setup(), params.dynamics()
    flow = setup.model()
    model = vortex_street_model(
        flow,
        FoilPlantAdapter(dyn).cross_stream_step,
        R_p=params.R_p,
        diffusion=params.diffusion,
        alpha_max=params.alpha_max,
    )
    return setup, dyn, flow, model


def _reference(name: str, h: float, best: tuple[float, float]):
    from workbench.models.foil import (
        SinusoidalReference,
        karman_gait_reference,
        optimal_observability_reference,
    )

    if name == "eq_5_29":
        return optimal_observability_reference(h)
    if name == "eq_5_30":
        return karman_gait_reference(h)
    return SinusoidalReference(
        best[0], best[1], -0.5 * h, name="best sinusoid of observability-map"
    )


@lru_cache(maxsize=2)
def _planner(params: ActiveSensingParams):
    from workbench.control import ObservabilityPlanner, PlannerSettings

    setup, dyn, flow, _ = _model(params)
    settings = PlannerSettings(
        horizon=params.horizon,
        control_rate=params.sample_rate,
        n_harmonics=params.plan_harmonics,
        tracking_scale=params.tracking_scale,
        effort_weight=params.effort_weight,
    )
    return ObservabilityPlanner(
        setup, dyn, params.geometry(flow), _reference(params.task_path, dyn.h, (0.0, 0.0)), settings
    )


def truth_and_noise(params: ActiveSensingParams, i_seed: int, n_steps: int):
    """Street state of run ``i_seed``: phase on the circle, strength in the prior range,
    ``y_v`` uniform where the prior box keeps the foil inside the test section
    (the foil sits at ``-(y_v + h/2)`` from the tank's centre line); and its noise."""
    setup, dyn, flow, model = _model(params)
    h = dyn.h
    room = params.wall_half_width - params.wall_margin
    lo, hi = max(params.y_v_min, -0.5 * h - room), min(params.y_v_max, -0.5 * h + room)
    rng = np.random.default_rng([params.seed, 1, i_seed])
    truth = np.array(
        [
            rng.uniform(-math.pi, math.pi),
            rng.uniform(lo, hi),
            rng.uniform(params.gamma_min, params.gamma_max),
        ]
    )
    noise = math.sqrt(params.R_p) * np.random.default_rng([params.seed, 2, i_seed]).standard_normal(
        (n_steps, model.n_measurements)
    )
    return truth, noise


def _estimator(params: ActiveSensingParams, name: str, i_seed: int):
    """``grid-moving-cell`` on the coarse grid of §5.5.1, or ``mhe`` started from it."""
    from workbench.estimation import make_estimator

    _, _, _, model = _model(params)
    common = {
        "rng": np.random.default_rng([params.seed, 3, i_seed]),
        "grid_size": GRID_SIZE,
        "gate_sigma": params.gate_sigma,
    }
    if name == "grid-moving-cell":
        return make_estimator(name, model, params.prior, **common)
    return make_estimator(
        "mhe",
        model,
        params.prior,
        horizon=params.mhe_horizon,
        handover_sd=params.handover_sd,
        **common,
    )


def run_item(item) -> dict:
    """One run (picklable sweep worker): ``(params, estimator, strategy, weight, i_seed, n_steps,
    control_start, best)``."""
    from workbench.control import (
        ActiveSensingController,
        ControlLoopSettings,
        PathController,
        run_control_loop,
    )
    from workbench.estimation.metrics import converge_time, rmse, wrong_mode

    params, est_name, strategy, weight, i_seed, n_steps, control_start, best = item
    setup, dyn, flow, model = _model(params)
    truth0, noise = truth_and_noise(params, i_seed, n_steps)
    if strategy == "active":
        planner = _planner(params)
        controller = ActiveSensingController(planner, weight, params.replan_period)
    else:
        controller = PathController(dyn, _reference(strategy, dyn.h, best))
    task = _reference(params.task_path, dyn.h, best)
    settings = ControlLoopSettings(
        n_steps=n_steps, dt=1.0 / params.sample_rate, control_start=control_start
    )
    est = _estimator(params, est_name, i_seed)
    run = run_control_loop(dyn, model, flow, truth0, noise, settings, est, controller)
    out = {
        "estimator": est_name,
        "strategy": strategy,
        "weight": weight,
        "seed": i_seed,
        "failed": bool(run.failed),
        "message": run.message,
        "ms_per_step": float(1e3 * np.median(run.step_seconds)),
    }
    on = run.controlled(control_start)
    start = n_steps // 2
    err_map = model.residual(run.estimate_mode, run.truth)
    err_mean = model.residual(run.estimate_mean, run.truth)
    tol = np.array([params.converge_tol_phi, params.converge_tol_y_v, params.converge_tol_gamma])
    dev_task = run.truth[:, 1] - task.value(run.truth[:, 0])
    out.update(
        converge_time=converge_time(run.t, err_map, tol) if not run.failed else math.inf,
        rmse=rmse(err_mean, start).tolist(),
        wrong_mode=bool(
            run.failed
            or wrong_mode(err_map, (params.wrong_mode_phi, None, params.wrong_mode_gamma), start)
        ),
        rms_tracking=run.rms_tracking_error(control_start),
        rms_from_task=float(np.sqrt(np.mean(dev_task[on] ** 2))) if on.any() else math.nan,
        y_v_sd=float(np.median(np.sqrt(run.estimate_cov[on][:, 1, 1]))) if on.any() else math.nan,
        saturated=float(np.mean(np.abs(run.alpha_unsaturated[on]) > dyn.alpha_max))
        if on.any()
        else 0.0,
    )
    c = run.counters
    if "n_solves" in c:
        out["mhe"] = {
            k: c[k]
            for k in ("n_solves", "n_solver_success", "n_iterations", "solver_status", "fallbacks")
        }
        out["mhe"]["handover_step"] = est.handover_step
    if strategy == "active":
        recs = controller.records
        plans = [r for r in recs if r.success]
        out["replan_seconds"] = [r.solve_time for r in recs]
        out["replan_failures"] = controller.failures()
        out["replans"] = len(recs)
        out["max_violation"] = max([r.constraint_violation for r in plans], default=0.0)
        out["max_violation_dense"] = max(controller.dense_violations, default=0.0)
    return out


# ------------------------------------------------------------------ best sinusoid (observability-map)
def best_sinusoid(params: ActiveSensingParams, ctx: RunContext, grid: tuple[int, int]):
    """``(A0, phi0)`` of the most observable admissible sinusoid on observability-map's grid
    (its Fig. 5.4 rule: the closed loop stays ``wall_margin`` inside the walls and never
    saturates; smallest long-term nu over ``n_periods``)."""
    from problems.observability_map import LONG_TERM_TILE, ObservabilityMapParams, long_term_tile

    shared = {f: getattr(params, f) for f in LateralLineParams.__dataclass_fields__}
    mp = ObservabilityMapParams(
        **shared, wall_half_width=params.wall_half_width, wall_margin=params.wall_margin
    )
    setup, dyn = mp.setup(), mp.dynamics()
    A0 = np.linspace(0.0, mp.A0_max, grid[0])
    phi0 = np.linspace(-math.pi, math.pi, grid[1], endpoint=False)
    worker = partial(
        long_term_tile,
        setup=setup,
        dynamics=dyn,
        n_periods=mp.n_periods,
        sample_rate=mp.sample_rate,
        control_rate=mp.control_rate,
        h=dyn.h,
        wall_half_width=mp.wall_half_width,
        wall_margin=mp.wall_margin,
    )
    items = [(a, p) for a in A0 for p in phi0]
    tiles = [items[k : k + LONG_TERM_TILE] for k in range(0, len(items), LONG_TERM_TILE)]
    rows = [
        r for tile in ctx.sweep(worker, tiles, desc="best sinusoid (Fig. 5.4 grid)") for r in tile
    ]
    nu = np.array(
        [
            r["nu"]
            if (
                r["within_walls"]
                and r["saturated"] == 0.0
                and r["success"]
                and np.isfinite(r["nu"])
            )
            else np.inf
            for r in rows
        ]
    )
    if not np.isfinite(nu.min()):
        raise ParameterError(
            "best_sinusoid_A0",
            "no admissible sinusoid on observability-map's "
            "grid; give best_sinusoid_A0 and best_sinusoid_phi0",
        )
    i, j = np.unravel_index(int(np.argmin(nu)), (A0.size, phi0.size))
    return float(A0[i]), float(phi0[j])


# ------------------------------------------------------------------ aggregation
def _aggregate(rows: list[dict]) -> dict:
    r = np.array([x["rmse"] for x in rows], float)
    with np.errstate(invalid="ignore"):
        pooled = np.sqrt(np.nanmean(r * r, axis=0))
    ct = np.array([x["converge_time"] for x in rows], float)
    return {
        "converge_time_median": float(np.median(ct)),
        "rmse_phi": float(pooled[0]),
        "rmse_y_v": float(pooled[1]),
        "rmse_gamma": float(pooled[2]),
        "wrong_mode_rate": float(np.mean([x["wrong_mode"] for x in rows])),
        "rms_tracking": float(np.median([x["rms_tracking"] for x in rows])),
        "rms_from_task": float(np.median([x["rms_from_task"] for x in rows])),
        "y_v_sd_median": float(np.median([x["y_v_sd"] for x in rows])),
        "failure_rate": float(np.mean([x["failed"] for x in rows])),
        "ms_per_step": float(np.median([x["ms_per_step"] for x in rows])),
        "n_runs": len(rows),
    }


def _label(strategy: str, weight: float) -> str:
    return f"active_w{weight:g}" if strategy == "active" else strategy


def _best_weight(table: dict, weights) -> float:
    """Fastest median convergence; ties (common: every strategy converges from rest) by
    the lower pooled RMSE of phi, then by the lower tracking error."""
    return min(
        weights,
        key=lambda w: (
            table[_label("active", w)]["converge_time_median"],
            round(table[_label("active", w)]["rmse_phi"], 12),
            table[_label("active", w)]["rms_tracking"],
        ),
    )


# ------------------------------------------------------------------ solve
def _keys(table: dict, best_w: float, suffix: str) -> dict:
    out = {}
    for name, label in (
        ("eq_5_29", "eq_5_29"),
        ("eq_5_30", "eq_5_30"),
        ("best_sinusoid", "best_sinusoid"),
        ("active", _label("active", best_w)),
    ):
        row = table[label]
        out[f"converge_time_median_{name}{suffix}"] = row["converge_time_median"]
        out[f"rmse_phi_{name}{suffix}"] = row["rmse_phi"]
        out[f"wrong_mode_rate_{name}{suffix}"] = row["wrong_mode_rate"]
        out[f"rms_tracking_{name}{suffix}"] = row["rms_tracking"]
    return out


def _suffix(name: str, primary: str) -> str:
    return "" if name == primary else ("_mhe" if name == "mhe" else "_grid")


def planner_gramian_check(params: ActiveSensingParams, truth: np.ndarray, weight: float):
    """The planner's gramian of one plan and the CVODES gramian along the same held commands.

    CVODES integrates the plant (phi, y_v, ydot_v, gamma) with the variational equations
    (``GramianEvaluator``); its input is ``(alpha_k, alpha_{k-1})``: the first drives the
    hold, the second is the angle in effect at the sample ``t_k`` (the loop's convention).
    The samples ``k = 1 .. N`` are summed (the one at the re-plan is already assimilated).
    """
    import casadi as ca

    from workbench.models.foil import dynamics_function
    from workbench.observability import GramianEvaluator, sampled_rule

    setup, dyn, flow, _ = _model(params)
    planner = _planner(params)
    plan = planner.plan(truth[0], truth[1], 0.0, truth[2], weight)
    N = planner.settings.n_holds
    H = flow.measurement_function()
    f4 = dynamics_function(dyn)
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    f = ca.Function("plant", [x, u], [f4(x, u[0])])
    h = ca.Function("h", [x, u], [H(ca.vertcat(x[0], x[1], x[3]), u[1])])
    ev = GramianEvaluator(f, h, sampled_rule((N + 1) / params.sample_rate, params.sample_rate))
    a = np.concatenate([plan.alpha, [0.0]])
    U = np.column_stack([a, np.concatenate([[0.0], a[:-1]])])
    J = ev.output_sensitivities(np.array([plan.phi0, plan.y0, plan.ydot0, plan.gamma]), U)[1:]
    D = np.array(setup.state_scale)
    G = J[:, :, [0, 1, 3]] * D / math.sqrt(params.R_p)
    W_cvodes = np.einsum("kia,kib->ab", G, G) / params.sample_rate
    return plan, planner.gramian(plan), W_cvodes


def solve(params: ActiveSensingParams, ctx: RunContext) -> ProblemResult:
    n_seeds = min(params.n_seeds, QUICK["n_seeds"]) if ctx.quick else params.n_seeds
    n_steps = min(params.n_steps, QUICK["n_steps"]) if ctx.quick else params.n_steps
    control_start = (
        min(params.control_start, QUICK["control_start"]) if ctx.quick else params.control_start
    )
    if params.best_sinusoid_A0 is not None:
        best = (float(params.best_sinusoid_A0), float(params.best_sinusoid_phi0))
    else:
        from problems.observability_map import ObservabilityMapParams

        mp = ObservabilityMapParams()
        best = best_sinusoid(params, ctx, QUICK["map_grid"] if ctx.quick else (mp.n_A0, mp.n_phi0))
    items = []
    for e in params.estimators:
        for i in range(n_seeds):
            for s in STRATEGIES[:3]:
                items.append((params, e, s, 0.0, i, n_steps, control_start, best))
            for w in params.weights:
                items.append((params, e, "active", float(w), i, n_steps, control_start, best))
    rows = ctx.sweep(run_item, items, desc="active-sensing runs")
    primary = params.estimators[0]
    tables, values = {}, {}
    for e in params.estimators:
        table = {}
        for s in STRATEGIES[:3]:
            table[s] = _aggregate([r for r in rows if r["estimator"] == e and r["strategy"] == s])
        for w in params.weights:
            table[_label("active", w)] = _aggregate(
                [
                    r
                    for r in rows
                    if r["estimator"] == e and r["strategy"] == "active" and r["weight"] == w
                ]
            )
        bw = _best_weight(table, params.weights)
        sfx = _suffix(e, primary)
        values.update(_keys(table, bw, sfx))
        values[f"best_weight{sfx}"] = bw
        tables[e] = table
    active = [r for r in rows if r["strategy"] == "active"]
    replan_s = np.array([t for r in active for t in r["replan_seconds"]])
    failures: dict[str, int] = {}
    for r in active:
        for k, v in r["replan_failures"].items():
            failures[k] = failures.get(k, 0) + v
    mhe_rows = [r for r in rows if "mhe" in r]
    mhe_status: dict[str, int] = {}
    mhe_fallbacks: dict[str, int] = {}
    for r in mhe_rows:
        for k, v in r["mhe"]["solver_status"].items():
            mhe_status[k] = mhe_status.get(k, 0) + v
        for k, v in r["mhe"]["fallbacks"].items():
            mhe_fallbacks[k] = mhe_fallbacks.get(k, 0) + v
    values.update(
        {
            "replan_ms_median": float(1e3 * np.median(replan_s)) if replan_s.size else math.nan,
            "replan_ms_max": float(1e3 * replan_s.max()) if replan_s.size else math.nan,
            "replans": int(replan_s.size),
            "ipopt_failures": int(sum(failures.values())),
            "ipopt_failure_statuses": failures,
            "weights": [float(w) for w in params.weights],
            "best_sinusoid": {"A0": best[0], "phi0": best[1]},
            "task_path": params.task_path,
            "strategies": tables,
            "mhe_solver_status": mhe_status,
            "mhe_fallbacks": mhe_fallbacks,
            "n_seeds": n_seeds,
            "n_steps": n_steps,
            "control_start": control_start,
        }
    )
    values["finding"] = _finding(values, tables, params)
    # ---- certificates
    setup, dyn, flow, model = _model(params)
    truth0, _ = truth_and_noise(params, 0, n_steps)
    plan, W_plan, W_cvodes = planner_gramian_check(params, truth0, float(params.weights[-1]))
    max_v = max([r["max_violation"] for r in active], default=0.0)
    max_dense = max([r["max_violation_dense"] for r in active], default=0.0)
    c_rate = params.sample_rate * _planner(params).settings.substeps
    dense_tol = 4 * params.U / (c_rate * max(params.min_sensor_vortex_distance, 1e-3))
    comparisons = [
        Comparison(
            "runs reported = runs scheduled",
            {"reported": float(len(rows)), "scheduled": float(len(items))},
            reference="scheduled",
            atol=0.0,
        ),
        Comparison(
            "largest scaled constraint violation of an executed re-plan (NLP nodes)",
            {"ours": max_v, "bound": 0.0},
            reference="bound",
            atol=1e-6,
            note="a re-plan that violates is not executed; the previous plan is kept",
        ),
        Comparison(
            "... on a 4x denser grid, vortices chosen by PathGeometry (floats)",
            {"ours": max_dense, "bound": 0.0},
            reference="bound",
            atol=dense_tol,
            note="between nodes a vortex moves U/(4 f_c): bounded by the node spacing",
        ),
        Comparison(
            "plan gramian lambda_min: explicit sum of H_x^T H_x vs CVODES variational equations",
            {
                "planner": float(np.linalg.eigvalsh(W_plan)[0]),
                "CVODES": float(np.linalg.eigvalsh(W_cvodes)[0]),
            },
            reference="CVODES",
            rtol=1e-6,
            note="same held commands, (phi, y_v, gamma) block; the weakest direction",
        ),
        Comparison(
            "plan gramian Frobenius norm: explicit sum vs CVODES",
            {"planner": float(np.linalg.norm(W_plan)), "CVODES": float(np.linalg.norm(W_cvodes))},
            reference="CVODES",
            rtol=1e-6,
        ),
    ]
    ref_est = "mhe" if "mhe" in params.estimators else primary
    t = tables[ref_est]
    comparisons += [
        Comparison(
            f"Eq. 5.29 estimates phi at least as well as Eq. 5.30 ({ref_est} RMSE)",
            {"ours": bool(t["eq_5_29"]["rmse_phi"] <= t["eq_5_30"]["rmse_phi"])},
            published="eq_5_29_estimate_not_worse",
        ),
        Comparison(
            f"posterior sd of y_v lower along Eq. 5.29 than Eq. 5.30 ({ref_est})",
            {"ours": bool(t["eq_5_29"]["y_v_sd_median"] < t["eq_5_30"]["y_v_sd_median"])},
            published="eq_5_29_lower_y_v_variance",
        ),
    ]
    flat = {f"{lab}/{e}": row for e, tab in tables.items() for lab, row in tab.items()}
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data={"tables": flat, "rows": rows},
        message=f"{len(rows)} runs; {values['ipopt_failures']} re-plans not executed",
    )


def _finding(values: dict, tables: dict, params) -> str:
    """The answer, from the numbers: does seeking observability shorten convergence or lower
    the error against the task path (Eq. 5.30 by default), and at what tracking cost."""
    dt = 1.0 / params.sample_rate
    parts = []
    for e, tab in tables.items():
        bw = values[f"best_weight{_suffix(e, params.estimators[0])}"]
        act, task = tab[_label("active", bw)], tab[params.task_path]
        faster = act["converge_time_median"] < task["converge_time_median"] - dt
        lower = act["rmse_phi"] < 0.95 * task["rmse_phi"]
        parts.append(
            f"{e}: convergence {'shortened' if faster else 'not shortened'} "
            f"({task['converge_time_median']:.2f} s on {params.task_path}, "
            f"{act['converge_time_median']:.2f} s active at w={bw:g}); RMSE phi "
            f"{'lowered' if lower else 'not lowered'} ({task['rmse_phi']:.3g} -> {act['rmse_phi']:.3g} rad; "
            f"Eq. 5.29 {tab['eq_5_29']['rmse_phi']:.3g}) at an RMS distance from the task path of "
            f"{act['rms_from_task']:.3g} m (task path {task['rms_from_task']:.3g} m)"
        )
    return "; ".join(parts) + " (why: docs/errata.md, issue-14 finding)"


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import estimation_plots

    t = result.data["tables"]
    return {
        "active_sensing_converge_time": estimation_plots.benchmark_bars(t, "converge_time_median"),
        "active_sensing_rmse_phi": estimation_plots.benchmark_bars(t, "rmse_phi", log=True),
        "active_sensing_rms_from_task": estimation_plots.benchmark_bars(t, "rms_from_task"),
    }


PROBLEM = Problem(
    name="active-sensing",
    summary="Observability-seeking receding-horizon control vs Eqs. 5.29/5.30 and the best sinusoid, "
    "grid filter and MHE in the loop",
    section="beyond §5.3-5.5 (Eqs. 5.27-5.30, Fig. 5.1)",
    Params=ActiveSensingParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "n_seeds",
        "seed",
        "weights",
        "replan_period",
        "horizon",
        "n_steps",
        "plan_harmonics",
        "tracking_scale",
        "effort_weight",
        "estimators",
        "mhe_horizon",
        "handover_sd",
        "gate_sigma",
        "best_sinusoid_A0",
        "best_sinusoid_phi0",
        "converge_tol_phi",
        "converge_tol_y_v",
        "converge_tol_gamma",
        "wrong_mode_phi",
        "wrong_mode_gamma",
    ),
)
