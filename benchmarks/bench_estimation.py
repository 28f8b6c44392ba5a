"""Estimator step costs (issue 5), measured side by side in one run.

* One full grid-filter step (likelihood + Bayes update + forecast shift +
  Gaussian blur) on 30 x 30 x 15 and on 100 x 100 x 50, ours
  (:class:`~workbench.estimation.GridBayesFilter`: one exponential per
  update, cached posterior, two-term shift stencil, separable blur) against
  a plain vectorised numpy step (general quadratic form with ``R^-1``,
  ``scipy.special.logsumexp``, ``scipy.ndimage.shift`` order 1, an n-D
  ``gaussian_filter``). The predicted measurements ``H(X)`` are evaluated
  once (fixed angle of attack, fixed grid), as in open loop.
* The same step at a new angle of attack every step (the closed loop): ours
  with ``H`` from the angle-of-attack table
  (:mod:`workbench.estimation.alpha_table`, built once, its build time a row
  of its own) and, for comparison, with ``H`` re-evaluated directly through
  ``FoilInStreet.pressure_differences_on_grid``; the plain step re-evaluates
  ``H`` through ``pressure_differences`` broadcast over the grid.
* UKF (filterpy) and particle-filter (1000, 3000) steps, against the plain
  grid step, so every estimator's cost is in one table.

Goals (issue 5): 30 x 30 x 15 at >= 1000 steps/s on one core (<= 1 ms) and
100 x 100 x 50 at >= 20 steps/s (<= 50 ms); absolute goals are in the notes.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.special import logsumexp

from benchmarks.harness import BenchRow, best_time

DT = 0.05
RUN_STEPS = 700  # one closed-loop run (§5.5.1)
ALPHA_MAX = np.radians(15.0)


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
    model = vortex_street_model(flow, plant.cross_stream_step, R_p=49.0, diffusion=(1e-4, 1e-6, 1e-9),
                                alpha_max=ALPHA_MAX)
    return flow, model, PriorBox(-0.25, 0.15, 0.02, 0.10)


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


def _grid_rows(flow, model, prior, sizes, repeat, with_h: bool, tabulate: bool = True):
    import time

    from workbench.estimation.grid import GridBayesFilter, GridFilterOptions
    from workbench.estimation.vortex_street import FoilInput

    t0 = time.perf_counter()
    f = GridBayesFilter(model, prior.axes(sizes), GridFilterOptions(tabulate=tabulate and with_h),
                        gate_sigma=None)
    t_build = time.perf_counter() - t0
    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    f.update(z, u)
    f.predict(u, DT)
    nodes = [f.nodes(i) for i in range(3)]
    H = f.predicted_measurements(u).copy()
    Rinv = np.linalg.inv(model.R)
    cells = model.translation(u, DT) / f.spacing
    sigma = np.sqrt(np.diag(model.process_cov(DT))) / f.spacing
    state = {"lp": f.log_p.copy(), "k": 0}
    mesh = np.meshgrid(*nodes, indexing="ij")

    def ours():
        if with_h:
            state["k"] += 1
            uk = FoilInput(_alpha(state["k"]), 0.01)  # a new alpha every step
        else:
            uk = u
        f.update(z, uk)
        f.predict(uk, DT)

    def plain():
        if with_h:
            state["k"] += 1
            Hk = flow.pressure_differences(mesh[0], mesh[1], mesh[2], _alpha(state["k"]))
        else:
            Hk = H
        state["lp"] = _plain_step(state["lp"], Hk, z, Rinv, cells, sigma)

    number = 5 if sizes[0] <= 30 else 1
    t_ours = best_time(ours, repeat=repeat, number=number)
    t_plain = best_time(plain, repeat=repeat, number=number)
    label = "x".join(map(str, sizes))
    goal_s = 1e-3 if sizes[0] <= 30 else 50e-3
    met = "met" if t_ours <= goal_s else "NOT met"
    what = ("new alpha each step, H from the alpha table" if with_h and tabulate else
            "new alpha each step, H re-evaluated directly" if with_h else "fixed alpha, H cached")
    note = f"absolute goal <= {goal_s * 1e3:g} ms/step ({1 / goal_s:g} steps/s): {met} ({1 / t_ours:.0f} steps/s)"
    rows = []
    if f.h_table is not None:
        tab = f.h_table.table
        rows.append(BenchRow(f"alpha table build {label} (once per grid)", "AlphaTable", t_build,
                             f"{RUN_STEPS} direct H evaluations (one closed-loop run)",
                             RUN_STEPS * _time_direct_h(flow, f, repeat),
                             note=f"n_alpha={tab.n_alpha}, {tab.nbytes / 1e6:.1f} MB incl. finer tables for "
                                  f"{100 * tab.flagged_fraction:.1f} % of (phi, y_v) nodes, "
                                  f"{100 * tab.direct_fraction:.2f} % evaluated directly each step; "
                                  "ratio > 1: the table pays for itself within one run"))
    rows.append(BenchRow(f"grid step {label} ({what})", "GridBayesFilter", t_ours, "plain numpy step",
                         t_plain, note=note))
    return rows


def _time_direct_h(flow, f, repeat):
    nodes = [f.nodes(i) for i in range(3)]
    return best_time(lambda: flow.pressure_differences_on_grid(*nodes, 0.1), repeat=repeat)


def run(quick: bool) -> list[BenchRow]:
    from workbench.estimation.factory import make_estimator
    from workbench.estimation.vortex_street import FoilInput

    flow, model, prior = _setup()
    repeat = 3 if quick else 15
    rows = _grid_rows(flow, model, prior, (30, 30, 15), repeat, False)
    rows += _grid_rows(flow, model, prior, (30, 30, 15), repeat, True)
    base = rows[-1]  # the plain grid step with H re-evaluated: what every filter must beat
    rows += _grid_rows(flow, model, prior, (30, 30, 15), repeat, True, tabulate=False)
    rows += _grid_rows(flow, model, prior, (100, 100, 50), 2 if quick else 5, False)
    rows += _grid_rows(flow, model, prior, (100, 100, 50), 2 if quick else 3, True)
    if not quick:
        rows += _grid_rows(flow, model, prior, (100, 100, 50), 3, True, tabulate=False)
    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    for name, n in (("ukf", 0), ("particle", 1000), ("particle-regularised", 3000)):
        est = make_estimator(name, model, prior, rng=np.random.default_rng(0), n_particles=max(n, 2))

        def step(est=est):
            est.update(z, u)
            est.predict(u, DT)

        t = best_time(step, repeat=repeat, number=3)
        label = name if n == 0 else f"{name} (N={n})"
        rows.append(BenchRow(f"{label} step (filterpy-based)", label, t, "plain numpy grid step 30x30x15",
                             base.baseline_s, note="same model, measurement and input"))
    return rows
