"""Extension: the oncoming flow relative to a heaving foil (y_v_dot != 0).

The dissertation's measurement model ignores the foil's own cross-stream
velocity; with ``y_v_dot`` the oncoming flow in frame A is ``U + j y_v_dot``.
"""

import math

import numpy as np
import pytest

from workbench.flow import FoilInStreet

MODEL = FoilInStreet()
STATE = (0.7, -0.06, 0.0605, 0.08)


def test_zero_heave_is_the_dissertation_model():
    np.testing.assert_array_equal(
        MODEL.pressure_differences(*STATE, y_v_dot=0.0), MODEL.pressure_differences(*STATE)
    )


@pytest.mark.parametrize("y_dot", [-0.13, 0.05, 0.13])
def test_without_street_heave_is_a_rotated_faster_stream(y_dot):
    """gamma = 0: heave (alpha, y_dot) == a foil at rest in U_rel = |U + j y_dot| at alpha + atan(y_dot/U)."""
    alpha = 0.08
    u_rel = math.hypot(MODEL.U, y_dot)
    other = FoilInStreet(U=u_rel)
    alpha_eff = alpha + math.atan2(y_dot, MODEL.U)
    np.testing.assert_allclose(
        MODEL.sensor_pressures(0.3, -0.1, 0.0, alpha, y_v_dot=y_dot),
        other.sensor_pressures(0.3, -0.1, 0.0, alpha_eff),
        rtol=1e-12,
    )
    assert float(MODEL.circulation(0.3, -0.1, 0.0, alpha, y_v_dot=y_dot)) == pytest.approx(
        -4 * math.pi * u_rel * MODEL.foil.r0 * math.sin(alpha_eff), rel=1e-12
    )


@pytest.mark.parametrize("y_dot", [-0.1, 0.12])
def test_heave_keeps_the_streamline_and_the_kutta_condition(y_dot):
    f = MODEL.foil
    theta = 2 * np.pi * np.arange(1, 200) / 200
    zeta = f.zeta0 + f.r0 * np.exp(1j * theta)
    w = MODEL.conjugate_velocity_circle_plane(zeta, *STATE, y_v_dot=y_dot)
    assert np.max(np.abs((w * np.exp(1j * theta)).real)) / MODEL.U < 1e-12
    assert (
        abs(complex(MODEL.conjugate_velocity_circle_plane(f.zeta_te, *STATE, y_v_dot=y_dot)))
        < 1e-15
    )


def test_heave_measurement_function_and_jacobian():
    H = MODEL.measurement_function(heave=True)
    J = MODEL.measurement_jacobian_function(heave=True)
    assert H.name_in() == ["x", "alpha", "y_v_dot"]
    x = np.array(STATE[:3])
    for y_dot in (0.0, 0.1):
        dp = np.asarray(H(x=x, alpha=STATE[3], y_v_dot=y_dot)["dp"]).ravel()
        np.testing.assert_allclose(
            dp, MODEL.pressure_differences(*STATE, y_v_dot=y_dot), rtol=1e-12
        )
    jac = np.asarray(J(x=x, alpha=STATE[3], y_v_dot=0.1)["dp_dx"])
    fd = np.empty_like(jac)
    for k, hk in enumerate((1e-6, 1e-7, 1e-7)):
        e = np.zeros(3)
        e[k] = hk
        fd[:, k] = (
            MODEL.pressure_differences(*(x + e), STATE[3], y_v_dot=0.1)
            - MODEL.pressure_differences(*(x - e), STATE[3], y_v_dot=0.1)
        ) / (2 * hk)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(jac)))


def test_heave_grid_and_foil_plane_paths_agree():
    phi = np.linspace(-np.pi, np.pi, 5, endpoint=False)
    y_v = np.linspace(-0.2, 0.05, 4)
    gamma = np.array([0.03, 0.06])
    grid = MODEL.pressure_differences_on_grid(phi, y_v, gamma, 0.05, y_v_dot=-0.08)
    full = MODEL.pressure_differences(
        phi[:, None, None], y_v[None, :, None], gamma[None, None, :], 0.05, y_v_dot=-0.08
    )
    np.testing.assert_allclose(grid, full, rtol=1e-10, atol=1e-10)
    p = MODEL.pressure(MODEL.sensors, *STATE, y_v_dot=0.09)
    np.testing.assert_allclose(
        MODEL.pressure_differences(*STATE, y_v_dot=0.09), p[:-1] - p[1:], rtol=1e-9, atol=1e-10
    )


def test_heave_effect_is_large_during_tracking():
    """Finding: at the y_v rates of Eq. 5.29 tracking (|y_v'| up to (h/2) 2 pi U/a = 0.13 m/s) the
    ignored heave changes the pressure differences by O(1) of their size."""
    y_dot = 0.5 * MODEL.h * 2 * math.pi * MODEL.U / MODEL.spacing
    base = MODEL.pressure_differences(*STATE)
    heave = MODEL.pressure_differences(*STATE, y_v_dot=y_dot)
    assert np.max(np.abs(heave - base)) > 0.5 * np.max(np.abs(base))
