"""The estimator and a controller in the loop of Fig. 5.1, for any controller.

One step at ``t_k = k dt`` (as :func:`workbench.estimation.run_closed_loop`,
whose controller is Eq. 5.27 on a fixed path): the sensors read
``z_k = H(x_k, alpha_{k-1}) + eta_k`` (the angle of attack in effect); the
estimator assimilates it; the controller commands ``alpha_k`` from the
estimator's point (MAP by default, §5.3.3) and the foil's known rate,
saturated at ``alpha_max`` and zero before ``control_start``; the truth moves
over ``dt`` with ``alpha_k`` held (Eqs. 5.24-5.26, exact) and the estimator
forecasts with the same known input.

The estimator's time (update, estimate, predict) and the controller's time
(re-plans included) are recorded separately.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np

from workbench.estimation import FoilInput, LoopRun, StateSpaceModel, wrap_periodic
from workbench.models.foil import FoilDynamicsParams, cross_stream_step, phase_rate
from workbench.params import (
    ParameterError,
    check_choice,
    check_int,
    check_nonnegative,
    check_positive,
)

from .controllers import Controller

__all__ = ["ControlLoopSettings", "run_control_loop"]


@dataclass(frozen=True)
class ControlLoopSettings:
    """Settings of one run.

    Parameters
    ----------
    n_steps : int
        Steps (700 at 20 Hz, §5.5.1).
    dt : float
        Step [s] (1/20 s).
    control_start : float
        Time the controller is switched on [s] (5 s, §5.5.2); ``alpha = 0`` before.
    feedback : {"map", "mean"}
        The posterior point given to the controller.
    """

    n_steps: int = 700
    dt: float = 0.05
    control_start: float = 5.0
    feedback: Literal["map", "mean"] = "map"

    def __post_init__(self) -> None:
        check_int("n_steps", self.n_steps, minimum=2, what="closed-loop steps")
        check_positive("dt", self.dt, what="the time step in s")
        check_nonnegative(
            "control_start", self.control_start, what="the controller start time in s"
        )
        check_choice(
            "feedback", self.feedback, ("map", "mean"), what="the posterior point fed back"
        )


def run_control_loop(
    dynamics: FoilDynamicsParams,
    model: StateSpaceModel,
    flow,
    truth0,
    noise: np.ndarray,
    settings: ControlLoopSettings,
    estimator,
    controller: Controller,
    faults=None,
) -> LoopRun:
    """Simulate estimator + controller once; returns a :class:`LoopRun`.

    Parameters
    ----------
    dynamics : FoilDynamicsParams
        The plant (Eq. 5.25) and the saturation ``alpha_max``.
    model : StateSpaceModel
        The vortex-street model (its measurement makes the truth's pressures).
    flow : workbench.flow.FoilInStreet
        For the sensor pressures of a dead-sensor fault.
    truth0 : array (3,)
        ``(phi_0, y_v(0), gamma)``; the foil starts at rest.
    noise : array (n_steps, m)
        Measurement-noise realisation (shared between controllers for paired comparisons).
    estimator : Estimator
    controller : Controller
    faults : workbench.estimation.FaultPlan, optional

    Returns
    -------
    LoopRun
        ``y_ref`` is the controller's task path at the true phase (its tracking
        error is ``truth[:, 1] - y_ref``); ``step_seconds`` is the estimator's
        time per step, ``loop_seconds`` the whole step's and
        ``display["control_seconds"]`` the controller's.
    """
    K, dt = settings.n_steps, settings.dt
    noise = np.asarray(noise, float)
    if noise.shape != (K, model.n_measurements):
        raise ParameterError(
            "noise",
            f"noise must have shape {(K, model.n_measurements)} (got {noise.shape})",
            noise.shape,
        )
    x = wrap_periodic(np.asarray(truth0, float), model.periods)
    if x.shape != (3,):
        raise ParameterError("truth0", f"truth0 must be (phi, y_v, gamma) (got {truth0!r})", truth0)
    rate = phase_rate(dynamics)
    controller.reset()
    zeros = np.zeros
    arr = {
        "t": np.arange(K) * dt,
        "truth": zeros((K, 3)),
        "ydot_v": zeros(K),
        "alpha": zeros(K),
        "alpha_unsaturated": zeros(K),
        "y_ref": zeros(K),
        "estimate_mode": zeros((K, 3)),
        "estimate_mean": zeros((K, 3)),
        "estimate_cov": zeros((K, 3, 3)),
        "lower": zeros((K, 3)),
        "upper": zeros((K, 3)),
        "step_seconds": zeros(K),
        "loop_seconds": zeros(K),
    }
    control_seconds = zeros(K)
    failed, message = False, ""
    ydot, alpha = 0.0, 0.0
    for k in range(K):
        t = k * dt
        t_loop = time.perf_counter()
        arr["truth"][k], arr["ydot_v"][k] = x, ydot
        arr["y_ref"][k] = float(controller.task.value(x[0]))
        u_meas = FoilInput(alpha, ydot)
        z = model.measurement(x[None], u_meas)[0] + noise[k]
        if faults is not None:
            p_s = None
            if faults.dead_steps[k]:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p_s = flow.sensor_pressures(x[0], x[1], x[2], alpha)
            z = faults.apply(k, z, p_s)
        tic = time.perf_counter()
        try:
            if z is not None:
                estimator.update(z, u=u_meas)
            est = estimator.estimate()
        except (FloatingPointError, np.linalg.LinAlgError) as exc:
            failed, message = True, f"estimator failed at step {k}: {exc}"
            break
        arr["step_seconds"][k] = time.perf_counter() - tic
        arr["estimate_mode"][k], arr["estimate_mean"][k] = est.mode, est.mean
        arr["estimate_cov"][k], arr["lower"][k], arr["upper"][k] = est.cov, est.lower, est.upper
        point = est.mode if settings.feedback == "map" else est.mean
        tic = time.perf_counter()
        a_cmd = 0.0 if t < settings.control_start - 1e-12 else controller.command(t, point, ydot)
        control_seconds[k] = time.perf_counter() - tic
        alpha_new = float(np.clip(a_cmd, -dynamics.alpha_max, dynamics.alpha_max))
        arr["alpha"][k], arr["alpha_unsaturated"][k] = alpha_new, a_cmd
        dy, ydot_new = cross_stream_step(0.0, ydot, alpha_new, dt, dynamics)
        tic = time.perf_counter()
        try:
            estimator.predict(FoilInput(alpha_new, ydot), dt)
        except (FloatingPointError, np.linalg.LinAlgError) as exc:
            failed, message = True, f"estimator forecast failed at step {k}: {exc}"
            break
        arr["step_seconds"][k] += time.perf_counter() - tic
        x = wrap_periodic(x + np.array([rate * dt, dy, 0.0]), model.periods)
        ydot, alpha = float(ydot_new), alpha_new
        arr["loop_seconds"][k] = time.perf_counter() - t_loop
    return LoopRun(
        mode="estimate",
        **arr,
        display={"control_seconds": control_seconds},
        counters=estimator.counters.to_dict(),
        success=not failed,
        status="estimator-failed" if failed else "ok",
        message=message or "closed loop completed",
    )
