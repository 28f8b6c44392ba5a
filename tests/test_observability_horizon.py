"""HorizonGramian: gramian along a parametrised path, exact gradient, batches.

Independent references written here: Van Loan's gramian of LTI systems, and a
unicycle with range-bearing output to a beacon (textbook mobile-robot model)
whose gramian is integrated by scipy's quad_vec from the closed-form state
transition and a hand-written measurement Jacobian.  Gradients are checked
against central differences; batches against one-at-a-time calls; the foil's
short-horizon gramian against the CVODES evaluator.
"""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import quad_vec

from workbench.models.foil import TRACKABLE_DAMPING, FoilDynamicsParams
from workbench.observability import (
    OBJECTIVES,
    GramianEvaluator,
    HorizonGramian,
    foil_horizon_gramian,
    gauss_legendre_rule,
    lti_gramian_van_loan,
    objective_and_gradient,
)
from workbench.observability.foil_horizon import ESTIMATED, plant_output, plant_state_scale
from workbench.observability.foil_setup import FoilObservabilitySetup
from workbench.optimize.fourier_path import FourierPath, FourierReference, sinusoid_coefficients
from workbench.params import ParameterError

SETUP = FoilObservabilitySetup()
DYN = FoilDynamicsParams(b=TRACKABLE_DAMPING)
BEACON = (2.0, 1.0)


def rel_err(W, W_ref):
    return np.linalg.norm(W - W_ref) / np.linalg.norm(W_ref)


def assert_batch_equals_per_point(g, X0, P):
    """One mapped call over the rows of X0 (and P) = one call per point, to 1e-10."""
    Wb = g.batch(X0, P)
    for k in range(X0.shape[0]):
        Wk = g.gramian(X0[k], P[k])
        assert np.max(np.abs(Wb[k] - Wk)) <= 1e-10 * np.max(np.abs(Wk))


def central_gradient(fun, p, step):
    return np.array([(fun(p + step * e) - fun(p - step * e)) / (2 * step) for e in np.eye(p.size)])


# ------------------------------------------------------------------ unicycle
def unicycle(compass: bool = False):
    """Unicycle ``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω`` with range and bearing to a beacon
    (and the heading itself with ``compass``)."""
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    f = ca.Function(
        "unicycle",
        [x, u],
        [ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])],
        ["x", "u"],
        ["xdot"],
    )
    dx, dy = BEACON[0] - x[0], BEACON[1] - x[1]
    y = [ca.sqrt(dx**2 + dy**2), ca.atan2(dy, dx) - x[2]] + ([x[2]] if compass else [])
    h = ca.Function("range_bearing", [x], [ca.vertcat(*y)], ["x"], ["y"])
    return f, h


def unicycle_gramian_reference(x0, v, w, tau):
    """∫ Φᵀ h_xᵀ h_x Φ dt with Φ from the closed-form circular arc (constant v, ω)."""
    px0, py0, th0 = x0

    def integrand(t):
        th = th0 + w * t
        px = px0 + v / w * (math.sin(th) - math.sin(th0))
        py = py0 - v / w * (math.cos(th) - math.cos(th0))
        Phi = np.array(
            [
                [1.0, 0.0, v / w * (math.cos(th) - math.cos(th0))],
                [0.0, 1.0, v / w * (math.sin(th) - math.sin(th0))],
                [0.0, 0.0, 1.0],
            ]
        )
        ddx, ddy = BEACON[0] - px, BEACON[1] - py
        r2 = ddx**2 + ddy**2
        r = math.sqrt(r2)
        Hx = np.array(
            [
                [-ddx / r, -ddy / r, 0.0],  # range
                [ddy / r2, -ddx / r2, -1.0],
            ]
        )  # bearing atan2(dy, dx) - theta
        G = Hx @ Phi
        return G.T @ G

    return quad_vec(integrand, 0.0, tau, epsabs=0.0, epsrel=1e-13)[0]


def test_unicycle_gramian_matches_closed_form_transition():
    f, h = unicycle()
    x0, v, w, tau = np.array([0.3, -0.4, 0.5]), 0.8, 0.6, 2.5
    g = HorizonGramian(f, h, gauss_legendre_rule(tau, 1, order=16, panels=4), rk4_steps=4)
    W = g.gramian(x0, [v, w])
    assert rel_err(W, unicycle_gramian_reference(x0, v, w, tau)) < 1e-9
    # one beacon cannot tell a rotation of the whole scene about it: W n = 0 for
    # n = (-(p_y - b_y), p_x - b_x, 1), the unobservable direction (independent of the model code)
    n = np.array([-(x0[1] - BEACON[1]), x0[0] - BEACON[0], 1.0])
    assert np.linalg.norm(W @ n) < 1e-9 * np.linalg.norm(W) * np.linalg.norm(n)
    # and the adaptive CVODES evaluator agrees (cross-method) to its tolerance 1e-10
    # (measured 2.4e-9: CVODES's global error, not RK4's, which is below 1e-9 above)
    We = GramianEvaluator(f, h, gauss_legendre_rule(tau, 1, order=16, panels=4)).exact(x0, [v, w])
    assert rel_err(W, We) < 1e-8


