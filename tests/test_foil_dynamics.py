"""Foil cross-stream dynamics and feedback linearisation (§5.3, Eqs. 5.24-5.30)."""

import math

import casadi as ca
import numpy as np
import pytest

from workbench.flow import ParameterError
from workbench.models.foil import (
    FoilDynamicsParams,
    SinusoidalReference,
    cross_stream_acceleration,
    cross_stream_step,
    dynamics_function,
    feedback_linearising_alpha,
    karman_gait_reference,
    lift,
    max_trackable_damping,
    optimal_observability_reference,
    phase_rate,
    simulate_closed_loop,
)

P = FoilDynamicsParams()


def test_lift_and_phase_rate():
    # Eq. 5.24: c_l = 2 pi alpha, q = rho U^2 / 2
    alpha = 0.1
    assert lift(alpha, P) == pytest.approx(
        2 * math.pi * alpha * 0.5 * P.rho * P.U**2 * P.S, rel=1e-15
    )
    # Eq. 5.26 with §5.5.1 values: 2 pi 0.15 / 0.6 = pi/2 rad/s, i.e. 0.25 Hz shedding
    assert phase_rate(P) == pytest.approx(math.pi / 2, rel=1e-15)
    assert P.h == pytest.approx(0.6 * math.asinh(1) / math.pi, rel=1e-15)


def test_casadi_dynamics_matches_numpy():
    f = dynamics_function(P)
    assert f.name_in() == ["x", "alpha"] and f.name_out() == ["xdot"]
    xdot = np.asarray(f(x=[0.3, -0.02, 0.05, 0.06], alpha=0.1)["xdot"]).ravel()
    np.testing.assert_allclose(
        xdot, [phase_rate(P), 0.05, cross_stream_acceleration(0.1, 0.05, P), 0.0], rtol=1e-15
    )
    assert dynamics_function(P) is f  # built once per parameter set


def test_reference_paths_eqs_5_29_5_30():
    h = P.h
    r1, r2 = optimal_observability_reference(h), karman_gait_reference(h)
    assert r1.value(0.0) == pytest.approx(0.0, abs=1e-17)  # centre through the primary vortex
    assert r1.value(math.pi) == pytest.approx(-h, rel=1e-15)  # ... and through the upper-row image
    assert r2.value(0.0) == pytest.approx(-h, rel=1e-15)
    phi = np.linspace(-3, 3, 7)
    np.testing.assert_allclose(r2.value(phi), r1.value(phi + math.pi), atol=1e-16)
    # derivatives: finite differences in phi
    w, d = phase_rate(P), 1e-6
    fd = (r1.value(phi + d) - r1.value(phi - d)) / (2 * d) * w
    np.testing.assert_allclose(r1.rate(phi, w), fd, rtol=1e-8, atol=1e-12)
    d2 = 1e-4  # second difference: truncation ~d2^2, roundoff ~eps/d2^2, both ~1e-8
    fd2 = (r1.value(phi + d2) - 2 * r1.value(phi) + r1.value(phi - d2)) / d2**2 * w**2
    np.testing.assert_allclose(r1.acceleration(phi, w), fd2, rtol=1e-6, atol=1e-9)


def test_zoh_step_matches_cvodes():
    """Exact discretisation of Eq. 5.25 vs CVODES with the same held alpha."""
    x = ca.SX.sym("x", 2)
    al = ca.SX.sym("alpha")
    F = ca.integrator(
        "F",
        "cvodes",
        {"x": x, "p": al, "ode": ca.vertcat(x[1], cross_stream_acceleration(al, x[1], P))},
        0.0,
        0.05,
        {"abstol": 1e-14, "reltol": 1e-12},
    )
    for y0, v0, a in [(0.01, -0.02, 0.2), (-0.1, 0.1, -0.26), (0.0, 0.0, 0.0)]:
        ref = np.asarray(F(x0=[y0, v0], p=a)["xf"]).ravel()
        got = cross_stream_step(y0, v0, a, 0.05, P)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    free = FoilDynamicsParams(b=0.0)
    assert cross_stream_step(0.0, 1.0, 0.1, 2.0, free) == pytest.approx(
        (2.0 - 0.5 * lift(0.1, free) / free.m * 4.0, 1.0 - lift(0.1, free) / free.m * 2.0)
    )


