"""Moving-horizon estimation (MHE) on the shared state-space model, with CasADi.

Beyond the dissertation (which filters on a grid, §5.2): over the last ``N``
nodes of the estimator's time line the MHE finds the maximum a-posteriori
state trajectory ``x_0 .. x_{L-1}`` (``L <= N`` nodes; a node per ``predict``,
carrying the measurement assimilated there, if any) by minimising one half
of the sum of squares of the whitened residuals

* arrival:      ``L_P^-1 rho(x_0 - xbar)``, the Gaussian ``N(xbar, P)`` carried forward;
* process:      ``L_Q^-1 rho(x_{j+1} - f_j(x_j))`` with ``Q = model.process_noise(dt_j)`` and
  ``f_j`` the model's exact translation ``x + s(u_j, dt_j)`` (Eq. 5.26 and the
  foil's known motion for the vortex street), or a CasADi transition;
* measurement:  ``M_j (z_j - h(x_j, p_j))``, ``h`` the model's CasADi measurement
  Function (the pressure differences of Eqs. 5.18-5.20 with their exact AD
  Jacobian), ``M_j`` the inverse Cholesky factor of ``R`` restricted to the
  channels used at node ``j`` (zero for NaN or gated channels);

subject to the prior box on the non-periodic components (bounds, not
penalties).  ``rho`` is the identity on ordinary components and the wrapped
residual ``rho(d) = (P / pi) sin(pi d / P)`` on a component of period ``P``
(the street phase ``phi``): ``d + O(d^3)``, smooth, and periodic, so an arrival
mean on the other side of ``+-pi`` costs what it should.

Solver (``MHEOptions.solver``): CasADi's ``sqpmethod`` with the ``qrqp`` QP
solver and the Gauss--Newton Hessian ``J^T J`` of the residuals (default; a
least-squares problem needs no second derivatives of ``h``, and the SQP has a
small fixed cost per iteration), or IPOPT with the same Hessian.  Each solve is
warm-started from the previous solution shifted by one node, the new node
predicted through the transition.

Arrival cost (our choice, documented): when node 0 leaves the window its
Gaussian ``N(xbar, P)`` is updated with its measurement by an extended-Kalman
step linearised at the window's current (smoothed) estimate of ``x_0``, then
carried to node 1 through the transition (``F = I`` for a translation) plus
``Q``.  On a linear-Gaussian model this is the Kalman filter's own recursion,
so the MHE equals the Kalman filter for every ``N``
(``tests/test_estimation_mhe.py``).

Covariance: the last node's block of ``(J^T J)^-1`` at the solution (the
Laplace approximation of the window posterior; exact for a linear-Gaussian
model).

Failure handling: a solve whose status is not success is never used.  Every
status is counted in ``counters.solver_status``; the fallback taken is
counted in ``counters.fallbacks``: ``"prediction"`` (keep the warm start, i.e.
the previous solution carried forward; the measurement stays in the window
for the next solve) or, after ``max_consecutive_failures`` failures in a row,
``"restart"`` (re-initialise the window from the arrival mean carried
forward).

Started from the prior's centre the MHE is a local method on a multimodal
posterior (the street is periodic in ``phi`` and a close weak vortex reads like
a far strong one, §5.5.2); :class:`GridStartedMHE` runs a global estimator
(the grid filter) until its posterior is concentrated and hands over to the
MHE with the grid's mode and covariance as the arrival cost.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import casadi as ca
import numpy as np
from scipy.stats import norm

from workbench.params import ParameterError, check_choice, check_int, check_positive, check_spd

from .protocol import FilterCounters, ScreenedFilter, StateEstimate
from .statespace import StateSpaceModel, wrap_periodic

__all__ = ["MHEOptions", "SymbolicModel", "MHECounters", "MovingHorizonEstimator",
           "GridStartedMHE", "vortex_street_symbolic", "SOLVERS", "DEFAULT_HORIZON"]

#: Window length in nodes: about 1 s at the 20 Hz of §5.5.1.
DEFAULT_HORIZON = 20
#: Nonlinear-programming solvers of the window problem.
SOLVERS = ("sqpmethod", "ipopt")
#: Smallest variance used to scale a state in the window NLP (units of the state squared).
_SCALE_FLOOR = 1e-24
#: A scaled variable this close to its bound counts as active in the certificate.
_BOUND_MARGIN = 1e-9
#: Two-sided normal quantile of the reported 95% intervals.
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class MHEOptions:
    """Numerical settings of the moving-horizon estimator.

    Parameters
    ----------
    horizon : int
        ``N``, nodes in the window (default 20: 1 s at 20 Hz).
    solver : {"sqpmethod", "ipopt"}
        CasADi SQP with ``qrqp`` and the Gauss--Newton Hessian (default), or
        IPOPT with the same Hessian.
    max_iter : int
        Iteration cap of one solve (warm-started solves need 2-6).
    tol : float
        Stationarity tolerance of the solver: the infinity norm of the
        Lagrangian gradient in variables scaled by the predicted posterior
        standard deviation (the cost is one half of a sum of squares of
        unit-variance residuals, so 1e-4 is a hundredth of a percent of a
        standard deviation along a well-determined direction).
    decrement_tol : float
        Convergence certificate of a solve: the Gauss--Newton decrement
        ``g_F^T (J^T J)_FF^-1 g_F`` over the variables off their bounds (twice
        the cost reduction a further full step would bring, in units of the
        unit-variance residuals' half sum of squares), which does not depend
        on the scaling.  A solve is used only when it holds, whatever the
        solver's own status (a status other than success that passes it is
        counted as the ``"certified"`` fallback).  ``sqrt(decrement)`` is the
        distance to the window's optimum in posterior standard deviations:
        1e-4 keeps it within 1% of one.
    max_consecutive_failures : int
        Failed solves in a row after which the window is re-initialised from
        the arrival mean (``"restart"`` fallback).
    credible_mass : float
        Mass of the reported Gaussian intervals (0.95).
    """

    horizon: int = DEFAULT_HORIZON
    solver: str = "sqpmethod"
    max_iter: int = 30
    tol: float = 1e-4
    decrement_tol: float = 1e-4
    max_consecutive_failures: int = 3
    credible_mass: float = 0.95

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, minimum=1, what="nodes in the MHE window")
        check_choice("solver", self.solver, SOLVERS, what="the MHE's NLP solver")
        check_int("max_iter", self.max_iter, minimum=1, what="iterations per MHE solve")
        check_positive("tol", self.tol, what="stationarity tolerance of the MHE solve")
        check_positive("decrement_tol", self.decrement_tol,
                       what="Gauss-Newton decrement that certifies an MHE solve")
        check_int("max_consecutive_failures", self.max_consecutive_failures, minimum=1,
                  what="failed solves before the window is re-initialised")
        if not 0.0 < self.credible_mass < 1.0:
            raise ParameterError("credible_mass", f"credible_mass must be in (0, 1) "
                                 f"(got {self.credible_mass!r})", self.credible_mass)


@dataclass(frozen=True, eq=False)
class SymbolicModel:
    """The CasADi parts of a :class:`StateSpaceModel` that the MHE needs.

    Parameters
    ----------
    measurement : casadi.Function
        ``h(x[n]) -> z[m]`` or ``h(x[n], p[k]) -> z[m]``, the same map as the
        model's ``measurement`` (its exact derivatives come from CasADi's AD).
    measurement_parameters : callable ``u -> p[k]``, optional
        The numeric parameter of ``h`` for the input ``u`` in effect at the
        measurement (the angle of attack for the vortex street).  Required
        when ``h`` takes two inputs.
    transition : casadi.Function, optional
        ``f(x[n], q[l]) -> x'[n]`` for a model without ``translation``; the
        MHE then uses it instead of the exact translation.
    transition_parameters : callable ``(u, dt) -> q[l]``, optional
        Its numeric parameter for the step ``(u, dt)``.
    """

    measurement: ca.Function
    measurement_parameters: Callable[[Any], np.ndarray] | None = None
    transition: ca.Function | None = None
    transition_parameters: Callable[[Any, float], np.ndarray] | None = None

    def __post_init__(self) -> None:
        h = self.measurement
        if not isinstance(h, ca.Function) or h.n_in() not in (1, 2) or h.n_out() < 1:
            raise ParameterError("measurement", "measurement must be a casadi.Function "
                                 "h(x) -> z or h(x, p) -> z")
        if h.n_in() == 2 and self.measurement_parameters is None:
            raise ParameterError("measurement_parameters", "measurement takes a parameter p; "
                                 "give measurement_parameters: u -> p")
        f = self.transition
        if f is not None:
            if not isinstance(f, ca.Function) or f.n_in() not in (1, 2):
                raise ParameterError("transition", "transition must be a casadi.Function "
                                     "f(x) -> x' or f(x, q) -> x'")
            if f.n_in() == 2 and self.transition_parameters is None:
                raise ParameterError("transition_parameters", "transition takes a parameter q; "
                                     "give transition_parameters: (u, dt) -> q")

    @classmethod
    def of_model(cls, model: StateSpaceModel) -> "SymbolicModel":
        """From the model's ``casadi_measurement`` ``(Function (x, p) -> z, u -> p)``."""
        cm = getattr(model, "casadi_measurement", None)
        if cm is None:
            raise ParameterError("symbolic", "the model has no casadi_measurement; give the MHE a "
                                 "SymbolicModel (the CasADi measurement Function h(x[, p]) -> z)")
        return _symbolic_of(cm[0], cm[1])

    @property
    def n_states(self) -> int:
        return self.measurement.size1_in(0)

    @property
    def n_measurement_parameters(self) -> int:
        return self.measurement.size1_in(1) if self.measurement.n_in() == 2 else 0

    @property
    def n_transition_parameters(self) -> int:
        f = self.transition
        return 0 if f is None or f.n_in() == 1 else f.size1_in(1)

    def h_parameters(self, u: Any) -> np.ndarray:
        if self.n_measurement_parameters == 0:
            return np.zeros(0)
        return np.asarray(self.measurement_parameters(u), float).reshape(-1)

    def f_parameters(self, u: Any, dt: float) -> np.ndarray:
        if self.n_transition_parameters == 0:
            return np.zeros(0)
        return np.asarray(self.transition_parameters(u, dt), float).reshape(-1)


