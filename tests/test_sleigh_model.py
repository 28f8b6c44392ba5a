"""The Chaplygin-fish model: derivation checks, errata invariants, bad input."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.models.sleigh import (
    SleighParams,
    autonomous_function,
    closed_loop_function,
    control_torque_function,
    full_closed_loop_function,
    full_model_function,
    pendulum_function,
)
from workbench.params import ParameterError


def _lagrange_dalembert_rhs(prm: SleighParams, state, tau):
    """Independent derivation: solve the Newton–Euler equations with the
    constraint force as an unknown (a 4x4 linear system), instead of the
    eliminated closed form used by the model."""
    v, omega, psi_dot = state[3], state[4], state[5]  # body-frame: gamma does not enter
    m, J, Jd, l = prm.m, prm.J, prm.J_d, prm.l
    zd = prm.m * prm.d
    zl = prm.zeta_lat
    # unknowns: v', omega', psi'', lambda
    A = np.array(
        [
            [m, 0.0, 0.0, 0.0],  # m (v' - l w^2) = -zd v
            [0.0, m * l, 0.0, -1.0],  # m (l w' + v w) = lambda - zl l w
            [0.0, J, 0.0, l],  # J w' = -l lambda - zr w - tau + zm psi'
            [0.0, Jd, Jd, 0.0],  # Jd (w' + psi'') = tau - zm psi'
        ]
    )
    rhs = np.array(
        [
            m * l * omega**2 - zd * v,
            -m * v * omega - zl * l * omega,
            -prm.zeta_r * omega - tau + prm.zeta_m * psi_dot,
            tau - prm.zeta_m * psi_dot,
        ]
    )
    vdot, wdot, psidd, _ = np.linalg.solve(A, rhs)
    return vdot, wdot, psidd


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-1, 1),
    st.floats(0.0, 0.3),
    st.floats(-3, 3),
    st.floats(-50, 50),
    st.floats(-0.2, 0.2),
    st.booleans(),
    st.floats(0, 1e-3),
    st.floats(0, 1e-4),
)
def test_full_model_matches_newton_euler_with_constraint_force(
    gamma, v, omega, psi_dot, tau, lateral, zr, zm
):
    prm = SleighParams(lateral_drag=lateral, zeta_r=zr, zeta_m=zm)
    s = np.array([0.3, -0.2, gamma, v, omega, psi_dot])
    xdot = np.asarray(full_model_function()(x=s, p=prm.full_vector(), tau=tau)["xdot"]).ravel()
    vdot, wdot, psidd = _lagrange_dalembert_rhs(prm, s, tau)
    np.testing.assert_allclose(xdot[3:], [vdot, wdot, psidd], rtol=1e-10, atol=1e-10)
    # the tail point P = C - l e1 moves along the body axis only (the constraint)
    e1 = np.array([math.cos(gamma), math.sin(gamma)])
    e2 = np.array([-math.sin(gamma), math.cos(gamma)])
    vP = xdot[:2] - l_cross(prm.l, omega, e2)
    assert abs(vP @ e2) < 1e-12
    assert vP @ e1 == pytest.approx(v, abs=1e-12)


def l_cross(l, omega, e2):
    # velocity of C relative to P for P = C - l e1: omega x (l e1) = l omega e2
    return l * omega * e2


@settings(max_examples=30, deadline=None)
@given(st.floats(0, 0.3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-1, 1), st.floats(-1, 1))
def test_closed_loop_is_full_model_under_control_law(v, gamma, omega, gamma_d, mu):
    """Eq. 4.9 = §4.1.1 + Eq. 4.8 with mu additive and b = J + m l^2 (errata)."""
    prm = SleighParams()
    u = float(
        control_torque_function()(
            omega=omega, gamma=gamma, gamma_d=gamma_d, mu=mu, b=prm.b, K1=prm.K1, K2=prm.K2
        )["u"]
    )
    full = np.asarray(
        full_model_function()(x=[0, 0, gamma, v, omega, 0.0], p=prm.full_vector(), tau=u)["xdot"]
    ).ravel()
    red = np.asarray(
        closed_loop_function()(
            x=[v, gamma, omega], p=prm.closed_loop_vector(), gamma_d=gamma_d, mu=mu
        )["xdot"]
    ).ravel()
    np.testing.assert_allclose(red, full[[3, 2, 4]], rtol=1e-12, atol=1e-12)
    # and Eq. 4.9 written out, with the minus sign on the v omega term
    expected = (
        -(prm.m * prm.l / prm.b) * v * omega
        + prm.K1 * omega
        - prm.K2 * math.sin(gamma - gamma_d)
        + mu
    )
    assert red[2] == pytest.approx(expected, abs=1e-12)


def test_pendulum_is_fast_speed_limit_of_closed_loop():
    """Eq. 4.12 follows from Eq. 4.9 with v = l omega^2 / d and a = m l^2/(b d)."""
    prm = SleighParams()
    rng = np.random.default_rng(3)
    for gamma, omega in rng.uniform(-2, 2, size=(20, 2)):
        v = prm.l * omega**2 / prm.d
        red = np.asarray(
            autonomous_function()(x=[v, gamma, omega], p=prm.closed_loop_vector())["xdot"]
        ).ravel()
        pend = np.asarray(
            pendulum_function()(x=[gamma, omega], p=prm.pendulum_vector())["xdot"]
        ).ravel()
        assert red[0] == pytest.approx(0.0, abs=1e-14)
        np.testing.assert_allclose(red[1:], pend, rtol=1e-12, atol=1e-12)


def test_lateral_drag_is_a_shift_of_K1():
    prm = SleighParams(lateral_drag=True)
    shifted = SleighParams(K1=prm.K1 - prm.m * prm.d * prm.l**2 / prm.b)
    x = [0.1, 0.4, -0.7]
    f = autonomous_function()
    np.testing.assert_allclose(
        np.asarray(f(x=x, p=prm.closed_loop_vector())["xdot"]),
        np.asarray(f(x=x, p=shifted.closed_loop_vector())["xdot"]),
        atol=1e-14,
    )


def test_derived_quantities():
    prm = SleighParams()
    assert prm.b == pytest.approx(0.005 + 1.4 * 0.05**2)
    assert prm.a == pytest.approx(1.4 * 0.05**2 / (prm.b * 0.5))
    # Eq. 4.21 / Eq. 4.20 = d / l exactly (the v-average identity)
    assert prm.mean_omega_sq_theory() / prm.mean_speed_theory() == pytest.approx(prm.d / prm.l)
    q = prm.K1 / (prm.a * prm.K2)
    assert prm.max_heading_deviation_theory() == pytest.approx(math.acos(1 - q))
    assert prm.max_heading_deviation_theory("sqrt") == pytest.approx(math.sqrt(2 * q))


def test_functions_are_built_once():
    assert closed_loop_function() is closed_loop_function()
    assert isinstance(full_model_function(), ca.Function)
    assert full_model_function().name_in() == ["x", "p", "tau"]


@pytest.mark.parametrize(
    "name,value,match",
    [
        ("m", 0.0, r"m must be > 0 and finite \(got 0.0\)"),
        ("J", -1.0, r"J must be > 0 and finite \(got -1.0\)"),
        ("J_d", 0.0, r"J_d must be > 0"),
        ("l", -0.05, r"l must be > 0 and finite \(got -0.05\)"),
        ("d", 0.0, r"d must be > 0 and finite \(got 0.0\).*drag"),
        ("K1", -1.0, r"K1 must be > 0 and finite \(got -1.0\).*rate feedback gain"),
        ("K2", 0.0, r"K2 must be > 0"),
        ("zeta_r", -1e-3, r"zeta_r must be >= 0"),
        ("zeta_m", float("nan"), r"zeta_m"),
    ],
)
def test_bad_input_names_the_parameter(name, value, match):
    with pytest.raises(ParameterError, match=match):
        SleighParams(**{name: value})


def test_full_closed_loop_reproduces_reduced_cycle():
    """The wheel model under Eq. 4.8 follows the reduced cycle in (v, gamma, omega);
    the wheel rate returns to its value after one period (mean torque is zero)."""
    from workbench.periodic.flow import FlowMap
    from workbench.periodic.sleigh_orbit import forward_swimming_cycle

    prm = SleighParams()
    c = forward_swimming_cycle(prm)
    v0, g0, w0 = c.shooting.x0
    fm = FlowMap(full_closed_loop_function())
    x_end = np.asarray(
        fm.flow(x0=[0, 0, g0, v0, w0, 0.0], p=prm.full_closed_loop_vector(), tau=c.shooting.period)[
            "xf"
        ]
    ).ravel()
    np.testing.assert_allclose(x_end[[3, 2, 4]], c.shooting.x0, atol=1e-8)
    assert abs(x_end[5]) < 1e-6
    # net displacement per stroke = integral of v cos(gamma) (the centre of mass and the
    # tail point differ by l e1, periodic): the "forward-swimming" of Fig. 4.3a
    orb = c.orbit[:-1]
    advance = np.mean(orb[:, 0] * np.cos(orb[:, 1])) * c.shooting.period
    lateral = np.mean(orb[:, 0] * np.sin(orb[:, 1])) * c.shooting.period
    disp = np.hypot(x_end[0], x_end[1])
    assert disp == pytest.approx(np.hypot(advance, lateral), rel=1e-6)
