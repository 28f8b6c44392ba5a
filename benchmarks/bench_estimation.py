"""Estimator step costs (issues 5 and 10), measured side by side in one run.

Rows (ratio = baseline time / our time, both timed in this run):

* grid steps on the vortex street (update + predict) at 30 x 30 x 15 with a
  new angle of attack every step (the tracking setting: ``H`` from the
  angle-of-attack table), the same with the posterior summary
  (``estimate``) included, on the moving grid (``H`` evaluated on the moving
  nodes every step) and at 100 x 100 x 50, each against a plain vectorised
  numpy step (general quadratic form, ``scipy.special.logsumexp``,
  ``scipy.ndimage.shift`` order 1, ``gaussian_filter``, ``H`` re-evaluated);
* the UKF step against filterpy's ``UnscentedKalmanFilter`` on the same model
  (the reference our vectorised filter reproduces to 1e-10);
* the particle-filter step (N = 1000) against the plain grid step;
* the forecast of a non-translating model (the white-noise-acceleration
  tracker, 1600 x 560): semi-Lagrangian against the cloud-in-cell deposit +
  Gaussian blur it replaces;
* ``ms_per_step`` of the closed loop (the estimator's own time) against the
  isolated step, and the loop's own overhead.

Absolute goals (issue 10) are in the notes with the measured rate; quote them
with the machine's load (``uptime``), printed in the first row's note.

Floor: a 30 x 30 x 15 update with 3 measurements is ~0.1 Mflop of residuals
and quadratic forms plus 13,500 exponentials (~10 us at ~1 ns each) and the
forecast a few passes over 108 kB: tens of microseconds. The measured step is
above that by the Python dispatch of the ~20 remaining numpy/compiled calls
(~2-5 us each) -- see the notes.
"""

from __future__ import annotations

import os
import time

import numpy as np
from scipy import ndimage
from scipy.special import logsumexp

from benchmarks.harness import BenchRow, best_time

DT = 0.05
RUN_STEPS = 700  # one closed-loop run (§5.5.1)
ALPHA_MAX = np.radians(15.0)


def _load() -> str:
    try:
        return "load %.2f %.2f %.2f" % os.getloadavg()
    except OSError:  # pragma: no cover
        return "load n/a"


def _cpu_time(fn, *, repeat: int, number: int) -> float:
    """CPU time per call (``time.process_time``): on a shared machine the wall time of a
    single-threaded step grows with the load (the process waits for a core), its CPU time much
    less, so the goal notes quote both."""
    return best_time(fn, repeat=repeat, number=number, clock=time.process_time)


def _alpha(k: int) -> float:
    """A new angle of attack every step, inside the table's range."""
    return float(0.9 * ALPHA_MAX * np.sin(0.37 * k))


def _setup():
    from workbench.estimation.factory import PriorBox
    from workbench.estimation.vortex_street import FoilPlantAdapter, vortex_street_model
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    flow = FoilInStreet()
    plant = FoilPlantAdapter(FoilDynamicsParams(b=1.5))
    model = vortex_street_model(
        flow, plant.cross_stream_step, R_p=49.0, diffusion=(1e-4, 1e-6, 1e-9), alpha_max=ALPHA_MAX
    )
    return flow, model, plant, PriorBox(-0.25, 0.15, 0.02, 0.10)


def _plain_step(log_p, H, z, Rinv, cells, sigma):
    """A plain vectorised numpy grid step (the baseline)."""
    d = z - H
    ll = -0.5 * np.einsum("...i,ij,...j->...", d, Rinv, d)
    lp = log_p + ll
    lp = lp - logsumexp(lp)
    p = np.exp(lp)
    p = ndimage.shift(p, cells, order=1, mode="grid-wrap")
    p = ndimage.gaussian_filter(p, sigma, mode="wrap")
    with np.errstate(divide="ignore"):
        return np.log(p / p.sum())


