"""Error and warning types of the flow package.

``ParameterError`` is the framework's (``workbench.params``); the flow code
raises it for bad geometry, bad sensor layouts and points inside the foil.
"""

from __future__ import annotations

import math

try:  # the framework's error type (workbench/params.py, lead's branch)
    from workbench.params import ParameterError
except ImportError:  # pragma: no cover - only before the framework lands
    class ParameterError(ValueError):
        """A bad parameter value: names the parameter, echoes it, gives the range."""

__all__ = ["ParameterError", "VortexCoreWarning", "check_positive_finite"]


class VortexCoreWarning(RuntimeWarning):
    """An evaluation point lies on a point-vortex core; the value is set to NaN."""


def check_positive_finite(name: str, value, what: str) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` if not finite and > 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a finite number > 0 (got {value!r}); "
                             f"{name} is {what}") from None
    if not (math.isfinite(x) and x > 0):
        raise ParameterError(f"{name} must be a finite number > 0 (got {value!r}); "
                             f"{name} is {what}")
    return x
