"""The ``workbench`` console script: ``list``, ``solve`` and ``reproduce``.

User errors (unknown problem, unknown or invalid parameter, unreadable
parameter file) print one ``error: ...`` line and exit with status 2, no
traceback. A solve that reports failure exits with status 1; failing
comparison rows exit 1 only with ``--strict``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

from workbench.io import InputFileError
from workbench.params import ParameterError, from_mapping
from workbench.problem import RunContext, UnknownProblemError, discover_problems, get_problem
from workbench.sweeps import ENV_CLUSTER, ExecutorSpecError

__all__ = ["main", "load_params_file"]

USER_ERRORS = (ParameterError, UnknownProblemError, InputFileError, ExecutorSpecError)


def load_params_file(path: str | Path, Params: type):
    """Read a ``--params`` JSON object and build ``Params`` from it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFileError(path, f"cannot read parameter file ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(data, dict):
        raise InputFileError(path, "the parameter file must hold a JSON object of "
                                   f"{Params.__name__} fields")
    return from_mapping(Params, data)


def _executor_spec(args) -> str | None:
    return args.cluster or args.executor or os.environ.get(ENV_CLUSTER) or None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="smoke-sized run (< ~30 s per problem)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help=f"run sweeps on a dask.distributed scheduler (default: ${ENV_CLUSTER})")
    p.add_argument("--executor", metavar="SPEC",
                   help="'serial', 'processes' or 'processes:N' (default: local processes)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Bioinspired underwater pursuit workbench (Free 2019): "
                    "solve-and-compare problems and the reproduction report.")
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
    from workbench.reporting.tables import comparison_table
    from workbench.runner import run_problem, write_record

    problem = get_problem(args.name, discover_problems())
    params = load_params_file(args.params, problem.Params) if args.params else problem.Params()
    ctx = RunContext(quick=args.quick, executor=_executor_spec(args), progress=not args.no_progress)
    record = run_problem(problem, params, ctx, make_figures=bool(args.plots))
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
        print(f"solve failed: {record.result.message}", file=sys.stderr)
    if args.json:
        write_record(record, args.json)
        print(f"wrote {args.json}")
    if args.plots:
        from workbench.reporting.figures import close, save_png

        for name, fig in record.figures.items():
            path = Path(args.plots) / f"{name}.png"
            save_png(fig, path)
            close(fig)
            print(f"wrote {path}")
    if not record.result.success:
        return 1
    return 1 if (args.strict and n_fail) else 0


def _cmd_reproduce(args) -> int:
    from tqdm.auto import tqdm

    from workbench.reporting.report import ProblemFailure, render_figures, write_report
    from workbench.runner import run_problem, versions

    problems = discover_problems()
    if args.only:
        problems = {n: get_problem(n, problems) for n in args.only}
    ctx = RunContext(quick=args.quick, executor=_executor_spec(args), progress=not args.no_progress)
    records, failures = [], []
    for name, problem in tqdm(problems.items(), desc="problems", disable=args.no_progress,
                              dynamic_ncols=True):
        try:
            record = run_problem(problem, problem.Params(), ctx, make_figures=True)
            render_figures(record)
            records.append(record)
        except Exception as exc:  # one broken problem must not lose the others' report
            failures.append(ProblemFailure(name, problem.section, f"{type(exc).__name__}: {exc}",
                                           traceback.format_exc()))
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
    """Entry point of the ``workbench`` console script."""
    args = build_parser().parse_args(argv)
    commands = {"list": _cmd_list, "solve": _cmd_solve, "reproduce": _cmd_reproduce}
    try:
        return commands[args.command](args)
    except USER_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
