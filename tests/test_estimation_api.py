"""The general estimation API: models of any dimension, priors, the factory and its registry,
and the bad inputs each refuses (naming the argument)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from workbench.estimation import (
    ESTIMATORS,
    BoxPrior,
    EstimatorSpec,
    GaussianPrior,
    LogDensityPrior,
    PriorBox,
    StateSpaceModel,
    estimator_names,
    make_estimator,
    register_estimator,
)
from workbench.estimation.registry import estimator_spec
from workbench.estimation.statespace import value_key
from workbench.params import ParameterError

TWO_PI = 2 * np.pi


def _scalar_walk(**noise):
    noise = noise or {"process_noise": 0.1}
    return StateSpaceModel(("x",), (None,), lambda x, u, dt: x, lambda x, u: x, R=1.0, **noise)


def test_the_contract_names_are_registered():
    for name in (
        "grid",
        "grid-moving",
        "ukf",
        "particle",
        "particle-regularised",
        "grid-tempered",
        "grid-cell",
        "grid-moving-cell",
        "grid-fine",
        "particle-progressive",
    ):
        assert name in ESTIMATORS
    assert "ukf-local" not in ESTIMATORS  # needs the truth: special
    assert "ukf-local" in estimator_names(include_special=True)
    assert estimator_spec("ukf-local").requires == ("truth",)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_every_estimator_builds_for_a_1d_model_and_agrees_with_kalman_on_one_step(name):
    """Prior N(0, 1), Q = 0.1, R = 1, z = 1: the Kalman posterior is N(1.1/2.1, 1.1/2.1)."""
    model = _scalar_walk()
    f = make_estimator(
        name,
        model,
        GaussianPrior([0.0], [[1.0]]),
        rng=np.random.default_rng(3),
        grid_size=(801,),
        grid_bounds=([-8.0], [8.0]),
        n_particles=20000,
    )
    f.predict(None, 1.0)
    out = f.update(np.array([1.0]))
    assert out.accepted
    e = f.estimate()
    k = 1.1 / 2.1
    family = estimator_spec(name).family
    if (
        name == "mhe"
    ):  # the grid-started MHE is its grid initialiser until the posterior concentrates
        family = estimator_spec("grid-moving-cell").family
    # grid: discretisation (d = 0.02 -> d^2/12 on the variance); particles: MC error
    # (sd / sqrt(ESS), ESS >= N/2 -> 0.01 sd, 6 of them); tempered/cell change the likelihood;
    # optimisation (the MHE, its measurement and transition traced): linear least squares, exact
    tol = {"grid": 2e-3, "gaussian": 1e-12, "particle": 0.06, "optimisation": 1e-9}[family]
    if name == "grid-tempered":
        k_t = 1.1 / (1.1 + 4.0)  # R inflated 4x
        np.testing.assert_allclose(e.mean, [k_t], atol=tol)
    else:
        np.testing.assert_allclose(e.mean, [k], atol=tol * np.sqrt(k))
        np.testing.assert_allclose(e.cov, [[k]], rtol=max(tol, 3e-3) * 3)


def test_ukf_local_needs_the_truth_and_uses_it():
    model = _scalar_walk()
    with pytest.raises(ParameterError, match=r"estimator 'ukf-local' needs \['truth'\]"):
        make_estimator("ukf-local", model, GaussianPrior([0.0], [[1.0]]))
    f = make_estimator(
        "ukf-local", model, GaussianPrior([0.0], [[1.0]]), truth=[2.0], local_prior_sd=[1e-6]
    )
    np.testing.assert_allclose(f.estimate().mean, [2.0], atol=1e-4)


def test_box_prior_periodic_components_come_from_the_model():
    model = StateSpaceModel(
        ("phi", "y"),
        (TWO_PI, None),
        lambda x, u, dt: x,
        lambda x, u: x,
        R=np.eye(2),
        diffusion=[0.0, 0.0],
    )
    box = BoxPrior([None, -1.0], [None, 3.0]).resolve(model)
    lo, hi = box.bounds()
    np.testing.assert_allclose(lo, [-np.pi, -1.0])
    np.testing.assert_allclose(hi, [np.pi, 3.0])
    x, lw = box.sample(20000, np.random.default_rng(0))
    assert np.all((x[:, 0] >= -np.pi) & (x[:, 0] < np.pi) & (x[:, 1] >= -1) & (x[:, 1] <= 3))
    np.testing.assert_allclose(np.exp(lw).sum(), 1.0)
    mean, cov = box.moments()
    np.testing.assert_allclose(np.diag(cov), [TWO_PI**2 / 12, 16 / 12])
    np.testing.assert_allclose(mean[1], 1.0)
    # the density integrates to one over the box
    assert np.isclose(np.exp(box.log_density(np.array([[0.0, 0.0]])))[0], 1 / (TWO_PI * 4))
    assert box.log_density(np.array([[0.0, 3.5]]))[0] == -np.inf
    # an arc across the cut on a periodic component
    arc = BoxPrior([3.0, -1.0], [-3.0, 3.0]).resolve(model)
    inside = arc.contains(np.array([[np.pi - 0.05, 0.0], [0.0, 0.0]]))
    assert inside.tolist() == [True, False]
    # the legacy vortex-street box converts to the same thing
    legacy = PriorBox(-0.25, 0.15, 0.02, 0.10).to_box_prior()
    np.testing.assert_allclose(legacy.upper[1:], [0.15, 0.10])
    assert np.isnan(legacy.lower[0])


def test_gaussian_and_log_density_priors_start_every_family_at_the_same_density():
    """A correlated 2-D Gaussian prior, given as GaussianPrior and as a log-density on a box:
    the grid's node density, the particles' moments and the UKF's start agree with it."""
    model = StateSpaceModel(
        ("a", "b"),
        (None, None),
        lambda x, u, dt: x,
        lambda x, u: x,
        R=np.eye(2),
        process_noise=np.zeros((2, 2)),
    )
    mean, cov = np.array([0.3, -0.2]), np.array([[0.5, 0.3], [0.3, 0.4]])
    ref = multivariate_normal(mean, cov)
    box = ([-5.0, -5.0], [5.0, 5.0])
    for prior in (GaussianPrior(mean, cov), LogDensityPrior(ref.logpdf, *box)):
        g = make_estimator("grid", model, prior, grid_size=(101, 101), grid_bounds=box)
        e = g.estimate()
        d = 10.0 / 101  # cell width: 101 cells over [-5, 5]
        np.testing.assert_allclose(e.mean, mean, atol=1e-6)
        np.testing.assert_allclose(e.cov, cov + np.eye(2) * d**2 / 12, atol=1e-6)
        u = make_estimator("ukf", model, prior)
        np.testing.assert_allclose(u.estimate().mean, mean, atol=2e-3)
        np.testing.assert_allclose(u.estimate().cov, cov, atol=5e-3)
        pf = make_estimator("particle", model, prior, n_particles=40000, rng=1)
        np.testing.assert_allclose(pf.estimate().mean, mean, atol=0.02)
        np.testing.assert_allclose(pf.estimate().cov, cov, atol=0.03)


