"""Two-agent range dynamics (Free 2019, Eqs. 4.1–4.3, 4.22).

With ``r e^{j theta} = (x2 - x1) + j (y2 - y1)`` and ``delta_i = gamma_i - theta``
the angle of agent ``i``'s velocity from the line of sight,

    r'         = v2 cos(delta2) - v1 cos(delta1)      (4.1)
    r theta'   = v2 sin(delta2) - v1 sin(delta1)      (4.2)

so ``r' < 0`` whenever ``|delta1| < arccos((v2 / v1) cos(delta2))`` (4.3, 4.22).
Works on floats, numpy arrays and CasADi symbols alike.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["range_rates", "closing_angle", "wrap_angle"]


def range_rates(r, v1, delta1, v2, delta2, *, cos=np.cos, sin=np.sin):
    """``(r', theta')`` from Eqs. 4.1–4.2.

    Parameters
    ----------
    r : float or array
        Range [m], > 0.
    v1, v2 : float or array
        Speeds of pursuer and target [m/s].
    delta1, delta2 : float or array
        Velocity angles from the line of sight [rad].
    cos, sin : callables
        ``numpy`` (default) or ``casadi`` functions.
    """
    rdot = v2 * cos(delta2) - v1 * cos(delta1)
    thetadot = (v2 * sin(delta2) - v1 * sin(delta1)) / r
    return rdot, thetadot


def closing_angle(speed_ratio: float, delta2: float = 0.0) -> float:
    """``alpha = arccos((v2 / v1) cos(delta2))`` [rad] (Eq. 4.22).

    Returns
    -------
    float
        The largest ``|delta1|`` with guaranteed closing; ``nan`` if
        ``(v2/v1) cos(delta2) > 1`` (no heading closes the range).
    """
    c = speed_ratio * math.cos(delta2)
    if c > 1.0:
        return math.nan
    return math.acos(max(c, -1.0))


def wrap_angle(angle):
    """Wrap to ``(-pi, pi]`` (numpy)."""
    return np.pi - np.mod(np.pi - np.asarray(angle), 2.0 * np.pi)
