"""Periodic orbits of textbook systems nobody here wrote, against scipy references written here.

* Van der Pol ``x'' = mu (1 - x^2) x' - x``: a planar relaxation oscillator with a moderate
  (mu = 1: 8.6e-4) and a tiny (mu = 5: 7.5e-38) nontrivial multiplier; reference period
  and ``oint div f dt`` from scipy's DOP853 with event location;
* a 3-D "Möbius" oscillator whose normal plane turns half a revolution per period:
  closed-form multipliers ``-exp(-2 pi a)``, ``-exp(-2 pi b)`` (negative), checked
  against a monodromy by central differences of scipy solutions;
* the equilibrium trap, named-I/O independence, N-segment robustness;
* continuation through the fold of cycles of ``r' = mu r + r^3 - r^5`` (Strogatz §8.2)
  and through the period doubling of the Möbius oscillator at ``a = 0``.
"""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from workbench.io import to_jsonable
from workbench.numeric import FlowMap, IntegratorOptions
from workbench.params import ParameterError
from workbench.periodic import (
    ContinuationOptions,
    ShootingOptions,
    continue_periodic_orbit,
    floquet_analysis,
    limit_cycle_by_shooting,
)


def _vdp_symbols(kind=ca.SX):
    x = kind.sym("x", 2)
    mu = kind.sym("mu")
    return x, mu, ca.vertcat(x[1], mu * (1 - x[0] ** 2) * x[1] - x[0])


def _vdp_flow(reltol=1e-12) -> FlowMap:
    x, mu, rhs = _vdp_symbols()
    return FlowMap(rhs, IntegratorOptions(reltol=reltol, abstol=reltol), x=x, p=mu)


