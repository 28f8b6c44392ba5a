"""Cross-stream dynamics and flow-relative control of the foil (§5.3).

State ``x = (phi, y_v, y_v_dot, gamma)`` (rad, m, m/s, m^2/s), input the
angle of attack ``alpha`` (rad):

* thin-airfoil lift ``L = rho pi U^2 S alpha`` (Eq. 5.24, ``c_l = 2 pi alpha``);
* cross-stream dynamics ``m y_v'' = -L - b y_v'`` (Eq. 5.25; ``y_v`` is the
  street relative to the foil, so positive lift decreases it);
* phase ``phi' = 2 pi U / a`` (Eq. 5.26) and ``gamma' = 0``;
* feedback linearisation (Eq. 5.27)
  ``alpha = -(m / (rho U^2 pi S)) (y_ref'' + (b/m) y_v' - k_p e1 - k_d e2)``
  with ``e1 = y_v - y_ref(phi)``, ``e2 = y_v' - y_ref'``, which makes
  ``e1'' = -k_p e1 - k_d e2`` while the angle of attack is not saturated;
* reference paths ``y_ref = A0 cos(phi + phi0) + offset`` (Fig. 5.4), with
  Eq. 5.29 (``A0 = h/2, phi0 = 0, offset = -h/2``: through each vortex) and
  Eq. 5.30 (``phi0 = pi``: the Kármán gait between the vortices).

:func:`simulate_closed_loop` runs the loop on the true state (the estimator
of §5.2 is the estimators issue): the controller samples the state at
``control_period`` (20 Hz in §5.3.3) and holds ``alpha``, saturated at
``|alpha| <= alpha_max``; the plant between samples is integrated exactly
(it is linear with constant input), or by CVODES for continuous feedback
(``control_period = 0``).

CasADi Function (built once per parameter set, :func:`dynamics_function`):
``foil_dynamics: (x[4], alpha[1]) -> (xdot[4])``.

Examples
--------
>>> p = FoilDynamicsParams()
>>> ref = optimal_observability_reference(h=0.6 * 0.2805)
>>> res = simulate_closed_loop(p, ref, t_final=2.0)
>>> res.success
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.flow.setup import StreetSetup
from workbench.flow.street import VON_KARMAN_RATIO
from workbench.params import ParameterError, check_nonnegative, check_positive, to_dict
from workbench.results import Result, data_field

__all__ = [
    "FoilDynamicsParams",
    "SinusoidalReference",
    "optimal_observability_reference",
    "karman_gait_reference",
    "lift",
    "phase_rate",
    "cross_stream_acceleration",
    "feedback_linearising_alpha",
    "dynamics_function",
    "ClosedLoopResult",
    "simulate_closed_loop",
    "max_trackable_damping",
    "TRACKABLE_DAMPING",
    "cross_stream_step",
    "SATURATION_RTOL",
]


#: Damping b used by every problem that needs the references of Eqs. 5.29-5.30
#: to be trackable, kg/s. The published b = 15 kg/s (§5.3.3) needs |alpha|
#: near 1.9 rad with thin-airfoil lift (errata E5.3-1); 1.5 kg/s keeps the
#: steady-state command near 0.2 rad, inside the 15 deg saturation. One value,
#: one place: tracking, estimator benchmark and observability problems all
#: default to it, and report the published value beside it.
TRACKABLE_DAMPING = 1.5

#: Relative margin above alpha_max before a command counts as saturated.  A command of a
#: path optimised under |alpha| <= alpha_max sits on the limit up to the optimiser's
#: constraint tolerance (observability-path: ~1e-8 alpha_max, which counted 6 % of its
#: samples as "saturated"); clipping such a command changes alpha by less than this fraction.
SATURATION_RTOL = 1e-6


@dataclass(frozen=True)
class FoilDynamicsParams:
    """Physical and control parameters of the foil on the air bearing (§5.3, §5.5).

    Attributes
    ----------
    m : float
        Moving mass (foil, servomotor, air-bearing carriage), kg.  Not given in
        the dissertation; 0.5 kg is our documented estimate.
    b : float
        Damping ``b`` of Eq. 5.25, kg/s (15 kg/s, §5.3.3).
    U : float
        Freestream speed, m/s (0.15 m/s, §5.5.1).
    rho : float
        Water density, kg/m^3.
    S : float
        Lifting area in Eq. 5.24, m^2: chord x wetted span = 0.15 m x 0.10 m
        (§5.5.1: 12 cm span, 2 cm above the surface).
    a : float
        Street spacing, m (0.6 m, §5.5.1).
    k_p, k_d : float
        Tracking gains of Eq. 5.27, 1/s^2 and 1/s (5 and 5, §5.3.3).
    alpha_max : float
        Saturation of the angle of attack, rad (15 deg: the thin-airfoil
        lift of Eq. 5.24 is linear only before stall).
    """

    m: float = 0.5
    b: float = 15.0
    U: float = StreetSetup.U
    rho: float = StreetSetup.rho
    S: float = 0.015
    a: float = StreetSetup.spacing
    k_p: float = 5.0
    k_d: float = 5.0
    alpha_max: float = math.radians(15.0)

    def __post_init__(self):
        check_positive("m", self.m, what="the moving mass in kg (Eq. 5.25)")
        check_nonnegative("b", self.b, what="the damping in kg/s (Eq. 5.25)")
        check_positive("U", self.U, what="the freestream speed in m/s")
        check_positive("rho", self.rho, what="the water density in kg/m^3")
        check_positive("S", self.S, what="the foil lifting area in m^2 (Eq. 5.24)")
        check_positive("a", self.a, what="the street spacing in m")
        check_positive("k_p", self.k_p, what="the proportional gain in 1/s^2 (Eq. 5.27)")
        check_positive("k_d", self.k_d, what="the derivative gain in 1/s (Eq. 5.27)")
        x = check_positive("alpha_max", self.alpha_max, what="the angle-of-attack limit in rad")
        if x > math.pi / 2:
            raise ParameterError(
                "alpha_max",
                f"alpha_max must be in (0, pi/2] (got {self.alpha_max!r}); "
                "alpha_max is the angle-of-attack limit in rad",
            )

    @property
    def h(self) -> float:
        """Street row separation ``a asinh(1)/pi``, m."""
        return self.a * VON_KARMAN_RATIO

    @property
    def lift_slope(self) -> float:
        """``dL/dalpha = rho pi U^2 S``, N/rad (Eq. 5.24)."""
        return self.rho * math.pi * self.U**2 * self.S

    def to_dict(self) -> dict:
        return to_dict(self)


@dataclass(frozen=True)
class SinusoidalReference:
    """``y_ref(phi) = amplitude cos(phi + phase) + offset`` (Fig. 5.4 family), m."""

    amplitude: float
    phase: float = 0.0
    offset: float = 0.0
    name: str = field(default="sinusoid", compare=False)

    def __post_init__(self):
        for nm in ("amplitude", "phase", "offset"):
            if not math.isfinite(float(getattr(self, nm))):
                raise ParameterError(nm, f"{nm} must be finite (got {getattr(self, nm)!r})")

    def value(self, phi):
        return self.amplitude * np.cos(phi + self.phase) + self.offset

    def rate(self, phi, phi_dot):
        """``d y_ref / dt`` for ``phi' = phi_dot``."""
        return -self.amplitude * np.sin(phi + self.phase) * phi_dot

    def acceleration(self, phi, phi_dot):
        """``d^2 y_ref / dt^2`` for constant ``phi_dot``."""
        return -self.amplitude * np.cos(phi + self.phase) * phi_dot**2