@lru_cache(maxsize=8)
def vortex_street_symbolic(flow) -> SymbolicModel:
    """The vortex street's CasADi measurement ``H(x, alpha)`` (Eqs. 5.18-5.20).

    ``flow`` is the :class:`workbench.flow.FoilInStreet` of the model; the
    parameter of ``H`` is the angle of attack ``u.alpha`` in effect at the
    measurement (:class:`~workbench.estimation.vortex_street.FoilInput`).
    """
    return SymbolicModel(flow.measurement_function(), _alpha_of)


def _alpha_of(u) -> np.ndarray:
    return np.array([float(u.alpha)])


@lru_cache(maxsize=32)
def _symbolic_of(h, parameters) -> SymbolicModel:
    """One SymbolicModel per (Function, parameter map): the window NLPs are cached on it."""
    return SymbolicModel(h, parameters if h.n_in() == 2 else None)


@dataclass
class MHECounters(FilterCounters):
    """Filter counters plus what the window solves did."""

    n_solves: int = 0
    n_solver_success: int = 0
    n_iterations: int = 0
    solver_status: dict[str, int] = field(default_factory=dict)  #: every status seen, with its count
    fallbacks: dict[str, int] = field(default_factory=dict)      #: fallback taken on each failure
    solve_seconds: float = 0.0


