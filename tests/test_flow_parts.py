"""Parts of the flow model: lifting cylinder (Eqs. 5.1-5.2), Kutta, Bernoulli structure."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.flow import FoilInStreet, VortexCoreWarning
from workbench.flow.circle_theorem import bounded_conjugate_velocity
from workbench.flow.cylinder import lifting_cylinder_conjugate_velocity, uniform_flow_past_cylinder
from workbench.flow.kutta import kutta_circulation
from workbench.flow.pressure import differences_on_gamma_axis, speed_squared_coefficients
from workbench.numeric import Complex

angles = st.floats(-1.0, 1.0)


def test_eq_2_3_is_eq_5_2_at_the_origin():
    zeta = Complex.from_complex(np.array([0.3 + 0.2j, -0.1 - 0.4j]))
    U, r0, gam = 0.15, 0.05, -0.02
    ours = lifting_cylinder_conjugate_velocity(zeta, 0.0, r0, U, 0.0, gam).to_numpy()
    z = zeta.to_numpy()
    eq_2_3 = U - U * r0**2 / z**2 - 1j * gam / (2 * math.pi * z)
    np.testing.assert_allclose(ours, eq_2_3, rtol=1e-14)


@settings(max_examples=60, deadline=None)
@given(angles, st.floats(-0.05, 0.05), st.floats(-0.01, 0.01), st.floats(0.01, 0.2))
def test_uniform_flow_is_the_circle_theorem_of_the_stream(alpha, re0, im0, r0):
    zeta0 = complex(re0, im0)
    zeta = Complex.from_complex(zeta0 + r0 * np.array([1.5 + 0.3j, -2.0 + 1.0j, 0.1 - 3.0j]))
    stream = Complex.polar(0.15, -alpha)
    via_theorem = bounded_conjugate_velocity(lambda q: stream + 0.0 * q, zeta, zeta0, r0).to_numpy()
    np.testing.assert_allclose(
        uniform_flow_past_cylinder(zeta, zeta0, r0, 0.15, alpha).to_numpy(), via_theorem, rtol=1e-13
    )


@settings(max_examples=60, deadline=None)
@given(angles, st.floats(-0.1, 0.1), st.floats(-np.pi, np.pi))
def test_cylinder_is_a_streamline_and_kutta_places_the_stagnation_point(alpha, gam, theta_te):
    zeta0, r0, U = complex(-0.004, 0.001), 0.04, 0.15
    theta = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    wall = Complex.from_complex(zeta0 + r0 * np.exp(1j * theta))
    w = lifting_cylinder_conjugate_velocity(wall, zeta0, r0, U, alpha, gam).to_numpy()
    assert np.max(np.abs((w * np.exp(1j * theta)).real)) < 1e-14  # u_r = 0 (Eq. 5.15)
    te = Complex.from_complex(zeta0 + r0 * np.exp(1j * theta_te))
    g = float(kutta_circulation(uniform_flow_past_cylinder(te, zeta0, r0, U, alpha), r0, theta_te))
    assert g == pytest.approx(4 * math.pi * r0 * U * math.sin(theta_te - alpha), abs=1e-15)
    w_te = complex(lifting_cylinder_conjugate_velocity(te, zeta0, r0, U, alpha, g).to_numpy())
    assert abs(w_te) < 1e-15


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=6, max_size=6), st.floats(-0.2, 0.2))
def test_speed_coefficients_reproduce_the_squared_speed(v, gamma):
    a, b = Complex(v[0], v[1]), Complex(v[2], v[3])
    dz = complex(v[4], v[5]) + 3.0
    c0, c1, c2 = speed_squared_coefficients(a, b, 1.0 / abs(dz) ** 2)
    direct = abs((complex(v[0], v[1]) + gamma * complex(v[2], v[3])) / dz) ** 2
    assert c0 + c1 * gamma + c2 * gamma**2 == pytest.approx(direct, rel=1e-12, abs=1e-15)


def test_gamma_axis_expansion_matches_direct_differences():
    rng = np.random.default_rng(4)
    c0, c1, c2 = rng.normal(size=(3, 5, 7, 4))
    gamma = np.linspace(-0.1, 0.1, 6)
    out = differences_on_gamma_axis(c0, c1, c2, gamma, 1000.0)
    assert out.shape == (5, 7, 6, 3)
    speed2 = (
        c0[..., None, :]
        + c1[..., None, :] * gamma[:, None]
        + c2[..., None, :] * gamma[:, None] ** 2
    )
    p = -0.5 * 1000.0 * speed2
    np.testing.assert_allclose(out, p[..., :-1] - p[..., 1:], rtol=1e-12, atol=1e-12)


def test_model_velocity_is_affine_and_pressure_quadratic_in_gamma():
    model = FoilInStreet()
    z = np.array([0.1 + 0.05j, -0.09 + 0.01j, 0.03 - 0.2j])
    st_ = (0.8, -0.07, 0.1)
    w = [model.conjugate_velocity(z, st_[0], st_[1], g, st_[2]) for g in (0.0, 0.03, 0.06, 0.09)]
    np.testing.assert_allclose(w[2] - 2 * w[1] + w[0], 0.0, atol=1e-15)
    p = np.array(
        [model.sensor_pressures(st_[0], st_[1], g, st_[2]) for g in (0.0, 0.03, 0.06, 0.09)]
    )
    third = p[3] - 3 * p[2] + 3 * p[1] - p[0]
    assert np.max(np.abs(third)) < 1e-11 * np.max(np.abs(p))
    assert np.max(np.abs(p[2] - 2 * p[1] + p[0])) > 1e-3  # genuinely quadratic


def test_measurement_function_is_non_finite_on_a_vortex_core():
    model = FoilInStreet()
    H = model.measurement_function()
    # place the primary vortex exactly on sensor 2 in the circle plane (alpha = 0)
    zeta_s = model.foil.zeta0 + model.foil.r0 * np.exp(1j * model.sensor_angles[1])
    phi = 2 * np.pi * zeta_s.real / model.spacing
    dp = np.asarray(H(x=[phi, zeta_s.imag, 0.06], alpha=0.0)["dp"]).ravel()
    assert not np.all(np.isfinite(dp))
    with pytest.warns(VortexCoreWarning, match="on a vortex core"):
        dp = model.pressure_differences(phi, zeta_s.imag, 0.06, 0.0)
    assert np.isnan(dp[0]) and np.isnan(dp[1]) and np.isfinite(dp[2])  # sensor 2 enters dp_1, dp_2
    with pytest.warns(VortexCoreWarning):
        grid = model.pressure_differences_on_grid([phi, 0.3], [zeta_s.imag], [0.06], 0.0)
    assert np.isnan(grid[0, 0, 0, :2]).all() and np.isfinite(grid[1]).all()


def test_broadcasting_shapes():
    model = FoilInStreet()
    z = np.array([0.2 + 0.1j, -0.2 - 0.1j, 0.0 + 0.3j])
    gamma = np.array([0.02, 0.04])[:, None]
    w = model.conjugate_velocity(z, 0.5, -0.05, gamma, 0.0)
    assert w.shape == (2, 3)
    np.testing.assert_allclose(w[1], model.conjugate_velocity(z, 0.5, -0.05, 0.04, 0.0), rtol=1e-15)
    dp = model.pressure_differences(np.zeros((4, 1)), np.linspace(-0.1, 0, 5), 0.06, 0.02)
    assert dp.shape == (4, 5, 3)


def test_pickles_without_casadi_functions_and_rebuilds_them():
    import pickle

    model = FoilInStreet()
    H = model.measurement_function()
    blob = pickle.dumps(model)
    assert len(blob) < 10_000  # the Functions are not shipped to sweep workers
    again = pickle.loads(blob)
    x = [0.1, -0.05, 0.06]
    np.testing.assert_allclose(
        np.asarray(again.measurement_function()(x=x, alpha=0.02)["dp"]),
        np.asarray(H(x=x, alpha=0.02)["dp"]),
        rtol=1e-15,
    )
