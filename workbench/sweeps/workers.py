"""What every local sweep worker process does first: never outlive the run.

:func:`init_worker` is the initializer of :class:`~workbench.sweeps.executors.WorkerPool`.
A worker

* ignores SIGINT: Ctrl-C in a terminal reaches the whole process group, and
  the parent alone decides how to stop (it kills its workers);
* asks Linux to SIGKILL it when its parent dies (``prctl(PR_SET_PDEATHSIG)``),
  so a SIGKILL of the CLI leaves no worker behind, even one busy in C code;
* runs a watchdog thread that polls its parent pid every
  :data:`PARENT_POLL_S` seconds and exits when it changes (the portable
  fallback where ``prctl`` does not exist).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["PARENT_POLL_S", "init_worker", "set_parent_death_signal"]

#: Period of the watchdog's parent check, s.
PARENT_POLL_S = 0.25

_PR_SET_PDEATHSIG = 1


def set_parent_death_signal(signum: int = signal.SIGKILL) -> bool:
    """Have the kernel send ``signum`` to this process when its parent dies (Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != ppid:
            os._exit(1)


def init_worker(parent_pid: int) -> None:
    """Initializer of every local worker process (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    set_parent_death_signal(signal.SIGKILL)
    ppid = os.getppid()
    try:
        os.kill(parent_pid, 0)  # the run may have died before this worker started
    except ProcessLookupError:
        os._exit(1)
    except PermissionError:
        pass
    threading.Thread(
        target=_watch_parent, args=(ppid,), name="workbench-parent-watch", daemon=True
    ).start()
