"""Closed-loop pursuit: the Chaplygin fish under Eq. 4.8 against a moving prey.

State ``(x_P, y_P, v, gamma, omega, x2, y2, gamma2, t)``: the pursuer's tail
point ``P`` (its velocity is exactly ``v`` along the heading, so the range
dynamics Eqs. 4.1–4.2 hold with ``v1 = v`` and ``delta1 = gamma - theta``), its
speed, heading and rate, the prey's position and heading, and time.  The
desired heading is ``gamma_d = theta + delta*`` with ``theta`` the line-of-sight
angle.  The feed-forward ``mu`` of Eq. 4.8 (additive, errata E4.3) is by
default the dissertation's choice ``mu = theta''`` (§4.2.1, before Eq. 4.23),
the line-of-sight acceleration, which cancels the ``theta''`` of
``delta'' = omega' - theta''`` so that the heading error obeys Eq. 4.24 with no
line-of-sight forcing; ``theta''`` is the exact derivative of the geometric
``theta'`` along the closed-loop vector field (it needs the prey's
acceleration, which the simulation knows; ``v'`` does not depend on ``omega'``,
so there is no algebraic loop).  ``mu_feedforward="none"`` gives ``mu = 0``.
One CasADi Function per (tactic, prey behaviour, feed-forward), integrated by
CVODES on an output grid.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.models.sleigh import CLOSED_LOOP_PARAMS, SleighParams, closed_loop_function
from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import ParameterError, check_int, check_positive
from workbench.pursuit.geometry import wrap_angle
from workbench.pursuit.tactics import Intercept, ParallelNavigation, Prey, Tactic
from workbench.results import Result, data_field

__all__ = ["PursuitOptions", "PursuitResult", "simulate_pursuit", "pursuit_flow"]

#: Feed-forward choices for ``mu`` in Eq. 4.8.
MU_FEEDFORWARD = ("theta_ddot", "none")
#: Extra parameters after the sleigh's.
_EXTRA = ("delta_c", "v2", "omega2", "weave_period", "evade_width", "arg_max", "r_capture")


@dataclass(frozen=True)
class PursuitOptions:
    """Simulation settings.

    Parameters
    ----------
    r_capture : float
        Capture radius [m] (default 0.15 m, half the 317 mm body, Table 4.1).
    t_max : float
        Horizon [s] (default 300 s).
    dt : float
        Output grid step [s] on which capture is detected (default 0.05 s).
    reltol : float
        CVODES tolerance (default 1e-8).
    evade_width : float
        Heading error [rad] over which an evading prey's turn rate saturates
        (``omega2 tanh(err / evade_width)``, default 0.05 rad).
    chunk_steps : int
        Grid steps per integrator call; capture is checked after each (default 200).
    arg_max : float
        Parallel navigation steers at ``asin(arg_max)`` when the intercept
        argument of Eq. 4.36 exceeds it (no intercept course); keeps the
        Jacobian finite (default 0.999, i.e. 87.4 deg).  The fraction of time
        spent there is reported as ``infeasible_fraction``.
    mu_feedforward : {"theta_ddot", "none"}
        The feed-forward ``mu`` of Eq. 4.8: the line-of-sight acceleration
        ``theta''`` (default, the dissertation's choice, §4.2.1) or ``0``.
    """

    r_capture: float = 0.15
    t_max: float = 300.0
    dt: float = 0.05
    reltol: float = 1e-8
    evade_width: float = 0.05
    chunk_steps: int = 200
    arg_max: float = 0.999
    mu_feedforward: str = "theta_ddot"

    def __post_init__(self) -> None:
        if self.mu_feedforward not in MU_FEEDFORWARD:
            raise ParameterError(
                "mu_feedforward",
                f"mu_feedforward must be one of "
                f"{list(MU_FEEDFORWARD)} (got {self.mu_feedforward!r})",
                self.mu_feedforward,
            )
        for name in ("r_capture", "t_max", "dt", "reltol", "evade_width"):
            check_positive(name, getattr(self, name), what="a pursuit-simulation setting")
        check_int(
            "n_steps",
            self.n_steps,
            minimum=1,
            maximum=10_000_000,
            what="t_max / dt, the output grid size",
        )
        check_int("chunk_steps", self.chunk_steps, minimum=1, what="grid steps per chunk")
        if not 0.0 < self.arg_max < 1.0:
            raise ParameterError(
                "arg_max", f"arg_max must be in (0, 1) (got {self.arg_max!r})", self.arg_max
            )

    @property
    def n_steps(self) -> int:
        return int(math.ceil(self.t_max / self.dt))


@dataclass(frozen=True)
class PursuitResult(Result):
    """One pursuit: capture flag and time, trajectories and diagnostics.

    ``status`` is ``"captured"``, ``"horizon"`` (no capture within ``t_max``)
    or ``"integrator"`` (the integrator failed first; ``success`` is False
    only then).
    """

    captured: bool
    capture_time: float
    min_range: float
    t: np.ndarray = data_field()
    states: np.ndarray = data_field()
    delta1: np.ndarray = data_field()
    delta_star: np.ndarray = data_field()
    infeasible_fraction: float
    tactic: str
    prey: Prey = data_field()

    @property
    def range(self) -> np.ndarray:
        return np.hypot(
            self.states[:, 5] - self.states[:, 0], self.states[:, 6] - self.states[:, 1]
        )


@functools.lru_cache(maxsize=None)
def _closed_loop(
    tactic_kind: str, behaviour: str, mu_feedforward: str = "theta_ddot"
) -> ca.Function:
    z = ca.SX.sym("z", 9)
    p = ca.SX.sym("p", len(CLOSED_LOOP_PARAMS) + len(_EXTRA))
    q = {n: p[i] for i, n in enumerate(CLOSED_LOOP_PARAMS + _EXTRA)}
    xP, yP, v, gamma, omega, x2, y2, gamma2, t = (z[i] for i in range(9))
    theta = ca.atan2(y2 - yP, x2 - xP)
    b = q["J"] + q["m"] * q["l"] ** 2
    delta2 = gamma2 - theta
    if tactic_kind == "parallel_navigation":
        arg = q["m"] * q["l"] / (b * q["K1"]) * q["v2"] * ca.sin(delta2)
        # |arg| > 1: no intercept course; steer at the limit (asin' stays finite)
        delta_star = ca.asin(ca.fmin(ca.fmax(arg, -q["arg_max"]), q["arg_max"]))
    else:  # pure pursuit (delta_c = 0), deviated pure pursuit, intercept: constant
        delta_star = q["delta_c"]
    gamma_d = theta + delta_star
    if behaviour == "straight":
        turn = 0
    elif behaviour == "circle":
        turn = q["omega2"]
    elif behaviour == "weave":
        turn = q["omega2"] * ca.sin(2 * ca.pi * t / q["weave_period"])
    elif behaviour == "evade":
        err = ca.atan2(ca.sin(theta - gamma2), ca.cos(theta - gamma2))
        turn = q["omega2"] * ca.tanh(err / q["evade_width"])
    else:
        raise ValueError(f"unknown behaviour {behaviour!r}")
    sleigh_p = p[: len(CLOSED_LOOP_PARAMS)]
    x3 = ca.vertcat(v, gamma, omega)
    xdot0 = closed_loop_function()(x=x3, p=sleigh_p, gamma_d=gamma_d, mu=0)["xdot"]
    zdot0 = ca.vertcat(
        v * ca.cos(gamma),
        v * ca.sin(gamma),
        xdot0[0],
        xdot0[1],
        xdot0[2],
        q["v2"] * ca.cos(gamma2),
        q["v2"] * ca.sin(gamma2),
        turn,
        1,
    )
    if mu_feedforward == "theta_ddot":
        # theta' from the relative velocity; theta'' = grad(theta') . z', where theta'
        # does not depend on omega (the tail point moves along the heading), so the
        # omega' component (the only one mu changes) drops out: no algebraic loop
        rx, ry = x2 - xP, y2 - yP
        theta_dot = (rx * (zdot0[6] - zdot0[1]) - ry * (zdot0[5] - zdot0[0])) / (rx**2 + ry**2)
        # inside the capture radius the run is over (it is cut there); the 1/r^2 terms
        # of theta'' would make the post-capture pass through r = 0 stiff for CVODES
        mu = ca.if_else(rx**2 + ry**2 > q["r_capture"] ** 2, ca.jtimes(theta_dot, z, zdot0), 0)
    elif mu_feedforward == "none":
        mu = 0
    else:
        raise ValueError(f"unknown mu_feedforward {mu_feedforward!r}")
    xdot = closed_loop_function()(x=x3, p=sleigh_p, gamma_d=gamma_d, mu=mu)["xdot"]
    zdot = ca.vertcat(zdot0[:4], xdot[2], zdot0[5:])
    return ca.Function(
        f"pursuit_{tactic_kind}_{behaviour}_{mu_feedforward}", [z, p], [zdot], ["x", "p"], ["xdot"]
    )


@functools.lru_cache(maxsize=None)
def pursuit_flow(
    tactic_kind: str, behaviour: str, reltol: float = 1e-8, mu_feedforward: str = "theta_ddot"
) -> FlowMap:
    """Flow map of the pursuit closed loop (built once per tactic, behaviour, tolerance,
    feed-forward)."""
    return FlowMap(
        _closed_loop(tactic_kind, behaviour, mu_feedforward),
        IntegratorOptions(reltol=reltol, abstol=reltol * 1e-2),
    )


def simulate_pursuit(
    prm: SleighParams,
    tactic: Tactic,
    prey: Prey,
    r0: float,
    theta0: float = 0.0,
    options: PursuitOptions | None = None,
    predator_state: tuple[float, float, float] | None = None,
) -> PursuitResult:
    """Simulate one pursuit until capture or the horizon.

    Parameters
    ----------
    prm : SleighParams
        Pursuer parameters and gains.
    tactic : Tactic
        Pursuit tactic (``delta*``).
    prey : Prey
        Target speed, turning rate and behaviour.
    r0 : float
        Initial range [m], > ``options.r_capture``.
    theta0 : float
        Initial line-of-sight angle [rad]; the pursuer starts at the origin.
    options : PursuitOptions, optional
    predator_state : (v, gamma, omega), optional
        Initial pursuer speed, heading and rate (default: mean speed, heading
        along the line of sight, rate 0).

    Returns
    -------
    PursuitResult
    """
    options = options or PursuitOptions()
    check_positive("r0", r0, what="the initial range in m")
    if r0 <= options.r_capture:
        raise ParameterError("r0", f"r0 must be > r_capture = {options.r_capture} (got {r0!r})", r0)
    ml_bk1 = prm.m * prm.l / (prm.b * prm.K1)
    delta2_0 = prey.heading - theta0
    if isinstance(tactic, Intercept):
        arg = ml_bk1 * prey.v2 * math.sin(delta2_0)
        delta_c = math.asin(max(min(arg, 1.0), -1.0))
        infeasible0 = abs(arg) > 1.0
    elif isinstance(tactic, ParallelNavigation):
        delta_c, infeasible0 = 0.0, False
    else:
        delta_c = float(getattr(tactic, "delta_star", 0.0))
        infeasible0 = False
    v0, g0, w0 = predator_state or (prm.mean_speed_theory(), theta0 + delta_c, 0.0)
    z0 = np.array(
        [0.0, 0.0, v0, g0, w0, r0 * math.cos(theta0), r0 * math.sin(theta0), prey.heading, 0.0]
    )
    p = np.concatenate(
        [
            prm.closed_loop_vector(),
            [
                delta_c,
                prey.v2,
                prey.omega2,
                prey.weave_period,
                options.evade_width,
                options.arg_max,
                options.r_capture,
            ],
        ]
    )
    flow = pursuit_flow(tactic.kind, prey.behaviour, options.reltol, options.mu_feedforward)
    # integrate in chunks and stop at capture: past it the line of sight is
    # meaningless (and singular when the agents' paths cross)
    chunk = options.chunk_steps
    n_chunks = int(math.ceil(options.n_steps / chunk))
    pieces = [z0[None, :]]
    status, message = "horizon", f"no capture within t_max = {options.t_max:g} s"
    for _ in range(n_chunks):
        try:
            seg = flow.trajectory(pieces[-1][-1], p, chunk * options.dt, chunk)[1:]
        except RuntimeError as exc:
            status, message = "integrator", f"CVODES failed: {str(exc).splitlines()[-1]}"
            break
        pieces.append(seg)
        r_seg = np.hypot(seg[:, 5] - seg[:, 0], seg[:, 6] - seg[:, 1])
        if np.any(r_seg <= options.r_capture):
            status, message = "captured", "range fell below r_capture"
            break
    traj = np.vstack(pieces)
    traj = traj[traj[:, 8] <= options.n_steps * options.dt * (1 + 1e-12)]  # last chunk's excess
    t = traj[:, 8]
    rng = np.hypot(traj[:, 5] - traj[:, 0], traj[:, 6] - traj[:, 1])
    inside = np.nonzero(rng <= options.r_capture)[0]
    if inside.size:
        k = inside[0]
        # linear interpolation of r between the bracketing grid points
        frac = (rng[k - 1] - options.r_capture) / (rng[k - 1] - rng[k])
        t_cap = float(t[k - 1] + frac * (t[k] - t[k - 1]))
        cut = k + 1
        captured = True
    else:
        t_cap, cut, captured = math.inf, len(t), False
        if status == "captured":  # the capture fell in the last chunk's excess
            status, message = "horizon", f"no capture within t_max = {options.t_max:g} s"
    traj, t, rng = traj[:cut], t[:cut], rng[:cut]
    theta = np.arctan2(traj[:, 6] - traj[:, 1], traj[:, 5] - traj[:, 0])
    delta1 = wrap_angle(traj[:, 3] - theta)
    if isinstance(tactic, ParallelNavigation):
        arg = ml_bk1 * prey.v2 * np.sin(traj[:, 7] - theta)
        dstar = np.arcsin(np.clip(arg, -options.arg_max, options.arg_max))
        infeasible = float(np.mean(np.abs(arg) > options.arg_max))
    else:
        dstar = np.full_like(t, delta_c)
        infeasible = 1.0 if infeasible0 else 0.0
    return PursuitResult(
        captured,
        t_cap,
        float(rng.min()),
        t,
        traj,
        delta1,
        dstar,
        infeasible,
        tactic.kind,
        prey,
        success=status != "integrator",
        status=status,
        message=message,
    )
