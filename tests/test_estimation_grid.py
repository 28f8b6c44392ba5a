"""Grid Bayesian filter: invariants of the shift, blur, log-domain update and estimates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from workbench.estimation.grid import (
    GridAxis,
    GridBayesFilter,
    GridFilterOptions,
    grid_memory_bytes,
)
from workbench.estimation.metrics import chi2_at
from workbench.estimation.statespace import StateSpaceModel
from workbench.params import ParameterError

TWO_PI = 2 * np.pi


def _model(shift=(0.0, 0.0), q=(0.0, 0.0), R=1.0, gain=(1.0, 1.0)):
    """phi periodic, y bounded; z = gain0 (sin phi, cos phi), gain1 y; x' = x + shift u dt."""
    s = np.asarray(shift, float)

    def h(x, u):
        return np.stack(
            [gain[0] * np.sin(x[:, 0]), gain[0] * np.cos(x[:, 0]), gain[1] * x[:, 1]], axis=1
        )

    return StateSpaceModel(
        ("phi", "y"),
        (TWO_PI, None),
        lambda x, u, dt: x + s * u * dt,
        h,
        np.eye(3) * R,
        q,
        translation=lambda u, dt: s * u * dt,
    )


def _axes(m_phi=32, m_y=20):
    return [GridAxis("phi", -np.pi, np.pi, m_phi, True), GridAxis("y", -1.0, 1.0, m_y)]


@settings(max_examples=40, deadline=None)
@given(st.floats(-40.0, 40.0), st.integers(0, 2**32 - 1))
def test_periodic_shift_conserves_mass_and_matches_roll(cells, seed):
    model = _model(shift=(1.0, 0.0))
    f = GridBayesFilter(model, _axes(), gate_sigma=None)
    rng = np.random.default_rng(seed)
    f.set_log_prior(np.log(rng.random(f.shape) + 1e-3))
    p0 = f.posterior()
    f.predict(cells * f.spacing[0], 1.0)  # u * dt = cells * d: a shift of `cells` cells
    p1 = f.posterior()
    assert abs(np.exp(f.log_p).sum() - 1.0) < 1e-12
    assert f.mass_lost < 1e-14
    k = int(np.floor(cells))
    frac = cells - k
    expected = (1 - frac) * np.roll(p0, k, axis=0) + frac * np.roll(p0, k + 1, axis=0)
    np.testing.assert_allclose(p1, expected, atol=1e-14)


def test_moving_grid_leaves_density_and_moves_nodes():
    model = _model(shift=(1.0, 1.0))
    f = GridBayesFilter(model, _axes(), GridFilterOptions(forecast="moving"), gate_sigma=None)
    rng = np.random.default_rng(0)
    f.set_log_prior(np.log(rng.random(f.shape)))
    p0 = f.posterior()
    f.predict(0.37, 1.0)
    np.testing.assert_array_equal(f.posterior(), p0)
    np.testing.assert_allclose(f.nodes(1), _axes()[1].nodes + 0.37)
    wrapped = (_axes()[0].nodes + 0.37 + np.pi) % TWO_PI - np.pi
    np.testing.assert_allclose(f.nodes(0), wrapped)


@pytest.mark.parametrize("axis", [0, 1])
def test_blur_conserves_mass_and_wraps_only_periodic(axis):
    q = [0.0, 0.0]
    q[axis] = 1.0
    f = GridBayesFilter(_model(q=q), _axes(), gate_sigma=None)
    delta = np.full(f.shape, -np.inf)
    delta[0, 0] = 0.0
    f.set_log_prior(delta)
    d = f.spacing[axis]
    f.predict(0.0, (1.5 * d) ** 2)  # sigma = 1.5 cells
    p = f.posterior()
    assert abs(p.sum() - 1.0) < 1e-13
    line = p[:, 0] if axis == 0 else p[0, :]
    if axis == 0:  # periodic: the kernel wraps, symmetric about cell 0
        np.testing.assert_allclose(line[1:4], line[-1:-4:-1], rtol=1e-12)
        np.testing.assert_allclose(
            line[:4] / line[0], np.exp(-0.5 * (np.arange(4) / 1.5) ** 2), rtol=0.02
        )
    else:  # bounded: reflected at the edge (zero flux), nothing appears at the far end
        assert line[-1] == 0.0 or line[-1] < 1e-300
        assert line[0] > line[1] > line[2]


