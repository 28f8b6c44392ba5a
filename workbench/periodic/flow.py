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
                "max_num_steps": int(self.max_num_steps), "fsens_err_con": True}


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
        ``flow_sens(x0, p, tau) -> (xf, dxf_dx0, dxf_dtau, dxf_dp)``.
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
        self.flow_sens = ca.Function(
            "flow_sens", [x0, p, tau],
            [xf, ca.jacobian(xf, x0), ca.jacobian(xf, tau), ca.jacobian(xf, p)],
            ["x0", "p", "tau"], ["xf", "dxf_dx0", "dxf_dtau", "dxf_dp"])
        self._sens_map: dict[int, ca.Function] = {}
        self._dae = {"x": x, "p": ca.vertcat(p, tau), "ode": ode}
        # One CVODES run with output on a uniform grid (no re-initialisation per step).
        self._grid: dict[int, ca.Function] = {}

    def sens_map(self, n_segments: int) -> ca.Function:
        """``flow_sens`` mapped over ``n_segments`` columns (multiple shooting)."""
        if n_segments not in self._sens_map:
            self._sens_map[n_segments] = self.flow_sens.map(n_segments)
        return self._sens_map[n_segments]

    def f(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The vector field at ``x`` as a numpy array."""
        return np.asarray(self.vector_field(x=x, p=p)["xdot"]).ravel()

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
