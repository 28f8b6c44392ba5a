"""FoilInStreet invariants (§5.1): streamline, Kutta, far field, circulations, pressures."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.flow import FoilInStreet, ParameterError, VortexCoreWarning
from workbench.flow.kutta import solve_kutta_numerically

MODEL = FoilInStreet()
GAMMA = 0.0605  # §5.5.1
RNG_SEED = 20190101


def random_states(n, seed=RNG_SEED, min_clearance=0.03):
    """States whose street vortices stay at least ``min_clearance`` m from the foil surface."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        phi = rng.uniform(-np.pi, np.pi)
        y_v = rng.uniform(-0.3, 0.15)
        gamma = rng.uniform(-0.1, 0.1)
        alpha = rng.uniform(-0.3, 0.3)
        _, z, _ = MODEL.street_vortices(phi, y_v, alpha)
        surf = MODEL.surface(400)
        if (
            MODEL.clearance(phi, y_v, alpha) > min_clearance
            and np.min(np.abs(z[:, None] - surf[None, :])) > min_clearance
        ):
            out.append((phi, y_v, gamma, alpha))
    return out


def unit_tangent(model, theta):
    f = model.foil
    zeta = f.zeta0 + f.r0 * np.exp(1j * theta)
    dz = (1 - f.c**2 / zeta**2) * 1j * f.r0 * np.exp(1j * theta)
    return dz / np.abs(dz)


@pytest.mark.parametrize("state", random_states(8))
def test_foil_surface_is_a_streamline(state):
    """Normal velocity / U < 1e-9 at 200 surface points (issue 4 invariant)."""
    z = MODEL.surface(200)
    theta = 2 * np.pi * np.arange(200) / 200
    w = MODEL.conjugate_velocity(z, *state)
    t = unit_tangent(MODEL, theta[1:])  # the tangent is undefined at the cusp (theta = 0)
    normal = (w[1:] * t).imag  # Im(W dz/|dz|) = normal velocity
    assert np.max(np.abs(normal)) / MODEL.U < 1e-9
    assert np.all(np.isfinite(w))  # includes the trailing edge (Kutta limit)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(0.12, 0.5),
    st.floats(-0.1, 0.1),
    st.floats(-0.3, 0.3),
    st.floats(0.05, 0.3),
    st.floats(0.005, 0.04),
)
def test_streamline_for_any_geometry(phi, y_v, gamma, alpha, chord, t_frac_chord):
    model = FoilInStreet(chord=chord, thickness=t_frac_chord * chord * 4, U=0.2, spacing=0.8)
    theta = np.linspace(0.05, 2 * np.pi - 0.05, 50)
    zeta = model.foil.zeta0 + model.foil.r0 * np.exp(1j * theta)
    wt = model.conjugate_velocity_circle_plane(zeta, phi, y_v, gamma, alpha)
    u_r = (wt * np.exp(1j * theta)).real
    assert np.max(np.abs(u_r)) / model.U < 1e-9


@pytest.mark.parametrize("state", random_states(6, seed=3))
def test_kutta_condition_and_closed_form_vs_numerical_root(state):
    f = MODEL.foil
    wt_te = MODEL.conjugate_velocity_circle_plane(f.zeta_te, *state)
    assert abs(wt_te) / MODEL.U < 1e-12  # stagnation point at the trailing edge

    phi, y_v, gamma, alpha = state
    gamma_c = MODEL.circulation(*state)
    gamma_c0 = float(MODEL.circulation(phi, y_v, gamma, alpha))
    wt_without = MODEL.conjugate_velocity_circle_plane(f.zeta_te, *state) + 1j * gamma_c0 / (
        2 * math.pi * (f.zeta_te - f.zeta0)
    )

    def u_theta(gam):  # Eq. 5.15 at the trailing edge, theta_TE = 0
        w = wt_without - 1j * gam / (2 * math.pi * (f.zeta_te - f.zeta0))
        return -(w * np.exp(1j * f.theta_te)).imag

    res = solve_kutta_numerically(u_theta, scale=0.01)
    assert res.success and res.status == "converged"
    assert res.residual < 1e-15
    assert float(gamma_c) == pytest.approx(res.circulation, rel=1e-12, abs=1e-16)


