"""The moving-horizon estimator: exact on linear-Gaussian models, warm starts, failures.

On a linear-Gaussian model the window problem is a linear least-squares
problem and the arrival cost carried by the Kalman recursion is exact, so
the MHE's last node must equal the Kalman filter (filterpy) to round-off for
*every* horizon, and the full-information estimator (horizon >= the run) is
the same thing with the prior as its arrival cost.  The nonlinear tests check
what the protocol promises: a warm start is the previous solution shifted, a
failed solve is never used and is counted with the fallback it took.
"""

import casadi as ca
import numpy as np
import pytest

from workbench.estimation import LinearGaussianSystem, StateSpaceModel, kalman_reference
from workbench.estimation.mhe import (
    GridStartedMHE,
    MHEOptions,
    MovingHorizonEstimator,
    SymbolicModel,
)
from workbench.observability.compiled import find_compiler
from workbench.params import ParameterError

DT = 0.1
K = 30
X0 = np.zeros(2)
P0 = np.diag([0.25, 0.25])


def _linear_h(system):
    x = ca.SX.sym("x", system.n)
    return ca.Function("h", [x], [ca.DM(system.H) @ x])


def _run_kalman(system, seed=1):
    rng = np.random.default_rng(seed)
    u = np.tile([0.3, -0.2], (K, 1))
    _, z = system.simulate(X0, u, DT, rng)
    mk, Pk = kalman_reference(system, X0, P0, u, z, DT)
    return u, z, mk, Pk


def _assert_kalman(mhe, u, z, mk, Pk):
    """Run ``mhe`` on the inputs and measurements; each estimate is the Kalman filter's."""
    for k in range(K):
        mhe.predict(u[k], DT)
        mhe.update(z[k])
        np.testing.assert_allclose(mhe.estimate().mean, mk[k], atol=1e-9)
        np.testing.assert_allclose(mhe.estimate().cov, Pk[k], atol=1e-9)


@pytest.fixture(scope="module")
def translating():
    """Random walk with known drift, correlated measurement: a translation model."""
    return LinearGaussianSystem(
        A=np.zeros((2, 2)),
        B=np.eye(2),
        H=[[1.0, 0.5], [0.0, 1.0]],
        R=np.diag([0.04, 0.09]),
        q=[0.02, 0.01],
    )


@pytest.mark.parametrize(
    "horizon,solver", [(1, "sqpmethod"), (4, "sqpmethod"), (4, "ipopt"), (K + 5, "sqpmethod")]
)
def test_mhe_equals_kalman_filter(translating, horizon, solver):
    """Every horizon: the EKF-carried arrival cost is the Kalman recursion on a linear model;
    horizon > K is the full-information estimator with the exact (prior) arrival cost."""
    u, z, mk, Pk = _run_kalman(translating)
    f = MovingHorizonEstimator(
        translating.model(),
        X0,
        P0,
        SymbolicModel(_linear_h(translating)),
        options=MHEOptions(horizon=horizon, solver=solver),
        gate_sigma=None,
    )
    for k in range(K):
        f.predict(u[k], DT)
        assert f.update(z[k]).accepted
        e = f.estimate()
        np.testing.assert_allclose(e.mean, mk[k], atol=1e-9)
        np.testing.assert_allclose(e.cov, Pk[k], atol=1e-9)
        assert f.window_length == min(k + 2, horizon)
    c = f.counters
    assert c.n_solves == K and c.fallbacks == {} and sum(c.solver_status.values()) == K
    # 95% interval of the Gaussian marginal
    sd = np.sqrt(np.diag(Pk[-1]))
    np.testing.assert_allclose(
        f.estimate().upper - f.estimate().lower, 2 * 1.959964 * sd, rtol=1e-6
    )


def test_mhe_with_a_casadi_transition_equals_kalman_filter():
    """A rotating, damped system (no translation): the MHE uses the CasADi transition
    ``x' = F(dt) x + G(dt) u`` and its Jacobian in the arrival update."""
    system = LinearGaussianSystem(
        A=[[-0.2, 1.0], [-1.0, -0.2]], B=np.eye(2), H=[[1.0, 0.0]], R=[[0.05]], q=[0.02, 0.02]
    )
    u, z, mk, Pk = _run_kalman(system, seed=3)
    x = ca.SX.sym("x", 2)
    q = ca.SX.sym("q", 6)
    f = ca.Function("f", [x, q], [ca.reshape(q[:4], 2, 2) @ x + q[4:]])

    def params(uk, dt):
        F, G = system.discretise(dt)
        return np.concatenate([F.ravel(order="F"), G @ np.atleast_1d(uk)])

    sym = SymbolicModel(_linear_h(system), transition=f, transition_parameters=params)
    mhe = MovingHorizonEstimator(
        system.model(), X0, P0, sym, options=MHEOptions(horizon=5), gate_sigma=None
    )
    _assert_kalman(mhe, u, z, mk, Pk)


