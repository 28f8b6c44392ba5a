"""Declarative models that build their CasADi Functions once.

``sleigh`` the Chaplygin sleigh / fish of ch. 4 (closed loop, full model,
reduced pendulum), ``dc_motor`` the reaction-wheel motor of §4.3, ``foil``
the foil dynamics and flow-relative control of §5.3.
"""

from .dc_motor import PWM_MAX, DCMotorParams, motor_torque_function
from .foil import (
    TRACKABLE_DAMPING,
    ClosedLoopResult,
    FoilDynamicsParams,
    SinusoidalReference,
    cross_stream_acceleration,
    cross_stream_step,
    dynamics_function,
    feedback_linearising_alpha,
    karman_gait_reference,
    lift,
    max_trackable_damping,
    optimal_observability_reference,
    phase_rate,
    simulate_closed_loop,
)
from .sleigh import (
    CLOSED_LOOP_PARAMS,
    FULL_CLOSED_LOOP_PARAMS,
    FULL_PARAMS,
    PENDULUM_PARAMS,
    SleighParams,
    autonomous_function,
    closed_loop_function,
    control_torque_function,
    full_closed_loop_function,
    full_model_function,
    pendulum_function,
)

__all__ = [
    "CLOSED_LOOP_PARAMS",
    "ClosedLoopResult",
    "DCMotorParams",
    "FULL_CLOSED_LOOP_PARAMS",
    "FULL_PARAMS",
    "FoilDynamicsParams",
    "PENDULUM_PARAMS",
    "PWM_MAX",
    "SinusoidalReference",
    "SleighParams",
    "TRACKABLE_DAMPING",
    "autonomous_function",
    "closed_loop_function",
    "control_torque_function",
    "cross_stream_acceleration",
    "cross_stream_step",
    "dynamics_function",
    "feedback_linearising_alpha",
    "full_closed_loop_function",
    "full_model_function",
    "karman_gait_reference",
    "lift",
    "max_trackable_damping",
    "motor_torque_function",
    "optimal_observability_reference",
    "pendulum_function",
    "phase_rate",
    "simulate_closed_loop",
]
