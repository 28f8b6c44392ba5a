"""UKF and particle-filter specifics: angles, covariance repair, resampling and rng."""

import logging

import numpy as np
import pytest

from workbench.estimation.particle import ParticleFilter, ParticleOptions, resample_indices
from workbench.estimation.statespace import StateSpaceModel, weighted_mean, wrap_periodic
from workbench.estimation.ukf import UnscentedFilter
from workbench.params import ParameterError

TWO_PI = 2 * np.pi


def _angle_model(q=(1e-3, 1e-3)):
    """phi periodic measured through (cos, sin); y linear; phi' = 1 rad/s."""

    def h(x, u):
        return np.stack([np.cos(x[:, 0]), np.sin(x[:, 0]), x[:, 1]], axis=1)

    return StateSpaceModel(
        ("phi", "y"),
        (TWO_PI, None),
        lambda x, u, dt: x + np.array([1.0, 0.0]) * dt,
        h,
        np.diag([0.01, 0.01, 0.01]),
        q,
        translation=lambda u, dt: np.array([dt, 0.0]),
    )


def test_circular_mean_across_the_cut():
    x = np.array([[np.pi - 0.1, 0.0], [-np.pi + 0.1, 1.0]])
    m = weighted_mean(x, np.array([0.5, 0.5]), (TWO_PI, None))
    assert abs(abs(m[0]) - np.pi) < 1e-12 and m[1] == 0.5
    np.testing.assert_allclose(
        wrap_periodic(np.array([[3 * np.pi, 7.0]]), (TWO_PI, None)), [[-np.pi, 7.0]]
    )


def test_ukf_tracks_a_phase_through_the_wrap():
    """Start at phi = 3 rad, advance 1 rad/s for 4 s: phi passes +-pi; the
    estimate follows without a 2 pi jump and stays within 3 sd of the truth."""
    model = _angle_model()
    f = UnscentedFilter(model, np.array([3.0, 0.0]), np.diag([0.05, 0.05]))
    rng = np.random.default_rng(4)
    x = np.array([3.05, 0.2])
    for _ in range(80):
        f.predict(None, 0.05)
        x = wrap_periodic(x + np.array([0.05, 0.0]), (TWO_PI, None))
        f.update(model.measurement(x[None], None)[0] + 0.1 * rng.standard_normal(3))
        e = model.residual(f.x, x)
        assert np.all(np.abs(e) < 3 * np.sqrt(np.diag(f.P)) + 1e-3)
        assert -np.pi <= f.x[0] < np.pi
    assert f.counters.n_covariance_repairs == 0


def test_ukf_covariance_repair_is_logged_and_counted(caplog):
    model = _angle_model()
    f = UnscentedFilter(model, np.zeros(2), np.eye(2))
    f._P = np.array([[1.0, 1.0], [1.0, 1.0 - 1e-9]])  # indefinite by round-off
    with caplog.at_level(logging.WARNING, logger="workbench.estimation"):
        f.predict(None, 0.05)
    assert f.counters.n_covariance_repairs >= 1
    assert "not positive definite" in caplog.text
    np.linalg.cholesky(f.P)


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual", "multinomial"])
def test_resampling_is_reproducible_unbiased_and_leaves_global_state(scheme):
    w = np.random.default_rng(0).random(50) ** 3
    w /= w.sum()
    state = np.random.get_state()[1].copy()
    a = resample_indices(w, scheme, np.random.default_rng(11))
    b = resample_indices(w, scheme, np.random.default_rng(11))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.random.get_state()[1], state)
    counts = np.zeros(50)
    reps = 400
    rng = np.random.default_rng(12)
    for _ in range(reps):
        counts += np.bincount(resample_indices(w, scheme, rng), minlength=50)
    # E[copies] = N w; the multinomial variance N w (1 - w) bounds every scheme's
    se = np.sqrt(50 * w * (1 - w) / reps)
    assert np.all(np.abs(counts / reps - 50 * w) < 5 * se + 1e-9)


def _filterpy_ukf(model, x0, P0, opts):
    """filterpy's UKF made angle-aware as our filter was before it was vectorised (the reference)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    periods = model.periods
    sub = lambda a, b: wrap_periodic(np.asarray(a) - np.asarray(b), periods)  # noqa: E731
    add = lambda a, b: wrap_periodic(np.asarray(a) + np.asarray(b), periods)  # noqa: E731
    pts = MerweScaledSigmaPoints(
        len(x0), alpha=opts.alpha, beta=opts.beta, kappa=opts.kappa, subtract=sub
    )
    ukf = UnscentedKalmanFilter(
        dim_x=len(x0),
        dim_z=model.n_measurements,
        dt=1.0,
        hx=lambda x, u=None: model.measurement(np.atleast_2d(x), u)[0],
        fx=lambda x, dt, u=None: model.transition(np.atleast_2d(x), u, dt)[0],
        points=pts,
        x_mean_fn=lambda s, w: weighted_mean(s, w, periods),
        residual_x=sub,
        state_add=add,
    )
    ukf.x, ukf.P, ukf.R = x0.copy(), P0.copy(), model.R.copy()
    return ukf, pts


def test_vectorised_ukf_equals_filterpy_on_a_nonlinear_angle_model():
    """Same sigma points, weights, circular mean and wrapped residuals: the same numbers as
    filterpy's UKF (to 1e-10) over 60 steps through the phase cut, with a correlated Q."""
    from workbench.estimation.ukf import UKFOptions

    base = _angle_model()
    Q = np.array([[2e-3, 5e-4], [5e-4, 1e-3]])
    model = StateSpaceModel(
        ("phi", "y"),
        (TWO_PI, None),
        lambda x, u, dt: x + np.stack([np.ones(len(x)), 0.3 * np.sin(x[:, 0])], 1) * dt,
        base.measurement,
        base.R,
        process_noise=Q,
    )
    x0, P0 = np.array([3.0, 0.1]), np.diag([0.05, 0.05])
    opts = UKFOptions()
    ours = UnscentedFilter(model, x0, P0, opts)
    ref, pts = _filterpy_ukf(model, x0, P0, opts)
    rng = np.random.default_rng(9)
    x = np.array([3.05, 0.2])
    for _ in range(60):
        ours.predict(None, 0.05)
        ref.Q = Q
        ref.predict(dt=0.05)
        ref.x = wrap_periodic(ref.x, model.periods)
        x = model.wrap(model.transition(x[None], None, 0.05)[0])
        z = model.measurement(x[None], None)[0] + 0.1 * rng.standard_normal(3)
        ours.update(z)
        ref.sigmas_f = pts.sigma_points(ref.x, ref.P)
        ref.update(z)
        ref.x = wrap_periodic(ref.x, model.periods)
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-10)
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-10)


