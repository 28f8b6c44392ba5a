"""Flow maps of autonomous ODEs with CVODES and their exact first-order sensitivities.

One :class:`FlowMap` wraps an autonomous right-hand side ``x' = f(x, p)`` -- a
``casadi.Function`` taken by position (any I/O names) or SX/MX expressions --
and builds, on first use and once, the CVODES integrators of the
time-normalised system ``dx/ds = tau f(x, p)`` on ``s in [0, 1]``: the plain
flow, and the flow with its sensitivities to the initial state, the duration
``tau`` and the parameters from the variational equations
(:func:`workbench.numeric.sensitivity.with_sensitivities`), together with
Liouville's ``log det`` of the state transition matrix.  Shooting,
continuation, pursuit simulations and long simulations share these Functions.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.numeric.sensitivity import (
    MULTISTEP_METHODS,
    cvodes_options,
    vector_field,
    with_sensitivities,
)
from workbench.params import ParameterError, check_int, check_positive

__all__ = ["IntegratorOptions", "FlowMap"]


@dataclass(frozen=True)
class IntegratorOptions:
    """CVODES settings of a :class:`FlowMap`.

    Parameters
    ----------
    reltol, abstol : float
        Relative and absolute local error tolerances (default 1e-12: the
        trivial Floquet multiplier must equal 1 to 1e-8, which needs the
        monodromy matrix an order of magnitude better).
    max_num_steps : int
        Maximum internal steps per call (default 100000).
    multistep : {"bdf", "adams"}
        CVODES method (default ``"bdf"``; see
        :func:`~workbench.numeric.sensitivity.cvodes_options`).
    """

    reltol: float = 1e-12
    abstol: float = 1e-12
    max_num_steps: int = 100_000
    multistep: str = "bdf"

    def __post_init__(self) -> None:
        check_positive("reltol", self.reltol, what="CVODES relative tolerance")
        check_positive("abstol", self.abstol, what="CVODES absolute tolerance")
        check_int("max_num_steps", self.max_num_steps, minimum=1, what="CVODES step limit")
        if self.multistep not in MULTISTEP_METHODS:
            raise ParameterError(
                "multistep",
                f"multistep must be one of {list(MULTISTEP_METHODS)} (got {self.multistep!r})",
                self.multistep,
            )

    def casadi_options(self) -> dict:
        """The CasADi ``cvodes`` options dict."""
        return cvodes_options(
            reltol=self.reltol,
            abstol=self.abstol,
            max_num_steps=self.max_num_steps,
            multistep=self.multistep,
        )


class FlowMap:
    """The flow ``phi_tau(x0; p)`` of ``x' = f(x, p)`` and its derivatives.

    Parameters
    ----------
    rhs : casadi.Function or casadi.SX or casadi.MX
        Autonomous vector field: a Function with positional inputs ``(x)`` or
        ``(x, p)`` (column vectors, any names) whose first output is ``x'``; or
        an SX/MX expression of ``x'`` with its symbols given as ``x`` (and ``p``).
    options : IntegratorOptions, optional
        CVODES tolerances.
    x, p : casadi.SX or casadi.MX, optional
        State and parameter symbols of an expression ``rhs``.

    Attributes
    ----------
    n, n_p : int
        State and parameter dimensions (``n_p = 0``: pass ``p=[]``).
    vector_field : casadi.Function
        ``f(x, p) -> (xdot)`` with these names, called by keyword.
    flow : casadi.Function
        ``flow(x0, p, tau) -> (xf)``.
    flow_sens : casadi.Function
        ``flow_sens(x0, p, tau) -> (xf, dxf_dx0, dxf_dtau, log_det)``;
        ``log_det = integral of tr f_x dt = log det dxf_dx0`` (Liouville).
    flow_sens_p : casadi.Function
        ``flow_sens_p(x0, p, tau) -> (xf, dxf_dx0, dxf_dtau, log_det, dxf_dp)``.

    Raises
    ------
    ParameterError
        For a malformed ``rhs`` (see
        :func:`~workbench.numeric.sensitivity.vector_field`).

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x"); k = ca.SX.sym("k")
    >>> fm = FlowMap(-k * x, x=x, p=k)
    >>> float(fm.flow(x0=1.0, p=2.0, tau=0.5)["xf"])  # doctest: +ELLIPSIS
    0.3678...
    >>> float(fm.flow_sens(x0=1.0, p=2.0, tau=0.5)["log_det"])   # -k tau
    -1.0
    """

    def __init__(self, rhs, options: IntegratorOptions | None = None, *, x=None, p=None):
        self.options = options or IntegratorOptions()
        if not isinstance(self.options, IntegratorOptions):
            raise ParameterError(
                "options",
                f"options must be an IntegratorOptions (got {type(self.options).__name__})",
                self.options,
            )
        self.vector_field = vector_field(rhs, x, p)
        self.n = self.vector_field.size1_in(0)
        self.n_p = self.vector_field.size1_in(1)
        self._sens_map: dict[tuple[int, bool], ca.Function] = {}
        self._grid: dict[int, ca.Function] = {}
        self._grid_map: dict[tuple[int, int], ca.Function] = {}
        self._f_map: dict[int, ca.Function] = {}
        self._siblings: dict[IntegratorOptions, FlowMap] = {}

    @functools.cached_property
    def _scaled(self) -> ca.Function:
        """``g(x, (p, tau)) = tau f(x, p)``: the time-normalised field on ``s in [0, 1]``."""
        f = self.vector_field
        sym = ca.SX if f.is_a("SXFunction") else ca.MX
        x, q = sym.sym("x", self.n), sym.sym("q", self.n_p + 1)
        g = q[self.n_p] * f(x, q[: self.n_p])
        return ca.Function(f"{f.name()}_scaled", [x, q], [g], ["x", "p"], ["xdot"])

    def _dae(self) -> dict:
        g = self._scaled
        sym = ca.SX if g.is_a("SXFunction") else ca.MX
        x, q = sym.sym("x", self.n), sym.sym("q", self.n_p + 1)
        return {"x": x, "p": q, "ode": g(x, q)}

    @functools.cached_property
    def flow(self) -> ca.Function:
        integ = ca.integrator(
            f"{self.vector_field.name()}_cvodes",
            "cvodes",
            self._dae(),
            0.0,
            1.0,
            self.options.casadi_options(),
        )
        x0, p, tau = ca.MX.sym("x0", self.n), ca.MX.sym("p", self.n_p), ca.MX.sym("tau")
        xf = integ(x0=x0, p=ca.vertcat(p, tau))["xf"]
        return ca.Function("flow", [x0, p, tau], [xf], ["x0", "p", "tau"], ["xf"])

    @functools.cached_property
    def flow_sens(self) -> ca.Function:
        return self._variational(with_params=False)

    @functools.cached_property
    def flow_sens_p(self) -> ca.Function:
        return self._variational(with_params=True)

    def _variational(self, with_params: bool) -> ca.Function:
        # P columns: d/dtau first, then d/dp (the scaled field's last parameter is tau)
        wrt = [self.n_p] + (list(range(self.n_p)) if with_params else [])
        sens = with_sensitivities(self._scaled, wrt_p=wrt, log_det=True)
        name = f"{self.vector_field.name()}_variational{'_p' if with_params else ''}"
        integ = sens.integrator(name, 1.0, self.options.casadi_options())
        x0, p, tau = ca.MX.sym("x0", self.n), ca.MX.sym("p", self.n_p), ca.MX.sym("tau")
        zf = integ(x0=sens.initial(x0), p=ca.vertcat(p, tau))["xf"]
        xf, S, P = sens.split(zf)
        outs = [xf, S, P[:, 0], sens.integrals(zf)[0]]
        names = ["xf", "dxf_dx0", "dxf_dtau", "log_det"]
        if with_params:
            outs.append(P[:, 1:])
            names.append("dxf_dp")
        return ca.Function(
            "flow_sens_p" if with_params else "flow_sens",
            [x0, p, tau],
            outs,
            ["x0", "p", "tau"],
            names,
        )

    def with_options(self, options: IntegratorOptions) -> FlowMap:
        """The flow of the same vector field at other CVODES settings (built once, kept)."""
        if options == self.options:
            return self
        if options not in self._siblings:
            self._siblings[options] = FlowMap(self.vector_field, options)
        return self._siblings[options]

    def sens_map(self, n_segments: int, with_params: bool = False) -> ca.Function:
        """``flow_sens`` (or ``flow_sens_p``) mapped over ``n_segments`` columns."""
        key = (int(n_segments), bool(with_params))
        if key not in self._sens_map:
            base = self.flow_sens_p if with_params else self.flow_sens
            self._sens_map[key] = base.map(key[0])
        return self._sens_map[key]

    # -- numeric I/O, validated ------------------------------------------------
    def state(self, x, name: str = "x0") -> np.ndarray:
        """``x`` as a finite float vector of length ``n`` (ParameterError otherwise)."""
        return _vector(
            name,
            x,
            self.n,
            f"a state of the {self.n}-state vector field {self.vector_field.name()!r}",
        )

    def params(self, p, name: str = "p") -> np.ndarray:
        """``p`` as a finite float vector of length ``n_p`` (ParameterError otherwise)."""
        return _vector(name, p, self.n_p, f"the parameter vector of {self.vector_field.name()!r}")

    def f(self, x, p) -> np.ndarray:
        """The vector field at ``x`` as a numpy array."""
        return np.asarray(self.vector_field(x=x, p=p)["xdot"]).ravel()

    def f_many(self, X, p) -> np.ndarray:
        """The vector field at the rows of ``X`` (shape ``(m, n)``), one mapped call."""
        X = np.asarray(X, dtype=float).reshape(-1, self.n)
        m = X.shape[0]
        if m not in self._f_map:
            self._f_map[m] = self.vector_field.map(m)
        P = np.repeat(np.asarray(p, dtype=float).reshape(-1, 1), m, axis=1)
        return np.asarray(self._f_map[m](X.T, P)).T

    def section_crossing(
        self,
        x_k,
        p,
        dt: float,
        *,
        index: int,
        level: float = 0.0,
        tol: float = 1e-15,
        max_iter: int = 50,
    ) -> tuple[np.ndarray, float]:
        """Time in ``[0, dt]`` at which ``x[index]`` crosses ``level`` from ``x_k``.

        Safeguarded Newton in time: Newton steps on ``x[index](t) - level`` with
        the vector field as derivative, replaced by bisection of the bracket
        ``[0, dt]`` whenever a step would leave it.  ``x[index] - level`` must
        change sign over the step (either direction).

        Returns
        -------
        (x, t) : the state at the crossing and the time from ``x_k``.
        """
        check_int("index", index, minimum=0, maximum=self.n - 1, what="a state index")
        lo, hi, t = 0.0, float(dt), 0.5 * float(dt)
        xt = np.asarray(x_k, dtype=float)
        g0 = xt[index] - level
        for _ in range(max_iter):
            xt = np.asarray(self.flow(x0=x_k, p=p, tau=t)["xf"]).ravel()
            g = xt[index] - level
            if abs(g) < tol:
                break
            if (g < 0) == (g0 < 0):
                lo = t
            else:
                hi = t
            rate = self.f(xt, p)[index]
            t_new = t - g / rate if rate != 0 else 0.5 * (lo + hi)
            t = t_new if lo < t_new < hi else 0.5 * (lo + hi)
        return xt, t

    def trajectory(self, x0, p, duration: float, n_steps: int) -> np.ndarray:
        """States at ``n_steps + 1`` uniformly spaced times over ``duration``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_steps + 1, n)``; row 0 is ``x0``.
        """
        check_int("n_steps", n_steps, minimum=1, what="the output steps of a trajectory")
        x0, p = self.state(x0), self.params(p)
        n_steps = int(n_steps)
        integ = _grid_integrator(self, n_steps)
        xs = np.asarray(integ(x0=x0, p=np.concatenate([p, [float(duration)]]))["xf"])
        return np.vstack([x0.reshape(1, -1), xs.reshape(self.n, n_steps).T])

    def trajectories(self, X0, p, duration: float, n_steps: int) -> np.ndarray:
        """:meth:`trajectory` from each row of ``X0`` (shape ``(m, n)``), one mapped call.

        Returns
        -------
        numpy.ndarray
            Shape ``(m, n_steps + 1, n)``.
        """
        check_int("n_steps", n_steps, minimum=1, what="the output steps of a trajectory")
        X0 = np.asarray(X0, dtype=float).reshape(-1, self.n)
        p = self.params(p)
        m, n_steps = X0.shape[0], int(n_steps)
        key = (m, n_steps)
        if key not in self._grid_map:
            self._grid_map[key] = _grid_integrator(self, n_steps).map(m)
        q = np.repeat(np.concatenate([p, [float(duration)]]).reshape(-1, 1), m, axis=1)
        xs = np.asarray(self._grid_map[key](x0=X0.T, p=q)["xf"])  # n x (n_steps m)
        xs = xs.reshape(self.n, m, n_steps).transpose(1, 2, 0)
        return np.concatenate([X0[:, None, :], xs], axis=1)


def _grid_integrator(fm: FlowMap, n_steps: int) -> ca.Function:
    if n_steps not in fm._grid:
        grid = np.linspace(0.0, 1.0, n_steps + 1)[1:]
        fm._grid[n_steps] = ca.integrator(
            f"{fm.vector_field.name()}_grid{n_steps}",
            "cvodes",
            fm._dae(),
            0.0,
            grid,
            fm.options.casadi_options(),
        )
    return fm._grid[n_steps]


def _vector(name: str, value, size: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            name,
            f"{name} must be a vector of {size} numbers (got {value!r}); {name} is {what}",
            value,
        ) from None
    if arr.size != size or arr.ndim > 2 or (arr.ndim == 2 and 1 not in arr.shape):
        raise ParameterError(
            name,
            f"{name} must have {size} entries (got shape {arr.shape}); {name} is {what}",
            value,
        )
    arr = arr.ravel()
    if not np.all(np.isfinite(arr)):
        raise ParameterError(
            name, f"{name} must be finite (got {arr.tolist()}); {name} is {what}", value
        )
    return arr
