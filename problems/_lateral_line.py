"""Parameters shared by the three observability problems (Free 2019, §5.3–5.5).

``observability-map``, ``observability-path`` and ``sensor-placement`` all
score gramians of the lateral-line foil (the flow model of §5.1–5.2) along
the 20 Hz closed loop of §5.3.  Their flow, foil, closed-loop, sampling and
state-scaling fields are declared once here, in :class:`LateralLineParams`,
which each problem's frozen params dataclass inherits; every field name is a
``--params`` JSON key and stays as it is.

This module starts with ``_`` so the problem registry skips it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.flow import StreetSetup
from workbench.models.foil import TRACKABLE_DAMPING
from workbench.params import check_finite, check_int, check_positive, check_range, check_size

__all__ = ["LateralLineParams", "PUBLISHED_DAMPING", "MAX_PERIODS", "MAX_SAMPLES"]

#: The damping printed in §5.3.3, kg/s; untrackable (errata E5.3-1, E5.4-3), reported beside b.
PUBLISHED_DAMPING = 15.0

#: Size limits of a gramian horizon: street periods, and pressure samples in it (the
#: published horizon has 80: one period a/U = 4 s at 20 Hz).
MAX_PERIODS = 1000
MAX_SAMPLES = 10**6


@dataclass(frozen=True)
class LateralLineParams:
    """Flow, foil, closed-loop and gramian-scaling parameters (defaults: §5.3, §5.5.1)."""

    U: float = StreetSetup.U  #: freestream speed, m/s (§5.5.1)
    spacing: float = StreetSetup.spacing  #: street spacing a, m (§5.5.1)
    gamma: float = StreetSetup.gamma  #: vortex strength, m^2/s (§5.5.1)
    chord: float = StreetSetup.chord  #: foil chord, m (§5.5.1)
    thickness: float = StreetSetup.thickness  #: foil thickness, m (§5.5.1)
    rho: float = StreetSetup.rho  #: water density, kg/m^3
    R_p: float = StreetSetup.R_p  #: pressure-difference noise variance, Pa^2 (§5.5.1)
    m: float = 0.5  #: moving mass, kg (not published; workbench.models.foil)
    #: damping, kg/s: workbench.models.foil.TRACKABLE_DAMPING (1.5); the printed 15 kg/s
    #: (§5.3.3) cannot track Eqs. 5.29-5.30 under |alpha| <= 15 deg (errata E5.3-1, E5.4-3)
    b: float = TRACKABLE_DAMPING
    S: float = 0.015  #: lifting area, m^2 (workbench.models.foil)
    k_p: float = 5.0  #: proportional gain, 1/s^2 (Eq. 5.27, §5.3.3)
    k_d: float = 5.0  #: derivative gain, 1/s (Eq. 5.27, §5.3.3)
    alpha_max: float = math.radians(15.0)  #: angle-of-attack limit, rad
    sample_rate: float = 20.0  #: pressure sampling rate, Hz (§5.3.3)
    n_periods: int = 1  #: gramian horizon in street periods a/U
    scale_phi: float = 1.0  #: state scale of phi, rad (issue 6)
    scale_y_v: float = 0.1  #: state scale of y_v, m (issue 6)
    scale_gamma: float = 0.05  #: state scale of gamma, m^2/s (issue 6)

    def __post_init__(self):
        for name, what in (
            ("U", "the freestream speed in m/s"),
            ("spacing", "the street spacing a in m"),
            ("chord", "the foil chord in m"),
            ("thickness", "the foil thickness in m"),
            ("rho", "the water density in kg/m^3"),
            ("R_p", "the pressure-difference noise variance in Pa^2"),
            ("m", "the moving mass in kg"),
            ("S", "the lifting area in m^2"),
            ("k_p", "the proportional gain in 1/s^2 (Eq. 5.27)"),
            ("k_d", "the derivative gain in 1/s (Eq. 5.27)"),
            ("sample_rate", "the pressure sampling rate in Hz"),
            ("scale_phi", "the state scale of phi in rad"),
            ("scale_y_v", "the state scale of y_v in m"),
            ("scale_gamma", "the state scale of gamma in m^2/s"),
        ):
            check_positive(name, getattr(self, name), what=what)
        check_finite("gamma", self.gamma, what="the vortex strength in m^2/s (either sign)")
        check_range("b", self.b, 0.0, None, what="the damping in kg/s (Eq. 5.25)")
        check_range(
            "alpha_max",
            self.alpha_max,
            0.0,
            math.pi / 2,
            lo_inclusive=False,
            what="the angle-of-attack limit in rad",
        )
        check_int(
            "n_periods",
            self.n_periods,
            minimum=1,
            maximum=MAX_PERIODS,
            what="the gramian horizon in street periods",
        )
        check_size(
            "n_periods x sample_rate",
            self.n_periods * self.spacing / self.U * self.sample_rate,
            MAX_SAMPLES,
            limit_name="MAX_SAMPLES",
            unit="samples",
            what="the pressure samples of one gramian horizon; lower n_periods or sample_rate",
        )

    # -------------------------------------------------------------- builders
    def street(self) -> StreetSetup:
        """The §5.5.1 set-up (foil, flow, street, noise) of these parameters."""
        return StreetSetup(
            chord=self.chord,
            thickness=self.thickness,
            U=self.U,
            spacing=self.spacing,
            rho=self.rho,
            gamma=self.gamma,
            R_p=self.R_p,
        )

    def setup(self):
        """The gramian setup (flow model, noise, state scales) of these parameters."""
        from workbench.observability.foil_setup import FoilObservabilitySetup

        return FoilObservabilitySetup(
            chord=self.chord,
            thickness=self.thickness,
            U=self.U,
            spacing=self.spacing,
            rho=self.rho,
            gamma=self.gamma,
            R_p=self.R_p,
            state_scale=(self.scale_phi, self.scale_y_v, self.scale_gamma),
        )

    def dynamics(self, b: float | None = None):
        """The foil dynamics of §5.3 (``b`` overrides the damping, e.g. the printed 15 kg/s)."""
        from workbench.models.foil import FoilDynamicsParams

        return FoilDynamicsParams(
            m=self.m,
            b=self.b if b is None else b,
            U=self.U,
            rho=self.rho,
            S=self.S,
            a=self.spacing,
            k_p=self.k_p,
            k_d=self.k_d,
            alpha_max=self.alpha_max,
        )
