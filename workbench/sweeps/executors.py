"""Where sweeps run: one strict spec syntax, local pools that stop at once, dask clusters.

Executor specs (``--executor``, ``WORKBENCH_CLUSTER``, ``RunContext.executor``):

* ``"serial"`` -- in this process;
* ``"processes"`` or ``"processes:N"`` -- a local pool of ``N`` worker
  processes (default: the number of cores; ``1 <= N <=`` :data:`MAX_WORKERS`);
* ``"SCHEME://HOST[:PORT]"`` with a dask.distributed scheme (:data:`DASK_SCHEMES`),
  e.g. ``"tcp://127.0.0.1:8786"`` -- a dask scheduler, which must answer
  within :data:`CONNECT_TIMEOUT_S` seconds; sweeps run there through a
  :class:`ClusterExecutor`, whose queued tasks are cancelled on the cluster
  when a sweep stops early.

Anything else is an :class:`ExecutorSpecError` listing these forms; a
scheduler that does not answer is a :class:`ClusterUnreachableError`.  Both
are user errors (the CLI exits with status 2).
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import socket
import threading
import weakref
from collections.abc import Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_for
from dataclasses import dataclass
from typing import Any, Literal

from workbench.sweeps import interrupts
from workbench.sweeps.workers import init_worker

__all__ = [
    "ENV_CLUSTER",
    "DASK_SCHEMES",
    "CONNECT_TIMEOUT_S",
    "MAX_WORKERS",
    "VALID_FORMS",
    "ExecutorSpecError",
    "ClusterUnreachableError",
    "ExecutorSpec",
    "SerialExecutor",
    "WorkerPool",
    "ClusterExecutor",
    "parse_executor_spec",
    "make_executor",
    "cancel_futures",
]

#: Environment variable naming the default executor (usually a dask scheduler address).
ENV_CLUSTER = "WORKBENCH_CLUSTER"

#: URL schemes of dask.distributed communication backends.
DASK_SCHEMES = ("tcp", "tls", "ucx", "inproc", "ws", "wss")

#: Seconds a dask scheduler gets to answer before the run is refused.
CONNECT_TIMEOUT_S = 1.5

#: Largest local pool (``processes:N``).
MAX_WORKERS = max(64, 4 * (os.cpu_count() or 1))

#: The accepted forms, quoted in every spec error.
VALID_FORMS = (
    "'serial', 'processes', 'processes:N' (1 <= N <= {max_workers}) or a dask "
    "scheduler address 'SCHEME://HOST:PORT' (SCHEME one of {schemes}), e.g. "
    "'tcp://127.0.0.1:8786'"
).format(max_workers=MAX_WORKERS, schemes=", ".join(DASK_SCHEMES))

#: Seconds a killed local worker gets to be reaped.
KILL_JOIN_S = 1.0


class ExecutorSpecError(ValueError):
    """An executor specification is not one of the accepted forms."""


class ClusterUnreachableError(ConnectionError):
    """No dask scheduler answered at the given address in time."""


@dataclass(frozen=True)
class ExecutorSpec:
    """A parsed executor spec.

    Attributes
    ----------
    kind : {"serial", "processes", "dask"}
    workers : int or None
        Pool size of ``processes`` (``None``: the number of cores).
    address : str or None
        Scheduler address of ``dask``.
    source : str
        Where the spec came from (``--executor``, ``WORKBENCH_CLUSTER``), for messages.
    """

    kind: Literal["serial", "processes", "dask"]
    workers: int | None = None
    address: str | None = None
    source: str = "executor"

    @property
    def text(self) -> str:
        if self.kind == "dask":
            return self.address
        return self.kind if self.workers is None else f"{self.kind}:{self.workers}"


_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+)(?::(\d+))?$")


def parse_executor_spec(spec: str | ExecutorSpec, *, source: str = "executor") -> ExecutorSpec:
    """Parse an executor spec strictly (see the module docstring).

    Raises
    ------
    ExecutorSpecError
        Not one of the accepted forms; the message lists them.
    """
    if isinstance(spec, ExecutorSpec):
        return spec
    if not isinstance(spec, str):
        raise ExecutorSpecError(
            f"{source} must be a string or an Executor (got {spec!r}); valid forms: {VALID_FORMS}"
        )
    if spec == "serial":
        return ExecutorSpec("serial", source=source)
    if spec == "processes":
        return ExecutorSpec("processes", source=source)
    if spec.startswith("processes:"):
        n = spec.partition(":")[2]
        if not re.fullmatch(r"[0-9]+", n) or not 1 <= int(n) <= MAX_WORKERS:
            raise ExecutorSpecError(
                f"{source} {spec!r}: N of 'processes:N' must be an integer in [1, {MAX_WORKERS}]"
            )
        return ExecutorSpec("processes", workers=int(n), source=source)
    scheme, sep, rest = spec.partition("://")
    if sep:
        if scheme not in DASK_SCHEMES:
            raise ExecutorSpecError(
                f"{source} {spec!r}: unknown scheme {scheme!r}; valid forms: {VALID_FORMS}"
            )
        m = _HOST_PORT.match(rest)
        if scheme != "inproc" and (
            m is None or (m.group(2) is not None and not 1 <= int(m.group(2)) <= 65535)
        ):
            raise ExecutorSpecError(
                f"{source} {spec!r}: expected {scheme}://HOST:PORT with a port in [1, 65535]"
            )
        return ExecutorSpec("dask", address=spec, source=source)
    hint = ""
    if _HOST_PORT.match(spec) and ":" in spec:
        hint = f" (a dask scheduler address needs its scheme: 'tcp://{spec}')"
    raise ExecutorSpecError(f"unknown {source} {spec!r}{hint}; valid forms: {VALID_FORMS}")


class SerialExecutor(Executor):
    """Runs each submitted call immediately in the calling process."""

    def submit(self, fn, /, *args, **kwargs):  # noqa: D102 - Executor API
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the future carries it to the caller
            fut.set_exception(exc)
        return fut


_LIVE_POOLS: weakref.WeakSet = weakref.WeakSet()


class WorkerPool(ProcessPoolExecutor):
    """A local process pool whose workers never outlive the run.

    Workers start with :func:`workbench.sweeps.workers.init_worker` (SIGINT
    ignored, parent-death watch); :meth:`kill` stops them at once instead of
    waiting for running tasks, which is what leaving :func:`make_executor`
    on an exception does.
    """

    def __init__(self, max_workers: int | None = None):
        super().__init__(max_workers=max_workers, initializer=init_worker, initargs=(os.getpid(),))
        _LIVE_POOLS.add(self)

    def kill(self) -> None:
        """Cancel pending work, SIGKILL every worker and reap it."""
        procs = list((getattr(self, "_processes", None) or {}).values())
        for p in procs:
            with contextlib.suppress(Exception):
                p.kill()
        self.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(KILL_JOIN_S)
        _LIVE_POOLS.discard(self)


def _kill_live_pools() -> None:
    for pool in list(_LIVE_POOLS):
        pool.kill()


interrupts.add_cleanup(_kill_live_pools)


_LIVE_CLUSTER_EXECUTORS: weakref.WeakSet = weakref.WeakSet()


class ClusterExecutor(Executor):
    """Sweep tasks on a connected ``distributed.Client``, cancellable on the cluster.

    :meth:`submit` returns a :class:`concurrent.futures.Future` (what
    :func:`~workbench.sweeps.run_sweep` and ``as_completed`` wait on) for a
    task submitted with ``pure=False``: its key is its own, shared with no
    other client, so cancelling it touches nobody else's work.
    :meth:`cancel` cancels a sweep's unfinished tasks on the cluster in one
    ``client.cancel`` message, so its queued tasks never start, also when
    the client outlives the sweep (an executor you hold yourself).

    What no client can do: stop a task that is already *executing* on a
    worker.  dask runs it in a worker thread to its end (there is no safe way
    to interrupt a thread, and killing the worker would also kill other
    clients' tasks); its result is then dropped.  A stopped sweep therefore
    costs the cluster at most one task duration per busy worker thread.

    Parameters
    ----------
    client : distributed.Client
        A connected client; the executor never closes it.
    """

    def __init__(self, client):
        self.client = client
        self._tasks: dict[Future, Any] = {}  # unfinished: our future -> its dask future
        self._lock = threading.Lock()
        _LIVE_CLUSTER_EXECUTORS.add(self)

    def submit(self, fn, /, *args, **kwargs):  # noqa: D102 - Executor API
        fut: Future = Future()
        task = self.client.submit(fn, *args, pure=False, **kwargs)
        with self._lock:
            self._tasks[fut] = task
        fut.add_done_callback(self._cancelled_by_caller)
        task.add_done_callback(functools.partial(self._settle, fut))
        return fut

    @property
    def n_pending(self) -> int:
        """Tasks submitted and neither finished nor cancelled."""
        with self._lock:
            return len(self._tasks)

    def _settle(self, fut: Future, task) -> None:
        """Carry a finished dask task's outcome to its future (dask's callback thread)."""
        with self._lock:
            if self._tasks.pop(fut, None) is None:
                return  # cancelled by us meanwhile
        with contextlib.suppress(Exception):  # the future may have been cancelled just now
            if task.status == "finished":
                try:
                    value = task.result()
                except BaseException as exc:  # the data was lost (a worker died)
                    fut.set_exception(exc)
                else:
                    fut.set_result(value)
            elif task.status == "error":
                fut.set_exception(task.exception().with_traceback(task.traceback()))
            else:  # cancelled on the cluster (another client, a scheduler restart)
                fut.cancel()
                fut.set_running_or_notify_cancel()  # wakes wait() / as_completed()

    def _cancelled_by_caller(self, fut: Future) -> None:
        if fut.cancelled():
            self.cancel([fut])

    def cancel(self, futures) -> int:
        """Cancel ``futures`` (from :meth:`submit`) and their unfinished tasks on the cluster.

        One ``client.cancel`` message for all of them.

        Returns
        -------
        int
            How many tasks were still unfinished and are now cancelled.
        """
        futures = list(futures)
        with self._lock:
            tasks = [self._tasks.pop(f) for f in futures if f in self._tasks]
        for f in futures:
            f.cancel()
        if tasks:
            with contextlib.suppress(Exception):  # a closing client takes its tasks with it
                self.client.cancel(tasks)
        return len(tasks)

    def cancel_pending(self) -> int:
        """Cancel every unfinished task of this executor (see :meth:`cancel`)."""
        with self._lock:
            futures = list(self._tasks)
        return self.cancel(futures)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Cancel (``cancel_futures``) or wait for (``wait``) the unfinished tasks."""
        if cancel_futures:
            self.cancel_pending()
        if wait:
            with self._lock:
                futures = list(self._tasks)
            wait_for(futures)
        _LIVE_CLUSTER_EXECUTORS.discard(self)