def test_unicycle_gradient_wrt_held_inputs_matches_central_differences():
    """Five holds of (v, ω): ∂W/∂p through the inputs and the variational equations
    (with a compass, so that the gramian is regular and log det, λ_min are smooth)."""
    f, h = unicycle(compass=True)
    g = HorizonGramian(f, h, gauss_legendre_rule(2.0, 5, order=6, panels=1))
    x0 = np.array([0.3, -0.4, 0.5])
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(0.5, 1.0, 5), rng.uniform(-0.5, 0.5, 5)]).ravel()
    W, dW = g.jacobian(x0, p)
    fd = central_gradient(lambda q: g.gramian(x0, q).ravel(), p, 1e-6).T.reshape(3, 3, -1)
    assert np.max(np.abs(dW - fd)) < 1e-7 * np.max(np.abs(dW))
    for kind in OBJECTIVES:
        J, grad = g.objective(x0, p, kind)
        fd = central_gradient(lambda q: g.objective(x0, q, kind)[0], p, 1e-6)
        assert np.allclose(grad, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd))), kind


def test_unicycle_batch_equals_per_point():
    f, h = unicycle()
    g = HorizonGramian(f, h, gauss_legendre_rule(1.0, 2, order=5, panels=1))
    rng = np.random.default_rng(11)
    assert_batch_equals_per_point(g, rng.normal(size=(17, 3)), rng.uniform(0.2, 1.0, size=(17, 4)))


# ------------------------------------------------------------------ LTI
def test_lti_matches_van_loan_for_any_held_input():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3))
    B, C = rng.normal(size=(3, 1)), rng.normal(size=(2, 3))
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.DM(A) @ x + ca.DM(B) @ u], ["x", "u"], ["xdot"])
    h = ca.Function("h", [x, u], [ca.DM(C) @ x], ["x", "u"], ["y"])
    g = HorizonGramian(f, h, gauss_legendre_rule(1.5, 4, order=8, panels=2), rk4_steps=4)
    W, dW = g.jacobian(rng.normal(size=3), rng.normal(size=4))
    assert rel_err(W, lti_gramian_van_loan(A, C, 1.5)) < 1e-9
    assert np.max(np.abs(dW)) < 1e-9 * np.max(np.abs(W))  # inputs do not change it
    # scales: the gramian of x / D with outputs / S
    D, S = np.array([1.0, 0.2, 3.0]), np.array([2.0, 0.5])
    gs = HorizonGramian(
        f,
        h,
        gauss_legendre_rule(1.5, 4, order=8, panels=2),
        rk4_steps=4,
        state_scale=D,
        output_scale=S,
        states=[2, 0],
    )
    ref = np.diag(D) @ lti_gramian_van_loan(A, np.diag(1 / S) @ C, 1.5) @ np.diag(D)
    assert rel_err(gs.gramian(np.zeros(3), np.zeros(4)), ref[np.ix_([2, 0], [2, 0])]) < 1e-9


# ------------------------------------------------------------------ the foil
@pytest.fixture(scope="module")
def foil_alpha():
    return foil_horizon_gramian(SETUP, DYN)


def foil_start(phi, ref):
    return np.array([phi, ref.value(phi), ref.rate(phi, SETUP.omega), SETUP.gamma])


def test_foil_short_horizon_matches_cvodes_evaluator(foil_alpha):
    """τ = 0.1 s, two 20 Hz holds: RK4-in-graph vs the CVODES variational gramian."""
    from workbench.models.foil import dynamics_function

    rule = gauss_legendre_rule(0.1, 2, order=8, panels=1)
    ev = GramianEvaluator(dynamics_function(DYN), plant_output(SETUP), rule)
    x0, p = np.array([0.4, -0.03, 0.01, SETUP.gamma]), np.array([0.05, -0.02])
    We = ev.exact(
        x0,
        p[:, None],
        state_scale=plant_state_scale(SETUP),
        output_scale=SETUP.output_scale(ev.n_outputs),
    )[np.ix_(ESTIMATED, ESTIMATED)]
    assert foil_alpha.size == 3 and foil_alpha.n_parameters == 2
    assert rel_err(foil_alpha.gramian(x0, p), We) < 1e-8