def test_feedback_linearisation_gives_linear_error_dynamics():
    """Unsaturated continuous loop: e1'' = -k_p e1 - k_d e1' exactly (Eq. 5.27 and after)."""
    p = FoilDynamicsParams(b=0.5, alpha_max=math.pi / 2)
    ref = optimal_observability_reference(p.h)
    x0 = (0.2, 0.03, -0.01, 0.06)
    res = simulate_closed_loop(p, ref, t_final=6.0, x0=x0, control_period=0.0, output_period=0.01)
    assert res.success and res.saturated_fraction == 0.0
    w = phase_rate(p)
    e0 = np.array([x0[1] - ref.value(x0[0]), x0[2] - ref.rate(x0[0], w)])
    A = np.array([[0.0, 1.0], [-p.k_p, -p.k_d]])
    lam, V = np.linalg.eig(A)
    # eigenvalues of the closed-loop error dynamics, text after Eq. 5.27
    np.testing.assert_allclose(
        np.sort(lam.real),
        np.sort(-p.k_d / 2 + np.array([-1, 1]) * math.sqrt(p.k_d**2 - 4 * p.k_p) / 2),
    )
    coef = np.linalg.solve(V, e0)
    e_exact = np.real(
        V[0, 0] * coef[0] * np.exp(lam[0] * res.t) + V[0, 1] * coef[1] * np.exp(lam[1] * res.t)
    )
    np.testing.assert_allclose(res.error, e_exact, atol=1e-8)


def test_zoh_converges_to_continuous_feedback():
    p = FoilDynamicsParams(b=0.5, alpha_max=math.pi / 2)
    ref = karman_gait_reference(p.h)
    cont = simulate_closed_loop(p, ref, t_final=4.0, control_period=0.0, output_period=0.1)
    errs = []
    for dt in (0.02, 0.01, 0.005):
        zoh = simulate_closed_loop(p, ref, t_final=4.0, control_period=dt)
        stride = int(round(0.1 / dt))
        errs.append(np.max(np.abs(zoh.y_v[::stride] - cont.y_v)))
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.15)  # first order in the hold period
    assert errs[1] / errs[2] == pytest.approx(2.0, rel=0.15)


def test_saturation_and_the_trackable_damping_bound():
    """With b = 15 kg/s (§5.3.3) the tracking demands far more than alpha_max (erratum note)."""
    for ref in (optimal_observability_reference(P.h), karman_gait_reference(P.h)):
        res = simulate_closed_loop(P, ref, t_final=20.0)
        assert np.max(np.abs(res.alpha)) <= P.alpha_max
        assert res.saturated_fraction > 0.5
        b_max = max_trackable_damping(P, ref)
        assert 1.0 < b_max < 3.0
        tracked = simulate_closed_loop(
            FoilDynamicsParams(b=0.9 * b_max),
            ref,
            t_final=30.0,
            control_period=0.0,
            x0=(0.0, ref.value(0.0), ref.rate(0.0, phase_rate(P)), 0.06),
        )
        tail = tracked.t > 10.0
        assert np.all(np.abs(tracked.alpha_command[tail]) < P.alpha_max)
        assert np.max(np.abs(tracked.error[tail])) < 1e-6
        over = simulate_closed_loop(
            FoilDynamicsParams(b=1.1 * b_max), ref, t_final=30.0, control_period=0.0
        )
        assert np.any(np.abs(over.alpha_command[over.t > 10.0]) > P.alpha_max)


def test_parameter_errors():
    with pytest.raises(ParameterError, match=r"m must be > 0 and finite \(got 0.0\)"):
        FoilDynamicsParams(m=0.0)
    with pytest.raises(ParameterError, match=r"b must be >= 0 and finite \(got -1.0\)"):
        FoilDynamicsParams(b=-1.0)
    with pytest.raises(ParameterError, match=r"alpha_max must be in \(0, pi/2\]"):
        FoilDynamicsParams(alpha_max=2.0)
    with pytest.raises(ParameterError, match=r"x0 must be 4 finite numbers"):
        simulate_closed_loop(P, optimal_observability_reference(P.h), x0=(0.0, 0.0))
    with pytest.raises(ParameterError, match=r"amplitude must be finite"):
        SinusoidalReference(float("inf"))
    assert feedback_linearising_alpha(0.0, 0.0, 0.0, SinusoidalReference(0.0), P) == 0.0
