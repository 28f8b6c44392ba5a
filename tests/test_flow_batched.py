"""The compiled batched measurement H (workbench.flow.batched) and its compiler
(workbench.numeric.batch_kernel), against CasADi's own evaluation of the same Function
and against the flow model's independent numpy path."""

import inspect
import sys

import casadi as ca
import numpy as np
import pytest

from workbench.flow import FoilInStreet
from workbench.flow.batched import BatchedMeasurement
from workbench.numeric.batch_kernel import batch_kernel
from workbench.numeric.tensor_kernel import tensor_kernel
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


# -- the tensor-grid kernel (BatchedMeasurement.on_grid, numeric.batch_kernel.tensor_kernel) ----


def _moved_axes(rng, far=False):
    """Axes of a moved grid: a shifted, wrapped phase axis (so not sorted) and shifted y_v and
    gamma axes; ``far``: a street tens of metres away."""
    phi = (np.linspace(-np.pi, np.pi, 30, endpoint=False) + rng.uniform(-9, 9) + np.pi) % (
        2 * np.pi
    ) - np.pi
    y0 = rng.uniform(-40, 40) if far else rng.uniform(-0.3, 0.1)
    y_v = y0 + np.linspace(0.0, 0.4, 17) + rng.uniform(-1e-3, 1e-3, 17)  # irregular spacing
    gamma = rng.uniform(0.0, 0.06) + np.linspace(0.01, 0.09, 11)
    return phi, y_v, gamma


@pytest.mark.parametrize("far", [False, True])
def test_on_grid_equals_casadi_h_on_random_moved_grids(flow, batched, far):
    """The tensor kernel against CasADi's evaluation of the one Function at every node of a
    moved grid: 1e-12 of each node's largest difference (the contract of the point kernel)."""
    rng = np.random.default_rng(7 + far)
    H = flow.measurement_function()
    for alpha in (-0.3, 0.0, 0.17):
        axes = _moved_axes(rng, far)
        X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        ref = np.asarray(H.map(len(X))(X.T, alpha), float).T
        got = batched.on_grid(*axes, alpha)
        assert got.shape == (30, 17, 11, 3)
        assert _row_relative(got.reshape(-1, 3), ref) < 1e-12


def test_on_grid_equals_the_point_kernel(flow, batched):
    """Tensor kernel (terms per axis, H expanded in gamma) and point kernel (terms per state)
    evaluate one formula in two orders: equal to rounding."""
    rng = np.random.default_rng(8)
    axes = _moved_axes(rng)
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    got = batched.on_grid(*axes, 0.05).reshape(-1, 3)
    assert _row_relative(got, batched(X, 0.05)) < 1e-13


def test_on_grid_writes_into_out_and_refuses_a_wrong_buffer(batched):
    axes = _moved_axes(np.random.default_rng(9))
    out = np.full((30, 17, 11, 3), -1.0)
    res = batched.on_grid(*axes, 0.1, out=out)
    assert res is out
    np.testing.assert_array_equal(out, batched.on_grid(*axes, 0.1))
    for bad in (np.empty((30, 17, 11, 2)), np.empty((30, 17, 11, 3), np.float32)):
        with pytest.raises(ParameterError, match="out must be a C-contiguous float64"):
            batched.on_grid(*axes, 0.1, out=bad)
    with pytest.raises(ParameterError, match="out must be"):
        batched.on_grid(*axes, 0.1, out=np.empty((3, 11, 17, 30)).T)


def test_on_grid_heave_variant_equals_casadi(flow):
    hb = BatchedMeasurement(flow, heave=True)
    H = flow.measurement_function(heave=True)
    axes = _moved_axes(np.random.default_rng(10))
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    ref = np.asarray(H.map(len(X))(X.T, 0.1, -0.04), float).T
    assert _row_relative(hb.on_grid(*axes, 0.1, y_v_dot=-0.04).reshape(-1, 3), ref) < 1e-12


