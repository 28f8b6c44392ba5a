"""The ``workbench`` console script: ``list``, ``solve`` and ``reproduce``.

Exit status:

* 0 -- done (``--strict``: and every comparison row passed);
* 1 -- a solve reported failure, a row failed under ``--strict``, or an
  unexpected error (one line ``error: ...``; ``--debug`` shows the traceback);
* 2 -- a user error, refused before any work: unknown problem, unknown or
  invalid parameter, unreadable / non-UTF-8 / malformed parameter file, an
  output location that cannot be written, an executor spec that is not one of
  the accepted forms, a dask scheduler that does not answer;
* 130 / 143 -- SIGINT / SIGTERM at any moment: the run and its workers stop
  within 2 s and nothing is written (a signal arriving while the results are
  being committed is honoured right after the commit, so files are whole);
* 141 -- standard output's reader went away (``workbench list | head -1``):
  the run stops quietly, as a shell reports a writer stopped by SIGPIPE.

Every user error is one line on stderr, no traceback.

The files a run was asked to write (``--json``, the figures of ``--plots``,
the report set :data:`REPORT_ENTRIES` of ``reproduce --out``) are, after the
run, this run's -- whole -- or absent: a run that ends without writing them
(interrupted, or failed once its work began) removes what an earlier run
left there and says so on stderr (``removed ...``), so that an old result is
never taken for this run's.  A run refused by the up-front checks (exit 2)
touches nothing.  The report is written into a scratch folder inside
``--out`` and renamed into place entry by entry with signals held, so it is
never a mix of two runs.  See :class:`workbench.io.RunOutputs`.
"""

from __future__ import annotations

import contextlib
import os
import sys

# Only light modules here: the console script (workbench.__main__) records signals from
# its first line, and the CLI installs its handlers before importing anything heavy.
from workbench.sweeps import interrupts

__all__ = ["main", "console_main", "load_params_file", "user_errors", "REPORT_ENTRIES"]

#: The entries of a ``reproduce --out`` folder that make one report, replaced together
#: (in this order: the figures first, the page that shows them last).
REPORT_ENTRIES = ("figures", "results.json", "report.md", "index.html")


def discover_problems():
    """Every registered problem (:func:`workbench.problem.discover_problems`), imported late."""
    from workbench.problem import discover_problems as discover

    return discover()


def user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions reported as user errors: one line, exit status 2."""
    from workbench.io import InputFileError, OutputPathError
    from workbench.params import ParameterError
    from workbench.problem import UnknownProblemError
    from workbench.sweeps import ClusterUnreachableError, ExecutorSpecError

    return (
        ParameterError,
        UnknownProblemError,
        InputFileError,
        OutputPathError,
        ExecutorSpecError,
        ClusterUnreachableError,
    )


def load_params_file(path, Params: type):
    """Read a ``--params`` JSON object and build ``Params`` from it.

    Raises
    ------
    InputFileError
        Unreadable, not UTF-8, not JSON, nested too deeply, repeated keys, or
        not a JSON object.
    ParameterError
        Unknown key, wrong type or out-of-range value (named by its dotted key).
    """
    from workbench.io import InputFileError, load_json_file
    from workbench.params import from_mapping

    data = load_json_file(path, what="parameter file")
    if not isinstance(data, dict):
        raise InputFileError(
            path, f"the parameter file must hold a JSON object of {Params.__name__} fields"
        )
    return from_mapping(Params, data)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 2000 else text[:2000] + " ..."


@contextlib.contextmanager
def _run_executor(args):
    """The run's executor, checked before any work: a parsed spec, or a connected cluster."""
    from workbench.sweeps import ENV_CLUSTER, ExecutorSpecError, make_executor, parse_executor_spec

    if args.cluster and args.executor:
        raise ExecutorSpecError("give --cluster or --executor, not both")
    if args.cluster:
        address = args.cluster if "://" in args.cluster else f"tcp://{args.cluster}"
        spec = parse_executor_spec(address, source="--cluster")
    elif args.executor:
        spec = parse_executor_spec(args.executor, source="--executor")
    elif os.environ.get(ENV_CLUSTER):
        spec = parse_executor_spec(os.environ[ENV_CLUSTER], source=ENV_CLUSTER)
    else:
        yield None
        return
    if spec.kind == "dask":  # connect once for the whole run: an answer within seconds, or exit 2
        with make_executor(spec) as ex:
            yield ex
    else:  # local pools live for one sweep each
        yield spec