# --------------------------------------------------------------------------- the window NLP
@dataclass(frozen=True, eq=False)
class _WindowProblem:
    """The window NLP, built once per (model parts, horizon, options)."""

    solver: ca.Function
    gn: ca.Function          # (xi, p) -> (J^T J, J^T r)  (scaled variables)
    n_params: int


def _wrap_residual(d, periods):
    parts = []
    for i, per in enumerate(periods):
        parts.append(d[i] if per is None else (per / math.pi) * ca.sin(math.pi * d[i] / per))
    return ca.vertcat(*parts)


@lru_cache(maxsize=64)
def _window_problem(sym: SymbolicModel, periods: tuple, m: int, N: int, translation: bool,
                    options: MHEOptions) -> _WindowProblem:
    """The window NLP for up to ``N`` nodes, built once.

    A window of ``L < N`` nodes (while it fills) occupies the last ``L`` slots;
    the first ``N - L`` slots are inactive: each is pinned to a given value by
    a unit residual and linked to nothing, and the arrival cost sits on the
    first active slot (one-hot ``a``).  The active and inactive variables are
    then decoupled, so the solution and the covariance of the active nodes
    are those of an ``L``-node problem, with one build.
    """
    n = len(periods)
    kh, kf = sym.n_measurement_parameters, sym.n_transition_parameters
    xi = ca.SX.sym("xi", n, N)
    scale = ca.SX.sym("scale", n)
    xbar = ca.SX.sym("xbar", n)
    LPi = ca.SX.sym("LPi", n, n)
    Z = ca.SX.sym("z", m, N)
    M = ca.SX.sym("M", m, m * N)
    Ph = ca.SX.sym("ph", kh, N)
    Wm = ca.SX.sym("w", N)          # 1 at nodes with a measurement (h is not evaluated elsewhere)
    arrival = ca.SX.sym("a", N)     # one-hot: the first active slot
    pin = ca.SX.sym("pin", N)       # 1 at inactive slots
    xi_pin = ca.SX.sym("xi_pin", n, N)
    link = ca.SX.sym("link", N - 1) if N > 1 else ca.SX.sym("link", 0)
    X = ca.diag(scale) @ xi
    h = _cse_measurement(sym).map(N)
    H = h(X, Ph) if kh else h(X)
    res = []
    for j in range(N):
        res.append(ca.if_else(arrival[j], LPi @ _wrap_residual(X[:, j] - xbar, periods),
                              ca.SX.zeros(n)))
        res.append(pin[j] * (xi[:, j] - xi_pin[:, j]))
    params = [scale, xbar, ca.vec(LPi), ca.vec(Z), ca.vec(M), ca.vec(Ph), Wm, arrival, pin,
              ca.vec(xi_pin), link]
    if N > 1:
        LQi = ca.SX.sym("LQi", n, n * (N - 1))
        if translation:
            S = ca.SX.sym("s", n, N - 1)
            pred = X[:, :-1] + S
            params += [ca.vec(S)]
        else:
            Pf = ca.SX.sym("pf", kf, N - 1)
            f = sym.transition.map(N - 1)
            pred = f(X[:, :-1], Pf) if kf else f(X[:, :-1])
            params += [ca.vec(Pf)]
        params += [ca.vec(LQi)]
        for j in range(N - 1):
            r_w = LQi[:, j * n:(j + 1) * n] @ _wrap_residual(X[:, j + 1] - pred[:, j], periods)
            res.append(ca.if_else(link[j], r_w, ca.SX.zeros(n)))
    for j in range(N):
        res.append(ca.if_else(Wm[j], M[:, j * m:(j + 1) * m] @ (Z[:, j] - H[:, j]), ca.SX.zeros(m)))
    r = ca.vertcat(*res)
    x = ca.vec(xi)
    p = ca.vertcat(*params)
    J = ca.cse(ca.jacobian(r, x))
    JtJ = ca.cse(J.T @ J)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", 0)
    hess = lam_f * JtJ
    nlp = {"x": x, "p": p, "f": 0.5 * ca.sumsqr(r)}
    if options.solver == "sqpmethod":
        hess_fn = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                              ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        opts = {"expand": True, "hess_lag": hess_fn, "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False,
                                  "error_on_fail": False},
                "print_header": False, "print_iteration": False, "print_status": False,
                "print_time": False, "max_iter": options.max_iter,
                "tol_du": options.tol, "tol_pr": options.tol, "error_on_fail": False}
        solver = ca.nlpsol(f"mhe_{N}", "sqpmethod", nlp, opts)
    else:
        hess_fn = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(hess)],
                              ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        opts = {"expand": True, "hess_lag": hess_fn, "print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "tol": options.tol,
                          "max_iter": options.max_iter, "warm_start_init_point": "yes",
                          "mu_init": 1e-4}}
        solver = ca.nlpsol(f"mhe_{N}", "ipopt", nlp, opts)
    gn = ca.Function("gauss_newton", [x, p], [JtJ, J.T @ r], ["xi", "p"], ["JtJ", "g"])
    return _WindowProblem(solver, gn, int(p.numel()))


