"""Potential flow past a Joukowski foil in a Kármán vortex street (§5.1).

Public API (stable)::

    from workbench.flow import FoilInStreet, StreetSetup
    setup = StreetSetup()            # the §5.5.1 testbed, declared once (H_ROW = setup.h)
    model = setup.model()            # = FoilInStreet(chord=0.15, thickness=0.02, U=0.15,
                                     #                spacing=0.6, rho=1000.0, sensors=None)
    model.conjugate_velocity(z, phi, y_v, gamma, alpha)   # u - j v, complex ndarray
    model.pressure(z, phi, y_v, gamma, alpha)             # p - p_inf, Pa
    model.pressure_differences(phi, y_v, gamma, alpha)    # (..., n_sensors - 1), Pa
    model.pressure_differences_on_grid(phi, y_v, gamma, alpha)
    model.surface(n)                                      # foil contour, complex
    model.circulation(phi, y_v, gamma, alpha)             # Gamma_C, m^2/s
    model.measurement_function()                          # CasADi H(x, alpha)

See :mod:`workbench.flow.model` for the CasADi Function signatures and
``docs/flow_conventions.md`` for frames, signs and the sensor layout.
"""

from workbench.params import ParameterError

from .joukowski import JoukowskiFoil
from .model import FoilInStreet, VortexCoreWarning
from .setup import H_ROW, StreetSetup
from .street import VON_KARMAN_RATIO, KarmanStreet

__all__ = [
    "FoilInStreet",
    "H_ROW",
    "JoukowskiFoil",
    "KarmanStreet",
    "ParameterError",
    "StreetSetup",
    "VON_KARMAN_RATIO",
    "VortexCoreWarning",
]