def cancel_futures(executor: Executor, futures) -> None:
    """Cancel a stopped sweep's futures: on a :class:`ClusterExecutor` in one message, else each."""
    if isinstance(executor, ClusterExecutor):
        executor.cancel(futures)
    else:
        for fut in futures:
            fut.cancel()


def _cancel_cluster_tasks() -> None:
    for ex in list(_LIVE_CLUSTER_EXECUTORS):
        ex.cancel_pending()


interrupts.add_cleanup(_cancel_cluster_tasks)


#: Port of a dask scheduler address given without one.
DEFAULT_SCHEDULER_PORT = 8786


def _probe(spec: ExecutorSpec) -> None:
    """Fail fast, before importing distributed, when no scheduler can be there.

    Nothing listening is refused at once; for ``tcp://`` a dask scheduler also
    sends its handshake as soon as it accepts, so a server that accepts and
    stays silent is refused after :data:`CONNECT_TIMEOUT_S`.
    """
    scheme, _, rest = spec.address.partition("://")
    if scheme not in ("tcp", "tls", "ws", "wss"):
        return
    m = _HOST_PORT.match(rest)
    host = m.group(1).strip("[]")
    port = int(m.group(2) or DEFAULT_SCHEDULER_PORT)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S) as sock:
            if scheme == "tcp" and not sock.recv(1):
                raise ConnectionResetError(0, "closed without a handshake")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        if isinstance(exc, TimeoutError) or "timed out" in str(exc):
            raise ClusterUnreachableError(
                f"{spec.source} {spec.address}: no dask scheduler answered within "
                f"{CONNECT_TIMEOUT_S:g} s; start one (dask scheduler) or run locally with "
                "--executor processes"
            ) from None
        raise ClusterUnreachableError(
            f"{spec.source} {spec.address}: cannot reach a dask scheduler ({reason}); start "
            "one (dask scheduler) or run locally with --executor processes"
        ) from None


