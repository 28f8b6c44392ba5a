"""SIGINT / SIGTERM for a whole run: honoured at once, never lost, never half-written.

:func:`signals_handled` (what the ``workbench`` CLI runs every command in)
turns SIGINT into :class:`Interrupted` (a ``KeyboardInterrupt``) with exit
code 130 and SIGTERM into one with exit code 143.  Three layers make the
interrupt stick whatever the running code does with the exception:

* the signal is *recorded*; :func:`check` (called by every sweep between
  results and by the runner around each solve) raises it again, so an
  interrupt that a library turned into an ordinary error -- CasADi reports a
  ``KeyboardInterrupt`` raised inside an integrator as ``CV_RHSFUNC_FAIL``,
  which a caller may treat as a failed solve -- still ends the run;
* a deadline: :data:`GRACE_S` seconds after the first signal the process
  stops the sweep workers and exits with the signal's code, whatever the
  main thread is doing;
* :func:`deferred` wraps the commit of results (the atomic writes): a signal
  arriving there is honoured right after the commit, so files are whole.

Outside :func:`signals_handled` nothing is installed (library use keeps the
interpreter's own handlers); :func:`check` is then a no-op.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator

__all__ = ["GRACE_S", "Interrupted", "signals_handled", "check", "deferred", "hold",
           "received", "add_cleanup"]

#: Seconds a run gets to unwind after the first SIGINT/SIGTERM before it is ended hard
#: (workers killed, ``os._exit``); the whole stop stays within 2 s.
GRACE_S = 1.0

#: Longest a commit (:func:`deferred`) may hold the hard deadline back, s.
MAX_COMMIT_S = 10.0

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """The run received SIGINT or SIGTERM.

    Attributes
    ----------
    signum : int
        The signal.
    exit_code : int
        ``128 + signum``: 130 for SIGINT, 143 for SIGTERM.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _State:
    def __init__(self):
        self.active = False
        self.received: int | None = None
        self.deferring = 0
        self.cleanups: list[Callable[[], None]] = []


_state = _State()


def received() -> int | None:
    """The first signal received inside :func:`signals_handled`, or ``None``."""
    return _state.received


def add_cleanup(fn: Callable[[], None]) -> Callable[[], None]:
    """Register ``fn`` to run before a hard exit at the deadline; returns an unregister."""
    _state.cleanups.append(fn)

    def remove():
        with contextlib.suppress(ValueError):
            _state.cleanups.remove(fn)
    return remove


def check() -> None:
    """Raise :class:`Interrupted` if a signal was received (outside a commit)."""
    if _state.received is not None and not _state.deferring:
        raise Interrupted(_state.received)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold signals back while results are committed; honour them right after."""
    check()
    _state.deferring += 1
    try:
        yield
    finally:
        _state.deferring -= 1
    check()


def hold() -> None:
    """From now on only record signals (the process is about to exit by itself)."""
    _state.deferring += 1


def _hard_exit(signum: int) -> None:
    time.sleep(GRACE_S)
    waited = 0.0
    while _state.deferring and waited < MAX_COMMIT_S:
        time.sleep(0.02)
        waited += 0.02
    for fn in list(_state.cleanups):
        with contextlib.suppress(BaseException):
            fn()
    with contextlib.suppress(BaseException):
        sys.stderr.write(f"interrupted by {signal.Signals(signum).name}; stopped\n")
        sys.stderr.flush()
    os._exit(128 + signum)


def _handler(signum, frame):  # noqa: ARG001 - signal API
    if _state.received is None:
        _state.received = signum
        threading.Thread(target=_hard_exit, args=(signum,), name="workbench-deadline",
                         daemon=True).start()
    if not _state.deferring:
        raise Interrupted(signum)


@contextlib.contextmanager
def signals_handled() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for the duration of a run (main thread only).

    A SIGINT that is ignored when the run starts (inherited ``SIG_IGN``) stays ignored.
    """
    if _state.active or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _SIGNALS}
    _state.active, _state.received, _state.deferring = True, None, 0
    try:
        for s in _SIGNALS:
            # A SIGINT ignored by whoever started us (a shell's background job) stays
            # ignored, as Python itself does at start-up.
            if not (s == signal.SIGINT and previous[s] == signal.SIG_IGN):
                signal.signal(s, _handler)
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _state.active = False
        _state.received = None
