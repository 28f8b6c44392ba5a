"""Milne-Thomson circle theorem about an off-origin circle (Eqs. 5.4-5.7).

For a flow ``f`` whose singularities lie outside the circle
``|zeta - zeta0| = r0``, the flow with that circle as a streamline is
(Eq. 5.5)

    w(zeta) = f(zeta) + fbar(zeta*),    zeta* = r0**2 / (zeta - zeta0) + conj(zeta0),

where ``fbar(q) = conj(f(conj q))`` (§2.1) and ``zeta*`` is the reflection of
``zeta`` in the circle (on the circle ``zeta* = conj(zeta)``).  Its conjugate
velocity follows by the chain rule,

    dw/dzeta = f'(zeta) + conj(f'(conj zeta*)) * (-r0**2 / (zeta - zeta0)**2),

the factor ``-r0**2/(zeta - zeta0)**2`` being the one Eq. 5.7 omits (see
``docs/errata.md``).  The stream function is ``psi(zeta) - psi(conj zeta*)``,
which vanishes on the circle.
"""

from __future__ import annotations

from typing import Callable

from workbench.numeric import Complex

__all__ = ["reflect_in_circle", "bounded_conjugate_velocity", "bounded_stream_function"]


def reflect_in_circle(zeta: Complex, zeta0: complex, r0: float) -> Complex:
    """``zeta* = r0^2/(zeta - zeta0) + conj(zeta0)`` (text before Eq. 5.5)."""
    zeta0 = complex(zeta0)
    return (r0 * r0) / (zeta - zeta0) + zeta0.conjugate()


def bounded_conjugate_velocity(
    dfdzeta: Callable[[Complex], Complex], zeta: Complex, zeta0: complex, r0: float
) -> Complex:
    """Conjugate velocity of ``f`` with the circle inserted (derivative of Eq. 5.5).

    Parameters
    ----------
    dfdzeta : callable
        Conjugate velocity ``f'(zeta)`` of the unbounded flow, over :class:`Complex`.
    zeta : Complex
        Evaluation points in the circle plane.
    zeta0, r0 : complex, float
        Circle centre and radius.
    """
    zeta0 = complex(zeta0)
    rel = zeta - zeta0
    image_point = reflect_in_circle(zeta, zeta0, r0).conj()
    chain = -(r0 * r0) / (rel * rel)
    return dfdzeta(zeta) + dfdzeta(image_point).conj() * chain


def bounded_stream_function(
    psi: Callable[[Complex], object], zeta: Complex, zeta0: complex, r0: float
):
    """Stream function of ``f`` with the circle inserted: ``psi(zeta) - psi(conj zeta*)``."""
    return psi(zeta) - psi(reflect_in_circle(zeta, zeta0, r0).conj())
