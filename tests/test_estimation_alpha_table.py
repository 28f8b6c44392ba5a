"""The angle-of-attack table of H(X, alpha) on a fixed grid (closed-loop hot path)."""

import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.estimation.alpha_table import (
    AlphaTable,
    QuadraticAxisExpansion,
    cubic_lagrange_weights,
)
from workbench.estimation.factory import PriorBox
from workbench.estimation.grid import GridBayesFilter, GridFilterOptions
from workbench.estimation.vortex_street import FoilInput, vortex_street_model
from workbench.params import ParameterError

R_P = 49.0
ALPHA_MAX = math.radians(15.0)
PRIOR = PriorBox(-0.25, 0.15, 0.02, 0.10)


@lru_cache(maxsize=1)
def _flow():
    from workbench.flow import FoilInStreet

    return FoilInStreet()


def _model(alpha_max=ALPHA_MAX):
    return vortex_street_model(
        _flow(),
        lambda v, a, dt: (v * dt, v),
        R_p=R_P,
        diffusion=(1e-4, 1e-6, 1e-9),
        alpha_max=alpha_max,
    )


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 1.0), st.lists(st.floats(-5, 5), min_size=4, max_size=4))
def test_cubic_weights_reproduce_cubics(t, c):
    # the 4-point stencil is exact for any cubic and its weights sum to one
    x = np.array([-1.0, 0.0, 1.0, 2.0])
    poly = np.polynomial.Polynomial(c)
    w = cubic_lagrange_weights(t)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert w @ poly(x) == pytest.approx(poly(t), abs=1e-9 * (1 + np.abs(c).sum()))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.floats(0.1, 2.0))
def test_quadratic_expansion_is_exact_for_quadratics(c, scale):
    g3 = scale * np.array([1.0, 1.7, 3.0])
    axis = np.linspace(scale, 3 * scale, 7)
    q = np.polynomial.Polynomial(c)
    values3 = np.broadcast_to(q(g3)[None, :, None], (2, 3, 4)).copy()
    out = QuadraticAxisExpansion(g3, axis, axis=1)(values3)
    assert out.shape == (2, 7, 4)
    np.testing.assert_allclose(out[0, :, 0], q(axis), atol=1e-9 * (1 + np.abs(c).sum()))


def test_table_matches_analytic_function_to_h4_bound():
    # f(a) = sin(3a): cubic-interpolation error <= h^4 max|f''''| * 9/16 / 24 ... measured below it
    f = lambda a: np.array([[np.sin(3 * a)], [np.cos(3 * a)]])
    tab = AlphaTable(f, 0.5, 21, 1e6, atol=1e-3, n_lead=1, evaluate_subset=lambda a, i: f(a)[i])
    a = np.linspace(-0.5, 0.5, 301)
    err = max(np.abs(tab(x) - f(x)).max() for x in a)
    bound = tab.h**4 * 81.0 / 24.0  # |f''''| <= 3^4; |prod (t - t_j)| <= 1 on the stencil
    assert err <= bound
    assert tab.flagged[0].size == 0


def test_table_refuses_too_much_memory_and_alpha_outside():
    f = lambda a: np.zeros((100, 100))
    with pytest.raises(ParameterError, match=r"n_alpha.*max_bytes"):
        AlphaTable(f, 0.3, 81, 1e5, atol=1.0, n_lead=1, evaluate_subset=lambda a, i: f(a)[i])
    tab = AlphaTable(f, 0.3, 9, 1e9, atol=1.0, n_lead=1, evaluate_subset=lambda a, i: f(a)[i])
    with pytest.raises(ParameterError, match=r"alpha = 0.4 is outside the tabulated range"):
        tab(0.4)


