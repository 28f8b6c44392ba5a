"""Continuation of periodic orbits and the global bifurcation of Eq. 4.12."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.periodic_references import half_return
from tests.test_periodic_shooting import _hopf_normal_form
from workbench.params import ParameterError
from workbench.periodic.boundary import fold_boundary_by_continuation, k1_max
from workbench.periodic.continuation import ContinuationOptions, continue_periodic_orbit
from workbench.periodic.global_bifurcation import (
    a_star,
    boundary_by_continuation,
    eq_4_15_flow,
    k1_max_by_connection,
    pendulum_flow,
    spins_from_origin,
    splitting_function,
)
from workbench.periodic.shooting import ShootingOptions, limit_cycle_by_shooting


def test_natural_and_arclength_continuation_follow_closed_form_branch():
    """Hopf normal form: r = sqrt(mu), multiplier exp(-4 pi mu) along the branch."""
    flow = _hopf_normal_form()
    start = limit_cycle_by_shooting(flow, [0.2], [0.45, 0.0], 6.3, ShootingOptions(n_segments=2))
    for method in ("natural", "pseudo-arclength"):
        br = continue_periodic_orbit(
            flow,
            [0.2],
            0,
            start,
            ContinuationOptions(method=method, h0=0.05, h_max=0.1, lam_max=0.6, n_segments=2),
        )
        assert br.status == "lam_bound"
        assert len(br.points) >= 5
        for pt in br.points:
            assert pt.residual_norm < 1e-10
            assert pt.trivial_error < 1e-8
            assert np.hypot(*pt.x0) == pytest.approx(math.sqrt(pt.lam), abs=1e-8)
            assert abs(pt.multipliers[1]) == pytest.approx(
                math.exp(-4 * math.pi * pt.lam), rel=1e-5
            )


def test_hopf_of_eq_4_15_at_a_zero():
    """Eq. 4.15: the nontrivial multiplier crosses the unit circle at a = 0
    (stable for a > 0, unstable for a < 0); the cycle keeps a finite amplitude
    (a degenerate Hopf point, see errata)."""
    flow = eq_4_15_flow()
    p = np.array([0.55, 1.0])
    warm = flow.trajectory(np.array([0.5, 0.0]), p, 100.0, 1000)
    start = limit_cycle_by_shooting(flow, p, warm[-1], 2 * math.pi, ShootingOptions(n_segments=2))
    br = continue_periodic_orbit(
        flow,
        p,
        0,
        start,
        ContinuationOptions(method="natural", h0=-0.1, h_max=0.1, lam_min=-0.2, n_segments=2),
    )
    lam = br.lam
    mod = np.array([abs(pt.multipliers[1]) for pt in br.points])
    assert np.all(mod[lam > 0.01] < 1) and np.all(mod[lam < -0.01] > 1)
    i = np.nonzero(np.diff(np.sign(np.log(mod))))[0][0]
    a0 = lam[i] - np.log(mod[i]) * (lam[i + 1] - lam[i]) / (np.log(mod[i + 1]) - np.log(mod[i]))
    assert abs(a0) < 5e-3
    amp = np.array([abs(pt.x0).max() for pt in br.points])
    assert np.all(amp > 0.9)  # no shrinking to zero amplitude


def test_splitting_function_sign_matches_simulation():
    for K1, spins in [(0.5, False), (0.9, False), (1.0, True), (2.0, True)]:
        assert (splitting_function(0.5, K1, 1.0) > 0) == spins
        assert spins_from_origin(0.5, K1, 1.0) == spins


def test_half_return_derivatives_match_finite_differences():
    a, K1, K2, th = 0.5, 0.4, 0.5, 2.0
    D, D_th, D_k, _ = half_return(a, K1, K2, th)
    h = 1e-6
    fd_th = (half_return(a, K1, K2, th + h)[0] - half_return(a, K1, K2, th - h)[0]) / (2 * h)
    fd_k = (half_return(a, K1 + h, K2, th)[0] - half_return(a, K1 - h, K2, th)[0]) / (2 * h)
    assert D_th == pytest.approx(fd_th, rel=1e-5, abs=1e-7)
    assert D_k == pytest.approx(fd_k, rel=1e-5, abs=1e-7)


def test_arclength_branch_passes_fold_to_heteroclinic():
    """K1 continuation (a = 0.5, K2 = 0.5): the stable branch turns at the fold
    (multiplier through 1), the unstable branch's period grows towards the loop."""
    flow = pendulum_flow()
    p = np.array([0.5, 0.3, 0.5])
    warm = flow.trajectory(np.array([0.5, 0.0]), p, 200.0, 2000)
    start = limit_cycle_by_shooting(flow, p, warm[-1], 8.9, ShootingOptions(n_segments=4))
    br = continue_periodic_orbit(
        flow,
        p,
        1,
        start,
        ContinuationOptions(h0=0.05, h_max=1.0, n_segments=6, tol=1e-9, period_max=32.0),
    )
    assert br.status == "period_bound" and br.success
    assert br.max_residual < 1e-9
    assert br.lam.max() == pytest.approx(0.5453457, abs=3e-6)
    stable = np.array([pt.stable for pt in br.points])
    k = int(np.argmax(br.lam))
    assert stable[:k].all() and not stable[k + 2 :].any()
    assert br.lam[-1] < br.lam.max()  # the branch turned back
    # the fold located on the branch equals the fold curve (an independent formulation)
    (fold,) = [b for b in br.bifurcations if b.kind == "fold"]
    assert fold.success
    assert fold.lam == pytest.approx(k1_max(0.5, 0.5).K1_max, abs=1e-8)
    assert fold.multiplier.real == pytest.approx(1.0, abs=1e-4)


