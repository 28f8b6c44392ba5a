"""Every registered problem honours the framework contract, in --quick mode.

Each problem is run headless once (quick mode, the published parameters) and
must: succeed, pass every applicable comparison row (published values and
cross-method agreement), write strict JSON without reserved-key clashes,
round-trip its parameters through JSON, and build its figures.
"""

from __future__ import annotations

import json

import pytest

from workbench.catalogue import load_catalogue
from workbench.io import to_jsonable
from workbench.params import from_mapping, to_dict
from workbench.problem import RunContext, discover_problems
from workbench.runner import run_problem

PROBLEMS = discover_problems()


def test_registry_names_are_cli_friendly():
    for name, problem in PROBLEMS.items():
        assert name == name.lower() and " " not in name and "_" not in name, name
        assert problem.summary and problem.section


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_params_round_trip(name):
    Params = PROBLEMS[name].Params
    default = Params()
    assert from_mapping(Params, json.loads(json.dumps(to_dict(default)))) == default
    assert PROBLEMS[name].is_published_case(default)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_quick_run_meets_contract(name):
    problem = PROBLEMS[name]
    record = run_problem(
        problem,
        problem.Params(),
        RunContext(quick=True, executor="processes:2", progress=False),
        make_figures=True,
    )
    assert record.result.success, record.result.message
    failing = [
        (r.quantity, r.method, r.value, r.reference_value) for r in record.rows if r.passed is False
    ]
    assert not failing, failing
    assert record.rows, "a problem must compare something"
    cited = {c.published for c in record.result.comparisons if c.published}
    assert cited <= set(load_catalogue(name))
    text = json.dumps(to_jsonable(record.to_dict()), allow_nan=False)
    assert json.loads(text)["status"] == "pass"
    from workbench.reporting.figures import Figure, close

    for fig in record.figures.values():
        assert isinstance(fig, Figure)
        close(fig)