def test_log_domain_survives_hundreds_of_sharp_updates():
    # z in kPa against 1 Pa noise: log-likelihoods reach -1e12 far from the truth
    model = _model(R=1.0, gain=(5000.0, 5000.0))
    f = GridBayesFilter(model, _axes(64, 41), gate_sigma=None)
    x_true = np.array([[f.nodes(0)[20], f.nodes(1)[30]]])
    rng = np.random.default_rng(1)
    for _ in range(500):
        f.predict(0.0, 0.05)
        f.update(model.measurement(x_true, None)[0] + rng.standard_normal(3))
    assert np.all(np.isfinite(f.log_p[np.isfinite(f.log_p)]))
    assert abs(np.exp(f.log_p).sum() - 1.0) < 1e-12
    e = f.estimate()
    np.testing.assert_allclose(e.mode, x_true[0], atol=1e-12)
    assert f.counters.n_update == 500 and f.counters.n_skipped_nonfinite == 0


def test_circular_mean_and_wrapped_interval_across_the_cut():
    f = GridBayesFilter(_model(), _axes(360, 4), gate_sigma=None)
    phi = f.nodes(0)
    centre, sd = np.pi - 0.1, 0.2  # mass straddles +-pi
    dphi = (phi - centre + np.pi) % TWO_PI - np.pi
    f.set_log_prior(np.repeat((-0.5 * (dphi / sd) ** 2)[:, None], 4, axis=1))
    e = f.estimate()
    assert abs(((e.mean[0] - centre + np.pi) % TWO_PI) - np.pi) < 1e-3
    lo, hi = e.lower[0], e.upper[0]
    assert lo > 0 > hi  # the interval wraps through pi
    half = norm.ppf(0.975) * sd
    assert abs(((lo - (centre - half) + np.pi) % TWO_PI) - np.pi) < f.spacing[0]
    assert abs(((hi - (centre + half) + np.pi) % TWO_PI) - np.pi) < f.spacing[0]
    assert e.contains(np.array([-np.pi + 0.05, 0.0]), (TWO_PI, None))[0]
    assert not e.contains(np.array([0.0, 0.0]), (TWO_PI, None))[0]


def test_cell_variance_of_a_linear_measurement_is_slope_squared_d2_over_12():
    f = GridBayesFilter(
        _model(gain=(1.0, 300.0)), _axes(), GridFilterOptions(likelihood="cell"), gate_sigma=None
    )
    var = f.cell_variance(None)
    d = f.spacing[1]
    np.testing.assert_allclose(var[..., 2], (300.0 * d) ** 2 / 12.0, rtol=1e-12)


def test_nearest_node_chi2_shows_the_snapping_and_cell_likelihood_removes_it():
    """A likelihood 30 sigma per cell wide: the nearest node is implausible (chi2 >> 1),
    the cell-averaged likelihood keeps the truth inside the 95% interval."""
    model = _model(R=1.0, gain=(1.0, 600.0))
    axes = _axes(8, 20)  # d = 0.1 in y: h changes by 60 sigma per cell
    truth = np.array([0.3, 0.05 + 0.5 * axes[1].spacing * 0.9])
    rng = np.random.default_rng(3)
    z = [model.measurement(truth[None], None)[0] + rng.standard_normal(3) for _ in range(50)]
    nodes = axes[1].nodes
    nearest = np.array([truth[0], nodes[np.argmin(np.abs(nodes - truth[1]))]])
    chi2_nearest = chi2_at(model, nearest[None], z[0], None)[0]
    assert chi2_nearest > 100.0
    covered = {}
    for lik in ("point", "cell"):
        f = GridBayesFilter(model, axes, GridFilterOptions(likelihood=lik), gate_sigma=None)
        for zk in z:
            f.update(zk)
        covered[lik] = bool(f.estimate().contains(truth, (TWO_PI, None))[1])
    assert covered["cell"]


