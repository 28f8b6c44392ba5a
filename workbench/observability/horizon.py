"""Gramian along a parametrised input path, with its exact gradient, built once.

:class:`HorizonGramian` is the sibling of
:class:`~workbench.observability.GramianEvaluator` for callers that evaluate
one gramian many times and need its derivative: receding-horizon
(observability-seeking) controllers, path optimisation, and maps of
millions of points.  The whole computation is one CasADi graph:

* the state ``x`` and the initial-state sensitivities ``Φ = ∂x/∂x0``
  (variational equations ``Φ̇ = f_x Φ``, from
  :func:`workbench.numeric.sensitivity.with_sensitivities`) are integrated by fixed-step
  classical RK4 between consecutive output nodes of a
  :class:`~workbench.observability.quadrature.TimeRule` (``rk4_steps``
  steps per gap), the input held on each of its ``N`` intervals;
* the scaled output sensitivities ``G_k = S⁻¹ h_x(x_k, u) Φ_k D`` are summed
  into ``W = Σ_k w_k G_kᵀ G_k`` inside the graph.

Because the discretisation is explicit and inside the graph, CasADi's AD
differentiates it exactly: the gradient of W with respect to the path
parameters ``p`` (through the inputs ``u(p)`` *and* through the state
sensitivities themselves) is the exact derivative of the discrete gramian,
second-order variational equations included.  (Differentiating through a
CVODES call instead is what this avoids: CasADi's forward sensitivities of
``cvodes`` are wrong for some joint-sensitivity requests, casadi#4383 and
docs/numerics.md.)  The discrete gramian differs from the adaptive one of
:class:`~workbench.observability.GramianEvaluator` by the RK4 error,
``O(h⁴)`` — checked in tests/test_observability_horizon.py.

Path parameters
---------------
By default ``p`` is the held input itself: ``p[k·n_u + i]`` is input ``i`` on
interval ``k`` (``n_p = n_u·N``).  A ``path`` Function maps any
parametrisation to the held inputs: ``path(p) -> U`` or ``path(x0, p) -> U``
with ``U`` of ``n_u·N`` entries (column ``k`` of the ``n_u × N`` matrix is
interval ``k``), e.g. Fourier coefficients of a reference tracked by a
sample-and-hold feedback law (:mod:`workbench.observability.foil_horizon`).
The gramian treats ``U`` as a known input: perturbing ``x0`` does not change
it (the estimator knows the commands it sent).

Batches
-------
:meth:`HorizonGramian.batch` evaluates many initial states (and parameter
vectors) in one mapped call — the observability maps use it, split into
tiles over :func:`workbench.sweeps.run_sweep` for large grids.
"""

from __future__ import annotations

import math
from functools import cached_property

import casadi as ca
import numpy as np

from workbench.observability.evaluator import _function_signature, variational_system
from workbench.observability.quadrature import TimeRule
from workbench.params import ParameterError, check_int, check_vector

__all__ = ["HorizonGramian", "OBJECTIVES", "DEFAULT_RK4_STEPS", "objective_and_gradient"]

#: RK4 steps between consecutive output nodes (default).  Between Gauss–Legendre
#: nodes of a 0.1 s horizon two steps leave ~1e-12 relative error on smooth
#: dynamics; for the foil (piecewise-linear plant) the state is integrated to
#: round-off, and the gramian's error is the quadrature rule's alone.
DEFAULT_RK4_STEPS = 2
#: Scalar observability measures of W with a gradient: ``"log_det"`` (D-optimal,
#: smooth), ``"lambda_min"`` (E-optimal, the 1/ν of the dissertation; its gradient
#: ``vᵀ ∂W v`` is exact where λ_min is simple), ``"trace"`` (A-optimal-like, linear).
OBJECTIVES = ("log_det", "lambda_min", "trace")


