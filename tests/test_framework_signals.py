"""Interrupting a real run: SIGINT, SIGTERM and SIGKILL at random (seeded) moments.

The runs are the installed ``workbench`` console script on two local worker
processes: ``solve zebrafish-escape --quick --json --plots`` (its Monte Carlo
batches run on the workers) and ``reproduce --only zebrafish-escape --quick
--out``.  Before each run an earlier run's results are planted at the paths it
is asked to write (a JSON, a tagged figure, a whole report), next to a user's
own files that are not the run's to touch.  Each moment is drawn in one of
three phases: ``start`` (the first few hundred ms: the interpreter, the
console entry, the CLI's imports), ``startup`` (the heavy imports and the
parameter checks) or ``workers`` (while the sweep workers are alive).

After SIGINT / SIGTERM the CLI must exit with 130 / 143 within 2 s, with one
``interrupted by SIG...; stopped`` line and no traceback, leave no process of
its session alive and no temporary file, and leave at each requested path
nothing or this run's whole result -- never the planted one (the report:
all four entries new, or none).  The one exception is a signal that ends the
interpreter before any workbench code ran (its default disposition, or a
KeyboardInterrupt in Python's own ``site`` start or the console script's
import line): then nothing of ours could act, and the planted files must be
exactly as they were; such a moment is drawn again, later.  After SIGKILL of
the CLI no worker may be alive 2 s later.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import psutil
import pytest

import workbench
from workbench.cli import REPORT_ENTRIES
from workbench.io import PNG_SOURCE_KEY, png_text, png_with_text

#: The deadline of the issue: the run and its workers stop within this, s.
STOP_S = 2.0

#: The installed console script (``python -m workbench`` where there is none).
_SCRIPT = Path(sys.executable).with_name("workbench")
ENTRY = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "workbench"]

PACKAGE_DIR = Path(workbench.__file__).resolve().parent

POOL = ["--quick", "--executor", "processes:2", "--no-progress"]

#: (signal, phase, command) of each test.  Phases: seconds after launch ("start",
#: "startup") or after the sweep workers appeared ("workers").
PHASES = {"start": (0.0, 0.3), "startup": (0.3, 2.5), "workers": (0.0, 1.5)}
DEFAULT_MOMENTS = [
    (signal.SIGINT, "workers", "solve"),
    (signal.SIGTERM, "workers", "reproduce"),
    (signal.SIGKILL, "workers", "solve"),
    (signal.SIGINT, "startup", "solve"),
    (signal.SIGINT, "start", "solve"),
    (signal.SIGTERM, "start", "reproduce"),
    (signal.SIGINT, "start", "reproduce"),
]
SLOW_MOMENTS = [
    (s, ph, cmd)
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
    for ph in ("start", "start", "startup", "workers", "workers")
    for cmd in ("solve", "reproduce")
]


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


def _png() -> bytes:
    """A valid 1x1 grey PNG."""

    def chunk(kind, data):
        return (
            len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")
        )

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", bytes([0, 0, 0, 1, 0, 0, 0, 1, 8, 0, 0, 0, 0]))
        + chunk(b"IDAT", zlib.compress(b"\x00\x80"))
        + chunk(b"IEND", b"")
    )


SOURCE = "workbench solve zebrafish-escape"
PLANTED = {"planted": "an earlier run"}


def _plant(root: Path, command: str) -> tuple[list[str], dict[Path, bytes]]:
    """An earlier run's results where this run will write, and a user's own files beside.

    Returns the run's arguments and every planted file with its content.
    """
    files: dict[Path, bytes] = {}
    if command == "solve":
        out, plots = root / "out.json", root / "plots"
        files[out] = json.dumps({"problem": "zebrafish-escape", **PLANTED}).encode()
        files[plots / "old_figure.png"] = png_with_text(_png(), PNG_SOURCE_KEY, SOURCE)
        files[plots / "users_own.png"] = _png()
        args = ["solve", "zebrafish-escape", *POOL, "--json", str(out), "--plots", str(plots)]
    else:
        rep = root / "report"
        files[rep / "results.json"] = json.dumps({"zebrafish-escape": PLANTED}).encode()
        files[rep / "report.md"] = b"# the planted report\n"
        files[rep / "index.html"] = b"<p>the planted report</p>\n"
        files[rep / "figures" / "old__figure.png"] = _png()
        files[rep / "notes.txt"] = b"a user's own file in the report folder\n"
        args = ["reproduce", "--only", "zebrafish-escape", *POOL, "--out", str(rep)]
    for path, data in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return args, files


def _users_files_intact(files: dict[Path, bytes]) -> None:
    for path, data in files.items():
        if path.name in ("users_own.png", "notes.txt"):
            assert path.read_bytes() == data, path


def _check_results(root: Path, command: str, err: str, files: dict[Path, bytes]) -> None:
    """Each requested path holds nothing or this run's whole result, never the planted one."""
    _users_files_intact(files)
    leftovers = [
        p
        for p in root.rglob(".*")
        if p.name.endswith(".tmp") or p.name.startswith(".workbench-new-")
    ]
    assert not leftovers, leftovers
    if command == "solve":
        out, plots = root / "out.json", root / "plots"
        assert not (plots / "old_figure.png").exists()  # this run never makes that figure
        ours = sorted(
            p.name for p in plots.glob("*.png") if png_text(p).get(PNG_SOURCE_KEY) == SOURCE
        )
        if out.exists():  # committed (JSON and figures together): whole and this run's
            data = json.loads(out.read_text())
            assert data["problem"] == "zebrafish-escape" and data["quick"] is True
            assert "planted" not in data
            assert {"fig3_9_convergence.png", "fig3_8_trajectory.png"} <= set(ours), ours
        else:
            assert not ours, ours
            assert f"removed {out}" in err and str(plots / "old_figure.png") in err, err
        return
    rep = root / "report"
    present = [name for name in REPORT_ENTRIES if (rep / name).exists()]
    assert present in ([], list(REPORT_ENTRIES)), present  # never a mix of two runs
    if present:
        data = json.loads((rep / "results.json").read_text())
        assert data["zebrafish-escape"]["quick"] is True and "planted" not in data
        assert b"planted" not in (rep / "index.html").read_bytes()
        assert b"planted" not in (rep / "report.md").read_bytes()
        assert not (rep / "figures" / "old__figure.png").exists()
        assert list((rep / "figures").glob("zebrafish-escape__*.png"))
    else:
        for name in REPORT_ENTRIES:
            assert str(rep / name) in err, (name, err)


