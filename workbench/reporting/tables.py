"""Solve-and-compare tables: terminal text and Markdown from evaluated rows."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["status_word", "format_value", "format_deviation", "comparison_table", "markdown_table"]

HEADERS = ("quantity", "method", "ours", "reference", "value", "deviation", "tolerance", "status")


def format_value(x: Any, digits: int = 6) -> str:
    """Compact number formatting (booleans as yes/no, non-finite as inf/nan)."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    try:
        import numpy as np

        if isinstance(x, np.bool_):
            return "yes" if bool(x) else "no"
    except ImportError:  # pragma: no cover
        pass
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(xf):
        return str(xf)
    return f"{xf:.{digits}g}"


def format_deviation(dev: float | None, kind: str) -> str:
    """Deviation as a percentage for relative, a number for absolute."""
    if dev is None:
        return "—"
    if not math.isfinite(dev):
        return str(dev)
    if kind == "rel":
        return f"{100 * dev:+.3g}%"
    return f"{dev:+.3g}"


def _tolerance(row) -> str:
    if row.tolerance is None:
        return "equal"
    if row.deviation_kind == "rel":
        return f"±{100 * row.tolerance:.3g}%"
    return f"±{row.tolerance:.3g}"


def _cells(row) -> list[str]:
    return [
        row.quantity,
        row.method,
        format_value(row.value) + (f" {row.unit}" if row.unit else ""),
        row.reference_label,
        format_value(row.reference_value),
        format_deviation(row.deviation, row.deviation_kind),
        _tolerance(row),
        status_word(row.passed),
    ]


def status_word(passed: bool | None) -> str:
    """PASS / FAIL, or n/a for published rows outside the published case."""
    return "n/a" if passed is None else ("PASS" if passed else "FAIL")


def comparison_table(rows: Sequence, *, title: str = "") -> str:
    """Fixed-width text table of evaluated rows for the terminal."""
    body = [_cells(r) for r in rows]
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(HEADERS)
    ]
    line = "  ".join(h.ljust(w) for h, w in zip(HEADERS, widths))
    out = []
    if title:
        out.append(title)
    out.append(line)
    out.append("  ".join("-" * w for w in widths))
    for b in body:
        out.append("  ".join(c.ljust(w) for c, w in zip(b, widths)))
    if not body:
        out.append("(no comparisons)")
    return "\n".join(out)


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence) -> str:
    """Markdown table of evaluated rows, with source and why-the-tolerance."""
    head = list(HEADERS) + ["source / why"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        extra = "; ".join(x for x in (r.source, r.why) if x)
        lines.append("| " + " | ".join(_md_escape(c) for c in _cells(r) + [extra]) + " |")
    return "\n".join(lines)