@pytest.mark.parametrize("kind", OBJECTIVES)
def test_foil_short_horizon_objective_gradient_matches_central_differences(foil_alpha, kind):
    x0 = np.array([0.4, -0.03, 0.01, SETUP.gamma])
    p = np.array([0.05, -0.02])
    J, grad = foil_alpha.objective(x0, p, kind)
    fd = central_gradient(lambda q: foil_alpha.objective(x0, q, kind)[0], p, 1e-6)
    assert np.all(np.isfinite(grad)) and np.linalg.norm(grad) > 0
    assert np.allclose(grad, fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd)))


def test_foil_gradient_wrt_tracked_fourier_path():
    """Path parameters = Fourier coefficients of y_ref tracked by the 20 Hz loop over 0.5 s."""
    path = FourierPath(2)
    g = foil_horizon_gramian(SETUP, DYN, 0.5, path=path, sample_rate=100.0)
    c = sinusoid_coefficients(0.05, 0.3, offset=-0.5 * SETUP.model().h, n_harmonics=2)
    x0 = foil_start(0.4, FourierReference(path, c))
    assert g.n_parameters == 5
    for kind in ("log_det", "lambda_min"):
        J, grad = g.objective(x0, c, kind)
        fd = central_gradient(lambda q: g.objective(x0, q, kind)[0], c, 1e-7)
        assert np.allclose(grad, fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd))), kind


def test_foil_batch_equals_per_point_on_random_points(foil_alpha):
    rng = np.random.default_rng(2019)
    X0 = np.column_stack(
        [
            rng.uniform(-math.pi, math.pi, 25),
            rng.uniform(-0.2, 0.05, 25),
            rng.uniform(-0.02, 0.02, 25),
            np.full(25, SETUP.gamma),
        ]
    )
    assert_batch_equals_per_point(foil_alpha, X0, rng.uniform(-0.2, 0.2, size=(25, 2)))


# ------------------------------------------------------------------ objective helper, bad input
def test_objective_and_gradient_closed_forms():
    rng = np.random.default_rng(4)
    M = rng.normal(size=(3, 3))
    W = M @ M.T + np.eye(3)
    dW = rng.normal(size=(3, 3, 2))
    dW = dW + dW.transpose(1, 0, 2)
    lam, V = np.linalg.eigh(W)
    J, g = objective_and_gradient(W, dW, "log_det")
    assert J == pytest.approx(np.log(np.linalg.det(W)), rel=1e-12)
    assert np.allclose(g, [np.trace(np.linalg.solve(W, dW[..., i])) for i in range(2)], rtol=1e-12)
    J, g = objective_and_gradient(W, dW, "lambda_min")
    assert J == pytest.approx(lam[0]) and np.allclose(g, V[:, 0] @ dW.transpose(2, 0, 1) @ V[:, 0])
    J, g = objective_and_gradient(np.diag([1.0, 0.0, 2.0]), dW, "log_det")
    assert J == -math.inf and np.all(np.isnan(g))
    with pytest.raises(
        ParameterError, match=r"kind must be one of \('log_det', 'lambda_min', 'trace'\)"
    ):
        objective_and_gradient(W, dW, "det")


def test_bad_input():
    f, h = unicycle()
    rule = gauss_legendre_rule(1.0, 2)
    with pytest.raises(ParameterError, match=r"states must be distinct indices in \[0, 3\)"):
        HorizonGramian(f, h, rule, states=[0, 0])
    with pytest.raises(ParameterError, match=r"path must return n_u·N = 2·2 = 4 held inputs"):
        q = ca.SX.sym("q", 2)
        HorizonGramian(f, h, rule, path=ca.Function("p", [q], [2 * q]))
    with pytest.raises(ParameterError, match=r"rk4_steps must be >= 1"):
        HorizonGramian(f, h, rule, rk4_steps=0)
    g = HorizonGramian(f, h, rule)
    with pytest.raises(ParameterError, match=r"p must be a vector of length 4"):
        g.gramian(np.zeros(3), [1.0])
    with pytest.raises(ParameterError, match=r"X0 must have shape \(K, 3\)"):
        g.batch(np.zeros((2, 2)), np.zeros(4))
    with pytest.raises(ParameterError, match=r"P must have shape \(4,\) or \(2, 4\)"):
        g.batch(np.zeros((2, 3)), np.zeros((3, 4)))
    with pytest.raises(ParameterError, match=r"tau \* control_rate must be a positive integer"):
        foil_horizon_gramian(SETUP, DYN, 0.11)
    with pytest.raises(ParameterError, match=r"n_intervals must divide"):
        foil_horizon_gramian(SETUP, DYN, 0.1, sample_rate=30.0)