def _add_run_options(p) -> None:
    import argparse

    p.add_argument("--quick", action="store_true", help="smoke-sized run (< ~30 s per problem)")
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run sweeps on a dask.distributed scheduler, e.g. tcp://HOST:8786 "
        "(default: $WORKBENCH_CLUSTER)",
    )
    p.add_argument(
        "--executor",
        metavar="SPEC",
        help="'serial', 'processes', 'processes:N' or a dask address "
        "'tcp://HOST:PORT' (default: local processes)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the traceback of an unexpected error",
    )


def build_parser():
    """The ``argparse`` parser of the ``workbench`` command line."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Bioinspired underwater pursuit workbench (Free 2019): "
        "solve-and-compare problems and the reproduction report.",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an unexpected error"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list every problem with its dissertation section")

    solve = sub.add_parser("solve", help="run one problem and print its comparison table")
    solve.add_argument("name", help="problem name (see `workbench list`)")
    solve.add_argument("--params", metavar="FILE.json", help="JSON object of parameter overrides")
    solve.add_argument("--json", metavar="OUT.json", help="write the results as JSON (atomically)")
    solve.add_argument("--plots", metavar="DIR", help="write the problem's figures as PNG into DIR")
    solve.add_argument(
        "--strict", action="store_true", help="exit with status 1 when any comparison row fails"
    )
    _add_run_options(solve)

    rep = sub.add_parser("reproduce", help="run every problem and write the report")
    rep.add_argument(
        "--out", metavar="DIR", default="report", help="report folder (default: report/)"
    )
    rep.add_argument(
        "--only", metavar="NAME", action="append", help="restrict to these problems (repeatable)"
    )
    _add_run_options(rep)
    return parser


def _figure_source(name: str) -> str:
    """The PNG text that marks the figures ``solve NAME --plots`` writes (io.PNG_SOURCE_KEY)."""
    return f"workbench solve {name}"


def _outputs_of(args):
    """The result files the command line asks for (a :class:`workbench.io.RunOutputs`)."""
    from workbench.io import RunOutputs

    outputs = RunOutputs()
    if args.command == "solve":
        if args.json:
            outputs.claim_file(args.json)
        if args.plots:
            outputs.claim_figures(args.plots, _figure_source(args.name))
    elif args.command == "reproduce" and args.out:
        outputs.claim_set(args.out, REPORT_ENTRIES)
    return outputs


def _say_removed(paths, why: str) -> None:
    if paths:
        listed = ", ".join(f"{p}/" if p.is_dir() else str(p) for p in paths)
        print(f"removed {listed} ({why})", file=sys.stderr, flush=True)


#: Why an earlier run's files were removed, as said on stderr.
_STALE = "left by an earlier run; this run ended without writing its own"


@contextlib.contextmanager
def _stale_outputs_removed(outputs):
    """Leave the claimed paths holding this run's results or nothing (see the module doc).

    On the way out -- an interrupt at any moment, a failure once the work began
    (``outputs.armed``), or an end that did not commit a claimed path -- whatever
    an earlier run left at them is removed; a refusal of the up-front checks
    touches nothing.  The interrupt deadline does the same if the main thread
    cannot unwind in time.
    """
    unregister = interrupts.add_cleanup(lambda: _say_removed(outputs.discard(), _STALE))
    try:
        yield
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt) or interrupts.received() is not None or outputs.armed:
            _say_removed(outputs.discard(), _STALE)
        raise
    else:
        _say_removed(outputs.discard(), _STALE)
    finally:
        unregister()


def _cmd_list(args, outputs) -> int:
    problems = discover_problems()
    width = max((len(n) for n in problems), default=4)
    for name, prob in problems.items():
        print(f"{name.ljust(width)}  {prob.summary}\n{' ' * width}  reproduces {prob.section}")
    return 0


def _cmd_solve(args, outputs) -> int:
    from workbench.io import check_output_dir, check_output_file, to_json_text
    from workbench.problem import RunContext, get_problem

    # Everything the user gave is checked before any work (the cluster first: it is
    # the slowest check and must answer within seconds).
    if args.json is not None:
        check_output_file(args.json, name="--json")
    if args.plots is not None:
        check_output_dir(args.plots, name="--plots")
    with _run_executor(args) as executor:
        from workbench.reporting.tables import comparison_table
        from workbench.runner import run_problem

        problem = get_problem(args.name, discover_problems())
        params = load_params_file(args.params, problem.Params) if args.params else problem.Params()
        outputs.armed = True  # the checks passed: from here on the run owns its outputs
        ctx = RunContext(quick=args.quick, executor=executor, progress=not args.no_progress)
        record = run_problem(problem, params, ctx, make_figures=args.plots is not None)
    # Render every output in memory; then commit them together.
    json_text = to_json_text(record.to_dict()) if args.json is not None else None
    pngs = {}
    if args.plots is not None:
        from workbench.reporting.figures import close, png_bytes

        for name, fig in record.figures.items():
            pngs[name] = png_bytes(fig)
            close(fig)
    title = f"{problem.name} ({problem.section}){' [quick]' if args.quick else ''}"
    print(comparison_table(record.rows, title=title))
    for name, table in record.result.tables.items():
        print(f"\n{name}\n{table}")
    if not problem.is_published_case(params):
        print("note: parameters differ from the published case; published rows are n/a")
    n_fail = sum(r.passed is False for r in record.rows)
    print(
        f"status: {'pass' if record.passed else 'fail'} "
        f"({n_fail} failing rows; solve {record.timings['solve_s']:.2f} s)"
    )
    if not record.result.success:
        print(f"solve failed: {_one_line(record.result.message)}", file=sys.stderr)
    written, removed = [], []
    with interrupts.deferred():
        if json_text is not None:
            written.append(outputs.write_file(args.json, json_text))
        if args.plots is not None:
            figs, removed = outputs.write_figures(args.plots, pngs, _figure_source(args.name))
            written += figs
    for path in written:
        print(f"wrote {path}")
    _say_removed(removed, "an earlier run's figure of this problem that this run does not make")
    if not record.result.success:
        return 1
    return 1 if (args.strict and n_fail) else 0


def _cmd_reproduce(args, outputs) -> int:
    from pathlib import Path

    from workbench.io import check_output_dir
    from workbench.problem import RunContext, get_problem

    check_output_dir(args.out, name="--out")
    records, failures = [], []
    with _run_executor(args) as executor:
        from tqdm.auto import tqdm

        from workbench.reporting.report import ProblemFailure, render_figures, write_report
        from workbench.runner import run_problem, versions

        problems = discover_problems()
        if args.only:
            problems = {n: get_problem(n, problems) for n in args.only}
        outputs.armed = True  # the checks passed: from here on the run owns its report
        ctx = RunContext(quick=args.quick, executor=executor, progress=not args.no_progress)
        for name, problem in tqdm(
            problems.items(), desc="problems", disable=args.no_progress, dynamic_ncols=True
        ):
            try:
                record = run_problem(problem, problem.Params(), ctx, make_figures=True)
                render_figures(record)
                records.append(record)
            except Exception as exc:  # one broken problem must not lose the others' report
                interrupts.check()  # ... but an interrupt it was turned into ends the run
                failures.append(
                    ProblemFailure(
                        name,
                        problem.section,
                        f"{type(exc).__name__}: {_one_line(exc)}",
                        _traceback_text(),
                    )
                )
    # The whole report is written aside, then renamed into place with signals held.
    staging = outputs.staging(args.out)
    staged = write_report(records, failures, staging, quick=args.quick, versions=versions())
    with interrupts.deferred():
        removed = outputs.swap_in(staging, args.out, REPORT_ENTRIES)
    paths = {key: Path(args.out) / path.relative_to(staging) for key, path in staged.items()}
    _say_removed(removed, "an earlier run's report entry that this report does not have")
    for rec in records:
        n_fail = sum(r.passed is False for r in rec.rows)
        print(
            f"{rec.problem.name:<28} {'pass' if rec.passed else 'FAIL'}  "
            f"({len(rec.rows) - n_fail}/{len(rec.rows)} rows, {rec.timings['solve_s']:.1f} s)"
        )
    for f in failures:
        print(f"{f.name:<28} ERROR {f.error}")
    print(f"report: {paths['index.html']}  {paths['report.md']}  {paths['results.json']}")
    return 1 if failures or any(not r.result.success for r in records) else 0


def _traceback_text() -> str:
    """The traceback of the exception being handled, as text."""
    import traceback

    return traceback.format_exc()


def main(argv: list[str] | None = None, *, early_signal: int | None = None) -> int:
    """Entry point of the ``workbench`` command line (see the module docstring).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).
    early_signal : int, optional
        A signal received before the handlers were installed (the console
        entry records them): honoured like one received now.

    Returns
    -------
    int
        The exit status.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    commands = {"list": _cmd_list, "solve": _cmd_solve, "reproduce": _cmd_reproduce}
    with interrupts.signals_handled():
        try:
            # Signals are only recorded until the run knows which files it owns ...
            with interrupts.held():
                interrupts.adopt(early_signal)
                args = build_parser().parse_args(argv)
                outputs = _outputs_of(args)
            with _stale_outputs_removed(outputs):
                interrupts.check()  # ... and honoured from here on
                return commands[args.command](args, outputs)
        except BaseException as exc:
            return _report(exc, debug)


