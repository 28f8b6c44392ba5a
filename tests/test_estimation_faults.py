"""Fault injection: every filter keeps running, flags what it rejected, and recovers."""

import numpy as np
import pytest

from workbench.estimation.faults import FaultSpec, plan_faults
from workbench.estimation.grid import GridAxis, GridBayesFilter
from workbench.estimation.particle import ParticleFilter, ParticleOptions
from workbench.estimation.statespace import StateSpaceModel
from workbench.estimation.ukf import UnscentedFilter
from workbench.params import ParameterError

K = 200
R = np.diag([0.04, 0.04, 0.04])


def _model():
    """Two states, three linear-ish channels; the truth is static."""
    def h(x, u):
        return np.stack([x[:, 0] + 0.5 * x[:, 1], x[:, 1], x[:, 0] - x[:, 1]], axis=1)

    return StateSpaceModel(("a", "b"), (None, None), lambda x, u, dt: x, h, R, [1e-4, 1e-4],
                           translation=lambda u, dt: np.zeros(2))


TRUTH = np.array([0.8, -0.9])


def _filters(model):
    rng = np.random.default_rng(1)
    return {
        "grid": GridBayesFilter(model, [GridAxis("a", -2, 2, 161), GridAxis("b", -2, 2, 161)]),
        "ukf": UnscentedFilter(model, np.zeros(2), np.eye(2)),
        "particle": ParticleFilter(model, rng.uniform(-2, 2, (2000, 2)), rng,
                                   ParticleOptions(n_particles=2000, regularise=True)),
    }


def _run(f, model, plan, seed=2):
    rng = np.random.default_rng(seed)
    z_clean = model.measurement(TRUTH[None], None)[0] + rng.standard_normal((K, 3)) * 0.2
    z, delivered = plan.apply_all(z_clean)
    for k in range(K):
        f.predict(None, 0.05)
        if delivered[k]:
            f.update(z[k])
    return f.estimate()


def test_fault_plan_accounting():
    plan = plan_faults(1000, R, FaultSpec(nan_fraction=0.1, drop_fraction=0.05, outlier_fraction=0.1),
                       np.random.default_rng(0))
    assert not np.any(plan.nan_steps & ~plan.delivered)
    assert not np.any(plan.outlier_steps & (plan.nan_steps | ~plan.delivered))
    offs = plan.outlier_offset[plan.outlier_steps]
    np.testing.assert_allclose(np.abs(offs).sum(axis=1), 10 * 0.2)  # one channel, 10 sd
    assert 60 < plan.nan_steps.sum() < 140 and 20 < (~plan.delivered).sum() < 80
    with pytest.raises(ParameterError, match=r"dead_channel must be in \[0, 2\]"):
        plan_faults(10, R, FaultSpec(dead_channel=5), np.random.default_rng(0))
    with pytest.raises(ParameterError, match="fault kind must be one of"):
        FaultSpec.of_kind("gremlins")


@pytest.mark.parametrize("name", ["grid", "ukf", "particle"])
@pytest.mark.parametrize("kind", ["nan", "drop", "outlier", "dead_sensor"])
def test_filters_survive_flag_and_recover(name, kind):
    model = _model()
    f = _filters(model)[name]
    spec = FaultSpec.of_kind(kind, fraction=0.15, dead_channel=2, dead_from=K // 2)
    plan = plan_faults(K, R, spec, np.random.default_rng(3))
    est = _run(f, model, plan)
    c = f.counters
    assert np.all(np.isfinite(est.mean))
    if kind == "nan":
        assert c.n_skipped_nonfinite == plan.nan_steps.sum() > 0
    if kind == "drop":
        assert c.n_update == K - (~plan.delivered).sum() < K
    if kind == "outlier":
        # a 10-sigma outlier lies beyond the 5-sigma gate once the filter has converged
        late = plan.outlier_steps.copy()
        late[:20] = False
        assert c.n_channels_gated >= late.sum() > 0
    if kind == "dead_sensor":
        # channel 2 reads 0 instead of a - b = 1.7 (8.5 sigma): gated from then on
        assert c.n_channels_gated >= 0.9 * (K - K // 2)
    # recovered: the estimate is as good as without faults (within 4 posterior sd)
    sd = np.sqrt(np.diag(est.cov))
    assert np.all(np.abs(est.mean - TRUTH) < 4 * sd + 0.01), (est.mean, sd)