def test_registration_hook():
    calls = []

    def build(req):
        calls.append(req)
        return make_estimator("ukf", req.model, req.prior)

    spec = EstimatorSpec(
        "test-custom", build, summary="a test spec", family="gaussian", options=("horizon",)
    )
    register_estimator(spec, replace=True)
    try:
        assert "test-custom" in ESTIMATORS
        f = make_estimator("test-custom", _scalar_walk(), GaussianPrior([0.0], [[1.0]]), horizon=5)
        assert calls[-1].options == {"horizon": 5} and calls[-1].prior.periods == (None,)
        f.predict(None, 1.0)
        with pytest.raises(ParameterError, match="already registered"):
            register_estimator(EstimatorSpec("test-custom", build))
        with pytest.raises(
            ParameterError, match=r"unknown option\(s\) \['horizn'\] for estimator 'test-custom'"
        ):
            make_estimator("test-custom", _scalar_walk(), GaussianPrior([0.0], [[1.0]]), horizn=5)
    finally:
        from workbench.estimation import registry

        registry._SPECS.pop("test-custom", None)
    assert "test-custom" not in ESTIMATORS


def test_measurement_cache_key_compares_inputs_by_value():
    a = np.arange(2000.0)
    b = a.copy()
    b[1000] += 1.0
    assert repr(a) == repr(b)  # why repr could not be the key
    assert value_key(a) != value_key(b) and value_key(a) == value_key(a.copy())
    assert value_key(3) == value_key(3) and value_key(3) != value_key(4)
    unhashable = {"k": 1}
    assert value_key(unhashable) != value_key(unhashable)  # never cached, never stale


