"""Periodic orbits of autonomous ODEs by Newton shooting.

Unknowns are the state(s) on the orbit and the period ``T``.  The phase of an
autonomous orbit is free, so one scalar phase condition closes the system:

    (x_0 - x_ref) . f(x_ref) = 0,

the orbit starts on the hyperplane through the reference point orthogonal to
the flow there (a Poincaré section).  Single shooting solves

    phi_T(x_0) - x_0 = 0,    phase(x_0) = 0

and multiple shooting with ``N`` segments of duration ``T / N`` solves

    phi_{T/N}(x_i) - x_{i+1} = 0 (i = 0..N-1, x_N := x_0),    phase(x_0) = 0.

Jacobians are exact: CVODES forward sensitivities (``FlowMap.flow_sens``).
The monodromy matrix is the product of the segment Jacobians.

References
----------
Seydel, *Practical Bifurcation and Stability Analysis* (2010), §7.3;
Free (2019), §4.1.2–4.1.3 for the orbit this is applied to.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.params import ParameterError, check_positive
from workbench.periodic.floquet import FloquetResult, floquet_analysis
from workbench.numeric.flow_map import FlowMap

__all__ = ["ShootingOptions", "ShootingResult", "ShootingSystem", "limit_cycle_by_shooting"]


@dataclass(frozen=True)
class ShootingOptions:
    """Newton-shooting settings.

    Parameters
    ----------
    n_segments : int
        1 for single shooting, ``N > 1`` for multiple shooting.
    tol : float
        Convergence when the infinity norm of the residual (periodicity and
        phase) is below ``tol`` (default 1e-10).
    max_iter : int
        Maximum Newton iterations (default 30).
    max_halvings : int
        Backtracking steps of the damped Newton line search (default 8).
    """

    n_segments: int = 1
    tol: float = 1e-10
    max_iter: int = 30
    max_halvings: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.n_segments, int) or self.n_segments < 1:
            raise ParameterError(
                "n_segments", f"n_segments must be an integer >= 1 (got {self.n_segments!r}); "
                "1 is single shooting, N > 1 multiple shooting", self.n_segments)
        check_positive("tol", self.tol, what="Newton residual tolerance")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ParameterError("max_iter", f"max_iter must be an integer >= 1 "
                                 f"(got {self.max_iter!r})", self.max_iter)


@dataclass
class ShootingResult:
    """Outcome of a shooting solve (``success`` False means: do not use the orbit)."""

    success: bool
    status: str
    message: str
    x0: np.ndarray
    period: float
    iterations: int
    residual_norm: float
    periodicity_error: float
    nodes: np.ndarray
    monodromy: np.ndarray | None = None
    floquet: FloquetResult | None = None
    residual_history: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {
            "success": self.success, "status": self.status, "message": self.message,
            "x0": self.x0.tolist(), "period": self.period, "iterations": self.iterations,
            "residual_norm": self.residual_norm, "periodicity_error": self.periodicity_error,
            "residual_history": list(self.residual_history),
        }
        if self.floquet is not None:
            out["floquet"] = self.floquet.to_dict()
        return out


class ShootingSystem:
    """The shooting equations for one vector field and one segment count.

    The unknown vector is ``z = (x_0, ..., x_{N-1}, T)``.

    Parameters
    ----------
    flow : FlowMap
        The vector field's flow map (built once, shared).
    n_segments : int
        Number of shooting segments ``N``.
    """

    def __init__(self, flow: FlowMap, n_segments: int = 1):
        self.flow = flow
        self.N = int(n_segments)
        self.n = flow.n

    def pack(self, nodes: np.ndarray, period: float) -> np.ndarray:
        return np.concatenate([np.asarray(nodes, dtype=float).ravel(), [period]])

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, float]:
        return z[:-1].reshape(self.N, self.n), float(z[-1])

    def initial_nodes(self, x0: np.ndarray, period: float, p: np.ndarray) -> np.ndarray:
        """Nodes along the trajectory from ``x0`` (the initial multiple-shooting guess)."""
        if self.N == 1:
            return np.asarray(x0, dtype=float).reshape(1, -1)
        traj = self.flow.trajectory(np.asarray(x0, float), p, period, self.N)
        return traj[:-1]

    def evaluate(self, z: np.ndarray, p: np.ndarray, x_ref: np.ndarray,
                 f_ref: np.ndarray, with_param_jac: bool = False):
        """Residual ``R(z)``, Jacobian ``dR/dz`` and segment data.

        Returns
        -------
        R : (N n + 1,) array
        DR : (N n + 1, N n + 1) array
        seg_jac : (N, n, n) array of segment state Jacobians
        DRp : (N n + 1, n_p) array or None
            ``dR/dp`` when ``with_param_jac`` (for continuation).
        """
        nodes, T = self.unpack(z)
        N, n = self.N, self.n
        tau = T / N
        out = self.flow.sens_map(N, with_param_jac)(x0=nodes.T, p=np.asarray(p), tau=tau)
        xf = np.asarray(out["xf"]).T                                   # (N, n)
        jx = np.asarray(out["dxf_dx0"]).reshape(n, N, n).transpose(1, 0, 2)
        jt = np.asarray(out["dxf_dtau"]).T                             # (N, n)
        n_p = self.flow.n_p
        nxt = np.roll(np.arange(N), -1)
        R = np.empty(N * n + 1)
        DR = np.zeros((N * n + 1, N * n + 1))
        for i in range(N):
            rows = slice(i * n, (i + 1) * n)
            R[rows] = xf[i] - nodes[nxt[i]]
            DR[rows, i * n:(i + 1) * n] += jx[i]
            DR[rows, nxt[i] * n:(nxt[i] + 1) * n] -= np.eye(n)
            DR[rows, -1] = jt[i] / N
        R[-1] = (nodes[0] - x_ref) @ f_ref
        DR[-1, :n] = f_ref
        DRp = None
        if with_param_jac:
            jp = np.asarray(out["dxf_dp"]).reshape(n, N, n_p).transpose(1, 0, 2)
            DRp = np.zeros((N * n + 1, n_p))
            for i in range(N):
                DRp[i * n:(i + 1) * n] = jp[i]
        return R, DR, jx, DRp

    def monodromy(self, seg_jac: np.ndarray) -> np.ndarray:
        """``M = J_{N-1} ... J_1 J_0`` from the segment Jacobians."""
        M = np.eye(self.n)
        for Ji in seg_jac:
            M = Ji @ M
        return M


def limit_cycle_by_shooting(flow: FlowMap, p: np.ndarray, x0_guess: np.ndarray,
                            period_guess: float, options: ShootingOptions | None = None,
                            x_ref: np.ndarray | None = None) -> ShootingResult:
    """Find a periodic orbit of ``x' = f(x, p)`` by damped Newton shooting.

    Parameters
    ----------
    flow : FlowMap
        Flow map of the vector field.
    p : array_like
        Numeric parameter vector.
    x0_guess : array_like
        A point near the orbit.
    period_guess : float
        Guess of the period [s], > 0.
    options : ShootingOptions, optional
        Segments, tolerance, iteration limits.
    x_ref : array_like, optional
        Reference point of the phase condition (default ``x0_guess``).

    Returns
    -------
    ShootingResult
        ``success`` only when the residual is below ``options.tol``; then
        ``monodromy`` and ``floquet`` are filled.  On failure, ``status`` is
        ``"max_iter"``, ``"line_search"``, ``"singular"``, ``"integrator"`` or
        ``"nonpositive_period"`` and the last iterate is reported, not an orbit.

    Examples
    --------
    >>> from workbench.models.sleigh import SleighParams, autonomous_function
    >>> prm = SleighParams()
    >>> res = limit_cycle_by_shooting(FlowMap(autonomous_function()),
    ...     prm.closed_loop_vector(), prm.theory_guess(), prm.natural_period())
    >>> res.success
    True
    """
    options = options or ShootingOptions()
    check_positive("period_guess", period_guess, what="initial period guess in s")
    p = np.asarray(p, dtype=float)
    x0_guess = np.asarray(x0_guess, dtype=float)
    x_ref = x0_guess if x_ref is None else np.asarray(x_ref, dtype=float)
    f_ref = flow.f(x_ref, p)
    if not np.linalg.norm(f_ref) > 0:
        raise ParameterError("x_ref", "x_ref is an equilibrium (f(x_ref) = 0); the phase condition "
                             f"needs a point where the flow is nonzero (got x_ref={x_ref.tolist()})",
                             x_ref)
    f_ref = f_ref / np.linalg.norm(f_ref)
    system = ShootingSystem(flow, options.n_segments)
    try:
        z = system.pack(system.initial_nodes(x0_guess, period_guess, p), period_guess)
        return _newton(system, z, p, x_ref, f_ref, options)
    except RuntimeError as exc:   # CVODES failure inside CasADi
        nodes = np.atleast_2d(x0_guess)
        return ShootingResult(False, "integrator", f"CVODES failed: {exc}", x0_guess,
                              float(period_guess), 0, np.inf, np.inf, nodes)


def _newton(system: ShootingSystem, z: np.ndarray, p: np.ndarray, x_ref: np.ndarray,
            f_ref: np.ndarray, options: ShootingOptions) -> ShootingResult:
    history: list[float] = []

    def fail(status: str, message: str, it: int, rnorm: float) -> ShootingResult:
        nodes, T = system.unpack(z)
        return ShootingResult(False, status, message, nodes[0].copy(), T, it, rnorm,
                              np.inf, nodes.copy(), residual_history=history)

    R, DR, jx, _ = system.evaluate(z, p, x_ref, f_ref)
    rnorm = float(np.max(np.abs(R)))
    history.append(rnorm)
    for it in range(options.max_iter + 1):
        if rnorm < options.tol:
            break
        if it == options.max_iter:
            return fail("max_iter", f"no convergence in {options.max_iter} Newton iterations "
                        f"(residual {rnorm:.3e} > tol {options.tol:.1e})", it, rnorm)
        try:
            step = np.linalg.solve(DR, -R)
        except np.linalg.LinAlgError:
            return fail("singular", "singular shooting Jacobian (orbit not isolated or "
                        f"phase condition degenerate); residual {rnorm:.3e}", it, rnorm)
        lam = 1.0
        for _ in range(options.max_halvings + 1):
            z_try = z + lam * step
            if z_try[-1] > 0:
                R_try, DR_try, jx_try, _ = system.evaluate(z_try, p, x_ref, f_ref)
                r_try = float(np.max(np.abs(R_try)))
                if np.isfinite(r_try) and r_try < rnorm:
                    break
            lam *= 0.5
        else:
            if z_try[-1] <= 0:
                return fail("nonpositive_period", "Newton steps drive the period to <= 0; "
                            f"residual {rnorm:.3e}", it, rnorm)
            return fail("line_search", "damped Newton could not reduce the residual "
                        f"{rnorm:.3e}; the guess is outside the basin", it, rnorm)
        z, R, DR, jx, rnorm = z_try, R_try, DR_try, jx_try, r_try
        history.append(rnorm)
    nodes, T = system.unpack(z)
    M = system.monodromy(jx)
    x_end = np.asarray(system.flow.flow(x0=nodes[0], p=p, tau=T)["xf"]).ravel()
    per_err = float(np.max(np.abs(x_end - nodes[0])))
    fl = floquet_analysis(M, system.flow.f(nodes[0], p))
    return ShootingResult(True, "converged",
                          f"converged in {len(history) - 1} Newton iterations "
                          f"(residual {rnorm:.2e})", nodes[0].copy(), T, len(history) - 1,
                          rnorm, per_err, nodes.copy(), M, fl, history)
