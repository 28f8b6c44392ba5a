"""Hostile-but-fair inputs through the CLI: one table, one row per defect kind.

Every row runs ``workbench`` in-process on a small real problem (a
quadrature whose ``solve`` records that it ran) and states the exit status,
the one-line message, and that nothing was solved or written when the input
was refused.  The parameter-level kinds (sizes, non-finite values in nested
keys, empty sweeps) over the eleven real problems are in
``test_framework_hostile_params.py``; interrupts in ``test_framework_signals.py``.
"""

from __future__ import annotations

import json
import os
import re
import socket
import stat
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from workbench import catalogue, cli
from workbench.params import check_int, check_positive
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

SOLVED: list = []


@dataclass(frozen=True)
class DemoParams:
    x: float = 1.0  #: upper limit
    n: int = 50  #: trapezoid panels
    fail: str = ""  #: "runtime" or "memory": raise that from solve (the unexpected-error rows)

    def __post_init__(self):
        check_positive("x", self.x, what="the upper integration limit")
        check_int("n", self.n, minimum=1, maximum=10**6, what="the number of trapezoid panels")


def _solve(p: DemoParams, ctx: RunContext) -> ProblemResult:
    SOLVED.append(p)
    if p.fail == "runtime":
        raise RuntimeError("Error in Function::call for 'F'\nCVode returned CV_RHSFUNC_FAIL")
    if p.fail == "memory":
        raise MemoryError("Unable to allocate 7.28 TiB for an array")
    t = np.linspace(0.0, p.x, p.n + 1)
    trap = float(np.trapezoid(np.exp(t), t))
    return ProblemResult(
        {"integral": trap},
        [
            Comparison(
                "∫exp",
                {"closed form": float(np.expm1(p.x)), "trapezoid": trap},
                reference="closed form",
                rtol=p.x**2 / p.n**2,
            )
        ],
    )


def _figures(result):
    from workbench.reporting.figures import new_axes

    fig, ax = new_axes()
    ax.plot([0, 1], [0, 1])
    return {"line": fig}


DEMO = Problem("demo", "exp two ways", "§0", DemoParams, _solve, _figures)


@pytest.fixture
def demo(tmp_path, monkeypatch):
    monkeypatch.setattr(catalogue, "catalogue_dir", lambda: tmp_path)
    monkeypatch.setattr(cli, "discover_problems", lambda: {"demo": DEMO})
    monkeypatch.delenv("WORKBENCH_CLUSTER", raising=False)
    SOLVED.clear()
    return tmp_path


@pytest.fixture(scope="module")
def refused_port():
    """A loopback port where nothing listens (connection refused at once)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def silent_port():
    """A loopback port that accepts TCP connections and never answers."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(16)
    held = []
    stop = threading.Event()

    def accept():
        s.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(s.accept()[0])
            except OSError:
                pass

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    yield s.getsockname()[1]
    stop.set()
    t.join()
    for c in held:
        c.close()
    s.close()


@dataclass
class Row:
    """One hostile input: files to create, the command line, what must come out."""

    id: str
    argv: list
    code: int
    match: str
    files: dict = field(default_factory=dict)  # name -> bytes
    env: dict = field(default_factory=dict)
    solved: bool = False  # did the solve run?
    max_s: float | None = None  # the refusal's time limit
    traceback: bool = False  # is a traceback expected on stderr (--debug)?


NOT_UTF8 = b'{"x": 1.0, "note": "caf\xe9"}'
DEEP = b"[" * 100_000 + b"]" * 100_000

