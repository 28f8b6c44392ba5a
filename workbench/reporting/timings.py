"""Where a reproduction's time went: per problem and phase, from ``results.json``.

``make reproduce`` ends with ``python -m workbench.reporting.timings report/``,
which prints the problems sorted by time with their solve and figure times
and their share of the whole run.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["time_table", "main"]


def time_table(results: dict) -> str:
    """A text table of ``results`` (``results.json`` content) sorted by total time.

    Examples
    --------
    >>> print(time_table({"a": {"timings": {"solve_s": 3.0, "figures_s": 1.0}},
    ...                   "b": {"timings": {"solve_s": 12.0}}}))
    problem  solve s  figures s  total s  share
    b           12.0        0.0     12.0    75%
    a            3.0        1.0      4.0    25%
    total       15.0        1.0     16.0   100%
    """
    rows = []
    for name, rec in results.items():
        t = rec.get("timings", {}) if isinstance(rec, dict) else {}
        solve, figs = float(t.get("solve_s", 0.0)), float(t.get("figures_s", 0.0))
        rows.append((name, solve, figs, solve + figs))
    rows.sort(key=lambda r: -r[3])
    total = sum(r[3] for r in rows) or 1.0
    width = max([len("problem"), len("total")] + [len(r[0]) for r in rows])
    lines = [f"{'problem':<{width}}  solve s  figures s  total s  share"]
    for name, solve, figs, tot in rows:
        lines.append(f"{name:<{width}}  {solve:7.1f}  {figs:9.1f}  {tot:7.1f}  {tot / total:5.0%}")
    s_solve, s_figs = sum(r[1] for r in rows), sum(r[2] for r in rows)
    lines.append(
        f"{'total':<{width}}  {s_solve:7.1f}  {s_figs:9.1f}  {s_solve + s_figs:7.1f}  {1:5.0%}"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m workbench.reporting.timings REPORT_DIR_OR_RESULTS_JSON``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(
            "usage: python -m workbench.reporting.timings REPORT_DIR_OR_RESULTS_JSON",
            file=sys.stderr,
        )
        return 2
    path = Path(args[0])
    if path.is_dir():
        path = path / "results.json"
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        print(f"error: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    print("where the time went:")
    print(time_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
