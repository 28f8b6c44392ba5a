"""The observability-seeking planner and controller: exact horizon model, constraints, gramian.

The planner predicts the 20 Hz sample-and-hold Eq. 5.27 loop tracking its
planned reference; the predicted path must be what that loop does (checked
against a plain float simulation with the foil module's own functions).  Its
gramian must equal the CVODES variational gramian along the same held
commands.  In the loop, every executed re-plan must satisfy the
observability-path constraints at its nodes, and on a denser grid checked in
floats with the vortices chosen by ``PathGeometry`` itself.
"""

import math

import numpy as np
import pytest

from workbench.control import (
    ActiveSensingController,
    ControlLoopSettings,
    ObservabilityPlanner,
    PathController,
    PlannedReference,
    PlannerSettings,
    run_control_loop,
)
from workbench.estimation import FoilPlantAdapter, StateEstimate, vortex_street_model
from workbench.models.foil import (
    FoilDynamicsParams,
    cross_stream_step,
    feedback_linearising_alpha,
    karman_gait_reference,
)
from workbench.observability.foil_setup import FoilObservabilitySetup
from workbench.optimize.path_constraints import PathGeometry
from workbench.params import ParameterError

DYN = FoilDynamicsParams(b=1.5)
SETUP = FoilObservabilitySetup()
TASK = karman_gait_reference(DYN.h)


@pytest.fixture(scope="module")
def planner():
    geo = PathGeometry.from_model(
        SETUP.model(),
        wall_half_width=0.125,
        wall_margin=0.01,
        min_sensor_vortex_distance=0.02,
        min_vortex_body_clearance=0.005,
        min_vortex_trailing_edge_distance=0.02,
        alpha_max=DYN.alpha_max,
    )
    return ObservabilityPlanner(SETUP, DYN, geo, TASK, PlannerSettings(horizon=1.0))


def test_planned_reference_starts_at_the_foil_and_rejoins_the_task(planner):
    phi0, y0, v0 = 0.7, -0.05, 0.02
    c = planner.start_on_foil(phi0, y0, v0)
    c[2:] = [0.01, -0.02, 0.005]
    w, T = planner.omega, planner.settings.horizon
    r0 = PlannedReference(TASK, c, T, 0.0)
    assert r0.value(phi0) == pytest.approx(y0, abs=1e-15)
    assert r0.rate(phi0, w) == pytest.approx(v0, abs=1e-15)
    for tau in (T, T + 0.3):  # value and slope of the deviation vanish at the horizon
        r = PlannedReference(TASK, c, T, tau)
        phi = phi0 + w * tau
        assert r.value(phi) == pytest.approx(TASK.value(phi), abs=1e-15)
        assert r.rate(phi, w) == pytest.approx(TASK.rate(phi, w), abs=1e-15)
    # derivatives of the deviation against central differences
    eps, tau = 1e-6, 0.37
    for order, f in (
        (1, lambda t: PlannedReference(TASK, c, T, t)._delta(0)),
        (2, lambda t: PlannedReference(TASK, c, T, t)._delta(1)),
    ):
        fd = (f(tau + eps) - f(tau - eps)) / (2 * eps)
        assert PlannedReference(TASK, c, T, tau)._delta(order) == pytest.approx(
            fd, rel=1e-6, abs=1e-9
        )


def test_plan_is_the_sample_and_hold_loop(planner):
    """The NLP's predicted y_v and commands equal a float simulation of Eq. 5.27 at 20 Hz."""
    plan = planner.plan(0.4, TASK.value(0.4) + 0.01, 0.0, 0.06, 1.0)
    assert plan.success, plan.message
    st = planner.settings
    y, v = plan.y0, plan.ydot0
    for k in range(st.n_holds):
        tau = k * st.hold
        phi = plan.phi0 + planner.omega * tau
        a = feedback_linearising_alpha(phi, y, v, planner.reference(plan, tau), DYN)
        assert a == pytest.approx(plan.alpha[k], abs=1e-12)
        y, v = cross_stream_step(y, v, a, st.hold, DYN)
        assert y == pytest.approx(plan.y[k + 1], abs=1e-12)


