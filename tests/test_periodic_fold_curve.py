"""The Fig. 4.5 map as one fold curve g(s), s = a sqrt(K2) (workbench.periodic.fold_curve)."""
from __future__ import annotations

import math

import pytest

from workbench.params import ParameterError
from workbench.periodic.cycle_fold import half_return
from workbench.periodic.fold_curve import (FoldCurveOptions, boundary_from_fold_curve,
                                           fold_curve, fold_newton_damped)


def test_fold_curve_cells_are_folds_of_the_unscaled_equation():
    """Cells (0.5, 0.5), (0.5, 1), (0.5, 2) from the scaled curve: sqrt(K2) g(a sqrt(K2)) is a
    fold of the *unscaled* Eq. 4.12 (half-return displacement D = 0 and dD/dtheta0 = 0,
    evaluated by the independent event-located map), and equals the folds of the E4.8 map
    found by the half-return Broyden Newton (0.5453457, 0.9777809, 1.7068733)."""
    rows = boundary_from_fold_curve([0.5], [0.5, 1.0, 2.0])
    assert all(r["success"] for r in rows), [r["message"] for r in rows]
    assert all(r["residual"] < FoldCurveOptions().newton_tol for r in rows)
    for r in rows:
        D, D_th, _, t_half = half_return(r["a"], r["K1_fold"], r["K2"], r["theta0_fold"])
        # the event-located map runs at CVODES 1e-10, amplified ~1e3 by the saddle passage
        assert abs(D) < 1e-6 and abs(D_th) < 1e-3
        # t* = tau*/sqrt(K2); the event time near the saddle (omega' ~ K2 sin theta0) is soft
        assert t_half == pytest.approx(r["t_half"], rel=1e-4)
    assert [r["K1_fold"] for r in rows] == pytest.approx([0.5453457088, 0.9777808614,
                                                           1.7068733334], abs=1e-8)


def test_scaling_invariant_is_exact_for_the_fold():
    """K1_fold(a, K2) = sqrt(K2) g(a sqrt(K2)): the fold solved directly at (a, K2) = (0.25, 2)
    (unscaled system) equals sqrt(2) times the scaled fold at s = 0.25 sqrt(2)."""
    s = 0.25 * math.sqrt(2.0)
    g = fold_curve([s])[s]
    assert g.success, g.message
    q = math.sqrt(2.0)
    z0 = [math.log(math.pi - g.theta0), g.K1 * q * (1 - 1e-6), math.log(g.t_half / q)]
    direct = fold_newton_damped(0.25, z0, K2=2.0)
    assert direct.success, direct.message
    assert direct.K1 == pytest.approx(q * g.K1, rel=1e-9)
    assert direct.theta0 == pytest.approx(g.theta0, abs=1e-6)
    assert direct.t_half == pytest.approx(g.t_half / q, rel=1e-6)


def test_failed_fold_is_reported():
    fp = fold_newton_damped(0.5, [math.log(1.5), 0.05, 0.0], FoldCurveOptions(max_iter=3))
    assert not fp.success
    assert any(w in fp.message for w in ("residual", "not admissible", "half return"))


def test_bad_fold_curve_options():
    with pytest.raises(ParameterError, match="gain_margin must be > 0"):
        FoldCurveOptions(gain_margin=0.0)
    with pytest.raises(ParameterError, match="h_min <= h0 <= h_max"):
        FoldCurveOptions(h0=5.0)
    with pytest.raises(ParameterError, match="s_values"):
        fold_curve([-1.0])


def test_whole_fig_4_5_map_is_one_certified_curve():
    """3 a x 4 K2 (s from 0.07 to 2): every cell certified, cells sharing s = a sqrt(K2)
    (a = 0.5, K2 = 4 and a = 1, K2 = 1) scale exactly, and the a = 1 row equals the folds of
    the E4.8 map (1.4577022 at K2 = 1, next to theta = pi)."""
    rows = boundary_from_fold_curve([0.1, 0.5, 1.0], [0.5, 1.0, 2.0, 4.0])
    assert all(r["success"] for r in rows), [r["message"] for r in rows if not r["success"]]
    cell = {(r["a"], r["K2"]): r for r in rows}
    assert cell[(0.5, 4.0)]["K1_fold"] / 2.0 == pytest.approx(cell[(1.0, 1.0)]["K1_fold"],
                                                              rel=1e-12)
    assert cell[(1.0, 1.0)]["K1_fold"] == pytest.approx(1.4577022, abs=1e-7)
    assert cell[(0.1, 0.5)]["K1_fold"] == pytest.approx(0.1317507891, abs=1e-8)
    # K1_max / sqrt(K2) increases with s along the curve (one function of s)
    g = sorted((r["s"], r["K1_fold"] / math.sqrt(r["K2"])) for r in rows)
    assert all(b[1] > a[1] for a, b in zip(g, g[1:]) if b[0] > a[0] * (1 + 1e-12))


def test_adams_and_bdf_give_the_same_fold():
    """The CVODES method is a cost choice, not an accuracy one: at s = 0.5 the fold gain from
    Adams (functional iteration) and BDF (Newton iteration), both at 1e-11, agree to 1e-9."""
    s = 0.5
    fa = fold_curve([s], FoldCurveOptions(multistep="adams", adams_below_s=10.0))[s]
    fb = fold_curve([s], FoldCurveOptions(multistep="bdf", coarse_multistep="bdf",
                                          adams_below_s=0.01))[s]
    assert fa.success and fb.success, (fa.message, fb.message)
    assert fa.K1 == pytest.approx(fb.K1, abs=1e-9)
