"""The Fig. 4.5 boundary K1_max(a, K2): one solver (the fold curve), two cross-checks."""

from __future__ import annotations

import math

import pytest

from tests.periodic_references import half_return
from workbench.params import ParameterError
from workbench.periodic import (
    K1_MAX_METHODS,
    BoundaryOptions,
    FoldCurveOptions,
    k1_max,
    k1_max_map,
    splitting_function,
)


def test_fold_curve_against_the_simulation_criterion_and_the_loop():
    """a = 1, K2 = 1 (the fold within k1_tol of the loop, next to theta = pi) and
    a = 0.5, K2 = 0.5 (E4.8: fold 0.5453457, simulation + bisection 0.5453465): the
    dissertation's criterion brackets the fold to k1_tol, the heteroclinic loop lies
    below it (a lower bound) by less than 5e-4 relative."""
    opts = BoundaryOptions(k1_tol=1e-5)
    # the event-located map's own error near the saddle: ~1e-5 at a = 1 (fold 0.06 rad short
    # of theta = pi), ~1e-8 at a = 0.5 (CVODES 1e-10 amplified by the passage)
    for a, K2, fold, d_tol in ((1.0, 1.0, 1.4577022, 1e-4), (0.5, 0.5, 0.5453457, 1e-6)):
        t_tol = 100 * d_tol  # the half period is the soft unknown next to the saddle
        r = k1_max(a, K2)
        assert r.success and r.method == "fold_curve", r.message
        assert r.K1_max == pytest.approx(fold, abs=1e-7)
        assert r.residual < FoldCurveOptions().newton_tol and r.iterations >= 1
        sim = k1_max(a, K2, method="simulation", options=opts)
        assert sim.success and sim.k1_tol == 1e-5
        assert sim.K1_max == pytest.approx(r.K1_max, abs=1e-5)
        het = k1_max(a, K2, method="heteroclinic", options=opts)
        assert het.success and "lower bound" in het.message
        assert het.K1_max < r.K1_max + 2 * opts.k1_tol
        assert (r.K1_max - het.K1_max) / r.K1_max < 5e-4
        # the independent event-located half-return map: the fold cycle closes (D = 0)
        D, D_th, _, t_half = half_return(a, r.K1_max, K2, r.theta0)
        assert abs(D) < d_tol and t_half == pytest.approx(r.t_half, rel=t_tol)


def test_map_is_the_cells_and_one_result_type():
    cells = k1_max_map([0.5, 1.0], [1.0, 4.0])
    assert [(c.a, c.K2) for c in cells] == [(0.5, 1.0), (0.5, 4.0), (1.0, 1.0), (1.0, 4.0)]
    assert all(c.success for c in cells)
    # cells sharing s = a sqrt(K2) scale exactly: K1_max(0.5, 4) = 2 K1_max(1, 1)
    assert cells[1].K1_max == pytest.approx(2.0 * cells[2].K1_max, rel=1e-12)
    one = k1_max(0.5, 1.0)
    assert one.K1_max == cells[0].K1_max
    d = one.to_dict()
    assert {"success", "status", "message", "a", "K2", "K1_max", "method", "theta0"} <= set(d)


def test_a_failed_point_is_reported_not_replaced():
    """The fold curve with a one-iteration Newton cannot even seed: the cell comes back as
    failed (nan, the reason), not as another method's value."""
    r = k1_max(0.5, 1.0, options=FoldCurveOptions(max_iter=1, seed_retries=0))
    assert not r.success and r.status == "failed"
    assert math.isnan(r.K1_max) and "no seed" in r.message


def test_bad_method_and_options():
    assert K1_MAX_METHODS[0] == "fold_curve"
    with pytest.raises(ParameterError, match="method must be one of"):
        k1_max(0.5, 1.0, method="bisection")
    with pytest.raises(ParameterError, match="takes FoldCurveOptions"):
        k1_max(0.5, 1.0, options=BoundaryOptions())
    with pytest.raises(ParameterError, match="takes BoundaryOptions"):
        k1_max(0.5, 1.0, method="simulation", options=FoldCurveOptions())
    with pytest.raises(ParameterError, match="K2_values must be > 0"):
        k1_max(0.5, -1.0)


def test_heteroclinic_crossing_settings_are_named_checked_and_used():
    """The manifold's event refinement takes its tolerance and step count from
    BoundaryOptions (no literals): one step leaves the passage over theta = pi unrefined
    (omega off by ~1e-2 at a = 0.5, K1 = K2 = 1), a looser tolerance stays within it."""
    ref = splitting_function(0.5, 1.0, 1.0)
    assert ref > 0  # passes over the saddle: spinning
    one_step = splitting_function(0.5, 1.0, 1.0, BoundaryOptions(crossing_max_iter=1))
    assert abs(one_step - ref) > 1e-3
    loose = splitting_function(0.5, 1.0, 1.0, BoundaryOptions(crossing_tol=1e-6))
    assert abs(loose - ref) < 1e-5
    with pytest.raises(ParameterError, match="crossing_tol must be > 0"):
        BoundaryOptions(crossing_tol=0.0)
    with pytest.raises(ParameterError, match="crossing_max_iter must be an integer"):
        BoundaryOptions(crossing_max_iter=2.5)
    with pytest.raises(ParameterError, match="manifold_restarts must be >= 1"):
        BoundaryOptions(manifold_restarts=0)