def eq_5_16_as_printed(model, phi, y_v, gamma, alpha):
    """Eq. 5.16 transcribed literally (theta0 = -alpha), in the street sign of Eq. 5.3 (+j gamma)."""
    f, a, h = model.foil, model.spacing, model.h
    th0 = -alpha
    zeta_v = (a * phi / (2 * np.pi) + 1j * y_v) * np.exp(1j * alpha)
    z0, r0, e = f.zeta0, f.r0, np.exp
    cot = lambda x: np.cos(x) / np.sin(x)
    k = np.pi / a
    A1 = e(1j * (alpha - 2 * th0)) * cot(
        k * e(1j * alpha) * (np.conj(z0) - np.conj(zeta_v) + r0 * e(-1j * th0))
    )
    A2 = e(-1j * alpha) * cot(
        k * (a / 2 + 1j * h - e(-1j * alpha) * (z0 - zeta_v + r0 * e(1j * th0)))
    )
    A3 = e(-1j * alpha) * cot(k * e(-1j * alpha) * (z0 - zeta_v + r0 * e(1j * th0)))
    A4 = e(1j * (alpha - 2 * th0)) * cot(
        k * (-a / 2 + 1j * h + e(1j * alpha) * (np.conj(z0) - np.conj(zeta_v) + r0 * e(-1j * th0)))
    )
    return (
        2
        * r0
        * np.pi
        * (
            (1j * gamma * e(1j * th0) / (2 * a) * (A1 + A2 + A3 - A4)).imag
            + 2 * model.U * np.sin(th0)
        )
    )


def test_eq_5_16_as_printed_vs_corrected():
    """Erratum evidence: printed theta0 = -alpha is right only for the uniform-flow part."""
    phi, y_v = 0.7, -0.08
    for alpha in (0.0, 0.15):
        # gamma = 0: printed and corrected agree (classical Joukowski value)
        assert eq_5_16_as_printed(MODEL, phi, y_v, 0.0, alpha) == pytest.approx(
            float(MODEL.circulation(phi, y_v, 0.0, alpha)), rel=1e-12, abs=1e-18
        )
    # alpha = 0 with the printed street sign: ours with -gamma equals the printed form
    assert eq_5_16_as_printed(MODEL, phi, y_v, GAMMA, 0.0) == pytest.approx(
        float(MODEL.circulation(phi, y_v, -GAMMA, 0.0)), rel=1e-12
    )
    # alpha != 0: the printed street terms are evaluated off the trailing edge
    printed = eq_5_16_as_printed(MODEL, phi, y_v, GAMMA, 0.15)
    ours = float(MODEL.circulation(phi, y_v, -GAMMA, 0.15))
    assert abs(printed - ours) > 1e-3 * abs(ours)


@pytest.mark.parametrize("alpha", [-0.2, 0.0, 0.05, 0.3])
def test_zero_street_gives_classical_joukowski_circulation(alpha):
    gam = float(MODEL.circulation(1.0, -0.1, 0.0, alpha))
    assert gam == pytest.approx(
        -4 * math.pi * MODEL.U * MODEL.foil.r0 * math.sin(alpha), rel=1e-13, abs=1e-18
    )


def test_far_field_tends_to_freestream_with_bound_vortex_decay():
    """Far from foil and street: W -> U e^{-j alpha}, W - W_inf = -j Gamma_C/(2 pi z) + O(1/z^2).

    The street's own velocity decays like exp(-2 pi |y|/a) away from its rows and its
    images carry no net circulation, so the bound vortex dominates, then the dipoles.
    """
    phi, y_v, gamma, alpha = 0.4, -0.05, GAMMA, 0.12
    gam_c = float(MODEL.circulation(phi, y_v, gamma, alpha))
    w_inf = MODEL.U * np.exp(-1j * alpha)
    errs, second = [], []
    for r in (5.0, 10.0, 20.0, 40.0, 80.0):
        z = r * np.exp(1j * (np.pi / 2 - alpha + 0.3))  # far above the street
        w = complex(MODEL.conjugate_velocity(z, phi, y_v, gamma, alpha))
        errs.append(abs(w - w_inf) / MODEL.U)
        second.append(abs(w - w_inf + 1j * gam_c / (2 * np.pi * z)) * r**2)
    assert errs[-1] < 2e-4 and all(e1 > e2 for e1, e2 in zip(errs, errs[1:]))
    # the remainder is O(1/r^2): r^2 * remainder settles to a constant
    np.testing.assert_allclose(second[2:], second[-1], rtol=0.05)


