"""Reference methods for the fold of cycles of Eq. 4.12, kept in the tests only.

The library computes the Fig. 4.5 boundary one way (the quarter-orbit fold curve,
:mod:`workbench.periodic.fold_curve`).  These are the formulations it replaced,
kept as independent cross-checks:

* :func:`half_return`: the event-located half-return map ``D(theta_0, K1) =
  theta(t*) + theta_0`` (first return to ``omega = 0``) with exact derivatives
  (FlowMap sensitivities and the event-time correction); a fold has ``D = 0``
  and ``dD/dtheta_0 = 0``.
* :func:`fold_point`: the fold as the 3x3 system ``omega(t*) = 0``, ``theta(t*) +
  theta_0 = 0``, ``xi_theta(t*) + 1 = 0`` with the half period an unknown, Eq. 4.12
  and its variational equation written out by hand here, solved by CasADi's
  Newton rootfinder (second-order sensitivities of one CVODES run).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from workbench.periodic.global_bifurcation import pendulum_flow


class NoReturnError(RuntimeError):
    """The trajectory from ``(theta_0, 0)`` passes the saddle instead of returning."""


def half_return(
    a: float, K1: float, K2: float, theta0: float, steps: int = 64
) -> tuple[float, float, float, float]:
    """``(D, dD/dtheta0, dD/dK1, t*)`` of the half-return map (module docstring)."""
    flow = pendulum_flow()
    p = np.array([a, K1, K2])
    x0 = np.array([theta0, 0.0])
    horizon = math.pi / math.sqrt(K2)
    t_base, x = 0.0, x0
    for _ in range(60):
        traj = flow.trajectory(x, p, horizon, steps)
        over = np.nonzero(traj[1:, 0] < -math.pi)[0]
        back = (
            np.nonzero(traj[1:, 1] >= 0.0)[0]
            if t_base > 0
            else np.nonzero((traj[1:, 1] >= 0.0) & (np.arange(1, steps + 1) > 1))[0]
        )
        if over.size and (not back.size or over[0] < back[0]):
            raise NoReturnError(f"from theta0={theta0:.6g} the orbit passes theta = -pi")
        if back.size:
            k = back[0]
            dt = horizon / steps
            _, t = flow.section_crossing(traj[k], p, dt, index=1, tol=1e-14, max_iter=40)
            t_star = t_base + k * dt + t
            break
        t_base += horizon
        x = traj[-1]
    else:
        raise RuntimeError(f"half_return: no return to omega = 0 from theta0={theta0}")
    out = flow.flow_sens_p(x0=x0, p=p, tau=t_star)
    xs = np.asarray(out["xf"]).ravel()
    jx, jp = np.asarray(out["dxf_dx0"]), np.asarray(out["dxf_dp"])
    fs = flow.f(xs, p)
    dt_dth, dt_dk = -jx[1, 0] / fs[1], -jp[1, 1] / fs[1]
    return (
        float(xs[0] + theta0),
        float(jx[0, 0] + fs[0] * dt_dth + 1.0),
        float(jp[0, 1] + fs[0] * dt_dk),
        float(t_star),
    )


@functools.lru_cache(maxsize=None)
def _fold_solver(reltol: float, newton_tol: float, max_iter: int):
    y = ca.SX.sym("y", 4)  # theta, omega, xi_theta, xi_omega
    q = ca.SX.sym("q", 4)  # a, K1, K2, t_half
    th, w, xt, xw = y[0], y[1], y[2], y[3]
    a, K1, K2, T = q[0], q[1], q[2], q[3]
    rhs = ca.vertcat(
        w,
        -a * w**3 + K1 * w - K2 * ca.sin(th),
        xw,
        (-3 * a * w**2 + K1) * xw - K2 * ca.cos(th) * xt,
    )
    integ = ca.integrator(
        "ref_fold_cvodes",
        "cvodes",
        {"x": y, "p": q, "ode": T * rhs},
        0.0,
        1.0,
        {"reltol": reltol, "abstol": reltol, "max_num_steps": 20000},
    )
    z, p = ca.MX.sym("z", 3), ca.MX.sym("p", 2)
    th0 = ca.pi - ca.exp(z[0])
    yf = integ(x0=ca.vertcat(th0, 0, 1, 0), p=ca.vertcat(p[0], z[1], p[1], ca.exp(z[2])))["xf"]
    residual = ca.Function("ref_fold_residual", [z, p], [ca.vertcat(yf[1], yf[0] + th0, yf[2] + 1)])
    solver = ca.rootfinder(
        "ref_fold_newton",
        "newton",
        residual,
        {"abstol": newton_tol, "max_iter": max_iter, "error_on_fail": False},
    )
    return solver, residual


def fold_point(
    a: float,
    K2: float,
    theta0_guess: float,
    K1_guess: float,
    t_half_guess: float,
    reltol: float = 1e-11,
    newton_tol: float = 1e-7,
    max_iter: int = 15,
):
    """``(K1, theta0, t_half, residual)`` of the 3x3 fold system from the guess."""
    solver, residual = _fold_solver(reltol, newton_tol, max_iter)
    z0 = [math.log(math.pi - theta0_guess), K1_guess, math.log(t_half_guess)]
    z = np.asarray(solver(z0, [a, K2])).ravel()
    r = float(np.max(np.abs(np.asarray(residual(z, [a, K2])))))
    return float(z[1]), math.pi - math.exp(z[0]), math.exp(z[2]), r
