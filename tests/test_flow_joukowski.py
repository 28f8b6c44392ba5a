"""Joukowski map, its inverse (Eq. 5.14 corrected) and the foil geometry (Eqs. 5.10-5.12)."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.flow import JoukowskiFoil, ParameterError
from workbench.numeric import Complex

FOIL = JoukowskiFoil(chord=0.15, thickness=0.02)


def test_geometry_eqs_5_11_5_12():
    c, eps = 0.15 / 4, 0.02 / (3 * math.sqrt(3))
    assert FOIL.c == pytest.approx(c, rel=1e-15)
    assert FOIL.zeta0 == pytest.approx(-eps, rel=1e-15)
    assert FOIL.r0 == pytest.approx(c + eps, rel=1e-15)
    # the circle passes through the critical point zeta = c: the trailing edge is a cusp at z = 2c
    assert FOIL.zeta0 + FOIL.r0 == pytest.approx(c, rel=1e-15)
    assert abs(complex(FOIL.dz_dzeta(Complex(FOIL.zeta_te, 0.0)).to_numpy())) < 1e-15


def test_thin_foil_thickness_relation_converges():
    # Eq. 5.12 is first order in t/l: the mapped thickness approaches the nominal one as t/l -> 0
    errs = []
    for t in (0.02, 0.005, 0.00125):
        foil = JoukowskiFoil(chord=0.15, thickness=t)
        errs.append(abs(foil.measured_thickness() / t - 1.0))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.01
    assert FOIL.measured_thickness() == pytest.approx(0.018257, rel=1e-3)  # documented value


exterior = st.tuples(st.floats(1.0 + 1e-6, 30.0), st.floats(-math.pi, math.pi))


@settings(max_examples=200, deadline=None)
@given(exterior)
def test_inverse_of_forward_is_identity_outside_the_circle(p):
    ratio, theta = p
    zeta = (
        FOIL.circle_point(theta)
        if ratio == 1.0
        else FOIL.zeta0 + Complex.polar(ratio * FOIL.r0, theta)
    )
    z = FOIL.to_foil_plane(zeta)
    back = FOIL.to_circle_plane(z)
    err = abs(complex(back.to_numpy()) - complex(zeta.to_numpy()))
    # a rounding error eps|z| in z becomes eps|z|/|dz/dzeta| in zeta: large near the cusp
    cond = 1.0 / abs(complex(FOIL.dz_dzeta(zeta).to_numpy()))
    assert err <= 2e-15 * cond * abs(complex(z.to_numpy())) + 1e-16


@settings(max_examples=200, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_forward_of_inverse_is_identity_and_exterior_root(x, y):
    z = Complex(x, y)
    zeta = FOIL.to_circle_plane(z)
    assert (
        abs(complex(FOIL.to_foil_plane(zeta).to_numpy()) - complex(x, y))
        < 1e-14 * (1 + math.hypot(x, y)) + 1e-16
    )
    assert float(zeta.abs()) >= FOIL.c * (1 - 1e-12)


def test_eq_5_14_as_printed_is_wrong():
    """Erratum: Eq. 5.14 uses 4 r0^2 (should be 4 c^2) and sgn(Re z) fails on Re z = 0."""
    z = np.array([0.3 + 0.1j, -0.2 + 0.05j, 0.0 + 0.2j])

    def printed(z):
        return 0.5 * (z + np.sign(z.real) * np.sqrt(z * z - 4 * FOIL.r0**2))

    zeta_printed = printed(z)
    resid_printed = np.abs(zeta_printed + FOIL.c**2 / zeta_printed - z)
    assert np.all(resid_printed[:2] > 1e-4)  # wrong constant: not an inverse at all
    assert zeta_printed[2] == pytest.approx(z[2] / 2)  # sgn(0) = 0 returns z/2
    ours = FOIL.to_circle_plane(Complex.from_complex(z)).to_numpy()
    assert np.max(np.abs(ours + FOIL.c**2 / ours - z)) < 1e-15


def test_map_derivative_matches_ad():
    zr, zi = ca.SX.sym("zr"), ca.SX.sym("zi")
    z = FOIL.to_foil_plane(Complex(zr, zi))
    J = ca.Function("J", [zr, zi], [ca.jacobian(ca.vertcat(z.re, z.im), zr)])
    for zeta in (0.1 + 0.02j, -0.07 - 0.05j):
        d = np.asarray(J(zeta.real, zeta.imag)).ravel()
        ref = complex(FOIL.dz_dzeta(Complex(zeta.real, zeta.imag)).to_numpy())
        assert complex(*d) == pytest.approx(ref, rel=1e-14)


def test_surface_and_landmarks():
    z = FOIL.surface(400)
    assert z.shape == (400,)
    assert z[0] == pytest.approx(2 * FOIL.c)  # trailing edge first
    assert np.max(z.real) == pytest.approx(2 * FOIL.c, rel=1e-12)
    assert np.min(z.real) == pytest.approx(FOIL.z_le, rel=1e-5)
    np.testing.assert_allclose(np.sort(z.imag[1:200]), np.sort(-z.imag[201:][::-1]), atol=1e-15)
    assert FOIL.measured_chord == pytest.approx(0.15131, rel=1e-4)
    th = FOIL.surface_angle_at_chord_fraction(0.25, "upper")
    zz = complex(FOIL.to_foil_plane(FOIL.circle_point(th)).to_numpy())
    assert zz.real == pytest.approx(FOIL.z_le + 0.25 * FOIL.measured_chord, abs=1e-14)
    assert zz.imag > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"chord": -0.1}, r"chord must be > 0 and finite \(got -0.1\)"),
        ({"thickness": 0.0}, r"thickness must be > 0 and finite \(got 0.0\)"),
        ({"thickness": 0.2}, r"thickness must be < chord \(got thickness=0.2, chord=0.15\)"),
        ({"chord": float("nan")}, r"chord must be > 0 and finite \(got nan\)"),
    ],
)
def test_invalid_geometry(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        JoukowskiFoil(**kwargs)


def test_bad_surface_arguments():
    with pytest.raises(ParameterError, match=r"n must be an integer >= 3 \(got 2\)"):
        FOIL.surface(2)
    with pytest.raises(ParameterError, match=r"fraction must be in \(0, 1\) \(got 1.5\)"):
        FOIL.surface_angle_at_chord_fraction(1.5, "upper")
    with pytest.raises(ParameterError, match=r"side must be one of \['upper', 'lower'\]"):
        FOIL.surface_angle_at_chord_fraction(0.5, "top")
