"""The reproduction report: ``index.html`` (self-contained), ``report.md``,
``results.json`` and one PNG per figure, written atomically into one folder.

The report never computes: it lays out what :mod:`workbench.runner` measured.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from workbench.reporting.figures import close, png_bytes, save_png
from workbench.reporting.tables import format_deviation, format_value, markdown_table

__all__ = ["ProblemFailure", "render_figures", "write_report"]


@dataclass(frozen=True)
class ProblemFailure:
    """A problem that raised instead of returning a result."""

    name: str
    section: str
    error: str
    traceback: str


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def render_figures(record) -> None:
    """Replace ``record.figures`` by their PNG bytes and free the figures.

    ``reproduce`` calls this after each problem so that memory holds PNG
    bytes, not every open matplotlib figure of the whole run.
    """
    rendered = {}
    for name, fig in record.figures.items():
        rendered[name] = fig if isinstance(fig, bytes) else png_bytes(fig)
        if not isinstance(fig, bytes):
            close(fig)
    record.figures = rendered


def _write_figures(record, out: Path) -> list[tuple[str, str, bytes]]:
    """Save each figure (a Figure or PNG bytes) as PNG; return (name, relative path, bytes)."""
    saved = []
    for name, fig in record.figures.items():
        rel = f"figures/{_slug(record.problem.name)}__{_slug(name)}.png"
        if isinstance(fig, bytes):
            atomic_write_bytes(out / rel, fig)
            data = fig
        else:
            data = save_png(fig, out / rel)
            close(fig)
        saved.append((name, rel, data))
    return saved


def _summary_rows(records, failures):
    rows = []
    for rec in records:
        n_pass = sum(r.passed is True for r in rec.rows)
        n_judged = sum(r.passed is not None for r in rec.rows)
        rows.append((rec.problem.name, rec.problem.section, "pass" if rec.passed else "fail",
                     f"{n_pass}/{n_judged}", f"{rec.timings.get('solve_s', float('nan')):.1f}",
                     rec.result.message))
    for f in failures:
        rows.append((f.name, f.section, "error", "—", "—", f.error))
    return rows


def _markdown(records, failures, figures, meta) -> str:
    lines = ["# Reproduction report", "",
             f"Generated {meta['generated']} — mode: {'quick' if meta['quick'] else 'full'}.", "",
             "Every published number stands beside ours with its deviation and status; "
             "cross-method rows compare our own independent methods.", "",
             "| problem | section | status | rows passed | solve time (s) | message |",
             "|---|---|---|---|---|---|"]
    for row in _summary_rows(records, failures):
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |")
    lines.append("")
    for rec in records:
        lines += [f"## {rec.problem.name} ({rec.problem.section})", "", rec.problem.summary, ""]
        if not rec.result.success:
            lines += [f"**Solve reported failure:** {rec.result.message}", ""]
        lines += [markdown_table(rec.rows), ""]
        for name, table in rec.result.tables.items():
            lines += [f"### {name}", "", table, ""]
        for name, rel, _ in figures.get(rec.problem.name, []):
            lines += [f"![{name}]({rel})", ""]
    for f in failures:
        lines += [f"## {f.name} ({f.section}) — error", "", "```", f.traceback.strip(), "```", ""]
    lines += ["## Versions", ""] + [f"- {k}: {v}" for k, v in meta["versions"].items()] + [""]
    return "\n".join(lines)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f0f0f0}.pass{color:#11702a;font-weight:600}.fail,.error{color:#b00020;font-weight:600}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}figure{margin:1em 0}
pre{background:#f7f7f7;padding:0.8em;overflow:auto}
"""


