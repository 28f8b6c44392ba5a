"""Cross-method agreement: grid, UKF and particle filters vs the exact Kalman filter.

On a linear-Gaussian model the Kalman filter is the exact posterior, so each
filter must reproduce it: the UKF to round-off (the unscented transform is
exact for linear maps), the grid filter within its discretisation error and
the particle filters within their Monte Carlo error (tolerances derived in
each test).
"""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from workbench.estimation.grid import GridAxis, GridBayesFilter, GridFilterOptions
from workbench.estimation.linear_gaussian import LinearGaussianSystem, kalman_reference
from workbench.estimation.particle import ParticleFilter, ParticleOptions
from workbench.estimation.ukf import UnscentedFilter

DT = 0.1
K = 40
X0 = np.zeros(2)
P0 = np.diag([0.25, 0.25])


def _run(system, seed=1):
    rng = np.random.default_rng(seed)
    u = np.tile([0.3, -0.2], (K, 1))
    _, z = system.simulate(X0, u, DT, rng)
    mk, Pk = kalman_reference(system, X0, P0, u, z, DT)
    return u, z, mk, Pk


@pytest.fixture(scope="module")
def translating():
    """Random walk with known drift, correlated measurement (A = 0: a translation)."""
    return LinearGaussianSystem(
        A=np.zeros((2, 2)),
        B=np.eye(2),
        H=[[1.0, 0.5], [0.0, 1.0]],
        R=np.diag([0.04, 0.09]),
        q=[0.02, 0.01],
    )


def test_ukf_equals_kalman_to_roundoff(translating):
    u, z, mk, Pk = _run(translating)
    f = UnscentedFilter(translating.model(), X0, P0, gate_sigma=None)
    for k in range(K):
        f.predict(u[k], DT)
        out = f.update(z[k])
        assert out.accepted and out.reason == "ok"
        np.testing.assert_allclose(f.x, mk[k], atol=1e-10)
        np.testing.assert_allclose(f.P, Pk[k], atol=1e-10)
    assert f.counters.n_covariance_repairs == 0


@pytest.mark.parametrize("forecast", ["interpolate", "moving"])
def test_grid_agrees_with_kalman_within_discretisation(translating, forecast):
    u, z, mk, Pk = _run(translating)
    axes = [GridAxis("x0", -3, 3, 241), GridAxis("x1", -3, 3, 241)]
    d = axes[0].spacing
    g = GridBayesFilter(
        translating.model(), axes, GridFilterOptions(forecast=forecast), gate_sigma=None
    )
    g.set_log_prior(multivariate_normal(X0, P0).logpdf(g.points()))
    for k in range(K):
        g.predict(u[k], DT)
        g.update(z[k])
        e = g.estimate()
        sd = np.sqrt(np.diag(Pk[k]))
        if forecast == "moving":
            # no interpolation: only the cell-width floor d^2/12 on the variance
            np.testing.assert_allclose(e.mean, mk[k], atol=0.01 * sd.min())
            np.testing.assert_allclose(
                e.cov, Pk[k] + np.eye(2) * d**2 / 12, atol=0.02 * Pk[k].max()
            )
        else:
            # order-1 shifts diffuse by at most d^2/4 per step and axis, which the
            # measurements keep pulling back: mean within 0.1 sd, covariance within 10%
            np.testing.assert_allclose(e.mean, mk[k], atol=0.1 * sd.min())
            np.testing.assert_allclose(np.diag(e.cov), np.diag(Pk[k]), rtol=0.10)
        # 95% interval of a Gaussian marginal: mean -/+ 1.96 sd (edges within one cell)
        np.testing.assert_allclose(e.lower, mk[k] - 1.96 * sd, atol=0.15 * sd.min() + d)
        np.testing.assert_allclose(e.upper, mk[k] + 1.96 * sd, atol=0.15 * sd.min() + d)
    # only the Gaussian tail beyond the window (6 prior sd at k = 0) may leave it
    assert g.mass_lost < 1e-6


def test_grid_deposit_forecast_on_rotating_damped_system():
    """A != 0: no translation, the grid pushes mass forward by cloud-in-cell."""
    system = LinearGaussianSystem(
        A=[[-0.2, 1.0], [-1.0, -0.2]], B=np.eye(2), H=[[1.0, 0.0]], R=[[0.05]], q=[0.02, 0.02]
    )
    u, z, mk, Pk = _run(system, seed=3)
    g = GridBayesFilter(
        system.model(), [GridAxis("x0", -3, 3, 201), GridAxis("x1", -3, 3, 201)], gate_sigma=None
    )
    g.set_log_prior(multivariate_normal(X0, P0).logpdf(g.points()))
    for k in range(K):
        g.predict(u[k], DT)
        g.update(z[k])
        e = g.estimate()
        sd = np.sqrt(np.diag(Pk[k]))
        np.testing.assert_allclose(e.mean, mk[k], atol=0.1 * sd.max())
        np.testing.assert_allclose(np.diag(e.cov), np.diag(Pk[k]), rtol=0.15)


@pytest.mark.parametrize("regularise", [False, True])
@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual"])
def test_particle_filters_agree_with_kalman_within_mc_error(translating, regularise, scheme):
    u, z, mk, Pk = _run(translating)
    n = 4000
    opts = ParticleOptions(n_particles=n, resampling=scheme, regularise=regularise)
    rng = np.random.default_rng(7)
    pf = ParticleFilter(
        translating.model(), rng.multivariate_normal(X0, P0, n), rng, opts, gate_sigma=None
    )
    # Monte Carlo standard error of a weighted mean is sd / sqrt(ESS), ESS >= N/2
    # between resamplings; 6 standard errors keeps the seeded run far from the edge.
    tol = 6.0 / np.sqrt(opts.ess_threshold * n)
    for k in range(K):
        pf.predict(u[k], DT)
        pf.update(z[k])
        e = pf.estimate()
        sd = np.sqrt(np.diag(Pk[k]))
        assert np.all(np.abs(e.mean - mk[k]) < tol * sd)
        # relative sampling error of a variance is sqrt(2 / ESS) = 3%; 12% is 4 of them
        # (the regularised filter's Liu-West shrinkage keeps the covariance unbiased)
        np.testing.assert_allclose(np.diag(e.cov), np.diag(Pk[k]), rtol=0.12)
    assert pf.counters.n_resampled > 0


def test_progressive_particle_filter_agrees_with_kalman_on_a_sharp_likelihood():
    """Measurement noise 100x below the prior spread: the bootstrap update collapses the
    cloud; progressive correction keeps the Kalman mean within Monte Carlo error."""
    system = LinearGaussianSystem(
        A=np.zeros((2, 2)), B=np.eye(2), H=np.eye(2), R=np.diag([1e-4, 1e-4]), q=[1e-3, 1e-3]
    )
    rng = np.random.default_rng(21)
    u = np.zeros((10, 2))
    _, z = system.simulate(X0, u, DT, rng)
    mk, Pk = kalman_reference(system, X0, P0, u, z, DT)
    n = 2000
    opts = ParticleOptions(n_particles=n, regularise=True, progressive=True)
    pf = ParticleFilter(
        system.model(), rng.multivariate_normal(X0, P0, n), rng, opts, gate_sigma=None
    )
    for k in range(10):
        pf.predict(u[k], DT)
        pf.update(z[k])
        e = pf.estimate()
        sd = np.sqrt(np.diag(Pk[k]))
        assert np.all(np.abs(e.mean - mk[k]) < 0.25 * sd), (k, e.mean, mk[k], sd)
        np.testing.assert_allclose(np.diag(e.cov), np.diag(Pk[k]), rtol=0.25)
