"""Observability-seeking control of the lateral-line foil (beyond Free 2019, §5.3-5.4).

``ObservabilityPlanner`` (the re-plan NLP, built once), ``ActiveSensingController``
(receding-horizon re-planning, Eq. 5.27 on the plan), ``PathController``
(Eq. 5.27 on a fixed sinusoid) and ``run_control_loop`` (an estimator and a
controller in the loop of Fig. 5.1).
"""

from .controllers import ActiveSensingController, Controller, PathController, ReplanRecord
from .loop import ControlLoopSettings, run_control_loop
from .planner import (
    DEFAULT_IPOPT,
    ObservabilityPlanner,
    Plan,
    PlannedReference,
    PlannerSettings,
    constraint_scales,
)

__all__ = [
    "ActiveSensingController",
    "ControlLoopSettings",
    "Controller",
    "DEFAULT_IPOPT",
    "ObservabilityPlanner",
    "PathController",
    "Plan",
    "PlannedReference",
    "PlannerSettings",
    "ReplanRecord",
    "constraint_scales",
    "run_control_loop",
]
