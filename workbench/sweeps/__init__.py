"""The one sweep function of the workbench, over any ``concurrent.futures.Executor``.

Every parameter sweep (perturbation analyses, Monte Carlo batches,
bifurcation maps, observability maps, estimator benchmarks) calls
:func:`run_sweep`. Where it runs is a separate choice (strict spec syntax,
:mod:`workbench.sweeps.executors`):

* ``"serial"`` — in this process (debugging, tiny sweeps);
* ``"processes"`` or ``"processes:N"`` — a local process pool (the default,
  ``N`` = number of cores), whose workers ignore SIGINT, are killed at once
  when the sweep is interrupted and never outlive the process that started
  them (:mod:`workbench.sweeps.workers`);
* a dask scheduler address such as ``"tcp://127.0.0.1:8786"`` — a
  ``dask.distributed`` cluster (``pip install '.[cluster]'``), which must
  answer within ``CONNECT_TIMEOUT_S``; a stopped sweep cancels its queued
  tasks there (:class:`ClusterExecutor`);
* ``None`` — the ``WORKBENCH_CLUSTER`` environment variable if set, else
  local processes;
* or an ``Executor`` instance you manage yourself.

Results come back in input order whatever the executor, so a sweep gives the
same numbers locally and on a cluster (workers must seed their own
``numpy.random.Generator`` from the item, never from global state).  Inside
:func:`workbench.sweeps.interrupts.signals_handled` (every CLI run) a
SIGINT/SIGTERM stops the sweep between two results at the latest.

Importing this package is cheap (the console script imports
:mod:`workbench.sweeps.interrupts` before its signal handlers exist): the
executor machinery (:mod:`concurrent.futures`, :mod:`multiprocessing`,
sockets) is loaded on first use of one of its names.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from workbench.sweeps import interrupts

if TYPE_CHECKING:  # pragma: no cover
    from concurrent.futures import Executor

    from workbench.sweeps.executors import ExecutorSpec

#: Names re-exported from :mod:`workbench.sweeps.executors`, imported on first access.
_EXECUTOR_NAMES = (
    "ENV_CLUSTER",
    "DASK_SCHEMES",
    "CONNECT_TIMEOUT_S",
    "ClusterUnreachableError",
    "ExecutorSpec",
    "ExecutorSpecError",
    "SerialExecutor",
    "WorkerPool",
    "ClusterExecutor",
    "make_executor",
    "parse_executor_spec",
)

__all__ = [*_EXECUTOR_NAMES, "run_sweep"]


def __getattr__(name: str) -> Any:
    if name in _EXECUTOR_NAMES:
        value = getattr(importlib.import_module("workbench.sweeps.executors"), name)
        globals()[name] = value  # later look-ups are plain attribute reads
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


def run_sweep(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    executor: str | ExecutorSpec | Executor | None = None,
    desc: str | None = None,
    progress: bool = True,
    chunksize: int = 1,
) -> list:
    """Map ``fn`` over ``items`` on an executor; results in input order.

    Parameters
    ----------
    fn : callable
        Picklable (a module-level function or ``functools.partial`` of one).
    items : iterable
        Inputs; each is passed as the single argument of ``fn`` (chunks of
        ``chunksize`` items are sent to a worker together).
    executor : str, ExecutorSpec, Executor or None
        See :func:`make_executor`.
    desc : str, optional
        Progress-bar label.
    progress : bool
        Show a tqdm progress bar.
    chunksize : int
        Items per task (>= 1); larger chunks amortise scheduling overhead.

    Returns
    -------
    list
        ``[fn(item) for item in items]``, computed on the executor. The first
        exception raised by a worker is re-raised here, and so is an
        interrupt; either way the sweep's other tasks are cancelled first (a
        local pool's workers are killed; a cluster's queued tasks are
        cancelled there in one message, see :class:`ClusterExecutor`).
    """
    from concurrent.futures import as_completed

    from tqdm.auto import tqdm

    from workbench.sweeps.executors import cancel_futures, make_executor

    if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
        raise ValueError(f"chunksize must be an integer >= 1 (got {chunksize!r})")
    items = list(items)
    interrupts.check()
    if not items:
        return []
    chunks = [items[i : i + chunksize] for i in range(0, len(items), chunksize)]
    results: list = [None] * len(chunks)
    with make_executor(executor) as ex:
        futures = {}
        try:
            for k, chunk in enumerate(chunks):
                futures[ex.submit(_apply_chunk, fn, chunk)] = k
            with tqdm(
                total=len(items), desc=desc, disable=not progress, leave=False, dynamic_ncols=True
            ) as bar:
                for fut in as_completed(futures):
                    interrupts.check()
                    k = futures[fut]
                    results[k] = fut.result()
                    bar.update(len(chunks[k]))
        except BaseException:
            cancel_futures(ex, list(futures))
            raise
    interrupts.check()
    return [r for chunk in results for r in chunk]


def _apply_chunk(fn: Callable[[Any], Any], chunk: list) -> list:
    return [fn(item) for item in chunk]