def _cubic_model():
    """1-D random walk observed through z = x + 0.5 x^3 (nonlinear, monotone)."""

    def transition(x, u, dt):
        return x

    def measurement(x, u):
        return x + 0.5 * x**3

    model = StateSpaceModel(
        ("x",),
        (None,),
        transition,
        measurement,
        [[0.01]],
        [1e-4],
        translation=lambda u, dt: np.zeros(1),
    )
    xs = ca.SX.sym("x")
    return model, SymbolicModel(ca.Function("h", [xs], [xs + 0.5 * xs**3]))


def test_warm_start_is_the_previous_solution_shifted():
    """After a solve and a predict, the window's guess is the solution, the oldest node
    dropped once the window is full, plus the new node carried by the translation."""
    x = ca.SX.sym("x", 2)
    sym = SymbolicModel(ca.Function("h", [x], [ca.vertcat(ca.sin(x[0]) + x[1], x[0] * x[1])]))
    model = StateSpaceModel(
        ("a", "b"),
        (2 * np.pi, None),
        lambda x, u, dt: x + np.array(u) * dt,
        lambda x, u: np.column_stack([np.sin(x[:, 0]) + x[:, 1], x[:, 0] * x[:, 1]]),
        np.diag([1e-2, 1e-2]),
        [1e-3, 1e-3],
        translation=lambda u, dt: np.asarray(u, float) * dt,
    )
    mhe = MovingHorizonEstimator(
        model, [0.3, 0.5], np.diag([0.2, 0.2]), sym, options=MHEOptions(horizon=4), gate_sigma=None
    )
    rng = np.random.default_rng(0)
    truth = np.array([0.4, 0.6])
    u = np.array([1.0, -0.2])
    iters = []
    for _ in range(8):
        mhe.predict(u, DT)
        truth = truth + u * DT
        before = mhe.trajectory()
        n0 = mhe.counters.n_iterations
        mhe.update(model.measurement(truth[None], None)[0] + 0.1 * rng.standard_normal(2))
        iters.append(mhe.counters.n_iterations - n0)
        after = mhe.trajectory()
        mhe.predict(u, DT)
        truth = truth + u * DT
        guess = mhe.trajectory()
        expect = np.vstack([after, after[-1] + u * DT])[-4:]
        np.testing.assert_allclose(guess, expect, atol=1e-14)
        mhe.update(model.measurement(truth[None], None)[0] + 0.1 * rng.standard_normal(2))
        assert before.shape[0] <= 4
    assert mhe.counters.fallbacks == {} and mhe.counters.n_solver_success == mhe.counters.n_solves
    # warm-started solves of a slowly sliding window converge in a few iterations
    assert max(iters[2:]) <= 6, iters


def test_failed_solve_is_not_used_and_counted_with_its_fallback():
    """One iteration allowed and a first guess far off: the solve fails, the estimate stays
    the prediction ("prediction" fallback); after max_consecutive_failures the window is
    re-initialised from the arrival mean ("restart")."""
    model, sym = _cubic_model()
    opts = MHEOptions(horizon=5, max_iter=1, max_consecutive_failures=3)
    mhe = MovingHorizonEstimator(model, [-1.5], [[4.0]], sym, options=opts, gate_sigma=None)
    z = np.array([1.0 + 0.5])  # x = 1 exactly
    for k in range(3):
        mhe.predict(0.0, DT)
        before = mhe.estimate().mean.copy()
        mhe.update(z)
        if k < 2:
            np.testing.assert_array_equal(
                mhe.estimate().mean, before
            )  # the failed iterate is not used
    c = mhe.counters
    assert c.n_solves == 3 and c.n_solver_success == 0
    assert sum(v for s, v in c.solver_status.items() if s != "Solve_Succeeded") == 3
    assert c.fallbacks == {"prediction": 2, "restart": 1}
    assert mhe.last_decrement > opts.decrement_tol
    # the same data with a normal iteration cap: converged and certified
    good = MovingHorizonEstimator(
        model, [-1.5], [[4.0]], sym, options=MHEOptions(horizon=5), gate_sigma=None
    )
    for _ in range(3):
        good.predict(0.0, DT)
        good.update(z)
    assert good.counters.fallbacks == {} and abs(good.estimate().mean[0] - 1.0) < 0.05


