"""Model-agnostic checks: correlated Q against the exact Kalman filter for every filter, a
multimodal 1-D benchmark against a point-mass reference, a discrete-time model driven by the
step index, and the process-noise blur's exact covariance."""

import numpy as np
import pytest

from workbench.estimation import (
    ESTIMATORS,
    GaussianPrior,
    LinearGaussianSystem,
    StateSpaceModel,
    kalman_reference,
    make_estimator,
)
from workbench.estimation.kernels import LatticeBlur, directional_kernel, lattice_decomposition
from workbench.estimation.registry import estimator_spec


# ----------------------------------------------------------------------------- the blur
@pytest.mark.parametrize("n", [2, 3])
def test_lattice_decomposition_reproduces_any_spd_matrix(n):
    rng = np.random.default_rng(n)
    for _ in range(100):
        A = rng.standard_normal((n, n)) * rng.uniform(0.01, 10.0, n)
        D = A @ A.T
        terms = lattice_decomposition(D)
        assert all(r >= 0 and np.issubdtype(v.dtype, np.integer) for r, v in terms)
        np.testing.assert_allclose(
            sum(r * np.outer(v, v) for r, v in terms), D, atol=1e-9 * np.trace(D)
        )


@pytest.mark.parametrize("rho", [1e-9, 0.01, 0.25, 0.6, 2.0, 17.0])
def test_directional_kernels_are_positive_with_exact_variance(rho):
    w = directional_kernel(rho)
    k = np.arange(len(w)) - (len(w) - 1) // 2
    assert np.all(w >= 0) and abs(w.sum() - 1) < 1e-14
    assert abs(w @ k) < 1e-14 and abs(w @ k**2 - rho) < 1e-10 * max(rho, 1e-3)


def test_blur_adds_exactly_the_correlated_covariance_and_conserves_mass():
    """A point mass blurred by a strongly correlated D (rho = 0.95) on a 2-D grid with one periodic
    axis: mass 1, mean unchanged, covariance D to round-off (the mass stays inside)."""
    D = np.array([[4.0, 0.95 * 2 * 0.7], [0.95 * 2 * 0.7, 0.49]])
    blur = LatticeBlur((81, 61), (True, False))
    p = np.zeros((81, 61))
    p[40, 30] = 1.0
    q = blur(p, D)
    i, j = np.meshgrid(np.arange(81) - 40, np.arange(61) - 30, indexing="ij")
    assert abs(q.sum() - 1) < 1e-13 and q.min() >= 0
    np.testing.assert_allclose([(q * i).sum(), (q * j).sum()], 0.0, atol=1e-13)
    cov = [[(q * i * i).sum(), (q * i * j).sum()], [(q * i * j).sum(), (q * j * j).sum()]]
    np.testing.assert_allclose(cov, D, atol=1e-12)


def test_wide_blur_by_fft_has_the_same_covariance():
    """Every eigenvalue above one cell^2: the Fourier multiplier path, covariance D to 1e-9."""
    from workbench.estimation.kernels import fft_gaussian_blur

    D = np.array([[53.0, 80.0], [80.0, 160.0]])  # the tracker at 1600 x 560
    p = np.zeros((301, 251))
    p[150, 125] = 1.0
    q = fft_gaussian_blur(p, D, (False, True))
    i, j = np.meshgrid(np.arange(301) - 150, np.arange(251) - 125, indexing="ij")
    assert abs(q.sum() - 1) < 1e-9 and q.min() >= 0
    cov = [[(q * i * i).sum(), (q * i * j).sum()], [(q * i * j).sum(), (q * j * j).sum()]]
    np.testing.assert_allclose(cov, D, rtol=1e-7)


# ----------------------------------------------------------------------------- full Q vs Kalman
DT = 0.1
K = 40


def _tracker():
    """White-noise-acceleration tracker: x = (p, v), Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
    (correlation 0.87), position measured."""
    return LinearGaussianSystem(
        A=[[0.0, 1.0], [0.0, 0.0]],
        B=np.zeros((2, 1)),
        H=[[1.0, 0.0]],
        R=[[0.01]],
        Qc=np.diag([0.0, 0.5]),
    )


def _data(system, P0, seed=1):
    rng = np.random.default_rng(seed)
    u = np.zeros((K, 1))
    _, z = system.simulate(np.zeros(2), u, DT, rng)
    mk, Pk = kalman_reference(system, np.zeros(2), P0, u, z, DT)
    return u, z, mk, Pk