ROWS = [
    # Input files: one line, exit 2, nothing solved.
    Row(
        "params-not-utf8",
        ["solve", "demo", "--params", "{p}"],
        2,
        r"p\.json, line 1: the parameter file is not UTF-8 text \(byte 0xe9 at column 24\)",
        files={"p.json": NOT_UTF8},
    ),
    Row(
        "params-deeply-nested",
        ["solve", "demo", "--params", "{p}"],
        2,
        r"p\.json: nested deeper than 32 levels",
        files={"p.json": DEEP},
    ),
    Row(
        "params-repeated-key",
        ["solve", "demo", "--params", "{p}"],
        2,
        r"the key 'x' appears more than once",
        files={"p.json": b'{"x": 1, "x": 2}'},
    ),
    Row(
        "params-missing",
        ["solve", "demo", "--params", "{tmp}/absent.json"],
        2,
        r"absent\.json: cannot read the parameter file \(No such file or directory\)",
    ),
    Row(
        "params-is-a-folder",
        ["solve", "demo", "--params", "{tmp}"],
        2,
        r"cannot read the parameter file \(Is a directory\)",
    ),
    # Output locations: checked before any work.
    Row(
        "json-is-a-folder",
        ["solve", "demo", "--json", "{tmp}"],
        2,
        r"--json .*: is a folder; give a file name inside it",
    ),
    Row(
        "json-below-a-file",
        ["solve", "demo", "--json", "{f}/out.json"],
        2,
        r"--json .*/f/out\.json: .*/f is a file, not a folder",
        files={"f": b"x"},
    ),
    Row(
        "json-in-read-only-system-folder",
        ["solve", "demo", "--json", "/proc/out.json"],
        2,
        r"--json /proc/out\.json: cannot create files in /proc",
    ),
    Row("json-empty-path", ["solve", "demo", "--json", ""], 2, r"--json '': an empty path"),
    Row(
        "plots-below-a-file",
        ["solve", "demo", "--plots", "{f}/plots"],
        2,
        r"--plots .*/f/plots: .*/f is a file, not a folder",
        files={"f": b"x"},
    ),
    Row(
        "plots-is-a-file",
        ["solve", "demo", "--plots", "{f}"],
        2,
        r"--plots .*/f: is a file, not a folder",
        files={"f": b"x"},
    ),
    Row(
        "out-below-a-file",
        ["reproduce", "--out", "{f}/report"],
        2,
        r"--out .*/f/report: .*/f is a file, not a folder",
        files={"f": b"x"},
    ),
    Row(
        "out-in-read-only-system-folder",
        ["reproduce", "--out", "/proc/report"],
        2,
        r"--out /proc/report: cannot create files in /proc",
    ),
    # Executors: strict forms, fast refusal of a cluster that does not answer.
    Row(
        "executor-threads",
        ["solve", "demo", "--executor", "threads:3"],
        2,
        r"unknown --executor 'threads:3' \(a dask scheduler address needs its scheme: "
        r"'tcp://threads:3'\); valid forms: 'serial', 'processes', 'processes:N'",
    ),
    Row(
        "executor-processes-0",
        ["solve", "demo", "--executor", "processes:0"],
        2,
        r"--executor 'processes:0': N of 'processes:N' must be an integer in \[1, \d+\]",
    ),
    Row(
        "executor-processes-huge",
        ["solve", "demo", "--executor", "processes:100000"],
        2,
        r"must be an integer in \[1, \d+\]",
    ),
    Row(
        "executor-unknown-scheme",
        ["solve", "demo", "--executor", "http://127.0.0.1:8786"],
        2,
        r"unknown scheme 'http'; valid forms",
    ),
    Row(
        "executor-bad-port",
        ["solve", "demo", "--executor", "tcp://127.0.0.1:99999"],
        2,
        r"expected tcp://HOST:PORT with a port in \[1, 65535\]",
    ),
    Row(
        "cluster-and-executor",
        ["solve", "demo", "--cluster", "127.0.0.1:1", "--executor", "serial"],
        2,
        r"give --cluster or --executor, not both",
    ),
    Row(
        "cluster-refused",
        ["solve", "demo", "--cluster", "127.0.0.1:{refused}"],
        2,
        r"--cluster tcp://127\.0\.0\.1:\d+: cannot reach a dask scheduler \(Connection refused\)",
        max_s=5.0,
    ),
    Row(
        "cluster-silent",
        ["solve", "demo", "--cluster", "tcp://127.0.0.1:{silent}"],
        2,
        r"--cluster tcp://127\.0\.0\.1:\d+: no dask scheduler answered within 1\.5 s",
        max_s=5.0,
    ),
    Row(
        "env-cluster-refused",
        ["solve", "demo"],
        2,
        r"WORKBENCH_CLUSTER tcp://127\.0\.0\.1:\d+: cannot reach a dask scheduler",
        env={"WORKBENCH_CLUSTER": "tcp://127.0.0.1:{refused}"},
        max_s=5.0,
    ),
    Row(
        "env-cluster-silent",
        ["reproduce", "--out", "{tmp}/rep"],
        2,
        r"WORKBENCH_CLUSTER tcp://127\.0\.0\.1:\d+: no dask scheduler answered within 1\.5 s",
        env={"WORKBENCH_CLUSTER": "tcp://127.0.0.1:{silent}"},
        max_s=5.0,
    ),
    Row(
        "env-cluster-bare-host-port",
        ["solve", "demo"],
        2,
        r"unknown WORKBENCH_CLUSTER '127\.0\.0\.1:8786' \(a dask scheduler address needs its "
        r"scheme: 'tcp://127\.0\.0\.1:8786'\)",
        env={"WORKBENCH_CLUSTER": "127.0.0.1:8786"},
    ),
    # The top-level handler: an unexpected error is one line and exit 1.
    Row(
        "unexpected-error",
        ["solve", "demo", "--params", "{p}"],
        1,
        r"^error: unexpected RuntimeError: Error in Function::call for 'F' CVode returned "
        r"CV_RHSFUNC_FAIL \(run with --debug for the traceback\)$",
        files={"p.json": b'{"fail": "runtime"}'},
        solved=True,
    ),
    Row(
        "unexpected-error-debug",
        ["solve", "demo", "--params", "{p}", "--debug"],
        1,
        r"error: unexpected RuntimeError: Error in Function::call",
        files={"p.json": b'{"fail": "runtime"}'},
        solved=True,
        traceback=True,
    ),
    Row(
        "memory-error",
        ["solve", "demo", "--params", "{p}"],
        1,
        r"^error: out of memory \(Unable to allocate 7\.28 TiB for an array\); lower the work "
        r"sizes",
        files={"p.json": b'{"fail": "memory"}'},
        solved=True,
    ),
    Row(
        "user-error-one-line",
        ["solve", "demo", "--params", "{p}"],
        2,
        r"^error: n must be an integer in \[1, 1000000\] \(got 10000000\)",
        files={"p.json": b'{"n": 10000000}'},
    ),
]


