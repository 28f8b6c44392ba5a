"""The ``workbench`` console script: ``list``, ``solve`` and ``reproduce``.

Exit status:

* 0 -- done (``--strict``: and every comparison row passed);
* 1 -- a solve reported failure, a row failed under ``--strict``, or an
  unexpected error (one line ``error: ...``; ``--debug`` shows the traceback);
* 2 -- a user error, refused before any work: unknown problem, unknown or
  invalid parameter, unreadable / non-UTF-8 / malformed parameter file, an
  output location that cannot be written, an executor spec that is not one of
  the accepted forms, a dask scheduler that does not answer;
* 130 / 143 -- SIGINT / SIGTERM: the run and its workers stop within 2 s
  and nothing is written (a signal arriving while the results are being
  committed is honoured right after the commit, so files are whole).

Every user error is one line on stderr, no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import traceback
from pathlib import Path

# Only light modules here (no numpy): the console script installs the signal
# handlers first, and everything heavy is imported after that.
from workbench.sweeps import (ENV_CLUSTER, ClusterUnreachableError, ExecutorSpecError,
                              make_executor, parse_executor_spec)
from workbench.sweeps import interrupts

__all__ = ["main", "console_main", "load_params_file", "user_errors"]


def discover_problems():
    """Every registered problem (:func:`workbench.problem.discover_problems`), imported late."""
    from workbench.problem import discover_problems as discover

    return discover()


def user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions reported as user errors: one line, exit status 2."""
    from workbench.io import InputFileError, OutputPathError
    from workbench.params import ParameterError
    from workbench.problem import UnknownProblemError

    return (ParameterError, UnknownProblemError, InputFileError, OutputPathError,
            ExecutorSpecError, ClusterUnreachableError)


def load_params_file(path: str | Path, Params: type):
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
        raise InputFileError(path, "the parameter file must hold a JSON object of "
                                   f"{Params.__name__} fields")
    return from_mapping(Params, data)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 2000 else text[:2000] + " ..."


@contextlib.contextmanager
def _run_executor(args):
    """The run's executor, checked before any work: a parsed spec, or a connected cluster."""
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


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="smoke-sized run (< ~30 s per problem)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help=f"run sweeps on a dask.distributed scheduler, e.g. tcp://HOST:8786 "
                        f"(default: ${ENV_CLUSTER})")
    p.add_argument("--executor", metavar="SPEC",
                   help="'serial', 'processes', 'processes:N' or a dask address "
                        "'tcp://HOST:PORT' (default: local processes)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the traceback of an unexpected error")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Bioinspired underwater pursuit workbench (Free 2019): "
                    "solve-and-compare problems and the reproduction report.")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list every problem with its dissertation section")

    solve = sub.add_parser("solve", help="run one problem and print its comparison table")
    solve.add_argument("name", help="problem name (see `workbench list`)")
    solve.add_argument("--params", metavar="FILE.json", help="JSON object of parameter overrides")
    solve.add_argument("--json", metavar="OUT.json", help="write the results as JSON (atomically)")
    solve.add_argument("--plots", metavar="DIR", help="write the problem's figures as PNG into DIR")
    solve.add_argument("--strict", action="store_true",
                       help="exit with status 1 when any comparison row fails")
    _add_run_options(solve)

    rep = sub.add_parser("reproduce", help="run every problem and write the report")
    rep.add_argument("--out", metavar="DIR", default="report", help="report folder (default: report/)")
    rep.add_argument("--only", metavar="NAME", action="append",
                     help="restrict to these problems (repeatable)")
    _add_run_options(rep)
    return parser


def _cmd_list(args) -> int:
    problems = discover_problems()
    width = max((len(n) for n in problems), default=4)
    for name, prob in problems.items():
        print(f"{name.ljust(width)}  {prob.summary}\n{' ' * width}  reproduces {prob.section}")
    return 0