def test_van_loan_process_noise_of_the_tracker():
    Q = _tracker().process_cov(DT)
    np.testing.assert_allclose(
        Q, 0.5 * np.array([[DT**3 / 3, DT**2 / 2], [DT**2 / 2, DT]]), rtol=1e-12
    )


P0 = np.diag([0.04, 0.25])
TOLERANCES = {  # (mean in posterior sd, relative variance, relative covariance entry)
    "gaussian": (1e-9, 1e-9, 1e-9),
    "grid": (0.05, 0.01, 0.02),
    "particle": (0.2, 0.12, 0.25),
}


@pytest.mark.parametrize("name", ["ukf", "grid", "grid-moving", "particle", "particle-regularised"])
def test_every_filter_matches_kalman_with_a_correlated_q(name):
    """400 x 140 grid: mean within 0.05 sd, variances within 1 % (the issue's bar); UKF to
    round-off; particles within Monte Carlo error (N = 4000: sd/sqrt(ESS) ~ 0.02 sd, 10x margin)."""
    system = _tracker()
    model = system.model()
    u, z, mk, Pk = _data(system, P0)
    f = make_estimator(
        name,
        model,
        GaussianPrior([0.0, 0.0], P0),
        rng=np.random.default_rng(5),
        grid_size=(400, 140),
        grid_bounds=([-1.0, -3.5], [1.0, 3.5]),
        n_particles=4000,
    )
    tm, tv, tc = TOLERANCES[estimator_spec(name).family]
    for k in range(K):
        f.predict(u[k], DT)
        f.update(z[k])
        e = f.estimate()
        sd = np.sqrt(np.diag(Pk[k]))
        cov = e.cov
        if estimator_spec(name).family == "grid":
            d = np.array([2.0 / 400, 7.0 / 140])
            cov = cov - np.diag(d**2 / 12)  # the reported resolution floor
        assert np.all(np.abs(e.mean - mk[k]) <= tm * sd), (k, e.mean, mk[k], sd)
        np.testing.assert_allclose(np.diag(cov), np.diag(Pk[k]), rtol=tv)
        rho_ref = Pk[k][0, 1] / np.sqrt(Pk[k][0, 0] * Pk[k][1, 1])
        rho = cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1])
        assert abs(rho - rho_ref) <= tc, (k, rho, rho_ref)


# ----------------------------------------------------------------------------- multimodal 1-D
def _growth_model():
    """The univariate nonstationary growth model (Kitagawa 1987; Gordon, Salmond & Smith 1993):
    x_k = x/2 + 25 x / (1 + x^2) + 8 cos(1.2 k) + w, w ~ N(0, 10); z = x^2 / 20 + v, v ~ N(0, 1).
    Discrete time: dt = 1 and the input is the step index k; h does not depend on k."""

    def f(x, k, dt):
        return 0.5 * x + 25.0 * x / (1.0 + x**2) + 8.0 * np.cos(1.2 * k)

    return StateSpaceModel(
        ("x",),
        (None,),
        f,
        lambda x, k: x**2 / 20.0,
        R=1.0,
        process_noise=10.0,
        measurement_key=lambda k: None,
    )


def _growth_data(n_steps=50, seed=4):
    rng = np.random.default_rng(seed)
    model = _growth_model()
    x = rng.normal(0.0, np.sqrt(5.0))
    xs, zs = [], []
    for k in range(1, n_steps + 1):
        x = model.transition(np.array([[x]]), k, 1.0)[0, 0] + rng.normal(0.0, np.sqrt(10.0))
        xs.append(x)
        zs.append(x**2 / 20.0 + rng.normal())
    return model, np.array(xs), np.array(zs)


def _point_mass_reference(model, zs, lo=-45.0, hi=45.0, n=2501):
    """The exact point-mass filter on a fine grid, written independently: the forecast is the
    dense transition-kernel sum p'(y_j) = sum_i p_i N(y_j; f(x_i), Q) (no interpolation)."""
    x = np.linspace(lo, hi, n)
    p = np.exp(-0.5 * x**2 / 5.0)
    p /= p.sum()
    means, sds = [], []
    for k, z in enumerate(zs, start=1):
        fx = model.transition(x[:, None], k, 1.0)[:, 0]
        kern = np.exp(-0.5 * (x[:, None] - fx[None, :]) ** 2 / 10.0)
        kern /= kern.sum(axis=0, keepdims=True)
        p = kern @ p
        p *= np.exp(-0.5 * (z - x**2 / 20.0) ** 2)
        p /= p.sum()
        m = p @ x
        means.append(m)
        sds.append(np.sqrt(p @ (x - m) ** 2))
    return np.array(means), np.array(sds)


