"""The three chapter-4 problems: issue JSON keys, parameter validation, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from workbench.io import to_jsonable
from workbench.params import ParameterError, from_mapping
from workbench.problem import RunContext, get_problem

LIMIT_CYCLE_KEYS = {
    "period",
    "floquet_multipliers",
    "mean_speed",
    "mean_speed_theory",
    "mean_omega_sq",
    "mean_omega_sq_theory",
    "max_heading_deviation",
    "max_heading_deviation_theory",
}


@pytest.fixture(scope="module")
def limit_cycle_result():
    prob = get_problem("sleigh-limit-cycle")
    return prob.solve(prob.Params(), RunContext(quick=True, executor="serial", progress=False))


def test_limit_cycle_keys_and_certificates(limit_cycle_result):
    v = limit_cycle_result.values
    assert limit_cycle_result.success
    assert LIMIT_CYCLE_KEYS <= set(v)
    mults = v["floquet_multipliers"]
    assert abs(mults[0] - 1.0) < 1e-8  # trivial first, the multiplier itself
    assert v["floquet_multiplier_moduli"] == pytest.approx([abs(m) for m in mults], rel=1e-15)
    assert all(abs(m) < 1 for m in mults[1:])  # stable forward swimming (defaults)
    # complex multipliers reach the JSON as {"re", "im"}, real ones as signed numbers
    enc = to_jsonable(mults)
    for m, e in zip(mults, enc):
        if isinstance(m, complex):
            assert e == {"re": m.real, "im": m.imag}
        else:
            assert isinstance(e, float) and e == m
    assert [complex(*p) for p in v["floquet_multipliers_complex"]] == pytest.approx(
        [complex(m) for m in mults], abs=0
    )
    # resolution fields: every multiplier of the default fish is resolved, and Liouville's
    # integral (integrated alongside) is log det M = log of the multipliers' product
    assert v["floquet_resolved"] == [True, True, True]
    assert len(v["floquet_error_bounds"]) == 3 and max(v["floquet_error_bounds"]) < 1e-6
    prod = abs(np.prod([complex(*z) for z in v["floquet_multipliers_complex"]]))
    assert v["floquet_log_product"] == pytest.approx(math.log(prod), abs=1e-8)
    assert v["newton_residual"] < 1e-10 and v["periodicity_error"] < 1e-8
    assert v["newton_iterations"] >= 1
    json.dumps(to_jsonable(v), allow_nan=False)


def test_limit_cycle_with_other_parameters():
    """Not the defaults: a slower, stiffer fish; the orbit still satisfies the exact
    averaging identity and the theory within its stated tolerance."""
    prob = get_problem("sleigh-limit-cycle")
    params = from_mapping(prob.Params, {"l": 0.08, "d": 0.3, "K1": 0.6, "K2": 6.0})
    res = prob.solve(params, RunContext(quick=True, executor="serial", progress=False))
    v = res.values
    assert res.success
    assert v["omega_sq_weighted_mean_speed"] == pytest.approx(v["mean_speed_theory"], rel=1e-7)
    assert v["mean_speed"] == pytest.approx(v["mean_speed_theory"], rel=0.02)


def test_limit_cycle_rejects_spinning_gains():
    prob = get_problem("sleigh-limit-cycle")
    params = from_mapping(prob.Params, {"K1": 10.0, "K2": 1.0})
    with pytest.raises(ParameterError, match=r"outside the forward-swimming region.*K1_max"):
        prob.solve(params, RunContext(quick=True, executor="serial", progress=False))


def test_pursuit_rejects_spinning_gains():
    prob = get_problem("sleigh-pursuit")
    params = from_mapping(prob.Params, {"K1": 10.0, "K2": 1.0})
    with pytest.raises(ParameterError, match=r"outside the forward-swimming region.*K1_max"):
        prob.solve(params, RunContext(quick=True, executor="serial", progress=False))


@pytest.mark.parametrize(
    "name,mapping,match",
    [
        ("sleigh-limit-cycle", {"m": -1.0}, r"m must be > 0"),
        ("sleigh-limit-cycle", {"K2": 0}, r"K2 must be > 0"),
        ("sleigh-limit-cycle", {"n_segments": 1}, r"n_segments must be >= 2"),
        ("sleigh-bifurcation", {"a_values": []}, r"a_values must be a non-empty list"),
        ("sleigh-bifurcation", {"K2_values": [1.0, -2.0]}, r"K2_values\[1\] must be > 0"),
        ("sleigh-bifurcation", {"K2_values": [2.0, 1.0]}, r"K2_values"),
        ("sleigh-pursuit", {"r0": 0.1}, r"r0 must be > r_capture"),
        ("sleigh-pursuit", {"R": 0.0}, r"R must be > 0"),
        ("sleigh-pursuit", {"delta_star_dpp": 2.0}, r"delta_star"),
        ("sleigh-pursuit", {"d": 0.0}, r"d must be > 0"),
        ("sleigh-pursuit", {"mu_feedforward": "prey"}, r"mu_feedforward must be one of"),
    ],
)
def test_bad_parameters(name, mapping, match):
    with pytest.raises(ParameterError, match=match):
        from_mapping(get_problem(name).Params, mapping)


def test_bifurcation_boundary_rows():
    """One map cell: the issue's keys, two methods within 3 k1_tol, a* > 2 sqrt(K2)."""
    prob = get_problem("sleigh-bifurcation")
    params = from_mapping(
        prob.Params,
        {"a_values": [0.5], "K2_values": [1.0], "K2_branch": 1.0, "branch_period_max": 20.0},
    )
    res = prob.solve(params, RunContext(quick=True, executor="serial", progress=False))
    assert res.success, res.message
    (row,) = res.values["boundary"]
    assert {"a", "K2", "K1_max_simulation", "K1_max_continuation"} <= set(row)
    assert row["K1_max_simulation"] == pytest.approx(row["K1_max_continuation"], abs=3e-5)
    assert res.values["a_star"] > 2.0
    assert abs(res.values["hopf_a"]) < 0.02
    json.dumps(to_jsonable(res.values), allow_nan=False)
