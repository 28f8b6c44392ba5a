"""The sweep function: same results serially, on processes and on a dask cluster."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from workbench.sweeps import ExecutorSpecError, SerialExecutor, run_sweep


def _mc_mean(item):
    """A seeded Monte Carlo batch: the kind of worker every sweep runs."""
    seed, n, mu = item
    rng = np.random.default_rng(seed)
    return float(rng.normal(mu, 1.0, size=n).mean())


def _fail_on_three(x):
    if x == 3:
        raise ValueError("item 3 is bad")
    return x


ITEMS = [(seed, 2000, mu) for seed, mu in zip(range(12), np.linspace(-1, 1, 12))]


def test_serial_and_processes_agree_in_order():
    serial = run_sweep(_mc_mean, ITEMS, executor="serial", progress=False)
    procs = run_sweep(_mc_mean, ITEMS, executor="processes:2", progress=False, chunksize=5)
    assert serial == procs  # bitwise: the same seeded work in the same order
    assert len(serial) == 12
    # And the values are the seeded batch means, close to mu within 5 standard errors.
    assert np.all(np.abs(np.array(serial) - np.linspace(-1, 1, 12)) < 5 / np.sqrt(2000))


def test_partial_and_executor_instance():
    fn = functools.partial(pow, 2)
    assert run_sweep(fn, range(5), executor=SerialExecutor(), progress=False) == [1, 2, 4, 8, 16]


def test_worker_exception_propagates():
    with pytest.raises(ValueError, match="item 3 is bad"):
        run_sweep(_fail_on_three, range(6), executor="processes:2", progress=False)


def test_empty_and_bad_specs():
    assert run_sweep(_mc_mean, [], executor="serial") == []
    with pytest.raises(ExecutorSpecError, match="unknown executor 'gpu'"):
        run_sweep(_mc_mean, ITEMS, executor="gpu", progress=False)
    with pytest.raises(ExecutorSpecError, match=r"N of .processes:N. must be an integer in \[1, "):
        run_sweep(_mc_mean, ITEMS, executor="processes:0", progress=False)
    with pytest.raises(ValueError, match="chunksize must be an integer >= 1"):
        run_sweep(_mc_mean, ITEMS, executor="serial", chunksize=0)


def test_env_variable_selects_cluster(monkeypatch):
    monkeypatch.setenv("WORKBENCH_CLUSTER", "serial")
    assert run_sweep(_mc_mean, ITEMS[:2], progress=False) == [_mc_mean(i) for i in ITEMS[:2]]


def test_dask_local_cluster_matches_local_run():
    distributed = pytest.importorskip("distributed")
    local = run_sweep(_mc_mean, ITEMS, executor="serial", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = run_sweep(_mc_mean, ITEMS, executor=cluster.scheduler_address,
                           progress=False, chunksize=3)
    assert remote == local