def test_memory_estimate_refuses_before_allocating():
    # 5e8 cells x (4 work + 2*3 channel + 3 coordinate arrays) x 8 B
    assert grid_memory_bytes((1000, 1000, 500), 3) == 8 * 5 * 10**8 * 13
    axes = [GridAxis("phi", -np.pi, np.pi, 1000, True), GridAxis("y", -1.0, 1.0, 1000)]
    with pytest.raises(ParameterError, match=r"grid 1000x1000 needs about .* MiB, above max_bytes"):
        GridBayesFilter(_model(), axes, GridFilterOptions(max_bytes=1e6))


def test_bad_inputs_name_the_parameter():
    f = GridBayesFilter(_model(), _axes())
    with pytest.raises(
        ParameterError, match=r"z must be a measurement vector of length 3 \(got shape \(2,\)\)"
    ):
        f.update(np.zeros(2))
    with pytest.raises(ParameterError, match=r"dt must be > 0 and finite \(got -0.1\)"):
        f.predict(0.0, -0.1)
    with pytest.raises(ParameterError, match="R must be positive definite"):
        _model(R=-49.0)
    with pytest.raises(ParameterError, match=r"grid axes must be \('phi', 'y'\)"):
        GridBayesFilter(_model(), _axes()[::-1])
    with pytest.raises(ParameterError, match="tempering must be in"):
        GridFilterOptions(tempering=0.5)
    with pytest.raises(ParameterError, match=r"size of axis y must be >= 2 \(got 1\)"):
        GridAxis("y", 0.0, 1.0, 1)


def test_nonfinite_measurement_keeps_the_prior_and_is_counted():
    f = GridBayesFilter(_model(gain=(3.0, 3.0)), _axes())
    f.update(np.array([1.0, 0.5, 0.5]))
    before = f.log_p.copy()
    out = f.update(np.array([np.nan, np.inf, np.nan]))
    assert not out.accepted and out.reason == "nonfinite"
    np.testing.assert_array_equal(f.log_p, before)
    assert f.counters.n_skipped_nonfinite == 1 and f.counters.n_channels_nonfinite == 3
    out = f.update(np.array([np.nan, 0.5, 0.5]))  # the good channels are still used
    assert out.accepted and out.reason == "partial" and out.used.tolist() == [False, True, True]


@settings(max_examples=30, deadline=None)
@given(st.floats(-25.0, 25.0), st.floats(-25.0, 25.0), st.integers(0, 2**32 - 1))
def test_shift_matches_scipy_ndimage_linear_shift(c_phi, c_y, seed):
    """The two-term stencil equals scipy.ndimage.shift(order=1): grid-wrap on the
    periodic axis, zero fill (grid-constant) on the bounded one."""
    from scipy import ndimage

    from workbench.estimation.forecast import shift_density

    f = GridBayesFilter(_model(), _axes(), gate_sigma=None)
    p = np.random.default_rng(seed).random(f.shape)
    got, _ = shift_density(p.copy(), np.array([c_phi, c_y]), [a.periodic for a in f.axes])
    ref = ndimage.shift(p, (c_phi, 0.0), order=1, mode="grid-wrap", prefilter=False)
    ref = ndimage.shift(ref, (0.0, c_y), order=1, mode="grid-constant", cval=0.0, prefilter=False)
    np.testing.assert_allclose(got, ref, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-10.0, 10.0), st.floats(-0.999, 0.999))
def test_nearest_node_is_within_half_a_cell(phi, y):
    ax_phi, ax_y = _axes()
    n_phi, n_y = ax_phi.nearest(np.array([phi]))[0], ax_y.nearest(np.array([y]))[0]
    assert abs(((n_phi - phi + np.pi) % TWO_PI) - np.pi) <= 0.5 * ax_phi.spacing + 1e-12
    assert abs(n_y - y) <= 0.5 * ax_y.spacing + 1e-12
    assert np.isclose(np.min(np.abs(ax_y.nodes - n_y)), 0.0)


