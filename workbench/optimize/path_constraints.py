"""Admissibility of a reference path through the street (issue 6 constraints).

Each constraint is written ``g ≥ 0`` at a node (phase φ, path value y_v,
applied angle of attack α), identically over floats and CasADi symbols:

``wall_upper``, ``wall_lower``
    the foil stays inside the test section:
    ``|y_v + h/2| ≤ wall_half_width − wall_margin``.  The street is centred
    in the tank (its centre line, ``h/2`` above the primary row, is the
    tank's), so the foil's position in the tank is ``−(y_v + h/2)``.
``sensor_vortex``
    no measurement through a vortex core: every sensor is at least
    ``min_sensor_vortex_distance`` from every street vortex.
``vortex_body``
    no vortex through the foil: every vortex at least
    ``min_vortex_body_clearance`` outside the foil's circle.
``vortex_trailing_edge``
    no vortex within ``min_vortex_trailing_edge_distance`` of the trailing
    edge, where the Kutta circulation (and every pressure) is singular.
``alpha_upper``, ``alpha_lower``
    the path is trackable without saturation, ``|α| ≤ α_max``.

Distances are measured in the circle plane, where the street is defined and
its singularities sit (§5.1: the street vortices are at
``ζ = (x_v + N a + j y_v) e^{jα}`` and ``(x_v + (N + ½) a + j (y_v + h)) e^{jα}``,
``x_v = a φ / 2π``); sensors are their circle-plane images.  Distances are
compared squared, so every constraint is smooth.

Vortices that cannot violate any distance constraint at a node are dropped
from it.  The phase of every node is fixed and only ``y_v`` and α are
decisions, and ``|ζ_j − ζ₀| ≥ |ζ_j| − |ζ₀| ≥ |x_j| − |ζ₀|`` for a vortex at
street-frame ``x_j`` (the rotation by α keeps ``|ζ_j|``), so a vortex with
``|x_j| > |ζ₀| + R`` — R the largest of ``r₀ + min_vortex_body_clearance``,
``max_s |ζ_s − ζ₀| + min_sensor_vortex_distance`` and
``|ζ_te − ζ₀| + min_vortex_trailing_edge_distance`` — satisfies all of them
for every ``y_v`` and α (:attr:`PathGeometry.relevance_window`): the pruned
set is exact.  (Before issue 15 a fixed window of 0.45 m was used,
:data:`RELEVANCE_WINDOW`, which kept about four times as many constraints.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import ParameterError

__all__ = ["PathGeometry", "node_constraints", "CONSTRAINT_FAMILIES", "RELEVANCE_WINDOW"]

#: Families of constraints, in the order :func:`node_constraints` emits them.
CONSTRAINT_FAMILIES = (
    "wall_upper",
    "wall_lower",
    "alpha_upper",
    "alpha_lower",
    "sensor_vortex",
    "vortex_body",
    "vortex_trailing_edge",
)
#: Vortices farther than this downstream (street frame) from the circle
#: centre cannot violate any distance constraint: > r0 + every minimum distance
#: + the rotation shift ``|y|`` sin α_max for ``|y|`` ≤ 0.5 m, α ≤ 30°.
RELEVANCE_WINDOW = 0.45


@dataclass(frozen=True)
class PathGeometry:
    """Geometry of the foil, sensors and street for the constraints.

    Attributes
    ----------
    spacing, h : float
        Street spacing a and row separation h [m].
    zeta_sensors : tuple of complex
        Sensor positions in the circle plane [m].
    zeta0, r0, zeta_te : float
        Circle centre (real, uncambered foil), radius and trailing edge [m].
    wall_half_width, wall_margin : float
        Test-section half width (0.125 m, §5.5.1) and the clearance kept from it [m].
    min_sensor_vortex_distance, min_vortex_body_clearance,
    min_vortex_trailing_edge_distance : float
        Minimum distances [m] (see the module docstring).
    alpha_max : float
        Angle-of-attack limit [rad].
    """

    spacing: float
    h: float
    zeta_sensors: tuple
    zeta0: complex
    r0: float
    zeta_te: float
    wall_half_width: float
    wall_margin: float
    min_sensor_vortex_distance: float
    min_vortex_body_clearance: float
    min_vortex_trailing_edge_distance: float
    alpha_max: float

    def __post_init__(self):
        for name in ("wall_half_width", "alpha_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(name, f"{name} must be > 0 (got {v!r})", v)
        for name in (
            "wall_margin",
            "min_sensor_vortex_distance",
            "min_vortex_body_clearance",
            "min_vortex_trailing_edge_distance",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(
                    name,
                    f"{name} must be >= 0 and finite (got {v!r}); it is a minimum distance in m",
                    v,
                )

    @classmethod
    def from_model(cls, model, **limits) -> "PathGeometry":
        """Geometry of a ``workbench.flow.FoilInStreet`` plus the named limits."""
        f = model.foil
        return cls(
            spacing=model.spacing,
            h=model.h,
            zeta_sensors=tuple(complex(z) for z in model.to_circle_plane(model.sensors)),
            zeta0=complex(f.zeta0),
            r0=float(f.r0),
            zeta_te=float(f.zeta_te),
            **limits,
        )

    @property
    def relevance_window(self) -> float:
        """Street-frame ``|x_j|`` beyond which a vortex satisfies every distance constraint [m].

        ``|ζ₀| + R`` with R the largest required clearance from the circle centre
        (module docstring), plus 1 mm so that round-off never drops a binding one.
        """
        z0 = complex(self.zeta0)
        need = [
            self.r0 + self.min_vortex_body_clearance,
            abs(self.zeta_te - z0) + self.min_vortex_trailing_edge_distance,
        ]
        need += [abs(zs - z0) + self.min_sensor_vortex_distance for zs in self.zeta_sensors]
        return abs(z0) + max(need) + 1e-3

    def relevant_vortices(
        self, phi: float, window: float | None = None
    ) -> list[tuple[float, float]]:
        """Street-frame (x, y-offset) of the vortices near the foil at phase φ.

        Returns pairs ``(x_j, dy_j)``: the vortex is at ``x_j + j (y_v + dy_j)``.
        ``window`` (default :attr:`relevance_window`, exact) bounds ``|x_j|``.
        """
        a = self.spacing
        window = self.relevance_window if window is None else float(window)
        x_v = a * phi / (2 * math.pi)
        out = []
        for dx, dy in ((0.0, 0.0), (0.5 * a, self.h)):
            n0 = math.floor(-(x_v + dx) / a)
            for n in range(n0 - math.ceil(window / a) - 1, n0 + math.ceil(window / a) + 2):
                x = x_v + dx + n * a
                if abs(x) <= window:
                    out.append((x, dy))
        return out


def _cos(x):
    return ca.cos(x) if isinstance(x, (ca.SX, ca.MX)) else math.cos(x)


def _sin(x):
    return ca.sin(x) if isinstance(x, (ca.SX, ca.MX)) else math.sin(x)


def node_constraints(
    geom: PathGeometry,
    phi: float,
    y_v,
    alpha,
    *,
    window: float | None = None,
    alpha_limits: bool = True,
    vortices=None,
) -> list[tuple[str, object]]:
    """All ``g ≥ 0`` constraints at one node, as ``(family, expression)`` pairs.

    Parameters
    ----------
    geom : PathGeometry
    phi : float
        Street phase at the node (fixed) [rad].
    y_v, alpha : float or casadi.SX/MX
        Path value [m] and applied angle of attack [rad].
    window : float, optional
        Street-frame relevance window [m] (default the exact
        :attr:`PathGeometry.relevance_window`).
    alpha_limits : bool
        Emit the two α limits (a caller whose α is held over several nodes
        emits them once per hold).
    vortices : sequence of (x_j, dy_j), optional
        The vortices to keep away from, as :meth:`PathGeometry.relevant_vortices`
        returns them (default: ``geom.relevant_vortices(phi, window)``); ``x_j``
        may be a CasADi symbol (a controller whose phase is an NLP parameter
        passes the street-frame positions as parameters; ``phi`` is then unused).
    """
    W = geom.wall_half_width - geom.wall_margin
    centre = y_v + 0.5 * geom.h
    out = [("wall_upper", W - centre), ("wall_lower", W + centre)]
    if alpha_limits:
        out += [("alpha_upper", geom.alpha_max - alpha), ("alpha_lower", geom.alpha_max + alpha)]
    ca_, sa = _cos(alpha), _sin(alpha)
    d_sv2 = geom.min_sensor_vortex_distance**2
    body2 = (geom.r0 + geom.min_vortex_body_clearance) ** 2
    te2 = geom.min_vortex_trailing_edge_distance**2
    for x_j, dy in geom.relevant_vortices(phi, window) if vortices is None else vortices:
        yj = y_v + dy
        # ζ_j = (x_j + i y_j) e^{iα}
        re = x_j * ca_ - yj * sa
        im = x_j * sa + yj * ca_
        for zs in geom.zeta_sensors:
            out.append(("sensor_vortex", (re - zs.real) ** 2 + (im - zs.imag) ** 2 - d_sv2))
        out.append(
            ("vortex_body", (re - geom.zeta0.real) ** 2 + (im - geom.zeta0.imag) ** 2 - body2)
        )
        if te2 > 0:
            out.append(("vortex_trailing_edge", (re - geom.zeta_te) ** 2 + im**2 - te2))
    return out
