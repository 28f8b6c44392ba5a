"""Lifting cylinder at an angle of attack (Eqs. 5.1-5.2, Eq. 2.3 at the origin).

    dF_C/dzeta = U e^{-j alpha} - U (r0/(zeta - zeta0))^2 e^{j alpha}
                 - j Gamma_C / (2 pi (zeta - zeta0))

The first two terms are the circle theorem (Eq. 5.5) applied to the uniform
stream ``U zeta e^{-j alpha}``; the last is the bound vortex (anticlockwise
positive).  Written over :class:`workbench.numeric.Complex`.
"""

from __future__ import annotations

import math

from workbench.numeric import Complex

__all__ = ["uniform_flow_past_cylinder", "bound_vortex", "lifting_cylinder_conjugate_velocity"]


def uniform_flow_past_cylinder(
    zeta: Complex, zeta0: complex, r0: float, U: float, alpha, cross=0.0
) -> Complex:
    """``w e^{-j alpha} - conj(w e^{-j alpha}) (r0/(zeta - zeta0))^2``, ``w = U - j cross``.

    Eq. 5.2 without circulation for ``cross = 0``.  ``cross`` is a cross-stream
    component of the oncoming flow in the street frame (m/s; the relative
    flow ``U + j cross`` seen by a heaving foil, ``cross = y_v'``).
    """
    w_inf = Complex(U, -cross) * Complex.polar(1.0, -alpha)
    inv = 1.0 / (zeta - zeta0)
    return w_inf - (r0 * r0) * w_inf.conj() * inv * inv


def bound_vortex(zeta: Complex, zeta0: complex, circulation) -> Complex:
    """``-j Gamma / (2 pi (zeta - zeta0))``: anticlockwise vortex ``Gamma`` at the centre."""
    return Complex(0.0, -1.0 / (2.0 * math.pi)) * circulation / (zeta - zeta0)


def lifting_cylinder_conjugate_velocity(
    zeta: Complex, zeta0: complex, r0: float, U: float, alpha, circulation, cross=0.0
) -> Complex:
    """Conjugate velocity of the lifting cylinder, Eq. 5.2."""
    return uniform_flow_past_cylinder(zeta, zeta0, r0, U, alpha, cross) + bound_vortex(
        zeta, zeta0, circulation
    )