def test_on_grid_is_nan_exactly_where_a_sensor_sits_on_a_vortex_core(flow, batched):
    """Nodes whose street puts a vortex on a sensor are NaN (in every gamma, where the point
    kernel says so too); every other node is finite."""
    zeta = complex(flow._zeta_sensors[1])  # circle-plane sensor = street frame at alpha = 0
    phi_core = 2 * np.pi * zeta.real / flow.spacing
    phi = np.array([phi_core - 0.4, phi_core, phi_core + 0.3])
    y_v = np.array([zeta.imag - 0.05, zeta.imag, zeta.imag + 0.02])
    gamma = np.array([0.03, 0.06])
    got = batched.on_grid(phi, y_v, gamma, 0.0)
    bad = np.isnan(got).any(axis=-1)
    assert bad[1, 1].all() and np.count_nonzero(bad) == 2  # the core node, both gammas
    assert np.all(np.isfinite(got[~bad]))
    X = np.stack(np.meshgrid(phi, y_v, gamma, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_array_equal(np.isnan(batched(X, 0.0)), np.isnan(got.reshape(-1, 3)))


def test_on_grid_refuses_bad_axes_and_angles(batched):
    phi, y_v, gamma = _moved_axes(np.random.default_rng(11))
    with pytest.raises(ParameterError, match="y_v must be a 1-D grid axis"):
        batched.on_grid(phi, y_v[:, None], gamma, 0.1)
    with pytest.raises(ParameterError, match=r"gamma must be a 1-D grid axis \(got shape \(\)\)"):
        batched.on_grid(phi, y_v, 0.06, 0.1)
    # a strided (non-contiguous) axis is a valid axis
    np.testing.assert_array_equal(
        batched.on_grid(phi[::2], y_v, gamma, 0.1),
        batched.on_grid(phi[::2].copy(), y_v, gamma, 0.1),
    )
    for bad in (np.nan, np.inf, "x"):
        with pytest.raises(ParameterError, match="alpha"):
            batched.on_grid(phi, y_v, gamma, bad)
        with pytest.raises(ParameterError, match="alpha"):
            batched(np.zeros((2, 3)), bad)
    # a numpy scalar angle is a valid angle
    np.testing.assert_array_equal(
        batched.on_grid(phi, y_v, gamma, np.float64(0.1)), batched.on_grid(phi, y_v, gamma, 0.1)
    )


def test_tensor_kernel_hoists_per_axis_and_expands_gamma(batched):
    """H's three transcendental functions per state become two per phi node and one per y_v
    node; being quadratic in gamma, each output is 2 products and 2 sums per node (Horner)."""
    k = batched.grid_kernel
    assert k.transcendentals == {(): 38, (0,): 2, (1,): 1, "casadi": 156}
    assert k.polynomial_degree == 2 and k.operations[(0, 1, 2)] == 3 * 4
    assert (0, 2) not in k.operations and (1, 2) not in k.operations
    assert k.operation_count((30, 30, 15)) == sum(
        n * int(np.prod([(30, 30, 15)[a] for a in key])) for key, n in k.operations.items()
    )


def _generic_function():
    """Shared, three axes; per-axis and mixed separable arguments, a cubic in the last axis."""
    a, x, y, t = (ca.SX.sym(n) for n in ("a", "x", "y", "t"))
    out = ca.vertcat(
        ca.sin(a + 2.0 * x) * ca.cos(y - a) / 3.0,  # per-axis separation, division by constant
        ca.exp(x - y + a) + ca.tanh(0.5 * y - a),  # an argument mixing two axes
        (x * y + ca.sin(y)) * t**3 - t / (1.0 + x * x) + ca.exp(a),  # cubic in t
        1.0 / (x - y),  # infinite where x = y
        a * 2.0,  # a shared output
    )
    return ca.Function("f", [a, ca.vertcat(x, y, t)], [out], ["a", "xyt"], ["out"])


@pytest.mark.parametrize("expand", [True, False])
def test_tensor_kernel_of_a_generic_function_matches_casadi(expand):
    f = _generic_function()
    k = tensor_kernel(f, {"a": "shared", "xyt": "axis"}, expand_polynomial=expand)
    rng = np.random.default_rng(12)
    axes = [rng.normal(size=5), rng.normal(size=4) + 3.0, rng.normal(size=6)]
    got = k([0.4], axes)
    assert got.shape == (5, 4, 6, 5)
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    ref = np.asarray(f.map(len(X))(0.4, X.T), float).T.reshape(got.shape)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    # expanded, t enters only the Horner nest; direct, t**3 is computed on the t axis
    assert k.polynomial_degree == (3 if expand else None)
    assert ((2,) in k.operations) is not expand


def test_tensor_kernel_expansion_falls_back_when_not_a_low_polynomial():
    """sin(t), t/x... fine, but x/t or a degree above MAX_POLYNOMIAL_DEGREE in an output: no
    expansion (the direct formula on the grid), still exact; a quartic is expanded."""
    x, t = ca.SX.sym("x"), ca.SX.sym("t")
    t4 = t * t * (t * t)
    cases = [(x * ca.sin(t), None), (x * t4 * t + t, None), (x / t, None), (x * t4 + t / x, 4)]
    u, v = np.array([0.5, -1.5, 2.0]), np.array([0.3, 1.1, -0.7])
    X = np.stack(np.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2)
    for expr, degree in cases:
        f = ca.Function("g", [ca.vertcat(x, t)], [expr], ["xt"], ["y"])
        k = tensor_kernel(f, {"xt": "axis"})
        ref = np.asarray(f.map(len(X))(X.T), float).reshape(3, 3)
        np.testing.assert_allclose(k((), [u, v])[..., 0], ref, rtol=1e-14)
        assert k.polynomial_degree == degree


def test_tensor_kernel_nonfinite_to_nan():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("h", [x, y], [1.0 / (x - y), 0.0 * x + 1.0], ["x", "y"], ["r", "one"])
    u = np.array([0.0, 1.0, 2.0])
    keep = tensor_kernel(f, {"x": "axis", "y": "axis"})(axes=[u, u])
    nan = tensor_kernel(f, {"x": "axis", "y": "axis"}, nonfinite_to_nan=True)(axes=[u, u])
    diag = np.eye(3, dtype=bool)
    assert np.all(np.isinf(keep[..., 0][diag])) and np.all(np.isnan(nan[..., 0][diag]))
    np.testing.assert_array_equal(keep[..., 0][~diag], nan[..., 0][~diag])
    np.testing.assert_array_equal(nan[..., 1], 1.0)


def test_tensor_kernel_refuses_bad_levels_and_inputs():
    f = _generic_function()
    with pytest.raises(ParameterError, match=r"entries must be in \['shared', 'axis'\]"):
        tensor_kernel(f, {"a": "shared", "xyt": "point"})
    with pytest.raises(ParameterError, match="at least one 'axis'"):
        tensor_kernel(f, {"a": "shared", "xyt": "shared"})
    k = tensor_kernel(f, {"a": "shared", "xyt": "axis"})
    u = np.linspace(0.0, 1.0, 3)
    with pytest.raises(ParameterError, match="shared must have 1 components"):
        k([0.1, 0.2], [u, u, u])
    with pytest.raises(ParameterError, match="axes must be 3 1-D arrays"):
        k([0.1], [u, u])
    with pytest.raises(ParameterError, match=r"axes\[1\] must be a 1-D array"):
        k([0.1], [u, u[:, None], u])
    with pytest.raises(ParameterError, match=r"axes\[2\] must be a 1-D array"):
        k([0.1], [u, u, 0.5])


def test_tensor_kernel_blocks_long_axes_and_any_axis_subset():
    """Four axes of lengths around TABLE_BLOCK (one node, a partial block, several blocks) and
    terms on every kind of axis subset (0-2, 1-3, 0-1-3 ...: tables read at outer depths and
    in the blocked inner loop), against CasADi at every node."""
    from workbench.numeric.tensor_kernel import TABLE_BLOCK

    a = ca.SX.sym("a")
    x = ca.SX.sym("x", 4)
    out = ca.vertcat(
        ca.sin(x[0] + a) * ca.cos(x[2]) + ca.exp(0.1 * x[1]) * x[3],
        ca.tanh(x[0] * x[2] - a) / (2.0 + ca.cos(x[1] - x[3])),
        x[0] * x[1] * x[3] + ca.sqrt(1.0 + x[2] * x[2]) * x[3] ** 2,
    )
    f = ca.Function("f4", [a, x], [out], ["a", "x"], ["y"])
    k = tensor_kernel(f, {"a": "shared", "x": "axis"})
    assert {(0, 2), (1, 3)} <= set(k.operations)
    rng = np.random.default_rng(13)
    sizes = (1, TABLE_BLOCK + 5, 2 * TABLE_BLOCK + 1, 3)
    axes = [rng.normal(size=n) for n in sizes]
    got = k([0.3], axes)
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 4)
    ref = np.asarray(f.map(len(X))(0.3, X.T), float).T.reshape(got.shape)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    assert k([0.3], [axes[0], axes[1][:0], axes[2], axes[3]]).shape == (1, 0, 65, 3, 3)


def test_on_grid_of_a_large_irregular_grid_equals_the_point_kernel(batched):
    rng = np.random.default_rng(14)
    axes = (rng.uniform(-4, 4, 70), np.sort(rng.uniform(-0.3, 0.2, 45)), rng.uniform(0, 0.1, 3))
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    got = batched.on_grid(*axes, -0.12).reshape(-1, 3)
    assert _row_relative(got, batched(X, -0.12)) < 1e-13


def test_point_kernel_phases_and_blocks_match_casadi():
    """Chained transcendental functions (several call phases), point values used as outputs and
    by the inner level, point counts of 1, a partial block and several blocks."""
    from workbench.numeric.batch_kernel import POINT_BLOCK

    a, x, g = ca.SX.sym("a"), ca.SX.sym("x", 2), ca.SX.sym("g")
    e = ca.exp(-x[0] * x[0])
    y = ca.vertcat(
        ca.sin(e + x[1]) * ca.cos(ca.sqrt(1.0 + e)) / 3.0,  # call -> arithmetic -> call -> ...
        x[0] * x[1] + a,  # a point value as an output
        ca.atan2(x[1], 2.0 + e) * g + g * g,  # the inner level reads point values
    )
    f = ca.Function("fp", [a, x, g], [y], ["a", "x", "g"], ["y"])
    k = batch_kernel(f, {"a": "shared", "x": ("point", "point"), "g": "inner"})
    rng = np.random.default_rng(15)
    for n in (1, POINT_BLOCK + 3, 3 * POINT_BLOCK):
        P, G = rng.normal(size=(n, 2)), rng.normal(size=(2, 1))
        out = k([0.7], P, G)
        for j in range(2):
            ref = np.asarray(f.map(n)(0.7, P.T, G[j, 0]), float).T
            np.testing.assert_allclose(out[:, j, :], ref, rtol=1e-13, atol=1e-14)


def test_tensor_kernel_expands_a_deep_chain_without_recursion():
    """A t-dependent chain deeper than the recursion limit allows is expanded (degree 2) and
    evaluated exactly (the graph passes are loops, not recursions)."""

    x, t = ca.SX.sym("x"), ca.SX.sym("t")
    e = t
    for _ in range(400):
        e = e * 0.999 + x * 1e-3
    f = ca.Function("deep", [ca.vertcat(x, t)], [e * t], ["xt"], ["y"])
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(len(inspect.stack()) + 150)  # well below the chain's depth
    try:
        k = tensor_kernel(f, {"xt": "axis"})
    finally:
        sys.setrecursionlimit(limit)
    assert k.polynomial_degree == 2
    u, v = np.array([0.5, -2.0]), np.array([0.3, 1.1, -0.7])
    X = np.stack(np.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2)
    ref = np.asarray(f.map(len(X))(X.T), float).reshape(2, 3)
    np.testing.assert_allclose(k((), [u, v])[..., 0], ref, rtol=1e-12)


def test_separation_of_a_deep_affine_argument_without_recursion():
    """``sin(a + c_1 x + ... + c_400 x)``: the affine decomposition behind the separation walks a
    chain deeper than the recursion limit allows; split into ``sin a``, ``cos a`` (shared) and
    one sine and cosine of the summed point term, it matches CasADi."""
    a, x = ca.SX.sym("a"), ca.SX.sym("x")
    arg = a
    for k in range(400):
        arg = arg + (1.0 + 1e-3 * k) * x
    f = ca.Function("deep_sin", [a, x], [ca.sin(arg)], ["a", "x"], ["y"])
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(len(inspect.stack()) + 150)
    try:
        k = batch_kernel(f, {"a": "shared", "x": "point"})
    finally:
        sys.setrecursionlimit(limit)
    assert k.transcendentals["point"] == 2
    X = np.linspace(-0.01, 0.01, 5)[:, None]
    ref = np.asarray(f.map(5)(0.3, X.T), float).T
    np.testing.assert_allclose(k([0.3], X), ref, rtol=1e-12, atol=1e-12)