def test_discrete_time_growth_benchmark_grid_and_particles_match_a_point_mass_reference():
    """Bimodal posteriors (z = x^2/20 cannot tell the sign): the grid filter's mean follows the
    fine point-mass reference to a small fraction of the posterior sd at every step; particle
    filters within Monte Carlo error. The step index drives the model; the measurement cache
    stays valid (h does not depend on k)."""
    model, xs, zs = _growth_data()
    ref_mean, ref_sd = _point_mass_reference(model, zs)
    prior = GaussianPrior([0.0], [[5.0]])
    grid = make_estimator("grid", model, prior, grid_size=(901,), grid_bounds=([-45.0], [45.0]))
    pf = make_estimator("particle-regularised", model, prior, n_particles=20000, rng=11)
    gm, pm = [], []
    n_h = 0
    for k, z in enumerate(zs, start=1):
        for f in (grid, pf):
            f.predict(k, 1.0)
            f.update(np.array([z]), u=k)
        gm.append(grid.estimate().mean[0])
        pm.append(pf.estimate().mean[0])
        n_h += grid._h is not None
    gm, pm = np.array(gm), np.array(pm)
    err_grid = np.abs(gm - ref_mean) / ref_sd
    assert np.median(err_grid) < 1e-3 and err_grid.max() < 2e-2, (
        np.median(err_grid),
        err_grid.max(),
    )
    err_pf = np.abs(pm - ref_mean) / ref_sd
    assert np.median(err_pf) < 0.05 and err_pf.max() < 0.5, (np.median(err_pf), err_pf.max())
    assert grid._h_key[0] is None  # keyed by measurement_key: one evaluation of h for all steps


@pytest.mark.parametrize("name", ["grid", "particle", "particle-regularised"])
def test_the_gate_keeps_valid_measurements_from_a_multimodal_posterior(name):
    """With the 5-sigma gate on, no measurement of the growth benchmark is rejected (the
    posterior predictive mixes the two sign modes); an outlier far from every mode is."""
    model, xs, zs = _growth_data(n_steps=100, seed=4)
    f = make_estimator(
        name,
        model,
        GaussianPrior([0.0], [[5.0]]),
        grid_size=(901,),
        grid_bounds=([-45.0], [45.0]),
        n_particles=5000,
        rng=3,
        gate_sigma=5.0,
    )
    for k, z in enumerate(zs, start=1):
        f.predict(k, 1.0)
        f.update(np.array([z]), u=k)
    assert f.counters.n_rejected_gate == 0 and f.counters.n_channels_gated == 0
    f.predict(len(zs) + 1, 1.0)
    out = f.update(np.array([1e4]))
    assert out.reason == "gated" and f.counters.n_rejected_gate == 1


def test_gate_p_value_of_a_two_mode_posterior_keeps_the_minor_mode():
    """Posterior 99 % near x = 0, 1 % near x = 10 (z = x, R = 0.01): a measurement z = 10 is
    13 sd from the moment-matched Gaussian predictive (mean 0.1, sd 1.0) -- the old gate rejected
    it -- but its posterior predictive p-value is about 0.01 (the minor mode's weight): kept."""
    model = StateSpaceModel(
        ("x",), (None,), lambda x, u, dt: x, lambda x, u: x, R=0.01, process_noise=0.0
    )
    from workbench.estimation import GridAxis, GridBayesFilter

    f = GridBayesFilter(model, [GridAxis("x", -5.0, 15.0, 2001)], gate_sigma=5.0)
    x = f.nodes(0)
    lp = np.logaddexp(
        np.log(0.99) - 0.5 * (x / 0.05) ** 2, np.log(0.01) - 0.5 * ((x - 10) / 0.05) ** 2
    )
    f.set_log_prior(lp)
    zhat, var = f._predictive(None)
    assert abs(10.0 - zhat) / np.sqrt(var + 0.01) > 9.0  # the moment gate would reject
    p = f.predictive_pvalue(np.array([10.0]))[0]
    assert 0.005 < p < 0.011
    out = f.update(np.array([10.0]))
    assert out.accepted and f.counters.n_channels_gated == 0
    np.testing.assert_allclose(f.estimate().mean, [10.0], atol=0.01)
