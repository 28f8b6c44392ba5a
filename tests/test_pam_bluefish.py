"""Bluefish time to capture (§3.3): Eq. 3.4 vs simulation, quadrature vs MC, IPOPT optima."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from problems.bluefish_pursuit import BluefishParams
from workbench.pam.bluefish import (
    capture_statistics,
    intercept_angle,
    monte_carlo_capture,
    simulate_dpp_capture,
    tc_median,
    time_to_capture,
)
from workbench.pam.pursuit_angle import (
    optimal_mean_pursuit_angle,
    optimal_pursuit_angle_deterministic,
    truncated_expectation_function,
)
from workbench.params import ParameterError, from_mapping

MODEL = BluefishParams().model()


@settings(max_examples=12, derandomize=True, deadline=None)
@given(
    v_p=st.floats(0.5, 2.0),
    ratio=st.floats(0.0, 0.9),
    delta=st.floats(-1.3, 1.3),
    theta0=st.floats(-math.pi, math.pi),
)
def test_eq_3_4_matches_planar_simulation(v_p, ratio, delta, theta0):
    v_t = ratio * v_p
    t_sim = simulate_dpp_capture(1.0, theta0, v_p, v_t, delta, t_end=200.0)
    assert t_sim == pytest.approx(time_to_capture(1.0, theta0, v_p, v_t, delta), rel=1e-7)


def test_no_capture_when_prey_faster_although_formula_is_positive():
    # v_p < v_t: Eq. 3.4 can be positive (numerator and denominator negative)
    raw = 1.0 * (0.9 + 1.3 * math.cos(2.5 + 0.3)) / ((0.9**2 - 1.3**2) * math.cos(0.3))
    assert raw > 0
    assert math.isinf(time_to_capture(1.0, 2.5, 0.9, 1.3, 0.3))
    assert math.isinf(simulate_dpp_capture(1.0, 2.5, 0.9, 1.3, 0.3, t_end=50.0))
    assert math.isinf(time_to_capture(1.0, 0.5, 1.3, 0.9, 2.0))  # cos δ < 0


def test_capture_probability_closed_form():
    st_ = capture_statistics(MODEL, 10.0)
    assert st_.p_speed == pytest.approx(stats.norm.cdf(0.6851 / math.sqrt(0.9856)), rel=1e-12)
    assert st_.p_speed == pytest.approx(0.755, abs=5e-4)
    assert st_.p_capture <= st_.p_speed


def test_quadrature_agrees_with_monte_carlo():
    st_ = capture_statistics(MODEL, 10.0)
    mc = monte_carlo_capture(MODEL, 10.0, 1_000_000, np.random.default_rng(5))
    assert abs(mc.expected - st_.expected) < 4 * mc.expected_se
    assert abs(mc.p_within - st_.p_within) < 4 * mc.p_within_se
    assert abs(mc.p_capture - st_.p_capture) < 4 * mc.p_capture_se
    assert mc.median == pytest.approx(tc_median(MODEL), rel=5e-3)
    assert mc.median_given_capture == pytest.approx(tc_median(MODEL, given_capture=True), rel=5e-3)


def test_quadrature_converged_to_1e_6():
    from workbench.pam.bluefish import CaptureQuadrature

    q = CaptureQuadrature()
    a, b = capture_statistics(MODEL, 10.0, q), capture_statistics(MODEL, 10.0, q.refined(4))
    assert a.expected == pytest.approx(b.expected, rel=1e-6)
    assert a.p_within == pytest.approx(b.p_within, rel=1e-6)


def test_truncated_expectation_grows_with_horizon():
    # the untruncated conditional mean diverges (log) through v_p -> v_t
    e = [capture_statistics(MODEL, t).expected for t in (10.0, 100.0, 1000.0, 10000.0)]
    assert all(np.diff(e) > 0) and e[-1] > e[0] + 0.1


def test_casadi_quadrature_matches_numpy_and_its_gradient_finite_differences():
    F = truncated_expectation_function(MODEL, 10.0)
    assert float(F(0.072)[0]) == pytest.approx(capture_statistics(MODEL, 10.0).expected, rel=1e-12)
    mu = ca.MX.sym("mu")
    g = ca.Function("g", [mu], [ca.gradient(F(mu)[0], mu)])
    h = 1e-5
    for m in (0.072, 0.4):
        fd = (
            capture_statistics(MODEL.with_mu_delta(m + h), 10.0).expected
            - capture_statistics(MODEL.with_mu_delta(m - h), 10.0).expected
        ) / (2 * h)
        assert float(g(m)) == pytest.approx(fd, rel=1e-6)


def test_deterministic_optimum_is_the_intercept_angle():
    vbar = MODEL.speeds.mean()
    r = optimal_pursuit_angle_deterministic(1.0, math.pi / 2, *vbar)
    assert r.success and r.status == "Solve_Succeeded" and abs(r.grad) < 1e-8
    assert r.x == pytest.approx(intercept_angle(vbar[0], vbar[1], math.pi / 2), abs=1e-8)


def test_probabilistic_optimum_is_a_stationary_minimum():
    r = optimal_mean_pursuit_angle(MODEL, 10.0)
    assert r.success and abs(r.grad) < 1e-8
    f = lambda m: capture_statistics(MODEL.with_mu_delta(m), 10.0).expected  # noqa: E731
    assert f(r.x) < f(r.x - 0.05) and f(r.x) < f(r.x + 0.05)
    assert f(r.x) < f(0.072)  # the bluefish's 4.13 deg is not time-optimal


@pytest.mark.parametrize(
    "d,match",
    [
        ({"kappa_delta": -1.0}, r"kappa_delta must be >= 0.*-1\.0"),
        ({"Sigma_v": [[0.28, 0.6], [0.6, 0.9]]}, r"Sigma_v"),
        ({"Sigma_v": [[0.28, 0.1], [0.2, 0.9]]}, r"Sigma_v must be symmetric"),
        ({"r0": 0.0}, r"r0 must be > 0"),
        ({"t_max": -5.0}, r"t_max must be > 0"),
        ({"mu_v": [0.1]}, r"mu_v"),
        ({"n_monte_carlo": 1.5}, r"n_monte_carlo"),
    ],
)
def test_bad_parameters_are_rejected(d, match):
    with pytest.raises(ParameterError, match=match):
        from_mapping(BluefishParams, d)


bluefish_strategy = st.fixed_dictionaries(
    {
        "mu_delta": st.floats(-1.2, 1.2),
        "kappa_delta": st.floats(0.0, 500.0),
        "m1": st.floats(-0.5, 0.8),
        "m2": st.floats(-1.0, 0.5),
        "s1": st.floats(0.02, 1.0),
        "s2": st.floats(0.02, 1.0),
        "corr": st.floats(-0.95, 0.95),
        "r0": st.floats(0.2, 3.0),
        "theta0": st.floats(-math.pi, math.pi),
        "t_max": st.floats(2.0, 50.0),
    }
)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(bluefish_strategy)
def test_quadrature_matches_monte_carlo_for_random_parameters(d):
    c = d["corr"] * math.sqrt(d["s1"] * d["s2"])
    p = from_mapping(
        BluefishParams,
        {
            "mu_delta": d["mu_delta"],
            "kappa_delta": d["kappa_delta"],
            "mu_v": [d["m1"], d["m2"]],
            "Sigma_v": [[d["s1"], c], [c, d["s2"]]],
            "r0": d["r0"],
            "theta0": d["theta0"],
            "t_max": d["t_max"],
        },
    )
    m = p.model()
    st_ = capture_statistics(m, p.t_max)
    mc = monte_carlo_capture(m, p.t_max, 300_000, np.random.default_rng(6))
    assert abs(mc.p_capture - st_.p_capture) <= 4 * mc.p_capture_se + 1e-12
    assert abs(mc.p_within - st_.p_within) <= 4 * mc.p_within_se + 1e-12
    if mc.p_within * mc.n > 1000:
        assert abs(mc.expected - st_.expected) <= 4 * mc.expected_se
