"""The Fig. 4.5 map as one fold curve g(s), s = a sqrt(K2) (workbench.periodic.fold_curve)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.periodic_references import fold_point, half_return
from workbench.params import ParameterError
from workbench.periodic.fold_curve import (
    MELNIKOV_SLOPE,
    FoldCurveOptions,
    boundary_from_fold_curve,
    fold_by_quarter_orbits,
    fold_curve,
    quarter_fold_function,
)
from workbench.periodic.global_bifurcation import pendulum_flow


def _z(fp_s: float, opts=None):
    """The converged quarter-orbit unknowns at s (scaled problem)."""
    fp = fold_curve([fp_s], opts)[fp_s]
    assert fp.success, fp.message
    return fp


def test_jacobian_and_parameter_derivative_match_finite_differences():
    """The variational-equation Jacobian J = dr/dz and dr/da against central differences
    of the residual (h = 1e-6, CVODES 1e-12) at a point off the fold (s = 0.7)."""
    fun = quarter_fold_function(1e-12, "bdf")
    z = np.array([math.log(0.07), 1.25, math.log(4.5), math.log(3.0)])
    p = np.array([0.7, 1.0])
    out = fun(z=z, p=p)
    J, da = np.asarray(out["J"]), np.asarray(out["dr_da"]).ravel()
    h = 1e-6
    J_fd = np.column_stack(
        [
            (
                np.asarray(fun(z=z + h * e, p=p)["r"]).ravel()
                - np.asarray(fun(z=z - h * e, p=p)["r"]).ravel()
            )
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    da_fd = (
        np.asarray(fun(z=z, p=p + [h, 0])["r"]).ravel()
        - np.asarray(fun(z=z, p=p - [h, 0])["r"]).ravel()
    ) / (2 * h)
    assert np.max(np.abs(J - J_fd)) < 1e-6 * max(1.0, np.max(np.abs(J)))
    assert np.max(np.abs(da - da_fd)) < 1e-6 * max(1.0, np.max(np.abs(da)))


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
        assert t_half == pytest.approx(r["t_half"], rel=1e-4)
    assert [r["K1_fold"] for r in rows] == pytest.approx(
        [0.5453457088, 0.9777808614, 1.7068733334], abs=1e-8
    )


def test_monodromy_of_the_fold_cycle_has_a_double_multiplier_one():
    """Independent invariant: the full cycle through (theta0, 0), integrated over 2 t* with
    its variational equation (FlowMap, CVODES 1e-12), closes and its monodromy has
    determinant 1 and trace 2 (trivial multiplier 1 and the fold's multiplier 1) at
    s = 0.1 and 0.5.  (Tolerances: the check orbit passes both saddles; it amplifies its own
    integration error ~1e4 at s = 1, where it closes only to 4e-6, so s <= 0.5 is used.)"""
    flow = pendulum_flow(1e-12)
    for s in (0.1, 0.5):
        fp = _z(s)
        x0 = np.array([fp.theta0, 0.0])
        out = flow.flow_sens(x0=x0, p=[s, fp.K1, 1.0], tau=2.0 * fp.t_half)
        xf, M = np.asarray(out["xf"]).ravel(), np.asarray(out["dxf_dx0"])
        assert np.max(np.abs(xf - x0)) < 1e-6
        assert np.linalg.det(M) == pytest.approx(1.0, abs=1e-7)
        assert np.trace(M) == pytest.approx(2.0, abs=1e-4)


def test_quarter_orbit_fold_equals_half_return_fold_newton():
    """Cross-method: the 3x3 half-return fold system (Eq. 4.12 and its variational equation
    written out in tests/periodic_references.py, second-order sensitivities, CasADi
    rootfinder) at (a, K2) = (0.1, 0.5), (0.5, 2) agrees with the quarter-orbit fold curve
    to 1e-9 in K1."""
    rows = boundary_from_fold_curve([0.1, 0.5], [0.5, 2.0])
    cell = {(r["a"], r["K2"]): r for r in rows}
    for key in ((0.1, 0.5), (0.5, 2.0)):
        r = cell[key]
        assert r["success"], r["message"]
        K1, _, t_half, residual = fold_point(
            key[0], key[1], r["theta0_fold"], r["K1_fold"] * (1 - 1e-7), r["t_half"]
        )
        assert residual < 1e-7
        assert K1 == pytest.approx(r["K1_fold"], abs=1e-9)
        # the half period is the soft unknown of the half-return system (ends by a saddle)
        assert t_half == pytest.approx(r["t_half"], rel=1e-6)


def test_scaling_invariant_is_exact_for_the_fold():
    """K1_fold(a, K2) = sqrt(K2) g(a sqrt(K2)): the fold solved directly at (a, K2) = (0.25, 2)
    (unscaled system) equals sqrt(2) times the scaled fold at s = 0.25 sqrt(2)."""
    s = 0.25 * math.sqrt(2.0)
    g = _z(s)
    q = math.sqrt(2.0)
    t_quarter = 0.5 * g.t_half / q
    z0 = [
        math.log(math.pi - g.theta0),
        g.K1 * q * (1 - 1e-3),
        math.log(t_quarter),
        math.log(t_quarter),
    ]
    direct, _, _ = fold_by_quarter_orbits(0.25, 2.0, z0)
    assert direct.success, direct.message
    assert direct.K1 == pytest.approx(q * g.K1, rel=1e-9)
    assert direct.theta0 == pytest.approx(g.theta0, abs=1e-8)
    assert direct.t_half == pytest.approx(g.t_half / q, rel=1e-8)


def test_small_s_limit_is_the_melnikov_slope():
    """g(s)/s -> 8/3 (the separatrix balance oint w^4 / oint w^2) as s -> 0: within 1e-3
    relative at s = 0.01 and 1e-3 (the fold stays ~5e-4 above the heteroclinic value)."""
    c = fold_curve([1e-3, 1e-2])
    for s, fp in c.items():
        assert fp.success, fp.message
        assert fp.K1 / s == pytest.approx(MELNIKOV_SLOPE, rel=1e-3)


def test_failed_fold_is_reported():
    fp, _, _ = fold_by_quarter_orbits(
        0.5, 1.0, [math.log(1.5), 0.05, 0.0, 0.0], FoldCurveOptions(max_iter=1)
    )
    # one iteration from a start far off the fold: reported as not converged, with the
    # (finite) residual of the last iterate and the reason, not returned as a fold
    assert not fp.success and fp.status == "max_iteration_reached"
    assert "residual" in fp.message and 1e-9 < fp.residual < math.inf
    bad, _, _ = fold_by_quarter_orbits(0.5, 1.0, [2.0, 1.0, 1.0, 1.0])
    assert not bad.success and "not admissible" in bad.message


def test_bad_fold_curve_options():
    with pytest.raises(ParameterError, match="newton_tol must be > 0"):
        FoldCurveOptions(newton_tol=0.0)
    with pytest.raises(ParameterError, match="h_min <= h_max"):
        FoldCurveOptions(h_min=5.0)
    with pytest.raises(ParameterError, match="multistep"):
        FoldCurveOptions(multistep="rk4")
    with pytest.raises(ParameterError, match="s_values"):
        fold_curve([-1.0])
    with pytest.raises(ParameterError, match="K2"):
        fold_by_quarter_orbits(0.5, 0.0, [math.log(0.08), 1.0, 1.5, 1.5])


def test_whole_fig_4_5_map_is_one_certified_curve():
    """3 a x 4 K2 (s from 0.07 to 2): every cell certified, cells sharing s = a sqrt(K2)
    (a = 0.5, K2 = 4 and a = 1, K2 = 1) scale exactly, and the cells equal the folds of
    the E4.8 map (1.4577022 at a = K2 = 1, 0.1317508 at a = 0.1, K2 = 0.5)."""
    rows = boundary_from_fold_curve([0.1, 0.5, 1.0], [0.5, 1.0, 2.0, 4.0])
    assert all(r["success"] for r in rows), [r["message"] for r in rows if not r["success"]]
    cell = {(r["a"], r["K2"]): r for r in rows}
    assert cell[(0.5, 4.0)]["K1_fold"] / 2.0 == pytest.approx(
        cell[(1.0, 1.0)]["K1_fold"], rel=1e-12
    )
    assert cell[(1.0, 1.0)]["K1_fold"] == pytest.approx(1.4577022, abs=1e-7)
    assert cell[(0.1, 0.5)]["K1_fold"] == pytest.approx(0.1317507891, abs=1e-8)
    assert cell[(1.0, 4.0)]["K1_fold"] == pytest.approx(4.0602762, abs=1e-6)
    # K1_max / sqrt(K2) increases with s along the curve (one function of s)
    g = sorted((r["s"], r["K1_fold"] / math.sqrt(r["K2"])) for r in rows)
    assert all(b[1] > a[1] for a, b in zip(g, g[1:]) if b[0] > a[0] * (1 + 1e-12))


def test_adams_and_bdf_give_the_same_fold():
    """The CVODES method is a cost choice, not an accuracy one: at s = 0.5 and 2 the fold
    gain from Adams (functional iteration) and BDF (Newton iteration) agree to 1e-9."""
    fa = fold_curve([0.5, 2.0], FoldCurveOptions(multistep="adams"))
    fb = fold_curve([0.5, 2.0], FoldCurveOptions(multistep="bdf", reltol=1e-12, newton_tol=1e-11))
    for s in (0.5, 2.0):
        assert fa[s].success and fb[s].success, (fa[s].message, fb[s].message)
        assert fa[s].K1 == pytest.approx(fb[s].K1, abs=1e-9)


@pytest.mark.slow
def test_large_s_far_beyond_the_figure():
    """s up to 10 (a = 5, K2 = 4): the continuation still certifies every point, and g is
    increasing and concave in s there (the fold creeps towards the saddle)."""
    S = [2.0, 4.0, 10.0]
    c = fold_curve(S)
    assert all(c[s].success for s in S), [c[s].message for s in S]
    g = [c[s].K1 for s in S]
    assert g[0] < g[1] < g[2]
    assert g[2] / 10.0 < g[1] / 4.0 < g[0] / 2.0
    assert all(math.pi - c[s].theta0 < 0.05 for s in S)
