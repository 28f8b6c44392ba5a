"""Joukowski foil in an inclined Kármán vortex street: the lateral-line model.

:class:`FoilInStreet` assembles §5.1: the lifting cylinder (Eqs. 5.1-5.2),
the street inclined by the angle of attack (Eq. 5.3) with the circle inserted
by the off-origin Milne-Thomson theorem (Eqs. 5.5-5.7), the totals
(Eqs. 5.8-5.9), the Joukowski map (Eqs. 5.10-5.14), the Kutta circulation
(Eq. 5.16) and Bernoulli pressures (Eqs. 5.17-5.18).  Conventions (frames,
signs, sensor layout) are written down in ``docs/flow_conventions.md``.

Frames.  ``z`` and ``zeta`` are foil-fixed (frame B of Fig. 5.2: real axis
from the leading to the trailing edge); they coincide with frame A at
``alpha = 0``.  The freestream is ``U exp(j alpha)`` in this frame, i.e. the
conjugate velocity tends to ``U exp(-j alpha)`` far away.  The street state
``(phi, y_v)`` is in frame A: the primary vortex sits at
``zeta_v = (x_v + j y_v) exp(j alpha)``, ``x_v = a phi/(2 pi)``, in the
circle plane (the street model is defined there, as in §5.1; its image in
the foil plane is displaced by ``c^2/|zeta_v| <= c = chord/4``, errata E5.1-5).

Structure.  The velocity is affine in the vortex strength,
``W = (A + gamma B) / (dz/dzeta)`` with ``A`` depending on ``alpha`` only and
``B`` on ``(phi, y_v, alpha)``, so each pressure is quadratic in ``gamma``;
:meth:`FoilInStreet.pressure_differences_on_grid` exploits this.

CasADi Functions (built once per instance, named inputs/outputs, all
inputs/outputs dense column vectors; call by keyword, e.g.
``H(x=[phi, y_v, gamma], alpha=0.0)["dp"]``; a horizontal stack of N inputs
evaluates N cases at once):

* ``measurement_function()`` -> ``H: (x[3], alpha[1]) -> (dp[n_p])`` with
  ``x = (phi, y_v, gamma)`` and ``n_p = n_sensors - 1`` (Eq. 5.20).
* ``measurement_jacobian_function()`` -> ``H_jac: (x[3], alpha[1]) ->
  (dp[n_p], dp_dx[n_p x 3])``, the exact (AD) Jacobian.
* ``measurement_function(heave=True)`` -> ``H_heave: (x[3], alpha[1],
  y_v_dot[1]) -> (dp[n_p])`` and ``measurement_jacobian_function(heave=True)``
  -> ``H_heave_jac: (x, alpha, y_v_dot) -> (dp, dp_dx)``: the oncoming flow
  relative to a heaving foil, ``U + j y_v_dot`` in frame A (an extension; the
  dissertation's model is ``y_v_dot = 0``).
* ``conjugate_velocity_function()`` -> ``W: (z_re, z_im, phi, y_v, gamma,
  alpha) -> (u, v)``, all scalars; velocity components in the foil frame at
  a foil-plane point ``z`` (``W = u - j v``).
* ``circulation_function()`` -> ``Gamma_C: (x[3], alpha[1]) -> (Gamma_C[1])``.

Numpy methods (vectorised with broadcasting over the state arguments; same
source formulas as the CasADi graphs): :meth:`conjugate_velocity`,
:meth:`pressure`, :meth:`pressure_differences`,
:meth:`pressure_differences_on_grid`, :meth:`circulation`, :meth:`surface`.

Examples
--------
>>> from workbench.flow import FoilInStreet
>>> model = FoilInStreet()
>>> model.pressure_differences(0.3, -0.05, 0.0605, 0.0).shape
(3,)
"""

from __future__ import annotations

import math
import warnings
from functools import cached_property

import casadi as ca
import numpy as np

from workbench.numeric import Complex
from workbench.params import ParameterError, check_finite, check_positive

