"""Pressure-sensor layout on the foil (§5.1.3, Fig. 5.2).

Sensors sit on the foil surface.  A layout is given in the foil plane
(complex ``z``, foil-fixed frame) and stored as circle-plane angles
``theta_i`` about ``zeta0`` (``zeta_i = zeta0 + r0 exp(j theta_i)``), so that
the model evaluates each sensor exactly on the streamline.

Default layout (four sensors "distributed on the forefront of the body",
Fig. 5.2; the figure gives no coordinates, so we document ours): on the
upper surface at 20 % and 7 % of the chord from the leading edge, then on
the lower surface at 7 % and 20 %, ordered along the contour (upper aft,
upper fore, lower fore, lower aft).  For the default foil (chord 0.15 m,
thickness 0.02 m) these are, in metres, approximately
``(-0.0456, +0.0089)``, ``(-0.0652, +0.0060)``, ``(-0.0652, -0.0060)``,
``(-0.0456, -0.0089)``; ``FoilInStreet.sensors`` gives the exact values.
"""

from __future__ import annotations

import numpy as np

from workbench.params import ParameterError

from .joukowski import JoukowskiFoil

__all__ = ["DEFAULT_LAYOUT", "default_sensor_angles", "sensor_angles_from_positions"]

#: (side, chordwise fraction from the leading edge) of the default sensors, in contour order
DEFAULT_LAYOUT = (("upper", 0.20), ("upper", 0.07), ("lower", 0.07), ("lower", 0.20))


def default_sensor_angles(foil: JoukowskiFoil) -> np.ndarray:
    """Circle-plane angles of the default four-sensor layout (module docstring)."""
    return np.array([foil.surface_angle_at_chord_fraction(f, side) for side, f in DEFAULT_LAYOUT])


def sensor_angles_from_positions(foil: JoukowskiFoil, sensors, tol: float) -> np.ndarray:
    """Validate foil-plane sensor positions and return their circle angles.

    Parameters
    ----------
    foil : JoukowskiFoil
    sensors : array_like
        Complex positions (shape (n,)) or real pairs (shape (n, 2)), n >= 2, in m.
    tol : float
        Accepted relative distance from the surface in the circle plane,
        ``| |zeta - zeta0|/r0 - 1 | <= tol``; positions within it are placed
        exactly on the surface at the same circle angle.

    Raises
    ------
    ParameterError
        If the layout has the wrong shape, non-finite entries, fewer than two
        sensors, or a sensor off the surface.
    """
    arr = np.asarray(sensors)
    if arr.ndim == 2 and arr.shape[1] == 2 and not np.iscomplexobj(arr):
        arr = arr[:, 0] + 1j * arr[:, 1]
    if arr.ndim != 1 or arr.size < 2:
        raise ParameterError(
            "sensors",
            f"sensors must be a sequence of at least 2 complex positions or an "
            f"(n, 2) array of (x, y) in m (got shape {np.shape(sensors)})",
        )
    try:
        z = arr.astype(complex)
    except (TypeError, ValueError):
        raise ParameterError(
            "sensors", f"sensors must be numeric positions in m (got {sensors!r})"
        ) from None
    if not np.all(np.isfinite(z)):
        raise ParameterError("sensors", f"sensors must be finite (got {z!r})")
    from workbench.numeric import Complex

    zeta = foil.to_circle_plane(Complex.from_complex(z)).to_numpy()
    ratio = np.abs(zeta - foil.zeta0) / foil.r0
    off = np.abs(ratio - 1.0) > tol
    if np.any(off):
        i = int(np.flatnonzero(off)[0])
        raise ParameterError(
            "sensors",
            f"sensors[{i}] = {z[i]!r} is not on the foil surface (|zeta - zeta0|/r0 = {ratio[i]:.9g}, "
            f"valid range 1 ± {tol:g}); place sensors with FoilInStreet.surface() or "
            "JoukowskiFoil.surface_angle_at_chord_fraction()",
        )
    return np.angle(zeta - foil.zeta0)