def contour_circulation(model, centre, radius, state, n=256):
    """Real part of the contour integral of W dz (trapezoid, spectrally accurate)."""
    t = 2 * np.pi * np.arange(n) / n
    z = centre + radius * np.exp(1j * t)
    w = model.conjugate_velocity(z, *state)
    dz = 1j * radius * np.exp(1j * t) * (2 * np.pi / n)
    return np.sum(w * dz)


@pytest.mark.parametrize("state", [(0.4, -0.05, GAMMA, 0.12), (2.5, 0.1, -0.04, -0.2)])
def test_each_street_vortex_has_circulation_plus_minus_gamma(state):
    phi, y_v, gamma, alpha = state
    zeta_k, z_k, sign = MODEL.street_vortices(phi, y_v, alpha, n_periods=1)
    for zk, sk, zetak in zip(z_k, sign, zeta_k):
        if abs(zetak - MODEL.foil.zeta0) < MODEL.foil.r0 + 0.02:
            continue
        val = contour_circulation(MODEL, zk, 0.004, state)
        assert val.real == pytest.approx(sk * gamma, rel=1e-10)
        assert abs(val.imag) < 1e-10 * abs(gamma)  # no source: zero net flux


def test_circulation_around_the_foil_is_gamma_c():
    state = (0.4, 0.35, GAMMA, 0.12)  # street well clear of a 0.12 m circle
    val = contour_circulation(MODEL, 0.0, 0.12, state, n=512)
    assert val.real == pytest.approx(float(MODEL.circulation(*state)), rel=1e-9)
    assert abs(val.imag) < 1e-12


def test_vortex_inside_the_circle_is_reported():
    """phi ~ pi, y_v ~ -h: a second-row vortex sits inside the circle; the map would send it
    outside the foil, so its foil-plane image is NaN and the clearance is negative."""
    phi, y_v, alpha = np.pi - 0.05, -MODEL.h + 0.003, 0.0
    zeta, z, _ = MODEL.street_vortices(phi, y_v, alpha, n_periods=1)
    inside = np.abs(zeta - MODEL.foil.zeta0) < MODEL.foil.r0
    assert inside.sum() == 1 and np.isnan(z[inside]).all()
    assert MODEL.clearance(phi, y_v, alpha) < 0
    # the surface is still a streamline, but the bound circulation no longer equals the
    # circulation about the foil: the inside vortex's image lies in the flow
    gam_c = float(MODEL.circulation(phi, y_v, GAMMA, alpha))
    val = contour_circulation(
        MODEL, 0.0, 0.6 * MODEL.foil.measured_chord, (phi, y_v, GAMMA, alpha), n=1024
    )
    assert abs(val.real - gam_c) > 0.5 * GAMMA


def test_stagnation_pressure_without_street():
    z = MODEL.surface(4000)
    p = MODEL.pressure(z, 0.0, 0.0, 0.0, 0.0)
    assert np.max(p) == pytest.approx(0.5 * MODEL.rho * MODEL.U**2, rel=1e-5)
    assert float(MODEL.pressure(1e3 + 1e3j, 0.0, 0.0, 0.0, 0.0)) == pytest.approx(0.0, abs=1e-6)


