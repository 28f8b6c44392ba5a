"""The moving-horizon estimator and its grid-started variant (the estimator protocol)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np
from scipy.stats import norm

from workbench.params import ParameterError, check_spd

from ..protocol import FilterCounters, ScreenedFilter, StateEstimate
from ..statespace import StateSpaceModel, wrap_periodic
from .model import SymbolicModel, _BufferedFunction, _f_jacobian, _h_jacobian
from .window import MHEOptions, _gauss_newton_decrement, _inv_chol, _window_problem

__all__ = ["MHECounters", "MovingHorizonEstimator", "GridStartedMHE"]

#: Smallest variance used to scale a state in the window NLP (units of the state squared).
_SCALE_FLOOR = 1e-24
#: A scaled variable this close to its bound counts as active in the certificate.
_BOUND_MARGIN = 1e-9
#: Relative (and absolute) tolerance of the run-time check of a part traced with ``u = None``.
TRACE_RTOL = 1e-9
#: Two-sided normal quantile of the reported 95% intervals.
_Z95 = 1.959963984540054


@dataclass
class MHECounters(FilterCounters):
    """Filter counters plus what the window solves did."""

    n_solves: int = 0
    n_solver_success: int = 0
    n_iterations: int = 0
    solver_status: dict[str, int] = field(
        default_factory=dict
    )  #: every status seen, with its count
    fallbacks: dict[str, int] = field(default_factory=dict)  #: fallback taken on each failure
    solve_seconds: float = 0.0


@dataclass
class _Node:
    """One time of the window: the estimate there and the data attached to it."""

    x: np.ndarray  # current estimate (solution or prediction), unwrapped
    z: np.ndarray | None = None  # measurement (NaN where unused)
    used: np.ndarray | None = None  # channels assimilated
    ph: np.ndarray | None = None  # measurement parameter
    # link to the next node (set by the predict that created it)
    s: np.ndarray | None = None  # translation, or None
    pf: np.ndarray | None = None  # transition parameter, or None
    Q: np.ndarray | None = None
    LQi: np.ndarray | None = None  # inverse Cholesky factor of Q
    LQi_vec: np.ndarray | None = None  # LQi column-major (its piece of the NLP parameters)
    M: np.ndarray | None = None  # whitening of the used channels (zero rows/columns elsewhere)
    M_vec: np.ndarray | None = None  # M column-major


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
        :meth:`SymbolicModel.of_model` (the model's ``casadi_measurement``,
        else its callables traced).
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

    def __init__(
        self,
        model: StateSpaceModel,
        x0,
        P0,
        symbolic: SymbolicModel | None = None,
        *,
        lower=None,
        upper=None,
        options: MHEOptions = MHEOptions(),
        gate_sigma: float | None = None,
        max_consecutive_rejections: int = 10,
    ) -> None:
        super().__init__(
            model, gate_sigma=gate_sigma, max_consecutive_rejections=max_consecutive_rejections
        )
        if symbolic is None:
            symbolic = SymbolicModel.of_model(model)
        if not isinstance(symbolic, SymbolicModel):
            raise ParameterError(
                "symbolic", f"symbolic must be a SymbolicModel (got {type(symbolic).__name__})"
            )
        if not isinstance(options, MHEOptions):
            raise ParameterError(
                "options", f"options must be MHEOptions (got {type(options).__name__})"
            )
        n, m = model.n_states, model.n_measurements
        if symbolic.n_states != n or symbolic.measurement.size1_out(0) != m:
            raise ParameterError(
                "symbolic",
                f"symbolic measurement must map {n} states to {m} "
                f"channels (got {symbolic.n_states} -> "
                f"{symbolic.measurement.size1_out(0)})",
            )
        if model.translation is None and symbolic.transition is None:
            raise ParameterError(
                "symbolic",
                "the model has no translation; give the MHE a CasADi "
                "transition in SymbolicModel(transition=...)",
            )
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
            raise ParameterError(
                "lower",
                f"lower must be < upper on every state "
                f"(got {self.lower.tolist()} and {self.upper.tolist()})",
            )
        self.symbolic = symbolic
        self.options = options
        self.counters = MHECounters(channel_gated=[0] * m)
        self._translation = model.translation is not None
        self._periods = tuple(model.periods)
        self._scale = np.sqrt(np.diag(P0))
        self._Mfull = _inv_chol(model.R)
        self._Mfull_vec = self._Mfull.ravel(order="F")
        self._xbar = model.wrap(x0)
        self._Pbar = 0.5 * (P0 + P0.T)
        self._nodes: list[_Node] = [_Node(self._xbar.copy())]
        self._cov_last = self._Pbar.copy()
        self._failures_in_a_row = 0
        self._noise_cache: tuple | None = None
        self._hj_call: _BufferedFunction | None = None  # (h, dh/dx) of one node
        self._gn_call: _BufferedFunction | None = None  # the window's (J^T J, J^T r)
        self._problem = None  # the window NLP (built on the first solve, shared by lru_cache)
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

    def _process_noise(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Q(dt)``, its inverse Cholesky factor and that factor column-major (Q depends on
        ``dt`` only: cached per dt)."""
        c = self._noise_cache
        if c is None or c[0] != dt:
            Q = np.asarray(self.model.process_cov(dt), float)
            LQi = _inv_chol(Q)
            c = self._noise_cache = (dt, Q, LQi, LQi.ravel(order="F"))
        return c[1:]

    def _propagate(self, P: np.ndarray, node: _Node) -> np.ndarray:
        """``F P F^T + Q`` over the link leaving ``node`` (``F = I`` for a translation: the
        products are skipped, which is exact for a finite ``P``)."""
        if node.s is not None:
            return P + node.Q
        F = self._step_jacobian(node.x, node)
        return F @ P @ F.T + node.Q

    def _step_jacobian(self, x: np.ndarray, node: _Node) -> np.ndarray:
        n = self.model.n_states
        if node.s is not None:
            return np.eye(n)
        F = _f_jacobian(self.symbolic)
        out = F(x, node.pf) if self.symbolic.n_transition_parameters else F(x)
        return np.asarray(out, float).reshape(n, n)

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
        last.Q, last.LQi, last.LQi_vec = self._process_noise(dt)
        x_next = self._step(last.x, last)
        if "transition" in self.symbolic.traced:
            self._check_traced("transition", x_next, self.model.transition(last.x[None], u, dt))
        self._nodes.append(_Node(x_next))
        self._cov_last = self._propagate(self._cov_last, last)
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
            P = IKH @ P @ IKH.T + K @ self.model.R[np.ix_(u, u)] @ K.T  # Joseph form
        # the EKF prediction f(x+), x+ taken on the branch of phi of the smoothed x_0
        self._xbar = self._step(node.x + self.model.residual(xbar, node.x), node)
        P = self._propagate(P, node)
        self._Pbar = 0.5 * (P + P.T)

    def _check_traced(self, what: str, traced: np.ndarray, direct) -> None:
        """Refuse a model whose traced part (``u = None``) differs from its callable at ``u``."""
        direct = np.asarray(direct, float).reshape(-1)
        if not np.allclose(traced, direct, rtol=TRACE_RTOL, atol=TRACE_RTOL):
            raise ParameterError(
                "symbolic",
                f"the model's {what} at this input differs from its "
                f"trace with u=None (max difference "
                f"{np.max(np.abs(traced - direct)):.3g}): it depends on u; give "
                f"the MHE symbolic=SymbolicModel(...) with the parameter of u",
            )

    def _h_and_jacobian(self, x: np.ndarray, ph) -> tuple[np.ndarray, np.ndarray]:
        fn = self._hj_call
        if fn is None:
            fn = self._hj_call = _BufferedFunction(_h_jacobian(self.symbolic))
        out = fn(x, ph) if self.symbolic.n_measurement_parameters else fn(x)
        return out[0].reshape(-1), out[1]

    # -- measurement screening hooks -----------------------------------------
    def _predictive_mixture(self, u: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One Gaussian: ``h`` at the predicted node and ``diag(H_x P H_x^T) + diag(R)``."""
        zhat, Hx = self._h_and_jacobian(self._nodes[-1].x, self.symbolic.h_parameters(u))
        var = np.einsum("ij,jk,ik->i", Hx, self._cov_last, Hx) + np.diag(self.model.R)
        return np.ones(1), zhat[None], var[None]

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        node = self._nodes[-1]
        if "measurement" in self.symbolic.traced:
            self._check_traced(
                "measurement",
                self._h_and_jacobian(node.x, None)[0],
                self.model.measurement(node.x[None], u),
            )
        node.z = np.where(used, z, 0.0)
        node.used = used.copy()
        node.ph = self.symbolic.h_parameters(u)
        if used.all():
            node.M, node.M_vec = self._Mfull, self._Mfull_vec
        else:
            node.M = np.zeros_like(self._Mfull)
            node.M[np.ix_(used, used)] = _inv_chol(self.model.R[np.ix_(used, used)])
            node.M_vec = node.M.ravel(order="F")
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
        # every matrix enters p column-major (vec), block j of a window-wide matrix being
        # slot j's column(s): p is one concatenation of the slots' stored pieces
        kh = self.symbolic.n_measurement_parameters
        zero_z, zero_M, zero_ph = np.zeros(m), np.zeros(m * m), np.zeros(kh)
        Zs, Ms, Phs = [zero_z] * off, [zero_M] * off, [zero_ph] * off
        W = np.zeros(N)
        for i, nd in enumerate(nodes):
            if nd.z is not None and nd.used.any():
                W[off + i] = 1.0
                Zs.append(nd.z)
                Ms.append(nd.M_vec)
                Phs.append(nd.ph)
            else:
                Zs.append(zero_z)
                Ms.append(zero_M)
                Phs.append(zero_ph)
        arrival, pin = np.zeros(N), np.zeros(N)
        arrival[off] = 1.0
        pin[:off] = 1.0
        X0 = np.vstack([np.tile(nodes[0].x, (off, 1)), [nd.x for nd in nodes]]) / self._scale
        x0 = X0.ravel()  # = vec(xi), xi (n, N) with the nodes as columns
        link = np.zeros(max(N - 1, 0))
        link[off:] = 1.0
        parts = [
            self._scale,
            xbar,
            _inv_chol(self._Pbar).ravel(order="F"),
            *Zs,
            *Ms,
            *Phs,
            W,
            arrival,
            pin,
            x0,
            link,
        ]
        if N > 1:
            links = nodes[:-1]
            if self._translation:
                parts += [np.zeros(n)] * off + [nd.s for nd in links]
            else:
                kf = self.symbolic.n_transition_parameters
                parts += [np.zeros(kf)] * off + [nd.pf for nd in links]
            parts += [np.zeros(n * n)] * off + [nd.LQi_vec for nd in links]
        p = np.concatenate(parts)
        lb = np.tile(self.lower / self._scale, N)
        ub = np.tile(self.upper / self._scale, N)
        return p, x0, lb, ub

    def _window(self):
        """The window NLP (built on first use; shared between estimators by ``lru_cache``)."""
        if self._problem is None:
            self._problem = _window_problem(
                self.symbolic,
                self._periods,
                self.model.n_measurements,
                self.options.horizon,
                self._translation,
                self.options,
            )
        return self._problem

    @property
    def evaluation(self) -> str:
        """How the window's Functions run: ``"compiled"`` (C) or ``"virtual-machine"``
        (``options.evaluation="auto"`` without a working C compiler; same numbers)."""
        return self._window().evaluation

    @property
    def evaluation_message(self) -> str:
        """One line: the compiler, its flags and the cache, or why the window is not compiled."""
        return self._window().message

    def _solve(self) -> None:
        L, N = len(self._nodes), self.options.horizon
        prob = self._window()
        # scaled variables in units of the predicted posterior sd: the Gauss-Newton
        # Hessian is then near unit diagonal and the solver's tolerances mean the same
        # for a sharp and a vague posterior
        self._scale = np.sqrt(np.maximum(np.diag(self._cov_last), _SCALE_FLOOR))
        p, x0, lb, ub = self._parameters()
        p_np, p = p, ca.DM(p)
        tic = time.perf_counter()
        try:
            sol = prob.solver(x0=x0, p=p, lbx=lb, ubx=ub)
            stats = prob.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            x_dm = sol["x"]
            self.counters.n_iterations += int(stats.get("iter_count", 0))
        except RuntimeError as exc:  # an evaluation error the solver did not absorb
            status, x_dm = f"error: {str(exc).splitlines()[-1][:80]}", ca.DM(x0)
        xi = x_dm.full().reshape(-1)
        self.counters.solve_seconds += time.perf_counter() - tic
        self.counters.n_solves += 1
        self.counters.solver_status[status] = self.counters.solver_status.get(status, 0) + 1
        self.last_status = status
        cov = None
        if np.all(np.isfinite(xi)):
            if self._gn_call is None:
                self._gn_call = _BufferedFunction(prob.gn)
            A, g = self._gn_call(xi, p_np)
            free = (xi > lb + _BOUND_MARGIN) & (xi < ub - _BOUND_MARGIN)
            self.last_decrement, C = _gauss_newton_decrement(A, g.ravel(), free)
            if self.last_decrement <= self.options.decrement_tol:
                cov = self._last_block_inverse(A, C)
        else:
            self.last_decrement = math.inf
        if cov is None:
            self._fallback()
            return
        if status != "Solve_Succeeded":
            self._count("fallbacks", "certified")
        self.counters.n_solver_success += status == "Solve_Succeeded"
        self._failures_in_a_row = 0
        X = xi.reshape(N, -1)[N - L :] * self._scale
        for nd, x in zip(self._nodes, X):
            nd.x = x
        self._cov_last = cov

    def _count(self, field_name: str, key: str) -> None:
        d = getattr(self.counters, field_name)
        d[key] = d.get(key, 0) + 1

    def _last_block_inverse(self, A: np.ndarray, C: np.ndarray | None = None) -> np.ndarray | None:
        """Last node's block of ``D (J^T J)^-1 D`` or None if ``J^T J`` is singular
        (``C``: the Cholesky factor of ``(A + A^T) / 2`` if already known)."""
        n = self.model.n_states
        if C is None:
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
                b.x = self._step(a.x, a)
                P = self._propagate(P, a)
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
        k = (
            _Z95
            if self.options.credible_mass == 0.95
            else float(norm.ppf(0.5 + 0.5 * self.options.credible_mass))
        )
        s = np.sqrt(np.clip(np.diag(P), 0.0, None))
        lo = wrap_periodic(x - k * s, self.model.periods)
        hi = wrap_periodic(x + k * s, self.model.periods)
        for i, per in enumerate(self.model.periods):
            if per is not None and 2 * k * s[i] >= per:
                lo[i], hi[i] = -0.5 * per, 0.5 * per - 1e-12
        return StateEstimate(mean=x, cov=P, mode=x.copy(), lower=lo, upper=hi)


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

    def __init__(
        self,
        initialiser,
        make_mhe: Callable[[np.ndarray, np.ndarray], MovingHorizonEstimator],
        handover_sd,
    ) -> None:
        self.model = initialiser.model
        self.initialiser = initialiser
        self._make_mhe = make_mhe
        sd = np.asarray(handover_sd, float).reshape(-1)
        if sd.shape != (self.model.n_states,) or not np.all(sd > 0):
            raise ParameterError(
                "handover_sd",
                f"handover_sd must be {self.model.n_states} "
                f"positive standard deviations (got {handover_sd!r})",
            )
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
