"""Observability-optimal path NLP: certificates, derivatives, infeasibility, bad input."""

import math

import casadi as ca
import numpy as np
import pytest

from workbench.models.foil import TRACKABLE_DAMPING, FoilDynamicsParams
from workbench.observability import observability_indices
from workbench.observability.foil_setup import FoilObservabilitySetup
from workbench.optimize.fourier_path import sinusoid_coefficients
from workbench.optimize.observability_path import (
    PathObservabilityModel,
    best_admissible_sinusoid,
    optimize_path,
)
from workbench.optimize.path_constraints import PathGeometry
from workbench.params import ParameterError

SETUP = FoilObservabilitySetup()
DYN = FoilDynamicsParams(b=TRACKABLE_DAMPING)  # errata E5.4-3
LIMITS = dict(
    wall_half_width=0.125,
    wall_margin=0.01,
    min_sensor_vortex_distance=0.02,
    min_vortex_body_clearance=0.005,
    min_vortex_trailing_edge_distance=0.02,
    alpha_max=DYN.alpha_max,
)


@pytest.fixture(scope="module")
def model():
    geo = PathGeometry.from_model(SETUP.model(), **LIMITS)
    return PathObservabilityModel(SETUP, DYN, geo, n_harmonics=2, constraint_rate=20.0)


@pytest.fixture(scope="module")
def search(model):
    return best_admissible_sinusoid(
        model, np.linspace(0.0, 0.11, 6), np.linspace(-math.pi, math.pi, 8, endpoint=False)
    )


def test_nlp_derivatives_match_finite_differences(model):
    """The NLP's exact Jacobians (through the loop's commands and the RK4 variational
    equations in the graph) of every gramian entry and every constraint vs central
    differences of the same Functions."""
    c = sinusoid_coefficients(0.05, 1.5, offset=-0.5 * model.geometry.h, n_harmonics=2)
    cs = ca.SX.sym("c", c.size)
    W = ca.vec(model.gramian_fn(cs))
    g = model.constraint_fn(cs)
    jac = ca.Function("nlp_jacobians", [cs], [ca.jacobian(W, cs), ca.jacobian(g, cs)])
    JW, Jg = (np.asarray(a) for a in jac(c))
    d = 1e-6
    fdW = np.column_stack(
        [
            (model.gramian(c + d * e) - model.gramian(c - d * e)).ravel(order="F") / (2 * d)
            for e in np.eye(c.size)
        ]
    )
    fdg = np.column_stack(
        [
            (model.constraints(c + d * e) - model.constraints(c - d * e)) / (2 * d)
            for e in np.eye(c.size)
        ]
    )
    assert np.max(np.abs(JW - fdW)) < 1e-6 * np.max(np.abs(JW))
    assert np.max(np.abs(Jg - fdg)) < 1e-6 * np.max(np.abs(Jg))
    # the function the NLP calls (compiled C with its generated Jacobian where a compiler
    # exists) is the same map with the same exact Jacobian
    cm = ca.MX.sym("c", c.size)
    J_nlp = ca.Function("J_nlp", [cm], [ca.jacobian(ca.vec(model.nlp_gramian_fn(cm)), cm)])
    assert np.allclose(np.asarray(J_nlp(c)), JW, rtol=1e-13, atol=1e-14 * np.max(np.abs(JW)))
    assert np.allclose(
        np.asarray(model.nlp_gramian_fn(c)), np.asarray(model.gramian_fn(c)), rtol=1e-14, atol=0
    )
    # λ_min's gradient vᵀ (∂W/∂c) v vs central differences of λ_min itself
    lam = lambda q: np.linalg.eigvalsh(model.gramian(q))[0]  # noqa: E731
    v = np.linalg.eigh(model.gramian(c))[1][:, 0]
    grad = np.array([v @ JW[:, k].reshape(3, 3, order="F") @ v for k in range(c.size)])
    fd = np.array([(lam(c + d * e) - lam(c - d * e)) / (2 * d) for e in np.eye(c.size)])
    assert np.allclose(grad, fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))


def test_nlp_gramian_matches_cvodes_along_the_loop(model):
    """The objective's in-graph loop (RK4, 4 steps per hold) vs CVODES along the loop that
    workbench.models.foil.simulate_closed_loop simulates without the graph."""
    from workbench.observability.foil_setup import long_term_gramian
    from workbench.optimize.fourier_path import FourierReference

    for A0, phi0 in ((0.05, 1.5), (0.072, math.pi / 2)):
        c = sinusoid_coefficients(A0, phi0, offset=-0.5 * model.geometry.h, n_harmonics=2)
        r = long_term_gramian(SETUP, DYN, FourierReference(model.path, c))
        assert r["success"] and r["closed_loop"].saturated_fraction == 0.0
        W = model.gramian(c)
        # measured 2.0e-7 and 1.6e-8: RK4 with 4 steps per 0.05 s hold vs CVODES at 1e-10
        assert np.linalg.norm(W - r["W"]) / np.linalg.norm(r["W"]) < 1e-6
        # the loop's constraint trajectory: the α limit sees the commands the loop applies
        g = model.constraints(c)
        fams = np.array(model.constraint_families)
        alpha_slack = g[fams == "alpha_upper"] * DYN.alpha_max
        assert np.max(r["closed_loop"].alpha_command[: model.n_holds]) == pytest.approx(
            DYN.alpha_max - np.min(alpha_slack), abs=1e-12
        )


