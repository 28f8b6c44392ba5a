"""The Chaplygin fish: a Chaplygin sleigh driven by an internal reaction wheel.

Derivation (Free 2019, §4.1.1, corrected; see ``docs/errata.md``, ch. 4)
------------------------------------------------------------------------
Body frame ``(e1, e2)`` with ``e1`` along the body axis and heading ``gamma``.
The non-holonomic constraint acts at the point ``P`` (the "knife edge", the
fish's tail), which cannot slip sideways: its velocity is ``v e1``.  The centre
of mass ``C`` (where the wheel sits) lies a distance ``l`` ahead of ``P``, so
``v_C = v e1 + l omega e2`` and, in the inertial frame,

    x' = v cos(gamma) - l omega sin(gamma),
    y' = v sin(gamma) + l omega cos(gamma).

With a drag force ``-zeta_d v`` along ``e1`` (and optionally ``-zeta_d l omega``
along ``e2``, "lateral drag" at ``C``), the lateral constraint force
``lambda e2`` at ``P``, the motor torque ``tau`` on the wheel (``-tau`` on the
body) and the wheel's bearing drag ``zeta_m psi'``, Newton-Euler gives

    m (v' - l omega^2)        = -zeta_d v                      (along e1)
    m (l omega' + v omega)    = lambda - zeta_lat l omega      (along e2)
    J omega'                  = -l lambda - zeta_r omega - tau + zeta_m psi'
    J_d (omega' + psi'')      = tau - zeta_m psi'              (the wheel)

and eliminating ``lambda``:

    v'     = l omega^2 - d v,                         d = zeta_d / m   (4.4)
    omega' = (zeta_m psi' - (zeta_lat l^2 + zeta_r) omega - m l v omega - tau) / b
    psi''  = -omega' + (tau - zeta_m psi') / J_d

with ``b = J + m l^2`` (not ``J + J_d``): the wheel's spin inertia ``J_d`` only
enters the wheel equation because ``tau`` is the torque between wheel and
body.  The sign of the ``v omega`` term is negative (Eq. 4.9 and §4.1.1 are
right, Eq. 4.6 is not).  Under the control law

    tau = u = b (-K1 omega + K2 sin(gamma - gamma_d) - mu),

the closed loop is Eq. 4.9, ``omega' = -(m l / b) v omega + K1 omega
- K2 sin(gamma - gamma_d) + mu``: ``mu`` enters additively, which is what the
choice ``mu = theta''`` of §4.2.1 needs (Eq. 4.8 puts ``mu`` inside the sine).

Eliminating ``v`` on the fast time scale (``v = l omega^2 / d``) gives the
pendulum with nonlinear damping Eq. 4.12, ``theta'' = -a omega^3 + K1 omega
- K2 sin(theta)`` with ``a = m l^2 / (b d)``.

All CasADi Functions are built once per process (``functools.lru_cache``),
take numeric parameter vectors and are called by keyword.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import ParameterError, check_nonnegative, check_positive

__all__ = [
    "SleighParams",
    "CLOSED_LOOP_PARAMS",
    "FULL_PARAMS",
    "PENDULUM_PARAMS",
    "closed_loop_function",
    "autonomous_function",
    "full_model_function",
    "control_torque_function",
    "pendulum_function",
    "full_closed_loop_function",
    "FULL_CLOSED_LOOP_PARAMS",
]

#: Order of the numeric parameter vector ``p`` of the closed-loop Functions.
CLOSED_LOOP_PARAMS = ("m", "J", "l", "d", "K1", "K2", "zeta_r", "zeta_lat")
#: Order of ``p`` for the full sleigh-with-wheel Function (torque is an input).
FULL_PARAMS = ("m", "J", "J_d", "l", "d", "zeta_r", "zeta_m", "zeta_lat")
#: Order of ``p`` for the full model under the control law (gamma_d = mu = 0).
FULL_CLOSED_LOOP_PARAMS = FULL_PARAMS + ("K1", "K2")
#: Order of ``p`` for the reduced pendulum Eq. 4.12.
PENDULUM_PARAMS = ("a", "K1", "K2")


@dataclass(frozen=True)
class SleighParams:
    """Physical parameters and feedback gains of the Chaplygin fish (SI units).

    Parameters
    ----------
    m : float
        Mass of the robot [kg] (Table 4.1, robot, 1.4 kg).
    J : float
        Moment of inertia of the body about the centre of mass, the wheel's
        spin inertia excluded [kg m^2] (Table 4.1, robot, 0.005).
    J_d : float
        Spin inertia of the reaction wheel [kg m^2] (Table 4.1, wheel, 0.0003).
    l : float
        Distance from the constraint point (tail) to the centre of mass [m].
        Not given in the text; default 0.05 m, about 1/6 of the 317 mm body.
    d : float
        Translational drag per unit mass ``zeta_d / m`` [1/s] (Eq. 4.4).  Not
        given in the text; default 0.5 1/s (a glide decay time of 2 s).
    K1 : float
        Rate feedback gain [1/s] (Eq. 4.8); sets the mean speed, Eq. 4.20.
    K2 : float
        Heading feedback gain [1/s^2], the square of the heading natural
        frequency (Eq. 4.12).
    zeta_r : float
        Rotational drag on the body [N m s] (§4.1.1); 0 in Eqs. 4.4–4.9.
    zeta_m : float
        Motor (wheel bearing) drag [N m s] (§4.1.1); 0 in Eqs. 4.4–4.9.
    lateral_drag : bool
        If true the drag ``zeta_d = m d`` also acts on the lateral velocity
        ``l omega`` of the centre of mass, giving §4.1.1's ``zeta_d l^2``
        term; Eqs. 4.4–4.9 drop it (false, the default).

    Notes
    -----
    Defaults give ``b = 0.0085 kg m^2``, ``a = m l^2 / (b d) = 0.824 s`` and
    gains ``K1 = 1``, ``K2 = 10``, inside the forward-swimming region
    (Fig. 4.5): a 2.0 s stroke, mean speed 0.12 m/s, heading swing 0.5 rad.
    """

    m: float = 1.4
    J: float = 0.005
    J_d: float = 0.0003
    l: float = 0.05
    d: float = 0.5
    K1: float = 1.0
    K2: float = 10.0
    zeta_r: float = 0.0
    zeta_m: float = 0.0
    lateral_drag: bool = False

    def __post_init__(self) -> None:
        check_positive("m", self.m, what="the robot mass in kg, Table 4.1")
        check_positive("J", self.J, what="the body moment of inertia in kg m^2, Table 4.1")
        check_positive("J_d", self.J_d, what="the reaction-wheel inertia in kg m^2, Table 4.1")
        check_positive("l", self.l, what="the tail-to-centre-of-mass distance in m, §4.1.1")
        check_positive("d", self.d, what="the drag per unit mass zeta_d/m in 1/s, Eq. 4.4")
        check_positive("K1", self.K1, what="the rate feedback gain in 1/s, Eq. 4.8")
        check_positive("K2", self.K2, what="the heading feedback gain in 1/s^2, Eq. 4.8")
        check_nonnegative("zeta_r", self.zeta_r, what="the rotational drag in N m s, §4.1.1")
        check_nonnegative("zeta_m", self.zeta_m, what="the motor drag in N m s, §4.1.1")
        if not isinstance(self.lateral_drag, bool):
            raise ParameterError(
                "lateral_drag",
                f"lateral_drag must be true or false (got {self.lateral_drag!r})",
                self.lateral_drag,
            )

    # -- derived quantities -------------------------------------------------
    @property
    def b(self) -> float:
        """Inertia about the constraint point ``J + m l^2`` [kg m^2] (Eq. 4.8)."""
        return self.J + self.m * self.l**2

    @property
    def a(self) -> float:
        """Cubic damping of the reduced pendulum ``m l^2 / (b d)`` [s] (Eq. 4.12)."""
        return self.m * self.l**2 / (self.b * self.d)

    @property
    def zeta_lat(self) -> float:
        """Lateral drag coefficient on the centre of mass [kg/s]."""
        return self.m * self.d if self.lateral_drag else 0.0

    def closed_loop_vector(self) -> np.ndarray:
        """Parameter vector ``p`` in the order :data:`CLOSED_LOOP_PARAMS`."""
        return np.array(
            [self.m, self.J, self.l, self.d, self.K1, self.K2, self.zeta_r, self.zeta_lat]
        )

    def full_vector(self) -> np.ndarray:
        """Parameter vector ``p`` in the order :data:`FULL_PARAMS`."""
        return np.array(
            [self.m, self.J, self.J_d, self.l, self.d, self.zeta_r, self.zeta_m, self.zeta_lat]
        )

    def full_closed_loop_vector(self) -> np.ndarray:
        """Parameter vector in the order :data:`FULL_CLOSED_LOOP_PARAMS`."""
        return np.concatenate([self.full_vector(), [self.K1, self.K2]])

    def pendulum_vector(self) -> np.ndarray:
        """Parameter vector ``(a, K1, K2)`` of the reduced pendulum Eq. 4.12."""
        return np.array([self.a, self.K1, self.K2])

    # -- averaging predictions (§4.1.4, §4.2.1) -------------------------------
    def mean_speed_theory(self) -> float:
        """Mean forward speed ``b K1 / (m l)`` [m/s] (Eq. 4.20)."""
        return self.b * self.K1 / (self.m * self.l)

    def mean_omega_sq_theory(self) -> float:
        """Mean square angular rate ``d b K1 / (m l^2)`` [1/s^2] (Eq. 4.21)."""
        return self.d * self.b * self.K1 / (self.m * self.l**2)

    def max_heading_deviation_theory(self, form: str = "arccos") -> float:
        """Heading oscillation amplitude ``max epsilon`` [rad] (Eq. 4.31).

        Parameters
        ----------
        form : {"arccos", "sqrt"}
            ``arccos(1 - q)`` or its small-angle form ``sqrt(2 q)`` with
            ``q = d b K1 / (m l^2 K2) = K1 / (a K2)``.

        Returns
        -------
        float
            The amplitude; ``nan`` for the arccos form when ``q > 2`` (the
            estimate has no solution: the energy would exceed the separatrix).
        """
        q = self.mean_omega_sq_theory() / self.K2
        if form == "arccos":
            return math.acos(1.0 - q) if q <= 2.0 else math.nan
        if form == "sqrt":
            return math.sqrt(2.0 * q)
        raise ParameterError("form", f"form must be one of ['arccos', 'sqrt'] (got {form!r})", form)

    def theory_guess(self) -> np.ndarray:
        """A point near the cycle ``(v, gamma, omega) = (v_bar, max eps, 0)``."""
        eps = self.max_heading_deviation_theory()
        if not math.isfinite(eps):
            eps = 1.0
        return np.array([self.mean_speed_theory(), min(eps, 3.0), 0.0])

    def natural_period(self) -> float:
        """Small-oscillation period ``2 pi / sqrt(K2)`` [s] (Eq. 4.27)."""
        return 2.0 * math.pi / math.sqrt(self.K2)


def _unpack(p: ca.SX, names: tuple[str, ...]) -> dict[str, ca.SX]:
    return {name: p[i] for i, name in enumerate(names)}


@functools.lru_cache(maxsize=None)
def closed_loop_function() -> ca.Function:
    """Closed-loop reduced dynamics Eqs. 4.4, 4.5, 4.9 (with errata applied).

    Returns
    -------
    casadi.Function
        ``sleigh_closed_loop(x, p, gamma_d, mu) -> (xdot)`` with state
        ``x = (v, gamma, omega)`` and ``p`` ordered as :data:`CLOSED_LOOP_PARAMS`.
    """
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", len(CLOSED_LOOP_PARAMS))
    gamma_d = ca.SX.sym("gamma_d")
    mu = ca.SX.sym("mu")
    q = _unpack(p, CLOSED_LOOP_PARAMS)
    v, gamma, omega = x[0], x[1], x[2]
    b = q["J"] + q["m"] * q["l"] ** 2
    c_rot = (q["zeta_lat"] * q["l"] ** 2 + q["zeta_r"]) / b
    vdot = q["l"] * omega**2 - q["d"] * v
    omegadot = (
        -(q["m"] * q["l"] / b) * v * omega
        + q["K1"] * omega
        - q["K2"] * ca.sin(gamma - gamma_d)
        + mu
        - c_rot * omega
    )
    return ca.Function(
        "sleigh_closed_loop",
        [x, p, gamma_d, mu],
        [ca.vertcat(vdot, omega, omegadot)],
        ["x", "p", "gamma_d", "mu"],
        ["xdot"],
    )


@functools.lru_cache(maxsize=None)
def autonomous_function() -> ca.Function:
    """The closed loop with ``gamma_d = mu = 0``: ``sleigh_autonomous(x, p)``."""
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", len(CLOSED_LOOP_PARAMS))
    xdot = closed_loop_function()(x=x, p=p, gamma_d=0, mu=0)["xdot"]
    return ca.Function("sleigh_autonomous", [x, p], [xdot], ["x", "p"], ["xdot"])


@functools.lru_cache(maxsize=None)
def full_model_function() -> ca.Function:
    """The sleigh with reaction wheel of §4.1.1 (errata applied), torque as input.

    Returns
    -------
    casadi.Function
        ``sleigh_full(x, p, tau) -> (xdot)`` with state
        ``x = (x, y, gamma, v, omega, psi_dot)``: position of the centre of
        mass [m], heading [rad], constraint-point speed [m/s], body rate
        [rad/s] and wheel rate relative to the body [rad/s]; ``p`` ordered as
        :data:`FULL_PARAMS`; ``tau`` the motor torque on the wheel [N m].
    """
    s = ca.SX.sym("x", 6)
    p = ca.SX.sym("p", len(FULL_PARAMS))
    tau = ca.SX.sym("tau")
    q = _unpack(p, FULL_PARAMS)
    gamma, v, omega, psi_dot = s[2], s[3], s[4], s[5]
    b = q["J"] + q["m"] * q["l"] ** 2
    xdot = v * ca.cos(gamma) - q["l"] * omega * ca.sin(gamma)
    ydot = v * ca.sin(gamma) + q["l"] * omega * ca.cos(gamma)
    vdot = q["l"] * omega**2 - q["d"] * v
    omegadot = (
        q["zeta_m"] * psi_dot
        - (q["zeta_lat"] * q["l"] ** 2 + q["zeta_r"]) * omega
        - q["m"] * q["l"] * v * omega
        - tau
    ) / b
    psi_ddot = -omegadot + (tau - q["zeta_m"] * psi_dot) / q["J_d"]
    return ca.Function(
        "sleigh_full",
        [s, p, tau],
        [ca.vertcat(xdot, ydot, omega, vdot, omegadot, psi_ddot)],
        ["x", "p", "tau"],
        ["xdot"],
    )


@functools.lru_cache(maxsize=None)
def control_torque_function() -> ca.Function:
    """Control law Eq. 4.8 (``mu`` additive, erratum): ``sleigh_control``.

    ``sleigh_control(omega, gamma, gamma_d, mu, b, K1, K2) -> (u)`` with
    ``u = b (-K1 omega + K2 sin(gamma - gamma_d) - mu)`` [N m].
    """
    omega, gamma, gamma_d, mu, b, K1, K2 = (
        ca.SX.sym(n) for n in ("omega", "gamma", "gamma_d", "mu", "b", "K1", "K2")
    )
    u = b * (-K1 * omega + K2 * ca.sin(gamma - gamma_d) - mu)
    return ca.Function(
        "sleigh_control",
        [omega, gamma, gamma_d, mu, b, K1, K2],
        [u],
        ["omega", "gamma", "gamma_d", "mu", "b", "K1", "K2"],
        ["u"],
    )


@functools.lru_cache(maxsize=None)
def pendulum_function() -> ca.Function:
    """Reduced pendulum with nonlinear damping Eq. 4.12.

    ``sleigh_pendulum(x, p) -> (xdot)`` with ``x = (theta, omega)`` and
    ``p = (a, K1, K2)``; Eq. 4.15 is the case ``K1 = a``.
    """
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 3)
    theta, omega = x[0], x[1]
    a, K1, K2 = p[0], p[1], p[2]
    omegadot = -a * omega**3 + K1 * omega - K2 * ca.sin(theta)
    return ca.Function(
        "sleigh_pendulum", [x, p], [ca.vertcat(omega, omegadot)], ["x", "p"], ["xdot"]
    )


@functools.lru_cache(maxsize=None)
def full_closed_loop_function() -> ca.Function:
    """The sleigh with wheel of §4.1.1 under Eq. 4.8 (``gamma_d = mu = 0``).

    ``sleigh_full_closed_loop(x, p) -> (xdot)`` with the state of
    :func:`full_model_function` and ``p`` ordered as :data:`FULL_CLOSED_LOOP_PARAMS`;
    for drawing the paths of Fig. 4.3 and checking the reduction to Eq. 4.9.
    """
    s = ca.SX.sym("x", 6)
    p = ca.SX.sym("p", len(FULL_CLOSED_LOOP_PARAMS))
    q = _unpack(p, FULL_CLOSED_LOOP_PARAMS)
    b = q["J"] + q["m"] * q["l"] ** 2
    u = control_torque_function()(
        omega=s[4], gamma=s[2], gamma_d=0, mu=0, b=b, K1=q["K1"], K2=q["K2"]
    )["u"]
    xdot = full_model_function()(x=s, p=p[: len(FULL_PARAMS)], tau=u)["xdot"]
    return ca.Function("sleigh_full_closed_loop", [s, p], [xdot], ["x", "p"], ["xdot"])
