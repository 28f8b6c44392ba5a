"""Range dynamics, tactics, the capture guarantee Eq. 4.32 and the DC motor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.models.dc_motor import DCMotorParams
from workbench.models.sleigh import SleighParams
from workbench.params import ParameterError
from workbench.pursuit.capture import capture_guaranteed, simulate_case, validation_cases
from workbench.pursuit.geometry import closing_angle, range_rates
from workbench.pursuit.motor_pursuit import MotorPursuitOptions, simulate_motor_pursuit
from workbench.pursuit.simulate import PursuitOptions, simulate_pursuit
from workbench.pursuit.tactics import (
    DeviatedPurePursuit,
    Intercept,
    ParallelNavigation,
    Prey,
    PurePursuit,
)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(0.1, 5),
    st.floats(-3, 3),
    st.floats(0, 1),
    st.floats(-3, 3),
    st.floats(0, 1),
    st.floats(-3, 3),
)
def test_range_rates_match_cartesian_derivative(r, theta, v1, g1, v2, g2):
    """Eqs. 4.1-4.2 against d/dt of the relative position."""
    rel = r * np.array([math.cos(theta), math.sin(theta)])
    vel = v2 * np.array([math.cos(g2), math.sin(g2)]) - v1 * np.array([math.cos(g1), math.sin(g1)])
    rdot, thdot = range_rates(r, v1, g1 - theta, v2, g2 - theta)
    assert rdot == pytest.approx(rel @ vel / r, abs=1e-12)
    assert thdot == pytest.approx((rel[0] * vel[1] - rel[1] * vel[0]) / r**2, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 0.99), st.floats(-3, 3), st.floats(0, 1))
def test_closing_angle_is_the_rdot_zero_boundary(q, d2, frac):
    alpha = closing_angle(q, d2)
    rdot, _ = range_rates(1.0, 1.0, frac * alpha, q, d2)
    assert rdot <= 1e-12
    rdot_edge, _ = range_rates(1.0, 1.0, alpha, q, d2)
    assert rdot_edge == pytest.approx(0.0, abs=1e-12)


def test_closing_angle_impossible():
    assert math.isnan(closing_angle(1.2, 0.0))


@pytest.mark.parametrize(
    "tactic", [PurePursuit(), DeviatedPurePursuit(-0.3), Intercept(), ParallelNavigation()]
)
def test_each_tactic_captures_a_slow_prey(tactic):
    prm = SleighParams()
    res = simulate_pursuit(prm, tactic, Prey(0.05, 0.05, "weave", 1.5), 2.0, 0.3)
    assert res.captured and 5.0 < res.capture_time < 100.0
    assert res.min_range <= 0.15


def test_deviated_pursuit_holds_its_angle():
    """Averaged over the strokes the heading sits delta* off the line of sight."""
    prm = SleighParams()
    res = simulate_pursuit(
        prm, DeviatedPurePursuit(-0.3), Prey(0.02, 0.0, "straight", 1.5), 3.0, 0.0
    )
    late = res.t > 10.0
    assert np.mean(res.delta1[late]) == pytest.approx(-0.3, abs=0.05)


def test_parallel_navigation_keeps_line_of_sight_fixed():
    """Against a straight-moving prey the LOS angle stays nearly constant (Fig. 4.7d)."""
    prm = SleighParams()
    res = simulate_pursuit(prm, ParallelNavigation(), Prey(0.05, 0.0, "straight", 1.5), 3.0, 0.0)
    s = res.states
    theta = np.unwrap(np.arctan2(s[:, 6] - s[:, 1], s[:, 5] - s[:, 0]))
    pp = simulate_pursuit(prm, PurePursuit(), Prey(0.05, 0.0, "straight", 1.5), 3.0, 0.0)
    sp = pp.states
    theta_pp = np.unwrap(np.arctan2(sp[:, 6] - sp[:, 1], sp[:, 5] - sp[:, 0]))
    half = slice(0, len(theta) // 2)
    assert np.ptp(theta[half]) < 0.3 * np.ptp(theta_pp[: len(theta_pp) // 2])
    assert res.capture_time < pp.capture_time


def test_capture_guarantee_terms():
    prm = SleighParams()
    g = capture_guaranteed(prm, 0.05, 0.0, PurePursuit())
    assert g.alpha == pytest.approx(math.acos(0.05 / prm.mean_speed_theory()))
    assert g.max_eps == pytest.approx(prm.max_heading_deviation_theory())
    assert g.guaranteed and g.margin == pytest.approx(g.alpha - g.max_eps)
    # absolute value of delta* (erratum): +0.3 and -0.3 give the same verdict
    gp = capture_guaranteed(prm, 0.05, 0.0, DeviatedPurePursuit(0.3))
    gm = capture_guaranteed(prm, 0.05, 0.0, DeviatedPurePursuit(-0.3))
    assert gp.margin == gm.margin == pytest.approx(g.margin - 0.3)
    assert not capture_guaranteed(prm, 1.1 * prm.mean_speed_theory(), 0.0, PurePursuit()).guaranteed
    assert not capture_guaranteed(prm, 0.05, 2.0, PurePursuit()).guaranteed  # fast turner


def test_no_false_guarantees_in_a_small_sweep():
    """Every engagement Eq. 4.32 calls guaranteed is captured in simulation."""
    prm = SleighParams()
    rng = np.random.default_rng(7)
    v_bar = prm.mean_speed_theory()
    n_g = 0
    for tactic in (PurePursuit(), ParallelNavigation()):
        for ratio in (0.3, 0.7):
            for w2 in (0.0, 0.5):
                g = capture_guaranteed(prm, ratio * v_bar, w2, tactic)
                cases = validation_cases(
                    prm,
                    tactic,
                    [ratio * v_bar],
                    [w2],
                    ["evade", "weave"],
                    1,
                    rng,
                    2.0,
                    PursuitOptions(t_max=200.0, dt=0.1),
                )
                for c in cases:
                    out = simulate_case(c)
                    if g.guaranteed:
                        n_g += 1
                        assert out["captured"], (tactic.kind, ratio, w2, out)
    assert n_g >= 4


def test_dc_motor_constants_and_inverse():
    m = DCMotorParams()
    assert m.C1 == pytest.approx(0.01 * 20.4 / 4.0)
    assert m.C2 == pytest.approx(0.01 * 0.01 * 20.4**2 / 4.0)
    rng = np.random.default_rng(1)
    u = rng.uniform(-0.05, 0.05, 50)
    psi = rng.uniform(-40, 40, 50)
    # Eq. 4.43 inverts Eq. 4.42
    np.testing.assert_allclose(m.torque_from_pwm(m.pwm_from_torque(u, psi), psi), u, atol=1e-14)
    pwm, sat = m.pwm_command(np.array([0.0, 10.0, -10.0]), np.zeros(3))
    assert list(pwm) == [0, 255, -255] and list(sat) == [False, True, True]


def test_motor_pursuit_with_and_without_drift():
    """Fig. 4.13 with motor-feasible gains: captured with and without IMU drift,
    drift slows the capture; integer PWM within +-255."""
    prm = SleighParams(K1=0.35, K2=10.0)
    motor = DCMotorParams()
    v2 = 0.3 * prm.mean_speed_theory()
    base = simulate_motor_pursuit(prm, motor, MotorPursuitOptions(t_max=200.0, v2=v2))
    drift = simulate_motor_pursuit(
        prm, motor, MotorPursuitOptions(t_max=200.0, v2=v2, drift_deg_per_min=10.0)
    )
    assert base.captured and drift.captured
    assert drift.capture_time > base.capture_time
    assert base.saturation_fraction == 0.0
    assert np.all(np.abs(base.pwm) <= 255) and np.all(base.pwm == np.rint(base.pwm))


def test_strong_gains_saturate_the_driver():
    """K1 = 1: the stroke needs wheel rates beyond the back-EMF limit V_max/(K_e K_g);
    the PWM saturates a fifth of the time (a physical limit, reported)."""
    prm = SleighParams()
    res = simulate_motor_pursuit(
        prm, DCMotorParams(), MotorPursuitOptions(t_max=60.0, v2=0.3 * prm.mean_speed_theory())
    )
    assert res.saturation_fraction > 0.1 and res.max_abs_pwm == 255


def test_step_response_through_the_motor():
    """Fig. 4.12: the stroke-averaged heading settles on the 20 deg step; with IMU drift
    the true heading walks away at the drift rate (the controller tracks the IMU)."""
    from workbench.pursuit.motor_pursuit import simulate_motor_step

    prm = SleighParams(K1=0.35, K2=10.0)
    clean = simulate_motor_step(prm, DCMotorParams(), control_rate=200.0, t_max=50.0)
    assert clean.settling_time < 5.0 and abs(clean.final_error) < math.radians(1.0)
    drift = simulate_motor_step(
        prm, DCMotorParams(), control_rate=200.0, t_max=50.0, drift_deg_per_min=10.0
    )
    # by the end (t ~ 49 s) the IMU is ~8 deg ahead: the true mean heading lags by that
    expected = -math.radians(10.0 / 60.0) * (drift.t[-1] - 1.0)
    assert drift.final_error == pytest.approx(expected, abs=math.radians(1.5))


def test_bad_input():
    with pytest.raises(ParameterError, match="v2 must be >= 0"):
        Prey(v2=-1.0)
    with pytest.raises(ParameterError, match="behaviour must be one of"):
        Prey(behaviour="zigzag")
    with pytest.raises(ParameterError, match=r"\|delta_star\| < pi/2"):
        DeviatedPurePursuit(2.0)
    with pytest.raises(ParameterError, match="R must be > 0"):
        DCMotorParams(R=0.0)
    with pytest.raises(ParameterError, match="r0 must be > r_capture"):
        simulate_pursuit(SleighParams(), PurePursuit(), Prey(), 0.1)


def test_cycle_based_guarantee_is_no_less_conservative_in_speed():
    """With the shooting orbit the speed term uses mean(v) <= b K1/(m l) (E4.5)."""
    from workbench.periodic.sleigh_orbit import forward_swimming_cycle

    prm = SleighParams(d=2.0, K1=0.5, K2=40.0)
    c = forward_swimming_cycle(prm)
    g_th = capture_guaranteed(prm, 0.02, 0.0, PurePursuit())
    g_cy = capture_guaranteed(prm, 0.02, 0.0, PurePursuit(), cycle=c)
    assert c.stats.mean_speed < prm.mean_speed_theory()
    assert g_cy.alpha < g_th.alpha
    assert g_cy.max_eps == pytest.approx(c.stats.max_heading_deviation)


def test_motor_constants_match_the_published_values():
    """C1 = 0.05 N m/V and C2 = 0.01 N m s (§4.3.1), printed to one digit; R = 4 ohm
    from the stated 3 A stall at 12 V (validation/sleigh-pursuit.toml)."""
    from workbench.catalogue import published

    m = DCMotorParams()
    assert published("sleigh-pursuit", "C1").within(m.C1)
    assert published("sleigh-pursuit", "C2").within(m.C2)
    # the stall test itself: 12 V / R = 3 A and K_tau K_g * 3 A ~ 0.595 N m (to 3 %)
    assert 12.0 / m.R == pytest.approx(3.0)
    assert m.K_tau * m.K_g * 3.0 == pytest.approx(0.595, rel=0.03)


def _heading_error_residual(prm, res):
    """delta'' - (-(m l/b) v omega + K1 omega - K2 sin(delta - delta*)) on the output grid
    (delta = gamma - theta; second differences, error O(dt^2))."""
    t, z = res.t, res.states
    theta = np.unwrap(np.arctan2(z[:, 6] - z[:, 1], z[:, 5] - z[:, 0]))
    delta = z[:, 3] - theta
    dd = np.gradient(np.gradient(delta, t), t)
    v, w = z[:, 2], z[:, 4]
    rhs = -(prm.m * prm.l / prm.b) * v * w + prm.K1 * w - prm.K2 * np.sin(delta - res.delta_star)
    theta_dd = np.gradient(np.gradient(theta, t), t)
    sl = slice(5, -5)
    return np.max(np.abs((dd - rhs)[sl])), np.max(np.abs(theta_dd[sl]))


def test_mu_feedforward_cancels_the_line_of_sight_acceleration():
    """§4.2.1: with mu = theta'' (the default) the heading error obeys Eq. 4.24 exactly,
    delta'' = -(m l/b) v omega + K1 omega - K2 sin(delta - delta*); with mu = 0 the
    residual is the line-of-sight acceleration -theta''. Close circling prey (large theta'')."""
    prm = SleighParams()
    prey = Prey(v2=0.06, omega2=0.3, behaviour="circle", heading=1.5)
    out = {}
    for ff in ("theta_ddot", "none"):
        opts = PursuitOptions(
            t_max=8.0, dt=0.002, chunk_steps=4000, reltol=1e-10, r_capture=0.05, mu_feedforward=ff
        )
        res = simulate_pursuit(prm, PurePursuit(), prey, r0=1.0, options=opts)
        assert res.success
        out[ff] = _heading_error_residual(prm, res)
    resid_ff, th_dd = out["theta_ddot"]
    resid_none, th_dd_none = out["none"]
    assert th_dd_none > 0.05  # the forcing the feed-forward removes
    assert resid_ff < 2e-3 * th_dd_none  # only the O(dt^2) differencing error left
    assert resid_none == pytest.approx(th_dd_none, rel=0.05)


def test_mu_feedforward_option_is_validated():
    with pytest.raises(ParameterError, match=r"mu_feedforward must be one of \['theta_ddot'"):
        PursuitOptions(mu_feedforward="prey_acceleration")
