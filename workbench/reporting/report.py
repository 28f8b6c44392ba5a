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
from workbench.reporting.figures import close, png_bytes, save_png, thumbnail_png
from workbench.reporting.tables import format_deviation, format_value, markdown_table

__all__ = [
    "ProblemFailure",
    "figure_caption",
    "render_figures",
    "write_report",
    "EXTENSION_CAPTIONS",
]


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
    record.figures.clear()  # a RunRecord is frozen: its figures dict is updated in place
    record.figures.update(rendered)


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


#: Comparison tables with more rows than this are collapsed (a ``<details>`` block).
COLLAPSE_ROWS = 12
#: Significant digits of the report's numbers (the JSON keeps full precision).
REPORT_DIGITS = 5

_FIGURE_REF = re.compile(r"^(fig|eq)(\d+)_(\d+)([a-z]?)(?:_|$)")
#: Captions of figures whose names do not start with ``figX_Y`` / ``eqX_Y``.
EXTENSION_CAPTIONS = {
    "k1_continuation": "Extension: continuation of the cycle in K1 towards the fold of Fig. 4.5",
    "hopf_continuation": "Extension: continuation of the cycle from the Hopf point (§4.1.3)",
    "benchmark_accuracy_vs_cost": "Extension: estimator accuracy vs cost (§2.3, §5.2; "
    "the dissertation compares the grid filter only)",
    "benchmark_coverage95": "Extension: 95 % credible-interval coverage per estimator",
    "pressure_along_references": "Extension: pressure differences along the references of "
    "Eqs. 5.29-5.30",
    "closed_loop_tracking": "Extension: closed-loop tracking of Eq. 5.27 on the true state",
    "optimized_path": "Extension: IPOPT observability-optimal path (cf. Fig. 5.6a, Eq. 5.29)",
    "sinusoid_search": "Extension: the best admissible sinusoid of the Fig. 5.4 family",
    "sensor_placement": "Extension: E-optimal sensor placement on the foil (cf. Fig. 5.2)",
}


def figure_caption(name: str, section: str = "") -> str:
    """What a figure reproduces: ``fig5_9_tracking_ref1`` -> ``Fig. 5.9 — tracking ref1``.

    Names start with ``figX_Y`` (dissertation Fig. X.Y, an optional panel
    letter) or ``eqX_Y`` (Eq. X.Y); other names are extensions, captioned from
    :data:`EXTENSION_CAPTIONS` or marked as such with the problem's section.

    Examples
    --------
    >>> figure_caption("fig3_5a_perturbation")
    'Fig. 3.5(a) — perturbation'
    >>> figure_caption("eq3_12_survival")
    'Eq. 3.12 — survival'
    >>> figure_caption("speed_map", "§5.4")
    'Extension (§5.4) — speed map'
    """
    m = _FIGURE_REF.match(name)
    if m:
        kind, major, minor, panel = m.groups()
        ref = f"{'Fig.' if kind == 'fig' else 'Eq.'} {major}.{minor}" + (
            f"({panel})" if panel else ""
        )
        rest = name[m.end() :].replace("_", " ").strip()
        return f"{ref} — {rest}" if rest else ref
    if name in EXTENSION_CAPTIONS:
        return EXTENSION_CAPTIONS[name]
    where = f" ({section})" if section else ""
    return f"Extension{where} — {name.replace('_', ' ')}"


def _summary_rows(records, failures):
    rows = []
    for rec in records:
        n_pass = sum(r.passed is True for r in rec.rows)
        n_judged = sum(r.passed is not None for r in rec.rows)
        rows.append(
            (
                rec.problem.name,
                rec.problem.section,
                "pass" if rec.passed else "fail",
                f"{n_pass}/{n_judged}",
                f"{rec.timings.get('solve_s', float('nan')):.1f}",
                rec.result.message,
            )
        )
    for f in failures:
        rows.append((f.name, f.section, "error", "—", "—", f.error))
    return rows


def _markdown(records, failures, figures, meta) -> str:
    lines = [
        "# Reproduction report",
        "",
        f"Generated {meta['generated']} — mode: {'quick' if meta['quick'] else 'full'}.",
        "",
        "Every published number stands beside ours with its deviation and status; "
        "cross-method rows compare our own independent methods.",
        "",
        "| problem | section | status | rows passed | solve time (s) | message |",
        "|---|---|---|---|---|---|",
    ]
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
            caption = figure_caption(name, rec.problem.section)
            lines += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
    for f in failures:
        lines += [f"## {f.name} ({f.section}) — error", "", "```", f.traceback.strip(), "```", ""]
    lines += ["## Versions", ""] + [f"- {k}: {v}" for k, v in meta["versions"].items()] + [""]
    return "\n".join(lines)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1150px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.88em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