def _before_workbench_code(sig: int, code: int, err: str) -> bool:
    """The signal ended the interpreter before any workbench code ran.

    Either its default disposition (before Python's own handler exists; SIGTERM before
    the console entry's recorder), or SIGINT as a KeyboardInterrupt in Python's own
    start-up (``site``) or in the console script's import line: a traceback whose
    frames are in no workbench module but the package's ``__init__``.
    """
    if code == -sig and not err.strip():
        return True
    if sig != signal.SIGINT or "Traceback" not in err or code not in (1, -sig):
        return False
    frames = [Path(f) for f in re.findall(r'File "([^"]+)"', err)]
    return not [
        f
        for f in frames
        if f.is_absolute() and f.resolve().is_relative_to(PACKAGE_DIR) and f.name != "__init__.py"
    ]


def _interrupt_once(root: Path, sig: int, phase: str, command: str, moment: float) -> str:
    """One interrupted run: "checked", or "late" (it ended before the moment), or "early"
    (the signal ended the interpreter before any workbench code ran; nothing to check)."""
    root.mkdir()
    args, files = _plant(root, command)
    proc = subprocess.Popen(
        [*ENTRY, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        cwd=root,
        preexec_fn=_default_sigint,
    )
    t_launch = time.monotonic()
    try:
        if phase == "workers":
            while not _session_members(proc.pid):
                if proc.poll() is not None:
                    pytest.fail(f"the run ended before its workers started: {proc.returncode}")
                if time.monotonic() - t_launch > 120:
                    pytest.fail("no worker started within 120 s")
                time.sleep(0.02)
            time.sleep(moment)
        else:
            time.sleep(max(0.0, t_launch + moment - time.monotonic()))
        if proc.poll() is not None:  # the moment was drawn after the end of the run
            err = proc.stderr.read().decode(errors="replace")
            assert proc.returncode == 0, err
            _check_results(root, command, err, files)
            assert (root / ("out.json" if command == "solve" else "report/results.json")).exists()
            return "late"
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
        # No worker outlives the run (SIGKILL: the parent-death watch) ...
        deadline = t_sig + STOP_S
        while time.monotonic() < deadline and _session_members(proc.pid):
            time.sleep(0.05)
        alive = [(p.pid, p.name()) for p in _session_members(proc.pid)]
        assert not alive, (name, phase, members, alive)
        if sig == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
            return "checked"
        if _before_workbench_code(sig, proc.returncode, err):
            for path, data in files.items():  # nothing of ours ran: nothing touched
                assert path.read_bytes() == data, path
            return "early"
        assert proc.returncode == 128 + sig, (name, phase, proc.returncode, err)
        assert stopped < STOP_S, (name, phase, stopped)
        assert f"interrupted by {name}; stopped" in err, err
        assert "Traceback" not in err, err
        # ... and no partial or stale result: nothing, or (a signal during the commit) whole.
        _check_results(root, command, err, files)
        return "checked"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in _session_members(proc.pid):
            p.kill()


def _interrupt_at(tmp_path: Path, moments, rng: np.random.Generator) -> None:
    for i, (sig, phase, command) in enumerate(moments):
        lo, hi = PHASES[phase]
        outcomes = []
        for k in range(8):
            moment = rng.uniform(lo, hi)
            outcome = _interrupt_once(tmp_path / f"{i}-{k}", sig, phase, command, moment)
            outcomes.append((round(moment, 3), outcome))
            if outcome == "checked":
                break
            # Drawn again: earlier if the run had ended, later if the interpreter had not
            # reached workbench code yet.
            lo, hi = (lo, moment) if outcome == "late" else (moment, max(hi, moment + 0.05))
        print(signal.Signals(sig).name, phase, command, outcomes)
        assert outcomes[-1][1] == "checked", (signal.Signals(sig).name, phase, command, outcomes)


def test_interrupts_at_random_moments(tmp_path):
    _interrupt_at(tmp_path, DEFAULT_MOMENTS, np.random.default_rng(20261217))


@pytest.mark.slow
def test_interrupts_at_many_random_moments(tmp_path):
    _interrupt_at(tmp_path, SLOW_MOMENTS, np.random.default_rng(12))


def test_report_entries_are_what_the_report_writes(tmp_path):
    """cli.REPORT_ENTRIES (what reproduce replaces and removes) is write_report's layout."""
    from workbench.reporting.report import write_report

    write_report([], [], tmp_path, quick=True, versions={})
    assert set(os.listdir(tmp_path)) <= set(REPORT_ENTRIES)
    assert {"results.json", "report.md", "index.html"} <= set(os.listdir(tmp_path))


#: A sweep of long sleeps on local workers; ``{patch}`` runs before it.
SLEEPING_SWEEP = (
    "import os, sys, time\n{patch}"
    "from workbench.sweeps import run_sweep\n"
    "print(os.getpid(), flush=True)\n"
    "run_sweep(time.sleep, [60] * {n}, executor='processes:{n}', progress=False)\n"
)


def _kill_parent_of_busy_workers(n: int, patch: str = "") -> None:
    """SIGKILL a process whose ``n`` pool workers are busy; none may be alive 2 s later."""
    proc = subprocess.Popen(
        [sys.executable, "-c", SLEEPING_SWEEP.format(n=n, patch=patch)],
        stdout=subprocess.PIPE,
        start_new_session=True,
    )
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
    _kill_parent_of_busy_workers(
        1,
        patch="import workbench.sweeps.workers as w\n"
        "w.set_parent_death_signal = lambda signum=9: False\n",
    )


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
        "    work()\n"
    )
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