def _fill(text: str, subs: dict) -> str:
    return text.format(**subs) if isinstance(text, str) else text


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_cli_refuses_hostile_input(row, demo, tmp_path, capsys, monkeypatch, request):
    subs = {"tmp": str(tmp_path), "p": str(tmp_path / "p.json"), "f": str(tmp_path / "f")}
    if "{refused}" in repr(row):
        subs["refused"] = request.getfixturevalue("refused_port")
    if "{silent}" in repr(row):
        subs["silent"] = request.getfixturevalue("silent_port")
    for name, data in row.files.items():
        (tmp_path / name).write_bytes(data)
    for k, v in row.env.items():
        monkeypatch.setenv(k, _fill(v, subs))
    before = sorted(os.listdir(tmp_path))
    t0 = time.perf_counter()
    code = cli.main([_fill(a, subs) for a in row.argv] + ["--no-progress"])
    elapsed = time.perf_counter() - t0
    out, err = capsys.readouterr()
    assert code == row.code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert ("Traceback (most recent call last)" in err) == row.traceback, err
    if not row.traceback:
        assert len(lines) == 1, err  # one line, whatever the message held
    assert re.search(row.match, lines[-1]), lines[-1]
    assert bool(SOLVED) == row.solved
    if row.code == 2:
        assert sorted(os.listdir(tmp_path)) == before  # nothing written, no probe left
    if row.max_s is not None:
        assert elapsed < row.max_s


def test_output_files_honour_the_umask(demo, tmp_path, capsys):
    out, plots = tmp_path / "o" / "r.json", tmp_path / "plots"
    for mask, mode in ((0o022, 0o644), (0o027, 0o640), (0o002, 0o664)):
        old = os.umask(mask)
        try:
            assert (
                cli.main(
                    ["solve", "demo", "--json", str(out), "--plots", str(plots), "--no-progress"]
                )
                == 0
            )
            assert cli.main(["reproduce", "--out", str(tmp_path / "rep"), "--no-progress"]) == 0
        finally:
            os.umask(old)
        written = [out, plots / "line.png", *sorted((tmp_path / "rep").rglob("*.*"))]
        assert len(written) >= 6
        for path in written:
            assert stat.S_IMODE(path.stat().st_mode) == mode, (path, oct(mask))
    assert json.loads(out.read_text())["status"] == "pass"


def test_api_refuses_bad_executors(refused_port):
    from workbench.sweeps import ClusterUnreachableError, ExecutorSpecError, run_sweep

    for spec, pattern in [
        ("threads:3", r"unknown executor 'threads:3'"),
        ("processes:x", r"N of 'processes:N' must be an integer"),
        ("processes: 2", r"N of 'processes:N' must be an integer"),
        (3, r"executor must be a string or an Executor \(got 3\)"),
    ]:
        with pytest.raises(ExecutorSpecError, match=pattern):
            run_sweep(abs, [1], executor=spec, progress=False)
    t0 = time.perf_counter()
    with pytest.raises(
        ClusterUnreachableError,
        match=r"executor tcp://127\.0\.0\.1:\d+: cannot "
        r"reach a dask scheduler",
    ):
        run_sweep(abs, [1], executor=f"tcp://127.0.0.1:{refused_port}", progress=False)
    assert time.perf_counter() - t0 < 5.0