# --------------------------------------------------------------------------- bad inputs
def test_process_noise_is_exactly_one_and_checked():
    h, f = (lambda x, u: x), (lambda x, u, dt: x)
    with pytest.raises(ParameterError, match="give exactly one of diffusion") as e:
        StateSpaceModel(("a", "b"), (None, None), f, h, np.eye(2))
    assert e.value.key == "process_noise"
    with pytest.raises(ParameterError, match="give exactly one of diffusion"):
        StateSpaceModel(
            ("a", "b"), (None, None), f, h, np.eye(2), diffusion=[1, 1], process_noise=np.eye(2)
        )
    with pytest.raises(
        ParameterError, match=r"process_noise must be 2x2, one row and column per state"
    ):
        StateSpaceModel(("a", "b"), (None, None), f, h, np.eye(2), process_noise=np.eye(3))
    with pytest.raises(ParameterError, match="process_noise must be positive semi-definite"):
        StateSpaceModel(
            ("a", "b"), (None, None), f, h, np.eye(2), process_noise=[[1.0, 2.0], [2.0, 1.0]]
        )
    with pytest.raises(ParameterError, match="process_noise must be symmetric"):
        StateSpaceModel(
            ("a", "b"), (None, None), f, h, np.eye(2), process_noise=[[1.0, 0.5], [0.0, 1.0]]
        )
    with pytest.raises(ParameterError, match="process_noise must be finite"):
        StateSpaceModel(
            ("a", "b"), (None, None), f, h, np.eye(2), process_noise=[[np.nan, 0], [0, 1.0]]
        )
    m = StateSpaceModel(
        ("a", "b"),
        (None, None),
        f,
        h,
        np.eye(2),
        process_noise=lambda dt: np.array([[1.0, 2.0], [2.0, 1.0]]) * dt,
    )
    with pytest.raises(
        ParameterError, match=r"process_noise must be positive semi-definite .*dt = 0.5"
    ):
        m.process_cov(0.5)
    # a singular (semi-definite) Q is a legitimate noise-free direction
    m = StateSpaceModel(
        ("a", "b"), (None, None), f, h, np.eye(2), process_noise=[[1.0, 1.0], [1.0, 1.0]]
    )
    np.testing.assert_allclose(m.process_cov(0.3), [[1.0, 1.0], [1.0, 1.0]])


def test_factory_bad_inputs_name_the_argument():
    model = _scalar_walk()
    g = GaussianPrior([0.0], [[1.0]])
    cases = [
        (
            dict(prior=GaussianPrior([0.0, 0.0], np.eye(2))),
            "prior",
            r"prior has 2 components but the model has 1",
        ),
        (dict(name="grid"), "grid_bounds", r"needs a box: give grid_bounds"),
        (dict(grid_bounds=([-np.inf], [1.0])), "grid_bounds", r"grid_bounds on x must be finite"),
        (dict(grid_bounds=([2.0], [1.0])), "grid_bounds", r"lower < upper"),
        (
            dict(grid_bounds=([0.0, 1.0], [1.0, 2.0])),
            "grid_bounds",
            r"grid_bounds must give 1 lower",
        ),
        (dict(grid_size=(10, 10)), "grid_size", r"grid_size must have 1 entries"),
        (dict(grid_size=(1,)), "grid_size", r"grid_size must be >= 2"),
        (dict(n_particles=1, name="particle"), "n_particles", r"n_particles must be >= 2"),
        (dict(rng="seed"), "rng", r"rng must be a numpy.random.Generator"),
        (dict(name="kalman"), "name", r"estimator must be one of 'grid'"),
        (
            dict(tempering=2.0),
            "tempering",
            r"unknown option\(s\) \['tempering'\] for estimator 'ukf'",
        ),
    ]
    for kw, key, pattern in cases:
        args = {"name": "ukf", "prior": g, **kw}
        name, prior = args.pop("name"), args.pop("prior")
        with pytest.raises(ParameterError, match=pattern) as e:
            make_estimator(name, model, prior, **args)
        assert e.value.key == key, (kw, e.value.key)
    with pytest.raises(ParameterError, match="prior must be a BoxPrior"):
        make_estimator("ukf", model, (0.0, 1.0))
    with pytest.raises(ParameterError, match="cov must be positive definite"):
        GaussianPrior([0.0], [[-1.0]])
    with pytest.raises(ParameterError, match=r"box bounds must be finite"):
        BoxPrior([0.0], [np.inf])
    with pytest.raises(ParameterError, match=r"component 0 is not periodic"):
        BoxPrior([None], [None]).resolve(model)
