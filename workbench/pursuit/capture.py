"""The go/no-go capture condition Eq. 4.32 and its validation by simulation.

Eq. 4.32 (with the absolute value the text omits, see ``docs/errata.md``):

    max eps + max_t |delta*(t)| < alpha = arccos((v2 / v1) cos(delta2)),

with ``v1`` the mean speed Eq. 4.20, ``max eps`` the heading swing Eq. 4.31 and,
for a prey whose heading is unknown, the worst case ``cos(delta2) = 1`` (the
prey flees along the line of sight), ``alpha = arccos(v2_max / v_bar)``.

The derivation assumes a slowly manoeuvring prey.  We make the prey's turning
rate explicit: a reference heading that starts turning at rate ``rho`` makes
the heading loop (Eq. 4.26, natural frequency ``sqrt(K2)``) oscillate with
amplitude ``rho / sqrt(K2)`` about it (linearised Eq. 4.26 with a ramp input),
so ``omega2_max / sqrt(K2)`` is added to the left-hand side, and the
condition is only claimed when ``omega2_max <= slow_ratio * sqrt(K2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.models.sleigh import SleighParams
from workbench.params import check_nonnegative, check_positive
from workbench.pursuit.geometry import closing_angle
from workbench.pursuit.simulate import PursuitOptions, simulate_pursuit
from workbench.pursuit.tactics import Prey, Tactic
from workbench.results import Result

__all__ = [
    "CaptureAssessment",
    "capture_guaranteed",
    "ValidationCase",
    "validation_cases",
    "simulate_case",
]


@dataclass(frozen=True)
class CaptureAssessment(Result):
    """Terms of Eq. 4.32 and the verdict (``reason`` says which term decides)."""

    guaranteed: bool
    margin: float
    alpha: float
    max_eps: float
    max_delta_star: float
    turn_term: float
    slow_prey: bool
    reason: str


def capture_guaranteed(
    prm: SleighParams,
    v2_max: float,
    omega2_max: float,
    tactic: Tactic,
    *,
    slow_ratio: float = 0.25,
    cycle=None,
) -> CaptureAssessment:
    """Is capture guaranteed?  Eq. 4.32 from gains, physics and the prey's limits.

    Parameters
    ----------
    prm : SleighParams
        Pursuer parameters and gains (need the forward-swimming cycle).
    v2_max : float
        Prey's maximum speed [m/s], >= 0.
    omega2_max : float
        Prey's maximum turning rate [rad/s], >= 0.
    tactic : Tactic
        Gives ``max_t |delta*(t)|``.
    slow_ratio : float
        The prey counts as slowly manoeuvring when ``omega2_max <= slow_ratio
        sqrt(K2)`` (default 0.25).
    cycle : SleighCycle, optional
        A converged forward-swimming cycle (:func:`forward_swimming_cycle`): its
        orbit-averaged speed and measured heading swing replace Eqs. 4.20 and
        4.31.  The orbit mean speed never exceeds Eq. 4.20 (errata E4.5), so
        this is the sharper, safer verdict away from ``d << sqrt(K2)``.

    Returns
    -------
    CaptureAssessment
        ``guaranteed`` when the prey is slow and ``margin > 0``, with
        ``margin = alpha - max_eps - max_delta_star - turn_term`` [rad].

    Examples
    --------
    >>> from workbench.pursuit.tactics import PurePursuit
    >>> capture_guaranteed(SleighParams(), 0.03, 0.1, PurePursuit()).guaranteed
    True
    """
    check_nonnegative("v2_max", v2_max, what="the prey's maximum speed in m/s")
    check_nonnegative("omega2_max", omega2_max, what="the prey's maximum turning rate in rad/s")
    check_positive("slow_ratio", slow_ratio, what="the slow-manoeuvre threshold")
    if cycle is not None:
        if not cycle.success:
            raise ValueError(f"cycle must be a converged orbit ({cycle.message})")
        v_bar = cycle.stats.mean_speed
        max_eps = cycle.stats.max_heading_deviation
    else:
        v_bar = prm.mean_speed_theory()
        max_eps = prm.max_heading_deviation_theory()
    alpha = closing_angle(v2_max / v_bar)
    dstar = tactic.delta_star_bound(prm, v2_max)
    turn = omega2_max / math.sqrt(prm.K2)
    slow = omega2_max <= slow_ratio * math.sqrt(prm.K2)
    if not math.isfinite(alpha):
        return CaptureAssessment(
            False,
            -math.inf,
            alpha,
            max_eps,
            dstar,
            turn,
            slow,
            f"prey faster than the mean speed v_bar = {v_bar:.4g} m/s",
        )
    if not math.isfinite(max_eps):
        return CaptureAssessment(
            False,
            -math.inf,
            alpha,
            max_eps,
            dstar,
            turn,
            slow,
            "Eq. 4.31 has no solution (K1/(a K2) > 2)",
        )
    margin = alpha - max_eps - dstar - turn
    ok = bool(margin > 0 and slow)
    if ok:
        reason = f"margin {margin:.3f} rad > 0"
    elif not slow:
        reason = (
            f"prey turns too fast for the slow-manoeuvre assumption "
            f"(omega2_max > {slow_ratio} sqrt(K2) = {slow_ratio * math.sqrt(prm.K2):.3g})"
        )
    else:
        reason = f"margin {margin:.3f} rad <= 0"
    return CaptureAssessment(ok, float(margin), alpha, max_eps, dstar, turn, slow, reason)


@dataclass(frozen=True)
class ValidationCase:
    """One simulated engagement of the validation sweep (picklable)."""

    prm: SleighParams
    tactic: Tactic
    prey: Prey
    r0: float
    theta0: float
    options: PursuitOptions


def validation_cases(
    prm: SleighParams,
    tactic: Tactic,
    v2_values,
    omega2_values,
    behaviours,
    n_geometries: int,
    rng: np.random.Generator,
    r0: float,
    options: PursuitOptions,
) -> list[ValidationCase]:
    """Engagements over prey speeds, turning rates, behaviours and random geometries.

    Each geometry draws the line-of-sight angle and the prey's initial
    heading uniformly from ``rng``.
    """
    cases = []
    for v2 in v2_values:
        for w2 in omega2_values:
            for beh in behaviours:
                for _ in range(n_geometries):
                    th0 = float(rng.uniform(-math.pi, math.pi))
                    heading = th0 + float(rng.uniform(-math.pi, math.pi))
                    cases.append(
                        ValidationCase(prm, tactic, Prey(v2, w2, beh, heading), r0, th0, options)
                    )
    return cases


def simulate_case(case: ValidationCase) -> dict:
    """Top-level (picklable) sweep worker: simulate one engagement."""
    res = simulate_pursuit(case.prm, case.tactic, case.prey, case.r0, case.theta0, case.options)
    return {
        "v2": case.prey.v2,
        "omega2": case.prey.omega2,
        "behaviour": case.prey.behaviour,
        "captured": res.captured,
        "capture_time": res.capture_time,
        "min_range": res.min_range,
        "status": res.status,
    }
