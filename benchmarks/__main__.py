"""``python -m benchmarks [--quick] [--only AREA] [--json OUT]``: run every bench_*.py."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import traceback

import benchmarks
from benchmarks.harness import format_rows
from workbench.io import atomic_write_json
from workbench.runner import versions


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks")
    p.add_argument("--quick", action="store_true", help="fewer repetitions, smaller sizes")
    p.add_argument("--only", action="append", metavar="AREA", help="bench_AREA modules only")
    p.add_argument("--json", metavar="OUT", help="also write the rows as JSON")
    args = p.parse_args(argv)
    names = sorted(
        m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )
    if args.only:
        names = [n for n in names if n.removeprefix("bench_") in args.only]
    all_rows, errors = [], []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        print(f"running {name} ...", flush=True)
        try:
            rows = module.run(quick=args.quick)
        except Exception:  # report the others even if one benchmark breaks
            errors.append((name, traceback.format_exc()))
            continue
        all_rows += rows
        print(format_rows(rows), flush=True)
    print("\nAll benchmarks (ratio = baseline time / our time, measured in this run):")
    print(format_rows(all_rows))
    for name, tb in errors:
        print(f"\n{name} FAILED:\n{tb}", file=sys.stderr)
    if args.json:
        atomic_write_json(
            args.json,
            {
                "versions": versions(),
                "rows": [{**r.__dict__, "ratio": r.ratio, "met": r.met} for r in all_rows],
            },
        )
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
