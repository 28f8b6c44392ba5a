"""Gramians of the lateral-line foil: independent quadrature, closed loop vs on-reference
model, Eq. 5.29 vs Eq. 5.30, per-port information invariants, path geometry."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad_vec

from workbench.models.foil import (
    TRACKABLE_DAMPING,
    FoilDynamicsParams,
    SinusoidalReference,
    karman_gait_reference,
    optimal_observability_reference,
    phase_rate,
    simulate_closed_loop,
)
from workbench.observability import observability_indices
from workbench.observability.foil_setup import (
    FoilObservabilitySetup,
    closest_trailing_edge_approach,
    leading_edge,
    long_term_evaluator,
    long_term_gramian,
    port_information,
    port_information_evaluator,
    port_positions,
    short_term_evaluator,
)
from workbench.optimize.fourier_path import FourierPath, FourierReference, sinusoid_coefficients
from workbench.optimize.path_constraints import PathGeometry
from workbench.params import ParameterError

SETUP = FoilObservabilitySetup()
DYN = FoilDynamicsParams(b=TRACKABLE_DAMPING)  # errata E5.3-1, E5.4-3


def zoh_tracking_error_amplitude(p: FoilDynamicsParams, amplitude: float, hold: float) -> float:
    """Steady tracking-error amplitude of the sample-and-hold loop on a sinusoid, m.

    Over a hold ``[t_k, t_k + Δt]`` α is frozen at its Eq. 5.27 value of ``t_k``, so
    the error obeys ``ë + k_d ė + k_p e = d`` with ``d(t) ≈ −(t − t_k)(y⃛_ref + (b/m) ÿ_ref)``,
    on average ``−(Δt/2)(y⃛_ref + (b/m) ÿ_ref)``: amplitude ``(Δt/2) A w² √(w² + (b/m)²)``
    for ``y_ref = A cos(wt + ψ)``, filtered by ``1/|k_p − w² + i k_d w|``.  First order in
    Δt and growing with b: the reason every closed-loop number here depends on b.
    """
    w = phase_rate(p)
    d = 0.5 * hold * amplitude * w**2 * math.hypot(p.b / p.m, w)
    return d / abs(complex(p.k_p - w**2, p.k_d * w))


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
    W = ev.exact(
        x0, [0.0], state_scale=SETUP.state_scale, output_scale=SETUP.output_scale(ev.n_outputs)
    )
    assert np.linalg.norm(W - ref) / np.linalg.norm(ref) < 1e-8


@pytest.mark.parametrize("A0,phi0", [(0.072, math.pi / 2), (0.04, 2.0)])
def test_closed_loop_gramian_converges_to_on_reference_model(A0, phi0):
    """CVODES gramian along the sample-and-hold loop vs the explicit on-reference
    expression of the path NLP (transition matrix = identity).

    The two differ only by the loop's tracking error e (first order in the hold
    period Δt, see :func:`zoh_tracking_error_amplitude`), so to first order
    ``‖ΔW‖/‖W‖ ≈ ‖∇_c W‖/‖W‖ · max|e|`` with ∇_c the gradient with respect to
    the path's Fourier coefficients (e is, in steady state, a first harmonic).
    At b = 1.5 kg/s, A0 = 7.2 cm: 28 % at 20 Hz (predicted 28 %), 2.5 % at 200 Hz.
    Asserted: the gap is first order (10x faster loop: 10x smaller, ±40 %), and it
    is the predicted one within a factor 2 (the transient from the on-reference
    start is not a pure harmonic: measured ratios 0.77–1.03)."""
    from workbench.optimize.observability_path import PathObservabilityModel

    geo = PathGeometry.from_model(
        SETUP.model(),
        wall_half_width=0.125,
        wall_margin=0.01,
        min_sensor_vortex_distance=0.02,
        min_vortex_body_clearance=0.005,
        min_vortex_trailing_edge_distance=0.02,
        alpha_max=DYN.alpha_max,
    )
    model = PathObservabilityModel(SETUP, DYN, geo, n_harmonics=1, constraint_rate=20.0)
    c = sinusoid_coefficients(A0, phi0, offset=-0.5 * geo.h, n_harmonics=1)
    ref = FourierReference(model.path, c)
    gaps, predicted = [], []
    for rate in (20.0, 200.0):
        r = long_term_gramian(SETUP, DYN, ref, sample_rate=rate, control_rate=rate)
        assert r["success"] and r["closed_loop"].saturated_fraction == 0.0
        W_model = model.on_reference_gramian(c, rate)
        gaps.append(np.linalg.norm(W_model - r["W"]) / np.linalg.norm(W_model))
        d = 1e-5  # coefficient step, m: central differences, O(d²) ~ 1e-8 relative
        grad = [
            np.linalg.norm(
                model.on_reference_gramian(c + d * e, rate)
                - model.on_reference_gramian(c - d * e, rate)
            )
            / (2 * d * np.linalg.norm(W_model))
            for e in np.eye(c.size)
        ]
        predicted.append(np.linalg.norm(grad) * np.max(np.abs(r["closed_loop"].error)))
    assert 0.06 < gaps[1] / gaps[0] < 0.14
    for g, pr in zip(gaps, predicted):
        assert 0.5 < g / pr < 2.0
    assert gaps[1] < 0.05


def test_eq_5_29_far_more_observable_than_karman_gait():
    h = SETUP.model().h
    nu = [
        long_term_gramian(SETUP, DYN, ref)["indices"].nu
        for ref in (optimal_observability_reference(h), karman_gait_reference(h))
    ]
    assert nu[1] / nu[0] > 100.0


def test_empirical_matches_exact_along_closed_loop():
    """Empirical (Eq. 5.28 corrected) vs exact gramian along the Eq. 5.29 loop, O(ε²).

    Eq. 5.29 takes a vortex past the trailing edge (0.5 mm at a sample at 1.5 kg/s,
    2.2 mm at 0.015 kg/s), where the Kutta pressure is singular, so the central
    difference's remainder is ``≈ C (ε D_y / d_TE)²`` (measured C ≈ 3–4 at both
    dampings).  ε is therefore set from the geometry, ``ε D_y = 2 % of d_TE``: the
    remainder is then ≈ 1.6e-3, asserted < 5e-3 at ε/2 and below 10 (ε D_y/d_TE)²
    at ε; halving ε divides it by 4 (±12 %)."""
    h = SETUP.model().h
    ref = optimal_observability_reference(h)
    r = long_term_gramian(SETUP, DYN, ref)
    run = r["closed_loop"]
    ev = long_term_evaluator(SETUP, DYN, SETUP.period)
    x0 = [run.phi[0], run.y_v[0], run.y_dot[0], SETUP.gamma]
    u = run.alpha[: ev.rule.n_intervals, None]
    # the foil-velocity scale 0.01 m/s keeps its perturbation local (1 m/s·ε would move
    # the foil by mm over the run and cross a vortex core along Eq. 5.29)
    sc = [1.0, 0.1, 0.01, 0.05]
    d_te = closest_trailing_edge_approach(SETUP, run)
    eps = 0.02 * d_te / sc[1]
    S = SETUP.output_scale(ev.n_outputs)
    W = ev.exact(x0, u, state_scale=sc, output_scale=S)
    errs = [
        np.linalg.norm(ev.empirical(x0, u, eps=e, state_scale=sc, output_scale=S) - W)
        / np.linalg.norm(W)
        for e in (eps, 0.5 * eps)
    ]
    assert errs[0] < 10 * (eps * sc[1] / d_te) ** 2
    assert errs[1] < 5e-3
    assert 3.5 < errs[0] / errs[1] < 4.5  # O(ε²)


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
    W = ev.exact(
        x0,
        run.alpha[: ev.rule.n_intervals, None],
        state_scale=[1, 0.1, 1, 0.05],
        output_scale=s.output_scale(3),
    )[np.ix_([0, 1, 3], [0, 1, 3])]
    assert np.allclose(M.sum(0), W, rtol=1e-10, atol=0)


def test_path_geometry_matches_flow_model_vortices():
    """The relevant set = the model's vortices within the window, and the pruning is
    exact: every vortex outside it satisfies every distance constraint (any y_v, α)."""
    model = SETUP.model()
    geo = PathGeometry.from_model(
        model,
        wall_half_width=0.125,
        wall_margin=0.01,
        min_sensor_vortex_distance=0.02,
        min_vortex_body_clearance=0.005,
        min_vortex_trailing_edge_distance=0.02,
        alpha_max=0.26,
    )
    rng = np.random.default_rng(4)
    sensors = np.array(geo.zeta_sensors)
    for window in (None, 0.4):
        w = geo.relevance_window if window is None else window
        n_seen = 0
        for phi, y, al in rng.uniform([-7, -0.2, -0.25], [7, 0.1, 0.25], size=(40, 3)):
            zeta, _, _ = model.street_vortices(phi, y, al, n_periods=4)
            mine = [
                (x + 1j * (y + dy)) * np.exp(1j * al)
                for x, dy in geo.relevant_vortices(phi, window)
            ]
            n_seen += len(mine)
            assert all(np.min(np.abs(zeta - q)) < 1e-12 for q in mine)
            x_street = (zeta * np.exp(-1j * al)).real
            near, far = zeta[np.abs(x_street) <= w], zeta[np.abs(x_street) > w]
            assert all(np.min(np.abs(np.array(mine) - q)) < 1e-12 for q in near)
            assert np.all(np.abs(far[:, None] - sensors[None, :]) > geo.min_sensor_vortex_distance)
            assert np.all(np.abs(far - geo.zeta0) > geo.r0 + geo.min_vortex_body_clearance)
            assert np.all(np.abs(far - geo.zeta_te) > geo.min_vortex_trailing_edge_distance)
        assert n_seen > 0
    assert 0.05 < geo.relevance_window < 0.1  # |zeta0| + r0 + 2 cm + 1 mm = 0.066 m


@settings(max_examples=25, deadline=None)
@given(
    A0=st.floats(0.0, 0.15),
    phi0=st.floats(-4, 4),
    off=st.floats(-0.2, 0.1),
    phi=st.floats(-10, 10),
    K=st.integers(1, 4),
)
def test_fourier_reference_matches_sinusoidal_reference(A0, phi0, off, phi, K):
    ref = SinusoidalReference(A0, phi0, off)
    fr = FourierReference(
        FourierPath(K), sinusoid_coefficients(A0, phi0, offset=off, n_harmonics=K)
    )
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
    """Errata E5.3-1/E5.4-3: with b = 15 kg/s the 20 Hz loop cannot follow Eq. 5.29; with
    TRACKABLE_DAMPING it tracks with the sample-and-hold error predicted from Δt alone:
    steady amplitude within 5 % of :func:`zoh_tracking_error_amplitude` (2.13 mm at 20 Hz,
    measured 2.13 mm), and the run's RMS from an on-reference start below its steady
    value E/√2 (the error builds up from zero)."""
    h = SETUP.model().h
    ref = optimal_observability_reference(h)
    printed = long_term_gramian(SETUP, FoilDynamicsParams(b=15.0), ref)
    ours = long_term_gramian(SETUP, DYN, ref)
    assert printed["closed_loop"].saturated_fraction > 0.5
    assert printed["closed_loop"].tail_rms_error(1.0) > 0.05
    assert ours["closed_loop"].saturated_fraction == 0.0
    E = zoh_tracking_error_amplitude(DYN, ref.amplitude, 0.05)
    assert ours["closed_loop"].tail_rms_error(1.0) < E / math.sqrt(2)
    w = phase_rate(DYN)
    long = simulate_closed_loop(
        DYN,
        ref,
        t_final=6 * SETUP.period,
        control_period=0.05,
        x0=(0.0, ref.value(0.0), ref.rate(0.0, w), SETUP.gamma),
    )
    steady = np.max(np.abs(long.error[long.t > 3 * SETUP.period]))
    assert steady == pytest.approx(E, rel=0.05)
    assert steady < 0.05 * ref.amplitude  # tracked: error 2.5 % of the amplitude


def test_saturated_fraction_ignores_commands_within_the_optimiser_tolerance():
    """A command on the limit up to an NLP's constraint tolerance (1e-9 alpha_max) is not
    saturated; one 1 % beyond is (workbench.models.foil.SATURATION_RTOL = 1e-6)."""
    from workbench.models.foil import SATURATION_RTOL

    ref = optimal_observability_reference(SETUP.h)
    run = simulate_closed_loop(DYN, ref, t_final=1.0, x0=(0.0, ref.value(0.0), 0.0, SETUP.gamma))
    a = DYN.alpha_max
    cmd = np.zeros(run.t.size)
    cmd[:4] = [a * (1 + 1e-9), -a * (1 + 1e-9), a * (1 + 0.5 * SATURATION_RTOL), a]
    cmd[4:6] = [a * 1.01, -a * 1.01]
    from dataclasses import replace

    r = replace(run, alpha_command=cmd, alpha=np.clip(cmd, -a, a))
    assert r.saturated_fraction == pytest.approx(2 / run.t.size, rel=1e-12)
