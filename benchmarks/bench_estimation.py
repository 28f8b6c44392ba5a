"""Estimator step costs (issue 5), measured side by side in one run.

* One full grid-filter step (likelihood + Bayes update + forecast shift +
  Gaussian blur) on 30 x 30 x 15 and on 100 x 100 x 50, ours
  (:class:`~workbench.estimation.GridBayesFilter`: one exponential per
  update, cached posterior, two-term shift stencil, separable blur) against
  a plain vectorised numpy step (general quadratic form with ``R^-1``,
  ``scipy.special.logsumexp``, ``scipy.ndimage.shift`` order 1, an n-D
  ``gaussian_filter``). The predicted measurements ``H(X)`` are evaluated
  once (fixed angle of attack, fixed grid), as in open loop.
* The same step with ``H(X)`` re-evaluated at a new angle of attack (the
  closed loop), ours through ``FoilInStreet.pressure_differences_on_grid``,
  the plain one through ``pressure_differences`` broadcast over the grid.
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


def _setup():
    from workbench.estimation.factory import PriorBox
    from workbench.estimation.vortex_street import FoilPlantAdapter, vortex_street_model
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    flow = FoilInStreet()
    plant = FoilPlantAdapter(FoilDynamicsParams(b=1.5))
    model = vortex_street_model(flow, plant.cross_stream_step, R_p=49.0, diffusion=(1e-4, 1e-6, 1e-9))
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


def _grid_rows(flow, model, prior, sizes, repeat, with_h: bool):
    from workbench.estimation.grid import GridBayesFilter
    from workbench.estimation.vortex_street import FoilInput

    f = GridBayesFilter(model, prior.axes(sizes), gate_sigma=None)
    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    f.update(z, u)
    f.predict(u, DT)
    nodes = [f.nodes(i) for i in range(3)]
    H = f.predicted_measurements(u).copy()
    Rinv = np.linalg.inv(model.R)
    cells = model.translation(u, DT) / f.spacing
    sigma = np.sqrt(model.diffusion * DT) / f.spacing
    state = {"lp": f.log_p.copy(), "k": 0}
    mesh = np.meshgrid(*nodes, indexing="ij")

    def ours():
        if with_h:
            state["k"] += 1
            uk = FoilInput(0.05 + 1e-4 * state["k"], 0.01)  # a new alpha: H re-evaluated
        else:
            uk = u
        f.update(z, uk)
        f.predict(uk, DT)

    def plain():
        if with_h:
            state["k"] += 1
            Hk = flow.pressure_differences(mesh[0], mesh[1], mesh[2], 0.05 + 1e-4 * state["k"])
        else:
            Hk = H
        state["lp"] = _plain_step(state["lp"], Hk, z, Rinv, cells, sigma)

    number = 5 if sizes[0] <= 30 else 1
    t_ours = best_time(ours, repeat=repeat, number=number)
    t_plain = best_time(plain, repeat=repeat, number=number)
    label = "x".join(map(str, sizes))
    goal_s = 1e-3 if sizes[0] <= 30 else 50e-3
    met = "met" if t_ours <= goal_s else "NOT met"
    what = "incl. H(X) at a new alpha" if with_h else "H(X) cached"
    return BenchRow(f"grid step {label} ({what})", "GridBayesFilter", t_ours, "plain numpy step",
                    t_plain, note=f"absolute goal <= {goal_s * 1e3:g} ms/step ({1 / goal_s:g} steps/s): "
                                  f"{met} ({1 / t_ours:.0f} steps/s)")


def run(quick: bool) -> list[BenchRow]:
    from workbench.estimation.factory import EstimatorSettings, make_estimator
    from workbench.estimation.vortex_street import FoilInput

    flow, model, prior = _setup()
    repeat = 3 if quick else 15
    rows = [_grid_rows(flow, model, prior, (30, 30, 15), repeat, False),
            _grid_rows(flow, model, prior, (30, 30, 15), repeat, True),
            _grid_rows(flow, model, prior, (100, 100, 50), 2 if quick else 5, False)]
    if not quick:
        rows.append(_grid_rows(flow, model, prior, (100, 100, 50), 3, True))
    base = rows[1]  # the plain grid step with H re-evaluated: what every filter must beat
    u = FoilInput(0.05, 0.01)
    z = model.measurement(np.array([[0.5, -0.08, 0.0605]]), u)[0]
    for name, n in (("ukf", 0), ("particle", 1000), ("particle-regularised", 3000)):
        est = make_estimator(name, model, prior, EstimatorSettings(n_particles=max(n, 2), gate_sigma=None),
                             np.random.default_rng(0))

        def step(est=est):
            est.update(z, u)
            est.predict(u, DT)

        t = best_time(step, repeat=repeat, number=3)
        label = name if n == 0 else f"{name} (N={n})"
        rows.append(BenchRow(f"{label} step (filterpy-based)", label, t, "plain numpy grid step 30x30x15",
                             base.baseline_s, note="same model, measurement and input"))
    return rows
