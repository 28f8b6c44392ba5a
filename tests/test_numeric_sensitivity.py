"""The variational-equation helper and the FlowMap built on it (workbench.numeric)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from workbench.numeric import FlowMap, IntegratorOptions, cvodes_options, with_sensitivities
from workbench.params import ParameterError

TIGHT = cvodes_options(reltol=1e-12)


def _linear_system():
    """x' = A(p) x with A = [[p0, 1], [-p1, -p0 p1]]: S = expm(A t), log det = tr(A) t."""
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)
    A = ca.vertcat(ca.horzcat(p[0], 1), ca.horzcat(-p[1], -p[0] * p[1]))
    return x, p, A @ x


def _A(p):
    return np.array([[p[0], 1.0], [-p[1], -p[0] * p[1]]])


def test_state_transition_matrix_and_liouville_of_a_linear_system():
    x, p, rhs = _linear_system()
    sens = with_sensitivities(rhs, x, p, log_det=True)
    pv, t = np.array([0.3, 2.0]), 1.7
    zf = sens.integrator("lin", t, TIGHT)(x0=sens.initial([1.0, -0.5]), p=pv)["xf"]
    xf, S, P = sens.split(zf)
    np.testing.assert_allclose(S, expm(_A(pv) * t), atol=1e-10)
    np.testing.assert_allclose(xf, expm(_A(pv) * t) @ [1.0, -0.5], atol=1e-10)
    assert P.shape == (2, 0)
    assert float(sens.integrals(zf)[0]) == pytest.approx(np.trace(_A(pv)) * t, abs=1e-10)


