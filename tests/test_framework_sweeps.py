"""The sweep function: same results serially, on processes and on a dask cluster.

The cluster tests run a real ``distributed.LocalCluster`` on 127.0.0.1 (two
single-threaded worker processes): results agree with a local run, and a sweep
that stops early -- a failing task, or SIGINT of the process that runs it --
cancels its queued tasks on the cluster (none starts afterwards, the scheduler
holds none), while the tasks already executing run to their end (dask cannot
stop them, see ``ClusterExecutor``).
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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


#: Worker threads of the test cluster: at most this many tasks execute at once.
CLUSTER_SLOTS = 2


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=CLUSTER_SLOTS,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as c:
        yield c


@pytest.fixture
def observer(cluster):
    """A second client of the cluster, to look at its scheduler."""
    import distributed

    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        yield client


def _scheduled_tasks(client, wait_s: float = 5.0) -> dict:
    """The scheduler's tasks that are not done (waiting, queued, processing), after
    giving released ones up to ``wait_s`` to be forgotten."""

    def live(dask_scheduler):
        return {
            str(k): ts.state
            for k, ts in dask_scheduler.tasks.items()
            if ts.state not in ("memory", "erred", "released", "forgotten")
        }

    t0 = time.monotonic()
    while (tasks := client.run_on_scheduler(live)) and time.monotonic() - t0 < wait_s:
        time.sleep(0.1)
    return tasks


def _mark_and_sleep(item):
    """Leave a marker when the task STARTS; item -1 seconds fails at once."""
    folder, i, seconds = item
    Path(folder, f"started-{i:02d}").touch()
    if seconds < 0:
        raise ValueError(f"item {i} fails")
    time.sleep(seconds)
    return i


def _started(folder: Path) -> set[str]:
    return {p.name for p in folder.glob("started-*")}


def test_dask_local_cluster_matches_local_run(cluster):
    local = run_sweep(_mc_mean, ITEMS, executor="serial", progress=False)
    remote = run_sweep(
        _mc_mean, ITEMS, executor=cluster.scheduler_address, progress=False, chunksize=3
    )
    assert remote == local


def test_failed_sweep_cancels_its_queued_tasks_on_the_cluster(cluster, observer, tmp_path):
    """Through an executor the caller holds (the client outlives the sweep): a failing
    task stops the sweep, and the other tasks queued on the cluster never start."""
    import distributed

    from workbench.sweeps import ClusterExecutor

    items = [(str(tmp_path), 0, -1)] + [(str(tmp_path), i, 1.0) for i in range(1, 16)]
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        ex = ClusterExecutor(client)
        with pytest.raises(ValueError, match="item 0 fails"):
            run_sweep(_mark_and_sleep, items, executor=ex, progress=False)
        assert ex.n_pending == 0
        time.sleep(0.3)  # the cancel reaches the workers; a task takes 1 s
        at_cancel = _started(tmp_path)
        time.sleep(2.5)  # > the duration of a task that was executing at the cancel
        after = _started(tmp_path)
        assert _scheduled_tasks(observer) == {}
        # The client is still connected: still, no queued task ran on.
        assert after == at_cancel, (at_cancel, after)
        assert len(after) <= 1 + 2 * CLUSTER_SLOTS, after  # of 16 (a full run: all 16)
        # The executor still works for the next sweep.
        assert run_sweep(_mc_mean, ITEMS[:3], executor=ex, progress=False) == [
            _mc_mean(i) for i in ITEMS[:3]
        ]


SWEEP_ON_CLUSTER = """
import os, sys, time
from pathlib import Path

def mark_and_sleep(item):
    folder, i = item
    Path(folder, f"started-{i:02d}").touch()
    time.sleep(1.0)
    return i

from workbench.sweeps import interrupts, run_sweep
try:
    with interrupts.signals_handled():
        run_sweep(mark_and_sleep, [(sys.argv[2], i) for i in range(20)], executor=sys.argv[1],
                  progress=False)
except interrupts.Interrupted as exc:  # what the CLI does (workbench.cli.console_main):
    print(f"{exc}; stopped", file=sys.stderr, flush=True)
    os._exit(exc.exit_code)  # no interpreter teardown (distributed's takes 1-3 s under load)
"""


def test_interrupted_sweep_leaves_no_queued_task_on_the_cluster(cluster, observer, tmp_path):
    """SIGINT of a process running a sweep on the cluster: exit 130 within 2 s, and of the
    queued tasks none starts afterwards; only the ones executing at the signal finish."""
    proc = subprocess.Popen(
        [sys.executable, "-c", SWEEP_ON_CLUSTER, cluster.scheduler_address, str(tmp_path)],
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        t0 = time.monotonic()
        while not _started(tmp_path) and time.monotonic() - t0 < 60:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.02)
        time.sleep(0.3)
        t_sig = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        err = proc.communicate(timeout=30)[1].decode()
        assert proc.returncode == 130, err
        assert time.monotonic() - t_sig < 2.0
        assert "interrupted by SIGINT" in err and "Traceback" not in err, err
        time.sleep(0.3)
        at_exit = _started(tmp_path)
        time.sleep(2.5)
        after = _started(tmp_path)
        assert after == at_exit, (at_exit, after)
        assert len(after) <= 2 * CLUSTER_SLOTS, after  # of 20
        assert _scheduled_tasks(observer) == {}
    finally:
        if proc.poll() is None:
            proc.kill()