def test_nan_measurement_model_is_a_counted_failure():
    """A measurement function that is NaN at the guess (like a sensor on a vortex core)
    makes the solve fail; the estimator keeps running on its prediction."""
    xs = ca.SX.sym("x")
    sym = SymbolicModel(ca.Function("h", [xs], [ca.sqrt(xs)]))
    model = StateSpaceModel(
        ("x",),
        (None,),
        lambda x, u, dt: x,
        lambda x, u: np.sqrt(x),
        [[0.01]],
        [1e-4],
        translation=lambda u, dt: np.zeros(1),
    )
    mhe = MovingHorizonEstimator(model, [-1.0], [[0.01]], sym, gate_sigma=None)
    mhe.predict(0.0, DT)
    mhe.update(np.array([1.0]))
    assert mhe.counters.n_solver_success == 0 and mhe.counters.fallbacks == {"prediction": 1}
    assert np.isfinite(mhe.estimate().mean).all()


def test_box_bounds_hold_and_channels_can_be_missing():
    """The prior box bounds the states; a NaN channel is left out of the window."""
    model, sym = _cubic_model()
    mhe = MovingHorizonEstimator(
        model, [0.0], [[1.0]], sym, lower=[-0.5], upper=[0.8], gate_sigma=None
    )
    for _ in range(4):
        mhe.predict(0.0, DT)
        mhe.update(np.array([1.5]))  # x = 1 is outside the box: the estimate sits on it
    assert mhe.estimate().mean[0] == pytest.approx(0.8, abs=1e-9)
    mhe.predict(0.0, DT)
    assert not mhe.update(np.array([np.nan])).accepted
    assert mhe.counters.n_skipped_nonfinite == 1


