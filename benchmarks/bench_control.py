"""Moving-horizon estimation and observability-seeking re-planning (issue 14), side by side.

* One MHE step (predict + update with its window solve + estimate) at
  N = 20 on the vortex street in the closed loop of Eq. 5.30 (a new angle of
  attack every step), against the grid filter the problems use
  (``grid-moving-cell``, 30 x 30 x 15) and the UKF on the same data.  The
  MHE is started at the truth (the steady state of the grid-started MHE,
  after its hand-over); the first N steps fill the window and are not timed.
  Absolute goal (issue 14): <= 10 ms per step.
* The same MHE with IPOPT instead of CasADi's SQP (both with the
  Gauss--Newton Hessian).
* One re-plan of :class:`workbench.control.ObservabilityPlanner` (horizon
  2 s, weight 3) over a set of street phases: IPOPT with the Gauss--Newton
  model of the information term (ours) against IPOPT's L-BFGS on the same
  NLP, and the planner's explicit gramian against issue 15's
  ``foil_horizon_gramian`` inside the same NLP.  Absolute goal: <= 200 ms
  per re-plan.

Each row's note quotes the load average of the run (2 shared cores).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from benchmarks.harness import BenchRow

DT = 0.05


def _load() -> str:
    return "load %.1f" % os.getloadavg()[0]


def _setup(n_steps: int):
    from workbench.estimation import FoilInput, LoopSettings, run_closed_loop
    from workbench.estimation.factory import PriorBox
    from workbench.estimation.vortex_street import FoilPlantAdapter, vortex_street_model
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    flow = FoilInStreet()
    dyn = FoilDynamicsParams(b=1.5)
    plant = FoilPlantAdapter(dyn)
    model = vortex_street_model(
        flow,
        plant.cross_stream_step,
        R_p=49.0,
        diffusion=(1e-4, 1e-6, 1e-9),
        alpha_max=dyn.alpha_max,
    )
    truth0 = np.array([0.4, -0.1, 0.06])
    noise = 7.0 * np.random.default_rng(5).standard_normal((n_steps, 3))
    run = run_closed_loop(
        plant,
        model,
        flow,
        truth0,
        noise,
        LoopSettings(n_steps=n_steps, dt=DT, control_start=0.0, path=2, alpha_max=dyn.alpha_max),
        "true",
    )
    a_prev = np.concatenate([[0.0], run.alpha[:-1]])
    u_meas = [FoilInput(a, v) for a, v in zip(a_prev, run.ydot_v)]
    u_step = [FoilInput(a, v) for a, v in zip(run.alpha, run.ydot_v)]
    z = np.array([model.measurement(x[None], u)[0] for x, u in zip(run.truth, u_meas)]) + noise
    return flow, model, PriorBox(-0.25, 0.15, 0.02, 0.10), run.truth, z, u_meas, u_step


def _per_step(make, data, n_warm: int, repeat: int) -> tuple[float, object, np.ndarray]:
    """Best per-step time over ``repeat`` runs, the last estimator and its errors after
    each update (angle-wrapped)."""
    _, model, _, truth, z, u_meas, u_step = data
    best, est, err = math.inf, None, None
    for _ in range(repeat):
        est = make()
        for k in range(n_warm):
            est.update(z[k], u=u_meas[k])
            est.estimate()
            est.predict(u_step[k], DT)
        means = []
        t0 = time.perf_counter()
        for k in range(n_warm, len(z)):
            est.update(z[k], u=u_meas[k])
            means.append(est.estimate().mean)
            est.predict(u_step[k], DT)
        best = min(best, (time.perf_counter() - t0) / (len(z) - n_warm))
        err = model.residual(np.array(means), truth[n_warm:])
    return best, est, err


def _mhe_rows(quick: bool) -> list[BenchRow]:
    from workbench.estimation import UKFOptions, UnscentedFilter, make_estimator
    from workbench.estimation.mhe import MHEOptions, MovingHorizonEstimator, vortex_street_symbolic

    n_steps, N = (80, 20) if quick else (220, 20)
    repeat = 1 if quick else 3
    data = _setup(n_steps)
    flow, model, prior, truth, *_ = data
    sym = vortex_street_symbolic(flow)
    P0 = np.diag([0.05, 0.005, 0.002]) ** 2

    def mhe(solver, evaluation="auto"):
        return lambda: MovingHorizonEstimator(
            model,
            truth[0],
            P0,
            sym,
            lower=prior.lower,
            upper=prior.upper,
            options=MHEOptions(horizon=N, solver=solver, evaluation=evaluation),
        )

    t_sqp, est, e_mhe = _per_step(mhe("sqpmethod"), data, N, repeat)
    c = est.counters
    it = c.n_iterations / max(1, c.n_solves)
    t_vm, est_vm, e_vm = _per_step(mhe("sqpmethod", "virtual-machine"), data, N, repeat)
    same = bool(np.array_equal(e_vm, e_mhe)) and est_vm.counters.n_iterations == c.n_iterations
    t_ipopt, _, _ = _per_step(mhe("ipopt"), data, N, repeat)
    t_grid, _, e_grid = _per_step(
        lambda: make_estimator("grid-moving-cell", model, prior, rng=0, grid_size=(30, 30, 15)),
        data,
        N,
        repeat,
    )
    t_ukf, _, e_ukf = _per_step(
        lambda: UnscentedFilter(model, truth[0], P0, UKFOptions()), data, N, repeat
    )
    rms = {
        k: float(np.sqrt(np.mean(e[:, 0] ** 2)))
        for k, e in (("mhe", e_mhe), ("grid", e_grid), ("ukf", e_ukf))
    }
    note = (
        f"{it:.1f} SQP iterations a step, statuses {c.solver_status}, fallbacks {c.fallbacks}; "
        f"RMS phi error on this one truth MHE {rms['mhe']:.2g}, grid {rms['grid']:.2g}, "
        f"UKF {rms['ukf']:.2g} rad (accuracy over seeds: estimator-benchmark, active-sensing); "
        f"goal <= 10 ms/step; {_load()}"
    )
    return [
        BenchRow(
            "MHE step, N = 20 (vortex street, closed loop)",
            "MHE (SQP, GN)",
            t_sqp,
            "grid-moving-cell 30x30x15",
            t_grid,
            note=note,
        ),
        BenchRow(
            "MHE step, N = 20 vs UKF",
            "MHE (SQP, GN)",
            t_sqp,
            "UKF (filterpy)",
            t_ukf,
            note=f"the UKF is local and started at the truth too; {_load()}",
        ),
        BenchRow(
            "MHE step, N = 20: compiled window",
            f"MHE, window {est.evaluation}",
            t_sqp,
            "CasADi virtual machine",
            t_vm,
            note=f"{est.evaluation_message}; the same operations in the same order "
            f"(estimates bit-equal: {same}); {_load()}",
        ),
        BenchRow(
            "MHE window solver",
            "CasADi sqpmethod + qrqp",
            t_sqp,
            "IPOPT",
            t_ipopt,
            note=f"same NLP, same Gauss-Newton Hessian; {_load()}",
        ),
    ]


def _replan_rows(quick: bool) -> list[BenchRow]:
    from workbench.control import ObservabilityPlanner, PlannerSettings
    from workbench.models.foil import FoilDynamicsParams, karman_gait_reference
    from workbench.observability.foil_setup import FoilObservabilitySetup
    from workbench.optimize.path_constraints import PathGeometry

    dyn, setup = FoilDynamicsParams(b=1.5), FoilObservabilitySetup()
    geo = PathGeometry.from_model(
        setup.model(),
        wall_half_width=0.125,
        wall_margin=0.01,
        min_sensor_vortex_distance=0.02,
        min_vortex_body_clearance=0.005,
        min_vortex_trailing_edge_distance=0.02,
        alpha_max=dyn.alpha_max,
    )
    task = karman_gait_reference(dyn.h)
    phases = np.linspace(-math.pi, math.pi, 3 if quick else 8, endpoint=False)
    out = {}
    for label, hess, gram in (
        ("gn", "gauss-newton", "explicit"),
        ("lbfgs", "limited-memory", "explicit"),
        ("horizon", "gauss-newton", "horizon"),
    ):
        pl = ObservabilityPlanner(
            setup,
            dyn,
            geo,
            task,
            PlannerSettings(horizon=2.0, gramian=gram, ipopt=(("hessian_approximation", hess),)),
        )
        plans = [pl.plan(p, task.value(p) + 0.01, 0.0, 0.06, 3.0) for p in phases]
        out[label] = (
            float(np.median([r.solve_time for r in plans])),
            sum(r.success for r in plans),
            len(plans),
            float(np.median([r.iterations for r in plans])),
        )
    g, b, hz = out["gn"], out["lbfgs"], out["horizon"]
    note = (
        f"median over {g[2]} phases; converged {g[1]}/{g[2]} (GN) vs {b[1]}/{b[2]} (L-BFGS), "
        f"median iterations {g[3]:g} vs {b[3]:g}; goal <= 200 ms; {_load()}"
    )
    note_h = (
        f"same NLP, W from foil_horizon_gramian (RK4 variational equations); converged "
        f"{hz[1]}/{hz[2]}, median iterations {hz[3]:g}; {_load()}"
    )
    return [
        BenchRow(
            "re-plan, horizon 2 s, weight 3",
            "IPOPT + Gauss-Newton information Hessian",
            g[0],
            "IPOPT + L-BFGS",
            b[0],
            note=note,
        ),
        BenchRow(
            "re-plan gramian",
            "explicit sum of H_x^T H_x (cse)",
            g[0],
            "HorizonGramian (issue 15)",
            hz[0],
            note=note_h,
        ),
    ]


def run(quick: bool = False) -> list[BenchRow]:
    return _mhe_rows(quick) + _replan_rows(quick)
