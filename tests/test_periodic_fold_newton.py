"""The fold of cycles of Eq. 4.12 as one 3x3 Newton system (workbench.periodic.fold_newton)."""
from __future__ import annotations

import math

import pytest

from workbench.periodic.cycle_fold import fold_by_newton, half_return
from workbench.periodic.fold_newton import FoldOptions, fold_point


def _start(a, K2, theta0, K1):
    return half_return(a, K1, K2, theta0)[3]


def test_fold_point_certificate_and_agreement_with_half_return_newton():
    """a = 0.5, K2 = 0.5: the 3x3 system (half period unknown, exact Jacobians) and the
    Broyden Newton on the half-return map (event-located, differenced row) find the same
    fold; the rootfinder residual is the certificate."""
    th, k1 = math.pi - 0.08, 0.5453
    fp = fold_point(0.5, 0.5, th, k1, _start(0.5, 0.5, th, k1))
    assert fp.success, fp.message
    assert fp.residual < FoldOptions().newton_tol
    assert fp.iterations <= 8
    k1_b, th_b, _ = fold_by_newton(0.5, 0.5, math.pi - 0.08, 0.5453106 * (1 - 1e-4))
    assert fp.K1 == pytest.approx(k1_b, abs=1e-8)
    assert fp.theta0 == pytest.approx(th_b, abs=1e-4)   # the amplitude is ill-conditioned
    # at the fold the half-return displacement is stationary in the amplitude
    D, D_th, _, _ = half_return(0.5, fp.K1, 0.5, fp.theta0)
    assert abs(D) < 1e-7 and abs(D_th) < 1e-3


def test_fold_obeys_the_time_scaling_of_eq_4_12():
    """t -> t/sqrt(K2) maps Eq. 4.12 to one with a sqrt(K2), K1/sqrt(K2), 1: the fold gain
    satisfies K1(a, K2) = sqrt(K2) F(a sqrt(K2)). a = 0.5, K2 = 4 and a = 1, K2 = 1 share
    a sqrt(K2) = 1 (cells next to theta = pi, where the gap to the loop is < 1e-5)."""
    th = math.pi - 0.06
    f1 = fold_point(1.0, 1.0, th, 1.4577022, _start(1.0, 1.0, th, 1.4577022))
    f2 = fold_point(0.5, 4.0, th, 2.9154044, _start(0.5, 4.0, th, 2.9154044))
    assert f1.success and f2.success, (f1.message, f2.message)
    assert f2.K1 / 2.0 == pytest.approx(f1.K1, rel=1e-9)
    assert f2.theta0 == pytest.approx(f1.theta0, abs=1e-6)
    assert f2.t_half * 2.0 == pytest.approx(f1.t_half, rel=1e-6)


def test_failed_fold_newton_is_reported_not_returned():
    """A guess far from the fold (tiny amplitude, wrong period) must come back as a
    failure with the residual, never as a fold."""
    fp = fold_point(0.5, 0.5, 0.3, 0.05, 1.0, FoldOptions(max_iter=5))
    assert not fp.success
    assert "residual" in fp.message or "half return" in fp.message or "admissible" in fp.message


def test_bad_fold_options():
    with pytest.raises(ValueError, match="newton_tol must be > 0"):
        FoldOptions(newton_tol=0.0)
    with pytest.raises(ValueError, match=r"theta0_guess must be in \(0, pi\)"):
        fold_point(0.5, 0.5, 4.0, 0.5, 10.0)


def test_fold_is_computed_next_to_theta_pi_and_matches_simulation():
    """a = 1: the fold lies within k1_tol of the heteroclinic loop from K2 = 1 on (the old
    code used the loop value there). Now the fold is solved as the 3x3 system and agrees with
    the dissertation's simulation criterion (bisection to k1_tol = 1e-5)."""
    from workbench.periodic.cycle_fold import fold_boundary_by_continuation
    from workbench.periodic.global_bifurcation import BoundaryOptions, k1_max_by_simulation

    opts = BoundaryOptions(k1_tol=1e-5)
    rows = fold_boundary_by_continuation(1.0, [0.5, 1.0], opts)
    assert all(r["method"].startswith("fold Newton") for r in rows), rows
    assert rows[1]["method"] == "fold Newton (3x3 system, half period unknown)"
    sim = k1_max_by_simulation(1.0, 1.0, opts)
    assert rows[1]["K1_max"] == pytest.approx(sim, abs=1e-5)
    assert abs(rows[1]["K1_fold"] - rows[1]["K1_heteroclinic"]) < 2 * opts.k1_tol
