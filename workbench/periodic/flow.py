"""Flow maps of autonomous ODEs with CVODES and their exact sensitivities.

One :class:`FlowMap` wraps an autonomous right-hand side ``f(x, p)`` (a
``casadi.Function`` with inputs ``x``, ``p`` and output ``xdot``) and builds,
once, the CVODES integrator of the time-normalised system ``dx/ds = tau f(x,
p)`` on ``s in [0, 1]`` together with its forward sensitivities with respect to
the initial state, the duration ``tau`` and the parameters.  Shooting,
continuation and long simulations all reuse these Functions.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import check_positive

__all__ = ["IntegratorOptions", "FlowMap"]


@dataclass(frozen=True)
class IntegratorOptions:
    """CVODES settings.

    Parameters
    ----------
    reltol, abstol : float
        Relative and absolute local error tolerances (default 1e-12: the
        trivial Floquet multiplier must equal 1 to 1e-8, which needs the
        monodromy matrix an order of magnitude better).
    max_num_steps : int
        Maximum internal steps per call (default 100000).
    """

    reltol: float = 1e-12
    abstol: float = 1e-12
    max_num_steps: int = 100_000

    def __post_init__(self) -> None:
        check_positive("reltol", self.reltol, what="CVODES relative tolerance")
        check_positive("abstol", self.abstol, what="CVODES absolute tolerance")
        check_positive("max_num_steps", self.max_num_steps, what="CVODES step limit")

    def casadi_options(self) -> dict:
        return {"reltol": self.reltol, "abstol": self.abstol,
                "max_num_steps": int(self.max_num_steps)}


class FlowMap:
    """The flow ``phi_tau(x0; p)`` of ``x' = f(x, p)`` and its derivatives.

    Parameters
    ----------
    rhs : casadi.Function
        Autonomous vector field with inputs ``x`` (n) and ``p`` (n_p) and
        output ``xdot``.
    options : IntegratorOptions, optional
        CVODES tolerances.

    Attributes
    ----------
    flow : casadi.Function
        ``flow(x0, p, tau) -> (xf)``.
    flow_sens : casadi.Function
        ``flow_sens(x0, p, tau) -> (xf, dxf_dx0, dxf_dtau)``.
    flow_sens_p : casadi.Function
        ``flow_sens_p(x0, p, tau) -> (xf, dxf_dx0, dxf_dtau, dxf_dp)``.
    vector_field : casadi.Function
        ``rhs`` itself, called by keyword.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x"); p = ca.SX.sym("p")
    >>> f = ca.Function("decay", [x, p], [-p * x], ["x", "p"], ["xdot"])
    >>> fm = FlowMap(f)
    >>> float(fm.flow(x0=1.0, p=2.0, tau=0.5)["xf"])  # doctest: +ELLIPSIS
    0.3678...
    """

    def __init__(self, rhs: ca.Function, options: IntegratorOptions | None = None):
        self.options = options or IntegratorOptions()
        self.vector_field = rhs
        self.n = rhs.size1_in("x")
        self.n_p = rhs.size1_in("p")
        x = ca.MX.sym("x", self.n)
        p = ca.MX.sym("p", self.n_p)
        tau = ca.MX.sym("tau")
        ode = tau * rhs(x=x, p=p)["xdot"]
        integ = ca.integrator(f"{rhs.name()}_cvodes", "cvodes",
                              {"x": x, "p": ca.vertcat(p, tau), "ode": ode},
                              0.0, 1.0, self.options.casadi_options())
        x0 = ca.MX.sym("x0", self.n)
        xf = integ(x0=x0, p=ca.vertcat(p, tau))["xf"]
        self.flow = ca.Function("flow", [x0, p, tau], [xf], ["x0", "p", "tau"], ["xf"])
        # Exact sensitivities from the variational equations, integrated by CVODES
        # together with the state in one run (an order of magnitude faster than
        # differentiating the integrator call, with the same derivatives):
        #   Phi' = tau J Phi,  psi' = f + tau J psi,  Pi' = tau (J Pi + f_p)
        # for Phi = dx/dx0, psi = dx/dtau, Pi = dx/dp.
        self.flow_sens = self._variational(rhs, with_params=False)
        self.flow_sens_p = self._variational(rhs, with_params=True)
        self._sens_map: dict[tuple[int, bool], ca.Function] = {}
        self._dae = {"x": x, "p": ca.vertcat(p, tau), "ode": ode}
        # One CVODES run with output on a uniform grid (no re-initialisation per step).
        self._grid: dict[int, ca.Function] = {}

    def _variational(self, rhs: ca.Function, with_params: bool) -> ca.Function:
        n, n_p = self.n, self.n_p
        x = ca.SX.sym("x", n)
        p = ca.SX.sym("p", n_p)
        tau = ca.SX.sym("tau")
        Phi = ca.SX.sym("Phi", n, n)
        psi = ca.SX.sym("psi", n)
        f = rhs(x=x, p=p)["xdot"]
        J = ca.jacobian(f, x)
        states = [x, ca.vec(Phi), psi]
        odes = [tau * f, ca.vec(tau * (J @ Phi)), f + tau * (J @ psi)]
        if with_params:
            Pi = ca.SX.sym("Pi", n, n_p)
            states.append(ca.vec(Pi))
            odes.append(ca.vec(tau * (J @ Pi + ca.jacobian(f, p))))
        name = f"{rhs.name()}_variational{'_p' if with_params else ''}"
        integ = ca.integrator(name, "cvodes", {"x": ca.vertcat(*states),
                                               "p": ca.vertcat(p, tau),
                                               "ode": ca.vertcat(*odes)},
                              0.0, 1.0, self.options.casadi_options())
        x0 = ca.MX.sym("x0", n)
        pm = ca.MX.sym("p", n_p)
        tm = ca.MX.sym("tau")
        z0 = ca.vertcat(x0, ca.DM(np.eye(n).ravel(order="F")), ca.DM.zeros(n),
                        *([ca.DM.zeros(n * n_p)] if with_params else []))
        zf = integ(x0=z0, p=ca.vertcat(pm, tm))["xf"]
        outs = [zf[:n], ca.reshape(zf[n:n + n * n], n, n), zf[n + n * n:2 * n + n * n]]
        names = ["xf", "dxf_dx0", "dxf_dtau"]
        if with_params:
            outs.append(ca.reshape(zf[2 * n + n * n:], n, n_p))
            names.append("dxf_dp")
        return ca.Function("flow_sens_p" if with_params else "flow_sens", [x0, pm, tm], outs,
                           ["x0", "p", "tau"], names)

    def sens_map(self, n_segments: int, with_params: bool = False) -> ca.Function:
        """``flow_sens`` (or ``flow_sens_p``) mapped over ``n_segments`` columns."""
        key = (n_segments, with_params)
        if key not in self._sens_map:
            base = self.flow_sens_p if with_params else self.flow_sens
            self._sens_map[key] = base.map(n_segments)
        return self._sens_map[key]

    def f(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The vector field at ``x`` as a numpy array."""
        return np.asarray(self.vector_field(x=x, p=p)["xdot"]).ravel()

    def section_crossing(self, x_k: np.ndarray, p: np.ndarray, dt: float, *, index: int,
                         tol: float = 1e-15, max_iter: int = 50) -> tuple[np.ndarray, float]:
        """Time in ``[0, dt]`` at which ``x[index]`` crosses zero upwards from ``x_k``.

        Safeguarded Newton in time: Newton steps on ``x[index](t)`` with the
        vector field as derivative, replaced by bisection of the bracket
        ``[0, dt]`` whenever a step would leave it. ``x_k`` must have
        ``x[index] < 0`` and the state after ``dt`` ``>= 0``.

        Returns
        -------
        (x, t) : the state at the crossing and the time from ``x_k``.
        """
        lo, hi, t = 0.0, dt, 0.5 * dt
        xt = np.asarray(x_k, dtype=float)
        for _ in range(max_iter):
            xt = np.asarray(self.flow(x0=x_k, p=p, tau=t)["xf"]).ravel()
            if abs(xt[index]) < tol:
                break
            if xt[index] < 0:
                lo = t
            else:
                hi = t
            rate = self.f(xt, p)[index]
            t_new = t - xt[index] / rate if rate != 0 else 0.5 * (lo + hi)
            t = t_new if lo < t_new < hi else 0.5 * (lo + hi)
        return xt, t

    def trajectory(self, x0: np.ndarray, p: np.ndarray, duration: float,
                   n_steps: int) -> np.ndarray:
        """States at ``n_steps + 1`` uniformly spaced times over ``duration``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_steps + 1, n)``; row 0 is ``x0``.
        """
        n_steps = int(n_steps)
        if n_steps not in self._grid:
            grid = np.linspace(0.0, 1.0, n_steps + 1)[1:]
            self._grid[n_steps] = ca.integrator(
                f"{self.vector_field.name()}_grid{n_steps}", "cvodes", self._dae, 0.0,
                grid, self.options.casadi_options())
        integ = self._grid[n_steps]
        xs = np.asarray(integ(x0=x0, p=np.concatenate([np.ravel(p), [duration]]))["xf"])
        return np.vstack([np.asarray(x0, dtype=float).reshape(1, -1), xs.T])
