"""Shooting, Floquet multipliers and the averaging identities of the sleigh cycle."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from workbench.models.sleigh import SleighParams
from workbench.numeric import FlowMap
from workbench.params import ParameterError
from workbench.periodic.shooting import ShootingOptions, limit_cycle_by_shooting
from workbench.periodic.sleigh_orbit import (
    cycle_by_long_simulation,
    forward_swimming_cycle,
    sleigh_flow,
)


def _hopf_normal_form() -> FlowMap:
    """x' = mu x - y - x r^2, y' = x + mu y - y r^2: cycle r = sqrt(mu), T = 2 pi,
    nontrivial Floquet multiplier exp(-4 pi mu) (closed form)."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    r2 = x[0] ** 2 + x[1] ** 2
    f = ca.vertcat(p[0] * x[0] - x[1] - x[0] * r2, x[0] + p[0] * x[1] - x[1] * r2)
    return FlowMap(ca.Function("hopf", [x, p], [f], ["x", "p"], ["xdot"]))


@pytest.mark.parametrize("n_segments", [1, 5])
def test_shooting_recovers_closed_form_cycle(n_segments):
    mu = 0.3
    res = limit_cycle_by_shooting(
        _hopf_normal_form(), [mu], [0.8, 0.1], 6.0, ShootingOptions(n_segments=n_segments)
    )
    assert res.success, res.message
    assert res.residual_norm < 1e-10
    assert res.period == pytest.approx(2 * math.pi, abs=1e-9)
    assert np.hypot(*res.x0) == pytest.approx(math.sqrt(mu), abs=1e-9)
    assert res.floquet.trivial_error < 1e-8
    assert abs(res.floquet.nontrivial[0]) == pytest.approx(math.exp(-4 * math.pi * mu), rel=1e-6)


@pytest.fixture(scope="module")
def cycle():
    return forward_swimming_cycle(SleighParams())


def test_sleigh_cycle_convergence_certificate(cycle):
    s = cycle.shooting
    assert s.success and s.status == "converged"
    assert s.residual_norm < 1e-10
    assert s.periodicity_error < 1e-8
    assert s.iterations <= 10
    # quadratic convergence: the last residuals drop superlinearly
    h = s.residual_history
    assert h[-1] < h[-2] ** 1.5 or h[-1] < 1e-12


def test_trivial_floquet_multiplier_is_one(cycle):
    fl = cycle.shooting.floquet
    assert fl.trivial_error < 1e-8
    assert fl.eigvec_residual < 1e-8  # M f(x0) = f(x0)
    assert fl.stable and fl.max_nontrivial_modulus < 1.0


def test_multiple_shooting_agrees_with_single(cycle):
    ms = forward_swimming_cycle(SleighParams(), ShootingOptions(n_segments=6))
    assert ms.success
    assert ms.shooting.period == pytest.approx(cycle.shooting.period, rel=1e-9)
    np.testing.assert_allclose(
        ms.shooting.floquet.multipliers, cycle.shooting.floquet.multipliers, atol=1e-7
    )


