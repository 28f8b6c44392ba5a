"""Pursuit workbench: bioinspired underwater pursuit after Free (2019).

Subpackages follow the architecture (see ``docs/architecture.md``):
``numeric`` (the only place CasADi maths helpers live), ``models``, ``flow``,
``pam``, ``periodic``, ``observability``, ``estimation``, ``optimize``,
``sweeps`` and ``reporting`` (the only place matplotlib is imported).
"""

__version__ = "0.1.0"
