"""Interrupting a real run: SIGINT, SIGTERM and SIGKILL at random (seeded) moments.

The run is ``workbench solve zebrafish-escape --quick`` on two local worker
processes (its Monte Carlo batches run there) with ``--json``.  Each moment is
drawn either in the start-up (imports, parameter checks) or while the sweep
workers are alive.  After SIGINT / SIGTERM the CLI must exit with 130 / 143
within 2 s, leave no process of its session alive, and leave no partial JSON
(no file at all, and no temporary file) -- unless the signal came after the
commit began, when the JSON must be whole.  After SIGKILL of the CLI no worker
may be alive 2 s later.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

#: The deadline of the issue: the run and its workers stop within this, s.
STOP_S = 2.0

RUN = ["solve", "zebrafish-escape", "--quick", "--executor", "processes:2", "--no-progress"]

#: Each test's seed and moments: (signal, phase); phase "startup" draws the moment in
#: the first seconds, "workers" a moment after the sweep workers appeared.
DEFAULT_MOMENTS = [(signal.SIGINT, "workers"), (signal.SIGTERM, "workers"),
                   (signal.SIGKILL, "workers"), (signal.SIGINT, "startup")]
SLOW_MOMENTS = [(s, ph) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
                for ph in ("startup", "workers", "workers")]


def _default_sigint() -> None:
    """The child starts with SIGINT's default disposition, as from an interactive shell
    (an xdist worker ignores SIGINT, and a run keeps an inherited ``SIG_IGN``)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _session_members(sid: int) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if p.pid != sid and os.getsid(p.pid) == sid and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except (psutil.Error, ProcessLookupError, PermissionError):
            continue
    return out


def _interrupt_once(tmp_path: Path, sig: int, phase: str, rng: np.random.Generator,
                    scale: float = 1.0) -> bool:
    """One interrupted run; False if it finished before the moment drawn (nothing checked)."""
    out = tmp_path / f"run-{sig}-{phase}-{rng.integers(1 << 30)}.json"
    cmd = [sys.executable, "-c", "from workbench.cli import console_main; console_main()",
           *RUN, "--json", str(out)]
    t_launch = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, cwd=tmp_path, preexec_fn=_default_sigint)
    try:
        if phase == "startup":
            time.sleep(rng.uniform(0.2, 0.2 + 2.3 * scale))
        else:
            while not _session_members(proc.pid):
                if proc.poll() is not None:
                    pytest.fail(f"the run ended before its workers started: {proc.returncode}")
                if time.monotonic() - t_launch > 120:
                    pytest.fail("no worker started within 120 s")
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 1.5 * scale))
        if proc.poll() is not None:  # the moment was drawn after the end of the run
            assert proc.returncode == 0 and json.loads(out.read_text())["problem"]
            return False
        members = _session_members(proc.pid)
        t_sig = time.monotonic()
        os.kill(proc.pid, sig)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"{signal.Signals(sig).name}: the CLI hung")
        stopped = time.monotonic() - t_sig
        err = err.decode(errors="replace")
        name = signal.Signals(sig).name
        if sig == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
        else:
            # 128+n from the handlers; -n only if it landed before the interpreter ran any
            # workbench code (the default disposition; the shell reports 128+n as well).
            assert proc.returncode in (128 + sig, -sig), (name, proc.returncode, err)
            assert stopped < STOP_S, (name, phase, stopped)
            if proc.returncode == 128 + sig:
                assert f"interrupted by {name}; stopped" in err, err
                assert "Traceback" not in err, err
        # No worker outlives the run (SIGKILL: the parent-death watch) ...
        deadline = t_sig + STOP_S
        while time.monotonic() < deadline and _session_members(proc.pid):
            time.sleep(0.05)
        alive = [(p.pid, p.name()) for p in _session_members(proc.pid)]
        assert not alive, (name, phase, members, alive)
        # ... and no partial or stale JSON: nothing, or (a signal during the commit) whole.
        leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(f".{out.name}.")]
        assert not leftovers, leftovers
        if out.exists():
            data = json.loads(out.read_text())
            assert data["problem"] == "zebrafish-escape" and data["quick"] is True
        return True
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in _session_members(proc.pid):
            p.kill()


