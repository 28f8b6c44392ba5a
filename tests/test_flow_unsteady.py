"""Size of the neglected unsteady Bernoulli term (workbench.flow.unsteady)."""

import math

import numpy as np
import pytest

from workbench.flow import FoilInStreet
from workbench.flow.unsteady import sensor_potential_differences, unsteady_pressure_differences

MODEL = FoilInStreet()


@pytest.mark.parametrize("alpha", [0.0, 0.15])
def test_potential_differences_match_the_lifting_cylinder_potential(alpha):
    """gamma = 0: Phi = Re F_C of Eq. 5.1, whose log term is Gamma theta/(2 pi) along the front arc."""
    f = MODEL.foil
    dphi = sensor_potential_differences(MODEL, 0.3, -0.1, 0.0, alpha)
    gam = float(MODEL.circulation(0.3, -0.1, 0.0, alpha))
    th = MODEL.sensor_angles
    rel = f.r0 * np.exp(1j * th)
    rot = np.exp(-1j * alpha)
    phi_exact = (MODEL.U * rel * rot + MODEL.U * f.r0**2 * np.conj(rot) / rel).real + gam * th / (
        2 * math.pi
    )
    np.testing.assert_allclose(dphi, phi_exact[:-1] - phi_exact[1:], rtol=1e-12, atol=1e-15)


def test_quadrature_converges_with_a_street():
    state = (0.7, -0.06, 0.0605, 0.08)
    coarse = sensor_potential_differences(MODEL, *state, n_nodes=32)
    fine = sensor_potential_differences(MODEL, *state, n_nodes=256)
    np.testing.assert_allclose(coarse, fine, rtol=1e-10, atol=1e-14)


def test_no_street_no_unsteady_term_and_size_with_a_street():
    w = 2 * math.pi * MODEL.U / MODEL.spacing
    zero = unsteady_pressure_differences(MODEL, 0.3, -0.1, 0.0, 0.05, phi_dot=w, y_v_dot=0.05)
    assert np.max(np.abs(zero)) < 1e-6
    # a street a few centimetres from the sensors: the neglected term is comparable to the signal
    state = (np.pi / 2, 0.05, 0.0605, 0.1)
    unsteady = unsteady_pressure_differences(MODEL, *state, phi_dot=w)
    steady = MODEL.pressure_differences(*state)
    assert np.max(np.abs(unsteady)) > 0.1 * np.max(np.abs(steady))
    # central differences: halving the step changes nothing at the 1e-6 level
    finer = unsteady_pressure_differences(MODEL, *state, phi_dot=w, dphi=5e-6, dy=5e-7)
    np.testing.assert_allclose(unsteady, finer, rtol=1e-5, atol=1e-8)


def test_unsteady_bernoulli_sign_by_galilean_invariance():
    """Without a foil, the street is steady in its own frame: the lab-frame unsteady Bernoulli
    difference -rho d/dt(dPhi) - rho/2 d|W|^2 (with d/dt = phi' d/dphi, as in the module) must equal
    the co-moving steady difference -rho/2 d|w_street|^2.  Dropping d/dt (Eq. 5.17) errs at first order."""
    from workbench.numeric import Complex

    street, U = MODEL.street, MODEL.U
    w_rate = 2 * math.pi * U / street.spacing
    p1, p2 = 0.05 + 0.02j, -0.04 + 0.07j
    x, wts = np.polynomial.legendre.leggauss(64)

    def potential_difference(phi):  # Phi(p1) - Phi(p2) of U s + street, along the straight segment
        s = 0.5 * (p1 + p2) + 0.5 * (p1 - p2) * x
        z_v = Complex(street.x_v(phi), -0.03)
        w = U + street.conjugate_velocity(Complex.from_complex(s), z_v, 0.0605).to_numpy()
        return float(np.sum((w * 0.5 * (p1 - p2)).real * wts))

    def speed2(p, phi):
        z_v = Complex(street.x_v(phi), -0.03)
        return (
            abs(
                U
                + complex(
                    street.conjugate_velocity(Complex.from_complex(p), z_v, 0.0605).to_numpy()
                )
            )
            ** 2
        )

    def street_speed2(p, phi):
        z_v = Complex(street.x_v(phi), -0.03)
        return (
            abs(complex(street.conjugate_velocity(Complex.from_complex(p), z_v, 0.0605).to_numpy()))
            ** 2
        )

    phi, h, rho = 0.4, 1e-5, 1000.0
    dphi_dt = w_rate * (potential_difference(phi + h) - potential_difference(phi - h)) / (2 * h)
    lab_unsteady = -rho * dphi_dt - 0.5 * rho * (speed2(p1, phi) - speed2(p2, phi))
    co_moving = -0.5 * rho * (street_speed2(p1, phi) - street_speed2(p2, phi))
    quasi_steady = -0.5 * rho * (speed2(p1, phi) - speed2(p2, phi))
    assert lab_unsteady == pytest.approx(co_moving, rel=1e-7)
    assert abs(quasi_steady - co_moving) > 0.3 * abs(co_moving)
