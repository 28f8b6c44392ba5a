"""Output trajectories and their initial-state sensitivities, built once.

:class:`GramianEvaluator` turns a dynamics Function ``f(x[, u]) -> ẋ`` and an
output Function ``h(x[, u]) -> y`` into two CasADi Functions, built once:

``trajectory(x0[n], u[n_u × N]) -> y[(n_y·m) × N]``
    the outputs at the ``m`` nodes of each of the ``N`` hold intervals of a
    :class:`~workbench.observability.quadrature.TimeRule` (column ``k`` is
    interval ``k``; inside it, node ``j`` and output ``i`` sit at row
    ``j·n_y + i``);
``sensitivity(x0, u) -> (y, dy_dx0[(n_y·m·N) × n])``
    the same outputs and their exact Jacobian with respect to the initial
    state: the forward sensitivities ``S = ∂x/∂x0`` are integrated by the same
    integrator as extra states of the variational equations ``Ṡ = f_x S``
    (:func:`workbench.numeric.sensitivity.with_sensitivities`)
    (error-controlled like the state), and ``∂y/∂x0 = h_x S`` at every node,
    with ``f_x``, ``h_x`` from CasADi's AD.  (Differentiating the CVODES
    Function itself is avoided: in this CasADi build its forward-sensitivity
    derivatives are wrong when the right-hand side does not depend on some
    states — e.g. the street phase — see ``_variational_sensitivity``.)

One integrator over a single hold interval ``[0, Δ]`` (input held constant,
passed as the integrator parameter) is chained with ``mapaccum`` over the
``N`` intervals, so a time-varying input costs nothing extra to build.  The
2n perturbed simulations of the empirical gramian are one ``map`` call.

Both gramians are assembled from these arrays by
:meth:`GramianEvaluator.exact` and :meth:`GramianEvaluator.empirical`; the
module-level functions :func:`~workbench.observability.exact_gramian` and
:func:`~workbench.observability.empirical_gramian` are one-shot wrappers.

Scaling
-------
With state scales ``D = diag(state_scale)`` and output scales
``S = diag(output_scale)`` both gramians are those of the scaled system
``x̃ = D⁻¹x``, ``ỹ = S⁻¹y``:  ``W̃ = D W D`` with the outputs divided by
their scales (use the sensor noise standard deviation for ``output_scale``
to obtain the Fisher information per unit time).  The empirical gramian
perturbs ``x0 ± ε·D_i·e_i``, so ε is dimensionless.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from workbench.observability.quadrature import TimeRule
from workbench.params import ParameterError, check_range, check_vector

__all__ = [
    "GramianEvaluator",
    "GramianError",
    "EPS_RANGE",
    "DEFAULT_ABSTOL",
    "DEFAULT_RELTOL",
    "INTEGRATORS",
]

#: Valid range of the dimensionless perturbation ε of the empirical gramian.
#: Above 1 the perturbation is no longer local (in scaled states); below 1e-8
#: the output differences drown in the integrator error (tolerance 1e-10).
EPS_RANGE = (1e-8, 1.0)
#: Default absolute and relative tolerances of the adaptive integrators.
DEFAULT_ABSTOL = 1e-10
DEFAULT_RELTOL = 1e-10
#: Integrator plugins accepted (CasADi names): adaptive BDF/Adams (CVODES),
#: adaptive explicit RK45 with dense output ("erk"), fixed-step collocation ("rk").
INTEGRATORS = ("cvodes", "erk", "rk")


def variational_system(dynamics, n: int, n_u: int, n_uf: int, *, n_directions: int):
    """The dynamics as ``f(x, u)`` (u = the held input, whether f uses it or not) with its
    variational equations (:func:`workbench.numeric.sensitivity.with_sensitivities`)."""
    from workbench.numeric.sensitivity import with_sensitivities

    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", n_u)
    xdot = dynamics.call([x, u] if n_uf else [x])[0]
    return with_sensitivities(ca.Function("f", [x, u], [xdot]), n_directions=n_directions)


class GramianError(RuntimeError):
    """A simulation needed for a gramian failed (integrator error)."""


def _function_signature(name: str, fun) -> tuple[int, int]:
    """Return (first-input size, second-input size or 0) of a casadi.Function."""
    if not isinstance(fun, ca.Function):
        raise ParameterError(
            name,
            f"{name} must be a casadi.Function (got {type(fun).__name__}); "
            f"build it as casadi.Function('{name}', [x, u], [expr])",
        )
    if fun.n_in() not in (1, 2) or fun.n_out() < 1:
        raise ParameterError(
            name,
            f"{name} must have inputs (x) or (x, u) and at least one output "
            f"(got {fun.n_in()} inputs {fun.name_in()} and {fun.n_out()} outputs)",
        )
    for k in range(fun.n_in()):
        if fun.size2_in(k) != 1:
            raise ParameterError(
                name,
                f"{name} input {fun.name_in(k)!r} must be a column vector "
                f"(got shape {fun.size_in(k)})",
            )
    if fun.size2_out(0) != 1:
        raise ParameterError(
            name,
            f"{name} output {fun.name_out(0)!r} must be a column vector "
            f"(got shape {fun.size_out(0)})",
        )
    return fun.size1_in(0), (fun.size1_in(1) if fun.n_in() == 2 else 0)


class GramianEvaluator:
    """Empirical and exact observability gramians of one model on one time rule.

    Parameters
    ----------
    dynamics : casadi.Function
        ``f(x[n]) -> ẋ[n]`` or ``f(x[n], u[n_u]) -> ẋ[n]`` (first output used).
    output : casadi.Function
        ``h(x[n]) -> y[n_y]`` or ``h(x[n], u[n_u]) -> y[n_y]``.
    rule : TimeRule
        Quadrature or sampling rule on ``[0, τ]``; a time-varying input is
        held constant on each of its ``rule.n_intervals`` intervals.
    integrator : {"cvodes", "erk", "rk"}, optional
        CasADi integrator plugin (default ``"cvodes"``, the accurate one:
        ~1e-9 relative on the gramian; ``"erk"`` evaluates the nodes from
        its order-4 dense output and ``"rk"`` uses fixed collocation steps,
        both ~1e-6 relative, but cheaper for short horizons and maps).
    abstol, reltol : float, optional
        Tolerances of the adaptive integrators (default 1e-10 each), in
        ``[1e-14, 1e-2]``.
    rk_steps : int, optional
        Finite elements per hold interval for the fixed-step ``"rk"``
        plugin (default 20).

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> from workbench.observability.quadrature import gauss_legendre_rule
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(x[1], -x[0])], ["x"], ["xdot"])
    >>> h = ca.Function("h", [x], [x[0]], ["x"], ["y"])
    >>> ev = GramianEvaluator(f, h, gauss_legendre_rule(np.pi, 1, order=12))
    >>> np.round(ev.exact([0.0, 0.0]), 6)     # ∫ [cos t, sin t]ᵀ[cos t, sin t] dt
    array([[1.570796, 0.      ],
           [0.      , 1.570796]])
    """

    def __init__(
        self,
        dynamics,
        output,
        rule: TimeRule,
        *,
        integrator: str = "cvodes",
        abstol: float = DEFAULT_ABSTOL,
        reltol: float = DEFAULT_RELTOL,
        rk_steps: int = 20,
    ):
        if not isinstance(rule, TimeRule):
            raise ParameterError(
                "rule",
                f"rule must be a TimeRule (got {type(rule).__name__}); "
                "use gauss_legendre_rule or sampled_rule",
            )
        if integrator not in INTEGRATORS:
            raise ParameterError(
                "integrator", f"integrator must be one of {INTEGRATORS} (got {integrator!r})"
            )
        abstol = check_range("abstol", abstol, 1e-14, 1e-2, what="integrator absolute tolerance")
        reltol = check_range("reltol", reltol, 1e-14, 1e-2, what="integrator relative tolerance")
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
        # The known input u feeds whichever of the two Functions takes it.
        n_u = n_uf or n_uh
        self.rule = rule
        self.n_states = n
        self.n_inputs = n_u
        self.n_outputs = output.size1_out(0)
        self.integrator = integrator
        m = rule.nodes_per_interval

        x = ca.MX.sym("x", n)
        u = ca.MX.sym("u", n_u)
        ode = dynamics.call([x, u] if n_uf else [x])[0]
        # Output times inside one hold interval: the nodes, then its end.
        tout = [float(t) for t in rule.offsets] + [rule.interval]
        opts: dict = {}
        if integrator in ("cvodes", "erk"):
            opts.update(abstol=abstol, reltol=reltol)
        else:
            opts.update(number_of_finite_elements=int(rk_steps))
        step = ca.integrator(
            "hold_interval", integrator, {"x": x, "p": u, "ode": ode}, 0.0, tout, opts
        )
        x0 = ca.MX.sym("x0", n)
        u0 = ca.MX.sym("u", n_u)
        X = step(x0=x0, p=u0)["xf"]
        nodes = X[:, :m]
        h_map = output.map(m)
        Y = h_map.call([nodes, ca.repmat(u0, 1, m)] if n_uh else [nodes])[0]
        interval_fn = ca.Function(
            "interval", [x0, u0], [X[:, m], ca.vec(Y)], ["x0", "u"], ["xf", "y"]
        )
        traj = interval_fn.mapaccum("trajectory_acc", rule.n_intervals)
        xs = ca.MX.sym("x0", n)
        us = ca.MX.sym("u", n_u, rule.n_intervals)
        res = traj(x0=xs, u=us)
        y_all = res["y"]
        #: ``trajectory(x0, u) -> (y, x)``: outputs at the nodes and the
        #: state at the end of every hold interval.
        self.trajectory = ca.Function(
            "trajectory", [xs, us], [y_all, res["xf"]], ["x0", "u"], ["y", "x_end"]
        )
        #: ``sensitivity(x0, u) -> (y, dy_dx0)``: forward sensitivities from the
        #: variational equations integrated alongside the state.
        self.sensitivity = self._variational_sensitivity(
            dynamics, output, n, n_u, n_uf, n_uh, tout, integrator, opts
        )
        self._perturbed = None

    def _variational_sensitivity(
        self, dynamics, output, n, n_u, n_uf, n_uh, tout, integrator, opts
    ):
        """``(x0, u) -> (y, dy_dx0)`` from ``Ṡ = f_x S``, ``S(0) = I``, ``∂y/∂x0 = h_x S``.

        The sensitivity equations are integrated as ordinary states of one
        augmented ODE (with the integrator's own error control on S), not by
        differentiating the integrator: CVODES forward-sensitivity derivatives
        of this CasADi build return wrong Jacobians for ODEs whose right-hand
        side does not depend on some states (tests/test_observability_foil.py
        guards the case).
        """
        m = self.rule.nodes_per_interval
        sens = variational_system(dynamics, n, n_u, n_uf, n_directions=n)
        step = ca.integrator("hold_interval_sens", integrator, sens.dae(), 0.0, tout, opts)
        xh = ca.MX.sym("x", n)
        uh = ca.MX.sym("u", n_u)
        yh = output.call([xh, uh] if n_uh else [xh])[0]
        h_and_jac = ca.Function("h_and_jac", [xh, uh], [yh, ca.jacobian(yh, xh)])
        z0 = ca.MX.sym("z0", n + n * n)
        u0 = ca.MX.sym("u", n_u)
        Z = step(x0=z0, p=u0)["xf"]
        Y, Jn = h_and_jac.map(m)(Z[:n, :m], ca.repmat(u0, 1, m))  # n_y × m, n_y × (n m)
        # J at node j: h_x(x_j) S_j; S_j is column-major in rows n: of Z
        blocks = [Jn[:, j * n : (j + 1) * n] @ ca.reshape(Z[n:, j], n, n) for j in range(m)]
        Jall = ca.vertcat(*blocks)  # (n_y m) × n
        interval = ca.Function(
            "interval_sens",
            [z0, u0],
            [Z[:, m], ca.vec(Y), ca.vec(Jall)],
            ["z0", "u"],
            ["zf", "y", "J"],
        )
        acc = interval.mapaccum("sensitivity_acc", self.rule.n_intervals)
        xs = ca.MX.sym("x0", n)
        us = ca.MX.sym("u", n_u, self.rule.n_intervals)
        res = acc(z0=sens.initial(xs), u=us)
        # J columns: interval k holds vec of (n_y m) × n, column-major
        Jk = [
            ca.reshape(res["J"][:, k], self.n_outputs * m, n) for k in range(self.rule.n_intervals)
        ]
        return ca.Function(
            "sensitivity", [xs, us], [res["y"], ca.vertcat(*Jk)], ["x0", "u"], ["y", "dy_dx0"]
        )

    # ------------------------------------------------------------------ inputs
    def _inputs(self, x0, u) -> tuple[np.ndarray, np.ndarray]:
        x0 = check_vector("x0", x0, size=self.n_states, what="initial state of the gramian")
        N = self.rule.n_intervals
        if self.n_inputs == 0:
            if u is not None and np.size(u) != 0:
                raise ParameterError(
                    "u", f"u must be None: the dynamics take no input (got shape {np.shape(u)})"
                )
            return x0, np.zeros((0, N))
        if u is None:
            raise ParameterError(
                "u",
                f"u is required: the dynamics take an input of size {self.n_inputs}; "
                f"pass shape ({self.n_inputs},) for a constant input or "
                f"({N}, {self.n_inputs}) for one value per hold interval",
            )
        arr = np.asarray(u, dtype=float)
        if arr.ndim == 1 and arr.size == self.n_inputs:
            arr = np.tile(arr[:, None], (1, N))
        elif arr.ndim == 2 and arr.shape == (N, self.n_inputs):
            arr = arr.T
        else:
            raise ParameterError(
                "u",
                f"u must have shape ({self.n_inputs},) or ({N}, {self.n_inputs}) "
                f"(one row per hold interval) (got shape {arr.shape})",
            )
        if not np.all(np.isfinite(arr)):
            raise ParameterError("u", "u must be finite (got non-finite entries)")
        return x0, arr

    def _scales(self, state_scale, output_scale) -> tuple[np.ndarray, np.ndarray]:
        D = (
            np.ones(self.n_states)
            if state_scale is None
            else check_vector(
                "state_scale",
                state_scale,
                size=self.n_states,
                positive=True,
                what="per-state scale, gramian of x / state_scale",
            )
        )
        S = (
            np.ones(self.n_outputs)
            if output_scale is None
            else check_vector(
                "output_scale",
                output_scale,
                size=self.n_outputs,
                positive=True,
                what="per-output scale, e.g. the noise standard deviation",
            )
        )
        return D, S

    def _call(self, fun, *args):
        try:
            return fun(*args)
        except RuntimeError as err:
            raise GramianError(
                f"simulation for the gramian failed: {str(err).splitlines()[-1]}"
            ) from err

    def _node_array(self, flat: np.ndarray, n_cols: int) -> np.ndarray:
        """Reshape ``(n_y·m) × N`` (or Jacobian rows) to (N, m, n_y, n_cols)."""
        N, m, ny = self.rule.n_intervals, self.rule.nodes_per_interval, self.n_outputs
        return np.asarray(flat).reshape(N, m, ny, n_cols)

    # --------------------------------------------------------------- gramians
    def output_sensitivities(self, x0, u=None) -> np.ndarray:
        """Exact output sensitivities ``∂y(t_k)/∂x0`` at every node.

        Returns
        -------
        numpy.ndarray, shape (K, n_y, n)
            ``K = N·m`` nodes in :attr:`TimeRule.times` order.
        """
        x0, U = self._inputs(x0, u)
        _, J = self._call(self.sensitivity, x0, U)
        J = self._node_array(np.asarray(J), self.n_states)
        return J.reshape(-1, self.n_outputs, self.n_states)

    def outputs(self, x0, u=None) -> np.ndarray:
        """Outputs ``y(t_k)`` at every node, shape (K, n_y)."""
        x0, U = self._inputs(x0, u)
        y, _ = self._call(self.trajectory, x0, U)
        Y = np.asarray(y).T.reshape(self.rule.n_intervals, -1, self.n_outputs)
        return Y.reshape(-1, self.n_outputs)

    def exact_per_output(self, x0, u=None, *, state_scale=None, output_scale=None) -> np.ndarray:
        """Exact gramian of each output alone, shape (n_y, n, n); they sum to :meth:`exact`."""
        D, S = self._scales(state_scale, output_scale)
        J = self.output_sensitivities(x0, u) * D[None, None, :] / S[None, :, None]
        w = self.rule.all_weights
        return np.einsum("kia,k,kib->iab", J, w, J)

    def exact(self, x0, u=None, *, state_scale=None, output_scale=None) -> np.ndarray:
        """Exact local gramian ``∫₀^τ (∂y/∂x0)ᵀ(∂y/∂x0) dt`` (scaled), shape (n, n)."""
        W = self.exact_per_output(x0, u, state_scale=state_scale, output_scale=output_scale).sum(
            axis=0
        )
        return 0.5 * (W + W.T)

    def empirical(
        self, x0, u=None, *, eps: float, state_scale=None, output_scale=None
    ) -> np.ndarray:
        """Empirical gramian, Eq. 5.28 with central differences (scaled), shape (n, n).

        ``W̃_ij = 1/(4ε²) ∫₀^τ (Y⁺ⁱ − Y⁻ⁱ)ᵀ(Y⁺ʲ − Y⁻ʲ) dt`` with ``Y^{±i}`` the
        output from ``x0 ± ε·D_i·e_i``.
        """
        eps = check_range(
            "eps",
            eps,
            *EPS_RANGE,
            what="dimensionless perturbation of the empirical gramian (in units of state_scale)",
        )
        D, S = self._scales(state_scale, output_scale)
        x0, U = self._inputs(x0, u)
        n = self.n_states
        if self._perturbed is None:
            self._perturbed = self.trajectory.map("perturbed", "serial", 2 * n, [1], [])
        dX = eps * np.diag(D)
        X0 = np.hstack([x0[:, None] + dX, x0[:, None] - dX])
        y, _ = self._call(self._perturbed, X0, U)
        N = self.rule.n_intervals
        # Column s·N + k of y is interval k of simulation s; row j·n_y + i is
        # output i at node j.  Y[i, j, k, s] after the column-major reshape.
        Y = np.asarray(y).reshape(self.n_outputs, self.rule.nodes_per_interval, N, 2 * n, order="F")
        dY = (Y[..., :n] - Y[..., n:]) / (2.0 * eps * S[:, None, None, None])
        W = np.einsum("ijka,j,ijkb->ab", dY, self.rule.weights, dY)
        return 0.5 * (W + W.T)
