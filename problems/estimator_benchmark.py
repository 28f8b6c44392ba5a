"""Estimator benchmark: grid remedies vs UKF vs particle filters, open and closed loop (§5.2, §5.5).

Over ``n_seeds`` random truths (phase, cross-stream position and strength
drawn inside the prior box), each estimator runs 700 steps at 20 Hz on the
flow model of §5.1 with R_p = 49 Pa^2, in open loop (idle foil, alpha = 0)
and in closed loop (Eq. 5.27 on the estimate, path Eq. 5.29, trackable
damping). Reported per estimator: RMSE per state over the second half,
median time to converge, NEES and 95% coverage (consistency), wrong-mode
rate (settled on a wrong phi or gamma), failure rate and ms per step.

Fault injection in the same report: NaN samples, dropped samples, 10-sigma
outliers, one dead sensor (a port stuck at the reference pressure, which
corrupts both pressure differences it feeds), and a
vortex strength outside the prior range; for each, what the filter flagged
against what was injected, and whether it recovered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from workbench.estimation.closed_loop import LoopSettings, run_closed_loop
from workbench.estimation.factory import EstimatorSettings, GridSize, PriorBox, make_estimator
from workbench.estimation.faults import FAULT_KINDS, FaultSpec, plan_faults, suspect_sensors
from workbench.estimation.grid import grid_memory_bytes
from workbench.estimation.metrics import converge_time, coverage, nees, rmse, wrong_mode
from workbench.estimation.protocol import DEFAULT_GATE_SIGMA
from workbench.estimation.registry import estimator_names, estimator_spec
from workbench.estimation.vortex_street import FoilPlantAdapter, vortex_street_model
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

#: A sensor is reported suspect when every channel it feeds was gated in at
#: least this fraction of the steps after it died (a port stuck at the reference
#: pressure is off by its own gauge pressure, which is within the gate part of the
#: time: the grid gated ~45 % of the dead steps on both channels, 10 % on the healthy one).
DEAD_GATE_FRACTION = 0.3
GRID_VARIANTS = ("grid", "grid-tempered", "grid-cell", "grid-moving", "grid-moving-cell")


#: Size limits: seeds, steps per run, particle counts compared, particles per filter
#: (~16 float64 words each: 10^7 take ~1.3 GB), and seed-steps per estimator (the
#: published benchmark runs 6 x 700).
MAX_SEEDS = 10_000
MAX_STEPS = 10**6
MAX_PARTICLE_COUNTS = 100
MAX_PARTICLES = 10**7
MAX_SEED_STEPS = 10**7


@dataclass(frozen=True)
class EstimatorBenchmarkParams:
    """Parameters of the estimator benchmark."""

    seed: int = 0  #: master seed (truths, noise, particles, faults)
    n_seeds: int = 6  #: Monte Carlo runs per estimator and loop
    n_steps: int = 700  #: steps at 20 Hz (§5.5.1)
    dt: float = 0.05  #: s
    R_p: float = 49.0  #: Pa^2 (§5.5.1)
    damping: float = 1.5  #: kg/s, the trackable damping of vortex-street-tracking
    mass: float = 0.5  #: kg
    alpha_max: float = math.radians(15.0)  #: rad
    n_particles: int | tuple[int, ...] = (500, 3000)  #: particle count(s) compared
    grid: GridSize = field(default_factory=GridSize)  #: coarse grid {m_phi, m_y, m_gamma} (§5.5.1)
    fine_grid: GridSize = field(default_factory=lambda: GridSize(100, 100, 50))  #: fine-grid remedy
    fine_grid_seeds: int = 1  #: seeds for the (slow) fine grid; 0 leaves it out
    tempering: float = 4.0  #: R inflation of grid-tempered
    faults: bool | tuple[str, ...] = ("nan", "drop", "outlier", "dead_sensor", "gamma_out_of_prior")
    #: fault kinds injected (true: all, false or []: none)
    fault_fraction: float = 0.1  #: fraction of steps hit by nan / drop / outlier
    fault_estimators: tuple[str, ...] = (
        "grid-moving-cell",
        "ukf-local",
        "particle-regularised",
        "mhe",
    )
    dead_sensor: int = 1  #: sensor stuck from n_steps/4 on (1: interior, feeds channels 0 and 1)
    dead_reading: float = 0.0  #: its stuck gauge reading, Pa (0: the reference pressure)
    y_v_min: float = -0.25  #: prior box, m
    y_v_max: float = 0.15  #: m
    gamma_min: float = 0.02  #: m^2/s
    gamma_max: float = 0.10  #: m^2/s
    wrong_mode_phi: float = 0.5  #: rad; median |phi error| above this is a wrong mode
    wrong_mode_gamma: float = 0.015  #: m^2/s
    converge_tol_phi: float = 0.3  #: rad
    converge_tol_y_v: float = 0.02  #: m
    converge_tol_gamma: float = 0.01  #: m^2/s
    report_dir: str = ""  #: if set, also write estimator-benchmark.md/.html there
    max_grid_bytes: float = 1.0e9  #: memory budget of one grid filter, bytes (refused above)

    def __post_init__(self):
        check_int("seed", self.seed, minimum=0, what="the random seed")
        check_int("n_seeds", self.n_seeds, minimum=1, what="Monte Carlo runs per estimator")
        check_int("n_seeds", self.n_seeds, maximum=MAX_SEEDS, what="Monte Carlo runs per estimator")
        check_int("n_steps", self.n_steps, minimum=4, maximum=MAX_STEPS, what="steps per run")
        check_positive("dt", self.dt, what="the time step in s")
        check_positive("R_p", self.R_p, what="the pressure-difference noise variance in Pa^2")
        check_positive("damping", self.damping, what="the damping in kg/s")
        check_positive("mass", self.mass, what="the moving mass in kg")
        check_range("alpha_max", self.alpha_max, 0.0, math.pi / 2, lo_inclusive=False, what="rad")
        if isinstance(self.n_particles, int):
            object.__setattr__(self, "n_particles", (self.n_particles,))
        if isinstance(self.faults, bool):
            object.__setattr__(
                self, "faults", tuple(k for k in FAULT_KINDS if k != "none") if self.faults else ()
            )
        if not self.n_particles:
            raise ParameterError("n_particles", "n_particles must list at least one count (got ())")
        if len(self.n_particles) > MAX_PARTICLE_COUNTS:
            raise ParameterError(
                "n_particles",
                f"n_particles must list at most "
                f"{MAX_PARTICLE_COUNTS} counts (got {len(self.n_particles)})",
            )
        for i, n in enumerate(self.n_particles):
            check_int(
                f"n_particles[{i}]" if len(self.n_particles) > 1 else "n_particles",
                n,
                minimum=2,
                maximum=MAX_PARTICLES,
                what="a particle count",
            )
        check_int(
            "fine_grid_seeds",
            self.fine_grid_seeds,
            minimum=0,
            maximum=MAX_SEEDS,
            what="seeds for the fine grid",
        )
        check_size(
            "n_seeds x n_steps",
            self.n_seeds * self.n_steps,
            MAX_SEED_STEPS,
            limit_name="MAX_SEED_STEPS",
            unit="filter steps per estimator",
            what="the benchmark's runs; use fewer seeds or steps",
        )
        for name in ("y_v_min", "y_v_max", "gamma_min", "gamma_max"):
            check_finite(name, getattr(self, name), what="a bound of the prior box")
        for name in ("wrong_mode_phi", "wrong_mode_gamma"):
            check_positive(
                name,
                getattr(self, name),
                what="a wrong-mode threshold on the median |error| of the second half",
            )
        for name in ("converge_tol_phi", "converge_tol_y_v", "converge_tol_gamma"):
            check_positive(name, getattr(self, name), what="a convergence tolerance")
        check_range("tempering", self.tempering, 1.0, None, what="the R inflation factor")
        for f in self.faults:
            if f not in FAULT_KINDS:
                raise ParameterError(
                    "faults", f"faults entries must be in {list(FAULT_KINDS)} (got {f!r})", f
                )
        check_range(
            "fault_fraction", self.fault_fraction, 0.0, 1.0, what="fraction of faulty steps"
        )
        from workbench.flow.sensors import DEFAULT_LAYOUT

        check_int(
            "dead_sensor", self.dead_sensor, minimum=0, what="index of the dead pressure sensor"
        )
        n_sensors = len(DEFAULT_LAYOUT)  # the benchmark's foil (solve checks it against the flow)
        if "dead_sensor" in self.faults and self.dead_sensor > n_sensors - 1:
            raise ParameterError(
                "dead_sensor",
                f"dead_sensor must be in [0, {n_sensors - 1}] "
                f"(got {self.dead_sensor}); the foil has {n_sensors} sensors",
                self.dead_sensor,
            )
        check_finite("dead_reading", self.dead_reading, what="the stuck gauge reading in Pa")
        names = estimator_names(include_special=True)
        for e in self.fault_estimators:
            if e not in names:
                raise ParameterError(
                    "fault_estimators",
                    f"fault_estimators entries must be in {list(names)} (got {e!r})",
                    e,
                )
        PriorBox(self.y_v_min, self.y_v_max, self.gamma_min, self.gamma_max)  # its ordering
        if self.report_dir:  # an output location is checked before any work
            from workbench.io import OutputPathError, check_output_dir

            try:
                check_output_dir(self.report_dir, name="report_dir")
            except OutputPathError as exc:
                raise ParameterError("report_dir", str(exc), self.report_dir) from None
        check_positive(
            "max_grid_bytes", self.max_grid_bytes, what="the grid filter's memory budget in bytes"
        )
        for name in ("grid", "fine_grid"):
            sizes = getattr(self, name).sizes
            if name == "grid" or self.fine_grid_seeds > 0:
                check_size(
                    f"{name} {sizes[0]}x{sizes[1]}x{sizes[2]}",
                    grid_memory_bytes(sizes, 3, "cell"),
                    self.max_grid_bytes,
                    limit_name="max_grid_bytes",
                    unit="B",
                    what=f"the grid filter ({name}.m_phi x {name}.m_y x "
                    f"{name}.m_gamma); use a coarser grid",
                )

    @property
    def prior(self) -> PriorBox:
        return PriorBox(self.y_v_min, self.y_v_max, self.gamma_min, self.gamma_max)


@lru_cache(maxsize=4)
def _setup(params: EstimatorBenchmarkParams):
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    flow = FoilInStreet()
    plant = FoilPlantAdapter(
        FoilDynamicsParams(m=params.mass, b=params.damping, alpha_max=params.alpha_max)
    )
    model = vortex_street_model(
        flow,
        plant.cross_stream_step,
        R_p=params.R_p,
        diffusion=(1e-4, 1e-6, 1e-9),
        alpha_max=params.alpha_max,
    )
    return flow, plant, model


def _truth(params, i_seed: int, out_of_prior: bool = False) -> np.ndarray:
    """Random truth inside the prior box (away from its edges); gamma above it if asked."""
    rng = np.random.default_rng([params.seed, 1, i_seed])
    phi0 = rng.uniform(-np.pi, np.pi)
    y_v0 = rng.uniform(-H_ROW, 0.0)  # between the rows, where the paths run
    g_lo, g_hi = params.gamma_min, params.gamma_max
    gamma = (
        1.3 * g_hi
        if out_of_prior
        else rng.uniform(g_lo + 0.2 * (g_hi - g_lo), g_hi - 0.2 * (g_hi - g_lo))
    )
    return np.array([phi0, y_v0, gamma])


def run_worker(item) -> dict:
    """One run (top-level, picklable): ``(params, estimator, n_particles, i_seed, loop, fault)``."""
    params, name, n_particles, i_seed, loop, fault = item
    flow, plant, model = _setup(params)
    K = params.n_steps
    closed = loop == "closed"
    settings = LoopSettings(
        n_steps=K,
        dt=params.dt,
        alpha_max=params.alpha_max,
        path=1,
        control_start=5.0 if closed else K * params.dt + 1.0,
    )
    truth0 = _truth(params, i_seed, out_of_prior=fault == "gamma_out_of_prior")
    noise = math.sqrt(params.R_p) * np.random.default_rng([params.seed, 2, i_seed]).standard_normal(
        (K, 3)
    )
    extra = {"truth": truth0} if "truth" in estimator_spec(name).options else {}
    est = make_estimator(
        name,
        model,
        params.prior,
        rng=np.random.default_rng([params.seed, 3, i_seed]),
        settings=EstimatorSettings(
            grid=params.grid.sizes,
            fine_grid=params.fine_grid.sizes,
            tempering=params.tempering,
            n_particles=n_particles,
            max_bytes=params.max_grid_bytes,
            gate_sigma=DEFAULT_GATE_SIGMA,
        ),
        **extra,
    )
    plan = None
    if fault not in ("none", "gamma_out_of_prior"):
        spec = FaultSpec.of_kind(
            fault,
            fraction=params.fault_fraction,
            dead_sensor=params.dead_sensor,
            dead_from=K // 4,
            dead_reading=params.dead_reading,
        )
        plan = plan_faults(K, model.R, spec, np.random.default_rng([params.seed, 4, i_seed]))
    run = run_closed_loop(plant, model, flow, truth0, noise, settings, "estimate", est, plan)
    out = {
        "estimator": name,
        "n_particles": n_particles,
        "seed": i_seed,
        "loop": loop,
        "fault": fault,
        "failed": bool(run.failed),
        "message": run.message,
        "counters": run.counters,
        "ms_per_step": float(1e3 * np.nanmedian(run.step_seconds)),
        "loop_overhead_ms_per_step": float(1e3 * np.nanmedian(run.loop_seconds - run.step_seconds)),
    }
    n_done = K if not run.failed else int(np.argmax(run.step_seconds == 0)) or 0
    if run.failed or n_done < 2:
        out.update(
            rmse=[math.nan] * 3,
            nees_mean=math.nan,
            coverage95=math.nan,
            converge_time=math.inf,
            wrong_mode=True,
        )
        return out
    err_mean = model.residual(run.estimate_mean, run.truth)
    err_map = model.residual(run.estimate_mode, run.truth)
    finite = np.all(np.isfinite(err_mean))
    start = K // 2
    ne = nees(err_mean[start:], run.estimate_cov[start:])
    tol = np.array([params.converge_tol_phi, params.converge_tol_y_v, params.converge_tol_gamma])
    out.update(
        rmse=rmse(err_mean, start).tolist(),
        nees_mean=float(np.nanmean(np.where(np.isfinite(ne), ne, np.nan)))
        if np.any(np.isfinite(ne))
        else math.inf,
        coverage95=coverage(run.truth[start:], run.lower[start:], run.upper[start:], model.periods),
        converge_time=converge_time(run.t, err_map, tol),
        wrong_mode=bool(
            wrong_mode(err_map, (params.wrong_mode_phi, None, params.wrong_mode_gamma), start)
        ),
        final_error=err_map[-1].tolist(),
        rms_tracking_error=run.rms_tracking_error(settings.control_start) if closed else math.nan,
        failed=bool(run.failed or not finite),
    )
    if plan is not None:
        out["injected"] = {
            "nan": int(plan.nan_steps.sum()),
            "dropped": int((~plan.delivered).sum()),
            "outliers": int(plan.outlier_steps.sum()),
            "dead_steps": int(plan.dead_steps.sum()),
            "dead_sensor": plan.dead_sensor,
            "dead_channels": list(plan.dead_channels),
        }
        if plan.dead_sensor is not None:
            # which sensor the filter's persistent gating points at, over the dead steps' updates
            out["suspect_sensors"] = suspect_sensors(
                run.counters["channel_gated"], int(plan.dead_steps.sum()), DEAD_GATE_FRACTION
            )
    return out


def _estimator_list(params, quick: bool):
    grids = ("grid", "grid-cell", "grid-moving") if quick else GRID_VARIANTS
    names = [(g, params.n_particles[0]) for g in grids]
    if params.fine_grid_seeds > 0 and not quick:
        names.append(("grid-fine", params.n_particles[0]))
    names += [("ukf", params.n_particles[0]), ("ukf-local", params.n_particles[0])]
    for n in params.n_particles:
        names += [("particle", n), ("particle-regularised", n)]
    if not quick:
        names.append(("particle-progressive", params.n_particles[-1]))
    # moving-horizon estimation (issue 14): started from the grid's mode, and cold from the
    # prior's centre (its own row, to show whether a local method finds the mode alone)
    names.append(("mhe", params.n_particles[0]))
    if not quick:
        names.append(("mhe-cold", params.n_particles[0]))
    return names


def _is_particle(name: str) -> bool:
    return estimator_spec(name).family == "particle"


def _label(name: str, n: int) -> str:
    return f"{name}-{n}" if _is_particle(name) else name


def _aggregate(rows: list[dict]) -> dict:
    r = np.array([x["rmse"] for x in rows], float)
    with np.errstate(invalid="ignore"):
        pooled = np.sqrt(np.nanmean(r * r, axis=0)) if len(r) else np.full(3, np.nan)
    ct = np.array([x["converge_time"] for x in rows], float)
    nees_vals = np.array([x["nees_mean"] for x in rows], float)
    return {
        "rmse_phi": float(pooled[0]),
        "rmse_y_v": float(pooled[1]),
        "rmse_gamma": float(pooled[2]),
        "coverage95": float(np.nanmean([x["coverage95"] for x in rows])),
        "nees_mean": float(np.nanmedian(nees_vals)) if np.any(np.isfinite(nees_vals)) else math.inf,
        "wrong_mode_rate": float(np.mean([x["wrong_mode"] for x in rows])),
        "failure_rate": float(np.mean([x["failed"] for x in rows])),
        "converge_time_median": float(np.median(ct)),
        "ms_per_step": float(np.median([x["ms_per_step"] for x in rows])),
        "loop_overhead_ms_per_step": float(
            np.median([x["loop_overhead_ms_per_step"] for x in rows])
        ),
        "n_runs": len(rows),
        **_solver_counts(rows),
    }


def _solver_counts(rows: list[dict]) -> dict:
    """Optimisation-based estimators (the MHE): every solver status and the fallback each
    non-success took, summed over the runs (empty for the filters)."""
    status: dict[str, int] = {}
    fallbacks: dict[str, int] = {}
    for x in rows:
        c = x.get("counters", {})
        for k, v in c.get("solver_status", {}).items():
            status[k] = status.get(k, 0) + v
        for k, v in c.get("fallbacks", {}).items():
            fallbacks[k] = fallbacks.get(k, 0) + v
    if not status:
        return {}
    return {
        "solver_status": status,
        "solver_fallbacks": fallbacks,
        "solves_not_succeeded": int(sum(v for k, v in status.items() if k != "Solve_Succeeded")),
    }


def solve(params: EstimatorBenchmarkParams, ctx: RunContext) -> ProblemResult:
    if ctx.quick:
        from workbench.params import replace

        # smoke size: one seed, 140 steps (control on for the last 2 s), faults on one filter
        params = replace(
            params,
            n_seeds=min(params.n_seeds, 1),
            n_steps=min(params.n_steps, 140),
            n_particles=params.n_particles[:1],
            fine_grid_seeds=0,
            fault_estimators=params.fault_estimators[:1],
        )
    flow, plant, model = _setup(params)
    if "dead_sensor" in params.faults and params.dead_sensor > flow.n_sensors - 1:
        raise ParameterError(
            "dead_sensor",
            f"dead_sensor must be in [0, {flow.n_sensors - 1}] "
            f"(got {params.dead_sensor}); the foil has {flow.n_sensors} sensors",
            params.dead_sensor,
        )
    est_list = _estimator_list(params, ctx.quick)
    items = []
    for name, n in est_list:
        seeds = params.fine_grid_seeds if name == "grid-fine" else params.n_seeds
        for loop in ("open", "closed"):
            items += [(params, name, n, i, loop, "none") for i in range(seeds)]
    for fault in params.faults:
        for name in params.fault_estimators:
            items.append((params, name, params.n_particles[-1], 0, "closed", fault))
    rows = ctx.sweep(run_worker, items, desc="estimator runs")
    estimators = {}
    for name, n in est_list:
        for loop in ("open", "closed"):
            sel = [
                r
                for r in rows
                if r["estimator"] == name
                and r["n_particles"] == n
                and r["loop"] == loop
                and r["fault"] == "none"
                and (not _is_particle(name) or r["n_particles"] == n)
            ]
            estimators[f"{_label(name, n)}/{loop}-loop"] = _aggregate(sel)
    clean = {
        r["estimator"]: r
        for r in rows
        if r["fault"] == "none"
        and r["seed"] == 0
        and r["loop"] == "closed"
        and (r["n_particles"] == params.n_particles[-1] or not _is_particle(r["estimator"]))
    }
    faults = []
    for r in rows:
        if r["fault"] == "none":
            continue
        c = r["counters"]
        ref = clean.get(r["estimator"])
        recovered = (not r["failed"]) and not r["wrong_mode"]
        faults.append(
            {
                "fault": r["fault"],
                "estimator": r["estimator"],
                "completed": not r["failed"],
                "injected": r.get("injected", {}),
                "flagged_nonfinite_updates": c.get("n_skipped_nonfinite", 0),
                "flagged_channels_gated": c.get("n_channels_gated", 0),
                "gated_per_channel": c.get("channel_gated", []),
                "suspect_sensors": r.get("suspect_sensors", []),
                "flagged_updates_gated": c.get("n_rejected_gate", 0),
                "gate_reopened": c.get("n_gate_reopened", 0),
                "updates": c.get("n_update", 0),
                "rmse": r["rmse"],
                "rmse_clean": ref["rmse"] if ref else None,
                "final_error": r.get("final_error"),
                "recovered": bool(recovered),
                "warning": (
                    "truth gamma outside the prior range: the estimate sits at the boundary"
                    if r["fault"] == "gamma_out_of_prior"
                    else ""
                ),
            }
        )
    values = {
        "estimators": estimators,
        "faults": faults,
        "n_seeds": params.n_seeds,
        "n_steps": params.n_steps,
    }
    from workbench.reporting.estimation_plots import benchmark_tables_markdown

    values["table_markdown"] = benchmark_tables_markdown(estimators, faults)
    comparisons = [
        Comparison(
            "runs reported = runs scheduled",
            {"reported": float(len(rows)), "scheduled": float(len(items))},
            reference="scheduled",
            atol=0.0,
            note="every run accounted for",
        )
    ]
    comparisons += _comparisons(estimators, faults, params)
    failed_runs = [r for r in rows if r["failed"] and r["fault"] == "none"]
    msg = f"{len(rows)} runs; {len(failed_runs)} failed filter runs (reported in failure_rate)"
    result = ProblemResult(
        values=values,
        comparisons=comparisons,
        data={"estimators": estimators, "faults": faults, "rows": rows},
        message=msg,
        tables={"estimator benchmark": values["table_markdown"]},
    )
    if params.report_dir:
        from workbench.reporting.estimation_plots import write_benchmark_report
        from workbench.reporting.figures import close

        figs = figures(result)
        write_benchmark_report(values, figs, params.report_dir)
        for fig in figs.values():
            close(fig)
    return result


def _comparisons(estimators, faults, params):
    out = []
    for f in faults:
        if f["fault"] in ("nan", "drop", "outlier"):
            out.append(
                Comparison(
                    f"filter keeps running under {f['fault']} faults ({f['estimator']})",
                    {"completed": bool(f["completed"]), "expected": True},
                    reference="expected",
                )
            )
        if f["fault"] == "nan":
            out.append(
                Comparison(
                    f"NaN samples flagged = injected ({f['estimator']})",
                    {
                        "flagged": float(f["flagged_nonfinite_updates"]),
                        "injected": float(f["injected"]["nan"]),
                    },
                    reference="injected",
                    atol=0.0,
                )
            )
        if f["fault"] == "drop":
            out.append(
                Comparison(
                    f"updates = steps - dropped ({f['estimator']})",
                    {
                        "updates": float(f["updates"]),
                        "expected": float(params.n_steps - f["injected"]["dropped"]),
                    },
                    reference="expected",
                    atol=0.0,
                )
            )
    return out


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import estimation_plots

    est = result.data["estimators"]
    return {
        "benchmark_accuracy_vs_cost": estimation_plots.benchmark_accuracy_cost(est),
        "benchmark_coverage95": estimation_plots.benchmark_bars(
            est,
            "coverage95",
            reference=0.95,
            reference_label="nominal 95 %",
            ylabel="95 % interval coverage",
        ),
    }


def main(argv=None) -> int:
    """``python -m problems.estimator_benchmark [--quick] [--out DIR]``: run and print the tables."""
    import argparse

    from workbench.params import replace

    ap = argparse.ArgumentParser(prog="python -m problems.estimator_benchmark")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="", help="write estimator-benchmark.md/.html here")
    args = ap.parse_args(argv)
    params = replace(EstimatorBenchmarkParams(), report_dir=args.out)
    res = solve(params, RunContext(quick=args.quick, progress=True))
    print(res.values["table_markdown"])
    return 0


PROBLEM = Problem(
    name="estimator-benchmark",
    summary="Grid remedies vs UKF vs particle filters on the vortex street, with fault injection",
    section="§2.3, §5.2, §5.5",
    Params=EstimatorBenchmarkParams,
    solve=solve,
    figures=figures,
    numerical_fields=tuple(f for f in EstimatorBenchmarkParams.__dataclass_fields__),
)


if __name__ == "__main__":
    raise SystemExit(main())