#: Exit status when standard output's reader has gone (128 + SIGPIPE, as a shell reports it).
BROKEN_PIPE_EXIT = 141


def _silence_stdout() -> None:
    """Point standard output at the null device, so the final flush cannot fail again."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _report(exc: BaseException, debug: bool) -> int:
    """The top-level handler: the exit status of ``exc`` and its one line on stderr."""
    if isinstance(exc, SystemExit):  # argparse: usage errors (2) and --help (0)
        raise exc
    if isinstance(exc, KeyboardInterrupt) or interrupts.received() is not None:
        # Also whatever a library made of the interrupt (numpy's import reports one raised
        # in its initialisation as "ImportError: initialization failed").
        import signal

        interrupted = interrupts.Interrupted(interrupts.received() or signal.SIGINT)
        print(f"{interrupted}; stopped", file=sys.stderr)
        return interrupted.exit_code
    if not isinstance(exc, Exception):
        raise exc
    if isinstance(exc, BrokenPipeError):
        # The reader went away (``workbench list | head``): nothing is left to tell it, and
        # the shell convention for a writer stopped by a closed pipe is 128 + SIGPIPE.
        _silence_stdout()
        return BROKEN_PIPE_EXIT
    if debug:
        import traceback

        traceback.print_exception(exc)
    if isinstance(exc, user_errors()):
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, MemoryError):
        print(
            f"error: out of memory ({_one_line(exc) or 'MemoryError'}); lower the work sizes "
            "of the parameters or raise their memory budgets",
            file=sys.stderr,
        )
        return 1
    hint = "" if debug else " (run with --debug for the traceback)"
    print(f"error: unexpected {type(exc).__name__}: {_one_line(exc)}{hint}", file=sys.stderr)
    return 1


def console_main(early: list[int] | None = None) -> None:
    """The console script: :func:`main`, then an immediate exit with its status.

    The handlers stay installed until the process ends, and it ends by
    ``os._exit`` once the output is flushed: the interpreter's own teardown of
    the loaded libraries (about a second after a large solve) is skipped, so a
    signal can neither arrive unhandled in it nor make the stop take longer than
    2 s.  A signal received at any moment of the run gives 128 + its number.

    Parameters
    ----------
    early : list of int, optional
        Signals recorded before this was called (:mod:`workbench.__main__`
        records them from the interpreter's first line of workbench code);
        the first is honoured.
    """
    code = 1
    with interrupts.signals_handled():
        try:
            code = main(early_signal=early[0] if early else None)
        except KeyboardInterrupt as exc:  # a signal between main's return and here
            code = getattr(exc, "exit_code", 130)
        except SystemExit as exc:  # argparse: --help (0) and usage errors (2)
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        finally:
            interrupts.hold()
            if interrupts.received() is not None:
                code = 128 + interrupts.received()
            with contextlib.suppress(Exception):
                sys.stdout.flush()
                sys.stderr.flush()
            os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console_main()
