"""E-optimal sensor selection: SDP bound ≥ brute force ≥ swap ≥ rounding."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.optimize.sensor_placement import (
    brute_force,
    e_optimal_relaxation,
    lambda_min_of_subsets,
    place_sensors,
    round_top_k,
    swap_search,
)
from workbench.params import ParameterError


def rank_one_information(rng, N, n, rank=1):
    V = rng.normal(size=(N, rank, n))
    return np.einsum("ira,irb->iab", V, V)


def test_ordering_of_stages_16_choose_4():
    """The issue's size: 16 candidates, k = 4, 1820 subsets."""
    rng = np.random.default_rng(42)
    M = rank_one_information(rng, 16, 3)
    r = place_sensors(M, 4)
    assert r.success and r.relaxation.status == "optimal"
    assert r.n_subsets == 1820
    tol = 1e-7 * r.lambda_min_relaxed
    assert r.lambda_min_relaxed + tol >= r.lambda_min_bruteforce >= r.lambda_min_swapped - 1e-12
    assert r.lambda_min_swapped >= r.lambda_min_rounded
    assert 0 <= r.gap_to_bound < 1 and r.gap_to_bruteforce >= 0
    # relaxation certificate: the weights are feasible and reproduce the value
    w = r.relaxation.weights
    assert abs(w.sum() - 4) < 1e-6 and np.all(w >= 0) and np.all(w <= 1)
    assert r.relaxation.certificate == pytest.approx(r.lambda_min_relaxed, rel=1e-6)
    # the brute-force value is the exhaustive maximum (independent loop)
    best = max(
        np.linalg.eigvalsh(M[list(S)].sum(0))[0] for S in itertools.combinations(range(16), 4)
    )
    assert r.lambda_min_bruteforce == pytest.approx(best, rel=1e-12)
    assert lambda_min_of_subsets(M, [r.chosen])[0] == pytest.approx(r.lambda_min_bruteforce)


def test_known_optimum_axis_sensors():
    """Three sensors each see one axis strongly, the rest see weak mixtures:
    the E-optimal triple is the axis sensors and the relaxation is tight."""
    rng = np.random.default_rng(3)
    weak = 0.01 * rank_one_information(rng, 9, 3)
    strong = np.array([np.diag(v) for v in ([2.0, 0, 0], [0, 3.0, 0], [0, 0, 2.5])])
    M = np.concatenate([weak[:4], strong, weak[4:]])
    r = place_sensors(M, 3)
    assert r.chosen == (4, 5, 6) and r.swapped == (4, 5, 6)
    assert r.lambda_min_bruteforce == pytest.approx(2.0, abs=0.05)
    assert r.gap_to_bound < 0.05


def test_k_equals_n_is_trivial():
    rng = np.random.default_rng(0)
    M = rank_one_information(rng, 5, 2, rank=2)
    r = place_sensors(M, 5)
    lam = np.linalg.eigvalsh(M.sum(0))[0]
    for v in (r.lambda_min_rounded, r.lambda_min_swapped, r.lambda_min_bruteforce):
        assert v == pytest.approx(lam, rel=1e-12)
    assert r.lambda_min_relaxed == pytest.approx(lam, rel=1e-6)


def test_swap_search_reaches_local_optimum_from_bad_start():
    rng = np.random.default_rng(7)
    M = rank_one_information(rng, 10, 3)
    S, val, n_swaps = swap_search(M, (0, 1, 2))
    assert n_swaps >= 0 and len(S) == 3
    # no single exchange improves it
    for a in S:
        for j in set(range(10)) - set(S):
            T = sorted(set(S) - {a} | {j})
            assert lambda_min_of_subsets(M, [T])[0] <= val * (1 + 1e-12) + 1e-15


def test_base_information_added():
    rng = np.random.default_rng(11)
    M = rank_one_information(rng, 6, 2)
    base = np.diag([0.5, 0.0])
    S, val, _ = brute_force(M, 1, base=base)
    assert val == pytest.approx(max(np.linalg.eigvalsh(M[i] + base)[0] for i in range(6)))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), N=st.integers(3, 8), n=st.integers(1, 3), data=st.data())
def test_bound_property(seed, N, n, data):
    k = data.draw(st.integers(1, N))
    rng = np.random.default_rng(seed)
    M = rank_one_information(rng, N, n, rank=2)
    r = place_sensors(M, k)
    assert r.success
    scale = np.max(np.linalg.eigvalsh(M.sum(0)))
    assert r.lambda_min_bruteforce <= r.lambda_min_relaxed + 1e-6 * scale
    assert r.lambda_min_swapped <= r.lambda_min_bruteforce + 1e-12 * scale
    assert r.lambda_min_rounded <= r.lambda_min_swapped + 1e-12 * scale


def test_round_top_k():
    assert round_top_k([0.1, 0.9, 0.5, 0.9], 2) == (1, 3)


