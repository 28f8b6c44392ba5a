"""The complex type over real pairs against numpy complex128, symbolic and numeric."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.numeric import Complex

finite = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)
nonzero = finite.filter(lambda v: abs(v) > 1e-3)
pair = st.tuples(finite, finite)

# Tolerance: the formulas are a few flops from numpy's own; 1e-12 relative to
# the result magnitude (plus a tiny absolute floor) leaves room for
# cancellation in sums of products but catches any wrong sign or branch.
RTOL, ATOL = 1e-12, 1e-13


def close(ours: Complex, ref: complex, rtol=RTOL):
    got = complex(ours.to_numpy())
    assert abs(got - ref) <= rtol * abs(ref) + ATOL, (got, ref)


@settings(max_examples=200, deadline=None)
@given(pair, pair)
def test_arithmetic_matches_numpy(p, q):
    a, b = complex(*p), complex(*q)
    A, B = Complex(*p), Complex(*q)
    close(A + B, a + b)
    close(A - B, a - b)
    close(A * B, a * b)
    close(-A, -a)
    close(A.conj(), a.conjugate())
    close(2.5 * A - 1.0, 2.5 * a - 1.0)
    close((1 + 2j) * A, (1 + 2j) * a)
    if abs(b) > 1e-3:
        close(A / B, a / b, rtol=1e-11)
        close(3.0 / B, 3.0 / b, rtol=1e-11)
    assert abs(float(A.abs()) - abs(a)) <= 1e-14 * (1 + abs(a))


@settings(max_examples=200, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5))
def test_elementary_functions_match_numpy(x, y):
    a, A = complex(x, y), Complex(x, y)
    close(A.exp(), np.exp(a))
    close(A.sin(), np.sin(a))
    close(A.cos(), np.cos(a))
    close(A.sqrt(), np.sqrt(a))
    if abs(a) > 1e-6:
        close(A.log(), np.log(a))
    if abs(np.sin(a)) > 1e-3:
        # conditioning of cot near a pole ~ 1/|sin z|^2; 1e-3 keeps it benign
        close(A.cot(), np.cos(a) / np.sin(a), rtol=1e-11)
        assert abs(float(A.log_abs_sin()) - np.log(abs(np.sin(a)))) < 1e-12


def test_branch_choices_are_explicit():
    assert complex(Complex(-4.0, 0.0).sqrt().to_numpy()) == 2j
    # signed zeros select the side of the cut, as in numpy, for sqrt and log alike
    assert complex(Complex(-4.0, -0.0).sqrt().to_numpy()) == -2j
    assert complex(Complex(-1.0, 0.0).log().to_numpy()) == pytest.approx(np.pi * 1j)
    assert complex(Complex(-1.0, -0.0).log().to_numpy()) == pytest.approx(-np.pi * 1j)
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    w = Complex(x, y).sqrt()
    f = ca.Function("f", [x, y], [w.re, w.im])
    assert [float(v) for v in f(-4.0, -0.0)] == [0.0, -2.0]
    assert [float(v) for v in f(0.0, 0.0)] == [0.0, 0.0]
    assert complex(Complex(0.0, 0.0).sqrt().to_numpy()) == 0j
    # principal sqrt has Re >= 0 everywhere
    z = Complex(np.linspace(-3, 3, 13), np.linspace(-2, 2, 13))
    assert np.all(z.sqrt().re >= 0)


def test_cot_is_stable_far_from_the_real_axis():
    for y in (40.0, 400.0, 4000.0):
        w = complex(Complex(1.0, y).cot().to_numpy())
        assert w == pytest.approx(-1j, abs=1e-15)
        w = complex(Complex(1.0, -y).cot().to_numpy())
        assert w == pytest.approx(1j, abs=1e-15)
    assert np.isfinite(float(Complex(0.3, 900.0).log_abs_sin()))
    assert float(Complex(0.3, 900.0).log_abs_sin()) == pytest.approx(900.0 - np.log(2.0), rel=1e-14)


def test_cot_pole_is_non_finite():
    with np.errstate(invalid="ignore", divide="ignore"):
        w = Complex(0.0, 0.0).cot().to_numpy()
    assert not np.isfinite(w)


def test_arrays_broadcast_and_numpy_defers():
    x = np.linspace(-1, 1, 5)
    z = Complex(x[:, None], x[None, :])
    w = (np.ones(5) + z).to_numpy()
    assert w.shape == (5, 5)
    np.testing.assert_allclose(w, 1 + x[:, None] + 1j * x[None, :], rtol=0, atol=1e-15)
    zz = Complex.from_complex(np.array([1 + 1j, 2 - 1j]))
    np.testing.assert_allclose((zz**3).to_numpy(), np.array([1 + 1j, 2 - 1j]) ** 3, rtol=1e-14)
    np.testing.assert_allclose((zz**-2).to_numpy(), np.array([1 + 1j, 2 - 1j]) ** -2.0, rtol=1e-14)


def test_immutable_and_bad_power():
    z = Complex(1.0, 2.0)
    with pytest.raises(AttributeError, match="immutable"):
        z.re = 3.0
    with pytest.raises(TypeError, match="integer n"):
        z**0.5


OPS = {
    "exp": Complex.exp,
    "log": Complex.log,
    "sin": Complex.sin,
    "cos": Complex.cos,
    "cot": Complex.cot,
    "sqrt": Complex.sqrt,
    "recip": Complex.reciprocal,
    "square": lambda z: z * z,
    "mixed": lambda z: (z.sin() * z.conj() + 2.0) / (z + 3.0),
}
NP = {
    "exp": np.exp,
    "log": np.log,
    "sin": np.sin,
    "cos": np.cos,
    "cot": lambda a: np.cos(a) / np.sin(a),
    "sqrt": np.sqrt,
    "recip": lambda a: 1 / a,
    "square": lambda a: a * a,
    "mixed": lambda a: (np.sin(a) * np.conj(a) + 2.0) / (a + 3.0),
}


@pytest.mark.parametrize("name", sorted(OPS))
@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_symbolic_evaluation_and_ad_jacobian(name, sym):
    x, y = sym.sym("x"), sym.sym("y")
    w = OPS[name](Complex(x, y))
    f = ca.Function("f", [x, y], [w.re, w.im], ["x", "y"], ["re", "im"])
    jac = ca.Function(
        "J", [x, y], [ca.jacobian(ca.vertcat(w.re, w.im), ca.vertcat(x, y))], ["x", "y"], ["J"]
    )
    rng = np.random.default_rng(7)
    for x0, y0 in rng.uniform(-1.5, 1.5, size=(5, 2)) + np.array([0.1, 0.2]):
        out = f(x=x0, y=y0)
        got = float(out["re"]) + 1j * float(out["im"])
        ref = NP[name](complex(x0, y0))
        assert abs(got - ref) <= 1e-12 * abs(ref) + 1e-13
        # central differences, step 1e-6: truncation ~1e-12, roundoff ~1e-10
        h = 1e-6
        fd = np.empty((2, 2))
        for k, (dx, dy) in enumerate(((h, 0.0), (0.0, h))):
            wp = NP[name](complex(x0 + dx, y0 + dy))
            wm = NP[name](complex(x0 - dx, y0 - dy))
            d = (wp - wm) / (2 * h)
            fd[:, k] = d.real, d.imag
        J = np.asarray(jac(x=x0, y=y0)["J"])
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7)
        if name != "mixed":  # analytic functions obey Cauchy-Riemann exactly
            assert J[0, 0] == pytest.approx(J[1, 1], rel=1e-12, abs=1e-12)
            assert J[0, 1] == pytest.approx(-J[1, 0], rel=1e-12, abs=1e-12)


def test_section_2_1_function_conjugates():
    """§2.1 worked examples for f(z) = 6z + 3j z^2 at z* = 1 - 2j, evaluated with Complex.

    f(z*) = 18 - 21j, conj f(z*) = 18 + 21j, f(conj z*) = -6 + 3j, fbar(z*) = -6 - 3j,
    and the identities fbar(z) = conj(f(conj z)), fbar(conj z) = conj(f(z)).
    """

    def f(z):
        return 6.0 * z + Complex(0.0, 3.0) * z * z

    def fbar(z):  # replace j by -j in f
        return 6.0 * z + Complex(0.0, -3.0) * z * z

    zs = Complex(1.0, -2.0)
    assert complex(f(zs).to_numpy()) == 18 - 21j
    assert complex(f(zs).conj().to_numpy()) == 18 + 21j
    assert complex(f(zs.conj()).to_numpy()) == -6 + 3j  # §2.1 prints "6 z* + 3j z*": z*^2 meant
    assert complex(fbar(zs).to_numpy()) == -6 - 3j
    assert complex(fbar(zs).to_numpy()) == complex(f(zs.conj()).conj().to_numpy())
    assert complex(fbar(zs.conj()).to_numpy()) == complex(f(zs).conj().to_numpy())