def test_parameter_sensitivities_match_an_independent_scipy_integration():
    """Van der Pol x'' = mu (1 - x^2) x' - x: dx/dmu from the helper against central
    differences of scipy's DOP853 solution (independent integrator)."""
    x = ca.SX.sym("state", 2)
    mu = ca.SX.sym("mu")
    rhs = ca.vertcat(x[1], mu * (1 - x[0] ** 2) * x[1] - x[0])
    sens = with_sensitivities(rhs, x, mu, wrt_p="all")
    x0, m, t = np.array([2.0, 0.0]), 1.3, 3.0
    xf, S, P = sens.split(sens.integrator("vdp", t, TIGHT)(x0=sens.initial(x0), p=m)["xf"])

    def scipy_end(mu_, x0_):
        def f(_, y):
            return [y[1], mu_ * (1 - y[0] ** 2) * y[1] - y[0]]

        return solve_ivp(f, (0, t), x0_, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]

    h = 1e-5
    dmu = (scipy_end(m + h, x0) - scipy_end(m - h, x0)) / (2 * h)
    dx0 = np.column_stack(
        [(scipy_end(m, x0 + h * e) - scipy_end(m, x0 - h * e)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(xf, scipy_end(m, x0), atol=1e-9)
    np.testing.assert_allclose(P[:, 0], dmu, atol=1e-6)
    np.testing.assert_allclose(S, dx0, atol=1e-6)


def test_seed_directions_and_parameter_subset_in_the_given_order():
    x, p, rhs = _linear_system()
    sens = with_sensitivities(rhs, x, p, n_directions=1, wrt_p=[1, 0])
    assert sens.n_z == 2 * (1 + 1 + 2)
    pv, t, x0 = np.array([0.3, 2.0]), 1.1, np.array([0.4, 0.9])
    seed = np.array([[0.6], [0.8]])
    xf, S, P = sens.split(sens.integrator("lin1", t, TIGHT)(x0=sens.initial(x0, seed), p=pv)["xf"])
    np.testing.assert_allclose(S, expm(_A(pv) * t) @ seed, atol=1e-10)
    full = with_sensitivities(rhs, x, p, wrt_p="all")
    _, _, Pf = full.split(full.integrator("linf", t, TIGHT)(x0=full.initial(x0), p=pv)["xf"])
    np.testing.assert_allclose(P, Pf[:, [1, 0]], atol=1e-12)
    with pytest.raises(ParameterError, match="S0"):
        sens.initial(x0)


def test_held_inputs_chained_over_intervals():
    """Observability use: a time-varying input held on two intervals; the end state z of
    interval 1 starts interval 2 and carries S; equals expm products (exact)."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    rhs = ca.vertcat(x[1], -x[0] - u * x[1])  # linear in x for held u
    sens = with_sensitivities(rhs, x, u)
    step = sens.integrator("hold", 0.5, TIGHT)
    z = sens.initial([1.0, 0.0])
    for uk in (0.2, 0.7):
        z = np.asarray(step(x0=z, p=uk)["xf"]).ravel()
    _, S, _ = sens.split(z)

    def A(uk):
        return np.array([[0.0, 1.0], [-1.0, -uk]])

    np.testing.assert_allclose(S, expm(A(0.7) * 0.5) @ expm(A(0.2) * 0.5), atol=1e-10)


def test_output_grid_split_gives_one_matrix_per_time():
    x, p, rhs = _linear_system()
    sens = with_sensitivities(rhs, x, p)
    grid = [0.5, 1.0, 1.5]
    Z = np.asarray(
        sens.integrator("grid", grid, TIGHT)(x0=sens.initial([1.0, 0.0]), p=[0.1, 1.0])["xf"]
    )
    X, S, _ = sens.split(Z)
    assert X.shape == (2, 3) and S.shape == (3, 2, 2)
    for k, t in enumerate(grid):
        np.testing.assert_allclose(S[k], expm(_A([0.1, 1.0]) * t), atol=1e-10)


@pytest.mark.parametrize("form", ["sx_function", "mx_function", "mx_expression", "no_params"])
def test_any_io_names_and_symbol_types_give_the_same_flow(form):
    """Named-I/O independence: positional Functions with unusual names, MX graphs and
    parameter-free fields all give the flow of the harmonic oscillator."""
    if form == "sx_function":
        s, q = ca.SX.sym("s", 2), ca.SX.sym("omega")
        fm = FlowMap(
            ca.Function(
                "osc", [s, q], [ca.vertcat(s[1], -(q**2) * s[0])], ["state", "omega"], ["rate"]
            )
        )
        p = [1.0]
    elif form == "mx_function":
        s, q = ca.MX.sym("s", 2), ca.MX.sym("w")
        fm = FlowMap(ca.Function("osc", [s, q], [ca.vertcat(s[1], -(q**2) * s[0])]))
        p = [1.0]
    elif form == "mx_expression":
        s, q = ca.MX.sym("s", 2), ca.MX.sym("w")
        fm = FlowMap(ca.vertcat(s[1], -(q**2) * s[0]), x=s, p=q)
        p = [1.0]
    else:
        s = ca.SX.sym("s", 2)
        fm = FlowMap(ca.Function("osc", [s], [ca.vertcat(s[1], -s[0])]))
        p = []
    assert (fm.n, fm.n_p) == (2, len(p))
    out = fm.flow_sens_p(x0=[1.0, 0.0], p=p, tau=1.0)
    np.testing.assert_allclose(
        np.asarray(out["xf"]).ravel(), [math.cos(1), -math.sin(1)], atol=1e-10
    )
    R = np.array([[math.cos(1), math.sin(1)], [-math.sin(1), math.cos(1)]])
    np.testing.assert_allclose(np.asarray(out["dxf_dx0"]), R, atol=1e-10)
    assert float(out["log_det"]) == pytest.approx(0.0, abs=1e-12)
    traj = fm.trajectory([1.0, 0.0], p, math.pi, 4)
    np.testing.assert_allclose(traj[-1], [-1.0, 0.0], atol=1e-10)


def test_flow_sensitivities_to_duration_and_parameters():
    """FlowMap's dxf_dtau = f(xf) and dxf_dp against central differences."""
    x, p, rhs = _linear_system()
    fm = FlowMap(rhs, x=x, p=p)
    x0, pv, tau = np.array([0.7, -0.2]), np.array([0.3, 2.0]), 1.3
    out = fm.flow_sens_p(x0=x0, p=pv, tau=tau)
    xf = np.asarray(out["xf"]).ravel()
    np.testing.assert_allclose(np.asarray(out["dxf_dtau"]).ravel(), _A(pv) @ xf, atol=1e-10)
    h = 1e-6
    fd = np.column_stack(
        [
            (expm(_A(pv + h * e) * tau) - expm(_A(pv - h * e) * tau)) @ x0 / (2 * h)
            for e in np.eye(2)
        ]
    )
    np.testing.assert_allclose(np.asarray(out["dxf_dp"]), fd, atol=1e-7)
    loose = fm.with_options(IntegratorOptions(reltol=1e-8, abstol=1e-8))
    assert loose is fm.with_options(IntegratorOptions(reltol=1e-8, abstol=1e-8))
    assert loose.options.reltol == 1e-8 and loose.n == 2


def test_malformed_right_hand_sides_are_parameter_errors():
    x = ca.SX.sym("x", 2)
    y = ca.SX.sym("y")
    with pytest.raises(ParameterError, match="must take \\(x\\) or \\(x, p\\)"):
        FlowMap(ca.Function("f", [x, y, ca.SX.sym("z")], [x]))
    with pytest.raises(ParameterError, match="state's shape \\(2, 1\\)"):
        FlowMap(ca.Function("f", [x], [x[0]]))
    with pytest.raises(ParameterError, match="column vector"):
        X = ca.SX.sym("X", 2, 2)
        FlowMap(ca.Function("f", [X], [X[:, 0]]))
    with pytest.raises(ParameterError, match="other than x and p"):
        FlowMap(ca.vertcat(x[1], y), x=x)
    with pytest.raises(ParameterError, match="needs its state symbol"):
        FlowMap(ca.vertcat(x[1], x[0]))
    with pytest.raises(ParameterError, match="must be a casadi.Function or an SX/MX"):
        FlowMap(lambda x: x)
    with pytest.raises(ParameterError, match="parameter index 3 out of range"):
        with_sensitivities(ca.vertcat(x[1], y * x[0]), x, y, wrt_p=[3])
    with pytest.raises(ParameterError, match="n_directions"):
        with_sensitivities(ca.vertcat(x[1], y * x[0]), x, y, n_directions=3)
    with pytest.raises(ParameterError, match="multistep must be one of"):
        cvodes_options(multistep="rk4")


def test_numeric_inputs_of_wrong_shape_are_parameter_errors():
    x, p, rhs = _linear_system()
    fm = FlowMap(rhs, x=x, p=p)
    with pytest.raises(ParameterError, match="x0 must have 2 entries"):
        fm.trajectory([1.0, 2.0, 3.0], [0.1, 0.2], 1.0, 4)
    with pytest.raises(ParameterError, match="p must have 2 entries"):
        fm.trajectory([1.0, 2.0], [0.1], 1.0, 4)
    with pytest.raises(ParameterError, match="x0 must be finite"):
        fm.state([np.nan, 1.0])


def test_old_import_path_is_the_same_class():
    from workbench.periodic import flow as old

    assert old.FlowMap is FlowMap and old.IntegratorOptions is IntegratorOptions
