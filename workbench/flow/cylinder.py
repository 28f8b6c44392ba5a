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


def uniform_flow_past_cylinder(zeta: Complex, zeta0: complex, r0: float, U: float, alpha) -> Complex:
    """``U e^{-j alpha} - U (r0/(zeta - zeta0))^2 e^{j alpha}`` (Eq. 5.2 without circulation)."""
    rot = Complex.polar(1.0, -alpha)
    inv = 1.0 / (zeta - zeta0)
    return U * rot - (U * r0 * r0) * rot.conj() * inv * inv


def bound_vortex(zeta: Complex, zeta0: complex, circulation) -> Complex:
    """``-j Gamma / (2 pi (zeta - zeta0))``: anticlockwise vortex ``Gamma`` at the centre."""
    return Complex(0.0, -1.0 / (2.0 * math.pi)) * circulation / (zeta - zeta0)


def lifting_cylinder_conjugate_velocity(zeta: Complex, zeta0: complex, r0: float, U: float,
                                        alpha, circulation) -> Complex:
    """Conjugate velocity of the lifting cylinder, Eq. 5.2."""
    return uniform_flow_past_cylinder(zeta, zeta0, r0, U, alpha) + bound_vortex(zeta, zeta0, circulation)
