"""The lateral-line set-up of §5.5.1, declared once.

The testbed of Free (2019, §5.5.1): a 15 cm chord, 2 cm thick uncambered
Joukowski foil with four pressure sensors in a 15 cm/s freestream, the fin
shedding a Kármán street of spacing 0.6 m and vortex strength
0.0605 m²/s, pressure-difference noise variance 49 Pa².  The flow model,
the foil dynamics, the observability set-up and the lateral-line problems
take their defaults from :class:`StreetSetup`; nothing else repeats them.

Examples
--------
>>> s = StreetSetup()
>>> round(s.h, 4), round(H_ROW, 4)        # row gap h = a asinh(1)/pi (§5.2.5)
(0.1683, 0.1683)
>>> round(s.period, 3)                    # a / U, s
4.0
>>> StreetSetup(spacing=0.3).h == 0.3 * StreetSetup.ratio
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from workbench.params import ParameterError, check_positive

from .street import VON_KARMAN_RATIO

if TYPE_CHECKING:
    from .model import FoilInStreet

__all__ = ["StreetSetup", "H_ROW"]


@dataclass(frozen=True)
class StreetSetup:
    """Foil, flow, street and sensors of the §5.5.1 testbed (frozen, hashable).

    Parameters
    ----------
    chord : float
        Foil chord ``l``, m (15 cm, §5.5.1).
    thickness : float
        Maximum foil thickness ``t_a``, m (2 cm, §5.5.1), ``< chord``.
    U : float
        Freestream speed, m/s (15 cm/s, §5.5.1).
    spacing : float
        Street spacing ``a`` of like-signed vortices, m (0.6 m).
    rho : float
        Water density, kg/m³ (1000).
    gamma : float
        Nominal vortex strength ``γ``, m²/s (0.0605, §5.5.1), finite and nonzero.
    R_p : float
        Pressure-difference noise variance, Pa² (49, §5.5.1; ``R = diag(R_p)``, Eq. 5.21).
    sensors : tuple of complex, optional
        Sensor positions on the foil (foil frame, m); ``None``: the flow
        model's default four-sensor layout (Fig. 5.2, :mod:`workbench.flow.sensors`).

    Attributes
    ----------
    ratio : float
        The street's ratio ``h/a = asinh(1)/π`` (von Kármán's stable street, §5.2.5).
    """

    chord: float = 0.15
    thickness: float = 0.02
    U: float = 0.15
    spacing: float = 0.6
    rho: float = 1000.0
    gamma: float = 0.0605
    R_p: float = 49.0
    sensors: tuple[complex, ...] | None = None

    ratio: ClassVar[float] = VON_KARMAN_RATIO

    def __post_init__(self):
        check_positive("chord", self.chord, what="the foil chord in m (§5.5.1)")
        check_positive("thickness", self.thickness, what="the foil thickness in m (§5.5.1)")
        check_positive("U", self.U, what="the freestream speed in m/s (§5.5.1)")
        check_positive("spacing", self.spacing, what="the street spacing a in m (§5.5.1)")
        check_positive("rho", self.rho, what="the water density in kg/m^3")
        check_positive(
            "R_p", self.R_p, what="the pressure-difference noise variance in Pa^2 (§5.5.1)"
        )
        if not (
            isinstance(self.gamma, (int, float)) and math.isfinite(self.gamma) and self.gamma != 0.0
        ):
            raise ParameterError(
                "gamma",
                f"gamma must be finite and nonzero (got {self.gamma!r}); "
                "gamma is the vortex strength in m^2/s (§5.5.1)",
                self.gamma,
            )
        if self.sensors is not None:
            object.__setattr__(
                self, "sensors", tuple(complex(z) for z in np.asarray(self.sensors).ravel())
            )

    @property
    def h(self) -> float:
        """Row separation ``h = a asinh(1)/π``, m (§5.2.5)."""
        return self.spacing * self.ratio

    @property
    def omega(self) -> float:
        """Phase rate ``φ̇ = 2πU/a``, rad/s (Eq. 5.26)."""
        return 2.0 * math.pi * self.U / self.spacing

    @property
    def period(self) -> float:
        """Street period ``a/U``, s."""
        return self.spacing / self.U

    def model(self) -> FoilInStreet:
        """The flow model :class:`~workbench.flow.FoilInStreet` of this set-up (built once)."""
        return _model(self)


@lru_cache(maxsize=16)
def _model(setup: StreetSetup) -> FoilInStreet:
    from .model import FoilInStreet

    sensors = None if setup.sensors is None else np.array(setup.sensors, dtype=complex)
    return FoilInStreet(
        chord=setup.chord,
        thickness=setup.thickness,
        U=setup.U,
        spacing=setup.spacing,
        rho=setup.rho,
        sensors=sensors,
    )


#: Row separation of the §5.5.1 street, ``0.6 asinh(1)/π`` ≈ 0.1683 m.
H_ROW = StreetSetup().h