@pytest.mark.parametrize("scheme", ["systematic", "stratified"])
def test_vectorised_resampling_equals_filterpy_index_for_index(scheme):
    from filterpy.monte_carlo import resampling as fp

    w = np.random.default_rng(1).random(1000) ** 4
    w /= w.sum()
    ours = resample_indices(w, scheme, np.random.default_rng(3))
    saved = fp.random
    fp.random = np.random.default_rng(3).random
    try:
        ref = {"systematic": fp.systematic_resample, "stratified": fp.stratified_resample}[scheme](
            w
        )
    finally:
        fp.random = saved
    np.testing.assert_array_equal(ours, ref)


def test_particle_filter_rejects_bad_inputs():
    model = _angle_model()
    rng = np.random.default_rng(0)
    with pytest.raises(ParameterError, match="n_particles=10 but 5 particles were given"):
        ParticleFilter(model, np.zeros((5, 2)), rng, ParticleOptions(n_particles=10))
    with pytest.raises(ParameterError, match="rng must be a numpy.random.Generator"):
        ParticleFilter(model, np.zeros((10, 2)), 0, ParticleOptions(n_particles=10))
    with pytest.raises(ParameterError, match="resampling must be one of"):
        ParticleOptions(resampling="wheel")
    with pytest.raises(ParameterError, match="ess_threshold must be in"):
        ParticleOptions(ess_threshold=0.0)
    with pytest.raises(ParameterError, match="diffusion must be 2 finite rates >= 0"):
        _angle_model(q=(-1.0, 0.0))


def test_particle_filters_are_reproducible_from_the_seed():
    model = _angle_model()
    out = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        pf = ParticleFilter(
            model,
            rng.uniform([-np.pi, -1], [np.pi, 1], (500, 2)),
            rng,
            ParticleOptions(n_particles=500, regularise=True),
        )
        for k in range(20):
            pf.predict(None, 0.05)
            pf.update(np.array([np.cos(0.05 * k), np.sin(0.05 * k), 0.3]))
        out.append(pf.estimate().mean)
    np.testing.assert_array_equal(out[0], out[1])
    assert abs(model.residual(out[0], np.array([0.95, 0.3]))[0]) < 0.1


def test_particle_weights_follow_every_change_of_the_log_weights():
    """The normalised weights are computed once per change of ``log_w`` (rebinding and
    in-place ``-=`` alike) and handed out read-only, so a stale or mutated copy cannot be
    used: each equals exp(log_w - logsumexp(log_w)) formed afresh, bit for bit."""
    model = _angle_model()
    rng = np.random.default_rng(3)
    pf = ParticleFilter(model, rng.uniform([-np.pi, -1], [np.pi, 1], (200, 2)), rng)

    def fresh():
        a = pf.log_w
        return np.exp(a - (a.max() + np.log(np.sum(np.exp(a - a.max())))))

    for k in range(6):
        pf.predict(None, 0.05)
        pf.update(np.array([np.cos(0.1 * k), np.sin(0.1 * k), 0.3]))
        w = pf.weights
        assert pf.weights is w  # cached until log_w changes
        np.testing.assert_array_equal(w, fresh())
        assert pf.ess == pytest.approx(1.0 / np.sum(fresh() ** 2), rel=1e-12)
    with pytest.raises(ValueError, match="read-only"):
        pf.weights[0] = 1.0
    pf.log_w -= np.linspace(0.0, 3.0, len(pf.log_w))  # in place: the cache follows
    assert pf.weights is not w
    np.testing.assert_array_equal(pf.weights, fresh())
    pf.log_w = np.zeros(len(pf.log_w))  # rebound: uniform
    np.testing.assert_allclose(pf.weights, 1.0 / len(pf.log_w), rtol=1e-15)


def test_likelihood_normaliser_uses_the_measurement_dimension():
    """Eq. 5.21 with (2 pi)^m, m = number of measurements, integrates to one over z
    (the text's (2 pi)^n, n = state dimension, would give (2 pi)^((n - m)/2))."""
    from workbench.estimation.protocol import gaussian_loglik

    R = np.array([[49.0, 10.0], [10.0, 36.0]])
    g = np.linspace(-60, 60, 601)
    d = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1)
    mass = np.exp(gaussian_loglik(d, R)).sum() * (g[1] - g[0]) ** 2
    assert abs(mass - 1.0) < 1e-6
