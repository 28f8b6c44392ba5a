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

:func:`held` only records signals for a moment (the CLI parses its command
line and learns which result files it owns under it), and :func:`adopt`
takes over a signal that arrived before the handlers existed (the console
entry, :mod:`workbench.__main__`, records them from its first line).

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

__all__ = [
    "GRACE_S",
    "Interrupted",
    "signals_handled",
    "check",
    "deferred",
    "held",
    "hold",
    "adopt",
    "received",
    "add_cleanup",
]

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
        self.deferring = 0  # inside deferred(): the deadline waits for the commit
        self.holding = 0  # inside held(): signals are only recorded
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
    if _state.received is not None and not (_state.deferring or _state.holding):
        raise Interrupted(_state.received)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Only record signals inside the block (no :class:`Interrupted` is raised there).

    Whoever leaves the block honours a recorded signal at its next :func:`check`.
    Unlike :func:`deferred` it does not hold the deadline back: keep it short.
    """
    _state.holding += 1
    try:
        yield
    finally:
        _state.holding -= 1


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


def _record(signum: int) -> None:
    if _state.received is None:
        _state.received = signum
        threading.Thread(
            target=_hard_exit, args=(signum,), name="workbench-deadline", daemon=True
        ).start()


def _handler(signum, frame):  # noqa: ARG001 - signal API
    _record(signum)
    if not (_state.deferring or _state.holding):
        raise Interrupted(signum)


def adopt(signum: int | None) -> None:
    """Take ``signum``, received before the handlers were installed, as received now.

    Inside :func:`signals_handled` only (elsewhere a no-op); the next
    :func:`check` raises it, and the deadline runs from now.
    """
    if signum is not None and _state.active:
        _record(int(signum))


@contextlib.contextmanager
def signals_handled() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for the duration of a run (main thread only).

    A SIGINT that is ignored when the run starts (inherited ``SIG_IGN``) stays ignored.
    """
    if _state.active or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _SIGNALS}
    previous_hook = sys.unraisablehook
    _state.active, _state.received, _state.deferring, _state.holding = True, None, 0, 0

    def unraisable(info):
        # Raised where Python cannot propagate it (an at-fork callback of a starting
        # worker, a __del__): already recorded, so not worth a traceback on stderr.
        if not isinstance(info.exc_value, Interrupted):
            previous_hook(info)

    try:
        sys.unraisablehook = unraisable
        for s in _SIGNALS:
            # A SIGINT ignored by whoever started us (a shell's background job) stays
            # ignored, as Python itself does at start-up.
            if not (s == signal.SIGINT and previous[s] == signal.SIG_IGN):
                signal.signal(s, _handler)
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        sys.unraisablehook = previous_hook
        _state.active = False
        _state.received = None