def test_connection_continuation_along_K2_matches_pointwise():
    K2s = [0.5, 1.0, 2.0]
    cont = boundary_by_continuation(0.5, K2s)
    for K2, k in zip(K2s, cont):
        assert k == pytest.approx(k1_max_by_connection(0.5, K2), abs=2e-5)
    assert np.all(np.diff(cont) > 0)


def test_a_star_exceeds_two_sqrt_K2():
    ast = a_star(1.0)
    assert 2.0 < ast < 2.2
    assert (
        splitting_function(ast * 0.98, ast * 0.98, 1.0)
        < 0
        < splitting_function(ast * 1.02, ast * 1.02, 1.0)
    )


def test_bad_input():
    with pytest.raises(ParameterError, match="a must be > 0"):
        splitting_function(-0.1, 1.0, 1.0)
    with pytest.raises(ParameterError, match="K2 must be > 0"):
        spins_from_origin(0.5, 1.0, 0.0)
    with pytest.raises(ParameterError, match="method must be one of"):
        ContinuationOptions(method="shooting")


def test_fold_rows_along_K2_keep_their_keys():
    """fold_boundary_by_continuation (kept for callers) is the fold curve, with the loop
    alongside: the fold lies above the loop by the E4.8 gap."""
    rows = fold_boundary_by_continuation(0.1, [0.5, 1.0])
    assert all(r["method"].startswith("fold curve") for r in rows)
    assert rows[1]["K1_max"] == pytest.approx(0.2604119, abs=1e-7)
    for r in rows:
        assert set(r) == {"K1_max", "K1_fold", "theta0_fold", "K1_heteroclinic", "method"}
        assert 0 < (r["K1_fold"] - r["K1_heteroclinic"]) / r["K1_fold"] < 1e-3


def _melnikov_amplitude(K2: float = 1.0) -> float:
    """Amplitude of the pendulum orbit with zero net work of a (omega - omega^3):
    integral of (omega - omega^3) d theta over the orbit = 0 (independent derivation)."""
    from scipy.integrate import quad
    from scipy.optimize import brentq

    def work(th0):
        w = lambda th: math.sqrt(max(2 * K2 * (math.cos(th) - math.cos(th0)), 0.0))
        return quad(lambda th: w(th) - w(th) ** 3, -th0, th0)[0]

    return brentq(work, 0.5, 3.0)


def test_degenerate_hopf_amplitude_and_time_reversal():
    """Eq. 4.15 near a = 0: the cycle tends to the Melnikov orbit (amplitude 1.243 rad,
    not 0), and a -> -a is time reversal, so the multipliers are reciprocal."""
    flow = eq_4_15_flow()
    amp_theory = _melnikov_amplitude()
    mods = {}
    for a in (0.01, -0.01):
        p = np.array([a, 1.0])
        res = limit_cycle_by_shooting(
            flow, p, np.array([1.2, 0.0]), 7.0, ShootingOptions(n_segments=2)
        )
        assert res.success
        orbit = flow.trajectory(res.x0, p, res.period, 2000)
        assert np.abs(orbit[:, 0]).max() == pytest.approx(amp_theory, abs=1e-4)
        mods[a] = abs(res.floquet.nontrivial[0])
    assert mods[0.01] * mods[-0.01] == pytest.approx(1.0, abs=1e-6)
