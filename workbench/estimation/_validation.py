"""Input checks for the estimators, raising the workbench's ``ParameterError``.

The framework's :mod:`workbench.params` owns ``ParameterError`` and the
``check_*`` helpers. Library code here uses the small set below, which
produce the same message shape (name, echoed value, valid range, meaning).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from workbench.params import ParameterError


def _suffix(what: str | None) -> str:
    return f"; {what}" if what else ""


def check_positive(name: str, value: float, what: str | None = None) -> float:
    """Return ``value`` as float if finite and > 0, else raise ``ParameterError``."""
    if not (isinstance(value, (int, float, np.floating, np.integer))
            and not isinstance(value, bool)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(name, f"{name} must be a finite number > 0 (got {value!r}){_suffix(what)}")
    return float(value)


def check_nonnegative(name: str, value: float, what: str | None = None) -> float:
    """Return ``value`` as float if finite and >= 0, else raise ``ParameterError``."""
    if not (isinstance(value, (int, float, np.floating, np.integer))
            and not isinstance(value, bool)) or not math.isfinite(value) or value < 0:
        raise ParameterError(name, f"{name} must be a finite number >= 0 (got {value!r}){_suffix(what)}")
    return float(value)


def check_range(name: str, value: float, lo: float, hi: float,
                what: str | None = None, *, lo_open: bool = False,
                hi_open: bool = False) -> float:
    """Return ``value`` if it lies in the interval, else raise ``ParameterError``."""
    ok_type = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    ok = ok_type and math.isfinite(value)
    if ok:
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ParameterError(name, f"{name} must be in {lb}{lo}, {hi}{rb} (got {value!r}){_suffix(what)}")
    return float(value)


def check_int(name: str, value: Any, minimum: int, what: str | None = None) -> int:
    """Return ``value`` if it is an int >= ``minimum``, else raise ``ParameterError``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ParameterError(name, f"{name} must be an integer >= {minimum} (got {value!r}){_suffix(what)}")
    return int(value)


def check_choice(name: str, value: Any, choices: tuple, what: str | None = None) -> Any:
    """Return ``value`` if it is one of ``choices``, else raise ``ParameterError``."""
    if value not in choices:
        raise ParameterError(name, f"{name} must be one of {list(choices)} (got {value!r}){_suffix(what)}")
    return value


def check_spd(name: str, matrix: Any, size: int | None = None, what: str | None = None) -> np.ndarray:
    """Return ``matrix`` as a symmetric positive-definite float array or raise.

    A scalar or 1-D array is read as a diagonal. The matrix must be finite,
    symmetric to 1e-10 relative, and admit a Cholesky factorisation.
    """
    a = np.asarray(matrix, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    elif a.ndim == 1:
        a = np.diag(a)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ParameterError(name, f"{name} must be a square matrix (got shape {a.shape}){_suffix(what)}")
    if size is not None and a.shape[0] != size:
        raise ParameterError(name, f"{name} must be {size}x{size} (got {a.shape[0]}x{a.shape[1]}){_suffix(what)}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(name, f"{name} must be finite (got {a.tolist()}){_suffix(what)}")
    scale = max(1.0, float(np.max(np.abs(a))))
    if np.max(np.abs(a - a.T)) > 1e-10 * scale:
        raise ParameterError(name, f"{name} must be symmetric (got {a.tolist()}){_suffix(what)}")
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(a)
        raise ParameterError(name, 
            f"{name} must be positive definite (got eigenvalues {eig.tolist()}); "
            f"variances must be > 0{_suffix(what)}") from None
    return 0.5 * (a + a.T)
