"""Declarative models that build their CasADi Functions once.

``sleigh`` the Chaplygin sleigh / fish of ch. 4 (closed loop, full model,
reduced pendulum), ``dc_motor`` the reaction-wheel motor of §4.3, ``foil``
the foil dynamics and flow-relative control of §5.3.
"""

from .dc_motor import DCMotorParams, motor_torque_function, PWM_MAX
from .foil import (ClosedLoopResult, cross_stream_acceleration, cross_stream_step,
                   dynamics_function, feedback_linearising_alpha, FoilDynamicsParams,
                   karman_gait_reference, lift, max_trackable_damping,
                   optimal_observability_reference, phase_rate, simulate_closed_loop,
                   SinusoidalReference, TRACKABLE_DAMPING)
from .sleigh import (autonomous_function, closed_loop_function, CLOSED_LOOP_PARAMS,
                     control_torque_function, full_closed_loop_function, FULL_CLOSED_LOOP_PARAMS,
                     full_model_function, FULL_PARAMS, pendulum_function, PENDULUM_PARAMS,
                     SleighParams)

__all__ = [
    "CLOSED_LOOP_PARAMS", "ClosedLoopResult", "DCMotorParams", "FULL_CLOSED_LOOP_PARAMS",
    "FULL_PARAMS", "FoilDynamicsParams", "PENDULUM_PARAMS", "PWM_MAX", "SinusoidalReference",
    "SleighParams", "TRACKABLE_DAMPING", "autonomous_function", "closed_loop_function",
    "control_torque_function", "cross_stream_acceleration", "cross_stream_step",
    "dynamics_function", "feedback_linearising_alpha", "full_closed_loop_function",
    "full_model_function", "karman_gait_reference", "lift", "max_trackable_damping",
    "motor_torque_function", "optimal_observability_reference", "pendulum_function", "phase_rate",
    "simulate_closed_loop",
]
