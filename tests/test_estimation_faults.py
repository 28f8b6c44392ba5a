"""Fault injection: every filter keeps running, flags what it rejected, and recovers."""

import numpy as np
import pytest

from workbench.estimation.faults import FaultSpec, plan_faults, suspect_sensors
from workbench.estimation.grid import GridAxis, GridBayesFilter
from workbench.estimation.particle import ParticleFilter, ParticleOptions
from workbench.estimation.statespace import StateSpaceModel
from workbench.estimation.ukf import UnscentedFilter
from workbench.params import ParameterError

K = 200
R = np.diag([0.04, 0.04, 0.04, 0.04])


def _sensors(x):
    """Five 'sensor pressures' linear in the two states (rows of x); the channels are
    their adjacent differences, as in Eq. 5.18."""
    x = np.atleast_2d(x)
    a, b = x[:, 0], x[:, 1]
    return np.stack([a + b, 0.5 * b, -2.0 * a + 0.2 * b, 0.3 * a - b, 0.0 * a + 0.4], axis=1)


def _model():
    """Two states, four difference channels of five sensors; the truth is static."""

    def h(x, u):
        p = _sensors(x)
        return p[:, :-1] - p[:, 1:]

    return StateSpaceModel(
        ("a", "b"),
        (None, None),
        lambda x, u, dt: x,
        h,
        R,
        [1e-4, 1e-4],
        translation=lambda u, dt: np.zeros(2),
    )


TRUTH = np.array([0.8, -0.9])


GATE = 5.0  # the vortex-street problems' gate; generic filters have none by default


def _filters(model):
    rng = np.random.default_rng(1)
    return {
        "grid": GridBayesFilter(
            model, [GridAxis("a", -2, 2, 161), GridAxis("b", -2, 2, 161)], gate_sigma=GATE
        ),
        "ukf": UnscentedFilter(model, np.zeros(2), np.eye(2), gate_sigma=GATE),
        "particle": ParticleFilter(
            model,
            rng.uniform(-2, 2, (2000, 2)),
            rng,
            ParticleOptions(regularise=True),
            gate_sigma=GATE,
        ),
    }


def _run(f, model, plan, seed=2):
    rng = np.random.default_rng(seed)
    z_clean = model.measurement(TRUTH[None], None)[0] + rng.standard_normal((K, 4)) * 0.2
    z, delivered = plan.apply_all(z_clean, np.repeat(_sensors(TRUTH), K, axis=0))
    for k in range(K):
        f.predict(None, 0.05)
        if delivered[k]:
            f.update(z[k])
    return f.estimate()


def test_fault_plan_accounting():
    plan = plan_faults(
        1000,
        R,
        FaultSpec(nan_fraction=0.1, drop_fraction=0.05, outlier_fraction=0.1),
        np.random.default_rng(0),
    )
    assert not np.any(plan.nan_steps & ~plan.delivered)
    assert not np.any(plan.outlier_steps & (plan.nan_steps | ~plan.delivered))
    offs = plan.outlier_offset[plan.outlier_steps]
    np.testing.assert_allclose(np.abs(offs).sum(axis=1), 10 * 0.2)  # one channel, 10 sd
    assert 60 < plan.nan_steps.sum() < 140 and 20 < (~plan.delivered).sum() < 80
    with pytest.raises(
        ParameterError, match=r"dead_sensor must be in \[0, 4\] for 4 difference channels"
    ):
        plan_faults(10, R, FaultSpec(dead_sensor=5), np.random.default_rng(0))
    with pytest.raises(ParameterError, match="needs the 5 true sensor pressures of step 3"):
        plan_faults(10, R, FaultSpec(dead_sensor=2, dead_from=3), np.random.default_rng(0)).apply(
            3, np.zeros(4)
        )


@pytest.mark.parametrize("sensor", [0, 2, 4])
def test_dead_sensor_corrupts_exactly_the_channels_it_feeds(sensor):
    """The corrupted differences equal those of the sensor vector with p_s replaced by the
    stuck reading (independent construction), for an end and an interior sensor."""
    plan = plan_faults(
        6,
        R,
        FaultSpec(dead_sensor=sensor, dead_from=2, dead_reading=-0.3),
        np.random.default_rng(0),
    )
    p = _sensors(np.array([0.8, -0.9]))[0]
    z = p[:-1] - p[1:]
    p_dead = p.copy()
    p_dead[sensor] = -0.3
    np.testing.assert_allclose(plan.apply(1, z, p), z)  # before it dies
    np.testing.assert_allclose(plan.apply(4, z, p), p_dead[:-1] - p_dead[1:], atol=1e-14)
    changed = np.flatnonzero(np.abs(plan.apply(4, z, p) - z) > 1e-12)
    assert tuple(changed) == plan.dead_channels == {0: (0,), 2: (1, 2), 4: (3,)}[sensor]


