"""Error and warning types of the flow package.

``ParameterError`` is the framework's (``workbench.params``); the flow code
raises it for bad geometry, bad sensor layouts and points inside the foil.
"""

from __future__ import annotations

from workbench.params import ParameterError, check_positive

__all__ = ["ParameterError", "VortexCoreWarning", "check_positive_finite"]


class VortexCoreWarning(RuntimeWarning):
    """An evaluation point lies on a point-vortex core; the value is set to NaN."""


def check_positive_finite(name: str, value, what: str) -> float:
    """Return ``float(value)``; raise :class:`ParameterError` unless it is a finite real > 0.

    Uses the framework's :func:`workbench.params.check_positive` (so strings and
    booleans are rejected, and the message style is the project's).
    """
    check_positive(name, value, what=what)
    return float(value)