def _interrupt_at(tmp_path: Path, moments, rng: np.random.Generator) -> None:
    for sig, phase in moments:
        # A moment drawn after the run's end (a fast machine) is drawn again, earlier.
        assert any(_interrupt_once(tmp_path, sig, phase, rng, scale=0.5 ** k)
                   for k in range(4)), (sig, phase)


def test_interrupts_at_random_moments(tmp_path):
    _interrupt_at(tmp_path, DEFAULT_MOMENTS, np.random.default_rng(20261217))


@pytest.mark.slow
def test_interrupts_at_many_random_moments(tmp_path):
    _interrupt_at(tmp_path, SLOW_MOMENTS, np.random.default_rng(12))


#: A sweep of long sleeps on local workers; ``{patch}`` runs before it.
SLEEPING_SWEEP = ("import os, sys, time\n{patch}"
                  "from workbench.sweeps import run_sweep\n"
                  "print(os.getpid(), flush=True)\n"
                  "run_sweep(time.sleep, [60] * {n}, executor='processes:{n}', progress=False)\n")


def _kill_parent_of_busy_workers(n: int, patch: str = "") -> None:
    """SIGKILL a process whose ``n`` pool workers are busy; none may be alive 2 s later."""
    proc = subprocess.Popen([sys.executable, "-c", SLEEPING_SWEEP.format(n=n, patch=patch)],
                            stdout=subprocess.PIPE, start_new_session=True)
    try:
        proc.stdout.readline()
        t0 = time.monotonic()
        while len(_session_members(proc.pid)) < n and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        assert len(_session_members(proc.pid)) >= n
        time.sleep(0.3)  # every worker is inside time.sleep(60) now
        proc.kill()
        t_kill = time.monotonic()
        proc.wait()
        while time.monotonic() - t_kill < STOP_S and _session_members(proc.pid):
            time.sleep(0.05)
        assert not _session_members(proc.pid)
    finally:
        for p in _session_members(proc.pid):
            p.kill()


def test_worker_dies_with_its_parent():
    """A pool worker of a SIGKILLed parent is gone within 2 s, even while busy in a task."""
    _kill_parent_of_busy_workers(2)


def test_watchdog_alone_stops_an_orphan():
    """Without prctl (other platforms), the watchdog thread notices the parent's death."""
    _kill_parent_of_busy_workers(1, patch="import workbench.sweeps.workers as w\n"
                                          "w.set_parent_death_signal = lambda signum=9: False\n")


def test_interrupt_swallowed_by_library_still_ends_the_run():
    """CasADi turns a KeyboardInterrupt raised in an integrator into a RuntimeError; a
    caller that treats it as a failed solve and carries on is still stopped."""
    script = (
        "import os, signal, sys, threading, time\n"
        "from workbench.sweeps import interrupts\n"
        "def work():\n"
        "    for _ in range(200):\n"
        "        try:\n"
        "            time.sleep(0.05)\n"
        "        except KeyboardInterrupt:\n"
        "            pass  # a library that swallows it\n"
        "    print('finished', flush=True)\n"
        "threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGTERM)).start()\n"
        "with interrupts.signals_handled():\n"
        "    work()\n")
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert res.returncode == 143
    assert b"finished" not in res.stdout
    assert b"interrupted by SIGTERM; stopped" in res.stderr
    assert time.monotonic() - t0 < 0.5 + STOP_S + 3.0  # start-up + the deadline


def test_interrupts_check_is_a_noop_outside_a_run():
    from workbench.sweeps import interrupts

    interrupts.check()  # nothing installed, nothing received: no error
    assert interrupts.received() is None


def test_an_inherited_ignored_sigint_stays_ignored():
    """A shell's background job ignores SIGINT; the run does not take that back."""
    from workbench.sweeps import interrupts

    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts.signals_handled():
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGINT, old)
