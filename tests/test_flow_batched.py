"""The compiled batched measurement H (workbench.flow.batched) and its compiler
(workbench.numeric.batch_kernel), against CasADi's own evaluation of the same Function
and against the flow model's independent numpy path."""

import casadi as ca
import numpy as np
import pytest

from workbench.flow import FoilInStreet
from workbench.flow.batched import BatchedMeasurement
from workbench.numeric.batch_kernel import batch_kernel
from workbench.params import ParameterError


@pytest.fixture(scope="module")
def flow():
    return FoilInStreet()


@pytest.fixture(scope="module")
def batched(flow):
    return BatchedMeasurement(flow)


def _states(rng, n, y_range=(-0.25, 0.15), phi_range=(-np.pi, np.pi), g_range=(0.02, 0.1)):
    return np.column_stack(
        [rng.uniform(*phi_range, n), rng.uniform(*y_range, n), rng.uniform(*g_range, n)]
    )


def _row_relative(a, b):
    """Largest |a - b| relative to each state's largest |pressure difference|."""
    return float(np.max(np.abs(a - b) / np.abs(b).max(axis=1, keepdims=True)))


@pytest.mark.parametrize("y_range", [(-0.25, 0.15), (-3.0, 3.0), (-300.0, 300.0)])
def test_batched_h_equals_casadi_h_to_1e12_at_random_states(flow, batched, y_range):
    """Against CasADi's evaluation of the one Function (H mapped over the states): 1e-12 of
    each state's largest difference, in the §5.5.1 box and far outside it (a street 300 m
    away: the split hyperbolic functions neither overflow nor lose accuracy)."""
    rng = np.random.default_rng(3)
    H = flow.measurement_function()
    X = _states(rng, 400, y_range, (-20.0, 20.0), (-0.5, 0.5))
    for alpha in (-0.5, 0.0, 0.26):
        ref = np.asarray(H.map(len(X))(X.T, alpha), float).T
        got = batched(X, alpha)
        assert got.shape == ref.shape == (400, 3)
        assert _row_relative(got, ref) < 1e-12


def test_batched_h_equals_the_numpy_flow_path(flow, batched):
    """Against the flow model's independent numpy evaluation (its own formula order)."""
    rng = np.random.default_rng(4)
    X = _states(rng, 300)
    for alpha in (-0.2, 0.1):
        ref = flow.pressure_differences(X[:, 0], X[:, 1], X[:, 2], alpha)
        assert _row_relative(batched(X, alpha), ref) < 1e-11


def test_batched_h_on_a_grid_equals_the_flow_grid_path(flow, batched):
    phi, y_v, gamma = (
        np.linspace(-3.1, 3.0, 7),
        np.linspace(-0.24, 0.14, 5),
        np.linspace(0.02, 0.1, 4),
    )
    ref = flow.pressure_differences_on_grid(phi, y_v, gamma, 0.07)
    got = batched.on_grid(phi, y_v, gamma, 0.07)
    assert got.shape == ref.shape == (7, 5, 4, 3)
    assert _row_relative(got.reshape(-1, 3), ref.reshape(-1, 3)) < 1e-11


def test_heave_variant_equals_casadi(flow):
    H = flow.measurement_function(heave=True)
    hb = BatchedMeasurement(flow, heave=True)
    X = _states(np.random.default_rng(5), 50)
    ref = np.asarray(H.map(50)(X.T, 0.1, 0.03), float).T
    assert _row_relative(hb(X, 0.1, y_v_dot=0.03), ref) < 1e-12


def test_a_sensor_on_a_vortex_core_is_nan(flow, batched):
    """A street vortex placed exactly on a sensor makes its differences non-finite: NaN."""
    zeta, _, _ = flow.street_vortices(0.0, 0.0, 0.0)
    s = complex(
        flow._zeta_sensors[1]
    )  # circle-plane sensor; street frame = circle plane at alpha = 0
    x_v, y_v = s.real, s.imag  # primary vortex on sensor 1
    phi = 2 * np.pi * x_v / flow.spacing
    out = batched(np.array([[phi, y_v, 0.06], [0.3, -0.05, 0.06]]), 0.0)
    assert np.isnan(out[0]).any() and np.all(np.isfinite(out[1]))


def test_kernel_hoists_and_separates_the_transcendentals(batched):
    """The flow H evaluates 156 transcendental functions per state in CasADi; compiled, three
    per state remain (one sine and one cosine of the phase, one exponential of y_v)."""
    t = batched.kernel.transcendentals
    assert t["casadi"] == 156 and t["point"] == 3 and t["inner"] == 0


def test_kernel_of_a_generic_function_matches_casadi_with_every_level():
    """Shared/point/inner levels, an affine argument of each separable function, comparisons,
    and outputs at every level, against CasADi's evaluation."""
    a, x, g = ca.SX.sym("a"), ca.SX.sym("x", 2), ca.SX.sym("g")
    arg = 0.7 * a - 1.3 * x[0] + 2.0
    y = ca.vertcat(
        ca.sin(arg) * ca.cos(arg + 0.5 * x[1]),
        ca.tanh(a - x[1]) / ca.cosh(3 * x[1] + a),
        ca.exp(a + x[0]) - ca.sinh(x[0] - a),
        ca.if_else(x[0] > a, g * g, ca.fmin(g, x[1])),
        ca.atan2(x[1], g + 2.0) + ca.sqrt(a * a + 1.0),
        a * 3.0,
    )
    f = ca.Function("f", [a, x, g], [y], ["a", "x", "g"], ["y"])
    k = batch_kernel(f, {"a": "shared", "x": ("point", "point"), "g": "inner"})
    rng = np.random.default_rng(6)
    P, G = rng.normal(size=(20, 2)), rng.normal(size=(4, 1))
    out = k([0.4], P, G)
    assert out.shape == (20, 4, 6)
    for i in range(20):
        for j in range(4):
            ref = np.asarray(f(0.4, P[i], G[j, 0]), float).ravel()
            np.testing.assert_allclose(out[i, j], ref, rtol=1e-13, atol=1e-14)


def test_kernel_refuses_bad_levels_and_mx():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.sin(x)], ["x"], ["y"])
    with pytest.raises(ParameterError, match="missing 'x'"):
        batch_kernel(f, {})
    with pytest.raises(ParameterError, match="does not have"):
        batch_kernel(f, {"x": "point", "z": "shared"})
    with pytest.raises(ParameterError, match="entries must be in"):
        batch_kernel(f, {"x": "outer"})
    xm = ca.MX.sym("x")
    with pytest.raises(ParameterError, match="SX Function"):
        batch_kernel(ca.Function("g", [xm], [ca.sin(xm)], ["x"], ["y"]), {"x": "point"})
    with pytest.raises(ParameterError, match="N, 3"):
        BatchedMeasurement(FoilInStreet())(np.zeros((4, 2)), 0.0)