def _connect(spec: ExecutorSpec):
    """A connected ``distributed.Client``, or :class:`ClusterUnreachableError` within seconds.

    ``Client(timeout=...)`` bounds the TCP connect but not the handshake: a server
    that accepts and never speaks hangs it.  So the client is built in a helper
    thread that gets :data:`CONNECT_TIMEOUT_S`; one that answers later is closed.
    """
    _probe(spec)
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - depends on the install
        raise ExecutorSpecError(
            f"{spec.source} {spec.address!r} needs dask.distributed: pip install '.[cluster]'"
        ) from None
    outcome: dict = {}
    abandoned = threading.Event()

    def build():
        try:
            client = Client(spec.address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except BaseException as exc:  # OSError/TimeoutError, or whatever a bad address gives
            outcome["error"] = exc
            return
        outcome["client"] = client
        if abandoned.is_set():
            with contextlib.suppress(Exception):
                client.close(timeout=KILL_JOIN_S)

    helper = threading.Thread(target=build, name="workbench-dask-connect", daemon=True)
    helper.start()
    helper.join(CONNECT_TIMEOUT_S)
    if "client" in outcome:
        return outcome["client"]
    abandoned.set()
    if "client" in outcome:  # it answered just now
        return outcome["client"]
    exc = outcome.get("error")
    reason = (
        f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
        if exc is not None
        else "the handshake did not complete"
    )
    raise ClusterUnreachableError(
        f"{spec.source} {spec.address}: no dask scheduler answered within "
        f"{CONNECT_TIMEOUT_S:g} s ({reason}); start one (dask scheduler) or run locally "
        "with --executor processes"
    )


@contextlib.contextmanager
def make_executor(spec: str | ExecutorSpec | Executor | None = None) -> Iterator[Executor]:
    """Context manager yielding an executor for ``spec`` (see the module docstring).

    ``None`` reads ``WORKBENCH_CLUSTER``, else local processes.  An
    ``Executor`` passed in is yielded as is and not shut down.  Leaving on an
    exception (an interrupt, a worker error) kills a local pool's workers and
    cancels a cluster's queued tasks (:class:`ClusterExecutor`) instead of
    waiting for them.
    """
    if isinstance(spec, Executor):
        yield spec
        return
    if spec is None:
        env = os.environ.get(ENV_CLUSTER)
        spec = parse_executor_spec(env, source=ENV_CLUSTER) if env else ExecutorSpec("processes")
    spec = parse_executor_spec(spec)
    if spec.kind == "serial":
        yield SerialExecutor()
    elif spec.kind == "processes":
        pool = WorkerPool(max_workers=spec.workers)
        try:
            yield pool
        except BaseException:
            pool.kill()
            raise
        pool.shutdown(wait=True)
        _LIVE_POOLS.discard(pool)
    else:
        client = _connect(spec)
        executor = ClusterExecutor(client)
        try:
            yield executor
        except BaseException:
            executor.cancel_pending()
            raise
        finally:
            executor.shutdown(wait=False)
            with contextlib.suppress(Exception):
                client.close(timeout=KILL_JOIN_S)