from .circle_theorem import bounded_conjugate_velocity, bounded_stream_function
from .cylinder import bound_vortex, uniform_flow_past_cylinder
from .joukowski import JoukowskiFoil
from .kutta import kutta_circulation
from .pressure import differences_on_gamma_axis, gauge_pressure, speed_squared_coefficients
from .sensors import default_sensor_angles, sensor_angles_from_positions
from .setup import StreetSetup
from .street import KarmanStreet

__all__ = ["FoilInStreet", "VortexCoreWarning"]

#: Defaults of the constructor: the §5.5.1 set-up, declared in :mod:`workbench.flow.setup`.
_SETUP = StreetSetup()


class VortexCoreWarning(RuntimeWarning):
    """An evaluation point lies on a point-vortex core; the value is set to NaN."""


def _finite_array(name, value, what):
    # A 0-d array for a scalar, so the evaluators broadcast one way.
    return np.asarray(check_finite(name, value, what=what))


class FoilInStreet:
    """Potential flow past a Joukowski foil in a Kármán vortex street (§5.1).

    The defaults are the §5.5.1 testbed, :class:`~workbench.flow.StreetSetup`
    (whose :meth:`~workbench.flow.StreetSetup.model` builds this model).

    Parameters
    ----------
    chord : float
        Foil chord ``l``, m (default 0.15 m, §5.5.1).
    thickness : float
        Maximum thickness ``t_a``, m, ``0 < thickness < chord`` (default 0.02 m, §5.5.1).
    U : float
        Freestream speed, m/s (default 0.15 m/s, §5.5.1).
    spacing : float
        Street spacing ``a``, m (default 0.6 m, §5.5.1); ``h = a asinh(1)/pi``.
    rho : float
        Water density, kg/m^3 (default 1000).
    sensors : array_like or None
        Sensor positions on the foil surface in the foil frame (complex, or
        (n, 2) real pairs), n >= 2, in contour order; ``None`` takes the
        default four-sensor layout of :mod:`workbench.flow.sensors`.
    sensor_tol : float
        Accepted relative off-surface distance of a sensor in the circle
        plane (default 1e-6); sensors within it are placed on the surface.
    inside_tol : float
        A point ``z`` is inside the foil when ``|zeta - zeta0|/r0 < 1 - inside_tol``
        (default 1e-9, so points from :meth:`surface` are accepted).
    core_tol : float
        A point closer than ``core_tol * spacing`` to a street vortex (street
        frame) is on a vortex core: its velocity is NaN and a
        :class:`~workbench.flow.VortexCoreWarning` is issued (default 1e-9).
    trailing_edge_tol : float
        Points within ``trailing_edge_tol * r0`` of the trailing edge in the
        circle plane get the finite Kutta limit ``W_T'(c) / z''(c)``
        instead of the indeterminate ``0/0`` (default 1e-7).

    Raises
    ------
    ParameterError
        For non-positive or non-finite geometry/flow parameters, or sensors
        off the surface.
    """

    def __init__(
        self,
        chord: float = _SETUP.chord,
        thickness: float = _SETUP.thickness,
        U: float = _SETUP.U,
        spacing: float = _SETUP.spacing,
        rho: float = _SETUP.rho,
        sensors=None,
        *,
        sensor_tol: float = 1e-6,
        inside_tol: float = 1e-9,
        core_tol: float = 1e-9,
        trailing_edge_tol: float = 1e-7,
    ):
        self.foil = JoukowskiFoil(chord=chord, thickness=thickness)
        self.street = KarmanStreet(spacing=spacing)
        self.U = check_positive("U", U, what="the freestream speed in m/s (§5.5.1)")
        self.rho = check_positive("rho", rho, what="the water density in kg/m^3")
        self.sensor_tol = check_positive("sensor_tol", sensor_tol, what="a relative distance")
        self.inside_tol = check_positive("inside_tol", inside_tol, what="a relative distance")
        self.core_tol = check_positive("core_tol", core_tol, what="a relative distance")
        self.trailing_edge_tol = check_positive(
            "trailing_edge_tol", trailing_edge_tol, what="a relative distance"
        )
        if sensors is None:
            self.sensor_angles = default_sensor_angles(self.foil)
        else:
            self.sensor_angles = sensor_angles_from_positions(self.foil, sensors, self.sensor_tol)
        self.sensor_angles.setflags(write=False)
        gap = np.abs(np.exp(1j * self.sensor_angles) - np.exp(1j * self.foil.theta_te))
        if np.any(gap < self.trailing_edge_tol):
            i = int(np.argmin(gap))
            raise ParameterError(
                "sensors",
                f"sensors[{i}] is at the trailing-edge cusp (circle-plane "
                f"distance {gap[i] * self.foil.r0:.3g} m < trailing_edge_tol * r0), where "
                "the Joukowski map is singular; move the sensor off the trailing edge",
            )
        zs = self.foil.circle_point(self.sensor_angles)
        self._zeta_sensors = zs.to_numpy()
        self._dzdzeta_sensors = self.foil.dz_dzeta(zs).to_numpy()
        self.sensors = self.foil.to_foil_plane(zs).to_numpy()
        self.sensors.setflags(write=False)

    _CASADI_CACHE = (
        "_measurement",
        "_measurement_heave",
        "_measurement_jacobian",
        "_measurement_heave_jacobian",
        "_velocity",
        "_circulation_fn",
        "_dwt_dzeta_function",
    )

    def __getstate__(self):
        """Pickle without the CasADi Functions (rebuilt on first use; keeps sweeps light)."""
        return {k: v for k, v in self.__dict__.items() if k not in self._CASADI_CACHE}

    # ------------------------------------------------------------------ basic data
    chord = property(lambda self: self.foil.chord)
    thickness = property(lambda self: self.foil.thickness)
    spacing = property(lambda self: self.street.spacing)
    h = property(lambda self: self.street.h, doc="Row separation a asinh(1)/pi, m.")

    @property
    def n_sensors(self) -> int:
        return int(self.sensors.size)

    @property
    def n_measurements(self) -> int:
        """Independent pressure differences, ``n_sensors - 1`` (Eq. 5.20)."""
        return self.n_sensors - 1

    def __repr__(self) -> str:
        return (
            f"FoilInStreet(chord={self.chord!r}, thickness={self.thickness!r}, U={self.U!r}, "
            f"spacing={self.spacing!r}, rho={self.rho!r}, n_sensors={self.n_sensors})"
        )

    def surface(self, n: int) -> np.ndarray:
        """``n`` points on the foil contour, foil frame (see :meth:`JoukowskiFoil.surface`)."""
        return self.foil.surface(n)

    # ------------------------------------------------------------------ core formulas
    def _street_unit(self, zeta: Complex, z_v: Complex, alpha) -> Complex:
        """Circle-bounded street conjugate velocity for gamma = 1 (Eq. 5.7 corrected)."""
        rot = Complex.polar(1.0, -alpha)  # exp(-j alpha): s = zeta exp(-j alpha)

        def unbounded(q: Complex) -> Complex:
            return self.street.conjugate_velocity(q * rot, z_v, 1.0) * rot

        return bounded_conjugate_velocity(unbounded, zeta, self.foil.zeta0, self.foil.r0)

    def _primary(self, phi, y_v) -> Complex:
        return Complex(self.street.x_v(phi), y_v)

    def _circulation_parts(self, phi, y_v, alpha, y_v_dot=0.0):
        """``Gamma_C = g0 + gamma g1`` (Eq. 5.16 corrected): Kutta for each part of ``W_0``."""
        f = self.foil
        z_v = self._primary(phi, y_v)
        zeta_te = Complex(f.zeta_te + 0.0 * z_v.re, 0.0 * z_v.re)
        uniform = uniform_flow_past_cylinder(zeta_te, f.zeta0, f.r0, self.U, alpha, y_v_dot)
        g0 = kutta_circulation(
            uniform, f.r0, f.theta_te
        )  # = 4 pi r0 U sin(theta_TE - alpha) at rest
        g1 = kutta_circulation(self._street_unit(zeta_te, z_v, alpha), f.r0, f.theta_te)
        return g0, g1

    def _parts(self, zeta: Complex, phi, y_v, alpha, y_v_dot=0.0):
        """``W_T(zeta) = A + gamma B`` in the circle plane (Eqs. 5.2, 5.7, 5.9)."""
        f = self.foil
        g0, g1 = self._circulation_parts(phi, y_v, alpha, y_v_dot)
        a_part = uniform_flow_past_cylinder(
            zeta, f.zeta0, f.r0, self.U, alpha, y_v_dot
        ) + bound_vortex(zeta, f.zeta0, g0)
        b_part = self._street_unit(zeta, self._primary(phi, y_v), alpha) + bound_vortex(
            zeta, f.zeta0, g1
        )
        return a_part, b_part

    def _wt(self, zeta: Complex, phi, y_v, gamma, alpha, y_v_dot=0.0) -> Complex:
        a_part, b_part = self._parts(zeta, phi, y_v, alpha, y_v_dot)
        return a_part + b_part * gamma

    def _speed_inf2(self, y_v_dot):
        """Squared speed of the oncoming flow relative to the foil, ``U^2 + y_v'^2``."""
        return self.U**2 + np.asarray(y_v_dot, dtype=float) ** 2

    # ------------------------------------------------------------------ numpy API
    def _states(self, phi, y_v, gamma, alpha):
        return (
            _finite_array("phi", phi, "the street phase in rad (Eq. 5.23)"),
            _finite_array("y_v", y_v, "the cross-stream street position in m"),
            _finite_array("gamma", gamma, "the vortex strength in m^2/s"),
            _finite_array("alpha", alpha, "the angle of attack in rad"),
        )

    def circulation(self, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Kutta circulation ``Gamma_C`` (m^2/s, anticlockwise positive; Eq. 5.16 corrected).

        Broadcasts over the state arguments.  ``y_v_dot`` (m/s, keyword): see
        :meth:`conjugate_velocity`.
        """
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        y_v_dot = self._heave(y_v_dot)
        g0, g1 = self._circulation_parts(phi, y_v, alpha, y_v_dot)
        return g0 + gamma * g1

    @staticmethod
    def _heave(y_v_dot):
        return _finite_array(
            "y_v_dot",
            y_v_dot,
            "the cross-stream rate of the street relative "
            "to the foil in m/s (minus the foil's heave velocity)",
        )

    def to_circle_plane(self, z):
        """Circle-plane image of foil-plane points ``z`` (complex ndarray), with the
        inside-the-foil check."""
        z = np.asarray(z, dtype=complex)
        if not np.all(np.isfinite(z)):
            raise ParameterError(
                "z", f"z must be finite (got {z!r}); z is a point in the foil plane, m"
            )
        zeta = self.foil.to_circle_plane(Complex.from_complex(z)).to_numpy()
        ratio = np.abs(zeta - self.foil.zeta0) / self.foil.r0
        inside = ratio < 1.0 - self.inside_tol
        if np.any(inside):
            i = np.unravel_index(int(np.flatnonzero(inside)[0]), inside.shape)
            raise ParameterError(
                "z",
                f"z{[int(k) for k in i]} = {complex(z[i])!r} lies inside the foil (|zeta - zeta0|/r0 = "
                f"{float(ratio[i]):.6g}, valid range >= 1); evaluate the flow outside the foil",
            )
        return zeta

    def conjugate_velocity_circle_plane(self, zeta, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """``W_T(zeta) = u - j v`` in the circle plane (Eq. 5.9), complex ndarray."""
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        return self._wt(
            Complex.from_complex(np.asarray(zeta, dtype=complex)),
            phi,
            y_v,
            gamma,
            alpha,
            self._heave(y_v_dot),
        ).to_numpy()

    def conjugate_velocity(self, z, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Conjugate velocity ``u - j v`` at foil-plane points ``z`` (Eq. 5.13), m/s.

        Parameters
        ----------
        z : complex array_like
            Points in the foil plane, foil-fixed frame, m; outside or on the foil.
        phi, y_v, gamma, alpha : float or array_like
            Street phase (rad), cross-stream position (m), strength (m^2/s) and
            angle of attack (rad); broadcast against ``z``.
        y_v_dot : float or array_like, keyword
            Rate of ``y_v`` (m/s), i.e. minus the foil's heave velocity.  The
            oncoming flow relative to the foil is then ``U + j y_v_dot`` in
            frame A (speed ``sqrt(U^2 + y_v_dot^2)``, incidence
            ``alpha + atan(y_v_dot/U)``).  0 (default) is the dissertation's
            model, which ignores the heave in the flow (docs/flow_conventions.md).

        Returns
        -------
        numpy.ndarray of complex
            NaN (with a :class:`VortexCoreWarning`) at points on a vortex core.

        Raises
        ------
        ParameterError
            For points inside the foil or non-finite arguments.
        """
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        y_v_dot = self._heave(y_v_dot)
        zeta = self.to_circle_plane(z)
        zeta, phi, y_v, gamma, alpha, y_v_dot = np.broadcast_arrays(
            zeta, phi, y_v, gamma, alpha, y_v_dot
        )
        zc = Complex.from_complex(zeta)
        wt = self._wt(zc, phi, y_v, gamma, alpha, y_v_dot)
        dz = self.foil.dz_dzeta(zc)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = (wt / dz).to_numpy()
        at_te = np.abs(zeta - self.foil.zeta_te) < self.trailing_edge_tol * self.foil.r0
        if np.any(at_te):
            w = np.array(w, dtype=complex)
            w[at_te] = self._trailing_edge_limit(
                phi[at_te], y_v[at_te], gamma[at_te], alpha[at_te], y_v_dot[at_te]
            )
        return self._flag_cores(w, zeta, phi, y_v, alpha)

    def _flag_cores(self, w, zeta, phi, y_v, alpha):
        s = zeta * np.exp(-1j * alpha)
        z_v = self.street.x_v(phi) + 1j * y_v
        on_core = self.street.distance_to_nearest_vortex(s, z_v) < self.core_tol * self.spacing
        bad = on_core | ~np.isfinite(w)
        if np.any(bad):
            w = np.array(w, dtype=complex)
            w[bad] = complex(np.nan, np.nan)
            warnings.warn(
                f"{int(np.count_nonzero(bad))} evaluation point(s) lie on a vortex core; "
                "their velocity is NaN",
                VortexCoreWarning,
                stacklevel=3,
            )
        return w

    def _trailing_edge_limit(self, phi, y_v, gamma, alpha, y_v_dot):
        """``W(z_TE) = W_T'(c) / z''(c)``, ``z''(c) = 2/c`` (L'Hôpital; Kutta makes W_T(c) = 0)."""
        out = self._dwt_dzeta_function(
            zeta_re=self.foil.zeta_te,
            zeta_im=0.0,
            phi=phi.reshape(1, -1),
            y_v=y_v.reshape(1, -1),
            gamma=gamma.reshape(1, -1),
            alpha=alpha.reshape(1, -1),
            y_v_dot=y_v_dot.reshape(1, -1),
        )
        dw = np.asarray(out["dW_re"]).ravel() + 1j * np.asarray(out["dW_im"]).ravel()
        return dw * self.foil.c / 2.0

    def pressure(self, z, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Static pressure relative to the oncoming flow, ``p - p_inf = rho (U^2 - |W|^2)/2``, Pa.

        With ``y_v_dot`` (see :meth:`conjugate_velocity`) ``U^2`` becomes ``U^2 + y_v_dot^2``.
        """
        w = self.conjugate_velocity(z, phi, y_v, gamma, alpha, y_v_dot=y_v_dot)
        return gauge_pressure(np.abs(w) ** 2, np.sqrt(self._speed_inf2(y_v_dot)), self.rho)

    def sensor_pressures(self, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Gauge pressures at the sensors, shape ``broadcast(states) + (n_sensors,)``, Pa."""
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        y_v_dot = self._heave(y_v_dot)
        c0, c1, c2 = self._sensor_coefficients(phi, y_v, alpha, y_v_dot)
        g = gamma[..., None]
        u_inf = np.sqrt(self._speed_inf2(y_v_dot))[..., None]
        return gauge_pressure(c0 + c1 * g + c2 * g * g, u_inf, self.rho)

    def _sensor_coefficients(self, phi, y_v, alpha, y_v_dot=0.0):
        """``|W_i|^2 = c0 + c1 gamma + c2 gamma^2`` at the sensors, broadcast + (n_s,).

        A street vortex on a sensor (or on the trailing edge, through the
        Kutta circulation) makes the coefficients non-finite: they are set to
        NaN and a :class:`VortexCoreWarning` is issued.
        """
        phi, y_v, alpha, y_v_dot = (
            np.asarray(x, dtype=float)[..., None] for x in (phi, y_v, alpha, y_v_dot)
        )
        zeta = Complex.from_complex(self._zeta_sensors)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a_part, b_part = self._parts(zeta, phi, y_v, alpha, y_v_dot)
            inv_dz2 = 1.0 / np.abs(self._dzdzeta_sensors) ** 2
            coef = np.broadcast_arrays(*speed_squared_coefficients(a_part, b_part, inv_dz2))
        finite = np.isfinite(coef[0]) & np.isfinite(coef[1]) & np.isfinite(coef[2])
        if not np.all(finite):
            coef = [np.where(finite, c, np.nan) for c in coef]
            warnings.warn(
                f"{int(np.count_nonzero(~finite))} sensor evaluation(s) on a vortex core; "
                "their pressures are NaN",
                VortexCoreWarning,
                stacklevel=3,
            )
        return coef

    def pressure_differences(self, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Pressure differences ``dp_k = p(z_k) - p(z_{k+1})`` between consecutive sensors (Eq. 5.18).

        Returns
        -------
        numpy.ndarray, shape ``broadcast(phi, y_v, gamma, alpha).shape + (n_sensors - 1,)``, Pa
        """
        p = self.sensor_pressures(phi, y_v, gamma, alpha, y_v_dot=y_v_dot)
        return p[..., :-1] - p[..., 1:]

    def pressure_differences_on_grid(self, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Pressure differences on the tensor grid ``phi x y_v x gamma`` at one angle of attack.

        The hot path of the grid filter.  Since ``W = (A + gamma B)/z'`` with
        ``A`` depending on ``alpha`` only, ``|W_i|^2`` is a quadratic in
        ``gamma`` whose coefficients are computed once per ``(phi, y_v)``;
        the ``gamma`` axis is one batched matrix product ``[1, g, g^2] @ D``.

        Parameters
        ----------
        phi, y_v, gamma : 1-D array_like
            Grid axes (rad, m, m^2/s).
        alpha : float
            Angle of attack, rad.
        y_v_dot : float, keyword
            Rate of ``y_v``, m/s (see :meth:`conjugate_velocity`; default 0).

        Returns
        -------
        numpy.ndarray, shape ``(len(phi), len(y_v), len(gamma), n_sensors - 1)``, Pa
        """
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        y_v_dot = self._heave(y_v_dot)
        if y_v_dot.ndim != 0:
            raise ParameterError(
                "y_v_dot",
                f"y_v_dot must be a scalar for a grid evaluation (got shape {y_v_dot.shape})",
                y_v_dot,
            )
        for name, ax in (("phi", phi), ("y_v", y_v), ("gamma", gamma)):
            if ax.ndim != 1:
                raise ParameterError(name, f"{name} must be a 1-D grid axis (got shape {ax.shape})")
        if alpha.ndim != 0:
            raise ParameterError(
                "alpha", f"alpha must be a scalar for a grid evaluation (got shape {alpha.shape})"
            )
        c0, c1, c2 = self._sensor_coefficients(phi[:, None], y_v[None, :], alpha, y_v_dot)
        return differences_on_gamma_axis(c0, c1, c2, gamma, self.rho)

    def stream_function_circle_plane(self, zeta, phi, y_v, gamma, alpha, *, y_v_dot=0.0):
        """Stream function ``Im F_T(zeta)`` (Eq. 5.8), single-valued; 0 on the circle.

        The cylinder's own vortex contributes ``-Gamma_C/(2 pi) log(|zeta - zeta0|/r0)``.
        """
        phi, y_v, gamma, alpha = self._states(phi, y_v, gamma, alpha)
        y_v_dot = self._heave(y_v_dot)
        f = self.foil
        zc = Complex.from_complex(np.asarray(zeta, dtype=complex))
        rel = zc - f.zeta0
        rot = Complex.polar(1.0, -alpha)
        # potential of Eq. 5.1 with oncoming conjugate velocity w: w rel + conj(w) r0^2 / rel
        w_inf = Complex(self.U, -y_v_dot) * rot
        gam_c = self.circulation(phi, y_v, gamma, alpha, y_v_dot=y_v_dot)
        z_v = self._primary(phi, y_v)
        psi_cyl = (w_inf * rel + (f.r0**2) * w_inf.conj() / rel).im - gam_c / (
            2.0 * math.pi
        ) * np.log(rel.abs() / f.r0)

        def psi_street(q):
            return self.street.stream_function(q * rot, z_v, gamma)

        return psi_cyl + bounded_stream_function(psi_street, zc, f.zeta0, f.r0)

    def street_vortices(self, phi, y_v, alpha, n_periods: int = 2):
        """Street vortices with ``|N| <= n_periods``: circle-plane and foil-plane positions, signs.

        Returns
        -------
        zeta : numpy.ndarray of complex
            Circle-plane positions ``(z_v + N a [+ a/2 + j h]) exp(j alpha)``.
        z : numpy.ndarray of complex
            Their foil-plane images; NaN for a vortex inside the circle, which
            has no image in the flow domain (the map sends the inside of the
            circle onto the outside of the foil a second time).
        sign : numpy.ndarray
            Circulation in units of ``gamma`` (+1 first row, -1 second row).
        """
        z_v = complex(self.street.x_v(float(phi)), float(y_v))
        s, sign = self.street.vortices(z_v, n_periods)
        zeta = s * np.exp(1j * float(alpha))
        with np.errstate(
            divide="ignore", invalid="ignore"
        ):  # a vortex at zeta = 0 is inside anyway
            z = self.foil.to_foil_plane(Complex.from_complex(zeta)).to_numpy()
        z = np.where(np.abs(zeta - self.foil.zeta0) < self.foil.r0, complex(np.nan, np.nan), z)
        return zeta, z, sign

    def clearance(self, phi, y_v, alpha, n_periods: int = 2) -> float:
        """Smallest circle-plane gap between a street vortex and the circle, ``|zeta_k - zeta0| - r0`` (m).

        Negative when a vortex is inside the circle (the model is then not a
        flow past the foil in that street).
        """
        zeta, _, _ = self.street_vortices(phi, y_v, alpha, n_periods)
        return float(np.min(np.abs(zeta - self.foil.zeta0)) - self.foil.r0)

    # ------------------------------------------------------------------ CasADi
    @cached_property
    def _dwt_dzeta_function(self) -> ca.Function:
        names = ("zeta_re", "zeta_im", "phi", "y_v", "gamma", "alpha", "y_v_dot")
        zr, zi, phi, y_v, gamma, alpha, y_dot = (ca.SX.sym(n) for n in names)
        w = self._wt(Complex(zr, zi), phi, y_v, gamma, alpha, y_dot)
        # analytic in zeta: dW/dzeta = dW/d(Re zeta)
        return ca.Function(
            "dWT_dzeta",
            [zr, zi, phi, y_v, gamma, alpha, y_dot],
            [ca.jacobian(w.re, zr), ca.jacobian(w.im, zr)],
            list(names),
            ["dW_re", "dW_im"],
        )

    def _build_measurement(self, heave: bool) -> ca.Function:
        x = ca.SX.sym("x", 3)
        alpha = ca.SX.sym("alpha")
        y_dot = ca.SX.sym("y_v_dot") if heave else 0.0
        phi, y_v, gamma = x[0], x[1], x[2]
        speeds2 = []
        for zeta_i, dz_i in zip(self._zeta_sensors, self._dzdzeta_sensors):
            w = self._wt(
                Complex(float(zeta_i.real), float(zeta_i.imag)), phi, y_v, gamma, alpha, y_dot
            )
            speeds2.append(w.abs2() / abs(dz_i) ** 2)
        dp = ca.vertcat(
            *[0.5 * self.rho * (speeds2[k + 1] - speeds2[k]) for k in range(self.n_sensors - 1)]
        )
        if heave:
            return ca.Function(
                "H_heave", [x, alpha, y_dot], [dp], ["x", "alpha", "y_v_dot"], ["dp"]
            )
        return ca.Function("H", [x, alpha], [dp], ["x", "alpha"], ["dp"])

    @cached_property
    def _measurement(self) -> ca.Function:
        return self._build_measurement(heave=False)

    @cached_property
    def _measurement_heave(self) -> ca.Function:
        return self._build_measurement(heave=True)

    def measurement_function(self, heave: bool = False) -> ca.Function:
        """CasADi ``H: (x[3], alpha[1]) -> (dp[n_p])``, ``x = (phi, y_v, gamma)`` (Eqs. 5.18-5.20).

        ``dp_k = p(z_k) - p(z_{k+1})``, Pa.  Differentiate with
        ``casadi.jacobian`` or use :meth:`measurement_jacobian_function`.
        ``heave=True`` gives ``H_heave: (x[3], alpha[1], y_v_dot[1]) -> (dp[n_p])``
        with the foil's heave in the oncoming flow (see :meth:`conjugate_velocity`).
        """
        return self._measurement_heave if heave else self._measurement

    def _build_measurement_jacobian(self, heave: bool) -> ca.Function:
        x = ca.SX.sym("x", 3)
        alpha = ca.SX.sym("alpha")
        if heave:
            y_dot = ca.SX.sym("y_v_dot")
            dp = self._measurement_heave(x=x, alpha=alpha, y_v_dot=y_dot)["dp"]
            return ca.Function(
                "H_heave_jac",
                [x, alpha, y_dot],
                [dp, ca.jacobian(dp, x)],
                ["x", "alpha", "y_v_dot"],
                ["dp", "dp_dx"],
            )
        dp = self._measurement(x=x, alpha=alpha)["dp"]
        return ca.Function(
            "H_jac", [x, alpha], [dp, ca.jacobian(dp, x)], ["x", "alpha"], ["dp", "dp_dx"]
        )

    @cached_property
    def _measurement_jacobian(self) -> ca.Function:
        return self._build_measurement_jacobian(heave=False)

    @cached_property
    def _measurement_heave_jacobian(self) -> ca.Function:
        return self._build_measurement_jacobian(heave=True)

    def measurement_jacobian_function(self, heave: bool = False) -> ca.Function:
        """CasADi ``H_jac: (x[3], alpha[1]) -> (dp[n_p], dp_dx[n_p x 3])`` (exact, AD).

        ``heave=True``: ``H_heave_jac: (x[3], alpha[1], y_v_dot[1]) -> (dp, dp_dx)``.
        """
        return self._measurement_heave_jacobian if heave else self._measurement_jacobian

    @cached_property
    def _velocity(self) -> ca.Function:
        names = ("z_re", "z_im", "phi", "y_v", "gamma", "alpha")
        zr, zi, phi, y_v, gamma, alpha = (ca.SX.sym(n) for n in names)
        zeta = self.foil.to_circle_plane(Complex(zr, zi))
        w = self._wt(zeta, phi, y_v, gamma, alpha) / self.foil.dz_dzeta(zeta)
        return ca.Function(
            "W", [zr, zi, phi, y_v, gamma, alpha], [w.re, -w.im], list(names), ["u", "v"]
        )

    def conjugate_velocity_function(self) -> ca.Function:
        """CasADi ``W: (z_re, z_im, phi, y_v, gamma, alpha) -> (u, v)`` at a foil-plane point.

        No inside-the-foil check (symbolic); use :meth:`conjugate_velocity`
        for checked numeric evaluation.
        """
        return self._velocity

    @cached_property
    def _circulation_fn(self) -> ca.Function:
        x = ca.SX.sym("x", 3)
        alpha = ca.SX.sym("alpha")
        g0, g1 = self._circulation_parts(x[0], x[1], alpha)
        return ca.Function("Gamma_C", [x, alpha], [g0 + x[2] * g1], ["x", "alpha"], ["Gamma_C"])

    def circulation_function(self) -> ca.Function:
        """CasADi ``Gamma_C: (x[3], alpha[1]) -> (Gamma_C[1])`` (Eq. 5.16 corrected)."""
        return self._circulation_fn
