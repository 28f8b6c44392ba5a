"""An immutable complex number over real/imaginary pairs of any real type.

CasADi expressions are real, so complex potential-flow formulas are written
over :class:`Complex`, a pair ``(re, im)`` whose parts may be Python floats,
numpy arrays (any broadcastable shapes) or CasADi ``SX``/``MX``/``DM``
expressions.  The same flow code therefore evaluates vectorised in numpy
and builds exact-derivative CasADi graphs.

Branch choices (all explicit, identical for every backend):

* :meth:`Complex.log` -- principal branch, ``log|z| + j arg z`` with
  ``arg z`` from ``atan2(im, re)`` in ``(-pi, pi]``; cut on the negative
  real axis.
* :meth:`Complex.sqrt` -- principal branch, real part ``>= 0``; cut on the
  negative real axis, where the sign of the result's imaginary part is the
  sign bit of the input's (``sqrt(-4 + 0j) = 2j``, ``sqrt(-4 - 0j) = -2j``),
  as in C99/numpy and consistent with :meth:`Complex.log` (``atan2``).
* :meth:`Complex.cot` -- evaluated as
  ``(sin x cos x sech^2 y - j tanh y) / (sin^2 x sech^2 y + tanh^2 y)``,
  which has no cancellation near its poles and no overflow for large
  ``|y|`` (it tends to ``-j sign(y)``).  Poles (``z = n pi``) give a
  non-finite value.

Examples
--------
>>> z = Complex(1.0, 2.0)
>>> w = (z * z.conj()).re
>>> w
5.0
>>> complex(Complex.from_complex(1 + 2j).exp().to_numpy())  # doctest: +ELLIPSIS
(-1.1312...+2.4717...j)
"""

from __future__ import annotations

import numbers

import numpy as np

from . import backend as bk

__all__ = ["Complex", "as_complex"]


def _is_scalar_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


