"""Closed-loop tracking through a Kármán street with the estimator in the loop (§5.5, Figs. 5.8-5.9).

Runs the loop of Fig. 5.1 (:mod:`workbench.estimation.closed_loop`) on both
reference paths (Eq. 5.29, through each vortex; Eq. 5.30, the Kármán gait)
for 700 steps at 20 Hz with R_p = 49 Pa^2 and the controller off for the
first 5 s, and judges the estimator against two baselines on the same noise:
feedback on the true state and an idle foil (alpha = 0).

Actuator authority. With the published damping b = 15 kg/s and the lift area
chord x submerged span, Eq. 5.27 needs |alpha| near 1.9 rad on the paths, far
beyond thin-airfoil validity; the saturated foil barely moves and scores
almost the idle foil's tracking error. The problem runs by default with
``damping`` = 1.5 kg/s, under which the paths are trackable within
``alpha_max`` = 15 deg, and reports the published damping beside it
(saturation fraction, true-state and idle tracking errors).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np

from workbench.estimation.closed_loop import LoopSettings, run_closed_loop
from workbench.estimation.factory import EstimatorSettings, GridSize, PriorBox, make_estimator
from workbench.estimation.grid import grid_memory_bytes
from workbench.estimation.metrics import converge_time, snapping_chi2
from workbench.estimation.registry import estimator_names, estimator_spec
from workbench.estimation.vortex_street import (
    FoilInput,
    FoilPlantAdapter,
    initial_phase,
    vortex_street_model,
)
from workbench.flow import H_ROW
from workbench.params import (
    ParameterError,
    check_finite,
    check_int,
    check_positive,
    check_range,
    check_size,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Size limits: closed-loop steps (35 s at 20 Hz published: 700) and particles (a
#: particle holds ~16 float64 words -- state, weight, predicted pressures, resampling
#: work -- so 10^7 of them take ~1.3 GB).
MAX_STEPS = 10**6
MAX_PARTICLES = 10**7


@dataclass(frozen=True)
class Truth:
    """Ground truth of the street at t = 0."""

    phi0: float = 0.5  #: initial phase phi_0, rad (Eq. 5.31); not published
    y_v0: float = (
        -0.5 * H_ROW
    )  #: initial y_v, m: the foil midway between the rows (Eq. 5.29 offset)
    gamma: float = 0.0605  #: vortex strength, m^2/s (§5.5.1)

    def __post_init__(self):
        # Local names: from_mapping prefixes them with the key the user wrote ("truth.").
        check_range("phi0", self.phi0, -math.pi, math.pi, what="initial phase in rad")
        check_range("y_v0", self.y_v0, -1.0, 1.0, what="initial cross-stream position in m")
        check_positive("gamma", self.gamma, what="vortex strength in m^2/s")


Grid = GridSize  # {m_phi, m_y, m_gamma}


@dataclass(frozen=True)
class Prior:
    """Uniform prior box over y_v and gamma (phi covers [-pi, pi))."""

    y_v_min: float = -0.25  #: m; the 25 cm test section plus the street offset
    y_v_max: float = 0.15  #: m
    gamma_min: float = 0.02  #: m^2/s
    gamma_max: float = 0.10  #: m^2/s

    def __post_init__(self):
        for name in ("y_v_min", "y_v_max", "gamma_min", "gamma_max"):
            check_finite(name, getattr(self, name), what="a bound of the prior box")
        PriorBox(self.y_v_min, self.y_v_max, self.gamma_min, self.gamma_max)  # its ordering


@dataclass(frozen=True)
class ProcessNoise:
    """Diffusion rates of the forecast blur (§5.2.4)."""

    q_phi: float = 1e-4  #: rad^2/s
    q_y_v: float = 1e-6  #: m^2/s
    q_gamma: float = 1e-9  #: m^4/s^3

    def __post_init__(self):
        for name in ("q_phi", "q_y_v", "q_gamma"):
            check_range(name, getattr(self, name), 0.0, None, what="a process-noise variance rate")


@dataclass(frozen=True)
class VortexStreetTrackingParams:
    """Parameters of the closed-loop experiment of §5.5."""

    seed: int = 0  #: seed of the noise, particles and fault draws
    truth: Truth = field(default_factory=Truth)
    grid: Grid = field(default_factory=Grid)
    prior: Prior = field(default_factory=Prior)
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)
    n_steps: int = 700  #: steps at 20 Hz (§5.5.1)
    dt: float = 0.05  #: s (20 Hz, §5.5.1)
    R_p: float = 49.0  #: pressure-difference noise variance, Pa^2 (§5.5.1)
    damping: float = 1.5  #: b of Eq. 5.25 used by default, kg/s (trackable; see module doc)
    damping_published: float = 15.0  #: b of §5.3.3, kg/s, reported beside
    mass: float = 0.5  #: moving mass, kg (not published; models.foil default)
    alpha_max: float = math.radians(15.0)  #: angle-of-attack saturation, rad
    control_start: float = 5.0  #: s (§5.5.2)
    estimator: str = "grid-moving-cell"  #: filter in the loop (a registered name, see factory; the
    #: benchmark's most robust coarse-grid remedy: moving grid, cell-averaged likelihood)
    feedback: Literal["map", "mean"] = "map"  #: posterior point fed to Eq. 5.27 (MAP: §5.3.3)
    n_particles: int = 1000  #: particle count of the particle estimators
    gate_sigma: float = 5.0  #: innovation gate, predictive sd
    converge_tol_phi: float = 0.3  #: rad; |phi error| bound for "converged"
    converge_tol_y_v: float = 0.02  #: m
    converge_tol_gamma: float = 0.01  #: m^2/s
    max_grid_bytes: float = 1.0e9  #: memory budget of the grid filter, bytes (refused above)

    def __post_init__(self):
        check_int("seed", self.seed, minimum=0, what="the random seed")
        check_int("n_steps", self.n_steps, minimum=2, maximum=MAX_STEPS, what="closed-loop steps")
        check_positive("dt", self.dt, what="the time step in s")
        check_positive(
            "R_p", self.R_p, what="the pressure-difference noise variance in Pa^2 (§5.5.1)"
        )
        check_positive("damping", self.damping, what="the damping b of Eq. 5.25 in kg/s")
        check_positive(
            "damping_published", self.damping_published, what="the published damping in kg/s"
        )
        check_positive("mass", self.mass, what="the moving mass in kg")
        check_range(
            "alpha_max", self.alpha_max, 0.0, math.pi / 2, what="the angle-of-attack limit in rad"
        )
        if self.alpha_max <= 0:
            raise ParameterError(
                "alpha_max", f"alpha_max must be > 0 (got {self.alpha_max!r})", self.alpha_max
            )
        check_range(
            "control_start", self.control_start, 0.0, None, what="controller start time in s"
        )
        check_int(
            "n_particles",
            self.n_particles,
            minimum=2,
            maximum=MAX_PARTICLES,
            what="number of particles",
        )
        check_positive("gate_sigma", self.gate_sigma, what="the innovation gate in sd")
        for name in ("converge_tol_phi", "converge_tol_y_v", "converge_tol_gamma"):
            check_positive(name, getattr(self, name), what="a convergence tolerance")
        check_positive(
            "max_grid_bytes", self.max_grid_bytes, what="the grid filter's memory budget in bytes"
        )
        names = estimator_names(include_special=True)
        if self.estimator not in names:
            raise ParameterError(
                "estimator",
                f"estimator must be one of {list(names)} (got {self.estimator!r})",
                self.estimator,
            )
        if estimator_spec(self.estimator).family == "grid":
            sizes = (self.grid.m_phi, self.grid.m_y, self.grid.m_gamma)
            need = grid_memory_bytes(sizes, 3, "cell")  # the larger of the two likelihoods' needs
            check_size(
                f"grid {sizes[0]}x{sizes[1]}x{sizes[2]}",
                need,
                self.max_grid_bytes,
                limit_name="max_grid_bytes",
                unit="B",
                what="the grid filter (grid.m_phi x grid.m_y x grid.m_gamma); use a coarser grid",
            )


@lru_cache(maxsize=8)
def _setup(params: VortexStreetTrackingParams, damping: float):
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    flow = FoilInStreet()
    foil = FoilDynamicsParams(m=params.mass, b=damping, alpha_max=params.alpha_max)
    plant = FoilPlantAdapter(foil)
    q = params.process_noise
    model = vortex_street_model(
        flow,
        plant.cross_stream_step,
        R_p=params.R_p,
        diffusion=(q.q_phi, q.q_y_v, q.q_gamma),
        alpha_max=params.alpha_max,
    )
    return flow, foil, plant, model


def _noise(params, k_path: int) -> np.ndarray:
    rng = np.random.default_rng([params.seed, k_path])
    return math.sqrt(params.R_p) * rng.standard_normal((params.n_steps, 3))


def loop_worker(item):
    """One closed-loop run (top-level, picklable): ``(params, path, mode, damping)``."""
    params, path, mode, damping = item
    flow, foil, plant, model = _setup(params, damping)
    settings = LoopSettings(
        n_steps=params.n_steps,
        dt=params.dt,
        control_start=params.control_start,
        alpha_max=params.alpha_max,
        path=path,
        record_marginals=True,
        feedback=params.feedback,
    )
    truth0 = np.array([params.truth.phi0, params.truth.y_v0, params.truth.gamma])
    est = None
    if mode == "estimate":
        p = params.prior
        extra = {"truth": truth0} if "truth" in estimator_spec(params.estimator).options else {}
        est = make_estimator(
            params.estimator,
            model,
            PriorBox(p.y_v_min, p.y_v_max, p.gamma_min, p.gamma_max),
            rng=np.random.default_rng([params.seed, path, 7]),
            settings=EstimatorSettings(
                grid=(params.grid.m_phi, params.grid.m_y, params.grid.m_gamma),
                n_particles=params.n_particles,
                gate_sigma=params.gate_sigma,
                max_bytes=params.max_grid_bytes,
            ),
            **extra,
        )
    return run_closed_loop(plant, model, flow, truth0, _noise(params, path), settings, mode, est)


def display_worker(item):
    """``loop_worker`` plus the figures' display data, returned apart: ``(run, display)``.

    The run comes back without its raw marginals (a copy, the small pickle the sweep
    sends home); ``display`` holds them re-binned on fixed axes for Fig. 5.8 and the
    estimate's errors in x_v, y_v for Fig. 5.9 (``None`` for the true/idle runs).
    """
    params, path, mode, damping = item
    run = loop_worker(item)
    if mode != "estimate":
        return run, None
    flow, _, _, model = _setup(params, damping)
    display = display_marginals(run, flow) if run.marginals is not None else {}
    err = model.residual(run.estimate_mode, run.truth)
    display["x_v_error"] = err[:, 0] * flow.spacing / (2 * np.pi)  # x_v = a phi / (2 pi), Eq. 5.23
    display["y_v_error"] = err[:, 1]
    return dataclasses.replace(run, marginals=None, marginal_nodes=None), display


def display_marginals(run, flow, n_y: int = 80) -> dict:
    """Marginals on fixed axes for Fig. 5.8: phi_0 (Eq. 5.31), y_v (moving nodes re-binned), gamma."""
    t = run.t
    phi_nodes, y_nodes = run.marginal_nodes[0], run.marginal_nodes[1]
    grid_phi0 = np.sort(phi_nodes[0])
    m_phi0 = np.empty((len(t), len(grid_phi0)))
    for k in range(len(t)):
        x0 = initial_phase(phi_nodes[k], t[k], flow)
        order = np.argsort(x0)
        m_phi0[k] = np.interp(grid_phi0, x0[order], run.marginals[0][k][order], period=2 * np.pi)
    grid_y = np.linspace(y_nodes.min(), y_nodes.max(), n_y)
    m_y = np.array(
        [
            np.interp(grid_y, y_nodes[k], run.marginals[1][k], left=0.0, right=0.0)
            for k in range(len(t))
        ]
    )
    norm = lambda m: m / np.maximum(m.max(axis=1, keepdims=True), 1e-300)  # noqa: E731
    return {
        "t": t,
        "nodes": [grid_phi0, grid_y, run.marginal_nodes[2][0]],
        "marginals": [norm(m_phi0), norm(m_y), norm(run.marginals[2])],
        "truth": [initial_phase(run.truth[:, 0], t, flow), run.truth[:, 1], run.truth[:, 2]],
    }


def solve(params: VortexStreetTrackingParams, ctx: RunContext) -> ProblemResult:
    if ctx.quick:
        from workbench.params import replace

        params = replace(params, n_steps=min(params.n_steps, 300))
    flow, foil, plant, model = _setup(params, params.damping)
    items = [
        (params, path, mode, params.damping)
        for path in (1, 2)
        for mode in ("estimate", "true", "idle")
    ]
    items += [
        (params, path, mode, params.damping_published)
        for path in (1, 2)
        for mode in ("true", "idle")
    ]
    outs = ctx.sweep(display_worker, items, desc="closed loops")
    by = {(it[1], it[2], it[3]): run for it, (run, _) in zip(items, outs)}
    displays = {(it[1], it[2], it[3]): d for it, (_, d) in zip(items, outs) if d is not None}
    values, comparisons, warnings_ = {}, [], []
    pb = params.prior
    truth0 = np.array([params.truth.phi0, params.truth.y_v0, params.truth.gamma])
    inside = PriorBox(pb.y_v_min, pb.y_v_max, pb.gamma_min, pb.gamma_max).contains(truth0)
    if not inside.all():
        names = [n for n, ok in zip(("phi", "y_v", "gamma"), inside) if not ok]
        warnings_.append(
            f"prior range excludes the truth in {names}: the filter cannot represent it"
        )
    tol = np.array([params.converge_tol_phi, params.converge_tol_y_v, params.converge_tol_gamma])
    success, messages = True, []
    d_gamma = (pb.gamma_max - pb.gamma_min) / params.grid.m_gamma
    for k in (1, 2):
        est, true, idle = (
            by[(k, "estimate", params.damping)],
            by[(k, "true", params.damping)],
            by[(k, "idle", params.damping)],
        )
        if est.failed:
            success = False
            messages.append(est.message)
        cs = params.control_start
        values[f"rms_tracking_error_ref{k}"] = est.rms_tracking_error(cs)
        values[f"rms_tracking_true_state_ref{k}"] = true.rms_tracking_error(cs)
        values[f"rms_tracking_idle_ref{k}"] = idle.rms_tracking_error(cs)
        values[f"saturation_fraction_ref{k}"] = est.saturation_fraction(cs, params.alpha_max)
        pub_true = by[(k, "true", params.damping_published)]
        values[f"saturation_fraction_published_damping_ref{k}"] = pub_true.saturation_fraction(
            cs, params.alpha_max
        )
        values[f"rms_tracking_true_state_published_damping_ref{k}"] = pub_true.rms_tracking_error(
            cs
        )
        values[f"rms_tracking_idle_published_damping_ref{k}"] = by[
            (k, "idle", params.damping_published)
        ].rms_tracking_error(cs)
        err = model.residual(est.estimate_mode, est.truth)
        values[f"final_estimate_error_ref{k}"] = {
            "phi": float(err[-1, 0]),
            "y_v": float(err[-1, 1]),
            "gamma": float(err[-1, 2]),
        }
        values[f"converge_time_ref{k}"] = converge_time(est.t, err, tol)
        values[f"counters_ref{k}"] = est.counters
        values[f"ms_per_step_ref{k}"] = float(1e3 * np.median(est.step_seconds))
        trackable = _alpha_required(foil, params.damping, flow) < params.alpha_max
        controlled = bool(np.any(est.controlled(cs)))
        if not controlled:
            if k == 1:
                warnings_.append(
                    f"the controller never switches on (n_steps * dt = "
                    f"{params.n_steps * params.dt:g} s <= control_start = {cs:g} s): "
                    "no tracking comparison"
                )
            continue
        if trackable and inside.all():
            comparisons.append(
                Comparison(
                    f"RMS tracking error, estimate vs true-state feedback, path {k}",
                    {
                        "estimate feedback": values[f"rms_tracking_error_ref{k}"],
                        "true-state feedback": values[f"rms_tracking_true_state_ref{k}"],
                    },
                    reference="true-state feedback",
                    atol=0.02,
                    unit="m",
                    note="issue 5 criterion: within 2 cm RMS when the path is trackable",
                )
            )
        comparisons.append(
            Comparison(
                f"feedback beats the idle foil, path {k}",
                {
                    "true-state RMS < idle RMS": bool(
                        values[f"rms_tracking_true_state_ref{k}"]
                        < values[f"rms_tracking_idle_ref{k}"]
                    ),
                    "expected": True,
                },
                reference="expected",
            )
        )
    # the likelihood against the grid spacing, on path 1's measurements (coarse and 100x100x50)
    est1 = by[(1, "estimate", params.damping)]
    inputs = [
        FoilInput(a, v) for a, v in zip(np.concatenate([[0.0], est1.alpha[:-1]]), est1.ydot_v)
    ]
    z1 = np.array(
        [model.measurement(est1.truth[k][None], inputs[k])[0] for k in range(len(inputs))]
    ) + _noise(params, 1)
    box = PriorBox(pb.y_v_min, pb.y_v_max, pb.gamma_min, pb.gamma_max)
    values["snapping_coarse_grid"] = snapping_chi2(
        model,
        box.axes((params.grid.m_phi, params.grid.m_y, params.grid.m_gamma)),
        est1.truth,
        z1,
        inputs,
    )
    values["snapping_fine_grid"] = snapping_chi2(
        model, box.axes((100, 100, 50)), est1.truth, z1, inputs
    )
    n_cycles = params.n_steps * params.dt * flow.U / flow.spacing
    values["n_cycles"] = n_cycles
    values["alpha_required_published_damping"] = _alpha_required(
        foil, params.damping_published, flow
    )
    values["alpha_required_damping"] = _alpha_required(foil, params.damping, flow)
    values["damping"], values["damping_published"] = params.damping, params.damping_published
    values["warnings"] = warnings_
    gamma_cells = abs(values["final_estimate_error_ref1"]["gamma"]) / d_gamma
    values["final_gamma_error_cells_ref1"] = gamma_cells
    if not ctx.quick:
        comparisons.append(
            Comparison(
                "street cycles per experiment",
                {"ours": n_cycles},
                published="n_cycles",
                note="700 steps x 0.05 s x U/a",
            )
        )
    comparisons.append(
        Comparison(
            "published damping saturates the foil (fraction > 0.5), path 1",
            {"ours": bool(values["saturation_fraction_published_damping_ref1"] > 0.5)},
            published="published_damping_saturates",
        )
    )
    comparisons.append(
        Comparison(
            "final gamma estimate within one grid division, path 1",
            {"ours": bool(gamma_cells <= 1.0 + 1e-9)},
            published="gamma_within_one_cell_ref1",
            note="§5.5.2: 'only one grid-division away from ground truth'",
        )
    )
    data = {"runs": by, "displays": displays, "params": params, "damping": params.damping}
    msg = "; ".join(messages + warnings_) or "closed loops completed"
    return ProblemResult(
        values=values, comparisons=comparisons, data=data, success=success, message=msg
    )


def _alpha_required(foil, b: float, flow) -> float:
    """Steady-state |alpha| amplitude Eq. 5.27 demands on the path: (A0 w / (rho pi U^2 S)) sqrt(m^2 w^2 + b^2)."""
    w = 2 * math.pi * flow.U / flow.spacing
    return 0.5 * foil.h * w / foil.lift_slope * math.hypot(foil.m * w, b)


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import estimation_plots

    runs, displays = result.data["runs"], result.data["displays"]
    b = result.data["damping"]
    figs = {}
    for k in (1, 2):
        shown = displays.get((k, "estimate", b), {})
        figs[f"fig5_8_marginals_ref{k}"] = estimation_plots.marginals_over_time(shown, path=k)
        figs[f"fig5_9_tracking_ref{k}"] = estimation_plots.tracking_errors(
            runs[(k, "estimate", b)],
            runs[(k, "true", b)],
            runs[(k, "idle", b)],
            path=k,
            display=shown,
        )
    return figs


PROBLEM = Problem(
    name="vortex-street-tracking",
    summary="Estimator-in-the-loop tracking of Eqs. 5.29-5.30 through a Kármán street (Figs. 5.8-5.9)",
    section="§5.5, Figs. 5.8-5.9",
    Params=VortexStreetTrackingParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "seed",
        "grid",
        "n_particles",
        "estimator",
        "feedback",
        "gate_sigma",
        "process_noise",
        "converge_tol_phi",
        "converge_tol_y_v",
        "converge_tol_gamma",
        "prior",
        "max_grid_bytes",
    ),
)