def test_predictive_moments_on_the_support_match_the_full_grid():
    """The gate's predictive mean and variance (support only, with the in-cell
    variance at those cells) equal the same moments over the whole grid."""
    f = GridBayesFilter(_model(gain=(40.0, 300.0)), _axes(32, 21), gate_sigma=None)
    rng = np.random.default_rng(8)
    f.set_log_prior(-0.5 * rng.random(f.shape) * 30.0)
    zhat, var = f._predictive(None)
    p = f.posterior().reshape(-1)
    h = f.predicted_measurements(None).reshape(-1, 3)
    full_mean = p @ h
    full_var = p @ (h - full_mean) ** 2 + p @ f.cell_variance(None).reshape(-1, 3)
    np.testing.assert_allclose(zhat, full_mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(var, full_var, rtol=1e-9, atol=1e-9)


def test_predictive_moments_on_a_concentrated_posterior():
    """The support path (posterior on a few cells) agrees with the whole-grid moments."""
    f = GridBayesFilter(_model(gain=(40.0, 300.0)), _axes(32, 21), gate_sigma=None)
    lp = np.full(f.shape, -np.inf)
    lp[5:7, 3:5] = [[0.0, -1.0], [-2.0, -0.5]]
    lp[31, 20] = -1.5  # a corner cell: wrap on phi, one-sided difference on y
    f.set_log_prior(lp)
    zhat, var = f._predictive(None)
    p = f.posterior().reshape(-1)
    h = f.predicted_measurements(None).reshape(-1, 3)
    full_mean = p @ h
    full_var = p @ (h - full_mean) ** 2 + p @ f.cell_variance(None).reshape(-1, 3)
    np.testing.assert_allclose(zhat, full_mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(var, full_var, rtol=1e-9, atol=1e-9)


def test_compiled_kernels_equal_their_numpy_references():
    """The fused update equals the log-domain update through ``log_likelihood``; the fused
    forecast (shift + 3-point blur of every axis) equals ``forecast.shift_density`` followed by
    the lattice blur, on a periodic and a bounded axis."""
    from workbench.estimation.forecast import shift_density
    from workbench.estimation.grid_kernels import translate_and_blur
    from workbench.estimation.kernels import LatticeBlur

    model = _model(R=0.3, gain=(2.0, 5.0))
    f = GridBayesFilter(model, _axes(32, 21), gate_sigma=None)
    rng = np.random.default_rng(2)
    f.set_log_prior(np.log(rng.random(f.shape)))
    z = np.array([0.4, -0.3, 1.1])
    expected = f.log_p + f.log_likelihood(z, None)
    expected = np.exp(expected - expected.max())
    f.update(z)
    np.testing.assert_allclose(f.posterior(), expected / expected.sum(), rtol=1e-12, atol=1e-300)
    p = rng.random(f.shape)
    for cells in ((3.37, -2.6), (-0.25, 0.8), (0.0, 0.0)):
        cells = np.array(cells)
        w = np.array([0.1, 0.07])
        shifted, _ = shift_density(p, cells, [True, False])
        ref = LatticeBlur(f.shape, (True, False))(shifted, np.diag(2 * w))
        k = np.floor(cells)
        got, before, after = translate_and_blur(
            p.reshape(-1),
            np.array(f.shape),
            k.astype(np.int64),
            cells - k,
            w,
            np.array([True, False]),
        )
        np.testing.assert_allclose(got.reshape(f.shape) * after, ref, atol=1e-14)
        assert before == pytest.approx(p.sum(), rel=1e-14) and after == pytest.approx(
            ref.sum(), rel=1e-14
        )


def _equal_tailed(
    nodes: np.ndarray, w: np.ndarray, d: float, period: float | None, centre: float, mass: float
) -> tuple[float, float]:
    """Equal-tailed interval of a piecewise-constant density on cells of width ``d``.

    On a periodic axis the circle is cut opposite ``centre`` (the circular
    mean) and unrolled first (a rotation of the node order, no sort); the
    returned bounds are wrapped back.
    """
    x = np.asarray(nodes, float)
    w = np.asarray(w, float)
    if period is not None:
        x = centre + ((x - centre + 0.5 * period) % period) - 0.5 * period
        k = int(np.argmin(x))  # the unrolled nodes are the node ring rotated to start here
        x, w = np.roll(x, -k), np.roll(w, -k)
    edges = np.concatenate([x - 0.5 * d, [x[-1] + 0.5 * d]])
    cdf = np.concatenate([[0.0], np.cumsum(w)])
    cdf /= cdf[-1]
    q = 0.5 * (1.0 - mass)
    lo, hi = np.interp([q, 1.0 - q], cdf, edges)
    if period is not None:
        lo = (lo + 0.5 * period) % period - 0.5 * period
        hi = (hi + 0.5 * period) % period - 0.5 * period
    return float(lo), float(hi)


def _reference_estimate(f):
    """The grid summary in numpy (pairwise marginals, circular means, equal-tailed intervals)."""
    p, n = f.posterior(), len(f.axes)
    nodes = [f.nodes(i) for i in range(n)]
    mode = np.array([nodes[i][j] for i, j in enumerate(np.unravel_index(np.argmax(p), f.shape))])
    pairs = {
        (i, j): p.sum(axis=tuple(k for k in range(n) if k not in (i, j)))
        for i in range(n)
        for j in range(i + 1, n)
    }
    marg = [p.sum(axis=tuple(k for k in range(n) if k != i)) for i in range(n)]
    mean, lower, upper, dev = np.empty(n), np.empty(n), np.empty(n), []
    for i in range(n):
        w, per = marg[i], f.model.periods[i]
        if per is None:
            mean[i] = w @ nodes[i]
            dev.append(nodes[i] - mean[i])
        else:
            ang = nodes[i] * (2 * np.pi / per)
            mean[i] = np.arctan2(w @ np.sin(ang), w @ np.cos(ang)) * per / (2 * np.pi)
            dev.append((nodes[i] - mean[i] + 0.5 * per) % per - 0.5 * per)
        lower[i], upper[i] = _equal_tailed(
            nodes[i], w, f.spacing[i], per, mean[i], f.options.credible_mass
        )
    cov = np.empty((n, n))
    for i in range(n):
        cov[i, i] = marg[i] @ dev[i] ** 2 + f.spacing[i] ** 2 / 12.0
        for j in range(i + 1, n):
            cov[i, j] = cov[j, i] = dev[i] @ pairs[(i, j)] @ dev[j]
    return mode, mean, cov, lower, upper


@pytest.mark.parametrize("dims", [1, 2, 3, 4])
def test_compiled_summary_equals_the_numpy_summary(dims):
    """``estimate`` (one compiled pass) against the numpy summary on random posteriors of 1-4
    axes, periodic and bounded, a moving-grid offset and a mode across the periodic cut (three
    axes take the one-pass pairwise marginals, the others the per-pair views)."""
    names = ("phi", "y", "g", "w")[:dims]
    periods = (TWO_PI, None, None, None)[:dims]
    axes = [
        GridAxis("phi", -np.pi, np.pi, 24, True),
        GridAxis("y", -1.0, 1.0, 17),
        GridAxis("g", 0.0, 2.0, 9),
        GridAxis("w", -0.5, 0.5, 5),
    ][:dims]
    model = StateSpaceModel(
        names,
        periods,
        lambda x, u, dt: x,
        lambda x, u: x[:, :1],
        np.eye(1),
        np.zeros(dims),
        translation=lambda u, dt: np.full(dims, 0.3),
    )
    f = GridBayesFilter(model, axes, GridFilterOptions(forecast="moving"))
    rng = np.random.default_rng(dims)
    for trial in range(3):
        lp = 3 * rng.standard_normal(f.shape)
        if trial == 2:
            lp[(0,) * dims] += 40.0  # concentrated at the first node (the periodic cut)
        f.set_log_prior(lp)
        f.predict(None, 1.0)  # moves the nodes by 0.3
        est = f.estimate()
        for got, ref in zip(
            (est.mode, est.mean, est.cov, est.lower, est.upper), _reference_estimate(f)
        ):
            np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("concentration", [0.0, 6.0])
def test_compiled_gate_pvalue_equals_the_numpy_mixture(concentration):
    """The grid's compiled posterior predictive p-value equals the protocol's numpy sum over
    ``_predictive_mixture`` (support cells, in-cell variance from the neighbours), on a 3-D grid
    with a periodic and two bounded axes, a region where ``h`` is undefined (NaN: those cells
    and the terms next to them drop out), a diffuse posterior (the full-grid cell variance) and
    a concentrated one (the variance at the support cells only)."""
    from workbench.estimation.protocol import ScreenedFilter

    def h(x, u):
        out = np.stack(
            [
                np.sin(x[:, 0]) + x[:, 1] * x[:, 2],
                3.0 * x[:, 1] ** 2,
                np.cos(2 * x[:, 0]) * x[:, 2],
            ],
            axis=1,
        )
        out[(x[:, 1] > 0.6) & (x[:, 2] > 1.5)] = np.nan
        return out

    model = StateSpaceModel(
        ("phi", "y", "g"),
        (TWO_PI, None, None),
        lambda x, u, dt: x,
        h,
        np.diag([0.3, 0.5, 0.2]),
        np.zeros(3),
        translation=lambda u, dt: np.zeros(3),
    )
    axes = [
        GridAxis("phi", -np.pi, np.pi, 16, True),
        GridAxis("y", -1.0, 1.0, 11),
        GridAxis("g", 0.0, 2.0, 7),
    ]
    f = GridBayesFilter(model, axes, GridFilterOptions(tempering=2.0))
    rng = np.random.default_rng(3)
    lp = rng.standard_normal(f.shape)
    if concentration:
        lp -= (
            concentration
            * ((f.points()[:, 0] - 0.4) ** 2 + (f.points()[:, 1] - 0.5) ** 2).reshape(f.shape)
            * 200
        )
    f.set_log_prior(lp)
    w, _, _ = f._predictive_mixture(None)
    assert (w.size > 0.05 * f.posterior().size) == (
        not concentration
    )  # both branches of the reference
    for z in (np.array([0.3, 0.2, -0.4]), np.array([5.0, -2.0, 0.1])):
        np.testing.assert_allclose(
            f.predictive_pvalue(z, None),
            ScreenedFilter.predictive_pvalue(f, z, None),
            rtol=1e-12,
            atol=1e-300,
        )


@pytest.mark.parametrize("tempering", [1.0, 3.0])
def test_compiled_cell_likelihood_update_equals_the_log_domain_update(tempering):
    """The compiled update with ``likelihood="cell"`` equals the log-domain update through the
    numpy ``log_likelihood`` (``R`` plus the in-cell variance of ``h`` by ``np.gradient`` /
    wrapped differences), with a dropped channel and a NaN prediction region."""

    def h(x, u):
        out = np.stack(
            [2.0 * np.sin(x[:, 0]) * x[:, 1], np.cos(x[:, 0]) + x[:, 1] ** 2, 3.0 * x[:, 1]], axis=1
        )
        out[(x[:, 1] > 0.7) & (x[:, 0] > 2.0)] = np.nan
        return out

    model = StateSpaceModel(
        ("phi", "y"),
        (TWO_PI, None),
        lambda x, u, dt: x,
        h,
        np.diag([0.2, 0.4, 0.3]),
        np.zeros(2),
        translation=lambda u, dt: np.zeros(2),
    )
    f = GridBayesFilter(
        model, _axes(24, 15), GridFilterOptions(likelihood="cell", tempering=tempering)
    )
    rng = np.random.default_rng(5)
    f.set_log_prior(np.log(rng.random(f.shape)))
    for z in (np.array([0.4, -0.3, 1.1]), np.array([0.1, np.nan, -0.5])):
        used = np.isfinite(z)
        ll = f.log_likelihood(np.where(used, z, 0.0), None, used)
        expected = f.log_p + np.where(np.isnan(ll), -np.inf, ll)
        expected = np.exp(expected - expected.max())
        f.update(z)
        np.testing.assert_allclose(
            f.posterior(), expected / expected.sum(), rtol=1e-11, atol=1e-300
        )


def test_vectorised_exponential_is_within_one_ulp_of_libm():
    """``grid_kernels.exp_into`` (Cody-Waite reduction, Taylor to r^13, exponent bits) against
    numpy's ``exp`` on [EXP_NORMAL, 0]: random points, the reduction's break points
    ``(k + 1/2) ln 2`` and the ends; and the update's scaling keeps the subnormal tail
    (``ll - c`` below EXP_NORMAL, computed by ``math.exp``) and drops what underflows."""
    from workbench.estimation.grid_kernels import EXP_NORMAL, EXP_UNDERFLOW, bayes_update, exp_into

    rng = np.random.default_rng(11)
    half = (np.arange(0, 1021) + 0.5) * np.log(2.0)
    x = np.concatenate(
        [
            -rng.random(20000) * -EXP_NORMAL,
            -rng.random(2000) * 2.0,
            -half[half < -EXP_NORMAL],
            -np.nextafter(half[half < -EXP_NORMAL], 0.0),
            [0.0, -0.0, -1e-300, EXP_NORMAL],
        ]
    )
    out = np.empty_like(x)
    exp_into(x, out, np.empty(x.size, np.int64))
    ref = np.exp(x)
    ulp = np.spacing(ref)
    assert np.max(np.abs(out - ref) / ulp) <= 1.0
    # a point-likelihood update whose log-likelihoods span the normal, subnormal and zero ranges
    ll = np.array([0.0, -3.0, -700.0, -709.5, -740.0, -746.0, -800.0])
    h = np.sqrt(-2.0 * ll)[:, None]  # z = 0, inv_r = 1: ll = -h^2 / 2
    p = np.full(ll.size, 1.0 / ll.size)
    q, total, c = bayes_update(p, h, np.zeros(1), np.ones(1), np.zeros(1, np.int64))
    ll = -0.5 * h[:, 0] ** 2  # as the kernel forms it (h^2 rounds)
    expected = np.where(ll > EXP_UNDERFLOW, p * np.exp(ll), 0.0)
    assert c == 0.0 and total == pytest.approx(expected.sum(), rel=1e-15)
    np.testing.assert_allclose(q, expected / expected.sum(), rtol=1e-15, atol=0.0)
    assert q[4] > 0.0 and q[5] == 0.0 and q[6] == 0.0


def test_expanded_update_equals_the_numpy_update_with_h_formed():
    """``bayes_update_expanded`` (``h[a, g, c] = sum_t L[t, g] v[a, t, c]`` formed inside the
    kernel, rows without mass skipped) equals ``p exp(ll - max ll)`` normalised with ``h`` formed
    by numpy, on a posterior with empty rows, a dropped channel and a NaN prediction."""
    from workbench.estimation.grid_kernels import bayes_update_expanded

    rng = np.random.default_rng(8)
    n_a, n_t, n_g, m = 40, 3, 15, 3
    v = rng.normal(size=(n_a, n_t, m))
    v[7, 1, 0] = np.nan  # row 7's channel 0 is undefined: zero likelihood while channel 0 is used
    L = rng.random((n_t, n_g))
    p = rng.random((n_a, n_g)) ** 8
    p[[3, 4, 20]] = 0.0  # rows without mass
    p[11, :5] = 0.0
    p /= p.sum()
    z, inv_r = rng.normal(size=m), 1.0 / np.array([0.02, 0.5, 0.1])
    for channels in (np.arange(m), np.array([0, 2]), np.array([1])):
        h = np.einsum("tg,atc->agc", L, v)
        d = (z - h)[..., channels]
        ll = -0.5 * np.sum(d * d * inv_r[channels], axis=-1)
        ll = np.where(np.isnan(ll) | (p == 0.0), -np.inf, ll)
        expected = p * np.exp(ll - ll.max())
        q, total, c = bayes_update_expanded(
            p.reshape(-1), v, L, z, inv_r, channels.astype(np.int64)
        )
        assert c == pytest.approx(ll.max(), rel=1e-13) and total == pytest.approx(
            expected.sum(), rel=1e-12
        )
        np.testing.assert_allclose(
            q.reshape(n_a, n_g), expected / expected.sum(), rtol=1e-11, atol=1e-300
        )
        assert np.all(q.reshape(n_a, n_g)[p == 0.0] == 0.0)
        if 0 in channels:
            assert np.all(q.reshape(n_a, n_g)[7] == 0.0)


@pytest.mark.parametrize("periodic", [(False, False), (True, False), (False, True), (True, True)])
def test_affine_2d_push_forward_equals_the_general_kernel(periodic):
    """``semi_lagrangian_affine_2d`` (interior stencils read directly, the shear's one-axis path,
    edge stencils wrapped or cut) equals the n-dimensional ``semi_lagrangian_points`` at the
    same pre-images, for a general affine map and for the constant-velocity tracker's shear
    (pre-images on the second axis's nodes), with stencils across every edge."""
    from workbench.estimation.grid_kernels import semi_lagrangian_affine_2d, semi_lagrangian_points

    rng = np.random.default_rng(21)
    m0, m1 = 37, 23
    p = rng.random((m0, m1))
    per = np.array(periodic, np.bool_)
    ii, jj = np.indices((m0, m1)).reshape(2, -1)
    for M, c in (
        (np.array([[1.03, 0.31], [-0.17, 0.96]]), np.array([-2.6, 1.7])),
        (np.array([[1.0, -0.8], [0.0, 1.0]]), np.array([0.35, 0.0])),  # shear: y on the nodes
    ):
        coords = np.stack(
            [c[0] + M[0, 0] * ii + M[0, 1] * jj, c[1] + M[1, 0] * ii + M[1, 1] * jj], 1
        )
        ref = semi_lagrangian_points(
            p.ravel(), np.array([m0, m1], np.int64), per, coords, np.full(ii.size, 0.9)
        ).reshape(m0, m1)
        got = semi_lagrangian_affine_2d(p, per, M, c, 0.9)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)


def test_summary_mode_is_the_first_of_tied_maxima():
    """The summary's MAP node (four running maxima inside ``grid_summary``) is numpy's
    ``argmax``: the first of tied maxima, for any length (the remainder past a multiple of
    four included)."""
    from workbench.estimation.grid_kernels import grid_summary

    rng = np.random.default_rng(5)
    for n in (2, 3, 4, 5, 17, 1001):
        nodes = np.linspace(0.0, 1.0, n)
        for _ in range(40):
            p = rng.integers(0, 4, n).astype(float) + 1e-3  # many ties
            p /= p.sum()
            mode = grid_summary(
                p, np.array([n], np.int64), nodes, np.array([-1.0]), np.array([1.0 / n]), 0.95
            )[0]
            assert mode[0] == nodes[int(np.argmax(p))]


@pytest.mark.parametrize(
    "sizes, periodic",
    [
        ((2, 5, 3), (True, False, False)),
        ((6, 2, 4), (False, True, False)),
        ((3, 4, 2), (True, False, False)),
    ],
)
def test_cell_update_on_short_axes_equals_the_numpy_update(sizes, periodic):
    """The compiled cell-likelihood update (per-axis slopes as contiguous loops plus the edge
    rows) on grids with two- and three-node axes, periodic and bounded -- where every node is
    an edge, and a two-node periodic axis has no slope -- equals the log-domain update through
    the numpy ``log_likelihood`` (``np.roll`` / ``np.gradient`` differences)."""
    names = ("a", "b", "c")
    periods = tuple(TWO_PI if p else None for p in periodic)
    axes = [
        GridAxis(n, -np.pi, np.pi, m, True) if p else GridAxis(n, -1.0, 1.5, m)
        for n, m, p in zip(names, sizes, periodic)
    ]

    def h(x, u):
        return np.stack(
            [np.sin(x[:, 0]) + x[:, 1] * x[:, 2], np.cos(x[:, 1]) * x[:, 0], x[:, 2] ** 2], axis=1
        )

    model = StateSpaceModel(
        names,
        periods,
        lambda x, u, dt: x,
        h,
        np.diag([0.3, 0.5, 0.2]),
        np.zeros(3),
        translation=lambda u, dt: np.zeros(3),
    )
    f = GridBayesFilter(model, axes, GridFilterOptions(likelihood="cell"))
    rng = np.random.default_rng(sum(sizes))
    f.set_log_prior(np.log(rng.random(f.shape)))
    for z in (np.array([0.4, -0.3, 1.1]), np.array([np.nan, 0.2, -0.5])):
        used = np.isfinite(z)
        ll = f.log_likelihood(np.where(used, z, 0.0), None, used)
        expected = np.exp(f.log_p + ll - np.max(f.log_p + ll))
        f.update(z)
        np.testing.assert_allclose(
            f.posterior(), expected / expected.sum(), rtol=1e-12, atol=1e-300
        )
