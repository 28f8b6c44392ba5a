"""Pursuit with the Chaplygin fish (Free 2019, §4.2–4.3): range dynamics,
tactics, the capture guarantee Eq. 4.32 and closed-loop pursuit simulation.
"""

from .capture import (
    CaptureAssessment,
    ValidationCase,
    capture_guaranteed,
    simulate_case,
    validation_cases,
)
from .geometry import closing_angle, range_rates, wrap_angle
from .motor_pursuit import (
    MotorPursuitOptions,
    MotorPursuitResult,
    StepResponseResult,
    simulate_motor_pursuit,
    simulate_motor_step,
)
from .simulate import PursuitOptions, PursuitResult, pursuit_flow, simulate_pursuit
from .tactics import (
    TACTICS,
    DeviatedPurePursuit,
    Intercept,
    ParallelNavigation,
    Prey,
    PurePursuit,
    Tactic,
)

__all__ = [
    "CaptureAssessment",
    "DeviatedPurePursuit",
    "Intercept",
    "MotorPursuitOptions",
    "MotorPursuitResult",
    "ParallelNavigation",
    "Prey",
    "PurePursuit",
    "PursuitOptions",
    "PursuitResult",
    "StepResponseResult",
    "TACTICS",
    "Tactic",
    "ValidationCase",
    "capture_guaranteed",
    "closing_angle",
    "pursuit_flow",
    "range_rates",
    "simulate_case",
    "simulate_motor_pursuit",
    "simulate_motor_step",
    "simulate_pursuit",
    "validation_cases",
    "wrap_angle",
]
