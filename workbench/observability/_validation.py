"""Input checks shared by the observability and optimisation code.

Every failure raises :class:`ParameterError` (a ``ValueError``) whose message
names the argument, echoes the value and states the valid range.
"""

from __future__ import annotations

import numpy as np

from workbench.params import ParameterError


__all__ = [
    "ParameterError",
    "as_vector",
    "check_in_range",
    "check_positive_int",
    "check_positive_vector",
]


def _describe(what: str | None) -> str:
    return f"; {what}" if what else ""


def check_in_range(name: str, value: float, low: float, high: float, *,
                   what: str | None = None) -> float:
    """Return ``float(value)`` if ``low <= value <= high`` and finite, else raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(
            name, f"{name} must be a real number in [{low:g}, {high:g}] (got {value!r}){_describe(what)}"
        ) from None
    if not np.isfinite(v) or not (low <= v <= high):
        raise ParameterError(
            name, f"{name} must be in [{low:g}, {high:g}] (got {value!r}){_describe(what)}")
    return v


def check_positive_int(name: str, value: int, *, minimum: int = 1,
                       what: str | None = None) -> int:
    """Return ``value`` if it is an integer ``>= minimum``, else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ParameterError(
            name, f"{name} must be an integer >= {minimum} (got {value!r}){_describe(what)}")
    return int(value)


def as_vector(name: str, value, size: int, *, what: str | None = None) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size``, else raise."""
    arr = np.asarray(value, dtype=float).reshape(-1) if np.ndim(value) <= 2 else None
    if arr is None or arr.size != size:
        raise ParameterError(
            name, f"{name} must be a vector of length {size} (got shape {np.shape(value)}){_describe(what)}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"{name} must be finite (got {arr.tolist()}){_describe(what)}")
    return arr


def check_positive_vector(name: str, value, size: int, *, what: str | None = None) -> np.ndarray:
    """Return ``value`` as a vector of ``size`` finite entries, each > 0, else raise."""
    arr = as_vector(name, value, size, what=what)
    if np.any(arr <= 0):
        raise ParameterError(
            name, f"{name} must have every entry > 0 (got {arr.tolist()}){_describe(what)}")
    return arr
