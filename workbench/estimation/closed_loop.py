"""The estimator in the loop of Fig. 5.1: measure, estimate, control, move.

One step at ``t_k = k dt``:

1. the sensors read ``z_k = H(x_k, alpha_{k-1}) + eta_k`` -- the pressure
   differences under the angle of attack *in effect* when the sample is
   taken (the one commanded at the previous step);
2. the filter assimilates ``z_k`` (``update``) and reports its MAP estimate
   ``(phi_hat, y_hat)`` (§5.3.3: the controller uses the maximum of
   ``pi(X | Y)``);
3. the controller (feedback linearisation Eq. 5.27, saturated at
   ``alpha_max``; zero before ``control_start``) commands ``alpha_k`` from
   the estimate, or from the true state (baseline), or not at all (idle);
4. the truth moves over ``dt`` with ``alpha_k`` held (Eqs. 5.24-5.26) and
   the filter forecasts with the same known input (``predict``).

The three modes share one noise realisation, so their tracking errors are
compared on the same data and the estimator's cost is their difference.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal, Protocol

import numpy as np

from workbench.params import ParameterError, check_choice, check_int, check_positive
from workbench.results import Result, data_field

from .faults import FaultPlan
from .grid import GridBayesFilter
from .protocol import Estimator
from .statespace import StateSpaceModel, wrap_periodic
from .vortex_street import FoilInput, phase_rate


class FoilPlant(Protocol):
    """What the loop needs from the foil dynamics (workbench.models.foil)."""

    def cross_stream_step(self, ydot_v: float, alpha: float, dt: float) -> tuple[float, float]:
        """Exact ``(dy_v, ydot_v_end)`` over ``dt`` with ``alpha`` held (Eqs. 5.24-5.25)."""

    def control(self, phi: float, y_v: float, ydot_v: float, path: int) -> float:
        """Unsaturated angle of attack of Eq. 5.27 for reference ``path`` (1: Eq. 5.29, 2: Eq. 5.30)."""

    def reference(self, phi: np.ndarray, path: int) -> np.ndarray:
        """``y_v,ref(phi)`` of Eq. 5.29 (path 1) or Eq. 5.30 (path 2), m."""


@dataclass(frozen=True)
class LoopSettings:
    """Settings of one closed-loop run.

    Parameters
    ----------
    n_steps : int
        Steps (700 at 20 Hz, §5.5.1).
    dt : float
        Step, s (1/20 s).
    control_start : float
        Time the controller is switched on, s (5 s, §5.5.2).
    alpha_max : float
        Saturation of the commanded angle of attack, rad.
    path : int
        Reference path 1 (Eq. 5.29) or 2 (Eq. 5.30).
    record_marginals : bool
        Store the grid filter's marginals at every step (for Fig. 5.8).
    feedback : {"map", "mean"}
        Which point of the posterior the controller uses: the maximum
        (§5.3.3, the default) or the mean (circular in phi), which resolves
        below one grid cell when the posterior spans several cells.
    """

    n_steps: int = 700
    dt: float = 0.05
    control_start: float = 5.0
    alpha_max: float = 0.5
    path: int = 1
    record_marginals: bool = False
    feedback: Literal["map", "mean"] = "map"

    def __post_init__(self) -> None:
        check_int("n_steps", self.n_steps, minimum=2, what="closed-loop steps")
        check_positive("dt", self.dt, what="time step in s")
        if not (np.isfinite(self.control_start) and self.control_start >= 0):
            raise ParameterError(
                "control_start",
                f"control_start must be >= 0 s (got {self.control_start!r})",
                self.control_start,
            )
        check_positive("alpha_max", self.alpha_max, what="angle-of-attack saturation in rad")
        check_choice("path", self.path, (1, 2), what="reference path, Eq. 5.29 or 5.30")
        check_choice("feedback", self.feedback, ("map", "mean"), what="posterior point fed back")


@dataclass(frozen=True)
class LoopRun(Result):
    """Time histories of one closed-loop run (K steps); ``success`` is False when the estimator failed.

    The arrays are kept out of :meth:`to_dict` (``data_field``); the JSON summary is the
    outcome, the mode and the filter's counters.
    """

    mode: str
    t: np.ndarray = data_field()
    truth: np.ndarray = data_field()  # (K, 3) at the measurement times
    ydot_v: np.ndarray = data_field()  # (K,)
    alpha: np.ndarray = data_field()  # (K,) commanded and applied (saturated)
    alpha_unsaturated: np.ndarray = data_field()
    y_ref: np.ndarray = data_field()  # (K,) reference at the true phase
    estimate_mode: np.ndarray | None = data_field(default=None)  # (K, 3)
    estimate_mean: np.ndarray | None = data_field(default=None)
    estimate_cov: np.ndarray | None = data_field(default=None)
    lower: np.ndarray | None = data_field(default=None)
    upper: np.ndarray | None = data_field(default=None)
    marginals: list[np.ndarray] | None = data_field(default=None)  # per state, (K, m_i)
    marginal_nodes: list[np.ndarray] | None = data_field(default=None)  # per state, (K, m_i)
    #: the estimator's own time per step (update + estimate + predict), s
    step_seconds: np.ndarray | None = data_field(default=None)
    #: the whole loop step (truth, H at the truth, faults, control too), s
    loop_seconds: np.ndarray | None = data_field(default=None)
    display: dict | None = data_field(
        default=None
    )  # marginals re-binned on fixed axes (set by problems)
    counters: dict[str, int] = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        """The estimator failed during the run (``not success``)."""
        return not self.success

    def tracking_error(self) -> np.ndarray:
        """``y_v - y_v,ref(phi)`` along the true trajectory, m."""
        return self.truth[:, 1] - self.y_ref

    def controlled(self, control_start: float) -> np.ndarray:
        """Mask of the steps with the controller on."""
        return self.t >= control_start - 1e-12

    def rms_tracking_error(self, control_start: float) -> float:
        """RMS of the tracking error over the controlled part of the run, m."""
        e = self.tracking_error()[self.controlled(control_start)]
        return float(np.sqrt(np.mean(e * e))) if len(e) else float("nan")

    def saturation_fraction(self, control_start: float, alpha_max: float) -> float:
        """Fraction of controlled steps whose command exceeded ``alpha_max``."""
        on = self.controlled(control_start)
        if not on.any():
            return float("nan")
        return float(np.mean(np.abs(self.alpha_unsaturated[on]) > alpha_max))


def run_closed_loop(
    plant: FoilPlant,
    model: StateSpaceModel,
    flow,
    truth0: np.ndarray,
    noise: np.ndarray,
    settings: LoopSettings,
    mode: Literal["estimate", "true", "idle"],
    estimator: Estimator | None = None,
    faults: FaultPlan | None = None,
) -> LoopRun:
    """Simulate the loop of Fig. 5.1 once.

    Parameters
    ----------
    plant : FoilPlant
        Foil dynamics and controller.
    model : StateSpaceModel
        The vortex-street model (measurement function and noise).
    flow : workbench.flow.FoilInStreet
        For the phase rate ``2 pi U / a``.
    truth0 : array (3,)
        ``(phi_0, y_v(0), gamma)``; the foil starts at rest.
    noise : array (K, m)
        Measurement noise realisation (shared between modes).
    settings : LoopSettings
    mode : {"estimate", "true", "idle"}
        Feedback on the filter's MAP estimate, on the true state, or none.
    estimator : Estimator, required for ``mode="estimate"``
    faults : FaultPlan, optional
        Applied to each measurement as it is taken (NaN, outliers, a dead
        sensor, which corrupts both channels it feeds); undelivered samples skip the update.
    """
    check_choice("mode", mode, ("estimate", "true", "idle"), what="what the controller feeds back")
    if mode == "estimate" and estimator is None:
        raise ParameterError("estimator", "mode='estimate' needs an estimator (got None)")
    K, dt = settings.n_steps, settings.dt
    noise = np.asarray(noise, float)
    if noise.shape != (K, model.n_measurements):
        raise ParameterError(
            "noise", f"noise must have shape {(K, model.n_measurements)} (got {noise.shape})"
        )
    rate = phase_rate(flow)
    x = wrap_periodic(np.asarray(truth0, float), model.periods)
    ydot, alpha = 0.0, 0.0
    # the histories are filled in place, then frozen into a LoopRun at the end
    run = SimpleNamespace(
        mode=mode,
        t=np.arange(K) * dt,
        truth=np.zeros((K, 3)),
        ydot_v=np.zeros(K),
        alpha=np.zeros(K),
        alpha_unsaturated=np.zeros(K),
        y_ref=np.zeros(K),
        estimate_mode=None,
        estimate_mean=None,
        estimate_cov=None,
        lower=None,
        upper=None,
        marginals=None,
        marginal_nodes=None,
        step_seconds=None,
        loop_seconds=None,
        counters={},
        failed=False,
        message="",
    )
    with_est = mode == "estimate"
    if with_est:
        run.estimate_mode, run.estimate_mean = np.zeros((K, 3)), np.zeros((K, 3))
        run.estimate_cov, run.lower, run.upper = (
            np.zeros((K, 3, 3)),
            np.zeros((K, 3)),
            np.zeros((K, 3)),
        )
        run.step_seconds = np.zeros(K)
        run.loop_seconds = np.zeros(K)
        grid = isinstance(estimator, GridBayesFilter)
        if settings.record_marginals and grid:
            run.marginals = [np.zeros((K, a.size)) for a in estimator.axes]
            run.marginal_nodes = [np.zeros((K, a.size)) for a in estimator.axes]
    for k in range(K):
        t = k * dt
        run.truth[k], run.ydot_v[k] = x, ydot
        run.y_ref[k] = float(plant.reference(np.array([x[0]]), settings.path)[0])
        if with_est:
            tic_loop = time.perf_counter()
            u_meas = FoilInput(alpha, ydot)
            z = model.measurement(x[None], u_meas)[0] + noise[k]
            if faults is not None:
                p_s = None
                if faults.dead_steps[
                    k
                ]:  # a dead sensor replaces its true pressure: needs all of them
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
                run.failed, run.message = True, f"estimator failed at step {k}: {exc}"
                break
            t_est = time.perf_counter() - tic
            point = est.mode if settings.feedback == "map" else est.mean
            phi_c, y_c = point[0], point[1]
            run.estimate_mode[k], run.estimate_mean[k], run.estimate_cov[k] = (
                est.mode,
                est.mean,
                est.cov,
            )
            run.lower[k], run.upper[k] = est.lower, est.upper
            if run.marginals is not None:
                for i in range(3):
                    run.marginals[i][k] = estimator.marginal(i)
                    run.marginal_nodes[i][k] = estimator.nodes(i)
        else:
            phi_c, y_c = x[0], x[1]
        if mode == "idle" or t < settings.control_start - 1e-12:
            a_cmd = 0.0
        else:
            a_cmd = float(plant.control(phi_c, y_c, ydot, settings.path))
        alpha_new = float(np.clip(a_cmd, -settings.alpha_max, settings.alpha_max))
        run.alpha[k], run.alpha_unsaturated[k] = alpha_new, a_cmd
        dy, ydot_new = plant.cross_stream_step(ydot, alpha_new, dt)
        if with_est:
            tic = time.perf_counter()
            try:
                estimator.predict(FoilInput(alpha_new, ydot), dt)
            except (FloatingPointError, np.linalg.LinAlgError) as exc:
                run.failed, run.message = True, f"estimator forecast failed at step {k}: {exc}"
                break
            toc = time.perf_counter()
            run.step_seconds[k] = t_est + (toc - tic)
            run.loop_seconds[k] = toc - tic_loop
        x = wrap_periodic(x + np.array([rate * dt, dy, 0.0]), model.periods)
        ydot, alpha = ydot_new, alpha_new
    if with_est:
        run.counters = estimator.counters.to_dict()
    fields = vars(run)
    failed, message = fields.pop("failed"), fields.pop("message")
    return LoopRun(
        **fields,
        success=not failed,
        status="estimator-failed" if failed else "ok",
        message=message or ("closed loop completed" if not failed else ""),
    )
