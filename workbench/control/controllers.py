"""Controllers of the foil in the street: a fixed path, or observability-seeking re-planning.

A controller turns the estimator's point ``(phi_hat, y_hat, gamma_hat)`` and
the foil's own rate ``ydot_v`` into the unsaturated angle of attack of the
next hold (the loop saturates it at ``alpha_max``), and names the task path
its tracking error is measured against.

* :class:`PathController`: Eq. 5.27 on a fixed sinusoid (Eqs. 5.29, 5.30, the
  best sinusoid of ``observability-map``), the dissertation's controller.
* :class:`ActiveSensingController`: every ``replan_period`` seconds it asks
  an :class:`~workbench.control.planner.ObservabilityPlanner` for the
  reference of the next horizon (most observable state estimate against
  tracking and effort), then tracks it with Eq. 5.27 until the next re-plan.
  A re-plan whose IPOPT status or constraint certificate fails is not used:
  the previous plan is kept (its reference rejoins the task path at the end
  of its horizon), and the failure is counted with its status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from workbench.models.foil import (
    FoilDynamicsParams,
    SinusoidalReference,
    feedback_linearising_alpha,
)
from workbench.params import ParameterError, check_nonnegative, check_positive

from .planner import ObservabilityPlanner, Plan

__all__ = ["Controller", "PathController", "ActiveSensingController", "ReplanRecord"]


class Controller(Protocol):
    """What the loop needs from a controller."""

    task: SinusoidalReference

    def reset(self) -> None:
        """Forget every plan (a new run)."""

    def command(self, t: float, point: np.ndarray, ydot_v: float) -> float:
        """Unsaturated angle of attack [rad] at time ``t`` from the estimate ``point``
        ``(phi, y_v, gamma)`` and the foil's rate ``ydot_v`` [m/s]."""


@dataclass
class PathController:
    """Eq. 5.27 on a fixed reference ``y_ref(phi)`` (the dissertation's controller).

    Parameters
    ----------
    dynamics : FoilDynamicsParams
    task : SinusoidalReference
        The reference tracked (and the one the tracking error is measured against).
    """

    dynamics: FoilDynamicsParams
    task: SinusoidalReference

    def reset(self) -> None:
        return None

    def command(self, t: float, point: np.ndarray, ydot_v: float) -> float:
        return float(
            feedback_linearising_alpha(
                float(point[0]), float(point[1]), float(ydot_v), self.task, self.dynamics
            )
        )


@dataclass(frozen=True)
class ReplanRecord:
    """One re-plan as the controller saw it."""

    t: float
    success: bool
    status: str
    solve_time: float
    iterations: int
    log_det: float
    constraint_violation: float
    tracking_rms: float


@dataclass
class ActiveSensingController:
    """Receding-horizon observability-seeking control.

    Parameters
    ----------
    planner : ObservabilityPlanner
        Built once; its task path is the one tracked between vortex visits.
    weight : float
        ``w`` of the observability term (0: pure tracking of the task path,
        through the same planner).
    replan_period : float
        Time between re-plans [s] (at most the planner's horizon).
    warm_start : bool
        Start IPOPT from the previous plan's coefficients (else from the
        reference that starts at the foil).
    check_dense : bool
        Check every executed plan on a 4x denser grid, in floats, with the
        vortices chosen by ``PathGeometry`` (independent of the NLP's graph);
        the values are kept in ``dense_violations``.
    """

    planner: ObservabilityPlanner
    weight: float
    replan_period: float = 1.0
    warm_start: bool = True
    check_dense: bool = True
    records: list[ReplanRecord] = field(default_factory=list)
    dense_violations: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_nonnegative("weight", self.weight, what="the weight of the observability term")
        check_positive("replan_period", self.replan_period, what="the time between re-plans in s")
        if self.replan_period > self.planner.settings.horizon + 1e-12:
            raise ParameterError(
                "replan_period",
                f"replan_period must be <= the planning horizon "
                f"{self.planner.settings.horizon} s (got {self.replan_period!r})",
                self.replan_period,
            )
        self.task = self.planner.task
        self._plan: Plan | None = None
        self._t_plan = -math.inf
        self._t_next = -math.inf

    def reset(self) -> None:
        self._plan, self._t_plan, self._t_next = None, -math.inf, -math.inf
        self.records, self.dense_violations = [], []

    @property
    def plan(self) -> Plan | None:
        """The plan being executed (None before the first successful re-plan)."""
        return self._plan

    def _replan(self, t: float, point: np.ndarray, ydot_v: float) -> None:
        start = None
        if self.warm_start and self._plan is not None:
            start = self._plan.coefficients
        plan = self.planner.plan(
            float(point[0]),
            float(point[1]),
            float(ydot_v),
            float(point[2]),
            self.weight,
            start=start,
        )
        self.records.append(
            ReplanRecord(
                t,
                plan.success,
                plan.status,
                plan.solve_time,
                plan.iterations,
                plan.log_det,
                plan.constraint_violation,
                plan.tracking_rms,
            )
        )
        if plan.success:
            self._plan, self._t_plan = plan, t
            if self.check_dense:
                self.dense_violations.append(self.planner.violation_dense(plan))
        self._t_next = t + self.replan_period

    def command(self, t: float, point: np.ndarray, ydot_v: float) -> float:
        if t >= self._t_next - 1e-9:
            self._replan(t, point, ydot_v)
        dyn = self.planner.dynamics
        if self._plan is None:  # no usable plan yet: the task path
            return float(
                feedback_linearising_alpha(
                    float(point[0]), float(point[1]), float(ydot_v), self.task, dyn
                )
            )
        ref = self.planner.reference(self._plan, t - self._t_plan)
        return float(
            feedback_linearising_alpha(float(point[0]), float(point[1]), float(ydot_v), ref, dyn)
        )

    # -- summaries -----------------------------------------------------------
    def replan_seconds(self) -> np.ndarray:
        return np.array([r.solve_time for r in self.records])

    def failures(self) -> dict[str, int]:
        """Count of every re-plan status that was not used (the fallback: the previous plan)."""
        out: dict[str, int] = {}
        for r in self.records:
            if not r.success:
                out[r.status] = out.get(r.status, 0) + 1
        return out
