"""The one sweep function of the workbench, over any ``concurrent.futures.Executor``.

Every parameter sweep (perturbation analyses, Monte Carlo batches,
bifurcation maps, observability maps, estimator benchmarks) calls
:func:`run_sweep`. Where it runs is a separate choice:

* ``"serial"`` — in this process (debugging, tiny sweeps);
* ``"processes"`` or ``"processes:N"`` — a local process pool (the default,
  ``N`` = number of cores);
* a dask scheduler address such as ``"tcp://127.0.0.1:8786"`` — a
  ``dask.distributed`` cluster (``pip install '.[cluster]'``);
* ``None`` — the ``WORKBENCH_CLUSTER`` environment variable if set, else
  local processes;
* or an ``Executor`` instance you manage yourself.

Results come back in input order whatever the executor, so a sweep gives the
same numbers locally and on a cluster (workers must seed their own
``numpy.random.Generator`` from the item, never from global state).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any

__all__ = ["ENV_CLUSTER", "SerialExecutor", "make_executor", "run_sweep", "ExecutorSpecError"]

#: Environment variable naming the default dask scheduler address.
ENV_CLUSTER = "WORKBENCH_CLUSTER"


class ExecutorSpecError(ValueError):
    """An executor specification string is not understood."""


class SerialExecutor(Executor):
    """Runs each submitted call immediately in the calling process."""

    def submit(self, fn, /, *args, **kwargs):  # noqa: D102 - Executor API
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the future carries it to the caller
            fut.set_exception(exc)
        return fut


def _parse_processes(spec: str) -> int | None:
    if spec == "processes":
        return None
    _, _, n = spec.partition(":")
    try:
        workers = int(n)
    except ValueError:
        raise ExecutorSpecError(f"executor {spec!r}: expected 'processes:N' with an integer N >= 1") from None
    if workers < 1:
        raise ExecutorSpecError(f"executor {spec!r}: N must be >= 1 (got {workers})")
    return workers


@contextlib.contextmanager
def make_executor(spec: str | Executor | None = None) -> Iterator[Executor]:
    """Context manager yielding an executor for ``spec`` (see module docstring).

    An ``Executor`` passed in is yielded as is and not shut down.
    """
    if isinstance(spec, Executor):
        yield spec
        return
    if spec is None:
        spec = os.environ.get(ENV_CLUSTER) or "processes"
    if not isinstance(spec, str):
        raise ExecutorSpecError(f"executor must be a string or an Executor (got {spec!r})")
    if spec == "serial":
        yield SerialExecutor()
    elif spec == "processes" or spec.startswith("processes:"):
        with ProcessPoolExecutor(max_workers=_parse_processes(spec)) as ex:
            yield ex
    elif "://" in spec or ":" in spec:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - depends on the install
            raise ExecutorSpecError(
                f"executor {spec!r} needs dask.distributed: pip install '.[cluster]'") from None
        with Client(spec) as client:
            yield client.get_executor()
    else:
        raise ExecutorSpecError(
            f"unknown executor {spec!r}; use 'serial', 'processes', 'processes:N' "
            f"or a dask scheduler address like 'tcp://127.0.0.1:8786'")


def run_sweep(fn: Callable[[Any], Any], items: Iterable[Any], *,
              executor: str | Executor | None = None, desc: str | None = None,
              progress: bool = True, chunksize: int = 1) -> list:
    """Map ``fn`` over ``items`` on an executor; results in input order.

    Parameters
    ----------
    fn : callable
        Picklable (a module-level function or ``functools.partial`` of one).
    items : iterable
        Inputs; each is passed as the single argument of ``fn`` (chunks of
        ``chunksize`` items are sent to a worker together).
    executor : str, Executor or None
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
        exception raised by a worker is re-raised here.
    """
    from tqdm.auto import tqdm

    if not isinstance(chunksize, int) or chunksize < 1:
        raise ValueError(f"chunksize must be an integer >= 1 (got {chunksize!r})")
    items = list(items)
    if not items:
        return []
    chunks = [items[i:i + chunksize] for i in range(0, len(items), chunksize)]
    results: list = [None] * len(chunks)
    with make_executor(executor) as ex:
        futures = {ex.submit(_apply_chunk, fn, chunk): k for k, chunk in enumerate(chunks)}
        from concurrent.futures import as_completed

        with tqdm(total=len(items), desc=desc, disable=not progress, leave=False,
                  dynamic_ncols=True) as bar:
            try:
                for fut in as_completed(futures):
                    k = futures[fut]
                    results[k] = fut.result()
                    bar.update(len(chunks[k]))
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    return [r for chunk in results for r in chunk]


def _apply_chunk(fn: Callable[[Any], Any], chunk: list) -> list:
    return [fn(item) for item in chunk]
