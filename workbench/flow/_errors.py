"""Error and warning types of the flow package.

``ParameterError`` is the framework's (``workbench.params``); the flow code
raises it for bad geometry, bad sensor layouts and points inside the foil.
"""

from __future__ import annotations

import math

from workbench.params import ParameterError

__all__ = ["ParameterError", "VortexCoreWarning", "check_positive_finite"]


class VortexCoreWarning(RuntimeWarning):
    """An evaluation point lies on a point-vortex core; the value is set to NaN."""


def check_positive_finite(name: str, value, what: str) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` if not finite and > 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"{name} must be a finite number > 0 (got {value!r}); "
                             f"{name} is {what}", value) from None
    if not (math.isfinite(x) and x > 0):
        raise ParameterError(name, f"{name} must be a finite number > 0 (got {value!r}); "
                             f"{name} is {what}", value)
    return x
