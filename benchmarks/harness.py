"""Benchmark rows and timing: ratios measured side by side in one run."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["BenchRow", "best_time", "format_rows"]


@dataclass(frozen=True)
class BenchRow:
    """One benchmark: our method against a baseline, timed in the same run.

    Attributes
    ----------
    name : str
        What is measured.
    ours_label, baseline_label : str
        The two methods.
    ours_s, baseline_s : float
        Best-of-n wall time per call (s).
    goal : float, optional
        Minimum acceptable ``ratio`` (baseline / ours); absolute goals go in ``note``.
    note : str
        Accuracy reached, absolute goals, caveats.
    """

    name: str
    ours_label: str
    ours_s: float
    baseline_label: str
    baseline_s: float
    goal: float | None = None
    note: str = ""

    @property
    def ratio(self) -> float:
        return self.baseline_s / self.ours_s if self.ours_s > 0 else math.inf

    @property
    def met(self) -> bool | None:
        return None if self.goal is None else self.ratio >= self.goal


def best_time(
    fn: Callable[[], object],
    *,
    repeat: int = 5,
    number: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Best of ``repeat`` runs of ``number`` calls, in seconds per call (``clock``: wall time by
    default; ``time.process_time`` for the CPU time, which a shared machine's load inflates less)."""
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        best = min(best, (clock() - t0) / number)
    return best


def _fmt_s(s: float) -> str:
    if s < 1e-3:
        return f"{s * 1e6:.1f} µs"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def format_rows(rows: list[BenchRow]) -> str:
    """Fixed-width table of benchmark rows."""
    head = ("benchmark", "ours", "time", "baseline", "time", "ratio", "goal", "met", "note")
    body = [
        (
            r.name,
            r.ours_label,
            _fmt_s(r.ours_s),
            r.baseline_label,
            _fmt_s(r.baseline_s),
            f"{r.ratio:.3g}×",
            "—" if r.goal is None else f"≥{r.goal:g}×",
            {None: "—", True: "yes", False: "NO"}[r.met],
            r.note,
        )
        for r in rows
    ]
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)
    ]
    lines = [
        "  ".join(h.ljust(w) for h, w in zip(head, widths)),
        "  ".join("-" * w for w in widths),
    ]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)
