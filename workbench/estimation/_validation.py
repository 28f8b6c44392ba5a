"""Input checks for the estimators: thin adapters over :mod:`workbench.params`.

The framework's ``check_*`` helpers own the message style (name, echoed
value, valid range, meaning) and raise its ``ParameterError``. The adapters
here return the checked value (so constructors can write
``self.x = check_positive(...)``) and accept a few shapes the filters need
(a scalar or vector read as a diagonal covariance, open interval ends).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench import params as _p
from workbench.params import ParameterError

__all__ = ["ParameterError", "check_positive", "check_nonnegative", "check_range", "check_int",
           "check_choice", "check_spd", "check_covariance"]


def check_positive(name: str, value: float, what: str = "") -> float:
    """Return ``value`` as float if finite and > 0, else raise ``ParameterError``."""
    _p.check_positive(name, value, what=what)
    return float(value)


def check_nonnegative(name: str, value: float, what: str = "") -> float:
    """Return ``value`` as float if finite and >= 0, else raise ``ParameterError``."""
    _p.check_nonnegative(name, value, what=what)
    return float(value)


def check_range(name: str, value: float, lo: float | None, hi: float | None, what: str = "", *,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` if it lies in the interval (ends open if asked), else raise."""
    _p.check_range(name, value, lo, hi, lo_inclusive=not lo_open, hi_inclusive=not hi_open, what=what)
    return float(value)


def check_int(name: str, value: Any, minimum: int, what: str = "") -> int:
    """Return ``value`` if it is an integer >= ``minimum``, else raise."""
    _p.check_int(name, value, minimum=minimum, what=what)
    return int(value)


def check_choice(name: str, value: Any, choices: tuple, what: str = "") -> Any:
    """Return ``value`` if it is one of ``choices`` (listed in the message), else raise."""
    _p.check_choice(name, value, choices, what=what)
    return value


def check_spd(name: str, matrix: Any, size: int | None = None, what: str = "") -> np.ndarray:
    """Return ``matrix`` as a symmetric positive-definite float array, or raise.

    A scalar or 1-D array is read as a diagonal (``R = R_p`` or
    ``R = diag(R_p ... R_p)``); ``size`` fixes the dimension.
    """
    a = np.asarray(matrix, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    elif a.ndim == 1:
        a = np.diag(a)
    _p.check_spd(name, a, what=what)
    if size is not None and a.shape[0] != size:
        raise ParameterError(name, f"{name} must be {size}x{size} (got {a.shape[0]}x{a.shape[1]})"
                             + (f"; {name} is {what}" if what else ""), matrix)
    return 0.5 * (a + a.T)


def check_covariance(name: str, matrix: Any, size: int, what: str = "", *,
                     semidefinite: bool = True) -> np.ndarray:
    """Return ``matrix`` as a symmetric positive (semi-)definite ``size x size`` array, or raise.

    A scalar or 1-D array is read as a diagonal. With ``semidefinite=True`` (process
    noise: a state without noise is legitimate) eigenvalues down to
    ``-1e-12 * max|matrix|`` are accepted; a clearly negative one is refused.
    """
    try:
        a = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, f"{name} must be a {size}x{size} matrix of numbers (got {matrix!r})"
                             + (f"; {name} is {what}" if what else ""), matrix) from None
    if a.ndim == 0:
        a = np.full(size, float(a)) if size == 1 else a
    if a.ndim == 0:
        raise ParameterError(name, f"{name} must be a {size}x{size} matrix (got the scalar {float(a)!r})"
                             + (f"; {name} is {what}" if what else ""), matrix)
    if a.ndim == 1:
        a = np.diag(a)
    if a.shape != (size, size):
        raise ParameterError(name, f"{name} must be {size}x{size}, one row and column per state "
                             f"(got shape {a.shape})" + (f"; {name} is {what}" if what else ""), matrix)
    if not np.all(np.isfinite(a)):
        raise ParameterError(name, f"{name} must be finite (got {a.tolist()})"
                             + (f"; {name} is {what}" if what else ""), matrix)
    scale = max(float(np.abs(a).max()), 1e-300)
    if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * scale):
        raise ParameterError(name, f"{name} must be symmetric (got {a.tolist()})"
                             + (f"; {name} is {what}" if what else ""), matrix)
    a = 0.5 * (a + a.T)
    lam = float(np.linalg.eigvalsh(a).min())
    floor = -1e-12 * scale if semidefinite else 0.0
    if lam < floor or (not semidefinite and lam <= 0):
        kind = "positive semi-definite" if semidefinite else "positive definite"
        raise ParameterError(name, f"{name} must be {kind} (smallest eigenvalue {lam:.3g}; got "
                             f"{a.tolist()})" + (f"; {name} is {what}" if what else ""), matrix)
    return a
