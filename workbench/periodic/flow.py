"""Former home of :class:`FlowMap` (kept so that old imports work).

``FlowMap`` and ``IntegratorOptions`` live in :mod:`workbench.numeric.flow_map`,
a peer of ``periodic/`` and ``pursuit/``; import them from ``workbench.numeric``.
"""

from workbench.numeric.flow_map import FlowMap, IntegratorOptions

__all__ = ["IntegratorOptions", "FlowMap"]
