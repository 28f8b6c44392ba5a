"""PAM benchmarks: analytic quadrature against Monte Carlo at a standard error of 1e-4.

Zebrafish P_CoA (reduced Eq. 3.11, 48x48 Gauss-Hermite) and the bluefish
E[T_c | capture, T_c <= t_max] (composite Gauss-Legendre), each timed side by
side with the vectorised Monte Carlo of the same model sized to reach a
standard error of 1e-4; the quadrature error is measured against a converged
reference quadrature (goal 1e-6).
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.harness import BenchRow, best_time
from problems.bluefish_pursuit import BluefishParams
from problems.zebrafish_escape import ZebrafishParams
from workbench.pam.bluefish import CaptureQuadrature, capture_statistics, monte_carlo_capture
from workbench.pam.zebrafish import ZebrafishQuadrature, monte_carlo_p_capture, p_capture_analytic

TARGET_SE = 1e-4


def run(quick: bool) -> list[BenchRow]:
    rows = []
    zm = ZebrafishParams().model()
    p = p_capture_analytic(zm)
    ref = p_capture_analytic(zm, ZebrafishQuadrature().refined(4))
    n_z = int(math.ceil(p * (1 - p) / TARGET_SE**2))
    n_z_run = n_z // 10 if quick else n_z
    rng = np.random.default_rng(0)
    t_mc = best_time(lambda: monte_carlo_p_capture(zm, n_z_run, rng), repeat=1)
    t_an = best_time(lambda: p_capture_analytic(zm), repeat=20, number=5)
    scale = n_z / n_z_run
    rows.append(
        BenchRow(
            "zebrafish P_CoA",
            "reduced Eq. 3.11 (graded GL x 48 GH)",
            t_an,
            f"Monte Carlo, SE 1e-4 (n={n_z:.2e})",
            t_mc * scale,
            goal=1000.0,
            note=f"|analytic - 4x refined rule| = {abs(p - ref):.1e} (goal 1e-6)"
            + ("; MC timed at n/10 and scaled (quick)" if quick else ""),
        )
    )

    bm = BluefishParams().model()
    st = capture_statistics(bm, 10.0)
    st_ref = capture_statistics(bm, 10.0, CaptureQuadrature().refined(4))
    pilot = monte_carlo_capture(bm, 10.0, 200_000, np.random.default_rng(1))
    n_b = int(math.ceil(pilot.expected_se**2 * 200_000 / TARGET_SE**2))
    n_b_run = n_b // (200 if quick else 50)  # MC time is linear in n; full n needs GBs
    t_mc_b = best_time(
        lambda: monte_carlo_capture(bm, 10.0, n_b_run, np.random.default_rng(2)), repeat=1
    )
    t_an_b = best_time(lambda: capture_statistics(bm, 10.0), repeat=10, number=3)
    rows.append(
        BenchRow(
            "bluefish E[T_c | capture, T_c <= 10 s]",
            "graded composite Gauss-Legendre (ln w, delta)",
            t_an_b,
            f"Monte Carlo, SE 1e-4 (n={n_b:.2e})",
            t_mc_b * n_b / n_b_run,
            goal=1000.0,
            note=f"rel. error vs 4x panels = "
            f"{abs(st.expected - st_ref.expected) / st_ref.expected:.1e} (goal 1e-6)"
            + f"; MC timed at n={n_b_run:.1e} and scaled linearly",
        )
    )
    return rows
