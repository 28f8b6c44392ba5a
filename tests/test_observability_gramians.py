"""Empirical and exact gramians against analytic LTI gramians, and ε → 0 convergence.

Cross-method agreement (Van Loan expm vs Lyapunov vs exact sensitivities vs
empirical central differences) on LTI systems, the O(ε²) convergence of the
empirical gramian to the exact one on a nonlinear system, and invariants of
the scaling and sampling rules.
"""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.observability import (
    EPS_RANGE,
    GramianEvaluator,
    empirical_gramian,
    exact_gramian,
    gauss_legendre_rule,
    lti_gramian_lyapunov,
    lti_gramian_van_loan,
    sampled_rule,
)
from workbench.params import ParameterError


def lti_functions(A, C, B=None, D=None):
    n = A.shape[0]
    x = ca.SX.sym("x", n)
    if B is None:
        f = ca.Function("f", [x], [ca.DM(A) @ x], ["x"], ["xdot"])
        h = ca.Function("h", [x], [ca.DM(C) @ x], ["x"], ["y"])
    else:
        u = ca.SX.sym("u", B.shape[1])
        f = ca.Function("f", [x, u], [ca.DM(A) @ x + ca.DM(B) @ u], ["x", "u"], ["xdot"])
        h = ca.Function("h", [x, u], [ca.DM(C) @ x + ca.DM(D) @ u], ["x", "u"], ["y"])
    return f, h


def random_stable_lti(rng, n=3, p=2):
    M = rng.normal(size=(n, n))
    A = M - (np.max(np.linalg.eigvals(M).real) + 0.5) * np.eye(n)
    C = rng.normal(size=(p, n))
    return A, C


def rel_err(W, W_ref):
    return np.linalg.norm(W - W_ref) / np.linalg.norm(W_ref)


@pytest.fixture(scope="module")
def lti():
    rng = np.random.default_rng(20190601)
    A, C = random_stable_lti(rng)
    return A, C, 2.0


def test_references_agree(lti):
    """Van Loan's expm and the Lyapunov closed form: two independent references."""
    A, C, tau = lti
    assert (
        rel_err(lti_gramian_van_loan(A, C, tau), lti_gramian_lyapunov(A, C, tau)) < 1e-10
    )  # both ~cond·1e-16


def test_exact_gramian_matches_analytic_lti(lti):
    """Exact sensitivities + Gauss–Legendre: the issue's 1e-8 relative target."""
    A, C, tau = lti
    f, h = lti_functions(A, C)
    W = exact_gramian(f, h, np.zeros(3), tau)
    assert rel_err(W, lti_gramian_van_loan(A, C, tau)) < 1e-8
    assert np.allclose(W, W.T, rtol=0, atol=0)


@pytest.mark.parametrize("eps", [1e-3, 0.1, 1.0])
def test_empirical_gramian_matches_analytic_lti(lti, eps):
    """Central differences are exact for a linear system for every ε; what is
    left is integrator error amplified by 1/ε (tolerance 1e-10)."""
    A, C, tau = lti
    f, h = lti_functions(A, C)
    W = empirical_gramian(f, h, np.array([0.3, -1.0, 2.0]), tau, eps=eps)
    assert rel_err(W, lti_gramian_van_loan(A, C, tau)) < 1e-9 / eps + 1e-9


def test_inputs_do_not_change_lti_gramian(lti):
    """With ẋ = Ax + Bu, y = Cx + Du the gramian does not depend on u(t)."""
    A, C, tau = lti
    rng = np.random.default_rng(5)
    B, D = rng.normal(size=(3, 1)), rng.normal(size=(2, 1))
    f, h = lti_functions(A, C, B, D)
    u = rng.normal(size=(10, 1))
    ref = lti_gramian_van_loan(A, C, tau)
    W_exact = exact_gramian(f, h, np.ones(3), tau, u=u, n_intervals=10)
    W_emp = empirical_gramian(f, h, np.ones(3), tau, u=u, n_intervals=10, eps=0.01)
    assert rel_err(W_exact, ref) < 1e-8
    assert rel_err(W_emp, ref) < 1e-7