def _cse_measurement(sym: SymbolicModel) -> ca.Function:
    """The measurement with common subexpressions eliminated (``casadi.cse``)."""
    h = sym.measurement
    x = ca.SX.sym("x", sym.n_states)
    if sym.n_measurement_parameters:
        p = ca.SX.sym("p", sym.n_measurement_parameters)
        return ca.Function("h_cse", [x, p], [ca.cse(h(x, p))])
    return ca.Function("h_cse", [x], [ca.cse(h(x))])


def _inv_chol(A: np.ndarray) -> np.ndarray:
    """``L^-1`` for ``A = L L^T`` (whitening: ``|L^-1 d|^2 = d^T A^-1 d``)."""
    # numpy, not scipy.linalg.solve_triangular: on 2-3 dimensional matrices the latter
    # costs milliseconds on a loaded machine (BLAS threading), numpy microseconds
    return np.linalg.inv(np.linalg.cholesky(0.5 * (A + A.T)))


@dataclass
class _Node:
    """One time of the window: the estimate there and the data attached to it."""

    x: np.ndarray                     # current estimate (solution or prediction), unwrapped
    z: np.ndarray | None = None       # measurement (NaN where unused)
    used: np.ndarray | None = None    # channels assimilated
    ph: np.ndarray | None = None      # measurement parameter
    # link to the next node (set by the predict that created it)
    s: np.ndarray | None = None       # translation, or None
    pf: np.ndarray | None = None      # transition parameter, or None
    Q: np.ndarray | None = None
    LQi: np.ndarray | None = None     # inverse Cholesky factor of Q
    M: np.ndarray | None = None       # whitening of the used channels (zero rows/columns elsewhere)


