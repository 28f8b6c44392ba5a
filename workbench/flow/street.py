"""Inclined Kármán vortex street (Eq. 5.3) and its conjugate velocity.

Street coordinates.  Let ``s`` be a point in the street-aligned frame
(frame A of Fig. 5.2: real axis downstream), ``z_v = x_v + j y_v`` the
primary vortex and ``d = a/2 + j h`` the offset of the second row.  With the
vortex convention of Eq. 2.2 (``-j Gamma/(2 pi) log z`` is an anticlockwise
vortex of circulation ``Gamma``), the street whose primary vortex is
anticlockwise with circulation ``+gamma`` (as §5.1 describes it) is

    F_A(s) = -j gamma/(2 pi) [log sin(pi (s - z_v)/a) - log sin(pi (s - z_v - d)/a)]

    dF_A/ds = -j gamma/(2 a) [cot(pi (s - z_v)/a) - cot(pi (s - z_v - d)/a)].

Eq. 5.3 as printed carries ``+j gamma/(2 pi)``, which makes the primary
vortex clockwise for ``gamma > 0`` (see ``docs/errata.md``).  Rows: vortices
``+gamma`` at ``z_v + N a`` and ``-gamma`` at ``z_v + d + N a``
(``N = 0, ±1, ...``); the lower row anticlockwise, the upper clockwise, i.e.
the drag wake of a bluff body (Fig. 1.2a).

In the circle plane the street is inclined by the angle of attack:
``s = zeta exp(-j alpha)`` (Eq. 5.3), handled by the caller.

The vortex spacing ratio is von Kármán's ``h = a asinh(1)/pi`` (§5.2.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.numeric import Complex
from workbench.params import check_positive

__all__ = ["KarmanStreet", "VON_KARMAN_RATIO"]

#: von Kármán's stable spacing ratio h/a = asinh(1)/pi ≈ 0.2805 (§5.2.5, Ref. [73])
VON_KARMAN_RATIO = math.asinh(1.0) / math.pi


@dataclass(frozen=True)
class KarmanStreet:
    """Two infinite rows of point vortices, spacing ``a``, row gap ``h``.

    Parameters
    ----------
    spacing : float
        Horizontal spacing ``a`` of like-signed vortices, m (§5.5.1: 0.6 m).

    Attributes
    ----------
    h : float
        Vertical row separation ``a asinh(1)/pi`` (§5.2.5).
    """

    spacing: float = 0.6
    h: float = field(init=False)

    def __post_init__(self):
        a = check_positive("spacing", self.spacing, what="the vortex spacing a in m (§5.2.5)")
        object.__setattr__(self, "h", a * VON_KARMAN_RATIO)

    @property
    def offset(self) -> complex:
        """Position of the second row relative to the first, ``a/2 + j h``."""
        return complex(0.5 * self.spacing, self.h)

    def x_v(self, phi):
        """Downstream position of the primary vortex, ``x_v = a phi / (2 pi)`` (Eq. 5.23)."""
        return self.spacing * phi / (2.0 * math.pi)

    def self_induced_speed(self, gamma):
        """Speed of every vortex induced by the rest of the street, ``(gamma/2a) tanh(pi h/a)``.

        Directed upstream (``-a1``) for ``gamma > 0`` (Lamb, *Hydrodynamics*,
        §156); ``gamma / (2 sqrt(2) a)`` at von Kármán's ratio.  Eq. 5.26
        assumes the street advects at ``U`` and neglects it.
        """
        return gamma / (2.0 * self.spacing) * math.tanh(math.pi * self.h / self.spacing)

    def conjugate_velocity(self, s: Complex, z_v: Complex, gamma) -> Complex:
        """``dF_A/ds`` at street-frame points ``s`` (see module docstring)."""
        k = math.pi / self.spacing
        q = s - z_v
        bracket = (q * k).cot() - ((q - self.offset) * k).cot()
        return bracket * Complex(0.0, -gamma / (2.0 * self.spacing))

    def stream_function(self, s: Complex, z_v: Complex, gamma):
        """``Im F_A(s) = -gamma/(2 pi) [log|sin(pi q/a)| - log|sin(pi (q-d)/a)|]``."""
        k = math.pi / self.spacing
        q = s - z_v
        return (
            -gamma
            / (2.0 * math.pi)
            * ((q * k).log_abs_sin() - ((q - self.offset) * k).log_abs_sin())
        )

    def vortices(self, z_v: complex, n_periods: int = 2):
        """Street-frame positions and circulations of the vortices with ``|N| <= n_periods``.

        Returns
        -------
        positions : numpy.ndarray of complex
        circulations : numpy.ndarray of float, in units of gamma (+1 / -1)
        """
        n = np.arange(-n_periods, n_periods + 1)
        row1 = complex(z_v) + n * self.spacing
        row2 = row1 + self.offset
        return np.concatenate([row1, row2]), np.concatenate([np.ones(n.size), -np.ones(n.size)])

    def distance_to_nearest_vortex(self, s: np.ndarray, z_v: np.ndarray) -> np.ndarray:
        """Street-frame distance from ``s`` to the nearest vortex of either row (numpy)."""
        a = self.spacing
        out = []
        for shift in (0.0, self.offset):
            q = np.asarray(s) - np.asarray(z_v) - shift
            xr = q.real - a * np.round(q.real / a)
            out.append(np.hypot(xr, q.imag))
        return np.minimum(out[0], out[1])