def optimal_observability_reference(h: float) -> SinusoidalReference:
    """Eq. 5.29: ``y_ref1 = (h/2) cos(phi) - h/2`` (the foil centre crosses each vortex)."""
    return SinusoidalReference(0.5 * h, 0.0, -0.5 * h, name="Eq. 5.29 (optimal observability)")


def karman_gait_reference(h: float) -> SinusoidalReference:
    """Eq. 5.30: ``y_ref2 = (h/2) cos(phi + pi) - h/2`` (slalom between the vortices)."""
    return SinusoidalReference(0.5 * h, math.pi, -0.5 * h, name="Eq. 5.30 (Kármán gait)")


def lift(alpha, p: FoilDynamicsParams):
    """Thin-airfoil lift ``rho pi U^2 S alpha``, N (Eq. 5.24)."""
    return p.lift_slope * alpha


def phase_rate(p: FoilDynamicsParams) -> float:
    """``phi' = 2 pi U / a``, rad/s (Eq. 5.26)."""
    return 2.0 * math.pi * p.U / p.a


def cross_stream_acceleration(alpha, y_dot, p: FoilDynamicsParams):
    """``y_v'' = (-L - b y_v') / m``, m/s^2 (Eq. 5.25)."""
    return (-lift(alpha, p) - p.b * y_dot) / p.m


def feedback_linearising_alpha(phi, y_v, y_dot, ref: SinusoidalReference, p: FoilDynamicsParams):
    """Unsaturated angle of attack of Eq. 5.27, rad."""
    w = phase_rate(p)
    e1 = y_v - ref.value(phi)
    e2 = y_dot - ref.rate(phi, w)
    return -(p.m / p.lift_slope) * (
        ref.acceleration(phi, w) + (p.b / p.m) * y_dot - p.k_p * e1 - p.k_d * e2
    )