def test_mirror_symmetry():
    """At alpha = 0, reflecting the flow in the chord maps (phi, y_v) to (phi + pi, -(y_v + h))."""
    phi, y_v, gamma = 0.9, -0.04, GAMMA
    p = MODEL.sensor_pressures(phi, y_v, gamma, 0.0)
    p_m = MODEL.sensor_pressures(phi + np.pi, -(y_v + MODEL.h), gamma, 0.0)
    np.testing.assert_allclose(p, p_m[::-1], rtol=1e-11)
    z = np.array([0.1 + 0.05j, -0.2 + 0.3j])
    w = MODEL.conjugate_velocity(z, phi, y_v, gamma, 0.0)
    w_m = MODEL.conjugate_velocity(np.conj(z), phi + np.pi, -(y_v + MODEL.h), gamma, 0.0)
    np.testing.assert_allclose(w, np.conj(w_m), rtol=1e-12)


def test_sensor_pressure_paths_agree():
    """Sensor pressures: coefficient path (circle plane) vs inverse-map path (foil plane)."""
    for state in random_states(4, seed=11):
        dp = MODEL.pressure_differences(*state)
        p = MODEL.pressure(MODEL.sensors, *state)
        np.testing.assert_allclose(dp, p[:-1] - p[1:], rtol=1e-9, atol=1e-10)


def test_casadi_measurement_and_jacobian():
    H = MODEL.measurement_function()
    J = MODEL.measurement_jacobian_function()
    assert H.name_in() == ["x", "alpha"] and H.name_out() == ["dp"]
    assert J.name_out() == ["dp", "dp_dx"]
    for phi, y_v, gamma, alpha in random_states(4, seed=5):
        x = np.array([phi, y_v, gamma])
        dp = np.asarray(H(x=x, alpha=alpha)["dp"]).ravel()
        np.testing.assert_allclose(
            dp, MODEL.pressure_differences(phi, y_v, gamma, alpha), rtol=1e-12, atol=1e-12
        )
        jac = np.asarray(J(x=x, alpha=alpha)["dp_dx"])
        fd = np.empty_like(jac)
        for k, hk in enumerate(
            (1e-6, 1e-7, 1e-7)
        ):  # central differences, steps ~ 1e-5 of the scales
            e = np.zeros(3)
            e[k] = hk
            fd[:, k] = (
                MODEL.pressure_differences(*(x + e), alpha)
                - MODEL.pressure_differences(*(x - e), alpha)
            ) / (2 * hk)
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(jac)))


def test_casadi_velocity_function_matches_numpy():
    W = MODEL.conjugate_velocity_function()
    z = 0.12 - 0.03j
    state = (0.4, -0.05, GAMMA, 0.12)
    out = W(z_re=z.real, z_im=z.imag, phi=state[0], y_v=state[1], gamma=state[2], alpha=state[3])
    w = complex(MODEL.conjugate_velocity(z, *state))
    assert float(out["u"]) == pytest.approx(w.real, rel=1e-13)
    assert float(out["v"]) == pytest.approx(-w.imag, rel=1e-13)
    G = MODEL.circulation_function()
    assert float(G(x=state[:3], alpha=state[3])["Gamma_C"]) == pytest.approx(
        float(MODEL.circulation(*state)), rel=1e-13
    )


def test_grid_equals_pointwise():
    phi = np.linspace(-np.pi, np.pi, 7, endpoint=False)
    y_v = np.linspace(-0.2, 0.05, 5)
    gamma = np.linspace(0.02, 0.1, 4)
    grid = MODEL.pressure_differences_on_grid(phi, y_v, gamma, 0.07)
    assert grid.shape == (7, 5, 4, MODEL.n_measurements)
    H = MODEL.measurement_function()
    for i, j, k in [(0, 0, 0), (3, 2, 1), (6, 4, 3), (2, 1, 2)]:
        ref = np.asarray(H(x=[phi[i], y_v[j], gamma[k]], alpha=0.07)["dp"]).ravel()
        np.testing.assert_allclose(grid[i, j, k], ref, rtol=1e-10, atol=1e-10)
    full = MODEL.pressure_differences(
        phi[:, None, None], y_v[None, :, None], gamma[None, None, :], 0.07
    )
    np.testing.assert_allclose(grid, full, rtol=1e-10, atol=1e-10)


