"""Parameter checks used by the chapter-4 modules.

The framework's :mod:`workbench.params` provides ``ParameterError`` and the
``check_*`` helpers.  While that module is being written on ``main`` this shim
re-exports it when present and otherwise defines the same names with the same
message format, so the chapter-4 library can be built and tested first.  Once
``workbench.params`` is merged the fallback branch is dead and can be removed.
"""
from __future__ import annotations

import math

try:  # the framework's definitions, when merged
    from workbench.params import (  # type: ignore[attr-defined]
        ParameterError,
        check_finite,
        check_nonnegative,
        check_positive,
    )
except ImportError:  # pragma: no cover - only before the framework lands

    class ParameterError(ValueError):
        """Bad input: names the parameter, echoes the value, states the range."""

    def _suffix(what: str | None) -> str:
        return f"; {what}" if what else ""

    def check_finite(name, value, what=None):
        if not math.isfinite(float(value)):
            raise ParameterError(f"{name} must be finite (got {value!r}){_suffix(what)}")
        return value

    def check_positive(name, value, what=None):
        check_finite(name, value, what)
        if not value > 0:
            raise ParameterError(f"{name} must be > 0 (got {value!r}){_suffix(what)}")
        return value

    def check_nonnegative(name, value, what=None):
        check_finite(name, value, what)
        if not value >= 0:
            raise ParameterError(f"{name} must be >= 0 (got {value!r}){_suffix(what)}")
        return value


__all__ = ["ParameterError", "check_finite", "check_nonnegative", "check_positive"]
