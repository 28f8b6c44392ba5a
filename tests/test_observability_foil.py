"""Gramians of the lateral-line foil: independent quadrature, closed loop vs on-reference
model, Eq. 5.29 vs Eq. 5.30, per-port information invariants, path geometry."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad_vec

from workbench.models.foil import (FoilDynamicsParams, SinusoidalReference,
                                   karman_gait_reference, optimal_observability_reference)
from workbench.observability import observability_indices
from workbench.observability.foil_setup import (FoilObservabilitySetup, leading_edge,
                                                long_term_evaluator, long_term_gramian,
                                                port_information, port_information_evaluator,
                                                port_positions, short_term_evaluator)
from workbench.optimize.fourier_path import FourierPath, FourierReference, sinusoid_coefficients
from workbench.optimize.path_constraints import PathGeometry
from workbench.params import ParameterError

SETUP = FoilObservabilitySetup()
DYN = FoilDynamicsParams(b=0.015)     # trackable damping (errata §5.4)


def test_short_term_gramian_matches_independent_quadrature():
    """Fig. 5.5 gramian: evaluator (CVODES + Gauss–Legendre) vs scipy quad_vec of
    Jᵀ J along φ0 + ωt with J from the flow model's AD Jacobian."""
    ev = short_term_evaluator(SETUP, 0.1)
    Hj = SETUP.model().measurement_jacobian_function()
    D = np.diag(SETUP.state_scale)
    x0 = np.array([0.4, -0.03, SETUP.gamma])

    def integrand(t):
        J = np.asarray(Hj(x=[x0[0] + SETUP.omega * t, x0[1], x0[2]], alpha=0.0)["dp_dx"]) @ D
        return J.T @ J / SETUP.R_p

    ref, _ = quad_vec(integrand, 0.0, 0.1, epsabs=0, epsrel=1e-12)
    W = ev.exact(x0, [0.0], state_scale=SETUP.state_scale,
                 output_scale=SETUP.output_scale(ev.n_outputs))
    assert np.linalg.norm(W - ref) / np.linalg.norm(ref) < 1e-8


@pytest.mark.parametrize("A0,phi0", [(0.072, math.pi / 2), (0.04, 2.0)])
def test_closed_loop_gramian_converges_to_on_reference_model(A0, phi0):
    """CVODES gramian along the sample-and-hold loop vs the explicit on-reference
    expression of the path NLP (transition matrix = identity): within 5 % at the
    experiment's 20 Hz, and the gap shrinks ~10x with a 10x faster loop (first
    order in the hold period)."""
    from workbench.optimize.observability_path import PathObservabilityModel

    geo = PathGeometry.from_model(SETUP.model(), wall_half_width=0.125, wall_margin=0.01,
                                  min_sensor_vortex_distance=0.02, min_vortex_body_clearance=0.005,
                                  min_vortex_trailing_edge_distance=0.02, alpha_max=DYN.alpha_max)
    model = PathObservabilityModel(SETUP, DYN, geo, n_harmonics=1, constraint_rate=10.0)
    c = sinusoid_coefficients(A0, phi0, offset=-0.5 * geo.h, n_harmonics=1)
    ref = FourierReference(model.path, c)
    gaps = []
    for rate in (20.0, 200.0):
        r = long_term_gramian(SETUP, DYN, ref, sample_rate=rate, control_rate=rate)
        assert r["success"] and r["closed_loop"].saturated_fraction == 0.0
        W_model = model.gramian(c, rate)
        gaps.append(np.linalg.norm(W_model - r["W"]) / np.linalg.norm(W_model))
    assert gaps[0] < 0.05
    assert gaps[1] < gaps[0] / 5


def test_eq_5_29_far_more_observable_than_karman_gait():
    h = SETUP.model().h
    nu = [long_term_gramian(SETUP, DYN, ref)["indices"].nu
          for ref in (optimal_observability_reference(h), karman_gait_reference(h))]
    assert nu[1] / nu[0] > 100.0


def test_empirical_matches_exact_along_closed_loop():
    h = SETUP.model().h
    ref = optimal_observability_reference(h)
    r = long_term_gramian(SETUP, DYN, ref)
    run = r["closed_loop"]
    ev = long_term_evaluator(SETUP, DYN, SETUP.period)
    x0 = [run.phi[0], run.y_v[0], run.y_dot[0], SETUP.gamma]
    u = run.alpha[:ev.rule.n_intervals, None]
    # the foil-velocity scale 0.01 m/s keeps its perturbation local (1 m/s·ε would move
    # the foil by mm over the run and cross a vortex core along Eq. 5.29)
    sc = [1.0, 0.1, 0.01, 0.05]
    S = SETUP.output_scale(ev.n_outputs)
    W = ev.exact(x0, u, state_scale=sc, output_scale=S)
    errs = [np.linalg.norm(ev.empirical(x0, u, eps=e, state_scale=sc, output_scale=S) - W)
            / np.linalg.norm(W) for e in (1e-3, 5e-4)]
    assert errs[1] < 5e-3
    assert 3.5 < errs[0] / errs[1] < 4.5            # O(ε²)


def test_port_outputs_are_differences_to_the_reference_port():
    ports = port_positions(SETUP, [0.1, 0.3], ["upper", "lower"])
    le = leading_edge(SETUP)
    s = FoilObservabilitySetup(sensors=(le, *[complex(z) for z in ports]))
    ev = port_information_evaluator(s, DYN, SETUP.period)
    y = ev.outputs([0.3, -0.05, 0.0, SETUP.gamma], np.zeros((ev.rule.n_intervals, 1)))[0]
    p = s.model().sensor_pressures(0.3, -0.05, SETUP.gamma, 0.0)
    assert np.allclose(y, p[0] - p[1:], rtol=1e-10, atol=1e-12)


