"""Pursuit tactics as desired pursuit angles ``delta*`` (§4.2.2, §2.5) and prey models.

The pursuer steers towards ``gamma_d = theta + delta*`` with the control law
Eq. 4.8; a tactic is a small frozen strategy object giving ``delta*``:

* :class:`PurePursuit` ``delta* = 0`` (Eq. 4.33);
* :class:`DeviatedPurePursuit` a constant ``delta*`` (Eq. 4.34);
* :class:`Intercept` the constant ``asin((m l / (b K1)) v2 sin delta2)`` from
  the initial geometry (Eq. 4.35);
* :class:`ParallelNavigation` the same expression evaluated continuously
  (Eq. 4.36).

For Eqs. 4.35–4.36 the argument of ``asin`` exceeds 1 when the prey's speed
across the line of sight exceeds the pursuer's mean speed: no intercept
course exists.  The simulation then steers at ``+-pi/2`` (the limit) and the
result reports the fraction of time this happened; nothing is hidden.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca

from workbench.models.sleigh import SleighParams
from workbench.params import (
    ParameterError,
    check_choice,
    check_finite,
    check_nonnegative,
    check_positive,
)

__all__ = [
    "PurePursuit",
    "DeviatedPurePursuit",
    "Intercept",
    "ParallelNavigation",
    "Tactic",
    "Prey",
    "TACTICS",
]


@dataclass(frozen=True)
class PurePursuit:
    """``delta* = 0``: head along the line of sight (Eq. 4.33)."""

    kind: ClassVar[str] = "pure_pursuit"

    def delta_star_bound(self, prm: SleighParams, v2_max: float) -> float:
        """``max_t |delta*(t)|`` for any prey of speed ``<= v2_max``."""
        return 0.0


@dataclass(frozen=True)
class DeviatedPurePursuit:
    """A constant pursuit angle ``delta*`` [rad] (Eq. 4.34)."""

    delta_star: float = -0.3
    kind: ClassVar[str] = "deviated_pure_pursuit"

    def __post_init__(self) -> None:
        check_finite("delta_star", self.delta_star, what="the constant pursuit angle in rad")
        if abs(self.delta_star) >= math.pi / 2:
            raise ParameterError(
                "delta_star",
                f"delta_star must satisfy |delta_star| < pi/2 "
                f"(got {self.delta_star!r}); beyond it the pursuer recedes",
                self.delta_star,
            )

    def delta_star_bound(self, prm: SleighParams, v2_max: float) -> float:
        return abs(self.delta_star)


def _intercept_bound(prm: SleighParams, v2_max: float) -> float:
    q = v2_max / prm.mean_speed_theory()
    return math.asin(q) if q <= 1.0 else math.pi / 2


@dataclass(frozen=True)
class Intercept:
    """Constant intercept angle from the initial geometry (Eq. 4.35)."""

    kind: ClassVar[str] = "intercept"

    def delta_star_bound(self, prm: SleighParams, v2_max: float) -> float:
        return _intercept_bound(prm, v2_max)


@dataclass(frozen=True)
class ParallelNavigation:
    """Intercept angle re-evaluated continuously (Eq. 4.36)."""

    kind: ClassVar[str] = "parallel_navigation"

    def delta_star_bound(self, prm: SleighParams, v2_max: float) -> float:
        return _intercept_bound(prm, v2_max)


Tactic = PurePursuit | DeviatedPurePursuit | Intercept | ParallelNavigation
TACTICS = {
    cls.kind: cls for cls in (PurePursuit, DeviatedPurePursuit, Intercept, ParallelNavigation)
}


def intercept_argument(prm_ml_over_bK1, v2, delta2, *, sin=ca.sin):
    """``(m l / (b K1)) v2 sin(delta2)``, the argument of asin in Eqs. 4.35–4.36."""
    return prm_ml_over_bK1 * v2 * sin(delta2)


@dataclass(frozen=True)
class Prey:
    """A target moving at constant speed with a bounded turning rate.

    Parameters
    ----------
    v2 : float
        Speed [m/s], >= 0.
    omega2 : float
        Maximum turning rate [rad/s], >= 0.
    behaviour : {"straight", "circle", "weave", "evade"}
        ``straight``: constant heading (non-manoeuvring); ``circle``: turns at
        ``omega2``; ``weave``: turning rate ``omega2 sin(2 pi t / weave_period)``
        (slowly manoeuvring); ``evade``: turns at up to ``omega2`` to flee
        along the line of sight, the worst case for ``r'`` (Eq. 4.1).
    heading : float
        Initial heading [rad].
    weave_period : float
        Period of the weave [s].
    """

    v2: float = 0.05
    omega2: float = 0.0
    behaviour: str = "straight"
    heading: float = 0.0
    weave_period: float = 20.0

    BEHAVIOURS: ClassVar[tuple[str, ...]] = ("straight", "circle", "weave", "evade")

    def __post_init__(self) -> None:
        check_nonnegative("v2", self.v2, what="the prey speed in m/s")
        check_nonnegative("omega2", self.omega2, what="the prey's maximum turning rate in rad/s")
        check_choice("behaviour", self.behaviour, self.BEHAVIOURS, what="the prey behaviour")
        check_finite("heading", self.heading, what="the prey's initial heading in rad")
        check_positive("weave_period", self.weave_period, what="the weave period in s")
