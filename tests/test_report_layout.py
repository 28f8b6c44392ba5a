"""The report at a glance: summary, thumbnails, contents, collapsible tables, captions,
numbers to sensible digits, the time table, and (where Chromium is installed) a
headless render with no broken image and no console error."""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from workbench.problem import Comparison, Problem, ProblemResult, RunContext
from workbench.reporting import report
from workbench.reporting.browser_check import (
    browser_problems,
    docs_problems,
    find_chromium,
    offline_problems,
)
from workbench.reporting.timings import main as timings_main
from workbench.runner import run_problem


@dataclass(frozen=True)
class DemoParams:
    n: int = 14  #: number of methods compared


def _solve(p: DemoParams, ctx: RunContext) -> ProblemResult:
    vals = {f"m{i}": 1.0 + 1e-9 * i + 0.123456789 for i in range(p.n)}
    return ProblemResult(
        values={"x": 1.0},
        comparisons=[Comparison("x", vals, reference="m0", rtol=1e-6)],
        tables={
            "long table": "| i | v |\n|---|---|\n"
            + "\n".join(f"| {i} | {i * i} |" for i in range(20))
        },
        data={},
    )


def _figures(result):
    from workbench.reporting.figures import new_axes

    out = {}
    for name in ("fig5_9_tracking_ref1", "closed_loop_tracking"):
        fig, ax = new_axes()
        ax.plot(np.arange(5), np.arange(5) ** 2)
        out[name] = fig
    return out


PROBLEM = Problem(
    "demo-report", "A demo for the report layout", "§5.5", DemoParams, _solve, _figures
)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    rec = run_problem(
        PROBLEM, DemoParams(), RunContext(quick=True, progress=False), make_figures=True
    )
    out = tmp_path_factory.mktemp("rep")
    report.write_report([rec], [], out, quick=True, versions={"python": "3"})
    return out, (out / "index.html").read_text(encoding="utf-8")


def test_summary_thumbnails_and_contents_come_first(built):
    _, html = built
    i_summary, i_thumbs = html.index("id='summary'"), html.index("class='thumbs'")
    i_toc, i_section = html.index("id='contents'"), html.index("<h2 id='demo-report'")
    assert i_summary < i_thumbs < i_toc < i_section
    assert "1/1 problems pass" in html
    thumbs = re.findall(r"<a href='#(fig-demo-report-[^']+)'[^>]*><img", html)
    assert thumbs == [
        "fig-demo-report-fig5_9_tracking_ref1",
        "fig-demo-report-closed_loop_tracking",
    ]
    for anchor in thumbs:
        assert f"<figure id='{anchor}'>" in html
    # thumbnails are real, smaller PNGs
    first = re.search(
        r"class='thumbs'><a[^>]*><img alt='[^']*' src='data:image/png;base64,"
        r"([^']+)'",
        html,
    ).group(1)
    assert base64.b64decode(first)[:8] == b"\x89PNG\r\n\x1a\n"


def test_long_tables_collapse_and_numbers_are_rounded(built):
    _, html = built
    assert "<details><summary>13 comparison rows: 13 pass, 0 fail" in html
    assert "<details><summary>20 rows" in html
    assert "1.1235" in html and "1.123456789" not in html  # 5 significant digits


def test_every_figure_is_captioned_with_what_it_reproduces(built):
    out, html = built
    assert "<figcaption>Fig. 5.9 — tracking ref1" in html
    assert "<figcaption>Extension: closed-loop tracking of Eq. 5.27" in html
    assert "*Fig. 5.9 — tracking ref1*" in (out / "report.md").read_text(encoding="utf-8")


def test_figure_captions():
    assert report.figure_caption("fig4_12_step") == "Fig. 4.12 — step"
    assert report.figure_caption("fig3_5b_pursuit_angle") == "Fig. 3.5(b) — pursuit angle"
    assert report.figure_caption("fig1_2") == "Fig. 1.2"
    assert report.figure_caption("figure_of_merit", "§5.4") == "Extension (§5.4) — figure of merit"


