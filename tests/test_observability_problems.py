"""The three observability problems in --quick mode: the issue's JSON keys, their types,
the findings, and bad parameters."""

import dataclasses
import json
import math

import pytest

from problems import LateralLineParams
from workbench.io import to_jsonable
from workbench.models.foil import TRACKABLE_DAMPING
from workbench.params import ParameterError, from_mapping, to_dict
from workbench.problem import RunContext, get_problem
from workbench.runner import run_problem

CTX = RunContext(quick=True, executor="serial", progress=False)


@pytest.fixture(scope="module")
def records():
    out = {}
    for name in ("observability-map", "observability-path", "sensor-placement"):
        p = get_problem(name)
        out[name] = run_problem(p, p.Params(), CTX, make_figures=False)
    return out


def test_map_keys_and_findings(records):
    rec = records["observability-map"]
    v = rec.result.values
    assert rec.result.success and all(r.passed is not False for r in rec.rows)
    assert set(v["best_sinusoid"]) == {"A0", "phi0"}
    for key in ("nu_best_sinusoid", "nu_path_eq_5_29", "nu_path_eq_5_30"):
        assert isinstance(v[key], float) and 0 < v[key] < math.inf
    assert v["nu_path_eq_5_30"] / v["nu_path_eq_5_29"] > 100
    assert v["nu_best_sinusoid"] < v["nu_path_eq_5_30"]
    # the trackable damping, with the printed one reported beside it (errata E5.4-3)
    assert v["b"] == TRACKABLE_DAMPING and v["b_published"] == 15.0
    assert v["saturated_fraction_eq_5_29"] == 0.0
    assert v["saturated_fraction_eq_5_29_published_b"] > 0.5
    assert v["tracking_rms_eq_5_29_published_b"] > 20 * v["tracking_rms_eq_5_29"]
    # the cross-check's eps respects the trailing-edge approach (errata E5.4-4)
    assert v["empirical_eps"] * 0.1 <= 0.02 * v["closest_trailing_edge_approach_eq_5_29"] * (
        1 + 1e-12
    )
    # the batched short-term map equals the per-point CVODES evaluator at its sampled points
    assert v["short_term_cvodes_max_rel_dev"] < 1e-8 and v["short_term_tiles"] >= 1
    json.dumps(to_jsonable(rec.to_dict()), allow_nan=False)


def test_path_keys_and_certificates(records):
    rec = records["observability-path"]
    v = rec.result.values
    assert rec.result.success and all(r.passed is not False for r in rec.rows)
    assert v["ipopt_status"] == "Solve_Succeeded"
    assert v["constraint_violation"] < 1e-6
    assert v["nu_optimized"] < v["nu_best_sinusoid"]
    # the optimum is not an artefact of 20 Hz sampling: 200 Hz agrees within 10 %
    assert v["nu_optimized_check_rate"] == pytest.approx(v["nu_optimized"], rel=0.1)
    assert isinstance(v["active_constraints"], list)
    assert v["active_vortex_proximity_constraints"]  # §5.4.1 finding (catalogue)
    # the closed loop's nu at check_rate differs from the on-reference model by the hold
    # error's first-order effect (measured/predicted 0.90 at 1.5 kg/s; errata E5.4-3)
    gap = abs(
        v["nu_optimized_closed_loop_check_rate"] / v["nu_optimized_on_reference_check_rate"] - 1
    )
    assert 0.3 < gap / v["hold_error_nu_effect_predicted"] < 2.0
    assert v["b"] == TRACKABLE_DAMPING
    # the NLP's objective is the 20 Hz loop itself: CVODES along it agrees to the RK4 error
    assert v["nlp_vs_cvodes_rel_dev"] < 1e-6
    assert v["nu_optimized_closed_loop_zoh"] == pytest.approx(v["nu_optimized"], rel=1e-6)
    assert (
        v["n_starts_converged"]
        == sum(s["ipopt_status"] == "Solve_Succeeded" for s in v["starts"])
        >= 1
    )


def test_sensor_placement_keys_and_ordering(records):
    rec = records["sensor-placement"]
    v = rec.result.values
    assert rec.result.success and all(r.passed is not False for r in rec.rows)
    tol = 1e-6 * v["lambda_min_relaxed"]
    assert v["lambda_min_relaxed"] + tol >= v["lambda_min_bruteforce"] >= v["lambda_min_swapped"]
    assert v["lambda_min_swapped"] >= v["lambda_min_rounded"]
    assert v["lambda_min_bruteforce"] >= v["lambda_min_dissertation_layout"]
    assert len(v["chosen_sensors"]) == 4 and v["n_subsets"] == 1820
    # the SDP at 1.5 kg/s (eigenvalues 6e6..6e15): solved, certified, solver reported
    assert v["sdp_status"] == "optimal" and v["sdp_solver_used"] == "CLARABEL"
    assert 0 <= v["sdp_duality_gap"] < 1e-6
    assert [a["solver"] for a in v["sdp_attempts"]] == ["CLARABEL"]
    # finding (errata note on §5.2/[126]): the E-optimal ports lie aft of the 7 %/20 % layout
    assert v["chosen_mean_chord_fraction"] > 0.20


def test_shared_parameters_are_one_base_with_the_same_keys():
    names = {
        "U",
        "spacing",
        "gamma",
        "chord",
        "thickness",
        "rho",
        "R_p",
        "m",
        "b",
        "S",
        "k_p",
        "k_d",
        "alpha_max",
        "sample_rate",
        "n_periods",
        "scale_phi",
        "scale_y_v",
        "scale_gamma",
    }
    assert {f.name for f in dataclasses.fields(LateralLineParams)} == names
    for problem in ("observability-map", "observability-path", "sensor-placement"):
        P = get_problem(problem).Params
        assert issubclass(P, LateralLineParams)
        assert P().b == TRACKABLE_DAMPING
        assert names <= set(to_dict(P()))
        with pytest.raises(ParameterError, match=r"b must be >= 0 and finite \(got -1.0\)"):
            from_mapping(P, {"b": -1.0})
        with pytest.raises(ParameterError, match=r"scale_y_v must be > 0"):
            from_mapping(P, {"scale_y_v": 0.0})


def test_bad_parameters():
    P = get_problem("sensor-placement").Params
    with pytest.raises(ParameterError, match=r"k must be an integer in \[1, 16\] \(got 17\)"):
        from_mapping(P, {"k": 17})
    M = get_problem("observability-map").Params
    with pytest.raises(ParameterError, match=r"eps must be in \[1e-08, 1\]"):
        from_mapping(M, {"eps": 5.0})
    with pytest.raises(
        ParameterError, match=r"sample_rate must be an integer multiple of control_rate"
    ):
        from_mapping(M, {"sample_rate": 30.0})
    Q = get_problem("observability-path").Params
    with pytest.raises(ParameterError, match=r"wall_margin must be < wall_half_width"):
        from_mapping(Q, {"wall_margin": 0.2})
    with pytest.raises(ParameterError, match=r"objective must be one of"):
        from_mapping(Q, {"objective": "trace"})
    with pytest.raises(ParameterError, match=r"sdp_fallback_solver must be one of the installed"):
        from_mapping(P, {"sdp_fallback_solver": "NOPE"})