def _grid_rows(
    flow,
    model,
    prior,
    sizes,
    repeat,
    *,
    forecast="interpolate",
    with_estimate=False,
    goal_steps=None,
    note_extra="",
):
    from workbench.estimation.factory import make_estimator
    from workbench.estimation.vortex_street import FoilInput

    t0 = time.perf_counter()
    f = make_estimator(
        "grid" if forecast == "interpolate" else "grid-moving", model, prior, grid_size=sizes
    )
    t_build = time.perf_counter() - t0
    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    f.update(z, u)
    f.predict(u, DT)
    f.estimate()
    nodes = [f.nodes(i) for i in range(3)]
    mesh = np.meshgrid(*nodes, indexing="ij")
    Rinv = np.linalg.inv(model.R)
    cells = model.translation(u, DT) / f.spacing
    sigma = np.sqrt(np.diag(model.process_cov(DT))) / f.spacing
    state = {"lp": f.log_p.copy(), "k": 0}

    def ours():
        state["k"] += 1
        uk = FoilInput(_alpha(state["k"]), 0.01)  # a new alpha every step
        f.update(z, uk)
        f.predict(uk, DT)
        if with_estimate:
            f.estimate()

    def plain():
        state["k"] += 1
        Hk = flow.pressure_differences(mesh[0], mesh[1], mesh[2], _alpha(state["k"]))
        state["lp"] = _plain_step(state["lp"], Hk, z, Rinv, cells, sigma)

    number = 10 if sizes[0] <= 30 else 1
    t_ours = best_time(ours, repeat=repeat, number=number)
    t_plain = best_time(plain, repeat=repeat, number=number)
    label = "x".join(map(str, sizes))
    what = {
        "interpolate": "fixed grid, new alpha each step (H from the alpha table)",
        "moving": "moving grid, H on the moving nodes each step",
    }[forecast]
    if with_estimate:
        what += ", + estimate"
    cpu = _cpu_time(ours, repeat=repeat, number=number)
    note = f"{1 / t_ours:.0f} steps/s wall, {1 / cpu:.0f} by CPU time ({cpu * 1e6:.0f} us/step)"
    if goal_steps:
        note += (
            f"; goal >= {goal_steps} steps/s: wall {'met' if 1 / t_ours >= goal_steps else 'NOT met'}, "
            f"CPU {'met' if 1 / cpu >= goal_steps else 'NOT met'}"
        )
    rows = []
    if forecast == "interpolate" and f.h_table is not None and not with_estimate:
        tab = f.h_table.table
        rows.append(
            BenchRow(
                f"alpha table build {label} (once per grid)",
                "AlphaTable",
                t_build,
                f"{RUN_STEPS} direct H evaluations (one closed-loop run)",
                RUN_STEPS
                * best_time(lambda: flow.pressure_differences_on_grid(*nodes, 0.1), repeat=repeat),
                note=f"n_alpha={tab.n_alpha}, {tab.nbytes / 1e6:.1f} MB, "
                f"{100 * tab.direct_fraction:.2f} % evaluated directly each step",
            )
        )
    rows.append(
        BenchRow(
            f"grid step {label} ({what})",
            "GridBayesFilter",
            t_ours,
            "plain numpy step, H re-evaluated",
            t_plain,
            note=note + note_extra,
        )
    )
    return rows


def _ukf_rows(model, prior, repeat):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from workbench.estimation.factory import make_estimator
    from workbench.estimation.statespace import weighted_mean, wrap_periodic
    from workbench.estimation.vortex_street import FoilInput

    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    ours = make_estimator("ukf-local", model, prior, truth=[0.5, -0.08, 0.0605])
    periods = model.periods
    sub = lambda a, b: wrap_periodic(np.asarray(a) - np.asarray(b), periods)  # noqa: E731
    pts = MerweScaledSigmaPoints(3, alpha=0.5, beta=2.0, kappa=0.0, subtract=sub)
    ref = UnscentedKalmanFilter(
        dim_x=3,
        dim_z=3,
        dt=DT,
        points=pts,
        hx=lambda x, u=None: model.measurement(np.atleast_2d(x), u)[0],
        fx=lambda x, dt, u=None: model.transition(np.atleast_2d(x), u, dt)[0],
        x_mean_fn=lambda s, w: weighted_mean(s, w, periods),
        residual_x=sub,
        state_add=lambda a, b: wrap_periodic(np.asarray(a) + np.asarray(b), periods),
    )
    ref.x, ref.P, ref.R, ref.Q = ours.x, ours.P, model.R, model.process_cov(DT)

    def step_ours():
        ours.update(z, u)
        ours.predict(u, DT)
        ours.estimate()

    def step_ref():
        ref.update(z, u=u)
        ref.predict(u=u)

    t_o = best_time(step_ours, repeat=repeat, number=20)
    t_r = best_time(step_ref, repeat=repeat, number=20)
    cpu = _cpu_time(step_ours, repeat=repeat, number=20)
    return [
        BenchRow(
            "UKF step on the vortex street (update + predict + estimate)",
            "UnscentedFilter",
            t_o,
            "filterpy UnscentedKalmanFilter (update + predict)",
            t_r,
            note=f"{t_o * 1e3:.3f} ms wall, {cpu * 1e3:.3f} ms CPU; goal <= 0.5 ms: wall "
            f"{'met' if t_o <= 0.5e-3 else 'NOT met'}, CPU {'met' if cpu <= 0.5e-3 else 'NOT met'}",
        )
    ]


