"""Dispatch of elementary real functions over floats, numpy arrays and CasADi.

The flow model is written once and evaluated either numerically (floats or
numpy arrays, vectorised) or symbolically (CasADi ``SX``/``MX``/``DM``, for
exact Jacobians).  Every real primitive the complex type needs goes through
one of the functions below, which pick :mod:`casadi` or :mod:`numpy` from the
type of their arguments.

Numpy evaluation deliberately ignores floating-point warnings for overflow
in ``cosh``/``exp`` (their reciprocals are what we use, and ``1/inf = 0`` is
the correct limit) but never hides invalid operations: a ``nan`` produced on
a singularity stays a ``nan`` and is flagged by the caller.

Examples
--------
>>> import numpy as np, casadi as ca
>>> float(sin(0.5)) == float(np.sin(0.5))
True
>>> isinstance(sin(ca.SX.sym("x")), ca.SX)
True
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = [
    "is_symbolic",
    "sin",
    "cos",
    "exp",
    "log",
    "sqrt",
    "sinh",
    "cosh",
    "tanh",
    "fabs",
    "atan2",
    "hypot",
    "where",
    "sech",
    "copysign",
]

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*xs) -> bool:
    """True when any argument is a CasADi ``SX``, ``MX`` or ``DM`` value."""
    return any(isinstance(x, _CASADI_TYPES) for x in xs)


def _unary(np_fn, ca_fn):
    def fn(x):
        if is_symbolic(x):
            return ca_fn(x)
        with np.errstate(over="ignore"):
            return np_fn(x)

    fn.__name__ = np_fn.__name__
    fn.__doc__ = f"``{np_fn.__name__}`` for floats, ndarrays and CasADi values."
    return fn


sin = _unary(np.sin, ca.sin)
cos = _unary(np.cos, ca.cos)
exp = _unary(np.exp, ca.exp)
log = _unary(np.log, ca.log)
sqrt = _unary(np.sqrt, ca.sqrt)
sinh = _unary(np.sinh, ca.sinh)
cosh = _unary(np.cosh, ca.cosh)
tanh = _unary(np.tanh, ca.tanh)
fabs = _unary(np.abs, ca.fabs)


def sech(x):
    """Hyperbolic secant ``1/cosh(x)``; returns 0 (not an overflow) for large ``|x|``."""
    return 1.0 / cosh(x)


def atan2(y, x):
    """Four-quadrant arctangent, range (-pi, pi]."""
    if is_symbolic(y, x):
        return ca.atan2(y, x)
    return np.arctan2(y, x)


def hypot(x, y):
    """``sqrt(x**2 + y**2)`` without intermediate overflow in numpy."""
    if is_symbolic(x, y):
        return ca.sqrt(x * x + y * y)
    return np.hypot(x, y)


def where(cond, a, b):
    """Element-wise ``a if cond else b`` (``casadi.if_else`` symbolically)."""
    if is_symbolic(cond, a, b):
        return ca.if_else(cond, a, b)
    return np.where(cond, a, b)


def copysign(magnitude, sign_of):
    """``|magnitude|`` with the sign bit of ``sign_of`` (C99 ``copysign``).

    Signed zeros are honoured in both backends (``copysign(2, -0.0) = -2``),
    so branch cuts behave as in numpy: ``sqrt(-4 - 0j) = -2j``.
    """
    if is_symbolic(magnitude, sign_of):
        return ca.copysign(magnitude, sign_of)
    return np.copysign(magnitude, sign_of)