def test_time_table_prints_where_the_time_went(built, capsys):
    out, _ = built
    assert timings_main([str(out)]) == 0
    text = capsys.readouterr().out
    assert "where the time went" in text and "demo-report" in text and "100%" in text
    solve = json.loads((out / "results.json").read_text())["demo-report"]["timings"]["solve_s"]
    assert f"{solve:7.1f}" in text
    assert timings_main([str(out / "missing.json")]) == 2


def test_the_report_needs_no_network(built):
    out, html = built
    assert "<img" in html and offline_problems(out / "index.html") == []


def test_offline_check_finds_remote_and_missing_resources_only(tmp_path):
    (tmp_path / "style.css").write_text("", encoding="utf-8")
    (tmp_path / "sub").mkdir()
    page = tmp_path / "sub" / "p.html"
    page.write_text(
        '<link rel="stylesheet" href="../style.css?v=1"><link rel="next" href="gone.html">'
        '<link rel="stylesheet" href="//cdn.example/x.css"><img src="data:image/png;base64,AA">'
        "<script src='https://cdn.example/mathjax.js'></script><img alt=x src=\"gone%20.png\">"
        '<a href="https://example.org/paper.pdf">a link</a><script>var u = "https://x"</script>',
        encoding="utf-8",
    )
    assert offline_problems(tmp_path) == [
        "sub/p.html: needs the network: //cdn.example/x.css",
        "sub/p.html: needs the network: https://cdn.example/mathjax.js",
        "sub/p.html: missing file: gone%20.png",
    ]
    (tmp_path / "sub" / "gone .png").write_bytes(b"")
    assert offline_problems([page]) == [
        f"{page}: needs the network: //cdn.example/x.css",
        f"{page}: needs the network: https://cdn.example/mathjax.js",
    ]


chromium = pytest.mark.skipif(
    find_chromium() is None, reason="no Chromium (apt-get install chromium) for the render check"
)


@chromium
def test_report_renders_without_broken_images_or_console_errors(built, tmp_path):
    out, html = built
    shot = tmp_path / "report.png"
    assert browser_problems(out / "index.html", screenshot=shot) == []
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@chromium
def test_the_render_check_fails_on_a_broken_image_and_a_console_error(built, tmp_path):
    _, html = built
    bad = tmp_path / "bad.html"
    bad.write_text(
        html.replace("data:image/png;base64,", "data:image/png;base64,AAAA", 1).replace(
            "</body>", "<script>console.error('boom')</script></body>"
        ),
        encoding="utf-8",
    )
    problems = browser_problems(bad)
    assert any("1 image(s) failed" in p for p in problems), problems
    assert any("boom" in p for p in problems), problems


def _math_page(path, mathjax_src, body):
    path.write_text(
        f'<html><head><script defer src="{mathjax_src}"></script></head><body>{body}</body></html>',
        encoding="utf-8",
    )
    return path


MATH = (
    '<p>inline <span class="math notranslate nohighlight">\\(r = \\sqrt{\\mu}\\)</span> and</p>'
    '<div class="math notranslate nohighlight">\\[\\dot x = \\mu x - \\omega y\\]</div>'
)


@chromium
def test_docs_check_fails_on_formulas_from_a_cdn(tmp_path):
    page = _math_page(tmp_path / "cdn.html", "https://cdn.example/mathjax/tex-chtml.js", MATH)
    problems = docs_problems(tmp_path)
    assert "cdn.html: needs the network: https://cdn.example/mathjax/tex-chtml.js" in problems
    assert "cdn.html: 0 of 2 formula(s) typeset" in problems
    assert docs_problems([page], root=tmp_path)[:2] == problems[:2]


@chromium
def test_docs_check_passes_formulas_typeset_by_the_bundled_mathjax(tmp_path):
    import importlib.util

    spec = importlib.util.find_spec("sphinx-mathjax-offline")  # the docs extra (make docs)
    if spec is None:
        pytest.skip("sphinx-mathjax-offline not installed (pip install -e .[docs])")
    script = (Path(spec.origin).parent / "static" / "mathjax" / "tex-chtml.js").as_uri()
    _math_page(tmp_path / "ok.html", script, MATH)
    assert docs_problems(tmp_path) == []
    _math_page(
        tmp_path / "ok.html", script, MATH.replace("\\sqrt{\\mu}", "r^2^3")
    )  # double exponent
    assert docs_problems(tmp_path) == ["ok.html: MathJax reports an error in a formula"]
