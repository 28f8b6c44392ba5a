"""Fixed quadrature rules shared by the PAM expectations.

Composite Gauss–Legendre rules (nodes from :func:`scipy.special.roots_legendre`)
and probabilists' Gauss–Hermite rules (:func:`scipy.special.roots_hermitenorm`)
normalised so that the weights integrate a standard normal density.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import special

from workbench.params import check_int

__all__ = ["composite_legendre", "gauss_hermite_normal", "legendre_nodes", "CompositeRule"]


@lru_cache(maxsize=64)
def legendre_nodes(order: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = special.roots_legendre(order)
    return x, w


@dataclass(frozen=True)
class CompositeRule:
    """A composite Gauss–Legendre rule: ``panels`` equal panels of ``order`` nodes.

    Parameters
    ----------
    panels : int
        Number of equal sub-intervals (≥ 1).
    order : int
        Gauss–Legendre nodes per panel (≥ 1); exact for polynomials of degree
        2·order − 1 on each panel.
    """

    panels: int = 16
    order: int = 8

    def __post_init__(self):
        check_int("panels", self.panels, minimum=1, what="quadrature panels")
        check_int("order", self.order, minimum=1, maximum=200, what="Gauss-Legendre order")

    @property
    def size(self) -> int:
        return self.panels * self.order

    def nodes(self, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        """Nodes and weights on [a, b]."""
        return composite_legendre(a, b, self.panels, self.order)


def composite_legendre(
    a: float, b: float, panels: int, order: int
) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss–Legendre nodes and weights on [a, b].

    Parameters
    ----------
    a, b : float
        Interval ends (a < b).
    panels, order : int
        Number of equal panels and nodes per panel.

    Returns
    -------
    x, w : numpy.ndarray
        ``sum(w * f(x))`` approximates ``∫_a^b f``.
    """
    x0, w0 = legendre_nodes(int(order))
    edges = np.linspace(a, b, int(panels) + 1)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    x = (mid[:, None] + half[:, None] * x0[None, :]).ravel()
    w = (half[:, None] * w0[None, :]).ravel()
    return x, w


@lru_cache(maxsize=64)
def gauss_hermite_normal(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes z and weights w with ``sum(w * f(z)) ≈ E[f(Z)]``, Z ~ N(0, 1)."""
    check_int("order", order, minimum=1, maximum=400, what="Gauss-Hermite order")
    z, w = special.roots_hermitenorm(order)
    return z, w / w.sum()