@pytest.mark.parametrize("integrator,tol", [("cvodes", 1e-8), ("erk", 1e-5), ("rk", 1e-5)])
def test_integrator_plugins_agree(lti, integrator, tol):
    """erk returns the nodes from its order-4 dense output, rk from 40 fixed
    collocation steps: both ~1e-6, hence their looser tolerance."""
    A, C, tau = lti
    f, h = lti_functions(A, C)
    ev = GramianEvaluator(f, h, gauss_legendre_rule(tau, 4), integrator=integrator, rk_steps=40)
    assert rel_err(ev.exact(np.zeros(3)), lti_gramian_van_loan(A, C, tau)) < tol


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 4),
    p=st.integers(1, 3),
    tau=st.floats(0.2, 3.0),
)
def test_exact_gramian_property_lti(seed, n, p, tau):
    """Any (not necessarily stable) LTI system: exact gramian = Van Loan."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    C = rng.normal(size=(p, n))
    f, h = lti_functions(A, C)
    W = exact_gramian(f, h, rng.normal(size=n), tau)
    assert rel_err(W, lti_gramian_van_loan(A, C, tau)) < 1e-7


# ---------------------------------------------------------------- nonlinear
def pendulum():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.vertcat(x[1], -ca.sin(x[0]) - 0.1 * x[1])], ["x"], ["xdot"])
    h = ca.Function("h", [x], [ca.vertcat(x[0] + 0.5 * x[0] ** 2, ca.cos(x[1]))], ["x"], ["y"])
    return f, h


def test_empirical_converges_to_exact_at_rate_two():
    """‖W_emp(ε) − W_exact‖ = O(ε²): measured slope on ε = 0.2 … 0.025."""
    f, h = pendulum()
    ev = GramianEvaluator(f, h, gauss_legendre_rule(3.0, 2))
    x0 = np.array([0.4, 0.2])
    W = ev.exact(x0)
    eps = np.array([0.2, 0.1, 0.05, 0.025])
    err = np.array([np.linalg.norm(ev.empirical(x0, eps=e) - W) / np.linalg.norm(W) for e in eps])
    slope = np.polyfit(np.log(eps), np.log(err), 1)[0]
    assert 1.9 < slope < 2.1, (err, slope)
    assert np.all(err[1:] / err[:-1] < 0.3)  # each halving gains ~4x
    assert err[-1] < 1e-3


def test_exact_sensitivities_match_finite_differences():
    """∂y(t_k)/∂x0 from forward sensitivities vs central differences of outputs."""
    f, h = pendulum()
    ev = GramianEvaluator(f, h, gauss_legendre_rule(2.0, 1, order=4, panels=2))
    x0 = np.array([0.4, 0.2])
    J = ev.output_sensitivities(x0)
    d = 1e-5
    fd = np.stack(
        [(ev.outputs(x0 + d * e) - ev.outputs(x0 - d * e)) / (2 * d) for e in np.eye(2)], axis=-1
    )
    assert np.max(np.abs(J - fd)) < 1e-6


def test_scaling_rules(lti):
    """State scales D: W̃ = D W D; output scales S: outputs divided by S."""
    A, C, tau = lti
    f, h = lti_functions(A, C)
    ev = GramianEvaluator(f, h, gauss_legendre_rule(tau, 2))
    D = np.array([1.0, 0.1, 0.05])
    S = np.array([2.0, 7.0])
    W = ev.exact(np.zeros(3))
    assert np.allclose(
        ev.exact(np.zeros(3), state_scale=D), np.diag(D) @ W @ np.diag(D), rtol=1e-12, atol=0
    )
    W_S = lti_gramian_van_loan(A, np.diag(1 / S) @ C, tau)
    assert rel_err(ev.exact(np.zeros(3), output_scale=S), W_S) < 1e-8
    W_emp = ev.empirical(np.zeros(3), eps=0.01, state_scale=D)
    assert rel_err(W_emp, np.diag(D) @ W @ np.diag(D)) < 1e-7


def test_per_output_gramians_sum(lti):
    A, C, tau = lti
    f, h = lti_functions(A, C)
    ev = GramianEvaluator(f, h, gauss_legendre_rule(tau, 2))
    Wi = ev.exact_per_output(np.zeros(3))
    assert Wi.shape == (2, 3, 3)
    for i in range(2):
        assert rel_err(Wi[i], lti_gramian_van_loan(A, C[i : i + 1], tau)) < 1e-8
    assert np.allclose(Wi.sum(0), ev.exact(np.zeros(3)), rtol=1e-13)


def test_sampled_gramian_is_first_order_riemann_sum(lti):
    """(1/f_s)Σ_k at t_k = k/f_s tends to ∫ at rate 1/f_s (left Riemann sum)."""
    A, C, tau = lti
    f, h = lti_functions(A, C)
    ref = lti_gramian_van_loan(A, C, tau)
    e = [
        rel_err(exact_gramian(f, h, np.zeros(3), tau, sample_rate=fs), ref) for fs in (50, 100, 200)
    ]
    assert 1.8 < e[0] / e[1] < 2.2 and 1.8 < e[1] / e[2] < 2.2
    # the sampled sum itself is exact: compare with the explicit matrix-exponential sum
    from scipy.linalg import expm

    fs = 20.0
    Ws = sum(expm(A.T * k / fs) @ C.T @ C @ expm(A * k / fs) for k in range(int(tau * fs))) / fs
    assert rel_err(exact_gramian(f, h, np.zeros(3), tau, sample_rate=fs), Ws) < 1e-8


def test_unobservable_state_gives_zero_rows():
    """ẋ = 0, y = x₁: the gramian is diag(τ, 0), exactly."""
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.vertcat(0, 0)], ["x"], ["xdot"])
    h = ca.Function("h", [x], [x[0]], ["x"], ["y"])
    W = exact_gramian(f, h, [1.0, 2.0], 1.5)
    assert np.allclose(W, [[1.5, 0.0], [0.0, 0.0]], atol=1e-12)
    assert W[1, 1] == 0.0


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("eps", [0.0, -1e-3, 2.0, 1e-12, float("nan")])
def test_eps_outside_range_rejected(lti, eps):
    A, C, tau = lti
    f, h = lti_functions(A, C)
    with pytest.raises(ParameterError, match=r"eps must be in \[1e-08, 1\] and finite \(got"):
        empirical_gramian(f, h, np.zeros(3), tau, eps=eps)
    assert EPS_RANGE == (1e-8, 1.0)


def test_bad_arguments_rejected(lti):
    A, C, tau = lti
    f, h = lti_functions(A, C)
    with pytest.raises(ParameterError, match=r"tau must be a horizon in \(0, 10000\] s \(got -1"):
        exact_gramian(f, h, np.zeros(3), -1.0)
    with pytest.raises(ParameterError, match=r"x0 must be a vector of length 3 \(got length 2\)"):
        exact_gramian(f, h, np.zeros(2), tau)
    with pytest.raises(ParameterError, match="dynamics must be a casadi.Function"):
        exact_gramian(lambda x: x, h, np.zeros(3), tau)
    with pytest.raises(ParameterError, match=r"u must be None: the dynamics take no input"):
        exact_gramian(f, h, np.zeros(3), tau, u=[1.0])
    with pytest.raises(ParameterError, match=r"tau \* sample_rate must be a positive integer"):
        exact_gramian(f, h, np.zeros(3), 1.01, sample_rate=20)
    with pytest.raises(ParameterError, match=r"state_scale must have every entry > 0"):
        exact_gramian(f, h, np.zeros(3), tau, state_scale=[1, 0, 1])
    with pytest.raises(ParameterError, match=r"integrator must be one of"):
        exact_gramian(f, h, np.zeros(3), tau, integrator="euler")
    rng = np.random.default_rng(1)
    fu, hu = lti_functions(A, C, rng.normal(size=(3, 1)), rng.normal(size=(2, 1)))
    with pytest.raises(ParameterError, match=r"u is required"):
        exact_gramian(fu, hu, np.zeros(3), tau)
    with pytest.raises(ParameterError, match=r"u must have shape \(1,\) or \(4, 1\)"):
        exact_gramian(fu, hu, np.zeros(3), tau, n_intervals=4, u=np.zeros((3, 1)))
    with pytest.raises(ParameterError, match=r"n_intervals must divide the number of samples 40"):
        sampled_rule(2.0, 20.0, 3)


def test_input_to_output_only(lti):
    """Autonomous dynamics with an output h(x, u): u enters the output only; for
    y = Cx + Du the gramian is still the LTI one."""
    A, C, tau = lti
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x], [ca.DM(A) @ x], ["x"], ["xdot"])
    h = ca.Function("h", [x, u], [ca.DM(C) @ x + ca.vertcat(u, u**2)], ["x", "u"], ["y"])
    W = exact_gramian(f, h, np.zeros(3), tau, u=np.linspace(0, 1, 4)[:, None], n_intervals=4)
    assert rel_err(W, lti_gramian_van_loan(A, C, tau)) < 1e-8


def test_hold_intervals_inferred_from_u(lti):
    A, C, tau = lti
    rng = np.random.default_rng(8)
    f, h = lti_functions(A, C, rng.normal(size=(3, 1)), rng.normal(size=(2, 1)))
    u = rng.normal(size=(6, 1))
    W = empirical_gramian(f, h, np.zeros(3), tau, u=u, eps=0.01)
    assert rel_err(W, lti_gramian_van_loan(A, C, tau)) < 1e-7