def objective_and_gradient(W, dW, kind: str = "log_det") -> tuple[float, np.ndarray]:
    """A scalar measure of the gramian W and its gradient from ``dW = ∂W/∂p``.

    Parameters
    ----------
    W : array_like, shape (r, r)
        Symmetric gramian.
    dW : array_like, shape (r, r, n_p)
        Its derivative with respect to the ``n_p`` parameters.
    kind : {"log_det", "lambda_min", "trace"}
        ``log det W`` (gradient ``tr(W⁻¹ ∂W)``), ``λ_min(W)`` (gradient
        ``vᵀ ∂W v`` with v the unit eigenvector; exact where λ_min is simple),
        or ``tr W``.

    Returns
    -------
    value : float
        ``-inf`` for ``log_det`` of a singular gramian (gradient NaN).
    gradient : numpy.ndarray, shape (n_p,)

    Examples
    --------
    >>> import numpy as np
    >>> W = np.diag([2.0, 1.0]); dW = np.zeros((2, 2, 1)); dW[1, 1, 0] = 1.0
    >>> objective_and_gradient(W, dW, "lambda_min")
    (1.0, array([1.]))
    """
    W = np.asarray(W, dtype=float)
    dW = np.asarray(dW, dtype=float)
    if kind not in OBJECTIVES:
        raise ParameterError("kind", f"kind must be one of {OBJECTIVES} (got {kind!r})")
    if kind == "trace":
        return float(np.trace(W)), np.einsum("iip->p", dW)
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    if kind == "lambda_min":
        v = V[:, 0]
        return float(lam[0]), np.einsum("i,ijp,j->p", v, dW, v)
    if lam[0] <= 0.0:
        return -math.inf, np.full(dW.shape[2], np.nan)
    Winv = (V / lam) @ V.T
    return float(np.sum(np.log(lam))), np.einsum("ij,jip->p", Winv, dW)


