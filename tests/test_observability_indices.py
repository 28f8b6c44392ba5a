"""Unobservability index ν, condition number, weakest direction; singular cases."""

import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import ortho_group

from workbench.observability import observability_indices, unobservability_index
from workbench.params import ParameterError


def test_diagonal_values():
    r = observability_indices(np.diag([4.0, 0.5, 2.0]))
    assert r.nu == pytest.approx(2.0, rel=1e-15)
    assert r.condition_number == pytest.approx(8.0, rel=1e-15)
    assert np.allclose(r.weakest_direction, [0, 1, 0])
    assert r.status == "observable" and r.observable and r.success and r.rank == 3
    assert r.unobservable_directions.shape == (3, 0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 6))
def test_spd_invariants(seed, n):
    """ν = 1/λ_min, W v = λ_min v, rotation invariance of ν and cond."""
    rng = np.random.default_rng(seed)
    lam = np.sort(rng.uniform(0.1, 10.0, size=n))
    Q = ortho_group.rvs(n, random_state=rng)
    W = Q @ np.diag(lam) @ Q.T
    r = observability_indices(W)
    assert r.nu == pytest.approx(1 / lam[0], rel=1e-10)
    assert r.condition_number == pytest.approx(lam[-1] / lam[0], rel=1e-10)
    v = r.weakest_direction
    assert np.linalg.norm(W @ v - lam[0] * v) < 1e-10 * lam[-1]
    assert abs(abs(v @ Q[:, 0]) - 1) < 1e-9
    assert np.max(np.abs(v)) == pytest.approx(v[np.argmax(np.abs(v))])  # sign convention


def test_singular_gramian_reports_inf_and_null_space():
    v = np.array([1.0, 2.0, 2.0]) / 3.0
    W = 5.0 * np.outer(v, v)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division warnings
        r = observability_indices(W)
    assert r.nu == np.inf and r.condition_number == np.inf
    assert r.status == "singular" and not r.observable and r.rank == 1
    N = r.unobservable_directions
    assert N.shape == (3, 2)
    assert np.allclose(N.T @ N, np.eye(2), atol=1e-12)
    assert np.allclose(W @ N, 0, atol=1e-12)
    assert abs(r.weakest_direction @ v) < 1e-12
    assert "unobservable direction" in r.message


def test_zero_gramian():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = observability_indices(np.zeros((3, 3)))
    assert r.status == "zero" and r.nu == np.inf and r.condition_number == np.inf
    assert r.rank == 0 and r.unobservable_directions.shape == (3, 3)
    assert unobservability_index(np.zeros((2, 2))) == np.inf
    d = r.to_dict()
    assert d["nu"] == "inf" and d["condition_number"] == "inf" and d["status"] == "zero"
    json.dumps(d, allow_nan=False)  # strict JSON: inf encoded


def test_to_dict_keys_and_directions_as_rows():
    """The JSON keeps every key of the hand-written ``to_dict`` it replaced; the
    unobservable basis is a list of direction vectors (rows), not the matrix columns."""
    v = np.array([1.0, 2.0, 2.0]) / 3.0
    r = observability_indices(5.0 * np.outer(v, v))
    d = r.to_dict()
    assert set(d) == {
        "singular_values",
        "nu",
        "condition_number",
        "weakest_direction",
        "unobservable_directions",
        "rank",
        "status",
        "message",
        "success",
    }
    assert len(d["unobservable_directions"]) == 2
    for row in d["unobservable_directions"]:  # each row: a unit null vector
        assert len(row) == 3 and abs(np.linalg.norm(row) - 1) < 1e-12
        assert abs(np.dot(row, v)) < 1e-12
    assert d["singular_values"] == pytest.approx([5.0, 0.0, 0.0], abs=1e-12)
    assert d["weakest_direction"] == r.weakest_direction.tolist() and d["rank"] == 1
    obs = observability_indices(np.diag([4.0, 0.5, 2.0])).to_dict()
    assert obs["unobservable_directions"] == [] and obs["nu"] == pytest.approx(2.0)
    json.dumps(d, allow_nan=False)


def test_non_finite_gramian_is_flagged_not_ranked():
    W = np.eye(2)
    W[0, 1] = np.nan
    r = observability_indices(W)
    assert r.status == "non-finite" and not r.success and np.isnan(r.nu)


def test_rank_tolerance():
    W = np.diag([1.0, 1e-14])
    assert observability_indices(W).nu == np.inf  # below default 1e-12
    assert observability_indices(W, rank_rtol=0.0).nu == pytest.approx(1e14)


def test_bad_input():
    with pytest.raises(
        ParameterError, match=r"W must be a non-empty square matrix \(got shape \(2, 3\)\)"
    ):
        observability_indices(np.zeros((2, 3)))
    with pytest.raises(ParameterError, match=r"rank_rtol must be in \[0, 1\) \(got 2"):
        observability_indices(np.eye(2), rank_rtol=2)
