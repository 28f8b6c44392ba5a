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
           "check_choice", "check_spd"]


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