@lru_cache(maxsize=32)
def dynamics_function(p: FoilDynamicsParams) -> ca.Function:
    """CasADi ``foil_dynamics: (x[4], alpha[1]) -> (xdot[4])``, x = (phi, y_v, y_v', gamma)."""
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha")
    xdot = ca.vertcat(phase_rate(p), x[2], cross_stream_acceleration(alpha, x[2], p), 0.0)
    return ca.Function("foil_dynamics", [x, alpha], [xdot], ["x", "alpha"], ["xdot"])


def max_trackable_damping(p: FoilDynamicsParams, ref: SinusoidalReference) -> float:
    """Largest ``b`` for which ``ref`` is tracked in steady state without saturation.

    On the reference (``e = 0``) Eq. 5.27 demands an angle of attack of amplitude
    ``(A0 w / (rho pi U^2 S)) sqrt(m^2 w^2 + b^2)``, ``w = phi'``; setting it to
    ``alpha_max`` gives ``b``.  Returns ``nan`` when even ``b = 0`` saturates.
    """
    w = phase_rate(p)
    bound = (p.lift_slope * p.alpha_max / (abs(ref.amplitude) * w)) ** 2 - (p.m * w) ** 2
    return math.sqrt(bound) if bound >= 0 else math.nan


@dataclass(frozen=True)
class ClosedLoopResult(Result):
    """Closed-loop run on the true state (arrays sampled at the control instants).

    ``status`` is ``"completed"`` or ``"integrator_failed"`` (arrays NaN).
    """

    t: np.ndarray = data_field()
    phi: np.ndarray = data_field()  # unwrapped phase, rad
    y_v: np.ndarray = data_field()
    y_dot: np.ndarray = data_field()
    gamma: np.ndarray = data_field()
    alpha: np.ndarray = data_field()  # applied (saturated) angle of attack, rad
    alpha_command: np.ndarray = data_field()  # Eq. 5.27 before saturation, rad
    y_ref: np.ndarray = data_field()
    reference: SinusoidalReference = data_field()
    params: FoilDynamicsParams = data_field()

    derived = ("t_final", "max_abs_alpha", "saturated_fraction")

    @property
    def t_final(self) -> float:
        """End of the run, s."""
        return float(self.t[-1])

    @property
    def max_abs_alpha(self) -> float:
        """Largest applied ``|alpha|``, rad."""
        return float(np.max(np.abs(self.alpha)))

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``e1 = y_v - y_ref``, m."""
        return self.y_v - self.y_ref

    @property
    def saturated_fraction(self) -> float:
        """Fraction of samples whose command exceeds ``alpha_max (1 + SATURATION_RTOL)``."""
        limit = self.params.alpha_max * (1.0 + SATURATION_RTOL)
        return float(np.mean(np.abs(self.alpha_command) > limit))

    def tail_rms_error(self, fraction: float = 0.5) -> float:
        """RMS tracking error over the last ``fraction`` of the run, m."""
        n = max(1, int(round(fraction * self.t.size)))
        return float(np.sqrt(np.mean(self.error[-n:] ** 2)))

    def to_dict(self) -> dict:
        """The base summary plus the tail error, the reference's name and the parameters."""
        return {
            **super().to_dict(),
            "tail_rms_error": self.tail_rms_error(),
            "reference": self.reference.name,
            "params": self.params.to_dict(),
        }


def cross_stream_step(y, v, alpha, dt, p: FoilDynamicsParams):
    """Exact solution of Eq. 5.25 over ``dt`` with constant ``alpha``: ``(y_v, y_v')`` after ``dt``.

    ``tau = m/b``, ``v_inf = -L/b``:
    ``v(dt) = v_inf + (v - v_inf) e^{-dt/tau}``,
    ``y(dt) = y + v_inf dt + (v - v_inf) tau (1 - e^{-dt/tau})`` (ballistic for ``b = 0``).
    """
    acc_force = -lift(alpha, p) / p.m
    if p.b == 0.0:
        return y + v * dt + 0.5 * acc_force * dt * dt, v + acc_force * dt
    tau = p.m / p.b
    v_inf = acc_force * tau
    decay = -math.expm1(-dt / tau)  # 1 - exp(-dt/tau), accurate for small dt
    return y + v_inf * dt + (v - v_inf) * tau * decay, v_inf + (v - v_inf) * (1.0 - decay)


#: former private name, kept for callers in workbench.estimation
_zoh_step = cross_stream_step


