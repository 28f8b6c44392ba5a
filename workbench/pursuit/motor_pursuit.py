"""The control law through the DC motor: step response and virtual-prey pursuit
(§4.3.1, §4.3.4, Figs. 4.12–4.13).

The full sleigh-with-wheel model of §4.1.1 is driven by the motor torque
``u = C1 V - C2 psi'`` (Eq. 4.41), with ``V = V_max PWM / 255`` held between
samples of a discrete controller.  At each sample the controller computes the
desired torque of Eq. 4.8 from the gyro rate and the IMU heading, which drifts
at a constant rate (2–10 deg/min in the experiments, §4.3.4), converts it to an
integer PWM by Eq. 4.43 and saturates it at 255.  The desired heading is a step
(Fig. 4.12) or the line-of-sight angle to a virtual prey from motion capture
(pure pursuit, Fig. 4.13).

Two physical limits show up: the back-EMF caps the wheel rate near
``V_max / (K_e K_g)`` (54 rad/s), so strong gains saturate the driver; and the
wheel's electromechanical time constant ``J_d / C2`` (29 ms) means a held
voltage does not hold the torque, so the loop must run well above ~35 Hz to
deliver Eq. 4.8 (at 20 Hz the stroke period stretches by ~50 %).

One sample of the loop (controller, PWM, zero-order hold, CVODES over the
sample) is a CasADi Function; runs are its ``mapaccum`` in chunks.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.models.dc_motor import PWM_MAX, DCMotorParams, motor_torque_function
from workbench.models.sleigh import FULL_PARAMS, SleighParams, full_model_function
from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import ParameterError, check_finite, check_int, check_positive
from workbench.results import Result, data_field

__all__ = [
    "MotorPursuitOptions",
    "MotorPursuitResult",
    "simulate_motor_pursuit",
    "StepResponseResult",
    "simulate_motor_step",
]

#: Loop parameters after FULL_PARAMS, in the order of the sample Function's ``q``.
_LOOP = (
    "K1",
    "K2",
    "C1",
    "C2",
    "pwm_gain",
    "V_max",
    "drift",
    "mode",
    "step",
    "t_step",
    "prey_x0",
    "prey_y0",
    "prey_vx",
    "prey_vy",
)


@dataclass(frozen=True)
class MotorPursuitOptions:
    """Settings of the motor-in-the-loop runs.

    Parameters
    ----------
    control_rate : float
        Controller sample rate [Hz] (default 100 Hz: three samples per wheel
        time constant ``J_d / C2``).
    t_max : float
        Horizon [s] (default 400 s).
    r_capture : float
        Capture radius [m] (default 0.15 m).
    r0 : float
        Initial range to the virtual prey [m] (default 3 m, the pool scale of Fig. 4.13).
    theta0 : float
        Initial line-of-sight angle [rad] (default 0.5 rad).
    v2 : float
        Virtual prey speed [m/s] (default 0.012 m/s).
    prey_heading : float
        Virtual prey heading [rad] (default 1.5 rad: crossing).
    drift_deg_per_min : float
        IMU heading drift [deg/min] (0 for a perfect heading; 2–10 in §4.3.4).
    reltol : float
        CVODES tolerance (default 1e-8).
    chunk_steps : int
        Samples per ``mapaccum`` call; capture is checked after each (default 2000).
    """

    control_rate: float = 100.0
    t_max: float = 400.0
    r_capture: float = 0.15
    r0: float = 3.0
    theta0: float = 0.5
    v2: float = 0.012
    prey_heading: float = 1.5
    drift_deg_per_min: float = 0.0
    reltol: float = 1e-8
    chunk_steps: int = 2000

    def __post_init__(self) -> None:
        for name in ("control_rate", "t_max", "r_capture", "r0", "reltol"):
            check_positive(name, getattr(self, name), what="a motor-run setting")
        for name in ("theta0", "v2", "prey_heading", "drift_deg_per_min"):
            check_finite(name, getattr(self, name), what="a motor-run setting")
        check_int("chunk_steps", self.chunk_steps, minimum=1, what="samples per chunk")


@dataclass(frozen=True)
class MotorPursuitResult(Result):
    """One motor-in-the-loop pursuit."""

    captured: bool
    capture_time: float
    saturation_fraction: float
    max_abs_pwm: float
    t: np.ndarray = data_field()
    states: np.ndarray = data_field()
    prey: np.ndarray = data_field()
    pwm: np.ndarray = data_field()
    heading_estimate: np.ndarray = data_field()
    desired_heading: np.ndarray = data_field()


@functools.lru_cache(maxsize=None)
def _motor_flow(reltol: float) -> FlowMap:
    """Full model with the motor law: ``p = (FULL_PARAMS..., C1, C2, V)``."""
    x = ca.SX.sym("x", 6)
    p = ca.SX.sym("p", len(FULL_PARAMS) + 3)
    C1, C2, V = p[len(FULL_PARAMS)], p[len(FULL_PARAMS) + 1], p[len(FULL_PARAMS) + 2]
    tau = motor_torque_function()(V=V, psi_dot=x[5], C1=C1, C2=C2)["u"]
    xdot = full_model_function()(x=x, p=p[: len(FULL_PARAMS)], tau=tau)["xdot"]
    f = ca.Function("sleigh_with_motor", [x, p], [xdot], ["x", "p"], ["xdot"])
    return FlowMap(f, IntegratorOptions(reltol=reltol, abstol=reltol * 1e-2))


@functools.lru_cache(maxsize=None)
def _sample_function(reltol: float) -> ca.Function:
    """One controller sample: ``motor_sample(z, q, dt) -> (z_next, pwm, saturated, g_hat, g_d)``.

    ``z = (x, y, gamma, v, omega, psi_dot, t)``; ``q`` = FULL_PARAMS + :data:`_LOOP`;
    ``mode`` 0: heading step, 1: pure pursuit of the virtual prey.
    """
    z = ca.MX.sym("z", 7)
    q = ca.MX.sym("q", len(FULL_PARAMS) + len(_LOOP))
    dt = ca.MX.sym("dt")
    c = {n: q[len(FULL_PARAMS) + i] for i, n in enumerate(_LOOP)}
    pfull = q[: len(FULL_PARAMS)]
    m, J, l = pfull[0], pfull[1], pfull[3]
    b = J + m * l**2
    t = z[6]
    g_hat = z[2] + c["drift"] * t
    prey = ca.vertcat(c["prey_x0"] + c["prey_vx"] * t, c["prey_y0"] + c["prey_vy"] * t)
    los = ca.atan2(prey[1] - z[1], prey[0] - z[0])
    g_d = ca.if_else(c["mode"] > 0.5, los, ca.if_else(t >= c["t_step"], c["step"], 0.0))
    u = b * (-c["K1"] * z[4] + c["K2"] * ca.sin(g_hat - g_d))
    raw = c["pwm_gain"] * (u + c["C2"] * z[5])  # Eq. 4.43
    pwm = ca.fmin(ca.fmax(ca.floor(raw + 0.5), -PWM_MAX), PWM_MAX)  # 8-bit driver
    V = c["V_max"] * pwm / PWM_MAX  # Eq. 4.42
    xf = _motor_flow(reltol).flow(x0=z[:6], p=ca.vertcat(pfull, c["C1"], c["C2"], V), tau=dt)["xf"]
    return ca.Function(
        "motor_sample",
        [z, q, dt],
        [ca.vertcat(xf, t + dt), pwm, ca.fabs(raw) > PWM_MAX, g_hat, g_d],
        ["z", "q", "dt"],
        ["z_next", "pwm", "saturated", "g_hat", "g_d"],
    )


@functools.lru_cache(maxsize=None)
def _sample_chain(reltol: float, n: int) -> ca.Function:
    return _sample_function(reltol).mapaccum("motor_chain", n, ["z"], ["z_next"])


def _loop_vector(
    prm: SleighParams,
    motor: DCMotorParams,
    drift: float,
    mode: int,
    step: float = 0.0,
    t_step: float = 0.0,
    prey0=(0.0, 0.0),
    prey_vel=(0.0, 0.0),
) -> np.ndarray:
    pwm_gain = PWM_MAX * motor.R / (motor.K_tau * motor.K_g * motor.V_max)
    return np.concatenate(
        [
            prm.full_vector(),
            [
                prm.K1,
                prm.K2,
                motor.C1,
                motor.C2,
                pwm_gain,
                motor.V_max,
                drift,
                mode,
                step,
                t_step,
                prey0[0],
                prey0[1],
                prey_vel[0],
                prey_vel[1],
            ],
        ]
    )


def _start_on_cycle(prm: SleighParams, heading: float) -> np.ndarray:
    """Full-model state on the forward-swimming cycle about ``heading``.

    Starting at ``omega = 0`` on the desired heading would sit on the loop's
    unstable focus, whose growth rate ``(K1 - m l v / b) / 2`` vanishes at the mean
    speed: the robot swims before the run starts, so start it on its cycle.
    """
    from workbench.periodic.sleigh_orbit import forward_swimming_cycle

    cycle = forward_swimming_cycle(prm)
    if not cycle.success:
        raise RuntimeError(f"no forward-swimming cycle to start from: {cycle.message}")
    v, gamma, omega = cycle.shooting.x0
    return np.array([0.0, 0.0, heading + gamma, v, omega, 0.0])


def _run(
    q: np.ndarray, z0: np.ndarray, dt: float, n_total: int, chunk: int, reltol: float, stop=None
):
    """Samples in chunks of ``chunk``; ``stop(states)`` ends the run early."""
    chain = _sample_chain(reltol, chunk)
    zs, pwm, sat, gh, gd = [z0[None, :]], [], [], [], []
    done = 0
    while done < n_total:
        out = chain(z=zs[-1][-1], q=q, dt=dt)
        zs.append(np.asarray(out["z_next"]).T)
        pwm.append(np.asarray(out["pwm"]).ravel())
        sat.append(np.asarray(out["saturated"]).ravel())
        gh.append(np.asarray(out["g_hat"]).ravel())
        gd.append(np.asarray(out["g_d"]).ravel())
        done += chunk
        if stop is not None and stop(zs[-1]):
            break
    return (
        np.vstack(zs),
        np.concatenate(pwm),
        np.concatenate(sat),
        np.concatenate(gh),
        np.concatenate(gd),
    )


def simulate_motor_pursuit(
    prm: SleighParams, motor: DCMotorParams, options: MotorPursuitOptions | None = None
) -> MotorPursuitResult:
    """Pure pursuit of a straight-moving virtual prey through the DC motor (Fig. 4.13).

    Returns
    -------
    MotorPursuitResult
        Capture time, PWM history and saturation statistics.
    """
    options = options or MotorPursuitOptions()
    dt = 1.0 / options.control_rate
    n = int(math.ceil(options.t_max / dt))
    drift = math.radians(options.drift_deg_per_min) / 60.0
    prey0 = options.r0 * np.array([math.cos(options.theta0), math.sin(options.theta0)])
    vel = options.v2 * np.array([math.cos(options.prey_heading), math.sin(options.prey_heading)])
    q = _loop_vector(prm, motor, drift, 1, prey0=prey0, prey_vel=vel)
    z0 = np.concatenate([_start_on_cycle(prm, options.theta0), [0.0]])

    def ranges(z):
        prey = prey0[None, :] + z[:, 6:7] * vel[None, :]
        return np.hypot(prey[:, 0] - z[:, 0], prey[:, 1] - z[:, 1])

    zs, pwm, sat, gh, gd = _run(
        q,
        z0,
        dt,
        n,
        options.chunk_steps,
        options.reltol,
        stop=lambda z: bool(np.any(ranges(z) <= options.r_capture)),
    )
    zs = zs[zs[:, 6] <= n * dt * (1 + 1e-12)]
    r = ranges(zs)
    inside = np.nonzero(r <= options.r_capture)[0]
    cut = inside[0] + 1 if inside.size else len(zs)
    captured = bool(inside.size)
    t_cap = float(zs[inside[0], 6]) if captured else math.inf
    zs = zs[:cut]
    k = max(cut - 1, 1)
    pwm, sat, gh, gd = pwm[:k], sat[:k], gh[:k], gd[:k]
    prey = prey0[None, :] + zs[:, 6:7] * vel[None, :]
    return MotorPursuitResult(
        captured,
        t_cap,
        float(np.mean(sat)),
        float(np.max(np.abs(pwm))),
        zs[:, 6],
        zs[:, :6],
        prey,
        pwm,
        gh,
        gd,
    )


@dataclass(frozen=True)
class StepResponseResult(Result):
    """Heading step through the DC motor (Fig. 4.12)."""

    t: np.ndarray = data_field()
    heading: np.ndarray = data_field()
    heading_estimate: np.ndarray = data_field()
    mean_heading: np.ndarray = data_field()
    settling_time: float
    final_error: float
    saturation_fraction: float


def simulate_motor_step(
    prm: SleighParams,
    motor: DCMotorParams,
    step_deg: float = 20.0,
    t_step: float = 10.0,
    t_max: float = 60.0,
    control_rate: float = 100.0,
    drift_deg_per_min: float = 0.0,
    band_deg: float = 2.0,
    reltol: float = 1e-8,
) -> StepResponseResult:
    """Step of the desired heading from 0 to ``step_deg`` at ``t_step`` (Fig. 4.12).

    The heading swings about its mean by the stroke amplitude Eq. 4.31, so the
    response is judged on the stroke-averaged true heading (moving mean over one
    stroke, the period of the shooting cycle): ``settling_time`` is the time after
    the step from which it stays within ``band_deg`` of the command (``inf`` if
    never), ``final_error`` its offset at the end [rad] (with drift the robot
    tracks the drifting IMU heading, so the true heading walks away at the drift rate).

    Returns
    -------
    StepResponseResult
    """
    for name, value in (
        ("t_step", t_step),
        ("t_max", t_max),
        ("control_rate", control_rate),
        ("band_deg", band_deg),
        ("reltol", reltol),
    ):
        check_positive(name, value, what="a step-response setting")
    check_finite("step_deg", step_deg, what="the heading step in deg")
    check_finite("drift_deg_per_min", drift_deg_per_min, what="the IMU drift in deg/min")
    if t_step >= t_max:
        raise ParameterError("t_step", f"t_step must be < t_max = {t_max} (got {t_step!r})", t_step)
    from workbench.periodic.sleigh_orbit import forward_swimming_cycle

    stroke = forward_swimming_cycle(prm).shooting.period
    dt = 1.0 / control_rate
    n = int(math.ceil(t_max / dt))
    drift = math.radians(drift_deg_per_min) / 60.0
    step = math.radians(step_deg)
    q = _loop_vector(prm, motor, drift, 0, step=step, t_step=t_step)
    z0 = np.concatenate([_start_on_cycle(prm, 0.0), [0.0]])
    zs, _, sat, gh, _ = _run(q, z0, dt, n, n, reltol)
    t, g = zs[:, 6], zs[:, 2]
    w = max(int(round(stroke * control_rate)), 1)
    mean = np.convolve(g, np.ones(w) / w, mode="same")
    valid = (t >= t_step) & (t <= t[-1] - stroke / 2) & (t >= t[0] + stroke / 2)
    outside = valid & (np.abs(mean - step) > math.radians(band_deg))
    if not np.any(valid):
        settle = math.inf
    elif np.any(outside):
        last = t[outside][-1]
        settle = last - t_step if last < t[valid][-1] else math.inf
    else:
        settle = 0.0
    final = float(mean[valid][-1] - step) if np.any(valid) else math.nan
    return StepResponseResult(
        t, g, np.concatenate([[g[0]], gh]), mean, float(settle), final, float(np.mean(sat))
    )