def test_interrupt_inside_an_at_fork_callback_is_not_printed():
    """A signal landing in an at-fork callback (logging's _releaseLock while a pool starts a
    worker) raises where Python can only report it as "Exception ignored": inside a run it
    is recorded and honoured at the next check, without that traceback on stderr."""
    script = (
        "import os, signal, sys\n"
        "from workbench.sweeps import interrupts\n"
        "def at_fork():\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    interrupts.check()  # the handler has run: raises here, in the callback\n"
        "os.register_at_fork(after_in_parent=at_fork)\n"
        "try:\n"
        "    with interrupts.signals_handled():\n"
        "        pid = os.fork()\n"
        "        if pid == 0:\n"
        "            os._exit(0)\n"
        "        os.waitpid(pid, 0)\n"
        "        print('forked', interrupts.received(), flush=True)\n"
        "        interrupts.check()\n"
        "        print('not stopped', flush=True)\n"
        "except interrupts.Interrupted as exc:\n"
        "    print(f'{exc}; stopped', file=sys.stderr, flush=True)\n"
        "    os._exit(exc.exit_code)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, timeout=60, preexec_fn=_default_sigint
    )
    assert res.returncode == 130, res
    assert res.stdout.decode().split() == ["forked", str(int(signal.SIGINT))]
    assert res.stderr.decode().strip() == "interrupted by SIGINT; stopped", res.stderr


def test_a_reader_that_went_away_ends_the_run_quietly():
    """``workbench list | head -1``: once standard output's reader has closed the pipe, the
    command stops with the shell's 128 + SIGPIPE and prints nothing (no "unexpected
    BrokenPipeError").  The reader is closed before the command starts, so every write
    fails deterministically."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.Popen([*ENTRY, "list"], stdout=write_end, stderr=subprocess.PIPE)
    finally:
        os.close(write_end)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGPIPE, (proc.returncode, err)
    assert err.decode() == ""