def test_optimum_beats_best_admissible_sinusoid_with_certificates(model, search):
    assert search.best is not None and np.isfinite(search.nu_best)
    res = optimize_path(model, search.coefficients_best, n_starts=1, rng=np.random.default_rng(0))
    assert res.success and res.ipopt_status == "Solve_Succeeded"
    assert res.constraint_violation < 1e-7
    assert res.nu < search.nu_best
    # ν reported equals 1/λ_min recomputed from the gramian
    assert res.nu == pytest.approx(
        observability_indices(model.gramian(res.coefficients)).nu, rel=1e-12
    )
    assert res.iterations > 0 and res.solve_time > 0
    assert res.n_starts_converged == 1
    assert set(res.active_constraints) <= set(model.constraint_families)


def test_later_starts_warm_start_the_multipliers(model, search):
    """Starts after the first converged one begin at their own coefficients with its
    multipliers; both drivers converge to feasible KKT points that beat the sinusoid."""
    runs = {
        warm: optimize_path(
            model,
            search.coefficients_best,
            n_starts=2,
            rng=np.random.default_rng(3),
            warm_start_multipliers=warm,
        )
        for warm in (True, False)
    }
    for warm, res in runs.items():
        assert [s.warm_start for s in res.solves] == [False, warm]
        assert res.n_starts_converged == 2 and res.constraint_violation < 1e-7
        assert res.nu < search.nu_best
        assert all(s.to_dict()["warm_start"] == s.warm_start for s in res.solves)
    # the first run does not depend on the option; the later one starts from the same point
    assert runs[True].solves[0].nu == runs[False].solves[0].nu
    assert "multipliers warm-started" in runs[True].solves[1].message
    with pytest.raises(ParameterError, match="warm_start_multipliers must be True or False"):
        optimize_path(
            model,
            search.coefficients_best,
            rng=np.random.default_rng(0),
            warm_start_multipliers="yes",
        )


def test_infeasible_constraints_are_reported_not_used():
    """A 2 cm wide corridor at the street centre with 25 cm sensor-vortex clearance:
    no path exists; IPOPT must say so and the result must be marked failed."""
    limits = dict(LIMITS, wall_half_width=0.02, wall_margin=0.01, min_sensor_vortex_distance=0.25)
    geo = PathGeometry.from_model(SETUP.model(), **limits)
    m = PathObservabilityModel(SETUP, DYN, geo, n_harmonics=1, constraint_rate=20.0)
    s = best_admissible_sinusoid(m, [0.0, 0.005], [0.0, math.pi])
    assert s.best is None and s.nu_best == math.inf and np.all(s.violation > 0)
    c0 = sinusoid_coefficients(0.0, 0.0, offset=-0.5 * geo.h, n_harmonics=1)
    res = optimize_path(
        m, c0, n_starts=1, rng=np.random.default_rng(0), ipopt_options={"max_iter": 100}
    )
    assert not res.success
    assert res.ipopt_status == "Infeasible_Problem_Detected"
    assert res.constraint_violation > 1e-3
    assert "must not be used" in res.message


def test_bad_input(model):
    c = np.zeros(model.path.n_coefficients)
    with pytest.raises(ParameterError, match="rng must be a numpy.random.Generator"):
        optimize_path(model, c, rng=1)
    with pytest.raises(ParameterError, match=r"n_starts must be an integer >= 1 \(got 0\)"):
        optimize_path(model, c, n_starts=0, rng=np.random.default_rng(0))
    with pytest.raises(ParameterError, match=r"objective must be one of"):
        optimize_path(model, c - 0.08, rng=np.random.default_rng(0), objective="trace")
    with pytest.raises(ParameterError, match=r"min_sensor_vortex_distance must be >= 0"):
        PathGeometry.from_model(SETUP.model(), **dict(LIMITS, min_sensor_vortex_distance=-1.0))


@pytest.mark.slow
@pytest.mark.parametrize(
    "objective,hessian", [("log_det", "limited-memory"), ("lambda_min", "exact")]
)
def test_other_objective_and_exact_hessian_converge(model, search, objective, hessian):
    """log det (D-optimal surrogate) and the exact-Hessian epigraph also converge to
    feasible KKT points that improve on the start (the NLP is non-convex: with the exact
    Hessian IPOPT may stop at another local optimum, hence multi-start).

    At b = 1.5 kg/s the exact-Hessian solve from the warm start itself ends in
    restoration failure ('Infeasible_Problem_Detected' after 258 iterations) while the
    two perturbed starts converge: the failed start is reported and never used."""
    res = optimize_path(
        model,
        search.coefficients_best,
        n_starts=3,
        rng=np.random.default_rng(0),
        objective=objective,
        ipopt_options={"hessian_approximation": hessian},
    )
    assert res.success and res.constraint_violation < 1e-7
    assert res.nu < search.nu_best
    converged = [s.nu for s in res.solves if s.ipopt_status == "Solve_Succeeded"]
    assert converged and res.nu == pytest.approx(min(converged), rel=1e-12)