def test_vortex_street_table_matches_direct_evaluation():
    """Table + finer sub-table + direct fallback vs the flow's grid evaluation at random alpha.

    Tolerance 0.05 sqrt(R_p) = 0.35 Pa: the table accepts 0.01 sqrt(R_p) at the mid-points
    between angles (where the cubic's error peaks); random angles may exceed that a little.
    Measured: 0.033 Pa at 30 random angles (default n_alpha = 81).
    """
    model = _model()
    nodes = [a.nodes for a in PRIOR.axes((30, 30, 15))]
    table = model.measurement_table(nodes, 1e9)
    assert table.table.flagged_fraction < 0.05 and table.table.direct_fraction < 0.02
    rng = np.random.default_rng(3)
    for a in np.concatenate([rng.uniform(-ALPHA_MAX, ALPHA_MAX, 12), [-ALPHA_MAX, ALPHA_MAX, 0.0]]):
        u = FoilInput(float(a))
        h_tab, h_dir = table(u), model.measurement_grid(nodes, u)
        ok = np.isfinite(h_dir)
        assert np.array_equal(ok, np.isfinite(h_tab))
        assert np.max(np.abs(h_tab[ok] - h_dir[ok])) < 0.05 * math.sqrt(R_P)
    # the model caches its table per grid: a second filter on the same grid reuses it
    assert model.measurement_table(nodes, 1e9) is table


def test_filter_posterior_with_table_equals_direct():
    """A 40-step closed-loop-like run (new alpha every step): the tabulated filter's posterior
    equals the direct one (total-variation distance < 1e-3; log-likelihood differences are
    at most ~ 0.05 * |innovation| / sqrt(R_p) per node) and so do the MAP and mean."""
    model = _model()
    axes = PRIOR.axes((30, 30, 15))
    tab = GridBayesFilter(model, axes, GridFilterOptions(), gate_sigma=None)
    direct = GridBayesFilter(model, axes, GridFilterOptions(tabulate=False), gate_sigma=None)
    assert tab.h_table is not None and direct.h_table is None
    rng = np.random.default_rng(7)
    x = np.array([0.4, -0.07, 0.06])
    for k in range(40):
        u = FoilInput(float(ALPHA_MAX * np.sin(0.3 * k)), 0.0)
        z = model.measurement(x[None, :], u)[0] + math.sqrt(R_P) * rng.standard_normal(3)
        for f in (tab, direct):
            f.update(z, u)
            f.predict(u, 0.05)
        x = model.transition(x[None, :], u, 0.05)[0]
        x[0] = (x[0] + np.pi) % (2 * np.pi) - np.pi
        tv = 0.5 * np.abs(tab.posterior() - direct.posterior()).sum()
        assert tv < 1e-3, (k, tv)
    np.testing.assert_allclose(tab.estimate().mean, direct.estimate().mean, atol=1e-4)
    np.testing.assert_array_equal(tab.estimate().mode, direct.estimate().mode)


def test_moving_grid_does_not_tabulate():
    f = GridBayesFilter(_model(), PRIOR.axes((8, 8, 4)), GridFilterOptions(forecast="moving"))
    assert f.h_table is None


def test_model_measurement_is_the_flow_models_pressure_differences():
    """The model's ``measurement`` (the compiled batched H) and ``measurement_grid`` equal the
    flow model's numpy path at random states and angles (independent evaluation)."""
    model, flow = _model(), _flow()
    rng = np.random.default_rng(11)
    x = np.column_stack(
        [rng.uniform(-np.pi, np.pi, 7), rng.uniform(-0.25, 0.15, 7), rng.uniform(0.02, 0.1, 7)]
    )
    axes = [np.linspace(-3, 3, 5), np.linspace(-0.2, 0.1, 4), np.linspace(0.03, 0.09, 3)]
    for a in (-0.2, 0.0, 0.13):
        za = model.measurement(x, FoilInput(a))
        zb = flow.pressure_differences(x[:, 0], x[:, 1], x[:, 2], a)
        assert za.shape == (7, 3)
        np.testing.assert_allclose(za, zb, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(
            model.measurement_grid(axes, FoilInput(a)),
            flow.pressure_differences_on_grid(*axes, a),
            rtol=1e-10,
            atol=1e-10,
        )


def test_casadi_measurement_of_the_vortex_street_is_the_measurement():
    """The (Function, u -> p) pair offered to optimisation-based estimators gives the same
    pressure differences as ``measurement`` (the compiled batched H) at random states."""
    model = vortex_street_model(
        _flow(), lambda v, a, dt: (v * dt, v), R_p=R_P, diffusion=(1e-4, 1e-6, 1e-9)
    )
    H, params = model.casadi_measurement
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-0.25, 0.15), rng.uniform(0.02, 0.1)])
        u = FoilInput(float(rng.uniform(-0.2, 0.2)))
        np.testing.assert_allclose(
            np.asarray(H(x, params(u)), float).ravel(),
            model.measurement(x[None], u)[0],
            rtol=1e-9,
            atol=1e-9,
        )
