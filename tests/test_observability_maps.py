"""Short-term maps (Fig. 5.5) as batched evaluations: batched = per point, tiles on
processes = serial, batched ν = per-point indices, batched graph = CVODES evaluator."""

import math
from functools import partial

import numpy as np
import pytest

from workbench.observability import observability_indices, unobservability_indices
from workbench.observability.evaluator import GramianError
from workbench.observability.foil_setup import (
    FoilObservabilitySetup,
    map_tiles,
    short_term_evaluator,
    short_term_gramian,
    short_term_nu_map,
    short_term_nu_rows,
    short_term_nu_tile,
)
from workbench.params import ParameterError
from workbench.sweeps import run_sweep

SETUP = FoilObservabilitySetup()


def random_points(rng, k):
    return np.column_stack(
        [rng.uniform(-math.pi, math.pi, k), rng.uniform(-0.25, 0.08, k), np.full(k, SETUP.gamma)]
    )


def test_batched_gramians_equal_per_point_on_random_points():
    g = short_term_gramian(SETUP, 0.1)
    X0 = random_points(np.random.default_rng(15), 40)
    Wb = g.batch(X0, [0.0])
    for k in range(X0.shape[0]):
        Wk = g.gramian(X0[k], [0.0])
        assert np.max(np.abs(Wb[k] - Wk)) <= 1e-10 * np.max(np.abs(Wk))


def test_batched_graph_equals_per_point_cvodes_evaluator():
    """The batched RK4 graph vs the adaptive CVODES evaluator (the per-point method the
    maps used before), same Gauss–Legendre rule: equal to the integrator tolerance."""
    ev = short_term_evaluator(SETUP, 0.1)
    X0 = random_points(np.random.default_rng(7), 12)
    Wb = short_term_gramian(SETUP, 0.1).batch(X0, [0.0])
    S = SETUP.output_scale(ev.n_outputs)
    for k in range(X0.shape[0]):
        try:
            We = ev.exact(X0[k], [0.0], state_scale=SETUP.state_scale, output_scale=S)
        except GramianError:
            assert not np.all(np.isfinite(Wb[k]))
            continue
        assert np.linalg.norm(Wb[k] - We) <= 1e-9 * np.linalg.norm(We)


def test_batched_indices_equal_per_point_indices():
    rng = np.random.default_rng(3)
    W = short_term_gramian(SETUP, 0.1).batch(random_points(rng, 30), [0.0])
    W = np.concatenate([W, [np.diag([1.0, 0.0, 2.0]), np.zeros((3, 3)), np.full((3, 3), np.nan)]])
    nu = unobservability_indices(W)
    ref = np.array([observability_indices(w).nu for w in W])
    assert np.array_equal(np.isnan(nu), np.isnan(ref)) and np.array_equal(
        np.isinf(nu), np.isinf(ref)
    )
    ok = np.isfinite(ref)
    assert np.allclose(nu[ok], ref[ok], rtol=1e-12, atol=0)
    assert np.isinf(nu[-3]) and np.isinf(nu[-2]) and np.isnan(nu[-1])
    with pytest.raises(ParameterError, match=r"W must be a stack of square matrices"):
        unobservability_indices(np.eye(3))


def test_tiled_map_on_processes_equals_serial():
    phis = np.linspace(-math.pi, math.pi, 14, endpoint=False)
    y_v = np.linspace(-0.25, 0.08, 11)
    tiles = map_tiles(phis, y_v.size, 40)  # 3 rows per tile: 5 tiles, the last short
    assert [t.size for t in tiles] == [3, 3, 3, 3, 2]
    worker = partial(short_term_nu_tile, setup=SETUP, y_v=y_v)
    parallel = np.vstack(run_sweep(worker, tiles, executor="processes:2", progress=False))
    serial = np.vstack(run_sweep(worker, tiles, executor="serial", progress=False))
    whole = short_term_nu_map(SETUP, phis, y_v)
    assert parallel.shape == (14, 11)
    assert np.array_equal(parallel, serial, equal_nan=True)
    assert np.array_equal(whole, serial, equal_nan=True)
    assert np.array_equal(short_term_nu_rows(SETUP, phis[4], y_v), whole[4], equal_nan=True)


def test_tiled_map_on_a_dask_cluster_equals_serial():
    """The same tiles on a real dask.distributed.LocalCluster (two worker processes on
    127.0.0.1) through run_sweep's scheduler-address executor: bit-for-bit the serial map."""
    distributed = pytest.importorskip("distributed")
    phis = np.linspace(-math.pi, math.pi, 10, endpoint=False)
    y_v = np.linspace(-0.25, 0.08, 9)
    tiles = map_tiles(phis, y_v.size, 27)  # 3 rows per tile: 4 tiles, the last short
    assert [t.size for t in tiles] == [3, 3, 3, 1]
    worker = partial(short_term_nu_tile, setup=SETUP, y_v=y_v)
    serial = np.vstack(run_sweep(worker, tiles, executor="serial", progress=False))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            # the work really is spread over both worker processes
            pids = set(client.run(lambda: __import__("os").getpid()).values())
        remote = run_sweep(worker, tiles, executor=cluster.scheduler_address, progress=False)
    assert len(pids) == 2
    cluster_map = np.vstack(remote)
    assert cluster_map.shape == (10, 9) and np.isfinite(cluster_map).sum() > 60
    assert np.array_equal(cluster_map, serial, equal_nan=True)
    assert np.array_equal(short_term_nu_map(SETUP, phis, y_v), serial, equal_nan=True)


def test_long_term_batch_equals_per_path_cvodes():
    """Fig. 5.4: the batched RK4 gramians of several closed loops vs CVODES along each.

    The path through the vortices (A0 = 9 cm, nu ~ 4e-8 s) is the sensitive one:
    there CVODES at its default tolerance 1e-10 is itself off by 1.6e-5, so the
    reference is CVODES at 1e-13."""
    from workbench.models.foil import FoilDynamicsParams, SinusoidalReference, dynamics_function
    from workbench.observability import GramianEvaluator, sampled_rule
    from workbench.observability.foil_horizon import ESTIMATED, plant_output, plant_state_scale
    from workbench.observability.foil_setup import long_term_gramian, long_term_nu_batch

    dyn = FoilDynamicsParams(b=1.5)
    refs = [
        SinusoidalReference(A0, p0, -0.5 * SETUP.h)
        for A0, p0 in ((0.09, math.pi / 2), (0.04, 2.0), (0.0, 0.0), (0.11, -0.8))
    ]
    nu, runs = long_term_nu_batch(SETUP, dyn, refs)
    ev = GramianEvaluator(
        dynamics_function(dyn),
        plant_output(SETUP),
        sampled_rule(SETUP.period, 20.0, 80),
        abstol=1e-13,
        reltol=1e-13,
    )
    blk = np.ix_(ESTIMATED, ESTIMATED)
    for k, (ref, run) in enumerate(zip(refs, runs)):
        x0 = [run.phi[0], run.y_v[0], run.y_dot[0], SETUP.gamma]
        W = ev.exact(
            x0,
            run.alpha[:80, None],
            state_scale=plant_state_scale(SETUP),
            output_scale=SETUP.output_scale(3),
        )[blk]
        assert nu[k] == pytest.approx(observability_indices(W).nu, rel=1e-6)
        assert nu[k] == pytest.approx(long_term_gramian(SETUP, dyn, ref)["indices"].nu, rel=1e-4)