def _vdp_scipy(mu: float):
    """Period, a point on the cycle (x' = 0, x > 0) and oint div f dt, by DOP853 from (2, 0)
    with the crossings of x' = 0 (downwards) located by scipy's event root finder."""

    def f(_, y):
        return [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0], mu * (1 - y[0] ** 2)]

    def crossing(_, y):
        return y[1]

    crossing.direction = -1
    sol = solve_ivp(
        f,
        (0.0, 12 * mu + 30),
        [2.0, 0.0, 0.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        events=crossing,
    )
    te, ye = sol.t_events[0], sol.y_events[0]
    return te[-1] - te[-2], ye[-1][:2], ye[-1][2] - ye[-2][2]


@pytest.mark.parametrize("mu", [1.0, 5.0])
def test_van_der_pol_period_and_multiplier_against_scipy(mu):
    """Period to 1e-9 and log of the nontrivial multiplier (Liouville, integrated alongside)
    to 1e-8 relative; at mu = 5 the multiplier (7.5e-38) is far below the monodromy's
    resolution, yet exact through log_nontrivial."""
    T_ref, x_ref, log_ref = _vdp_scipy(mu)
    res = limit_cycle_by_shooting(_vdp_flow(), [mu], x_ref, T_ref * 1.02)
    assert res.success and res.status == "converged", res.message
    assert res.certificate.success and res.periodicity_error < 1e-8
    assert res.period == pytest.approx(T_ref, rel=1e-9)
    fl = res.floquet
    assert fl.log_nontrivial == pytest.approx(log_ref, rel=1e-8)
    assert fl.log_product == fl.log_nontrivial
    assert fl.resolved.all()
    assert fl.multipliers[1].real == pytest.approx(math.exp(log_ref), rel=1e-7)
    assert fl.multipliers[1].imag == 0.0
    assert fl.stable and fl.max_nontrivial_modulus == pytest.approx(math.exp(log_ref), rel=1e-7)
    assert fl.trivial_error < 1e-6
    # the raw eigenvalue: accurate when moderate, noise below the error estimate when tiny
    raw = fl.eigenvalues[1].real
    if mu == 1.0:
        assert raw == pytest.approx(math.exp(log_ref), rel=1e-5)
    else:  # the eigenvalue is rounding noise, 1e20 times the true value
        assert math.exp(log_ref) < 1e-37 and abs(raw) > 1e-20
        assert abs(raw) < 1e3 * fl.monodromy_error


def test_tiny_multiplier_without_liouville_is_a_bound_never_a_number():
    """The mu = 5 monodromy alone: the multiplier is unresolved, reported as an upper bound
    that contains the true 7.5e-38, and in JSON as {"modulus_at_most": ...}."""
    T_ref, x_ref, log_ref = _vdp_scipy(5.0)
    res = limit_cycle_by_shooting(_vdp_flow(), [5.0], x_ref, T_ref)
    assert res.success, res.message
    f0 = _vdp_flow().f(res.x0, [5.0])
    fl = floquet_analysis(res.monodromy, f0, monodromy_error=res.floquet.monodromy_error)
    assert fl.resolved.tolist() == [True, False]
    assert math.isnan(fl.multipliers[1].real)
    assert math.exp(log_ref) <= fl.modulus_bounds[1] < 1e-3
    assert fl.stable  # the bound is below 1
    entry = fl.to_dict()["multipliers"][1]
    assert set(entry) == {"modulus_at_most"} and entry["modulus_at_most"] == fl.modulus_bounds[1]
    assert "below the monodromy's resolution" in fl.message
    # in the shooting result itself the same multiplier is resolved by Liouville
    assert res.floquet.to_dict()["multipliers"][1][0] == pytest.approx(math.exp(log_ref), rel=1e-7)


#: The JSON keys of a FloquetResult, in order (a contract: problems and users read them).
FLOQUET_KEYS = [
    "success",
    "status",
    "message",
    "multipliers",
    "trivial",
    "trivial_error",
    "eigvec_residual",
    "max_nontrivial_modulus",
    "stable",
    "resolved",
    "error_bounds",
    "modulus_bounds",
    "monodromy_error",
    "log_product",
    "log_nontrivial",
]


def _floquet_json_reference(fl) -> dict:
    """The JSON FloquetResult had before it moved onto the results base (its hand-written
    ``to_dict``, written out here): every attribute encoded plainly except the multipliers
    (``[re, im]``, an unresolved one ``{"modulus_at_most": bound}``) and the trivial one
    (``[re, im]``); ``nontrivial`` and ``eigenvalues`` left out."""
    entries = [
        {"modulus_at_most": float(b)} if not ok else [float(z.real), float(z.imag)]
        for z, ok, b in zip(fl.multipliers, fl.resolved, fl.modulus_bounds)
    ]
    plain = {k: to_jsonable(getattr(fl, k)) for k in FLOQUET_KEYS}
    return to_jsonable(
        {**plain, "multipliers": entries, "trivial": [fl.trivial.real, fl.trivial.imag]}
    )


def test_floquet_json_keeps_its_keys_and_values():
    """Van der Pol mu = 1: the JSON of the certified orbit's FloquetResult has exactly the
    keys (and order) and values of the former hand-written encoder, the numbers are the
    scipy reference's, and it is the same inside the ShootingResult's JSON (strict JSON);
    an unresolved multiplier stays a bound."""
    T_ref, x_ref, log_ref = _vdp_scipy(1.0)
    res = limit_cycle_by_shooting(_vdp_flow(), [1.0], x_ref, T_ref)
    assert res.success, res.message
    fl = res.floquet
    d = fl.to_dict()
    assert list(d) == FLOQUET_KEYS
    assert d == _floquet_json_reference(fl)
    assert d["multipliers"][0] == [fl.trivial.real, 0.0] == d["trivial"]
    assert d["multipliers"][0][0] == pytest.approx(1.0, abs=1e-6)
    assert d["multipliers"][1][0] == pytest.approx(math.exp(log_ref), rel=1e-7)  # 8.6e-4
    assert d["multipliers"][1][1] == 0.0
    assert d["resolved"] == [True, True] and d["stable"] is True
    assert d["status"] == "resolved"
    assert d["log_product"] == d["log_nontrivial"] == pytest.approx(log_ref, rel=1e-8)
    whole = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert whole["floquet"] == d and whole["period"] == pytest.approx(T_ref, rel=1e-9)
    # the doctest's matrix without Liouville: multiplier 1e-30 unresolved, a bound in JSON
    fl = floquet_analysis(np.array([[1.0, 0.3], [0.0, 1e-30]]), [1.0, 0.0], monodromy_error=1e-14)
    d = fl.to_dict()
    assert list(d) == FLOQUET_KEYS and d == _floquet_json_reference(fl)
    assert d["multipliers"][1] == {"modulus_at_most": fl.modulus_bounds[1]}
    assert 1e-30 < d["multipliers"][1]["modulus_at_most"] < 1e-13
    assert d["log_product"] == "nan" and d["log_nontrivial"] is None


def _mobius(kind=ca.SX) -> FlowMap:
    """(X, Y, Z) with rho = r - 1, z = Z, theta = atan2(Y, X): u = (rho, z) obeys
    u' = (J/2 + R(theta/2) D R(-theta/2)) u - (rho^2, 0), theta' = 1 + rho/2, D = diag(-a, -b).
    On the cycle r = 1, z = 0 (T = 2 pi) w = R(-theta/2) u has w' = D w, so after one turn
    u -> R(pi) exp(2 pi D) u: multipliers -exp(-2 pi a), -exp(-2 pi b)."""
    X = kind.sym("X", 3)
    q = kind.sym("q", 2)
    a, b = q[0], q[1]
    r = ca.sqrt(X[0] ** 2 + X[1] ** 2)
    c, s = X[0] / r, X[1] / r
    rho, z = r - 1, X[2]
    m11, m12, m22 = -(a + b) / 2 - (a - b) / 2 * c, -(a - b) / 2 * s, -(a + b) / 2 + (a - b) / 2 * c
    rho_dot = -z / 2 + m11 * rho + m12 * z - rho**2
    z_dot = rho / 2 + m12 * rho + m22 * z
    th_dot = 1 + 0.5 * rho
    return FlowMap(
        ca.vertcat(rho_dot * c - r * s * th_dot, rho_dot * s + r * c * th_dot, z_dot), x=X, p=q
    )


def _mobius_scipy_monodromy(a, b, x0, T, h=1e-5):
    def f(_, X):
        r = math.hypot(X[0], X[1])
        c, s = X[0] / r, X[1] / r
        rho, z = r - 1, X[2]
        m11, m12, m22 = (
            -(a + b) / 2 - (a - b) / 2 * c,
            -(a - b) / 2 * s,
            -(a + b) / 2 + (a - b) / 2 * c,
        )
        rd = -z / 2 + m11 * rho + m12 * z - rho**2
        return [
            rd * c - r * s * (1 + rho / 2),
            rd * s + r * c * (1 + rho / 2),
            rho / 2 + m12 * rho + m22 * z,
        ]

    def end(y0):
        return solve_ivp(f, (0, T), y0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]

    return np.column_stack([(end(x0 + h * e) - end(x0 - h * e)) / (2 * h) for e in np.eye(3)])


def test_three_dimensional_orbit_with_negative_multipliers():
    a, b = 0.1, 0.5
    res = limit_cycle_by_shooting(
        _mobius(), [a, b], [1.05, 0.0, 0.02], 6.0, ShootingOptions(n_segments=3)
    )
    assert res.success, res.message
    assert res.period == pytest.approx(2 * math.pi, rel=1e-9)
    assert np.hypot(res.x0[0], res.x0[1]) == pytest.approx(1.0, abs=1e-9)
    fl = res.floquet
    assert fl.resolved.all()
    expected = sorted([-math.exp(-2 * math.pi * a), -math.exp(-2 * math.pi * b)], key=abs)[::-1]
    np.testing.assert_allclose(fl.nontrivial.real, expected, rtol=1e-8)
    np.testing.assert_allclose(fl.nontrivial.imag, 0.0, atol=1e-10)
    assert fl.stable
    # Liouville: sum of logs of |multipliers| = oint tr f_x dt
    assert fl.log_product == pytest.approx(-2 * math.pi * (a + b), rel=1e-8)
    assert fl.log_nontrivial is None
    M_ref = _mobius_scipy_monodromy(a, b, res.x0, res.period)
    ref_eigs = np.sort(np.linalg.eigvals(M_ref).real)
    np.testing.assert_allclose(np.sort(fl.multipliers.real), ref_eigs, atol=2e-5)


def test_equilibrium_trap_is_reported_not_certified():
    """From a guess next to the unstable focus of Van der Pol, Newton converges to the focus
    (T = 7.13, 'trivial' multiplier ~ 35 + 4j): a failure saying why."""
    res = limit_cycle_by_shooting(_vdp_flow(), [1.0], [0.01, 0.0], 7.0)
    assert not res.success
    assert res.status == "equilibrium"
    assert "converged to an equilibrium" in res.message
    assert res.certificate is not None and res.certificate.diameter < 1e-12
    assert abs(res.floquet.trivial) > 30  # the focus' exp(J T), not 1
    # a near-centre focus (r' = -r^3): slow spirals look periodic to an absolute residual;
    # the relative Newton test refuses them
    x = ca.SX.sym("x", 2)
    r2 = x[0] ** 2 + x[1] ** 2
    spiral = FlowMap(ca.vertcat(-x[1] - x[0] * r2, x[0] - x[1] * r2), x=x)
    res = limit_cycle_by_shooting(spiral, [], [0.01, 0.0], 2 * math.pi)
    assert not res.success


def _vdp_forms():
    x, mu, rhs = _vdp_symbols()
    s, w = ca.SX.sym("state", 2), ca.SX.sym("damping")
    odd = ca.Function(
        "odd_names",
        [s, w],
        [ca.vertcat(s[1], w * (1 - s[0] ** 2) * s[1] - s[0])],
        ["state", "damping"],
        ["rate"],
    )
    xm, mum, rhsm = _vdp_symbols(ca.MX)
    return {
        "named x/p/xdot": ca.Function("vdp", [x, mu], [rhs], ["x", "p"], ["xdot"]),
        "other names": odd,
        "default names": ca.Function("vdp_pos", [x, mu], [rhs]),
        "SX expression": FlowMap(rhs, x=x, p=mu),
        "MX expression": FlowMap(rhsm, x=xm, p=mum),
        "MX Function": ca.Function("vdp_mx", [xm, mum], [rhsm]),
    }


def test_named_io_independence():
    """The same orbit whatever the I/O names or symbol types, and from a Function passed
    straight to limit_cycle_by_shooting."""
    periods = {}
    for label, form in _vdp_forms().items():
        res = limit_cycle_by_shooting(form, [1.0], [2.0, 0.0], 6.6)
        assert res.success, (label, res.message)
        periods[label] = res.period
    assert max(periods.values()) - min(periods.values()) < 1e-10
    assert periods["named x/p/xdot"] == pytest.approx(6.6632868593231, rel=1e-10)


def test_shape_mismatches_are_parameter_errors():
    flow = _vdp_flow()
    with pytest.raises(ParameterError, match="x0_guess must have 2 entries"):
        limit_cycle_by_shooting(flow, [1.0], [2.0, 0.0, 1.0], 6.6)
    with pytest.raises(ParameterError, match="p must have 1 entries"):
        limit_cycle_by_shooting(flow, [1.0, 2.0], [2.0, 0.0], 6.6)
    with pytest.raises(ParameterError, match="x_ref must have 2 entries"):
        limit_cycle_by_shooting(flow, [1.0], [2.0, 0.0], 6.6, x_ref=[1.0])
    with pytest.raises(ParameterError, match="flow must be a FlowMap or a casadi.Function"):
        limit_cycle_by_shooting(lambda x: x, [1.0], [2.0, 0.0], 6.6)
    with pytest.raises(ParameterError, match="index"):
        start = limit_cycle_by_shooting(flow, [1.0], [2.0, 0.0], 6.6)
        continue_periodic_orbit(flow, [1.0], 3, start)


@pytest.mark.parametrize(
    "mu,T_guess",
    [
        (3.0, 0.95 * 8.8591),
        pytest.param(10.0, 1.05 * 19.0784, marks=pytest.mark.slow),
    ],
)
def test_multiple_shooting_is_as_robust_as_single(mu, T_guess):
    """From (2, 0) with the period 5 % off, single shooting converges; so must N = 2, 4, 8
    (plain multiple shooting failed here: the nodes' linear predictions across the
    relaxation jumps are far off), to the same orbit."""
    flow = _vdp_flow(1e-10)
    periods = []
    for N in (1, 2, 4, 8):
        res = limit_cycle_by_shooting(
            flow, [mu], [2.0, 0.0], T_guess, ShootingOptions(n_segments=N)
        )
        assert res.success, (N, res.status, res.message)
        periods.append(res.period)
    assert max(periods) - min(periods) < 1e-8 * periods[0]


def _strogatz_flow() -> FlowMap:
    x = ca.SX.sym("x", 2)
    mu = ca.SX.sym("mu")
    g = mu + (x[0] ** 2 + x[1] ** 2) - (x[0] ** 2 + x[1] ** 2) ** 2
    return FlowMap(ca.vertcat(g * x[0] - x[1], g * x[1] + x[0]), x=x, p=mu)


def _strogatz_scipy_radii(mu):
    """Both cycle radii at mu from the zeros of the return-map displacement (scipy)."""

    def disp(r0):
        def f(_, y):
            r2 = y[0] ** 2 + y[1] ** 2
            g = mu + r2 - r2**2
            return [g * y[0] - y[1], g * y[1] + y[0]]

        y = solve_ivp(f, (0, 2 * math.pi), [r0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12).y[
            :, -1
        ]
        return math.hypot(*y) - r0

    return brentq(disp, 0.3, 0.7, xtol=1e-13), brentq(disp, 0.75, 0.99, xtol=1e-13)


def test_continuation_through_the_fold_of_cycles_of_a_textbook_system():
    """r' = mu r + r^3 - r^5: stable (outer) and unstable (inner) cycles merge in a fold at
    mu = -1/4, r^2 = 1/2 (closed form); multipliers exp(2 pi (mu + 3 r^2 - 5 r^4))."""
    flow = _strogatz_flow()
    r0 = math.sqrt((1 + math.sqrt(1 - 0.4)) / 2)
    start = limit_cycle_by_shooting(flow, [-0.1], [r0, 0.0], 6.3)
    assert start.success, start.message
    br = continue_periodic_orbit(
        flow,
        [-0.1],
        0,
        start,
        ContinuationOptions(h0=-0.05, h_max=0.1, lam_max=-0.05, n_segments=1, max_points=60),
    )
    assert br.success and br.status == "lam_bound", br.message
    assert br.lam.min() < -0.247 and br.lam[-1] > -0.05  # turned back
    (fold,) = br.bifurcations
    assert fold.kind == "fold" and fold.success
    assert fold.lam == pytest.approx(-0.25, abs=1e-8)
    assert np.hypot(*fold.x0) == pytest.approx(math.sqrt(0.5), abs=1e-6)
    assert fold.multiplier.real == pytest.approx(1.0, abs=1e-6)
    for pt in br.points:
        r = np.hypot(*pt.x0)
        assert pt.lam == pytest.approx(r**4 - r**2, abs=1e-9)  # cycle radius
        assert pt.period == pytest.approx(2 * math.pi, rel=1e-9)
        assert pt.multipliers[1].real == pytest.approx(
            math.exp(2 * math.pi * (pt.lam + 3 * r**2 - 5 * r**4)), rel=1e-6
        )
        assert pt.stable == (r**2 > 0.5)
    # the closed form itself, checked by scipy's return map at mu = -0.2
    inner, outer = _strogatz_scipy_radii(-0.2)
    assert inner**4 - inner**2 == pytest.approx(-0.2, abs=1e-10)
    assert outer**4 - outer**2 == pytest.approx(-0.2, abs=1e-10)


def test_period_doubling_detected_and_located():
    """The Möbius oscillator's multiplier -exp(-2 pi a) passes -1 at a = 0."""
    flow = _mobius()
    start = limit_cycle_by_shooting(flow, [0.1, 0.5], [1.05, 0.0, 0.02], 6.0)
    assert start.success, start.message
    br = continue_periodic_orbit(
        flow,
        [0.1, 0.5],
        0,
        start,
        ContinuationOptions(h0=-0.05, h_max=0.05, lam_min=-0.1, n_segments=1),
    )
    assert br.success, br.message
    kinds = [b.kind for b in br.bifurcations]
    assert kinds == ["period_doubling"]
    pd = br.bifurcations[0]
    assert pd.success and pd.lam == pytest.approx(0.0, abs=1e-8)
    assert pd.multiplier.real == pytest.approx(-1.0, abs=1e-7)
    assert br.points[0].stable and not br.points[-1].stable
    d = br.to_dict()
    assert d["bifurcations"][0]["kind"] == "period_doubling"
    assert len(d["lam"]) == len(br.points)


def test_liouville_recovers_a_single_unresolved_multiplier_in_three_dimensions():
    """M = V diag(1, -0.5, -1e-30) V^-1: the tiny multiplier is noise to the eigenvalue
    solver; with log det M it is recovered with its sign from the resolved ones."""
    rng = np.random.default_rng(3)
    V = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    M = V @ np.diag([1.0, -0.5, -1e-30]) @ np.linalg.inv(V)
    plain = floquet_analysis(M, V[:, 0], monodromy_error=1e-14)
    assert plain.resolved.tolist() == [True, True, False]
    assert plain.multipliers[1].real == pytest.approx(-0.5, rel=1e-10)
    assert plain.modulus_bounds[2] >= 1e-30 and plain.modulus_bounds[2] < 1e-12
    full = floquet_analysis(M, V[:, 0], monodromy_error=1e-14, log_product=math.log(0.5e-30))
    assert full.resolved.all() and full.log_nontrivial is None
    assert full.multipliers[2].real == pytest.approx(-1e-30, rel=1e-8)
    assert full.stable and full.max_nontrivial_modulus == pytest.approx(0.5, rel=1e-10)


def test_natural_continuation_stops_before_a_fold_and_says_so():
    flow = _strogatz_flow()
    r0 = math.sqrt((1 + math.sqrt(1 - 0.4)) / 2)
    start = limit_cycle_by_shooting(flow, [-0.1], [r0, 0.0], 6.3)
    br = continue_periodic_orbit(
        flow,
        [-0.1],
        0,
        start,
        ContinuationOptions(method="natural", h0=-0.04, h_max=0.04, h_min=1e-4, n_segments=1),
    )
    assert not br.success and br.status == "step_too_small"
    assert -0.25 < br.lam[-1] < -0.24 and "likely a fold" in br.message
    ahead = float(br.message.split("lam ~ ")[1].split(":")[0])
    assert ahead == pytest.approx(-0.25, abs=2e-3)