def _particle_rows(model, prior, repeat, baseline_s):
    from workbench.estimation.factory import make_estimator
    from workbench.estimation.vortex_street import FoilInput

    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    rows = []
    for name, n in (("particle", 1000), ("particle-regularised", 3000)):
        est = make_estimator(name, model, prior, rng=np.random.default_rng(0), n_particles=n)

        def step(est=est):
            est.update(z, u)
            est.predict(u, DT)
            est.estimate()

        t = best_time(step, repeat=repeat, number=3)
        note = f"{t * 1e3:.2f} ms"
        if n == 1000:
            cpu = _cpu_time(step, repeat=repeat, number=10)
            h = best_time(lambda: model.measurement(est.x, u), repeat=repeat, number=3)
            note += (
                f" wall, {cpu * 1e3:.2f} ms CPU; goal <= 1.5 ms: wall "
                f"{'met' if t <= 1.5e-3 else 'NOT met'}, CPU {'met' if cpu <= 1.5e-3 else 'NOT met'}; "
                f"of which H at the particles (the flow model) {h * 1e3:.2f} ms"
            )
        rows.append(
            BenchRow(
                f"{name} (N={n}) step, update + predict + estimate",
                name,
                t,
                "plain numpy grid step 30x30x15",
                baseline_s,
                note=note,
            )
        )
    return rows


def _forecast_rows(repeat):
    """Push-forward and forecast of a non-translating model (the tracker) at 1600 x 560."""
    from workbench.estimation import GaussianPrior, LinearGaussianSystem, make_estimator
    from workbench.estimation.forecast import deposit, semi_lagrangian_affine

    system = LinearGaussianSystem(
        A=[[0.0, 1.0], [0.0, 0.0]],
        B=np.zeros((2, 1)),
        H=[[1.0, 0.0]],
        R=[[0.01]],
        Qc=np.diag([0.0, 0.5]),
    )
    model = system.model()
    f = make_estimator(
        "grid",
        model,
        GaussianPrior([0.0, 0.0], np.diag([0.04, 0.25])),
        grid_size=(1600, 560),
        grid_bounds=([-1.0, -3.5], [1.0, 3.5]),
    )
    u = np.zeros(1)
    f.predict(u, 0.1)
    p = f.posterior().copy()
    pts = f.points()
    S = f.spacing
    F, b = model.affine_transition(u, 0.1)
    Fi = np.linalg.inv(F)
    M, c = (Fi * S[None, :]) / S[:, None], (Fi @ (pts[0] - b) - pts[0]) / S
    sigma = np.sqrt(np.diag(system.process_cov(0.1))) / S

    def cic():
        idx = (model.transition(pts, u, 0.1) - pts[0]) / S
        return deposit(p, idx, [False, False])

    t_sl = best_time(lambda: semi_lagrangian_affine(p, M, c, [False, False], 1.0), repeat=repeat)
    t_cic = best_time(cic, repeat=repeat)
    t_o = best_time(lambda: f.predict(u, 0.1), repeat=repeat)

    def old():
        q, _, _ = cic()
        ndimage.gaussian_filter(q, sigma, mode="reflect")

    t_b = best_time(old, repeat=repeat)
    return [
        BenchRow(
            "push-forward 1600x560, tracker",
            "semi-Lagrangian (cubic, compiled)",
            t_sl,
            "cloud-in-cell deposit (before)",
            t_cic,
            goal=10.0,
            note="no numerical diffusion (the deposit adds f(1-f)d^2 per step and axis)",
        ),
        BenchRow(
            "forecast 1600x560, tracker (correlated Q)",
            "semi-Lagrangian + exact-Q blur (FFT)",
            t_o,
            "deposit + diagonal gaussian_filter (before: ignored the correlation)",
            t_b,
            note="mean and covariance exact (tests: 1e-5 sd against Kalman at 400x140)",
        ),
    ]