def test_bad_input():
    M = np.stack([np.eye(2)] * 4)
    with pytest.raises(
        ParameterError,
        match=r"k must be an integer in \[1, 4\] \(got 5\); k is the number of sensors chosen from N = 4",
    ):
        place_sensors(M, 5)
    with pytest.raises(ParameterError, match=r"k must be an integer in \[1, 4\] \(got 0\)"):
        e_optimal_relaxation(M, 0)
    bad = M.copy()
    bad[0] = [[1.0, 0.0], [0.0, -1.0]]
    with pytest.raises(ParameterError, match="M must be positive semi-definite"):
        place_sensors(bad, 2)
    bad = M.copy()
    bad[1] = [[1.0, 0.5], [0.0, 1.0]]
    with pytest.raises(ParameterError, match="M must be symmetric"):
        place_sensors(bad, 2)
    with pytest.raises(ParameterError, match=r"M must have shape \(N, n, n\)"):
        place_sensors(np.eye(2), 1)
    with pytest.raises(ParameterError, match="exceeds max_subsets"):
        brute_force(np.stack([np.eye(2)] * 30), 15, max_subsets=1000)
    with pytest.raises(ParameterError, match="solver must be one of the installed cvxpy solvers"):
        e_optimal_relaxation(M, 2, solver="NOPE")


@pytest.mark.parametrize("scale", [1e8, 1e-6])
def test_badly_scaled_information_keeps_the_ordering(scale):
    """Uniform scales 1e8 and 1e-6 on top of a 1e6 anisotropy (eigenvalues spanning ~1e8
    within each matrix, as the lateral-line ports' 6e6..6e15): the congruence-preconditioned
    SDP still certifies bound ≥ brute force ≥ swapped ≥ rounded, with the bound from the
    dual matrix recomputed in numpy, and the result is scale-equivariant (λ ∝ scale)."""
    rng = np.random.default_rng(11)
    M0 = rank_one_information(rng, 12, 3) + 0.05 * np.eye(3)
    D = np.diag([1e3, 1.0, 1e-1])
    M = scale * np.einsum("ab,ibc,cd->iad", D, M0, D)
    r = place_sensors(M, 3)
    assert r.success, r.message
    assert r.relaxation.solver == "CLARABEL" and r.relaxation.duality_gap < 1e-6
    # the bound is rigorous up to eigvalsh round-off: relative 1e-9 on these conditions
    assert r.lambda_min_relaxed * (1 + 1e-9) >= r.lambda_min_bruteforce
    assert r.lambda_min_bruteforce >= r.lambda_min_swapped >= r.lambda_min_rounded
    ref = place_sensors(np.einsum("ab,ibc,cd->iad", D, M0, D), 3)
    assert r.lambda_min_bruteforce == pytest.approx(scale * ref.lambda_min_bruteforce, rel=1e-10)
    assert r.lambda_min_relaxed == pytest.approx(scale * ref.lambda_min_relaxed, rel=1e-6)


def _primary_solver_fails(monkeypatch):
    """CLARABEL's solve fails (reported as such); the fallbacks run for real."""
    import workbench.optimize.sensor_placement as sp

    real = sp._solve_once

    def primary_fails(M, k, B, T, s, solver):
        if solver == "CLARABEL":
            return None, sp.SolverAttempt(
                solver, status="solver_error", success=False, message="CLARABEL failed: forced"
            )
        return real(M, k, B, T, s, solver)

    monkeypatch.setattr(sp, "_solve_once", primary_fails)


def test_fallback_solver_is_used_and_reported(monkeypatch):
    """The primary solver failing hands over to SCS; both attempts are reported, and
    SCS (tightened to 1e-9) still certifies the bound."""
    _primary_solver_fails(monkeypatch)
    M = rank_one_information(np.random.default_rng(5), 10, 3)
    r = place_sensors(M, 3)
    assert r.success and r.relaxation.solver == "SCS"
    assert [(a.solver, a.success) for a in r.relaxation.attempts] == [
        ("CLARABEL", False),
        ("SCS", True),
    ]
    assert r.lambda_min_relaxed * (1 + 1e-9) >= r.lambda_min_bruteforce >= r.lambda_min_swapped


def test_all_solvers_failing_is_reported_as_failed(monkeypatch):
    import workbench.optimize.sensor_placement as sp

    monkeypatch.setattr(
        sp,
        "_solve_once",
        lambda M, k, B, T, s, solver: (
            None,
            sp.SolverAttempt(
                solver, status="infeasible_inaccurate", success=False, message=f"{solver}: forced"
            ),
        ),
    )
    M = rank_one_information(np.random.default_rng(5), 8, 3)
    r = place_sensors(M, 3)
    assert not r.success and not r.relaxation.success
    assert r.relaxation.status == "infeasible_inaccurate"
    assert np.isnan(r.lambda_min_relaxed) and np.all(np.isnan(r.relaxation.weights))
    assert "CLARABEL: forced" in r.message and "SCS: forced" in r.message
    # the combinatorial stages still run, and brute force is still exact
    assert r.lambda_min_bruteforce >= r.lambda_min_swapped >= r.lambda_min_rounded


