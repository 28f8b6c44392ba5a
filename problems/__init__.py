"""Problem scripts: one module per published result, each defining ``PROBLEM``.

Modules starting with ``_`` hold what several problems share and are skipped by the
registry; their public names are re-exported here (``from problems import
LateralLineParams``), so nothing outside imports a private module.
"""

from problems._lateral_line import PUBLISHED_DAMPING, LateralLineParams

__all__ = ["LateralLineParams", "PUBLISHED_DAMPING"]