def test_suspect_sensors_from_gating():
    assert suspect_sensors([0, 90, 95, 1], 100) == [2]  # channels 1 and 2: the sensor between them
    assert suspect_sensors([0, 0, 0, 80], 100) == [4]  # last channel alone: the end sensor
    assert suspect_sensors([3, 0, 0, 1], 100) == []
    with pytest.raises(ParameterError, match="threshold"):
        suspect_sensors([0, 0], 10, threshold=1.5)
    with pytest.raises(ParameterError, match="fault kind must be one of"):
        FaultSpec.of_kind("gremlins")


@pytest.mark.parametrize("name", ["grid", "ukf", "particle"])
@pytest.mark.parametrize("kind", ["nan", "drop", "outlier", "dead_sensor"])
def test_filters_survive_flag_and_recover(name, kind):
    model = _model()
    f = _filters(model)[name]
    spec = FaultSpec.of_kind(kind, fraction=0.15, dead_sensor=2, dead_from=K // 2)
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
        # sensor 2 reads 0 instead of -2 a + 0.2 b = -1.78: channels 1 and 2 are off by
        # -/+1.78 (8.9 sd of a channel, beyond the 5-sigma gate once converged);
        # both are gated from then on, channels 0 and 3 carry the estimate
        n_dead = K - K // 2
        assert c.channel_gated[1] >= 0.9 * n_dead and c.channel_gated[2] >= 0.9 * n_dead
        assert c.channel_gated[0] + c.channel_gated[3] <= 0.05 * K
        assert suspect_sensors(c.channel_gated, n_dead) == [2]
    # recovered: the estimate is as good as without faults (within 4 posterior sd)
    sd = np.sqrt(np.diag(est.cov))
    assert np.all(np.abs(est.mean - TRUTH) < 4 * sd + 0.01), (est.mean, sd)


@pytest.mark.parametrize("name", ["grid", "ukf", "particle"])
def test_bad_measurements_are_refused_or_counted(name):
    """Wrong length: a clear error naming z (every filter); non-finite: update skipped,
    prior kept, counted."""
    model = _model()
    f = _filters(model)[name]
    with pytest.raises(
        ParameterError, match=r"z must be a measurement vector of length 4 \(got shape \(3,\)\)"
    ):
        f.update(np.zeros(3))
    before = f.estimate().mean.copy()
    out = f.update(np.full(4, np.nan))
    assert not out.accepted and out.reason == "nonfinite"
    assert f.counters.n_skipped_nonfinite == 1
    np.testing.assert_array_equal(f.estimate().mean, before)
    # one non-finite channel: the others are used, the bad one counted
    out = f.update(np.array([np.inf, 0.0, 0.0, 0.0]))
    assert out.accepted and not out.used[0] and f.counters.n_channels_nonfinite == 5


def test_problem_bad_inputs_name_the_parameter():
    from problems import estimator_benchmark as bench
    from problems import vortex_street_tracking as vst
    from workbench.params import from_mapping

    for P in (bench.EstimatorBenchmarkParams, vst.VortexStreetTrackingParams):
        for bad in (0.0, -49.0):
            with pytest.raises(ParameterError, match=rf"R_p must be > 0 and finite \(got {bad}\)"):
                from_mapping(P, {"R_p": bad})
    with pytest.raises(ParameterError, match="dead_reading must be a number, not NaN"):
        from_mapping(bench.EstimatorBenchmarkParams, {"dead_reading": float("nan")})
    with pytest.raises(ParameterError, match="dead_reading"):
        from_mapping(bench.EstimatorBenchmarkParams, {"dead_reading": float("inf")})
    with pytest.raises(ParameterError, match="dead_sensor must be >= 0"):
        from_mapping(bench.EstimatorBenchmarkParams, {"dead_sensor": -1})
    with pytest.raises(ParameterError, match="process_noise.q_phi"):
        from_mapping(vst.VortexStreetTrackingParams, {"process_noise": {"q_phi": -1.0}})