def test_vortex_core_is_flagged_non_finite():
    phi, y_v, alpha = 0.0, 0.25, 0.1
    _, z_k, _ = MODEL.street_vortices(phi, y_v, alpha, n_periods=0)
    # the foil-plane point whose circle-plane image is the primary vortex
    with pytest.warns(VortexCoreWarning, match="vortex core"):
        w = MODEL.conjugate_velocity(np.array([z_k[0], 0.3 + 0.0j]), phi, y_v, GAMMA, alpha)
    assert np.isnan(w[0]) and np.isfinite(w[1])


def test_inputs_rejected_with_clear_messages():
    with pytest.raises(ParameterError, match=r"lies inside the foil \(\|zeta - zeta0\|/r0 = "):
        MODEL.conjugate_velocity(0.0 + 0.0j, 0.0, -0.1, GAMMA, 0.0)
    with pytest.raises(ParameterError, match=r"sensors\[1\] = .* is not on the foil surface"):
        FoilInStreet(sensors=[MODEL.sensors[0], MODEL.sensors[1] + 0.01])
    with pytest.raises(ParameterError, match=r"sensors\[1\] is at the trailing-edge cusp"):
        FoilInStreet(sensors=[MODEL.sensors[0], MODEL.surface(8)[0]])
    with pytest.raises(ParameterError, match=r"at least 2"):
        FoilInStreet(sensors=[MODEL.sensors[0]])
    with pytest.raises(
        ParameterError, match=r"U must be > 0 and finite \(got -0.15\); U is the freestream speed"
    ):
        FoilInStreet(U=-0.15)
    with pytest.raises(ParameterError, match=r"U must be a real number \(got '0.15'\)"):
        FoilInStreet(U="0.15")
    with pytest.raises(ParameterError, match=r"rho must be > 0 and finite \(got 0.0\)"):
        FoilInStreet(rho=0.0)
    with pytest.raises(ParameterError, match=r"gamma must be finite \(got nan\)"):
        MODEL.pressure_differences(0.0, 0.0, float("nan"), 0.0)
    with pytest.raises(ParameterError, match=r"alpha must be a scalar"):
        MODEL.pressure_differences_on_grid([0.0], [0.0], [0.06], [0.0, 0.1])


def test_custom_sensor_layout_roundtrip():
    surf = MODEL.surface(64)
    model = FoilInStreet(sensors=surf[[20, 25, 30]])
    np.testing.assert_allclose(model.sensors, surf[[20, 25, 30]], atol=1e-15)
    assert model.n_measurements == 2
    xy = np.column_stack([surf[[20, 25]].real, surf[[20, 25]].imag])
    assert FoilInStreet(sensors=xy).n_sensors == 2


def test_trailing_edge_limit_is_continuous():
    state = (0.4, -0.05, GAMMA, 0.12)
    theta = np.array([0.0, 1e-3, -1e-3])
    f = MODEL.foil
    zeta = f.zeta0 + f.r0 * np.exp(1j * theta)
    z = zeta + f.c**2 / zeta
    w = MODEL.conjugate_velocity(z, *state)
    assert abs(w[0] - 0.5 * (w[1] + w[2])) < 1e-5 * abs(w[0])
    assert np.all(np.isfinite(w))


def test_eq_5_7_as_printed_breaks_the_streamline():
    """Erratum evidence: Eq. 5.7 drops the chain-rule factor -r0^2/(zeta - zeta0)^2 of the images."""
    from workbench.flow.circle_theorem import reflect_in_circle
    from workbench.numeric import Complex

    f = MODEL.foil
    phi, y_v, gamma, alpha = 0.4, -0.05, GAMMA, 0.12
    theta = 2 * np.pi * np.arange(1, 200) / 200
    zeta = Complex.from_complex(f.zeta0 + f.r0 * np.exp(1j * theta))
    rot = Complex.polar(1.0, -alpha)
    z_v = Complex(MODEL.street.x_v(phi), y_v)

    def unbounded(q):
        return MODEL.street.conjugate_velocity(q * rot, z_v, gamma) * rot

    image = reflect_in_circle(zeta, f.zeta0, f.r0).conj()
    printed = (unbounded(zeta) - unbounded(image).conj()).to_numpy()
    u_r = (printed * np.exp(1j * theta)).real
    assert np.max(np.abs(u_r)) / MODEL.U > 1.0  # O(1) flow through the cylinder wall
    ours = MODEL.conjugate_velocity_circle_plane(zeta.to_numpy(), phi, y_v, gamma, alpha)
    assert np.max(np.abs((ours * np.exp(1j * theta)).real)) / MODEL.U < 1e-12


