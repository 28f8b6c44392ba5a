"""Former home of the half-return cycle-family solvers (kept so that old imports work).

The Fig. 4.5 boundary has one solver, the quarter-orbit fold curve; the two
names below are kept for existing callers and live in
:mod:`workbench.periodic.boundary` (use :func:`~workbench.periodic.boundary.k1_max`).
The half-return map and the 3x3 fold system it replaced are reference methods
in ``tests/periodic_references.py``.
"""

from workbench.periodic.boundary import fold_boundary_by_continuation, k1_max_by_cycle_family

__all__ = ["fold_boundary_by_continuation", "k1_max_by_cycle_family"]