def _loop_rows(model, plant, prior, flow):
    from workbench.estimation.closed_loop import LoopSettings, run_closed_loop
    from workbench.estimation.factory import make_estimator
    from workbench.estimation.protocol import DEFAULT_GATE_SIGMA

    truth0 = np.array([0.5, -0.08, 0.0605])
    K = 200
    noise = 7.0 * np.random.default_rng(0).standard_normal((K, 3))
    settings = LoopSettings(n_steps=K, dt=DT, alpha_max=ALPHA_MAX, control_start=1.0)
    rows = []
    for name in ("ukf-local", "grid"):
        # the estimator-benchmark's setting: the 5-sigma posterior predictive gate on
        opts = {"truth": truth0} if name == "ukf-local" else {"grid_size": (30, 30, 15)}
        opts["gate_sigma"] = DEFAULT_GATE_SIGMA
        est = make_estimator(name, model, prior, **opts)
        run = run_closed_loop(plant, model, flow, truth0, noise, settings, "estimate", est)
        in_loop = float(np.median(run.step_seconds))
        overhead = float(np.median(run.loop_seconds - run.step_seconds))
        from workbench.estimation.vortex_street import FoilInput

        iso = make_estimator(name, model, prior, **opts)
        # the isolated step replays the loop's own inputs and measurements (a new alpha each step)
        inputs = [
            FoilInput(a, v) for a, v in zip(np.concatenate([[0.0], run.alpha[:-1]]), run.ydot_v)
        ]
        zs = [model.measurement(run.truth[k][None], inputs[k])[0] + noise[k] for k in range(K)]
        state = {"k": 0}

        def step(iso=iso):
            k = state["k"] % K
            state["k"] += 1
            iso.update(zs[k], inputs[k])
            iso.estimate()
            iso.predict(FoilInput(run.alpha[k], run.ydot_v[k]), DT)

        alone = best_time(step, repeat=5, number=20)
        ratio = in_loop / alone
        rows.append(
            BenchRow(
                f"ms_per_step in the closed loop vs isolated ({name}, 5-sigma gate)",
                "isolated step",
                alone,
                "median estimator time in run_closed_loop",
                in_loop,
                note=f"in-loop / isolated = {ratio:.2f} (goal <= 1.5: "
                f"{'met' if ratio <= 1.5 else 'NOT met'}); loop overhead apart: "
                f"{overhead * 1e3:.2f} ms/step (truth, H at the truth, control)",
            )
        )
    return rows


def run(quick: bool) -> list[BenchRow]:
    flow, model, plant, prior = _setup()
    repeat = 3 if quick else 15
    load = f"; {_load()} on {os.cpu_count()} cores at the start"
    rows = _grid_rows(flow, model, prior, (30, 30, 15), repeat, goal_steps=3000, note_extra=load)
    base = rows[-1]
    rows += _grid_rows(flow, model, prior, (30, 30, 15), repeat, with_estimate=True)
    rows += _grid_rows(flow, model, prior, (30, 30, 15), repeat, forecast="moving", goal_steps=1000)
    rows += _grid_rows(flow, model, prior, (100, 100, 50), 2 if quick else 5, goal_steps=60)
    rows += _ukf_rows(model, prior, repeat)
    rows += _particle_rows(model, prior, repeat, base.baseline_s)
    rows += _forecast_rows(2 if quick else 5)
    rows += _loop_rows(model, plant, prior, flow)
    rows[-1] = BenchRow(**{**rows[-1].__dict__, "note": rows[-1].note + f"; {_load()} at the end"})
    return rows