def test_plan_gramian_equals_cvodes(planner):
    """Explicit sum over the samples vs the CVODES variational gramian (GramianEvaluator)."""
    import casadi as ca

    from workbench.models.foil import dynamics_function
    from workbench.observability import GramianEvaluator, sampled_rule

    plan = planner.plan(-2.0, TASK.value(-2.0), 0.0, 0.05, 3.0)
    assert plan.success, plan.message
    N, fs = planner.settings.n_holds, planner.settings.control_rate
    H = SETUP.model().measurement_function()
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    f = ca.Function("plant", [x, u], [dynamics_function(DYN)(x, u[0])])
    h = ca.Function("h", [x, u], [H(ca.vertcat(x[0], x[1], x[3]), u[1])])
    ev = GramianEvaluator(f, h, sampled_rule((N + 1) / fs, fs))
    a = np.concatenate([plan.alpha, [0.0]])
    U = np.column_stack([a, np.concatenate([[0.0], a[:-1]])])  # (drive, in effect at the sample)
    J = ev.output_sensitivities([plan.phi0, plan.y0, plan.ydot0, plan.gamma], U)[1:]
    G = J[:, :, [0, 1, 3]] * np.array(SETUP.state_scale) / math.sqrt(SETUP.R_p)
    W = np.einsum("kia,kib->ab", G, G) / fs
    np.testing.assert_allclose(planner.gramian(plan), W, rtol=1e-6, atol=1e-9 * np.abs(W).max())
    assert plan.log_det == pytest.approx(np.log(np.linalg.det(W + 1e-6 * np.eye(3))), rel=1e-6)


def test_weight_trades_tracking_for_information(planner):
    lo = planner.plan(2.5, TASK.value(2.5), 0.0, 0.06, 0.0)
    hi = planner.plan(2.5, TASK.value(2.5), 0.0, 0.06, 10.0)
    assert lo.success and hi.success
    assert hi.log_det > lo.log_det + 1.0
    assert hi.tracking_rms > lo.tracking_rms


class _TruthEstimator:
    """Reports the true state (the controller's constraints are checked, not an estimator)."""

    def __init__(self, model):
        from workbench.estimation import FilterCounters

        self.model, self.counters, self.x = model, FilterCounters(), None

    def update(self, z, u=None):
        return None

    def predict(self, u, dt):
        self.x = self.x + np.array(
            [
                2 * math.pi * DYN.U / DYN.a * dt,
                cross_stream_step(0.0, u.ydot_v, u.alpha, dt, DYN)[0],
                0.0,
            ]
        )

    def estimate(self):
        x = self.model.wrap(self.x)
        return StateEstimate(mean=x, cov=1e-6 * np.eye(3), mode=x, lower=x, upper=x)


def test_every_executed_replan_respects_the_constraints(planner):
    flow = SETUP.model()
    model = vortex_street_model(
        flow, FoilPlantAdapter(DYN).cross_stream_step, R_p=49.0, diffusion=(1e-4, 1e-6, 1e-9)
    )
    truth = np.array([1.1, -0.07, 0.07])
    est = _TruthEstimator(model)
    est.x = truth.copy()
    ctrl = ActiveSensingController(planner, weight=10.0, replan_period=0.5)
    K = 100
    run = run_control_loop(
        DYN,
        model,
        flow,
        truth,
        np.zeros((K, 3)),
        ControlLoopSettings(n_steps=K, control_start=0.0),
        est,
        ctrl,
    )
    assert not run.failed
    recs = ctrl.records
    assert len(recs) == 10
    executed = [r for r in recs if r.success]
    assert len(executed) >= 8, [r.status for r in recs]
    assert all(r.constraint_violation <= 1e-6 for r in executed)
    # between the 20 Hz nodes a vortex moves U / 80 Hz: the scaled squared distance may dip
    # by about 2 U / (f d_min) (the observability-path problem's bound)
    assert max(ctrl.dense_violations) <= 4 * DYN.U / (20.0 * 0.02)
    assert ctrl.failures() == {
        r.status: sum(1 for q in recs if q.status == r.status and not q.success)
        for r in recs
        if not r.success
    }
    # the loop stayed inside the walls
    assert np.max(np.abs(run.truth[:, 1] + 0.5 * DYN.h)) <= 0.125 - 0.01 + 1e-3


def test_path_controller_is_eq_5_27(planner):
    pc = PathController(DYN, TASK)
    point = np.array([0.3, -0.1, 0.06])
    assert pc.command(0.0, point, 0.01) == feedback_linearising_alpha(0.3, -0.1, 0.01, TASK, DYN)


def test_bad_settings():
    with pytest.raises(ParameterError, match="horizon"):
        PlannerSettings(horizon=0.03)
    with pytest.raises(ParameterError, match="IPOPT options"):
        PlannerSettings(ipopt=(("no_such_option", 1),))


def test_replan_period_longer_than_horizon_is_refused(planner):
    with pytest.raises(ParameterError, match="replan_period"):
        ActiveSensingController(planner, weight=1.0, replan_period=5.0)