def test_monodromy_matches_finite_differences(cycle):
    s = cycle.shooting
    prm = cycle.params
    flow = sleigh_flow()
    p = prm.closed_loop_vector()
    h = 1e-6
    fd = np.empty((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        xp = np.asarray(flow.flow(x0=s.x0 + e, p=p, tau=s.period)["xf"]).ravel()
        xm = np.asarray(flow.flow(x0=s.x0 - e, p=p, tau=s.period)["xf"]).ravel()
        fd[:, j] = (xp - xm) / (2 * h)
    np.testing.assert_allclose(s.monodromy, fd, atol=1e-6)


def test_exact_averaging_identities(cycle):
    """mean(omega^2) = (d/l) mean(v) and mean(v omega^2)/mean(omega^2) = b K1/(m l),
    exact on any periodic orbit (module docstring of sleigh_orbit)."""
    prm, st = cycle.params, cycle.stats
    assert st.mean_omega_sq == pytest.approx(prm.d / prm.l * st.mean_speed, rel=1e-8)
    assert st.weighted_mean_speed == pytest.approx(prm.mean_speed_theory(), rel=1e-8)


@pytest.mark.parametrize(
    "kw,tol",
    [
        # slow speed dynamics (d << sqrt(K2)): v is nearly constant, Eq. 4.20 is sharp
        ({}, 0.01),
        ({"d": 0.2, "K1": 0.5, "K2": 10.0}, 0.01),
    ],
)
def test_averaging_predictions_eqs_4_20_4_21_4_31(kw, tol):
    prm = SleighParams(**kw)
    c = forward_swimming_cycle(prm)
    assert c.success
    assert c.stats.mean_speed == pytest.approx(prm.mean_speed_theory(), rel=tol)
    assert c.stats.mean_omega_sq == pytest.approx(prm.mean_omega_sq_theory(), rel=tol)
    # Eq. 4.31 (small-angle pendulum) within 2 % at a 0.5 rad swing
    assert c.stats.max_heading_deviation == pytest.approx(
        prm.max_heading_deviation_theory(), rel=0.02
    )


def test_eq_4_20_degrades_with_fast_speed_dynamics():
    """With d comparable to sqrt(K2), v swings over the stroke and the plain mean
    falls below b K1/(m l) (the omega^2-weighted mean stays exact)."""
    prm = SleighParams(d=2.0, K1=0.5, K2=4.0)
    c = forward_swimming_cycle(prm)
    assert c.success
    gap = 1 - c.stats.mean_speed / prm.mean_speed_theory()
    assert 0.05 < gap < 0.2
    assert c.stats.weighted_mean_speed == pytest.approx(prm.mean_speed_theory(), rel=1e-8)


def test_long_simulation_finds_the_same_orbit(cycle):
    sim = cycle_by_long_simulation(cycle.params, tol=1e-9)
    assert sim.success, sim.message
    assert sim.period == pytest.approx(cycle.shooting.period, rel=1e-7)
    # the long simulation's section point lies on the shooting orbit
    d = np.min(np.max(np.abs(cycle.orbit - sim.x0), axis=1))
    assert d < 2e-3  # orbit sampled at 2048 points: grid spacing bound


def test_failed_shooting_is_reported_not_returned():
    prm = SleighParams()
    res = limit_cycle_by_shooting(
        sleigh_flow(), prm.closed_loop_vector(), [0.5, 2.5, 3.0], 0.3, ShootingOptions(max_iter=2)
    )
    assert not res.success
    assert res.status in {"max_iter", "line_search", "nonpositive_period", "integrator"}
    assert res.monodromy is None and res.floquet is None
    assert math.isinf(res.periodicity_error)
    assert "residual" in res.message


def test_gains_outside_region_are_rejected_with_boundary():
    with pytest.raises(ParameterError, match=r"outside the forward-swimming region.*K1_max = "):
        forward_swimming_cycle(SleighParams(K1=10.0, K2=1.0))


def test_bad_options():
    with pytest.raises(ParameterError, match="n_segments must be an integer >= 1"):
        ShootingOptions(n_segments=0)
    with pytest.raises(ParameterError, match="period_guess must be > 0"):
        limit_cycle_by_shooting(
            sleigh_flow(), SleighParams().closed_loop_vector(), [0.1, 0.1, 0.1], -1.0
        )


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    l=st.floats(0.02, 0.1), d=st.floats(0.1, 2.0), K2=st.floats(2.0, 30.0), q=st.floats(0.05, 0.6)
)
def test_cycle_invariants_for_random_fish(l, d, K2, q):
    """Any fish inside the region (K1 = q a K2, swing ~ sqrt(2q) < 1.1 rad):
    converged, trivial multiplier 1, the exact averaging identities."""
    base = SleighParams(l=l, d=d, K2=K2)
    prm = SleighParams(l=l, d=d, K2=K2, K1=q * base.a * K2)
    c = forward_swimming_cycle(prm)
    assert c.success, c.message
    assert c.shooting.residual_norm < 1e-10
    assert c.shooting.floquet.trivial_error < 1e-8
    assert c.stats.mean_omega_sq == pytest.approx(prm.d / prm.l * c.stats.mean_speed, rel=1e-7)
    assert c.stats.weighted_mean_speed == pytest.approx(prm.mean_speed_theory(), rel=1e-7)
    assert c.stats.mean_speed <= prm.mean_speed_theory() * (1 + 1e-9)  # E4.5


def test_liouville_formula_for_the_monodromy(cycle):
    """det M = exp(integral of div f over a period) (Liouville); for Eqs. 4.4, 4.5, 4.9
    div f = -d + K1 - (m l / b) v, so det M = exp(T (K1 - d - (m l / b) mean v))."""
    prm, s = cycle.params, cycle.shooting
    expected = math.exp(
        s.period * (prm.K1 - prm.d - prm.m * prm.l / prm.b * cycle.stats.mean_speed)
    )
    assert np.linalg.det(s.monodromy) == pytest.approx(expected, rel=1e-7)
    assert np.prod(s.floquet.multipliers).real == pytest.approx(expected, rel=1e-7)


def test_full_loop_swims_beyond_the_pendulum_boundary():
    """E4.12: with slow speed dynamics the 3-state loop keeps a stable cycle above the
    fast-speed (pendulum) boundary of Fig. 4.5."""
    from workbench.periodic.global_bifurcation import k1_max_by_connection

    prm = SleighParams(K1=10.0)
    assert k1_max_by_connection(prm.a, prm.K2) < 7.3
    c = forward_swimming_cycle(prm)
    assert c.success and c.shooting.floquet.stable
    assert c.shooting.floquet.trivial_error < 1e-8
    assert c.stats.max_heading_deviation < math.pi