class HorizonGramian:
    """Observability gramian along a parametrised path, its exact Jacobian, batches.

    Parameters
    ----------
    dynamics : casadi.Function
        ``f(x[n]) -> ẋ`` or ``f(x[n], u[n_u]) -> ẋ`` (first output used).
    output : casadi.Function
        ``h(x[n]) -> y[n_y]`` or ``h(x[n], u[n_u]) -> y[n_y]``.
    rule : TimeRule
        Quadrature or sampling rule on ``[0, τ]``; the input is held on each
        of its ``N = rule.n_intervals`` intervals.
    path : casadi.Function, optional
        ``path(p) -> U`` or ``path(x0, p) -> U``, ``U`` with ``n_u·N`` entries
        (column-major ``n_u × N``: column k is interval k).  Default: ``p``
        is the held input itself (``n_p = n_u·N``).
    states : sequence of int, optional
        Indices of the initial-state components whose gramian block is
        returned (default all ``n``).  Only these columns of ``Φ`` are
        integrated.
    state_scale : array_like, shape (n,), optional
        State scales D (the gramian of ``x / D``; default ones).
    output_scale : array_like, shape (n_y,), optional
        Output scales S, e.g. noise standard deviations (default ones).
    rk4_steps : int, optional
        RK4 steps between consecutive output nodes (default
        :data:`DEFAULT_RK4_STEPS`).
    expand : bool, optional
        Expand the graph into one SX Function (default True: ~2× faster
        evaluation, at a build cost growing with the horizon; models whose
        Functions cannot be expanded keep the MX graph either way).
    Attributes
    ----------
    gramian_function : casadi.Function
        ``(x0[n], p[n_p]) -> W[r × r]``: symbolic-callable, differentiable,
        for embedding in an NLP (e.g. an epigraph of λ_min).
    jacobian_function : casadi.Function
        ``(x0, p) -> (W, dW_dp[r² × n_p])`` (row ``i + r·j`` is ``∂W_ij/∂p``).

    Examples
    --------
    A double integrator whose position is measured with a gain set by the
    input: ``W = u²·∫[1, t; t, t²] dt``, so ``∂W/∂u = 2u·∫[…]``.

    >>> import casadi as ca, numpy as np
    >>> from workbench.observability import gauss_legendre_rule
    >>> x = ca.SX.sym("x", 2); u = ca.SX.sym("u")
    >>> f = ca.Function("f", [x, u], [ca.vertcat(x[1], 0)], ["x", "u"], ["xdot"])
    >>> h = ca.Function("h", [x, u], [u * x[0]], ["x", "u"], ["y"])
    >>> g = HorizonGramian(f, h, gauss_legendre_rule(1.0, 1, order=4))
    >>> W, dW = g.jacobian([0.0, 0.0], [2.0])
    >>> np.round(W, 12).tolist(), np.round(dW[..., 0], 12).tolist()
    ([[4.0, 2.0], [2.0, 1.333333333333]], [[4.0, 2.0], [2.0, 1.333333333333]])
    """

    def __init__(
        self,
        dynamics,
        output,
        rule: TimeRule,
        *,
        path=None,
        states=None,
        state_scale=None,
        output_scale=None,
        rk4_steps: int = DEFAULT_RK4_STEPS,
        expand: bool = True,
    ):
        if not isinstance(expand, bool):
            raise ParameterError("expand", f"expand must be True or False (got {expand!r})")
        self._expand = expand
        if not isinstance(rule, TimeRule):
            raise ParameterError(
                "rule",
                f"rule must be a TimeRule (got {type(rule).__name__}); "
                "use gauss_legendre_rule or sampled_rule",
            )
        n, n_uf = _function_signature("dynamics", dynamics)
        n_h, n_uh = _function_signature("output", output)
        if dynamics.size1_out(0) != n:
            raise ParameterError(
                "dynamics", f"dynamics must return ẋ of size {n} (got {dynamics.size_out(0)})"
            )
        if n_h != n:
            raise ParameterError("output", f"output must take the state of size {n} (got {n_h})")
        if n_uh and n_uf and n_uh != n_uf:
            raise ParameterError(
                "output",
                f"output's input u has size {n_uh} but dynamics' has {n_uf}; they must match",
            )
        self.rule = rule
        self.n_states = n
        self.n_inputs = n_u = n_uf or n_uh
        self.n_outputs = n_y = output.size1_out(0)
        self.rk4_steps = check_int(
            "rk4_steps", rk4_steps, minimum=1, what="RK4 steps between consecutive output nodes"
        )
        if states is None:
            states = tuple(range(n))
        states = tuple(int(i) for i in states)
        if not states or len(set(states)) != len(states) or not all(0 <= i < n for i in states):
            raise ParameterError(
                "states", f"states must be distinct indices in [0, {n}) (got {list(states)})"
            )
        self.states = states
        self.state_scale = (
            np.ones(n)
            if state_scale is None
            else check_vector(
                "state_scale",
                state_scale,
                size=n,
                positive=True,
                what="per-state scale, gramian of x / state_scale",
            )
        )
        self.output_scale = (
            np.ones(n_y)
            if output_scale is None
            else check_vector(
                "output_scale",
                output_scale,
                size=n_y,
                positive=True,
                what="per-output scale, e.g. the noise standard deviation",
            )
        )
        N = rule.n_intervals
        self._path_takes_x0 = False
        if path is None:
            self.n_parameters = n_u * N
        else:
            if not isinstance(path, ca.Function) or path.n_in() not in (1, 2) or path.n_out() < 1:
                raise ParameterError(
                    "path", "path must be a casadi.Function path(p) -> U or path(x0, p) -> U"
                )
            if path.n_in() == 2:
                if path.numel_in(0) != n:
                    raise ParameterError(
                        "path", f"path's first input must be x0 of size {n} (got {path.size_in(0)})"
                    )
                self._path_takes_x0 = True
            if path.numel_out(0) != n_u * N:
                raise ParameterError(
                    "path",
                    f"path must return n_u·N = {n_u}·{N} = {n_u * N} "
                    f"held inputs (got shape {path.size_out(0)})",
                )
            self.n_parameters = path.numel_in(path.n_in() - 1)
        self._path = path
        self._build(dynamics, output, n_uf, n_uh)
        self._batches: dict = {}

    # ------------------------------------------------------------------ build
    def _interval_function(self, dynamics, output, n_uf, n_uh) -> ca.Function:
        """One hold interval, unrolled RK4 in SX: (z, W, u) -> (z_end, W + ΔW), z = (x, vec Φ)."""
        n, n_u, r = self.n_states, self.n_inputs, len(self.states)
        sens = variational_system(dynamics, n, n_u, n_uf, n_directions=r)
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", n_u)
        Phi = ca.SX.sym("Phi", n, r)
        y = output.call([x, u] if n_uh else [x])[0]
        Dsub = ca.DM(np.diag(self.state_scale[list(self.states)]))
        Sinv = ca.DM(np.diag(1.0 / self.output_scale))
        out_sens = ca.Function(
            "scaled_output_sensitivity", [x, Phi, u], [Sinv @ ca.jacobian(y, x) @ Phi @ Dsub]
        )

        zs, Ws, us = ca.SX.sym("z0", sens.n_z), ca.SX.sym("W0", r, r), ca.SX.sym("u", n_u)
        zk, Wk = zs, Ws
        t_prev = 0.0
        times = [float(t) for t in self.rule.offsets] + [self.rule.interval]
        weights = [float(w) for w in self.rule.weights] + [None]
        for t_next, w in zip(times, weights):
            gap = t_next - t_prev
            if gap > 0.0:
                h = gap / self.rk4_steps
                for _ in range(self.rk4_steps):
                    k1 = sens.ode(zk, us)
                    k2 = sens.ode(zk + 0.5 * h * k1, us)
                    k3 = sens.ode(zk + 0.5 * h * k2, us)
                    k4 = sens.ode(zk + h * k3, us)
                    zk = zk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t_prev = t_next
            if w is not None:
                xk, Pk, _ = sens.split(zk)
                G = out_sens(xk, Pk, us)
                Wk = Wk + w * (G.T @ G)
        # common-subexpression elimination: the AD Jacobian of a flow model repeats
        # much of the model (foil pressures: 2717 -> 1232 operations per node)
        zk, Wk = ca.cse(zk), ca.cse(Wk)
        self._sensitivity_ode = sens
        return ca.Function(
            "hold_interval", [zs, Ws, us], [zk, Wk], ["z0", "W0", "u"], ["z_end", "W"]
        )

    def _build(self, dynamics, output, n_uf, n_uh) -> None:
        n, n_u, r, N = self.n_states, self.n_inputs, len(self.states), self.rule.n_intervals
        interval = self._interval_function(dynamics, output, n_uf, n_uh)
        x0 = ca.MX.sym("x0", n)
        p = ca.MX.sym("p", self.n_parameters)
        if self._path is None:
            U = ca.reshape(p, n_u, N)
        else:
            U = self._path.call([x0, p] if self._path_takes_x0 else [p])[0]
            U = ca.reshape(ca.vec(U), n_u, N)
        z0 = self._sensitivity_ode.initial(x0, ca.DM(np.eye(n)[:, list(self.states)]))
        if N == 1:
            W = interval(z0, ca.DM.zeros(r, r), U)[1]
        else:
            acc = interval.mapaccum("horizon", N, 2)
            W = acc(z0, ca.DM.zeros(r, r), U)[1][:, (N - 1) * r :]
        W = 0.5 * (W + W.T)
        gram = ca.Function("horizon_gramian", [x0, p], [W], ["x0", "p"], ["W"])
        # One SX graph evaluates ~2x faster than the MX graph of mapaccum calls; models
        # whose Functions cannot be expanded (e.g. MX-only look-up tables) keep the MX one.
        if self._expand:
            try:
                gram = gram.expand()
            except RuntimeError:
                pass
        self.gramian_function = gram

    @cached_property
    def jacobian_function(self) -> ca.Function:
        """``(x0, p) -> (W, dW_dp[r² × n_p])``, built on first use."""
        g = self.gramian_function
        x0, p = g.sx_in() if g.is_a("SXFunction") else g.mx_in()
        W = g(x0, p)
        return ca.Function(
            "horizon_gramian_jacobian",
            [x0, p],
            [W, ca.jacobian(ca.vec(W), p)],
            ["x0", "p"],
            ["W", "dW_dp"],
        )

    # ------------------------------------------------------------------ calls
    @property
    def size(self) -> int:
        """Side r of the returned gramian block (``len(states)``)."""
        return len(self.states)

    def _args(self, x0, p) -> tuple[np.ndarray, np.ndarray]:
        x0 = check_vector("x0", x0, size=self.n_states, what="initial state of the gramian")
        if p is None and self.n_parameters == 0:
            return x0, np.zeros(0)
        p = check_vector(
            "p",
            p,
            size=self.n_parameters,
            what="path parameters (the held inputs unless a path Function is given)",
        )
        return x0, p

    def gramian(self, x0, p=None) -> np.ndarray:
        """Scaled gramian block, shape (r, r).

        Parameters
        ----------
        x0 : array_like, shape (n,)
            Initial state.
        p : array_like, shape (n_p,)
            Path parameters (omit when ``n_p = 0``).
        """
        x0, p = self._args(x0, p)
        return np.asarray(self.gramian_function(x0, p))

    def jacobian(self, x0, p=None) -> tuple[np.ndarray, np.ndarray]:
        """The gramian and its exact derivative ``∂W/∂p``, shapes (r, r) and (r, r, n_p)."""
        x0, p = self._args(x0, p)
        W, dW = self.jacobian_function(x0, p)
        r = self.size
        return np.asarray(W), np.asarray(dW).reshape(r, r, self.n_parameters, order="F")

    def objective(self, x0, p=None, kind: str = "log_det") -> tuple[float, np.ndarray]:
        """``(J, ∂J/∂p)`` for ``J`` in :data:`OBJECTIVES` (see :func:`objective_and_gradient`)."""
        W, dW = self.jacobian(x0, p)
        return objective_and_gradient(W, dW, kind)

    def _batch_function(self, n_points: int) -> ca.Function:
        fn = self._batches.get(n_points)
        if fn is None:
            fn = self._batches[n_points] = self.gramian_function.map(n_points, "serial")
        return fn

    def batch(self, X0, P=None) -> np.ndarray:
        """Gramians of many initial states in one mapped call, shape (K, r, r).

        Parameters
        ----------
        X0 : array_like, shape (K, n)
            Initial states, one per row.
        P : array_like, shape (n_p,) or (K, n_p), optional
            Path parameters shared by all points or one row per point.

        Non-finite outputs (a point on a vortex core) give non-finite gramians;
        nothing is raised.
        """
        X0 = np.asarray(X0, dtype=float)
        if X0.ndim != 2 or X0.shape[1] != self.n_states or X0.shape[0] < 1:
            raise ParameterError(
                "X0",
                f"X0 must have shape (K, {self.n_states}), one initial "
                f"state per row (got shape {X0.shape})",
            )
        K = X0.shape[0]
        n_p = self.n_parameters
        if P is None:
            if n_p:
                raise ParameterError("P", f"P is required: the path has {n_p} parameters")
            P = np.zeros((K, 0))
        P = np.asarray(P, dtype=float)
        if P.ndim == 1 and P.size == n_p:
            P = np.tile(P, (K, 1))
        if P.shape != (K, n_p):
            raise ParameterError(
                "P", f"P must have shape ({n_p},) or ({K}, {n_p}) (got shape {P.shape})"
            )
        W = np.asarray(self._batch_function(K)(X0.T, P.T))
        r = self.size
        return W.reshape(r, r, K, order="F").transpose(2, 0, 1)

    @cached_property
    def cost_estimate(self) -> dict:
        """Number of SX operations of the gramian and of its Jacobian (for reporting)."""
        try:
            return {
                "gramian": self.gramian_function.expand().n_instructions(),
                "jacobian": self.jacobian_function.expand().n_instructions(),
            }
        except RuntimeError:
            return {}
