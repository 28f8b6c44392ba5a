"""Parameter parsing and validation (workbench.params)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from workbench.params import (
    ParameterError,
    check_choice,
    check_finite,
    check_increasing,
    check_int,
    check_nonnegative,
    check_positive,
    check_probability,
    check_range,
    check_spd,
    check_vector,
    from_mapping,
    replace,
    to_dict,
)


@dataclass(frozen=True)
class Truth:
    phi0: float = 0.0  #: initial phase (rad)
    gamma: float = 0.06  #: vortex strength (m^2/s)

    def __post_init__(self):
        check_positive("gamma", self.gamma, what="the vortex strength")


@dataclass(frozen=True)
class Demo:
    sigma: float = 0.5
    n: int = 10
    flag: bool = False
    method: Literal["grid", "ukf"] = "grid"
    values: tuple[float, ...] = (1.0, 2.0)
    Sigma: tuple[tuple[float, ...], ...] = ((1.0, 0.0), (0.0, 1.0))
    truth: Truth = field(default_factory=Truth)
    horizon: float | None = None

    def __post_init__(self):
        check_positive("sigma", self.sigma, what="a standard deviation")
        check_int("n", self.n, minimum=1)
        check_spd("Sigma", self.Sigma)


def test_defaults_and_overrides():
    d = from_mapping(Demo, {"sigma": 2, "values": [3, 4.5], "truth": {"phi0": 1.0}})
    assert d.sigma == 2.0 and isinstance(d.sigma, float)
    assert d.values == (3.0, 4.5)
    assert d.truth == Truth(phi0=1.0)
    assert d.horizon is None
    assert from_mapping(Demo, {"horizon": 5}).horizon == 5.0


def test_unknown_key_lists_valid_keys():
    with pytest.raises(
        ParameterError,
        match=r"unknown parameter 'sgma'; valid keys are: "
        r"Sigma, flag, horizon, method, n, sigma, truth, values",
    ):
        from_mapping(Demo, {"sgma": 1.0})


def test_nested_unknown_key_is_dotted():
    with pytest.raises(ParameterError, match=r"unknown parameter 'truth.phi'") as exc:
        from_mapping(Demo, {"truth": {"phi": 1.0}})
    assert exc.value.key == "truth.phi"


def test_nested_range_error_is_dotted():
    with pytest.raises(ParameterError, match=r"truth\.gamma must be > 0 and finite \(got -1.0\)"):
        from_mapping(Demo, {"truth": {"gamma": -1.0}})


@pytest.mark.parametrize(
    "key,value,pattern",
    [
        ("sigma", "big", r"sigma must be a number \(got 'big'\)"),
        ("sigma", True, r"sigma must be a number \(got True\)"),
        (
            "sigma",
            -1.0,
            r"sigma must be > 0 and finite \(got -1.0\); sigma is a standard deviation",
        ),
        ("sigma", math.inf, r"sigma must be > 0 and finite \(got inf\)"),
        ("n", 2.5, r"n must be an integer \(got 2.5\)"),
        ("n", 0, r"n must be >= 1 \(got 0\)"),
        ("flag", 1, r"flag must be true or false"),
        ("method", "pf", r"method must be one of 'grid', 'ukf' \(got 'pf'\)"),
        ("values", 3.0, r"values must be a list, each entry a number \(got 3.0\)"),
        ("Sigma", [[1.0, 2.0], [2.0, 1.0]], r"Sigma must be positive definite"),
        ("Sigma", [[1.0, 0.5], [0.0, 1.0]], r"Sigma must be symmetric"),
    ],
)
def test_bad_values_name_the_key(key, value, pattern):
    with pytest.raises(ParameterError, match=pattern) as exc:
        from_mapping(Demo, {key: value})
    assert exc.value.key == key


def test_nan_rejected():
    with pytest.raises(ParameterError, match="sigma must be a number, not NaN"):
        from_mapping(Demo, {"sigma": float("nan")})


def test_round_trip_and_replace():
    d = from_mapping(Demo, {"values": [1, 2, 3], "truth": {"phi0": 0.5}})
    assert from_mapping(Demo, to_dict(d)) == d
    assert replace(d, sigma=3.0).sigma == 3.0
    with pytest.raises(ParameterError):
        replace(d, sigma=-3.0)


def test_check_helpers_messages():
    with pytest.raises(ParameterError, match=r"p must be in \[0, 1\] and finite \(got 1.5\)"):
        check_probability("p", 1.5)
    with pytest.raises(ParameterError, match=r"x must be in \(0, 1\] and finite"):
        check_range("x", 0.0, 0.0, 1.0, lo_inclusive=False)
    with pytest.raises(ParameterError, match=r"kind must be one of 'a', 'b'"):
        check_choice("kind", "c", ["a", "b"])


@given(st.floats(min_value=1e-300, max_value=1e300))
def test_positive_accepts_all_positive_floats(x):
    check_positive("x", x)


@given(st.floats(max_value=0.0) | st.just(math.nan) | st.just(math.inf))
def test_positive_rejects_the_rest(x):
    with pytest.raises(ParameterError):
        check_positive("x", x)


@given(st.lists(st.floats(-10, 10), min_size=2, max_size=2))
def test_spd_matches_eigenvalues(diag):
    a = np.diag(diag)
    if min(diag) > 0:
        check_spd("A", a)
    else:
        with pytest.raises(ParameterError, match="positive definite"):
            check_spd("A", a)


def test_every_check_returns_the_checked_value():
    """One validation layer: constructors write ``self.x = check_*(...)``."""
    assert check_positive("x", 2) == 2.0 and isinstance(check_positive("x", 2), float)
    assert check_nonnegative("x", np.float32(0.0)) == 0.0
    assert check_range("x", 3, 0, 5) == 3.0
    assert check_probability("p", 1) == 1.0
    n = check_int("n", np.int64(7), minimum=1)
    assert n == 7 and type(n) is int
    assert check_choice("m", "ukf", ("grid", "ukf")) == "ukf"
    assert check_finite("x", 1) == 1.0 and isinstance(check_finite("x", 1), float)
    np.testing.assert_array_equal(check_finite("x", [1, 2]), [1.0, 2.0])
    np.testing.assert_array_equal(check_increasing("t", (0, 1, 3)), [0.0, 1.0, 3.0])
    np.testing.assert_array_equal(check_vector("v", [[1], [2]], size=2), [1.0, 2.0])
    a = np.array([[2.0, 1.0 + 1e-15], [1.0, 2.0]])
    s = check_spd("A", a)
    assert np.array_equal(s, s.T) and abs(s[0, 1] - 1.0) < 1e-14
    np.testing.assert_array_equal(check_spd("R", 0.5, diagonal=True), [[0.5]])
    np.testing.assert_array_equal(
        check_spd("R", [1.0, 2.0], diagonal=True, size=2), np.diag([1.0, 2.0])
    )


@pytest.mark.parametrize(
    "call,pattern",
    [
        (lambda: check_spd("R", [1.0, 2.0], diagonal=True, size=3), r"R must be 3x3 \(got 2x2\)"),
        (lambda: check_spd("R", [1.0, 2.0]), r"R must be a non-empty square matrix"),
        (
            lambda: check_vector("v", [1.0, 2.0], size=3),
            r"v must be a vector of length 3 \(got length 2\)",
        ),
        (lambda: check_vector("v", np.ones((2, 2))), r"v must be a vector \(got shape \(2, 2\)\)"),
        (lambda: check_vector("v", [1.0, math.nan]), r"v must be finite \(got \[1.0, nan\]\)"),
        (
            lambda: check_vector("v", [1.0, -1.0], positive=True, what="a weight vector"),
            r"v must have every entry > 0 \(got \[1.0, -1.0\]\); v is a weight vector",
        ),
        (lambda: check_range("x", math.nan), r"x must be a real number and finite"),
    ],
)
def test_check_shape_messages(call, pattern):
    with pytest.raises(ParameterError, match=pattern):
        call()
