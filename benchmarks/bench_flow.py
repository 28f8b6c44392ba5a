"""Lateral-line measurement model on the grid filter's state grid (issue 4).

Pressure differences for four sensors on a 30 x 30 x 15 (phi, y_v, gamma)
grid at one angle of attack (the size of §5.5.1), three ways, in one run:

* ours: ``FoilInStreet.pressure_differences_on_grid`` -- coefficients of the
  quadratic in gamma once per (phi, y_v), then one batched matrix product;
* vectorised numpy without the gamma structure (every grid point evaluated);
* naive: the CasADi measurement Function called once per grid point.

Goal (issue 4): under 2 ms on one core for ours; the ratios are reported.
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import BenchRow, best_time
from workbench.flow import FoilInStreet

GRID = (30, 30, 15)  #: (m_phi, m_y_v, m_gamma), §5.5.1
ALPHA = 0.05  #: rad
N_PARTICLES = 5000  #: scattered states of the particle-filter row
PARTICLE_SEED = 7  #: their generator seed


def _axes(model: FoilInStreet):
    m_phi, m_y, m_g = GRID
    phi = np.linspace(-np.pi, np.pi, m_phi, endpoint=False)
    y_v = np.linspace(-1.5 * model.h, 0.5 * model.h, m_y)
    gamma = np.linspace(0.01, 0.12, m_g)
    return phi, y_v, gamma


def run(quick: bool) -> list[BenchRow]:
    model = FoilInStreet()
    phi, y_v, gamma = _axes(model)
    H = model.measurement_function()
    ours = model.pressure_differences_on_grid(phi, y_v, gamma, ALPHA)
    repeat = 5 if quick else 30
    t_ours = best_time(
        lambda: model.pressure_differences_on_grid(phi, y_v, gamma, ALPHA), repeat=repeat, number=5
    )

    full = np.broadcast_arrays(phi[:, None, None], y_v[None, :, None], gamma[None, None, :])

    def unstructured():  # the same formulas evaluated at every one of the 13 500 states
        return model.pressure_differences(*full, ALPHA)

    t_vec = best_time(unstructured, repeat=max(3, repeat // 5))
    dev_vec = float(np.max(np.abs(unstructured() - ours)))

    # naive per-point CasADi calls; in quick mode time a slice and scale by the point count
    points = [(p, y, g) for p in phi for y in y_v for g in gamma]
    sample = points[::10] if quick else points

    def naive():
        return [H(x=[p, y, g], alpha=ALPHA)["dp"] for p, y, g in sample]

    t_naive = best_time(naive, repeat=1 if quick else 3) * len(points) / len(sample)
    ref = np.array(
        [np.asarray(H(x=[p, y, g], alpha=ALPHA)["dp"]).ravel() for p, y, g in points[:200]]
    )
    dev_naive = float(np.max(np.abs(ref - ours.reshape(-1, ours.shape[-1])[:200])))
    # scattered states (particle filter / UKF sigma points): vectorised numpy vs per-point CasADi
    rng = np.random.default_rng(PARTICLE_SEED)
    n_part = 500 if quick else N_PARTICLES
    states = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n_part),
            rng.uniform(-1.5 * model.h, 0.5 * model.h, n_part),
            rng.uniform(0.01, 0.12, n_part),
        ]
    )
    t_part = best_time(
        lambda: model.pressure_differences(states[:, 0], states[:, 1], states[:, 2], ALPHA),
        repeat=repeat,
    )
    t_part_naive = (
        best_time(
            lambda: [H(x=x, alpha=ALPHA)["dp"] for x in states[:200]], repeat=1 if quick else 3
        )
        * n_part
        / 200
    )
    dev_part = float(
        np.max(
            np.abs(
                np.array([np.asarray(H(x=x, alpha=ALPHA)["dp"]).ravel() for x in states[:200]])
                - model.pressure_differences(
                    states[:200, 0], states[:200, 1], states[:200, 2], ALPHA
                )
            )
        )
    )

    note = (
        f"goal < 2 ms absolute: {'met' if t_ours < 2e-3 else 'NOT met'} "
        f"({t_ours * 1e3:.2f} ms); max |dp| difference {max(dev_vec, dev_naive):.1e} Pa"
    )
    return [
        BenchRow(
            "dp on 30x30x15 grid, 4 sensors",
            "quadratic-in-gamma grid",
            t_ours,
            "CasADi H per point",
            t_naive,
            goal=50.0,
            note=note,
        ),
        BenchRow(
            "dp on 30x30x15 grid, 4 sensors",
            "quadratic-in-gamma grid",
            t_ours,
            "vectorised, no gamma structure",
            t_vec,
            goal=3.0,
            note=f"max |dp| difference {dev_vec:.1e} Pa",
        ),
        BenchRow(
            f"dp at {n_part} scattered states",
            "vectorised numpy",
            t_part,
            "CasADi H per point",
            t_part_naive,
            goal=10.0,
            note=f"max |dp| difference {dev_part:.1e} Pa (particle filter / sigma points)",
        ),
    ]