@pytest.mark.parametrize("alpha", [0.05, 0.2])
def test_surface_pressure_force_is_kutta_joukowski_lift(alpha):
    """Cross-method check (gamma = 0, steady): integrating Bernoulli pressure over the foil
    gives lift -rho U Gamma_C and zero drag (d'Alembert); trapezoid in theta converges
    spectrally because p(theta) and dz/dtheta are smooth (Kutta makes the cusp harmless)."""
    f = MODEL.foil
    n = 2048
    theta = 2 * np.pi * np.arange(n) / n
    zeta = f.zeta0 + f.r0 * np.exp(1j * theta)
    z = zeta + f.c**2 / zeta
    dz = (1 - f.c**2 / zeta**2) * 1j * f.r0 * np.exp(1j * theta) * (2 * np.pi / n)
    p = MODEL.pressure(z, 0.0, 0.0, 0.0, alpha)
    force = 1j * np.sum(p * dz)  # F = -∮ p n ds with n ds = -j dz (anticlockwise contour)
    e_flow = np.exp(1j * alpha)  # freestream direction in the foil frame
    drag = (force * np.conj(e_flow)).real
    lift = (force * np.conj(1j * e_flow)).real
    gam_c = float(MODEL.circulation(0.0, 0.0, 0.0, alpha))
    assert lift == pytest.approx(-MODEL.rho * MODEL.U * gam_c, rel=1e-9)
    assert abs(drag) < 1e-9 * abs(lift)


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-0.4, 0.3),
    st.floats(-0.1, 0.1),
    st.floats(-0.3, 0.3),
    st.floats(0.08, 0.3),
    st.floats(0.03, 0.25),
    st.floats(0.3, 1.2),
)
def test_foil_plane_streamline_for_any_geometry_and_state(
    phi, y_v, gamma, alpha, chord, t_over_c, a
):
    from hypothesis import assume

    model = FoilInStreet(chord=chord, thickness=t_over_c * chord, U=0.12, spacing=a)
    assume(model.clearance(phi, y_v, alpha) > 0.05 * chord)
    n = 200
    theta = 2 * np.pi * np.arange(1, n) / n
    w = model.conjugate_velocity(model.surface(n)[1:], phi, y_v, gamma, alpha)
    normal = (w * unit_tangent(model, theta)).imag
    # velocities near a close vortex can be large: measure against the local speed scale too
    assert np.max(np.abs(normal)) < 1e-9 * max(model.U, np.max(np.abs(w)))


@pytest.mark.slow
def test_streamline_kutta_and_vortex_circulation_dense():
    """Slow: 300 random states, all invariants at once (the default run uses a handful)."""
    f = MODEL.foil
    z = MODEL.surface(200)
    theta = 2 * np.pi * np.arange(200) / 200
    t = unit_tangent(MODEL, theta[1:])
    worst = [0.0, 0.0, 0.0]
    for state in random_states(300, seed=99):
        w = MODEL.conjugate_velocity(z, *state)
        worst[0] = max(worst[0], np.max(np.abs((w[1:] * t).imag)) / MODEL.U)
        worst[1] = max(
            worst[1],
            abs(complex(MODEL.conjugate_velocity_circle_plane(f.zeta_te, *state))) / MODEL.U,
        )
        zeta_k, z_k, sign = MODEL.street_vortices(state[0], state[1], state[3], n_periods=0)
        for zk, sk, zetak in zip(z_k, sign, zeta_k):
            if abs(zetak - f.zeta0) > f.r0 + 0.03:
                val = contour_circulation(MODEL, zk, 0.004, state)
                worst[2] = max(worst[2], abs(val.real - sk * state[2]) / abs(state[2]))
    assert worst[0] < 1e-9 and worst[1] < 1e-12 and worst[2] < 1e-9