def test_port_information_sums_to_joint_gramian():
    ports = port_positions(SETUP, [0.1, 0.3, 0.5], ["upper", "lower", "upper"])
    s = FoilObservabilitySetup(sensors=(leading_edge(SETUP), *[complex(z) for z in ports]))
    r = port_information(s, DYN, optimal_observability_reference(SETUP.model().h))
    M = r["M"]
    assert r["success"] and M.shape == (3, 3, 3)
    assert np.all(np.linalg.eigvalsh(M) > -1e-9 * np.max(np.abs(M)))
    # sum of per-port gramians = gramian of all ports together (4x4 block of exact())
    ev = port_information_evaluator(s, DYN, SETUP.period)
    run = r["closed_loop"]
    x0 = [run.phi[0], run.y_v[0], run.y_dot[0], SETUP.gamma]
    W = ev.exact(x0, run.alpha[:ev.rule.n_intervals, None], state_scale=[1, 0.1, 1, 0.05],
                 output_scale=s.output_scale(3))[np.ix_([0, 1, 3], [0, 1, 3])]
    assert np.allclose(M.sum(0), W, rtol=1e-10, atol=0)


def test_path_geometry_matches_flow_model_vortices():
    model = SETUP.model()
    geo = PathGeometry.from_model(model, wall_half_width=0.125, wall_margin=0.01,
                                  min_sensor_vortex_distance=0.02, min_vortex_body_clearance=0.005,
                                  min_vortex_trailing_edge_distance=0.02, alpha_max=0.26)
    rng = np.random.default_rng(4)
    for phi, y, al in rng.uniform([-7, -0.2, -0.25], [7, 0.1, 0.25], size=(20, 3)):
        zeta, _, _ = model.street_vortices(phi, y, al, n_periods=4)
        mine = [(x + 1j * (y + dy)) * np.exp(1j * al) for x, dy in geo.relevant_vortices(phi)]
        assert max(np.min(np.abs(zeta - q)) for q in mine) < 1e-12
        # every model vortex near the foil is in the relevant set
        near = zeta[np.abs((zeta * np.exp(-1j * al)).real - geo.zeta0.real) < 0.4]
        assert all(np.min(np.abs(np.array(mine) - q)) < 1e-12 for q in near)


@settings(max_examples=25, deadline=None)
@given(A0=st.floats(0.0, 0.15), phi0=st.floats(-4, 4), off=st.floats(-0.2, 0.1),
       phi=st.floats(-10, 10), K=st.integers(1, 4))
def test_fourier_reference_matches_sinusoidal_reference(A0, phi0, off, phi, K):
    ref = SinusoidalReference(A0, phi0, off)
    fr = FourierReference(FourierPath(K), sinusoid_coefficients(A0, phi0, offset=off, n_harmonics=K))
    w = 1.3
    assert fr.value(phi) == pytest.approx(ref.value(phi), abs=1e-14)
    assert fr.rate(phi, w) == pytest.approx(ref.rate(phi, w), abs=1e-14)
    assert fr.acceleration(phi, w) == pytest.approx(ref.acceleration(phi, w), abs=1e-14)


def test_fourier_derivatives_match_finite_differences():
    path = FourierPath(3)
    c = np.random.default_rng(2).normal(size=7)
    cs = ca.SX.sym("c", 7)
    for order in range(3):
        d = 1e-6
        fd = (path.derivative(c, 0.7 + d, order) - path.derivative(c, 0.7 - d, order)) / (2 * d)
        assert fd == pytest.approx(path.derivative(c, 0.7, order + 1), rel=1e-7)
        sym = ca.Function("f", [cs], [path.derivative(cs, 0.7, order)])
        assert float(sym(c)) == pytest.approx(path.derivative(c, 0.7, order), rel=1e-14)


def test_setup_errors():
    with pytest.raises(ParameterError, match=r"gamma must be finite and nonzero \(got 0.0\)"):
        FoilObservabilitySetup(gamma=0.0)
    with pytest.raises(ParameterError, match=r"state_scale must be 3 positive scales"):
        FoilObservabilitySetup(state_scale=(1.0, 0.0, 1.0))
    with pytest.raises(ParameterError, match=r"must equal the flow model's"):
        long_term_evaluator(SETUP, FoilDynamicsParams(U=0.2), 4.0)
    with pytest.raises(ParameterError, match=r"n_harmonics must be an integer in \[1, 64\]"):
        FourierPath(0)


def test_printed_damping_saturates_and_untracks_eq_5_29():
    """Errata E5.4-3: with b = 15 kg/s the 20 Hz loop cannot follow Eq. 5.29."""
    h = SETUP.model().h
    printed = long_term_gramian(SETUP, FoilDynamicsParams(b=15.0), optimal_observability_reference(h))
    ours = long_term_gramian(SETUP, DYN, optimal_observability_reference(h))
    assert printed["closed_loop"].saturated_fraction > 0.5
    assert printed["closed_loop"].tail_rms_error(1.0) > 0.05
    assert ours["closed_loop"].saturated_fraction == 0.0
    assert ours["closed_loop"].tail_rms_error(1.0) < 1e-3