class Complex:
    """Immutable complex value ``re + j im`` with real parts of any backend.

    Parameters
    ----------
    re, im : float, numpy.ndarray or casadi.SX/MX/DM
        Real and imaginary parts.  Mixed backends are allowed (a float
        imaginary part with a symbolic real part, for instance).

    Notes
    -----
    Arithmetic with Python ``int``/``float``/``complex``, real numpy arrays
    and complex numpy arrays is supported on both sides.  Numpy is told to
    defer to this class (``__array_ufunc__ = None``) so ``ndarray + Complex``
    returns a :class:`Complex`.
    """

    __slots__ = ("re", "im")
    __array_ufunc__ = None  # make numpy defer to our reflected operators

    def __init__(self, re, im=0.0):
        object.__setattr__(self, "re", re)
        object.__setattr__(self, "im", im)

    def __setattr__(self, name, value):
        raise AttributeError("Complex is immutable")

    def __repr__(self) -> str:
        return f"Complex(re={self.re!r}, im={self.im!r})"

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_complex(cls, z) -> "Complex":
        """Split a Python/numpy complex scalar or array into a :class:`Complex`."""
        if isinstance(z, Complex):
            return z
        if isinstance(z, complex):
            return cls(z.real, z.imag)
        if _is_scalar_real(z):
            return cls(float(z), 0.0)
        if bk.is_symbolic(z):
            return cls(z, 0.0)
        arr = np.asarray(z)
        if np.iscomplexobj(arr):
            return cls(arr.real.copy(), arr.imag.copy())
        return cls(arr.astype(float), np.zeros_like(arr, dtype=float))

    @classmethod
    def polar(cls, r, theta) -> "Complex":
        """``r exp(j theta)``."""
        return cls(r * bk.cos(theta), r * bk.sin(theta))

    def to_numpy(self):
        """Numeric value as numpy ``complex128`` (scalar or array)."""
        if bk.is_symbolic(self.re, self.im):
            raise TypeError(
                "to_numpy() needs numeric parts; evaluate the CasADi "
                "expression first (got a symbolic Complex)"
            )
        return np.asarray(self.re, dtype=float) + 1j * np.asarray(self.im, dtype=float)

    # ------------------------------------------------------------------ arithmetic
    def __neg__(self):
        return Complex(-self.re, -self.im)

    def __pos__(self):
        return self

    def __add__(self, other):
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return Complex(self.re + o.re, self.im + o.im)

    __radd__ = __add__

    def __sub__(self, other):
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return Complex(self.re - o.re, self.im - o.im)

    def __rsub__(self, other):
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return Complex(o.re - self.re, o.im - self.im)

    def __mul__(self, other):
        if _is_scalar_real(other):
            return Complex(self.re * other, self.im * other)
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return Complex(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if _is_scalar_real(other):
            return Complex(self.re / other, self.im / other)
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return self * o.reciprocal()

    def __rtruediv__(self, other):
        o = as_complex(other)
        if o is NotImplemented:
            return NotImplemented
        return o * self.reciprocal()

    def __pow__(self, n):
        if not isinstance(n, numbers.Integral) or isinstance(n, bool):
            raise TypeError(
                f"Complex ** n needs an integer n (got {n!r}); use "
                "exp(n * log(z)) for a chosen branch"
            )
        if n < 0:
            return self.reciprocal() ** (-n)
        result = Complex(1.0, 0.0)
        base = self
        while n:
            if n & 1:
                result = result * base
            base = base * base
            n >>= 1
        return result

    def reciprocal(self):
        """``1/z = conj(z)/|z|^2``.

        Unscaled: fine for the magnitudes of potential flow (``|z|`` well inside
        ``1e-150 .. 1e150``); ``1/0`` gives a non-finite value.
        """
        d = self.abs2()
        return Complex(self.re / d, -self.im / d)

    # ------------------------------------------------------------------ functions
    def conj(self):
        """Complex conjugate."""
        return Complex(self.re, -self.im)

    def abs2(self):
        """``|z|^2`` as a real value."""
        return self.re * self.re + self.im * self.im

    def abs(self):
        """``|z|``."""
        return bk.hypot(self.re, self.im)

    def arg(self):
        """Principal argument in ``(-pi, pi]``."""
        return bk.atan2(self.im, self.re)

    def exp(self):
        """``exp(z)``."""
        m = bk.exp(self.re)
        return Complex(m * bk.cos(self.im), m * bk.sin(self.im))

    def log(self):
        """Principal logarithm (cut on the negative real axis)."""
        return Complex(bk.log(self.abs()), self.arg())

    def sin(self):
        """``sin(z) = sin x cosh y + j cos x sinh y``."""
        x, y = self.re, self.im
        return Complex(bk.sin(x) * bk.cosh(y), bk.cos(x) * bk.sinh(y))

    def cos(self):
        """``cos(z) = cos x cosh y - j sin x sinh y``."""
        x, y = self.re, self.im
        return Complex(bk.cos(x) * bk.cosh(y), -(bk.sin(x) * bk.sinh(y)))

    def cot(self):
        """``cot(z)``, stable near poles and for large ``|Im z|`` (see module notes)."""
        x, y = self.re, self.im
        sx, cx = bk.sin(x), bk.cos(x)
        s2 = bk.sech(y) ** 2
        ty = bk.tanh(y)
        den = sx * sx * s2 + ty * ty
        return Complex(sx * cx * s2 / den, -ty / den)

    def log_abs_sin(self):
        """``log|sin z|`` (real), stable for large ``|Im z|``.

        Uses ``|sin z|^2 = sin^2 x + sinh^2 y`` and, to avoid overflow,
        ``log(sin^2 x + sinh^2 y) = 2|y| + log(sin^2 x e^{-2|y|} +
        (1 - e^{-2|y|})^2 / 4)``.
        """
        x, ay = self.re, bk.fabs(self.im)
        e = bk.exp(-2.0 * ay)
        sx = bk.sin(x)
        return ay + 0.5 * bk.log(sx * sx * e + 0.25 * (1.0 - e) ** 2)

    def sqrt(self):
        """Principal square root (real part >= 0; on the cut, sign of Im follows the input)."""
        x, y = self.re, self.im
        r = bk.hypot(x, y)
        t = bk.sqrt(0.5 * (r + bk.fabs(x)))  # = max(|Re|, |Im|) of the root, no cancellation
        positive = t > 0
        u = bk.where(positive, bk.fabs(y) / (2.0 * bk.where(positive, t, 1.0)), 0.0)  # sqrt(0) = 0
        re = bk.where(x >= 0, t, u)
        im = bk.copysign(bk.where(x >= 0, u, t), y)
        if not bk.is_symbolic(re) and np.ndim(re) == 0:
            re, im = float(re), float(im)
        return Complex(re, im)


def as_complex(x):
    """Coerce ``x`` to :class:`Complex`, or return ``NotImplemented``.

    Accepts :class:`Complex`, Python ``int``/``float``/``complex``, numpy
    scalars and arrays (real or complex) and CasADi values (taken as real).
    """
    if isinstance(x, Complex):
        return x
    if isinstance(x, (numbers.Number, np.ndarray, np.generic)) and not isinstance(x, bool):
        return Complex.from_complex(x)
    if bk.is_symbolic(x):
        return Complex(x, 0.0)
    return NotImplemented