def test_large_duality_gap_is_a_failure(monkeypatch):
    """A solve whose dual bound and primal λ_min disagree beyond gap_rtol is not used as
    converged: success=False and the gap is in the message."""
    M = rank_one_information(np.random.default_rng(8), 8, 3)
    r = e_optimal_relaxation(M, 3, gap_rtol=1e-15, fallback_solvers=())
    assert not r.success and "gap_rtol 1e-15" in r.message
    assert r.value >= r.certificate - 1e-12 * abs(r.value)


def test_bad_solver_names():
    M = rank_one_information(np.random.default_rng(0), 4, 2)
    with pytest.raises(
        ParameterError, match=r"fallback_solvers must be one of the installed cvxpy solvers"
    ):
        e_optimal_relaxation(M, 2, fallback_solvers=("NO_SUCH",))
    with pytest.raises(ParameterError, match=r"gap_rtol must be in \(0, 1\) \(got 0.0\)"):
        e_optimal_relaxation(M, 2, gap_rtol=0.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(3, 7), n=st.integers(1, 3), data=st.data())
def test_dual_bound_is_an_upper_bound_for_any_dual_matrix(seed, N, n, data):
    """For any Z ⪰ 0 (even a random one) the numpy dual bound is ≥ every k-subset's λ_min,
    and with the solver's Z it is tight to the relaxation (weak duality)."""
    from workbench.optimize.sensor_placement import dual_bound

    k = data.draw(st.integers(1, N))
    rng = np.random.default_rng(seed)
    M = rank_one_information(rng, N, n, rank=2)
    G = rng.normal(size=(n, n))
    best = brute_force(M, k)[1]
    assert dual_bound(M, k, np.zeros((n, n)), G @ G.T) >= best - 1e-12 * max(1.0, abs(best))
    r = e_optimal_relaxation(M, k)
    assert r.success and r.value >= best - 1e-9 * max(1.0, abs(best))
    assert r.value >= r.certificate - 1e-12 * max(1.0, abs(r.value))


def test_preconditioning_does_not_change_the_relaxation():
    """On well-scaled data the congruence-preconditioned SDP equals the plain LMI
    ``Σ w_i M_i − t I ⪰ 0`` solved directly in cvxpy (independent formulation)."""
    import cvxpy as cp

    rng = np.random.default_rng(21)
    M = rank_one_information(rng, 9, 3)
    w, t = cp.Variable(9), cp.Variable()
    A = sum(w[i] * M[i] for i in range(9))
    cp.Problem(
        cp.Maximize(t), [0.5 * (A + A.T) - t * np.eye(3) >> 0, w >= 0, w <= 1, cp.sum(w) == 4]
    ).solve(solver="CLARABEL")
    r = e_optimal_relaxation(M, 4)
    assert r.success and r.value == pytest.approx(float(t.value), rel=1e-6)


def test_to_dict_keeps_every_json_key_strict_json(monkeypatch):
    """The results-base ``to_dict`` carries the same keys as the hand-written one it
    replaced, with the relaxation's entries flattened and strict-JSON values."""
    import json

    _primary_solver_fails(monkeypatch)
    r = place_sensors(
        rank_one_information(np.random.default_rng(5), 10, 3), 3, brute_force_limit=10
    )  # C(10, 3) = 120 > 10: no enumeration
    d = r.to_dict()
    assert set(d) == {
        "k",
        "n_candidates",
        "lambda_min_relaxed",
        "relaxed_weights",
        "sdp_status",
        "sdp_solver",
        "sdp_duality_gap",
        "sdp_attempts",
        "lambda_min_rounded",
        "rounded",
        "lambda_min_swapped",
        "swapped",
        "n_swaps",
        "lambda_min_bruteforce",
        "bruteforce",
        "n_subsets",
        "chosen_sensors",
        "gap_to_bound",
        "gap_to_bruteforce",
        "success",
        "status",
        "message",
    }
    json.dumps(d, allow_nan=False)
    assert d["k"] == 3 and d["n_candidates"] == 10 and d["n_subsets"] == 0
    assert d["bruteforce"] is None and d["lambda_min_bruteforce"] == "nan"
    assert d["gap_to_bruteforce"] == "nan"
    assert d["chosen_sensors"] == list(r.swapped) == d["swapped"]
    assert d["rounded"] == list(r.rounded) and d["lambda_min_swapped"] == r.lambda_min_swapped
    assert d["relaxed_weights"] == r.relaxation.weights.tolist()
    assert d["lambda_min_relaxed"] == r.relaxation.value
    assert d["sdp_solver"] == "SCS" and d["sdp_status"] == r.relaxation.status
    assert d["sdp_duality_gap"] == r.relaxation.duality_gap
    assert d["sdp_attempts"] == [
        {
            "success": False,
            "status": "solver_error",
            "message": "CLARABEL failed: forced",
            "solver": "CLARABEL",
        },
        {
            "success": True,
            "status": r.relaxation.attempts[1].status,
            "message": r.relaxation.attempts[1].message,
            "solver": "SCS",
        },
    ]
    assert d["gap_to_bound"] == pytest.approx(
        (r.relaxation.value - r.lambda_min_swapped) / abs(r.relaxation.value)
    )
    assert d["success"] is True and d["status"] == "certified"
