"""Numeric helpers: the complex type over real pairs and backend dispatch.

``workbench.numeric`` is the only place CasADi is imported for maths
helpers.  :class:`Complex` works on floats, numpy arrays and CasADi
``SX``/``MX``/``DM`` alike; :mod:`workbench.numeric.backend` dispatches the
real elementary functions.
"""

from . import backend
from .complex import Complex, as_complex

__all__ = ["Complex", "as_complex", "backend"]