td.num{text-align:right;font-variant-numeric:tabular-nums}
th{background:#f0f0f0}.pass{color:#11702a;font-weight:600}.fail,.error{color:#b00020;font-weight:600}
.na{color:#777}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}figure img{max-width:min(100%,920px)}figure{margin:1.2em 0}
figcaption{font-size:0.9em;color:#444}
pre{background:#f7f7f7;padding:0.8em;overflow:auto}
nav.toc{columns:2;font-size:0.9em;background:#fafafa;border:1px solid #e4e4e4;padding:0.5em 1.5em}
nav.toc ol{margin:0.2em 0}nav.toc li{break-inside:avoid}
.thumbs{display:grid;grid-template-columns:repeat(auto-fill,minmax(170px,1fr));gap:10px;margin:1em 0}
.thumbs a{display:block;text-decoration:none;color:#333;font-size:0.75em;border:1px solid #e4e4e4;
padding:4px;background:#fff}
.thumbs img{border:0;margin:0;width:100%;height:110px;object-fit:contain}
details{margin:0.6em 0}summary{cursor:pointer;color:#1a4f8b}
.badge{font-size:0.7em;vertical-align:middle;padding:1px 6px;border-radius:3px;color:#fff}
.badge.pass{background:#11702a}.badge.fail,.badge.error{background:#b00020}
"""

#: Runs when the page loads: counts images that failed to decode (the headless
#: Chromium check of ``tests/test_report_browser.py`` reads the attribute).
_SELF_CHECK = """<script>
window.addEventListener('load', function () {
  var broken = 0;
  document.querySelectorAll('img').forEach(function (im) {
    if (!im.complete || im.naturalWidth === 0) { broken += 1; }
  });
  document.body.setAttribute('data-broken-images', String(broken));
});
</script>"""


def _fig_id(problem: str, name: str) -> str:
    return f"fig-{_slug(problem)}-{_slug(name)}"


def _rows_html(rec, e) -> str:
    out = [
        "<table><tr><th>quantity</th><th>method</th><th>ours</th><th>reference</th>"
        "<th>value</th><th>deviation</th><th>status</th><th>source / why</th></tr>"
    ]
    for r in rec.rows:
        status = {None: "n/a", True: "pass", False: "fail"}[r.passed]
        css = {"n/a": "na"}.get(status, status)
        unit = f" {e(r.unit)}" if r.unit else ""
        extra = "; ".join(x for x in (r.source, r.why) if x)
        out.append(
            f"<tr><td>{e(r.quantity)}</td><td>{e(r.method)}</td>"
            f"<td class='num'>{e(format_value(r.value, REPORT_DIGITS))}{unit}</td>"
            f"<td>{e(r.reference_label)}</td>"
            f"<td class='num'>{e(format_value(r.reference_value, REPORT_DIGITS))}</td>"
            f"<td class='num'>{e(format_deviation(r.deviation, r.deviation_kind))}</td>"
            f"<td class='{css}'>{status.upper()}</td><td>{e(extra)}</td></tr>"
        )
    out.append("</table>")
    table = "".join(out)
    if len(rec.rows) <= COLLAPSE_ROWS:
        return table
    n_pass = sum(r.passed is True for r in rec.rows)
    n_fail = sum(r.passed is False for r in rec.rows)
    return (
        f"<details{' open' if n_fail else ''}><summary>{len(rec.rows)} comparison rows: "
        f"{n_pass} pass, {n_fail} fail — show / hide</summary>{table}</details>"
    )


def _html(records, failures, figures, meta) -> str:
    e = html.escape
    total = sum(
        rec.timings.get("solve_s", 0.0) + rec.timings.get("figures_s", 0.0) for rec in records
    )
    n_ok = sum(rec.passed for rec in records)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        "<title>Pursuit workbench — reproduction report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Reproduction report</h1>",
        f"<p>Generated {e(meta['generated'])} — mode: {'quick' if meta['quick'] else 'full'}"
        f" — <b>{n_ok}/{len(records) + len(failures)} problems pass</b>, "
        f"{total:.0f} s of solving and plotting. Every published number stands beside ours "
        "with its deviation and status; cross-method rows compare our own independent "
        "methods.</p>",
        "<h2 id='summary'>Summary</h2>",
        "<table><tr><th>problem</th><th>section</th><th>status</th><th>rows passed</th>"
        "<th>solve time (s)</th><th>message</th></tr>",
    ]
    for row in _summary_rows(records, failures):
        name, section, status, npass, t, msg = row
        parts.append(
            f"<tr><td><a href='#{e(_slug(name))}'>{e(name)}</a></td><td>{e(section)}</td>"
            f"<td class='{status}'>{status}</td><td class='num'>{npass}</td>"
            f"<td class='num'>{t}</td><td>{e(str(msg))}</td></tr>"
        )
    parts.append("</table>")
    thumbs = []
    for rec in records:
        for name, _, data in figures.get(rec.problem.name, []):
            b64 = base64.b64encode(thumbnail_png(data)).decode("ascii")
            caption = figure_caption(name, rec.problem.section)
            thumbs.append(
                f"<a href='#{_fig_id(rec.problem.name, name)}' title='{e(caption)}'>"
                f"<img alt='{e(caption)}' src='data:image/png;base64,{b64}'>"
                f"{e(caption)}</a>"
            )
    if thumbs:
        parts.append(
            "<h2 id='figures'>Figures</h2><div class='thumbs'>" + "".join(thumbs) + "</div>"
        )
    toc = ["<h2 id='contents'>Contents</h2><nav class='toc'><ol>"]
    for rec in records:
        sub = [
            f"<li><a href='#{_fig_id(rec.problem.name, n)}'>"
            f"{e(figure_caption(n, rec.problem.section))}</a></li>"
            for n, _, _ in figures.get(rec.problem.name, [])
        ]
        sub += [
            f"<li><a href='#{e(_slug(rec.problem.name))}-{e(_slug(t))}'>{e(t)}</a></li>"
            for t in rec.result.tables
        ]
        toc.append(
            f"<li><a href='#{e(_slug(rec.problem.name))}'>{e(rec.problem.name)}</a> "
            f"({e(rec.problem.section)})" + (f"<ol>{''.join(sub)}</ol>" if sub else "") + "</li>"
        )
    toc += [f"<li><a href='#{e(_slug(f.name))}'>{e(f.name)}</a> — error</li>" for f in failures]
    toc.append("<li><a href='#versions'>Versions</a></li></ol></nav>")
    parts += toc
    for rec in records:
        status = "pass" if rec.passed else "fail"
        parts.append(
            f"<h2 id='{e(_slug(rec.problem.name))}'>{e(rec.problem.name)} "
            f"<small>({e(rec.problem.section)})</small> "
            f"<span class='badge {status}'>{status}</span></h2>"
            f"<p>{e(rec.problem.summary)}</p>"
        )
        if not rec.result.success:
            parts.append(f"<p class='fail'>Solve reported failure: {e(rec.result.message)}</p>")
        parts.append(_rows_html(rec, e))
        for name, table in rec.result.tables.items():
            body = _markdown_table_html(table)
            n_lines = table.count("\n") + 1
            if n_lines > COLLAPSE_ROWS + 2:
                body = (
                    f"<details><summary>{n_lines - 2} rows — show / hide</summary>{body}</details>"
                )
            parts.append(
                f"<a id='{e(_slug(rec.problem.name))}-{e(_slug(name))}'></a>"
                f"<h3>{e(name)}</h3>{body}"
            )
        for name, _, data in figures.get(rec.problem.name, []):
            b64 = base64.b64encode(data).decode("ascii")
            caption = figure_caption(name, rec.problem.section)
            parts.append(
                f"<figure id='{_fig_id(rec.problem.name, name)}'>"
                f"<img alt='{e(caption)}' src='data:image/png;base64,{b64}'>"
                f"<figcaption>{e(caption)} <small>({e(rec.problem.name)}, "
                f"{e(rec.problem.section)}; file {e(name)}.png)</small></figcaption>"
                "</figure>"
            )
    for f in failures:
        parts.append(
            f"<h2 id='{e(_slug(f.name))}' class='error'>{e(f.name)} — error</h2>"
            f"<pre>{e(f.traceback)}</pre>"
        )
    parts.append("<h2 id='versions'>Versions</h2><ul>")
    parts += [f"<li>{e(k)}: {e(str(v))}</li>" for k, v in meta["versions"].items()]
    parts.append(f"</ul>{_SELF_CHECK}</body></html>")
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
        out.append(
            "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in cells[0]) + "</tr>"
        )
        out += [
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
            for row in cells[2:]
        ]
        out.append("</table>")
    return "".join(out)


def write_report(
    records, failures, out: str | Path, *, quick: bool, versions: dict[str, Any]
) -> dict[str, Path]:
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
    meta = {
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "quick": quick,
        "versions": versions,
    }
    results = {rec.problem.name: rec.to_dict() for rec in records}
    for f in failures:
        results[f.name] = {"problem": f.name, "status": "error", "error": f.error}
    paths = {
        "results.json": atomic_write_json(out / "results.json", results),
        "report.md": atomic_write_text(
            out / "report.md", _markdown(records, failures, figures, meta)
        ),
        "index.html": atomic_write_text(
            out / "index.html", _html(records, failures, figures, meta)
        ),
    }
    return paths
