"""Full (non-quick) runs of the chapter-4 problems: every comparison row passes.

Slow (about 30 s each on one core): kept out of the default run."""

from __future__ import annotations

import pytest

from workbench.problem import RunContext, get_problem
from workbench.runner import run_problem


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sleigh-limit-cycle", "sleigh-bifurcation", "sleigh-pursuit"])
def test_full_run_passes(name):
    problem = get_problem(name)
    record = run_problem(
        problem, problem.Params(), RunContext(quick=False, executor="serial", progress=False)
    )
    assert record.result.success, record.result.message
    failing = [(r.quantity, r.method, r.value) for r in record.rows if r.passed is False]
    assert not failing, failing
    if name == "sleigh-pursuit":
        v = record.result.values
        assert v["false_guarantees"] == 0 and v["validation_guaranteed"] > 100
        assert v["integrator_failures"] == 0
        cells = [c for row in v["capture_times_by_prey"].values() for c in row.values()]
        assert len(cells) == 8 and all(c["captured"] for c in cells if c["guaranteed"])
    if name == "sleigh-bifurcation":
        rows = record.result.values["boundary"]
        assert len(rows) == 12
        assert all(r["method"].startswith("fold curve") for r in rows), rows
