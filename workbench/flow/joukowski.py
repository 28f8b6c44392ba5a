"""Joukowski foil geometry: the map, its derivative and its inverse (§5.1.2).

The foil plane ``z`` and the circle plane ``zeta`` are related by the
Joukowski transformation (Eq. 5.10)

    z = zeta + c**2 / zeta,     c = chord / 4,

applied to the circle of centre ``zeta0`` and radius ``r0`` (Eqs. 5.11-5.12,
uncambered, ``h_a = 0``):

    zeta0 = -thickness / (3 sqrt 3),    r0 = c + thickness / (3 sqrt 3),

so the circle passes through the critical point ``zeta = c`` (the trailing
edge, ``z = 2c``) and encloses ``zeta = -c``.

The inverse (Eq. 5.14 corrected, see ``docs/errata.md``) is the root of
``zeta**2 - z zeta + c**2 = 0`` outside the circle ``|zeta| = c``:

    zeta(z) = (z + sqrt(z - 2c) sqrt(z + 2c)) / 2

with principal square roots, the sign of the product fixed so that
``|zeta| >= c``; its branch cut is the segment ``[-2c, 2c]``, which lies
inside the foil, so the inverse is analytic on the whole flow domain (no
``sgn(Re z)`` switch, which fails on the imaginary axis).

All functions take and return :class:`workbench.numeric.Complex`, so they
work on floats, numpy arrays and CasADi expressions alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.numeric import Complex
from workbench.numeric import backend as bk
from workbench.params import ParameterError, check_positive

__all__ = ["JoukowskiFoil"]

_SQRT27 = 3.0 * math.sqrt(3.0)


@dataclass(frozen=True)
class JoukowskiFoil:
    """Uncambered Joukowski foil of given chord and maximum thickness.

    Parameters
    ----------
    chord : float
        Chord length ``l`` in m (Eq. 5.10, ``c = l/4``); default 0.15 m (§5.5.1).
    thickness : float
        Maximum thickness ``t_a`` in m (Eqs. 5.11-5.12); default 0.02 m (§5.5.1).
        Valid range ``0 < thickness < chord``.  Eq. 5.12 is the thin-foil
        relation: the mapped foil's true maximum thickness has a relative
        error ``O(t/l)`` (-8.7 % for the defaults; see :meth:`measured_thickness`).

    Examples
    --------
    >>> foil = JoukowskiFoil()
    >>> round(foil.r0, 6), round(foil.zeta0, 6)
    (0.041349, -0.003849)
    """

    chord: float = 0.15
    thickness: float = 0.02
    c: float = field(init=False)
    zeta0: float = field(init=False)
    r0: float = field(init=False)

    def __post_init__(self):
        chord = check_positive("chord", self.chord, what="the foil chord length in m (Eq. 5.10)")
        t = check_positive(
            "thickness", self.thickness, what="the foil maximum thickness in m (Eq. 5.12)"
        )
        if not t < chord:
            raise ParameterError(
                "thickness",
                f"thickness must be < chord (got thickness={t!r}, chord={chord!r}); "
                "thickness is the maximum foil thickness in m (Eq. 5.12)",
            )
        eps = t / _SQRT27
        object.__setattr__(self, "c", chord / 4.0)
        object.__setattr__(self, "zeta0", -eps)
        object.__setattr__(self, "r0", chord / 4.0 + eps)

    # ---------------------------------------------------------------- landmarks
    @property
    def theta_te(self) -> float:
        """Circle-plane angle of the trailing edge about ``zeta0`` (0: uncambered)."""
        return 0.0

    @property
    def zeta_te(self) -> float:
        """Circle-plane trailing edge ``zeta = c`` (the critical point of the map)."""
        return self.c

    @property
    def z_te(self) -> float:
        """Foil-plane trailing edge ``z = 2c``."""
        return 2.0 * self.c

    @property
    def z_le(self) -> float:
        """Foil-plane leading edge, image of ``zeta0 - r0``."""
        zl = self.zeta0 - self.r0
        return zl + self.c**2 / zl

    # ---------------------------------------------------------------- the map
    def to_foil_plane(self, zeta: Complex) -> Complex:
        """Joukowski map ``z = zeta + c^2/zeta`` (Eq. 5.10)."""
        return zeta + (self.c**2) / zeta

    def dz_dzeta(self, zeta: Complex) -> Complex:
        """Derivative ``dz/dzeta = 1 - (c/zeta)^2`` (Eq. 5.13)."""
        return 1.0 - (self.c**2) / (zeta * zeta)

    def to_circle_plane(self, z: Complex) -> Complex:
        """Inverse map ``zeta(z) = (z + sqrt(z-2c) sqrt(z+2c))/2`` (Eq. 5.14 corrected)."""
        two_c = 2.0 * self.c
        s = (z - two_c).sqrt() * (z + two_c).sqrt()
        # pick the root with |zeta| >= c explicitly: |z + s|^2 - |z - s|^2 = 4 Re(conj(z) s).
        # This only matters on the real axis left of -2c, where a negative-zero
        # imaginary part would otherwise select the interior root.
        flip = (z.re * s.re + z.im * s.im) < 0
        s = Complex(bk.where(flip, -s.re, s.re), bk.where(flip, -s.im, s.im))
        return 0.5 * (z + s)

    def circle_point(self, theta) -> Complex:
        """``zeta0 + r0 exp(j theta)``: a point of the circle in the circle plane."""
        return self.zeta0 + Complex.polar(self.r0, theta)

    def radius_ratio(self, zeta: Complex):
        """``|zeta - zeta0| / r0``: < 1 inside the foil, 1 on it, > 1 outside."""
        return (zeta - self.zeta0).abs() / self.r0

    # ---------------------------------------------------------------- contour
    def surface(self, n: int) -> np.ndarray:
        """``n`` points on the foil contour (foil-plane, foil-fixed frame).

        The points are images of equally spaced circle angles
        ``theta_k = 2 pi k / n`` starting at the trailing edge and running
        anticlockwise (upper surface first).

        Returns
        -------
        numpy.ndarray of complex, shape (n,)
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
            raise ParameterError(
                "n", f"n must be an integer >= 3 (got {n!r}); n is the number of surface points"
            )
        theta = 2.0 * np.pi * np.arange(n) / n
        return self.to_foil_plane(self.circle_point(theta)).to_numpy()

    def surface_angle_at_chord_fraction(self, fraction: float, side: str) -> float:
        """Circle angle of the surface point at ``x = x_le + fraction * (x_te - x_le)``.

        Parameters
        ----------
        fraction : float
            Chordwise position from the leading edge, in (0, 1).
        side : {"upper", "lower"}
        """
        from scipy.optimize import brentq

        if not 0.0 < float(fraction) < 1.0:
            raise ParameterError(
                "fraction",
                f"fraction must be in (0, 1) (got {fraction!r}); fraction is "
                "the chordwise position from the leading edge",
            )
        if side not in ("upper", "lower"):
            raise ParameterError("side", f"side must be one of ['upper', 'lower'] (got {side!r})")
        x_target = self.z_le + float(fraction) * (self.z_te - self.z_le)

        def x_of(theta):
            return float(self.to_foil_plane(self.circle_point(theta)).re) - x_target

        # x decreases monotonically from the trailing edge (0) to the leading edge (pi)
        theta = brentq(x_of, 0.0, np.pi, xtol=1e-15, rtol=1e-15)
        return theta if side == "upper" else 2.0 * np.pi - theta

    def measured_thickness(self, n: int = 4001) -> float:
        """Maximum thickness of the mapped contour, sampled at ``n`` circle angles."""
        theta = np.linspace(0.0, np.pi, n)
        z = self.to_foil_plane(self.circle_point(theta)).to_numpy()
        return float(2.0 * np.max(z.imag))

    @property
    def measured_chord(self) -> float:
        """Trailing-edge to leading-edge distance of the mapped contour."""
        return float(self.z_te - self.z_le)
