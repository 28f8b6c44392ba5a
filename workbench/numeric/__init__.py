"""Numeric helpers: complex arithmetic, backend dispatch, ODE flows and sensitivities.

``workbench.numeric`` is the only place CasADi is imported for maths
helpers.  :class:`Complex` works on floats, numpy arrays and CasADi
``SX``/``MX``/``DM`` alike; :mod:`workbench.numeric.backend` dispatches the
real elementary functions; :mod:`workbench.numeric.sensitivity` adds
first-order state and parameter sensitivities (variational equations) to an
ODE and spells out the CVODES options; :mod:`workbench.numeric.flow_map` is the
flow map of an autonomous ODE with those sensitivities (shared by
``periodic/`` and ``pursuit/``).
"""

from . import backend
from .complex import Complex, as_complex
from .flow_map import FlowMap, IntegratorOptions
from .sensitivity import (
    MULTISTEP_METHODS,
    SensitivityODE,
    cvodes_options,
    vector_field,
    with_sensitivities,
)

__all__ = [
    "Complex",
    "as_complex",
    "backend",
    "FlowMap",
    "IntegratorOptions",
    "MULTISTEP_METHODS",
    "SensitivityODE",
    "cvodes_options",
    "vector_field",
    "with_sensitivities",
]