def _html(records, failures, figures, meta) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
             "<title>Pursuit workbench — reproduction report</title>",
             f"<style>{_CSS}</style></head><body>",
             "<h1>Reproduction report</h1>",
             f"<p>Generated {e(meta['generated'])} — mode: {'quick' if meta['quick'] else 'full'}."
             " Every published number stands beside ours with its deviation and status.</p>",
             "<table><tr><th>problem</th><th>section</th><th>status</th><th>rows passed</th>"
             "<th>solve time (s)</th><th>message</th></tr>"]
    for row in _summary_rows(records, failures):
        name, section, status, npass, t, msg = row
        parts.append(f"<tr><td><a href='#{e(_slug(name))}'>{e(name)}</a></td><td>{e(section)}</td>"
                     f"<td class='{status}'>{status}</td><td>{npass}</td><td>{t}</td>"
                     f"<td>{e(str(msg))}</td></tr>")
    parts.append("</table>")
    for rec in records:
        parts.append(f"<h2 id='{e(_slug(rec.problem.name))}'>{e(rec.problem.name)} "
                     f"<small>({e(rec.problem.section)})</small></h2><p>{e(rec.problem.summary)}</p>")
        if not rec.result.success:
            parts.append(f"<p class='fail'>Solve reported failure: {e(rec.result.message)}</p>")
        parts.append("<table><tr><th>quantity</th><th>method</th><th>ours</th><th>reference</th>"
                     "<th>value</th><th>deviation</th><th>status</th><th>source / why</th></tr>")
        for r in rec.rows:
            status = {None: "n/a", True: "pass", False: "fail"}[r.passed]
            unit = f" {e(r.unit)}" if r.unit else ""
            extra = "; ".join(x for x in (r.source, r.why) if x)
            parts.append(
                f"<tr><td>{e(r.quantity)}</td><td>{e(r.method)}</td>"
                f"<td>{e(format_value(r.value))}{unit}</td><td>{e(r.reference_label)}</td>"
                f"<td>{e(format_value(r.reference_value))}</td>"
                f"<td>{e(format_deviation(r.deviation, r.deviation_kind))}</td>"
                f"<td class='{status}'>{status.upper()}</td><td>{e(extra)}</td></tr>")
        parts.append("</table>")
        for name, table in rec.result.tables.items():
            parts.append(f"<h3>{e(name)}</h3>{_markdown_table_html(table)}")
        for name, _, data in figures.get(rec.problem.name, []):
            b64 = base64.b64encode(data).decode("ascii")
            parts.append(f"<figure><img alt='{e(name)}' src='data:image/png;base64,{b64}'>"
                         f"<figcaption>{e(name)}</figcaption></figure>")
    for f in failures:
        parts.append(f"<h2 id='{e(_slug(f.name))}' class='error'>{e(f.name)} — error</h2>"
                     f"<pre>{e(f.traceback)}</pre>")
    parts.append("<h2>Versions</h2><ul>")
    parts += [f"<li>{e(k)}: {e(str(v))}</li>" for k, v in meta["versions"].items()]
    parts.append("</ul></body></html>")
    return "\n".join(parts)


def _markdown_table_html(text: str) -> str:
    """Render Markdown pipe tables (blocks separated by blank lines) as HTML.

    A block that is not a pipe table is shown as preformatted text.
    """
    out = []
    for block in re.split(r"\n\s*\n", text.strip()):
        rows = [ln.strip() for ln in block.strip().splitlines()]
        if len(rows) < 2 or not all(r.startswith("|") for r in rows):
            out.append(f"<pre>{html.escape(block)}</pre>")
            continue
        cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
        out.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in cells[0]) + "</tr>")
        out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                for row in cells[2:]]
        out.append("</table>")
    return "".join(out)


def write_report(records, failures, out: str | Path, *, quick: bool,
                 versions: dict[str, Any]) -> dict[str, Path]:
    """Write the whole report into ``out``.

    Parameters
    ----------
    records : list of workbench.runner.RunRecord
        Solved problems (with figures built).
    failures : list of ProblemFailure
        Problems that raised.
    out : path-like
        Output folder (created).
    quick : bool
        Mode shown in the report.
    versions : dict
        From :func:`workbench.runner.versions`.

    Returns
    -------
    dict
        Paths of ``index.html``, ``report.md`` and ``results.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = {rec.problem.name: _write_figures(rec, out) for rec in records}
    meta = {"generated": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "quick": quick, "versions": versions}
    results = {rec.problem.name: rec.to_dict() for rec in records}
    for f in failures:
        results[f.name] = {"problem": f.name, "status": "error", "error": f.error}
    paths = {
        "results.json": atomic_write_json(out / "results.json", results),
        "report.md": atomic_write_text(out / "report.md", _markdown(records, failures, figures, meta)),
        "index.html": atomic_write_text(out / "index.html", _html(records, failures, figures, meta)),
    }
    return paths