def simulate_closed_loop(
    p: FoilDynamicsParams,
    ref: SinusoidalReference,
    *,
    t_final: float = 35.0,
    x0=(0.0, 0.0, 0.0, 0.0605),
    control_period: float = 0.05,
    control_start: float = 0.0,
    output_period: float = 0.05,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> ClosedLoopResult:
    """Track ``ref`` with Eq. 5.27 on the true state, ``|alpha| <= alpha_max``.

    Parameters
    ----------
    p : FoilDynamicsParams
    ref : SinusoidalReference
    t_final : float
        Duration, s (35 s: 700 steps at 20 Hz, §5.5.1).
    x0 : tuple
        Initial ``(phi, y_v, y_v', gamma)``.
    control_period : float
        Sample-and-hold period of the controller, s (0.05 s = 20 Hz, §5.3.3);
        0 selects continuous feedback integrated by CVODES.
    control_start : float
        Time before which ``alpha = 0`` (the experiments used 5 s, §5.5.2).
    output_period : float
        Sampling of the returned arrays for continuous feedback, s.
    rtol, atol : float
        CVODES tolerances (continuous feedback only).
    """
    t_final = check_positive("t_final", t_final, what="the simulated duration in s")
    control_period = check_nonnegative(
        "control_period", control_period, what="the controller period in s"
    )
    control_start = check_nonnegative(
        "control_start", control_start, what="the controller start time in s"
    )
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ParameterError(
            "x0", f"x0 must be 4 finite numbers (phi, y_v, y_v_dot, gamma) (got {x0!r})"
        )
    if control_period == 0.0:
        return _simulate_continuous(
            p,
            ref,
            t_final,
            x0,
            control_start,
            check_positive("output_period", output_period, what="a sampling period in s"),
            rtol,
            atol,
        )
    n = int(math.ceil(t_final / control_period - 1e-12))
    t = control_period * np.arange(n + 1)
    w = phase_rate(p)
    phi = x0[0] + w * t
    y = np.empty(n + 1)
    v = np.empty(n + 1)
    cmd = np.zeros(n + 1)
    y[0], v[0] = x0[1], x0[2]
    for k in range(n + 1):
        if t[k] >= control_start:
            cmd[k] = feedback_linearising_alpha(phi[k], y[k], v[k], ref, p)
        if k < n:
            a_k = min(max(cmd[k], -p.alpha_max), p.alpha_max)
            y[k + 1], v[k + 1] = cross_stream_step(y[k], v[k], a_k, control_period, p)
    applied = np.clip(cmd, -p.alpha_max, p.alpha_max)
    return ClosedLoopResult(
        t,
        phi,
        y,
        v,
        np.full(n + 1, x0[3]),
        applied,
        cmd,
        ref.value(phi),
        ref,
        p,
        status="completed",
        message=f"{n} controller steps of {control_period:g} s",
    )


def _simulate_continuous(p, ref, t_final, x0, control_start, output_period, rtol, atol):
    x = ca.SX.sym("x", 4)
    tt = ca.SX.sym("t")
    w = phase_rate(p)
    e1 = x[1] - (ref.amplitude * ca.cos(x[0] + ref.phase) + ref.offset)
    e2 = x[2] + ref.amplitude * ca.sin(x[0] + ref.phase) * w
    ydd_ref = -ref.amplitude * ca.cos(x[0] + ref.phase) * w**2
    cmd = -(p.m / p.lift_slope) * (ydd_ref + (p.b / p.m) * x[2] - p.k_p * e1 - p.k_d * e2)
    cmd = ca.if_else(tt >= control_start, cmd, 0.0)
    alpha = ca.fmin(ca.fmax(cmd, -p.alpha_max), p.alpha_max)
    ode = ca.vertcat(w, x[2], cross_stream_acceleration(alpha, x[2], p), 0.0)
    n = int(math.ceil(t_final / output_period - 1e-12))
    grid = output_period * np.arange(n + 1)
    try:
        F = ca.integrator(
            "closed_loop",
            "cvodes",
            {"x": x, "t": tt, "ode": ode},
            0.0,
            grid[1:],
            {"abstol": atol, "reltol": rtol},
        )
        xs = np.asarray(F(x0=x0)["xf"])
    except RuntimeError as exc:  # CVODES failure: report, do not return numbers
        nan = np.full(n + 1, np.nan)
        return ClosedLoopResult(
            grid,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            ref,
            p,
            success=False,
            status="integrator_failed",
            message=str(exc),
        )
    xs = np.column_stack([x0, xs])
    law = ca.Function("law", [x, tt], [cmd], ["x", "t"], ["alpha_command"])
    cmd_v = np.asarray(law(x=xs, t=grid[None, :])["alpha_command"]).ravel()
    return ClosedLoopResult(
        grid,
        xs[0],
        xs[1],
        xs[2],
        xs[3],
        np.clip(cmd_v, -p.alpha_max, p.alpha_max),
        cmd_v,
        ref.value(xs[0]),
        ref,
        p,
        status="completed",
        message="CVODES, continuous feedback",
    )