class MovingHorizonEstimator(ScreenedFilter):
    """Moving-horizon estimator implementing the estimator protocol.

    Parameters
    ----------
    model : StateSpaceModel
        Its ``translation`` is used when present (exact); else ``symbolic``
        must give a CasADi ``transition``.
    x0 : array (n,)
        Mean of the Gaussian prior of the first node (the arrival cost).
    P0 : array (n, n)
        Its covariance (SPD).
    symbolic : SymbolicModel, optional
        The CasADi measurement (and transition) of ``model``; default
        :meth:`SymbolicModel.of_model` (the model's ``casadi_measurement``).
    lower, upper : array (n,), optional
        Box bounds of the states (the prior box); ignored on periodic
        components, ``+-inf`` for none.
    options : MHEOptions
    gate_sigma, max_consecutive_rejections
        Measurement screening (see ``ScreenedFilter``).

    Examples
    --------
    A random walk observed directly: the MHE is the Kalman filter.

    >>> import casadi as ca, numpy as np
    >>> from workbench.estimation import LinearGaussianSystem
    >>> sys1 = LinearGaussianSystem(A=[[0.0]], B=[[1.0]], H=[[1.0]], R=[[0.1]], q=[0.01])
    >>> x = ca.SX.sym("x")
    >>> mhe = MovingHorizonEstimator(sys1.model(), [0.0], [[1.0]],
    ...                              SymbolicModel(ca.Function("h", [x], [x])), gate_sigma=None)
    >>> mhe.predict([0.0], 1.0); _ = mhe.update(np.array([0.5]))
    >>> round(float(mhe.estimate().mean[0]), 6)   # 0.5 * 1.01 / (1.01 + 0.1)
    0.454955
    """

    def __init__(self, model: StateSpaceModel, x0, P0, symbolic: SymbolicModel | None = None, *,
                 lower=None, upper=None, options: MHEOptions = MHEOptions(),
                 gate_sigma: float | None = None, max_consecutive_rejections: int = 10) -> None:
        super().__init__(model, gate_sigma=gate_sigma,
                         max_consecutive_rejections=max_consecutive_rejections)
        if symbolic is None:
            symbolic = SymbolicModel.of_model(model)
        if not isinstance(symbolic, SymbolicModel):
            raise ParameterError("symbolic", f"symbolic must be a SymbolicModel "
                                 f"(got {type(symbolic).__name__})")
        if not isinstance(options, MHEOptions):
            raise ParameterError("options", f"options must be MHEOptions (got {type(options).__name__})")
        n, m = model.n_states, model.n_measurements
        if symbolic.n_states != n or symbolic.measurement.size1_out(0) != m:
            raise ParameterError("symbolic", f"symbolic measurement must map {n} states to {m} "
                                 f"channels (got {symbolic.n_states} -> "
                                 f"{symbolic.measurement.size1_out(0)})")
        if model.translation is None and symbolic.transition is None:
            raise ParameterError("symbolic", "the model has no translation; give the MHE a CasADi "
                                 "transition in SymbolicModel(transition=...)")
        x0 = np.asarray(x0, float).reshape(-1)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ParameterError("x0", f"x0 must be {n} finite numbers (got {x0.tolist()})")
        P0 = np.atleast_2d(np.asarray(P0, float))
        check_spd("P0", P0, what="covariance of the MHE's initial arrival cost")
        if P0.shape != (n, n):
            raise ParameterError("P0", f"P0 must be {n}x{n} (got {P0.shape})")
        self.lower = self._bound("lower", lower, -np.inf)
        self.upper = self._bound("upper", upper, np.inf)
        if np.any(self.lower >= self.upper):
            raise ParameterError("lower", f"lower must be < upper on every state "
                                 f"(got {self.lower.tolist()} and {self.upper.tolist()})")
        self.symbolic = symbolic
        self.options = options
        self.counters = MHECounters(channel_gated=[0] * m)
        self._translation = model.translation is not None
        self._periods = tuple(model.periods)
        self._scale = np.sqrt(np.diag(P0))
        self._Mfull = _inv_chol(model.R)
        self._xbar = model.wrap(x0)
        self._Pbar = 0.5 * (P0 + P0.T)
        self._nodes: list[_Node] = [_Node(self._xbar.copy())]
        self._cov_last = self._Pbar.copy()
        self._failures_in_a_row = 0
        self.last_status = "none"
        self.last_decrement = math.nan

    def _bound(self, name, value, default) -> np.ndarray:
        n = self.model.n_states
        b = np.full(n, default) if value is None else np.asarray(value, float).reshape(-1)
        if b.shape != (n,) or np.any(np.isnan(b)):
            raise ParameterError(name, f"{name} must be {n} numbers or None (got {value!r})")
        b = b.copy()
        b[self.model.periodic] = default
        return b

    # -- time line ------------------------------------------------------------
    @property
    def window_length(self) -> int:
        """Nodes currently in the window (grows to ``options.horizon``)."""
        return len(self._nodes)

    def _step(self, x: np.ndarray, node: _Node) -> np.ndarray:
        """Transition of ``x`` over the link leaving ``node`` (numeric)."""
        if node.s is not None:
            return x + node.s
        f = self.symbolic.transition
        out = f(x, node.pf) if self.symbolic.n_transition_parameters else f(x)
        return np.asarray(out, float).reshape(-1)

    def _step_jacobian(self, x: np.ndarray, node: _Node) -> np.ndarray:
        n = self.model.n_states
        if node.s is not None:
            return np.eye(n)
        xs = ca.SX.sym("x", n)
        f = self.symbolic.transition
        y = f(xs, node.pf) if self.symbolic.n_transition_parameters else f(xs)
        return np.asarray(ca.Function("F", [xs], [ca.jacobian(y, xs)])(x), float)

    def predict(self, u: Any, dt: float) -> None:
        """Add a node ``dt`` after the last one (input ``u`` held); slide the window if full."""
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        last = self._nodes[-1]
        if self._translation:
            last.s = np.asarray(self.model.translation(u, dt), float).reshape(-1)
        else:
            last.pf = self.symbolic.f_parameters(u, dt)
        last.Q = np.asarray(self.model.process_cov(dt), float)
        last.LQi = _inv_chol(last.Q)
        F = self._step_jacobian(last.x, last)
        self._nodes.append(_Node(self._step(last.x, last)))
        self._cov_last = F @ self._cov_last @ F.T + last.Q
        while len(self._nodes) > self.options.horizon:
            self._drop_first()

    def _drop_first(self) -> None:
        """Carry the arrival cost from node 0 to node 1 (EKF step at the smoothed x_0)."""
        node = self._nodes.pop(0)
        xbar, P = self._xbar.copy(), self._Pbar
        if node.z is not None and node.used is not None and node.used.any():
            u = node.used
            hj = self._h_and_jacobian(node.x, node.ph)
            Hx = hj[1][u]
            zhat = hj[0][u] + Hx @ self.model.residual(xbar, node.x)
            S = Hx @ P @ Hx.T + self.model.R[np.ix_(u, u)]
            K = np.linalg.solve(S, Hx @ P).T
            xbar = xbar + K @ (node.z[u] - zhat)
            IKH = np.eye(len(xbar)) - K @ Hx
            P = IKH @ P @ IKH.T + K @ self.model.R[np.ix_(u, u)] @ K.T   # Joseph form
        F = self._step_jacobian(node.x, node)
        # the EKF prediction f(x+), x+ taken on the branch of phi of the smoothed x_0
        self._xbar = self._step(node.x + self.model.residual(xbar, node.x), node)
        self._Pbar = 0.5 * ((F @ P @ F.T + node.Q) + (F @ P @ F.T + node.Q).T)

    def _h_and_jacobian(self, x: np.ndarray, ph) -> tuple[np.ndarray, np.ndarray]:
        fn = _h_jacobian(self.symbolic)
        out = fn(x, ph) if self.symbolic.n_measurement_parameters else fn(x)
        return np.asarray(out[0], float).reshape(-1), np.asarray(out[1], float)

    # -- measurement screening hooks -----------------------------------------
    def _predictive_mixture(self, u: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Gaussian: ``h`` at the predicted node and ``diag(H_x P H_x^T) + diag(R)``."""
        zhat, Hx = self._h_and_jacobian(self._nodes[-1].x, self.symbolic.h_parameters(u))
        var = np.einsum("ij,jk,ik->i", Hx, self._cov_last, Hx) + np.diag(self.model.R)
        return np.ones(1), zhat[None], var[None]

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        node = self._nodes[-1]
        node.z = np.where(used, z, 0.0)
        node.used = used.copy()
        node.ph = self.symbolic.h_parameters(u)
        if used.all():
            node.M = self._Mfull
        else:
            node.M = np.zeros_like(self._Mfull)
            node.M[np.ix_(used, used)] = _inv_chol(self.model.R[np.ix_(used, used)])
        self._solve()

    # -- the window solve ----------------------------------------------------
    def _parameters(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """NLP parameters, start and bounds: the L nodes in the last L of N slots."""
        n, m = self.model.n_states, self.model.n_measurements
        nodes = self._nodes
        N, L = self.options.horizon, len(nodes)
        off = N - L
        # keep the arrival mean on the branch of phi of the window's first node
        xbar = nodes[0].x + self.model.residual(self._xbar, nodes[0].x)
        Z = np.zeros((m, N))
        M = np.zeros((m, m * N))
        kh = self.symbolic.n_measurement_parameters
        Ph = np.zeros((kh, N))
        W = np.zeros(N)
        for i, nd in enumerate(nodes):
            j = off + i
            if nd.z is not None and nd.used.any():
                W[j] = 1.0
                Z[:, j] = nd.z
                M[:, j * m:(j + 1) * m] = nd.M
                Ph[:, j] = nd.ph
        arrival, pin = np.zeros(N), np.zeros(N)
        arrival[off] = 1.0
        pin[:off] = 1.0
        X0 = np.vstack([np.tile(nodes[0].x, (off, 1)), [nd.x for nd in nodes]]) / self._scale
        link = np.zeros(max(N - 1, 0))
        link[off:] = 1.0
        parts = [self._scale, xbar, _inv_chol(self._Pbar).ravel(order="F"), Z.ravel(order="F"),
                 M.ravel(order="F"), Ph.ravel(order="F"), W, arrival, pin, X0.T.ravel(order="F"),
                 link]
        if N > 1:
            links = [None] * off + nodes[:-1]
            if self._translation:
                parts.append(np.column_stack([np.zeros(n) if nd is None else nd.s
                                              for nd in links]).ravel(order="F"))
            else:
                kf = self.symbolic.n_transition_parameters
                parts.append(np.column_stack([np.zeros(kf) if nd is None else nd.pf
                                              for nd in links]).ravel(order="F")
                             if kf else np.zeros(0))
            parts.append(np.hstack([np.zeros((n, n)) if nd is None else nd.LQi
                                    for nd in links]).ravel(order="F"))
        p = np.concatenate(parts)
        x0 = X0.ravel()
        lb = np.tile(self.lower / self._scale, N)
        ub = np.tile(self.upper / self._scale, N)
        return p, x0, lb, ub

    def _solve(self) -> None:
        L, N = len(self._nodes), self.options.horizon
        prob = _window_problem(self.symbolic, self._periods, self.model.n_measurements, N,
                               self._translation, self.options)
        # scaled variables in units of the predicted posterior sd: the Gauss-Newton
        # Hessian is then near unit diagonal and the solver's tolerances mean the same
        # for a sharp and a vague posterior
        self._scale = np.sqrt(np.maximum(np.diag(self._cov_last), _SCALE_FLOOR))
        p, x0, lb, ub = self._parameters()
        tic = time.perf_counter()
        try:
            sol = prob.solver(x0=x0, p=p, lbx=lb, ubx=ub)
            stats = prob.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            xi = np.asarray(sol["x"], float).reshape(-1)
            self.counters.n_iterations += int(stats.get("iter_count", 0))
        except RuntimeError as exc:  # an evaluation error the solver did not absorb
            status, xi = f"error: {str(exc).splitlines()[-1][:80]}", x0
        self.counters.solve_seconds += time.perf_counter() - tic
        self.counters.n_solves += 1
        self.counters.solver_status[status] = self.counters.solver_status.get(status, 0) + 1
        self.last_status = status
        cov = None
        if np.all(np.isfinite(xi)):
            A, g = (np.asarray(v, float) for v in prob.gn(xi, p))
            free = (xi > lb + _BOUND_MARGIN) & (xi < ub - _BOUND_MARGIN)
            self.last_decrement = _gauss_newton_decrement(A, g.ravel(), free)
            if self.last_decrement <= self.options.decrement_tol:
                cov = self._last_block_inverse(A)
        else:
            self.last_decrement = math.inf
        if cov is None:
            self._fallback()
            return
        if status != "Solve_Succeeded":
            self._count("fallbacks", "certified")
        self.counters.n_solver_success += status == "Solve_Succeeded"
        self._failures_in_a_row = 0
        X = xi.reshape(N, -1)[N - L:] * self._scale
        for nd, x in zip(self._nodes, X):
            nd.x = x
        self._cov_last = cov

    def _count(self, field_name: str, key: str) -> None:
        d = getattr(self.counters, field_name)
        d[key] = d.get(key, 0) + 1

    def _last_block_inverse(self, A: np.ndarray) -> np.ndarray | None:
        """Last node's block of ``D (J^T J)^-1 D`` or None if ``J^T J`` is singular."""
        n = self.model.n_states
        try:
            C = np.linalg.cholesky(0.5 * (A + A.T))
        except np.linalg.LinAlgError:
            return None
        # last block of A^-1 = (C C^T)^-1: solve with the last n unit vectors
        E = np.zeros((A.shape[0], n))
        E[-n:] = np.eye(n)
        blk = np.linalg.solve(C.T, np.linalg.solve(C, E))[-n:]
        if not np.all(np.isfinite(blk)):
            return None
        D = np.diag(self._scale)
        return D @ (0.5 * (blk + blk.T)) @ D

    def _fallback(self) -> None:
        self._failures_in_a_row += 1
        if self._failures_in_a_row >= self.options.max_consecutive_failures:
            kind = "restart"
            x = self._nodes[0].x + self.model.residual(self._xbar, self._nodes[0].x)
            self._nodes[0].x = x
            P = self._Pbar
            for a, b in zip(self._nodes[:-1], self._nodes[1:]):
                F = self._step_jacobian(a.x, a)
                b.x = self._step(a.x, a)
                P = F @ P @ F.T + a.Q
            self._cov_last = P
            self._failures_in_a_row = 0
        else:
            kind = "prediction"
        self._count("fallbacks", kind)

    # -- estimate --------------------------------------------------------------
    def trajectory(self) -> np.ndarray:
        """The window's current state estimates, (L, n), phi unwrapped along the window."""
        return np.array([nd.x for nd in self._nodes])

    def estimate(self) -> StateEstimate:
        """The last node: MAP of the window (mean = mode) and its Laplace covariance."""
        x = self.model.wrap(self._nodes[-1].x)
        P = 0.5 * (self._cov_last + self._cov_last.T)
        k = _Z95 if self.options.credible_mass == 0.95 else float(
            norm.ppf(0.5 + 0.5 * self.options.credible_mass))
        s = np.sqrt(np.clip(np.diag(P), 0.0, None))
        lo = wrap_periodic(x - k * s, self.model.periods)
        hi = wrap_periodic(x + k * s, self.model.periods)
        for i, per in enumerate(self.model.periods):
            if per is not None and 2 * k * s[i] >= per:
                lo[i], hi[i] = -0.5 * per, 0.5 * per - 1e-12
        return StateEstimate(mean=x, cov=P, mode=x.copy(), lower=lo, upper=hi)


def _gauss_newton_decrement(A: np.ndarray, g: np.ndarray, free: np.ndarray) -> float:
    """``g_F^T A_FF^-1 g_F`` (inf if ``A_FF`` is not positive definite)."""
    if not free.any():
        return 0.0
    Af, gf = A[np.ix_(free, free)], g[free]
    try:
        C = np.linalg.cholesky(0.5 * (Af + Af.T))
    except np.linalg.LinAlgError:
        return math.inf
    w = np.linalg.solve(C, gf)
    return float(w @ w)


@lru_cache(maxsize=8)
def _h_jacobian(sym: SymbolicModel) -> ca.Function:
    h = sym.measurement
    x = ca.SX.sym("x", sym.n_states)
    if sym.n_measurement_parameters:
        p = ca.SX.sym("p", sym.n_measurement_parameters)
        z = h(x, p)
        return ca.Function("h_jac", [x, p], [z, ca.jacobian(z, x)])
    z = h(x)
    return ca.Function("h_jac", [x], [z, ca.jacobian(z, x)])


class GridStartedMHE:
    """A global estimator until its posterior is concentrated, then the MHE.

    The initialiser (the grid filter from the uniform prior, §5.2.2) runs
    alone until ``sd_i <= handover_sd_i`` on every state (its covariance is
    that of one mode), then an MHE is built from its mode and covariance by
    ``make_mhe(x0, P0)`` and takes over; the initialiser is dropped.  Before
    the handover ``estimate()`` is the initialiser's.

    Parameters
    ----------
    initialiser : Estimator
        The global estimator (e.g. ``GridBayesFilter``).
    make_mhe : callable ``(x0, P0) -> MovingHorizonEstimator``
    handover_sd : array (n,)
        Standard deviations below which the posterior counts as one mode.
    """

    def __init__(self, initialiser, make_mhe: Callable[[np.ndarray, np.ndarray], MovingHorizonEstimator],
                 handover_sd) -> None:
        self.model = initialiser.model
        self.initialiser = initialiser
        self._make_mhe = make_mhe
        sd = np.asarray(handover_sd, float).reshape(-1)
        if sd.shape != (self.model.n_states,) or not np.all(sd > 0):
            raise ParameterError("handover_sd", f"handover_sd must be {self.model.n_states} "
                                 f"positive standard deviations (got {handover_sd!r})")
        self.handover_sd = sd
        self.mhe: MovingHorizonEstimator | None = None
        self.handover_step: int | None = None
        self._init_counters = initialiser.counters

    @property
    def active(self):
        """The estimator currently in charge."""
        return self.initialiser if self.mhe is None else self.mhe

    @property
    def counters(self) -> MHECounters:
        """The initialiser's counts up to the handover plus the MHE's after it."""
        if self.mhe is None:
            c = MHECounters(**self._init_counters.to_dict())
            return c
        a, b = self._init_counters.to_dict(), self.mhe.counters.to_dict()
        out = {}
        for k, v in b.items():
            w = a.get(k)
            if isinstance(v, int) and isinstance(w, int):
                out[k] = v + w
            elif isinstance(v, list) and isinstance(w, list):
                out[k] = [x + y for x, y in zip(v, w)]
            else:
                out[k] = v
        return MHECounters(**out)

    def predict(self, u: Any, dt: float) -> None:
        self.active.predict(u, dt)

    def update(self, z: np.ndarray, u: Any = None):
        out = self.active.update(z, u=u)
        if self.mhe is None:
            est = self.initialiser.estimate()
            sd = np.sqrt(np.clip(np.diag(est.cov), 0.0, None))
            if np.all(sd <= self.handover_sd):
                self.mhe = self._make_mhe(est.mode, est.cov)
                self.mhe._u_last = self.initialiser._u_last
                self.handover_step = self._init_counters.n_update
                self.initialiser = _Finished(self.initialiser)
        return out

    def estimate(self) -> StateEstimate:
        return self.active.estimate()


class _Finished:
    """Stand-in for a handed-over initialiser: keeps its model and counters only."""

    def __init__(self, est) -> None:
        self.model, self.counters, self._u_last = est.model, est.counters, est._u_last


# --------------------------------------------------------------------------- registry
#: Options of the two registered specs besides the screening ones (``gate_sigma``, ...).
_MHE_OPTIONS = ("horizon", "solver", "max_iter", "tol", "decrement_tol", "max_consecutive_failures",
                "symbolic")
#: ``mhe`` hands over when every posterior sd is below this fraction of the prior's.
DEFAULT_HANDOVER_FRACTION = 0.2


def _mhe_options(req) -> tuple[MHEOptions, SymbolicModel, dict]:
    o = req.options
    opts = MHEOptions(**{k: o[k] for k in _MHE_OPTIONS if k in o and k != "symbolic"})
    sym = o.get("symbolic") or SymbolicModel.of_model(req.model)
    screen = {k: o[k] for k in ("gate_sigma", "max_consecutive_rejections") if k in o}
    return opts, sym, screen


def _build_cold(req) -> MovingHorizonEstimator:
    """``mhe-cold``: the MHE alone, its arrival cost the prior's mean and covariance."""
    opts, sym, screen = _mhe_options(req)
    mean, cov = req.prior.moments()
    box = req.prior.bounds()
    lower, upper = (None, None) if box is None else box
    return MovingHorizonEstimator(req.model, mean, cov, sym, lower=lower, upper=upper,
                                  options=opts, **screen)


def _build_grid_started(req) -> GridStartedMHE:
    """``mhe``: the initialiser (``grid-moving-cell`` by default) until concentrated, then the MHE."""
    from .factory import make_estimator

    opts, sym, screen = _mhe_options(req)
    o = req.options
    init = make_estimator(o.get("initialiser", "grid-moving-cell"), req.model, req.prior, rng=req.rng,
                          grid_size=req.grid_size, grid_bounds=req.grid_bounds,
                          n_particles=req.n_particles, **screen, **dict(o.get("initialiser_options", {})))
    _, cov = req.prior.moments()
    sd = o.get("handover_sd")
    if sd is None:
        sd = o.get("handover_fraction", DEFAULT_HANDOVER_FRACTION) * np.sqrt(np.diag(cov))
    box = req.prior.bounds()
    lower, upper = (None, None) if box is None else box

    def make(x0, P0):
        return MovingHorizonEstimator(req.model, x0, P0, sym, lower=lower, upper=upper,
                                      options=opts, **screen)

    return GridStartedMHE(init, make, sd)


def _register() -> None:
    from .registry import EstimatorSpec, register_estimator

    register_estimator(EstimatorSpec(
        "mhe", _build_grid_started, family="optimisation",
        summary="moving-horizon estimation (CasADi SQP, Gauss-Newton) started from a grid filter's "
                "mode and covariance once its posterior is concentrated",
        options=_MHE_OPTIONS + ("initialiser", "initialiser_options", "handover_sd",
                                "handover_fraction")), replace=True)
    register_estimator(EstimatorSpec(
        "mhe-cold", _build_cold, family="optimisation",
        summary="moving-horizon estimation from the prior's centre and covariance (local: may "
                "settle on a wrong mode of a multimodal posterior)",
        options=_MHE_OPTIONS), replace=True)


_register()
