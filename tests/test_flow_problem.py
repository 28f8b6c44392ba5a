"""The foil-flow problem: quick run, JSON keys of issue 4, parameter validation."""

import json

import pytest

from problems.foil_flow import PROBLEM, FoilFlowParams
from workbench.io import to_jsonable
from workbench.params import ParameterError, from_mapping
from workbench.problem import RunContext
from workbench.runner import run_problem


@pytest.fixture(scope="module")
def record():
    return run_problem(
        PROBLEM, FoilFlowParams(), RunContext(quick=True, executor="serial", progress=False)
    )


def test_quick_run_passes_and_has_the_issue_keys(record):
    assert record.passed, [(r.quantity, r.value) for r in record.rows if r.passed is False]
    out = json.loads(json.dumps(to_jsonable(record.to_dict()), allow_nan=False))
    for key in (
        "max_normal_velocity_ratio",
        "kutta_residual",
        "vortex_circulation_error",
        "pressure_differences",
    ):
        assert key in out
    assert out["max_normal_velocity_ratio"] < 1e-9
    assert out["kutta_residual"] < 1e-12
    assert out["vortex_circulation_error"] < 1e-9 and out["n_vortex_contours"] > 0
    assert len(out["pressure_differences"]) == len(FoilFlowParams().states)
    assert all(len(row["dp"]) == 3 for row in out["pressure_differences"])


def test_other_parameters_mark_published_rows_not_applicable():
    p = from_mapping(FoilFlowParams, {"U": 0.2, "a": 0.5, "n_random_states": 3})
    rec = run_problem(PROBLEM, p, RunContext(quick=True, executor="serial", progress=False))
    assert rec.passed
    assert any(r.passed is None for r in rec.rows)  # published rows are n/a off the published case
    assert rec.result.values["shedding_frequency"] == pytest.approx(0.4)


def test_bad_parameters():
    with pytest.raises(ParameterError, match=r"U must be > 0"):
        from_mapping(FoilFlowParams, {"U": -1.0})
    with pytest.raises(ParameterError, match=r"states\[0\] must be \(phi, y_v, gamma, alpha\)"):
        from_mapping(FoilFlowParams, {"states": [[0.0, 0.1]]})
    with pytest.raises(ParameterError, match=r"thickness must be < chord"):
        run_problem(
            PROBLEM,
            from_mapping(FoilFlowParams, {"thickness": 0.2}),
            RunContext(quick=True, executor="serial", progress=False),
        )


def test_full_run_passes():
    """Default (non-quick) resolution: 24 random states, 35 s loops; about a second."""
    rec = run_problem(
        PROBLEM, FoilFlowParams(), RunContext(quick=False, executor="serial", progress=False)
    )
    assert rec.passed, [(r.quantity, r.value) for r in rec.rows if r.passed is False]
    assert rec.result.values["n_random_states"] == 24
    loops = rec.result.values["closed_loop"]
    assert loops["ref1"]["published"]["saturated_fraction"] > 0.5
    assert loops["ref1"]["trackable"]["tail_rms_error"] < 3e-3