def test_grid_started_mhe_hands_over_when_the_initialiser_is_concentrated(translating):
    """The initialiser runs until its sd is below handover_sd; the MHE then starts from
    its mode and covariance (here the initialiser is a Kalman-exact MHE itself)."""
    u, z, mk, Pk = _run_kalman(translating)
    model, h = translating.model(), _linear_h(translating)
    init = MovingHorizonEstimator(model, X0, np.diag([4.0, 4.0]), SymbolicModel(h), gate_sigma=None)
    made = []

    def make(x0, P0):
        made.append((x0.copy(), P0.copy()))
        return MovingHorizonEstimator(model, x0, P0, SymbolicModel(h), gate_sigma=None)

    f = GridStartedMHE(init, make, handover_sd=[0.2, 0.2])
    for k in range(K):
        f.predict(u[k], DT)
        f.update(z[k])
    assert f.handover_step is not None and len(made) == 1
    assert np.all(np.sqrt(np.diag(made[0][1])) <= 0.2)
    assert f.counters.n_update == K and f.counters.n_predict == K


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(P0=[[1.0, 2.0], [2.0, 1.0]]), "P0"),
        (dict(x0=[0.0, np.nan]), "x0"),
        (dict(lower=[0.0, 0.0], upper=[0.0, 1.0]), "lower"),
    ],
)
def test_bad_inputs_name_the_argument(translating, kwargs, match):
    args = dict(x0=X0, P0=P0)
    args.update(kwargs)
    x0, P0_ = args.pop("x0"), args.pop("P0")
    with pytest.raises(ParameterError, match=match):
        MovingHorizonEstimator(
            translating.model(), x0, P0_, SymbolicModel(_linear_h(translating)), **args
        )


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(horizon=0), "horizon"),
        (dict(solver="newton"), "solver"),
        (dict(decrement_tol=0.0), "decrement_tol"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        MHEOptions(**kwargs)


def test_factory_builds_both_registered_variants(translating):
    """``make_estimator("mhe-cold", ...)`` from a Gaussian prior is the Kalman filter;
    ``make_estimator("mhe", ...)`` runs the grid until it is concentrated, then the MHE."""
    from workbench.estimation import ESTIMATORS, GaussianPrior, make_estimator

    assert "mhe" in ESTIMATORS and "mhe-cold" in ESTIMATORS
    u, z, mk, Pk = _run_kalman(translating)
    sym = SymbolicModel(_linear_h(translating))
    prior = GaussianPrior(X0, P0)
    cold = make_estimator("mhe-cold", translating.model(), prior, symbolic=sym, horizon=4)
    started = make_estimator(
        "mhe",
        translating.model(),
        prior,
        symbolic=sym,
        horizon=4,
        grid_size=(61, 61),
        grid_bounds=([-3.0, -3.0], [3.0, 3.0]),
        handover_sd=[0.3, 0.3],
    )
    for k in range(K):
        for f in (cold, started):
            f.predict(u[k], DT)
            f.update(z[k])
        np.testing.assert_allclose(cold.estimate().mean, mk[k], atol=1e-9)
    assert isinstance(started, GridStartedMHE) and started.handover_step is not None
    # after the hand-over the MHE carries the grid's (discretised) posterior: within 0.1 sd
    sd = np.sqrt(np.diag(Pk[-1]))
    assert np.all(np.abs(started.estimate().mean - mk[-1]) < 0.1 * sd)
    # without symbolic=: the model's own callables are traced (its measurement x @ H.T)
    traced = make_estimator("mhe-cold", translating.model(), prior, horizon=4)
    assert traced.symbolic.traced == ("measurement",)


def test_model_without_casadi_parts_equals_kalman_filter():
    """Any StateSpaceModel: the measurement traced from its callable, the transition from its
    ``affine_transition`` (exact, no translation here) -- the Kalman filter to round-off."""
    system = LinearGaussianSystem(
        A=[[-0.2, 1.0], [-1.0, -0.2]], B=np.eye(2), H=[[1.0, 0.5]], R=[[0.05]], q=[0.02, 0.02]
    )
    u, z, mk, Pk = _run_kalman(system, seed=4)
    sym = SymbolicModel.of_model(system.model())
    assert sym.traced == ("measurement",) and sym.n_transition_parameters == 6
    mhe = MovingHorizonEstimator(
        system.model(), X0, P0, options=MHEOptions(horizon=5), gate_sigma=None
    )
    _assert_kalman(mhe, u, z, mk, Pk)


def test_traced_transition_is_checked_and_untraceable_callables_are_refused():
    """A transition traced with ``u = None`` equals the written one on the cubic model (its
    window solve agrees with the explicit SymbolicModel's); one that depends on ``u`` is
    refused at the first step that shows it; one CasADi cannot trace is refused up front."""
    model, sym = _cubic_model()
    plain = StateSpaceModel(("x",), (None,), model.transition, model.measurement, [[0.01]], [1e-4])
    traced = MovingHorizonEstimator(plain, [0.2], [[0.5]], gate_sigma=None)
    assert traced.symbolic.traced == ("measurement", "transition")
    given = MovingHorizonEstimator(model, [0.2], [[0.5]], sym, gate_sigma=None)
    for zk in (0.9, 1.1, 0.7, 1.0):
        for f in (traced, given):
            f.predict(None, DT)
            f.update(np.array([zk]))
        np.testing.assert_allclose(traced.estimate().mean, given.estimate().mean, atol=1e-8)
        np.testing.assert_allclose(traced.estimate().cov, given.estimate().cov, rtol=1e-6)

    def drifting(x, u, dt):
        return x + (0.0 if u is None else u) * dt

    mhe = MovingHorizonEstimator(
        StateSpaceModel(("x",), (None,), drifting, model.measurement, [[0.01]], [1e-4]),
        [0.0],
        [[1.0]],
    )
    mhe.predict(0.0, DT)  # u = 0 reads like u = None
    with pytest.raises(ParameterError, match=r"transition at this input differs .* depends on u"):
        mhe.predict(2.0, DT)

    def opaque(x, u):
        return np.array([[float(x[0, 0])]])

    with pytest.raises(ParameterError, match="measurement cannot be traced"):
        MovingHorizonEstimator(
            StateSpaceModel(("x",), (None,), drifting, opaque, [[0.01]], [1e-4]), [0.0], [[1.0]]
        )


# --------------------------------------------------------------------------- the vortex street
def _street():
    """The benchmark's vortex-street model (§5.5.1): the foil's H with its alpha parameter."""
    from workbench.estimation.vortex_street import (
        FoilInput,
        FoilPlantAdapter,
        vortex_street_model,
    )
    from workbench.flow import FoilInStreet
    from workbench.models.foil import FoilDynamicsParams

    plant = FoilPlantAdapter(FoilDynamicsParams(m=0.5, b=1.5, alpha_max=np.radians(15.0)))
    model = vortex_street_model(
        FoilInStreet(), plant.cross_stream_step, R_p=49.0, diffusion=(1e-4, 1e-6, 1e-9)
    )
    return model, FoilInput


def _street_data(model, FoilInput, K_run, seed=5):
    rng = np.random.default_rng(seed)
    truth = np.array([0.6, -0.09, 0.065])
    us, zs, xs = [], [], []
    for k in range(K_run):
        u = FoilInput(alpha=0.12 * np.sin(0.4 * k), ydot_v=0.01 * np.cos(0.3 * k))
        truth = truth + model.translation(u, 0.05)
        us.append(u)
        xs.append(truth.copy())
        zs.append(model.measurement(truth[None], u)[0] + 7.0 * rng.standard_normal(3))
    return us, zs, np.array(xs)


STREET_P0 = np.diag([0.4**2, 0.02**2, 0.01**2])


def test_full_information_mhe_on_the_vortex_street_is_the_map_of_the_trajectory():
    """Horizon longer than the run: the MHE's last window is the full-information problem.
    Reference written here: the same negative log-posterior (prior, wrapped process and
    measurement residuals, whitened) minimised by scipy's least_squares from the truth.
    The MHE's trajectory is its minimiser to its certificate (sqrt(decrement_tol) = 0.01
    sd), and its covariance the last block of (J^T J)^-1 there."""
    from scipy.optimize import least_squares

    model, FoilInput = _street()
    K_run, dt = 12, 0.05
    us, zs, xs = _street_data(model, FoilInput, K_run)
    x0 = np.array([0.75, -0.08, 0.06])  # prior mean, off the truth [0.6, -0.09, 0.065]
    mhe = MovingHorizonEstimator(
        model, x0, STREET_P0, options=MHEOptions(horizon=K_run + 5), gate_sigma=None
    )
    for u, z in zip(us, zs):
        mhe.predict(u, dt)
        mhe.update(z)
    assert mhe.counters.fallbacks == {} and mhe.counters.n_solver_success == K_run
    traj = mhe.trajectory()  # nodes 0 .. K_run, phi unwrapped along the window

    LP = np.linalg.inv(np.linalg.cholesky(STREET_P0))
    LQ = np.linalg.inv(np.linalg.cholesky(model.process_cov(dt)))
    LR = np.linalg.inv(np.linalg.cholesky(model.R))

    def wrap(d):  # rho(d) on phi (period 2 pi): 2 sin(d / 2)
        return np.array([2.0 * np.sin(0.5 * d[0]), d[1], d[2]])

    def residuals(v):
        X = v.reshape(K_run + 1, 3)
        r = [LP @ wrap(X[0] - x0)]
        for k, u in enumerate(us):
            r.append(LQ @ wrap(X[k + 1] - X[k] - model.translation(u, dt)))
            r.append(LR @ (zs[k] - model.measurement(X[k + 1][None], u)[0]))
        return np.concatenate(r)

    start = np.vstack([xs[0] - model.translation(us[0], dt), xs])  # the truth
    ref = least_squares(residuals, start.ravel(), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    X_ref = ref.x.reshape(K_run + 1, 3)
    sd = np.sqrt(np.diag(STREET_P0))
    assert np.all(np.abs(traj - X_ref) < 0.02 * sd), np.abs(traj - X_ref) / sd
    # covariance: the last node's block of (J^T J)^-1 (the reference's J, at its minimiser)
    cov_ref = np.linalg.inv(ref.jac.T @ ref.jac)[-3:, -3:]
    np.testing.assert_allclose(mhe.estimate().cov, cov_ref, rtol=2e-2)


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_compiled_window_equals_the_virtual_machine():
    """``evaluation="compiled"`` runs the same operations in the same order as CasADi's
    virtual machine: the same estimates, statuses and iteration counts on the vortex street
    (a sliding 6-node window, so arrival-cost carries and bounds are exercised)."""
    model, FoilInput = _street()
    us, zs, _ = _street_data(model, FoilInput, 15, seed=8)
    runs = {}
    for evaluation in ("compiled", "virtual-machine"):
        mhe = MovingHorizonEstimator(
            model,
            [0.75, -0.08, 0.06],
            STREET_P0,
            lower=[-np.pi, -0.25, 0.02],
            upper=[np.pi, 0.15, 0.10],
            options=MHEOptions(horizon=6, evaluation=evaluation),
            gate_sigma=None,
        )
        est = []
        for u, z in zip(us, zs):
            mhe.predict(u, 0.05)
            mhe.update(z)
            e = mhe.estimate()
            est.append(np.concatenate([e.mean, e.cov.ravel()]))
        assert mhe.evaluation == evaluation
        expected = "C (" if evaluation == "compiled" else "CasADi virtual machine ("
        assert mhe.evaluation_message.startswith(expected), mhe.evaluation_message
        runs[evaluation] = (np.array(est), mhe.counters)
    (a, ca_), (b, cb) = runs["compiled"], runs["virtual-machine"]
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert ca_.solver_status == cb.solver_status and ca_.n_iterations == cb.n_iterations
    assert ca_.n_solves == 15 and ca_.fallbacks == cb.fallbacks
