"""The runner, the CLI and the report, on a small but real in-test problem.

The problem integrates exp on [0, x] two ways (composite trapezoid and
Gauss–Legendre) and compares with the closed form e^x - 1, which is also
"published" in a temporary catalogue.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from workbench import catalogue, cli
from workbench.params import check_int, check_positive
from workbench.problem import Comparison, Problem, ProblemResult, RunContext
from workbench.runner import run_problem


@dataclass(frozen=True)
class QuadParams:
    x: float = 1.0  #: upper limit
    n: int = 200  #: trapezoid panels

    def __post_init__(self):
        check_positive("x", self.x, what="the upper integration limit")
        check_int("n", self.n, minimum=1, what="the number of trapezoid panels")


def _solve(p: QuadParams, ctx: RunContext) -> ProblemResult:
    n = 20 if ctx.quick else p.n
    t = np.linspace(0.0, p.x, n + 1)
    trap = float(np.trapezoid(np.exp(t), t))
    nodes, weights = np.polynomial.legendre.leggauss(12)
    gauss = float(0.5 * p.x * np.sum(weights * np.exp(0.5 * p.x * (nodes + 1))))
    if p.x > 50:
        return ProblemResult(
            {"integral": math.inf}, [], success=False, message="x too large for this toy quadrature"
        )
    return ProblemResult(
        values={"integral_trapezoid": trap, "integral_gauss": gauss, "n_used": n},
        comparisons=[
            Comparison("∫exp", {"trapezoid": trap, "Gauss-Legendre": gauss}, published="e_minus_1"),
            Comparison(
                "trapezoid vs Gauss",
                {"Gauss-Legendre": gauss, "trapezoid": trap},
                reference="Gauss-Legendre",
                rtol=p.x**2 / (4 * n**2),
            ),
        ],
        data={"t": t},
    )


def _figures(result):
    from workbench.reporting.figures import new_axes

    fig, ax = new_axes()
    ax.plot(result.data["t"], np.exp(result.data["t"]))
    return {"integrand": fig}


PROBLEM = Problem(
    "quad-demo",
    "Quadrature of exp two ways",
    "§0.0",
    QuadParams,
    _solve,
    _figures,
    numerical_fields=("n",),
)

CATALOGUE = """
[[value]]
key = "e_minus_1"
quantity = "integral of exp on [0, 1]"
value = 1.718281828459045
source = "closed form"
tolerance = 1e-4
tolerance_kind = "rel"
why = "trapezoid error with 20 panels is 3.6e-4 relative in quick mode... so quick fails"
"""


@pytest.fixture
def registry(tmp_path, monkeypatch):
    (tmp_path / "quad-demo.toml").write_text(CATALOGUE)
    monkeypatch.setattr(catalogue, "catalogue_dir", lambda: tmp_path)
    monkeypatch.setattr(cli, "discover_problems", lambda: {"quad-demo": PROBLEM})
    return tmp_path


def test_run_problem_judges_rows(registry):
    rec = run_problem(PROBLEM, QuadParams(), RunContext(progress=False))
    by = {(r.quantity, r.method): r for r in rec.rows}
    assert by[("∫exp", "Gauss-Legendre")].passed
    assert by[("∫exp", "trapezoid")].passed  # 200 panels: 3.6e-6 relative
    assert by[("trapezoid vs Gauss", "trapezoid")].passed
    assert rec.passed
    quick = run_problem(PROBLEM, QuadParams(), RunContext(quick=True, progress=False))
    assert not quick.passed  # 20 panels miss the 1e-4 published tolerance: reported, not hidden
    assert [r.passed for r in quick.rows if r.method == "trapezoid"][0] is False


#: The top-level keys of a ``--json`` document after the problem's own values, in order
#: (the JSON contract; written out here, independently of runner.RESERVED_KEYS).
JSON_RUN_KEYS = [
    "problem",
    "section",
    "params",
    "quick",
    "success",
    "message",
    "status",
    "comparisons",
    "timings",
    "versions",
]
ROW_KEYS = [
    "quantity",
    "method",
    "value",
    "reference_label",
    "reference_value",
    "deviation",
    "deviation_kind",
    "tolerance",
    "passed",
    "source",
    "why",
    "unit",
]


def test_run_record_is_a_result_with_the_json_keys_kept(registry):
    import dataclasses

    from workbench.results import Result
    from workbench.runner import RunRecord

    rec = run_problem(PROBLEM, QuadParams(), RunContext(progress=False))
    quick = run_problem(PROBLEM, QuadParams(), RunContext(quick=True, progress=False))
    failed = run_problem(PROBLEM, QuadParams(x=60.0), RunContext(progress=False))
    assert isinstance(rec, RunRecord) and isinstance(rec, Result)
    assert (rec.success, rec.status) == (True, "pass")
    assert (quick.success, quick.status) == (True, "fail")  # a failing row, the solve fine
    assert (failed.success, failed.status) == (False, "fail")
    assert failed.message == "x too large for this toy quadrature"
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.rows = []
    d = rec.to_dict()
    assert list(d) == ["integral_trapezoid", "integral_gauss", "n_used", *JSON_RUN_KEYS]
    assert (d["success"], d["status"], d["message"]) == (True, "pass", "")
    assert d["params"] == {"x": 1.0, "n": 200} and d["quick"] is False
    assert [list(r) for r in d["comparisons"]] == [ROW_KEYS] * 3
    q = quick.to_dict()
    assert (q["status"], q["n_used"]) == ("fail", 20)
    assert [r["passed"] for r in q["comparisons"]] == [False, True, True]  # trapezoid: 3.6e-4
    from workbench.io import to_json_text

    f = json.loads(to_json_text(failed.to_dict()))
    assert f["integral"] == "inf" and f["comparisons"] == []
    assert (f["success"], f["status"]) == (False, "fail")


def test_published_rows_not_applicable_off_the_published_case(registry):
    rec = run_problem(PROBLEM, QuadParams(x=2.0), RunContext(progress=False))
    published_rows = [r for r in rec.rows if r.reference_label == "published"]
    assert all(r.passed is None for r in published_rows)
    assert rec.passed  # the cross-method row still judges, and passes


def test_cli_solve_writes_json(registry, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"x": 1.0, "n": 400}))
    out = tmp_path / "out.json"
    plots = tmp_path / "plots"
    code = cli.main(
        [
            "solve",
            "quad-demo",
            "--params",
            str(params),
            "--json",
            str(out),
            "--plots",
            str(plots),
            "--no-progress",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "quad-demo" in text and "PASS" in text and "published" in text
    data = json.loads(out.read_text())
    assert data["n_used"] == 400 and data["status"] == "pass" and data["problem"] == "quad-demo"
    assert data["params"] == {"x": 1.0, "n": 400}
    assert abs(data["integral_gauss"] - (math.e - 1)) < 1e-12
    assert "numpy" in data["versions"] and data["comparisons"]
    assert (plots / "integrand.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "content,pattern",
    [
        ('{"nn": 3}', r"error: unknown parameter 'nn'; valid keys are: n, x"),
        (
            '{"x": -1}',
            r"error: x must be > 0 and finite \(got -1.0\); x is the upper integration limit",
        ),
        ('{"n": "many"}', r"error: n must be an integer \(got 'many'\)"),
        ("[1, 2]", r"must hold a JSON object"),
        ('{"x": 1,,}', r"not valid JSON"),
    ],
)
def test_cli_user_errors_exit_2_without_traceback(registry, tmp_path, capsys, content, pattern):
    params = tmp_path / "p.json"
    params.write_text(content)
    code = cli.main(["solve", "quad-demo", "--params", str(params), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    import re

    assert re.search(pattern, err), err


def test_cli_unknown_problem(registry, capsys):
    assert cli.main(["solve", "nope"]) == 2
    assert "unknown problem 'nope'; valid problems are: quad-demo" in capsys.readouterr().err


def test_cli_failed_solve_exits_1(registry, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text('{"x": 60}')
    assert cli.main(["solve", "quad-demo", "--params", str(params), "--no-progress"]) == 1
    assert "solve failed: x too large" in capsys.readouterr().err


def test_cli_strict_flags_failing_rows(registry, capsys):
    assert cli.main(["solve", "quad-demo", "--quick", "--no-progress"]) == 0
    assert cli.main(["solve", "quad-demo", "--quick", "--strict", "--no-progress"]) == 1


def test_cli_list(registry, capsys):
    assert cli.main(["list"]) == 0
    assert "quad-demo" in capsys.readouterr().out


def test_reproduce_writes_report(registry, tmp_path, capsys):
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["quad-demo"]["status"] == "pass"
    html = (out / "index.html").read_text()
    assert "data:image/png;base64," in html and "quad-demo" in html
    md = (out / "report.md").read_text()
    assert "| ∫exp | trapezoid |" in md and "closed form" in md
    assert list((out / "figures").glob("*.png"))


def test_extra_tables_are_printed_and_reported(registry, tmp_path, capsys, monkeypatch):
    def solve_with_table(p, ctx):
        res = _solve(p, ctx)
        res.tables["panel counts"] = (
            "| n | error |\n|---|---|\n| 20 | 3.6e-4 |\n\n| a | b |\n|---|---|\n| 1 | 2 |"
        )
        return res

    import dataclasses

    prob = dataclasses.replace(PROBLEM, solve=solve_with_table)
    monkeypatch.setattr(cli, "discover_problems", lambda: {"quad-demo": prob})
    assert cli.main(["solve", "quad-demo", "--no-progress"]) == 0
    assert "panel counts\n| n | error |" in capsys.readouterr().out
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--out", str(out), "--no-progress"]) == 0
    html = (out / "index.html").read_text()
    assert "<h3>panel counts</h3><table><tr><th>n</th><th>error</th></tr><tr><td>20</td>" in html
    assert "<th>a</th><th>b</th>" in html
    assert "### panel counts" in (out / "report.md").read_text()
