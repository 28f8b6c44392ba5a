"""Pursuit of a virtual prey with the DC-motor implementation (§4.3.1, §4.3.4, Fig. 4.13).

The full sleigh-with-wheel model of §4.1.1 is driven by the motor torque
``u = C1 V - C2 psi'`` (Eq. 4.41), with ``V = V_max PWM / 255`` held between
samples of a discrete controller.  At each sample the controller computes the
desired torque of Eq. 4.8 from the gyro rate and the IMU heading, which drifts
at a constant rate (2–10 deg/min in the experiments, §4.3.4), converts it to an
integer PWM by Eq. 4.43 and saturates it at 255.  The desired heading is the
line-of-sight angle to the virtual prey from motion capture (pure pursuit).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.models.dc_motor import PWM_MAX, DCMotorParams, motor_torque_function
from workbench.models.sleigh import FULL_PARAMS, SleighParams, full_model_function
from workbench.params import check_finite, check_positive
from workbench.periodic.flow import FlowMap, IntegratorOptions

__all__ = ["MotorPursuitOptions", "MotorPursuitResult", "simulate_motor_pursuit"]


@dataclass(frozen=True)
class MotorPursuitOptions:
    """Settings of the motor-in-the-loop pursuit.

    Parameters
    ----------
    control_rate : float
        Controller sample rate [Hz] (default 20 Hz, ten samples per heading swing).
    t_max : float
        Horizon [s] (default 300 s).
    r_capture : float
        Capture radius [m] (default 0.15 m).
    r0 : float
        Initial range to the virtual prey [m] (default 3 m, the pool scale of Fig. 4.13).
    theta0 : float
        Initial line-of-sight angle [rad] (default 0.5 rad).
    v2 : float
        Virtual prey speed [m/s] (default 0.03 m/s).
    prey_heading : float
        Virtual prey heading [rad] (default 1.5 rad: crossing).
    drift_deg_per_min : float
        IMU heading drift [deg/min] (0 for a perfect heading; 2–10 in §4.3.4).
    reltol : float
        CVODES tolerance (default 1e-8).
    """

    control_rate: float = 20.0
    t_max: float = 300.0
    r_capture: float = 0.15
    r0: float = 3.0
    theta0: float = 0.5
    v2: float = 0.03
    prey_heading: float = 1.5
    drift_deg_per_min: float = 0.0
    reltol: float = 1e-8

    def __post_init__(self) -> None:
        for name in ("control_rate", "t_max", "r_capture", "r0", "reltol"):
            check_positive(name, getattr(self, name), what="a motor-pursuit setting")
        for name in ("theta0", "v2", "prey_heading", "drift_deg_per_min"):
            check_finite(name, getattr(self, name), what="a motor-pursuit setting")


@dataclass
class MotorPursuitResult:
    """One motor-in-the-loop pursuit."""

    captured: bool
    capture_time: float
    saturation_fraction: float
    max_abs_pwm: float
    t: np.ndarray
    states: np.ndarray
    prey: np.ndarray
    pwm: np.ndarray
    heading_estimate: np.ndarray
    desired_heading: np.ndarray

    def to_dict(self) -> dict:
        return {"captured": self.captured, "capture_time": self.capture_time,
                "saturation_fraction": self.saturation_fraction,
                "max_abs_pwm": self.max_abs_pwm}


@functools.lru_cache(maxsize=None)
def _motor_flow(reltol: float) -> FlowMap:
    """Full model with the motor law: ``p = (FULL_PARAMS..., C1, C2, V)``."""
    x = ca.SX.sym("x", 6)
    p = ca.SX.sym("p", len(FULL_PARAMS) + 3)
    C1, C2, V = p[len(FULL_PARAMS)], p[len(FULL_PARAMS) + 1], p[len(FULL_PARAMS) + 2]
    tau = motor_torque_function()(V=V, psi_dot=x[5], C1=C1, C2=C2)["u"]
    xdot = full_model_function()(x=x, p=p[:len(FULL_PARAMS)], tau=tau)["xdot"]
    f = ca.Function("sleigh_with_motor", [x, p], [xdot], ["x", "p"], ["xdot"])
    return FlowMap(f, IntegratorOptions(reltol=reltol, abstol=reltol * 1e-2))


def simulate_motor_pursuit(prm: SleighParams, motor: DCMotorParams,
                           options: MotorPursuitOptions | None = None) -> MotorPursuitResult:
    """Pure pursuit of a straight-moving virtual prey through the DC motor.

    Returns
    -------
    MotorPursuitResult
        Capture time, PWM history and saturation statistics.
    """
    options = options or MotorPursuitOptions()
    flow = _motor_flow(options.reltol)
    dt = 1.0 / options.control_rate
    n = int(math.ceil(options.t_max / dt))
    drift = math.radians(options.drift_deg_per_min) / 60.0
    pfull = prm.full_vector()
    x = np.array([0.0, 0.0, options.theta0, prm.mean_speed_theory(), 0.0, 0.0])
    prey0 = options.r0 * np.array([math.cos(options.theta0), math.sin(options.theta0)])
    prey_vel = options.v2 * np.array([math.cos(options.prey_heading),
                                      math.sin(options.prey_heading)])
    ts, xs, preys, pwms, g_hat, g_des = [], [], [], [], [], []
    n_sat = 0
    captured, t_cap = False, math.inf
    for k in range(n + 1):
        t = k * dt
        prey = prey0 + prey_vel * t
        r = math.hypot(prey[0] - x[0], prey[1] - x[1])
        ts.append(t)
        xs.append(x.copy())
        preys.append(prey)
        if r <= options.r_capture:
            captured, t_cap = True, t
            break
        theta = math.atan2(prey[1] - x[1], prey[0] - x[0])
        gamma_hat = x[2] + drift * t
        u = prm.b * (-prm.K1 * x[4] + prm.K2 * math.sin(gamma_hat - theta))
        pwm, sat = motor.pwm_command(u, x[5])
        n_sat += int(sat)
        pwms.append(float(pwm))
        g_hat.append(gamma_hat)
        g_des.append(theta)
        V = motor.V_max * float(pwm) / PWM_MAX
        p = np.concatenate([pfull, [motor.C1, motor.C2, V]])
        x = np.asarray(flow.flow(x0=x, p=p, tau=dt)["xf"]).ravel()
    steps = max(len(pwms), 1)
    return MotorPursuitResult(captured, t_cap, n_sat / steps,
                              float(np.max(np.abs(pwms))) if pwms else 0.0,
                              np.array(ts), np.array(xs), np.array(preys), np.array(pwms),
                              np.array(g_hat), np.array(g_des))
