"""Kármán street (Eq. 5.3): spacing ratio, direct vortex sums, potential/velocity consistency."""

import math

import numpy as np
import pytest
from scipy.special import polygamma

from workbench.flow import VON_KARMAN_RATIO, KarmanStreet, ParameterError
from workbench.numeric import Complex

STREET = KarmanStreet(spacing=0.6)


def test_von_karman_ratio():
    # §5.2.5: h = a asinh(1)/pi ≈ 0.2805 a (printed to 4 digits)
    assert VON_KARMAN_RATIO == pytest.approx(0.2805, abs=5e-5)
    assert STREET.h == pytest.approx(0.6 * math.log(1 + math.sqrt(2)) / math.pi, rel=1e-15)


def test_cot_street_equals_direct_sum_of_point_vortices():
    """Independent method: symmetric partial sums of -j g/(2 pi (s - s_k)) over both rows."""
    z_v = complex(0.1, -0.05)
    s = np.array([0.02 + 0.01j, -0.3 + 0.2j, 0.45 - 0.3j])
    ours = STREET.conjugate_velocity(
        Complex.from_complex(s), Complex(z_v.real, z_v.imag), 0.0605
    ).to_numpy()
    N, a = 2000, 0.6
    n = np.arange(-N, N + 1)[:, None]
    pref = -1j * 0.0605 / (2 * math.pi)
    direct = 0.0
    for first, sign in ((z_v, +1.0), (z_v + STREET.offset, -1.0)):
        q = s - first
        # symmetric partial sum; pairs ±n sum to -2q/(n a)^2 + O(n^-4), so the tail is
        # -2q/a^2 * polygamma(1, N + 1) up to O(N^-3) (~1e-11 relative here)
        direct = direct + sign * pref * (
            np.sum(1.0 / (q - n * a), axis=0) - 2 * q / a**2 * polygamma(1, N + 1)
        )
    np.testing.assert_allclose(ours, direct, rtol=1e-9)


def test_velocity_is_the_derivative_of_the_stream_function():
    z_v = Complex(0.05, -0.1)
    x, y = 0.13, 0.07
    h = 1e-6
    psi = lambda x, y: float(STREET.stream_function(Complex(x, y), z_v, 0.0605))
    w = complex(STREET.conjugate_velocity(Complex(x, y), z_v, 0.0605).to_numpy())
    u_fd = (psi(x, y + h) - psi(x, y - h)) / (2 * h)
    v_fd = -(psi(x + h, y) - psi(x - h, y)) / (2 * h)
    assert w.real == pytest.approx(u_fd, rel=1e-7)
    assert -w.imag == pytest.approx(v_fd, rel=1e-7)


def test_primary_vortex_is_anticlockwise():
    """§5.1: the primary vortex is anticlockwise with strength +gamma."""
    z_v = complex(0.0, 0.0)
    r = 1e-3
    s = Complex(r, 0.0)  # just right of the primary vortex
    w = complex(STREET.conjugate_velocity(s, Complex(0.0, 0.0), 0.0605).to_numpy())
    v = -w.imag
    assert v > 0  # upward on the right of the vortex: anticlockwise
    assert v == pytest.approx(0.0605 / (2 * math.pi * r), rel=1e-3)
    assert z_v == 0


def test_invalid_spacing():
    with pytest.raises(ParameterError, match=r"spacing must be > 0 and finite \(got 0\)"):
        KarmanStreet(spacing=0)


def test_street_self_induced_velocity_is_lambs():
    """Independent result (Lamb, Hydrodynamics §156): each vortex of the street moves at
    (gamma / 2a) tanh(pi h / a) against the row direction; = gamma/(2 sqrt 2 a) at von Kármán's h."""
    gamma, z_v = 0.0605, Complex(0.0, 0.0)
    eps = 1e-4
    w = []
    for e in (eps, -eps, 1j * eps, -1j * eps):  # average out the O(eps) remainder
        s = Complex.from_complex(complex(e))
        total = complex(STREET.conjugate_velocity(s, z_v, gamma).to_numpy())
        self_part = -1j * gamma / (2 * math.pi * complex(e))
        w.append(total - self_part)
    w_other = np.mean(w)
    u, v = w_other.real, -w_other.imag
    lamb = STREET.self_induced_speed(gamma)
    assert lamb == pytest.approx(
        gamma / (2 * STREET.spacing) * math.tanh(math.pi * STREET.h / STREET.spacing), rel=1e-15
    )
    assert u == pytest.approx(-lamb, rel=1e-7)
    assert abs(v) < 1e-9 * lamb
    assert lamb == pytest.approx(gamma / (2 * math.sqrt(2) * STREET.spacing), rel=1e-14)
