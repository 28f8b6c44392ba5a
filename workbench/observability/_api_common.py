"""Shared construction of a :class:`GramianEvaluator` for the one-shot functions."""

from __future__ import annotations

from workbench.observability.evaluator import DEFAULT_ABSTOL, DEFAULT_RELTOL, GramianEvaluator
from workbench.observability.quadrature import (
    DEFAULT_PANELS,
    DEFAULT_QUADRATURE_ORDER,
    gauss_legendre_rule,
    sampled_rule,
)


def build_evaluator(
    dynamics,
    output,
    tau,
    *,
    n_intervals,
    quadrature_order,
    quadrature_panels,
    sample_rate,
    integrator,
    abstol,
    reltol,
) -> GramianEvaluator:
    """The evaluator of the continuous (Gauss–Legendre) or sampled gramian on [0, tau]."""
    if sample_rate is None:
        rule = gauss_legendre_rule(
            tau,
            1 if n_intervals is None else n_intervals,
            order=quadrature_order,
            panels=quadrature_panels,
        )
    else:
        rule = sampled_rule(tau, sample_rate, n_intervals)
    return GramianEvaluator(
        dynamics, output, rule, integrator=integrator, abstol=abstol, reltol=reltol
    )


DEFAULTS = dict(
    n_intervals=None,
    quadrature_order=DEFAULT_QUADRATURE_ORDER,
    quadrature_panels=DEFAULT_PANELS,
    sample_rate=None,
    integrator="cvodes",
    abstol=DEFAULT_ABSTOL,
    reltol=DEFAULT_RELTOL,
)