def _cmd_solve(args) -> int:
    from workbench.io import (atomic_write_bytes, atomic_write_text, check_output_dir,
                              check_output_file, to_json_text)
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
        ctx = RunContext(quick=args.quick, executor=executor, progress=not args.no_progress)
        record = run_problem(problem, params, ctx, make_figures=args.plots is not None)
    # Render every output in memory; then commit them together.
    json_text = to_json_text(record.to_dict()) if args.json is not None else None
    pngs = {}
    if args.plots is not None:
        from workbench.reporting.figures import close, png_bytes

        for name, fig in record.figures.items():
            pngs[Path(args.plots) / f"{name}.png"] = png_bytes(fig)
            close(fig)
    title = f"{problem.name} ({problem.section}){' [quick]' if args.quick else ''}"
    print(comparison_table(record.rows, title=title))
    for name, table in record.result.tables.items():
        print(f"\n{name}\n{table}")
    if not problem.is_published_case(params):
        print("note: parameters differ from the published case; published rows are n/a")
    n_fail = sum(r.passed is False for r in record.rows)
    print(f"status: {'pass' if record.passed else 'fail'} "
          f"({n_fail} failing rows; solve {record.timings['solve_s']:.2f} s)")
    if not record.result.success:
        print(f"solve failed: {_one_line(record.result.message)}", file=sys.stderr)
    with interrupts.deferred():
        if json_text is not None:
            atomic_write_text(args.json, json_text)
        for path, data in pngs.items():
            atomic_write_bytes(path, data)
    if json_text is not None:
        print(f"wrote {args.json}")
    for path in pngs:
        print(f"wrote {path}")
    if not record.result.success:
        return 1
    return 1 if (args.strict and n_fail) else 0


def _cmd_reproduce(args) -> int:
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
        ctx = RunContext(quick=args.quick, executor=executor, progress=not args.no_progress)
        for name, problem in tqdm(problems.items(), desc="problems", disable=args.no_progress,
                                  dynamic_ncols=True):
            try:
                record = run_problem(problem, problem.Params(), ctx, make_figures=True)
                render_figures(record)
                records.append(record)
            except Exception as exc:  # one broken problem must not lose the others' report
                interrupts.check()  # ... but an interrupt it was turned into ends the run
                failures.append(ProblemFailure(name, problem.section,
                                               f"{type(exc).__name__}: {_one_line(exc)}",
                                               traceback.format_exc()))
    with interrupts.deferred():
        paths = write_report(records, failures, args.out, quick=args.quick, versions=versions())
    for rec in records:
        n_fail = sum(r.passed is False for r in rec.rows)
        print(f"{rec.problem.name:<28} {'pass' if rec.passed else 'FAIL'}  "
              f"({len(rec.rows) - n_fail}/{len(rec.rows)} rows, {rec.timings['solve_s']:.1f} s)")
    for f in failures:
        print(f"{f.name:<28} ERROR {f.error}")
    print(f"report: {paths['index.html']}  {paths['report.md']}  {paths['results.json']}")
    return 1 if failures or any(not r.result.success for r in records) else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` console script (see the module docstring)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    commands = {"list": _cmd_list, "solve": _cmd_solve, "reproduce": _cmd_reproduce}
    try:
        with interrupts.signals_handled():
            args = build_parser().parse_args(argv)
            return commands[args.command](args)
    except BaseException as exc:
        return _report(exc, debug)


def _report(exc: BaseException, debug: bool) -> int:
    """The top-level handler: the exit status of ``exc`` and its one line on stderr."""
    if isinstance(exc, SystemExit):  # argparse: usage errors (2) and --help (0)
        raise exc
    if isinstance(exc, interrupts.Interrupted):
        print(f"{exc}; stopped", file=sys.stderr)
        return exc.exit_code
    if isinstance(exc, KeyboardInterrupt):
        print("interrupted; stopped", file=sys.stderr)
        return 130
    if not isinstance(exc, Exception):
        raise exc
    if debug:
        traceback.print_exception(exc)
    if isinstance(exc, user_errors()):
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, MemoryError):
        print(f"error: out of memory ({_one_line(exc) or 'MemoryError'}); lower the work sizes "
              "of the parameters or raise their memory budgets", file=sys.stderr)
        return 1
    hint = "" if debug else " (run with --debug for the traceback)"
    print(f"error: unexpected {type(exc).__name__}: {_one_line(exc)}{hint}", file=sys.stderr)
    return 1


def console_main() -> None:
    """The console script: :func:`main`, then an immediate exit with its status.

    The handlers stay installed until the process ends, and it ends by
    ``os._exit`` once the output is flushed: the interpreter's own teardown of
    the loaded libraries (about a second after a large solve) is skipped, so a
    signal can neither arrive unhandled in it nor make the stop take longer than
    2 s.  A signal received at any moment of the run gives 128 + its number.
    """
    code = 1
    with interrupts.signals_handled():
        try:
            code = main()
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
