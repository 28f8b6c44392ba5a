"""Observability-optimal reference paths through the Kármán street (IPOPT).

Decision: the coefficients ``c`` of a K-harmonic Fourier path ``y_ref(φ; c)``
(:mod:`workbench.optimize.fourier_path`).  Model: the closed loop of §5.3 as
it runs — Eq. 5.27 sampled and held at ``sample_rate`` (20 Hz, §5.3.3),
started on the reference — written into the NLP's graph: the commands
``α_k(c)`` by the exact hold solution of Eq. 5.25
(:func:`workbench.observability.foil_horizon.sample_and_hold`), and the
gramian of the pressures sampled at ``f_s`` along it,

    W̃(c) = (1/f_s) Σ_k G_kᵀ G_k,   G_k = H_x(x_k, α_k) Φ_k D / √R_p,

by :class:`workbench.observability.HorizonGramian`: fixed-step RK4 of the
plant and its variational equations between samples, in one CasADi graph,
so the NLP's first derivatives ``∂W̃/∂c`` are exact (for the discrete
scheme) — no finite differences and no AD through CVODES (casadi#4383).
The problem checks the optimum against the CVODES gramian of the same loop
(:func:`workbench.observability.foil_setup.long_term_gramian`).

The ideal-tracking limit (Δt → 0: the foil exactly on ``y_ref``, Φ = I) is
:meth:`PathObservabilityModel.on_reference_gramian`; it differs from the loop
by the hold error, first order in Δt (errata E5.4-3), and serves the
physics check of that error.

Objective (``objective="lambda_min"``, default): maximise t subject to
``W̃(c)/s − t I = L Lᵀ`` with L lower triangular, ``diag L ≥ 0`` and
``t ≥ 0`` (exact: W̃ is positive semi-definite) — the epigraph of λ_min
written as a smooth NLP (s normalises by the start's λ_min).
``"log_det"`` maximises ``log det W̃(c)/s`` instead.  Either way the result
is reported as ν = 1/λ_min(W̃).

Evaluation: the NLP calls ``W̃(c)`` and its exact Jacobian compiled to C
(:func:`workbench.observability.compiled.compile_function`, cached on disk
by content; the same numbers as CasADi's virtual machine, 4–13× faster) when
a C compiler exists (``evaluation="auto"``), else the virtual machine.

Starts: the warm start (the best admissible sinusoid) from IPOPT's default
initialisation; every further start from its own perturbed coefficients with
the multipliers of the first converged run (``warm_start_multipliers``:
IPOPT's ``warm_start_init_point``), which roughly halves their iterations
(§5.5.1 case, K = 4, 3 starts, four seeds: 105–168 iterations in all instead
of 188–320 from cold duals; every start converged either way).

Constraints: :mod:`workbench.optimize.path_constraints` on the loop's actual
trajectory (exact hold solution) at ``constraint_rate`` nodes, a multiple of
``sample_rate``, each family scaled to O(1) (walls by the half width, α by
α_max, squared distances by the squared minimum distance).  The tracking law
is the unsaturated Eq. 5.27, so ``|α| ≤ α_max`` is a constraint.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from workbench.observability.compiled import compile_function
from workbench.observability.indices import observability_indices
from workbench.optimize.fourier_path import FourierPath, FourierReference, sinusoid_coefficients
from workbench.optimize.path_constraints import PathGeometry, node_constraints
from workbench.params import ParameterError
from workbench.results import Result

__all__ = [
    "PathObservabilityModel",
    "PathSolve",
    "PathOptimizationResult",
    "optimize_path",
    "SinusoidSearch",
    "best_admissible_sinusoid",
    "ACTIVE_TOL",
    "DEFAULT_IPOPT",
]

#: RK4 steps per 20 Hz hold of the objective's variational equations: the NLP's ν then
#: equals the CVODES gramian of the same loop to ~3e-8 relative (4e-7 with 2 steps).
PATH_RK4_STEPS = 4
#: Lower bound of the epigraph variable t: a gramian is PSD, so λ_min >= 0 and the bound cuts
#: no optimum; it keeps IPOPT's first steps from an infeasible start out of t < 0 (measured:
#: 21 instead of 37 iterations from the quick case's warm start, 31 instead of 42 for K = 4).
EPIGRAPH_T_LOWER = 0.0
#: A scaled constraint with slack below this is reported as active.
ACTIVE_TOL = 1e-4
#: IPOPT options (named, documented): tolerance, iteration cap, quiet output.
DEFAULT_IPOPT = {
    "tol": 1e-8,
    "max_iter": 300,
    "print_level": 0,
    "sb": "yes",
    "hessian_approximation": "limited-memory",
}


class PathObservabilityModel:
    """CasADi Functions of the path coefficients, built once.

    ``gramian_fn`` is an MX graph over SX pieces (the loop's start and
    commands, and the horizon's ``mapaccum`` of one SX hold interval), so the
    NLP's Jacobians are built from the small interval's derivatives (0.9 s)
    rather than by differentiating one inlined 114 000-operation SX graph
    (6.6 s); ``constraint_fn`` is SX.

    Parameters
    ----------
    setup : FoilObservabilitySetup
        Flow model, nominal γ, noise and state scales.
    dynamics : workbench.models.foil.FoilDynamicsParams
        Plant and controller (§5.3).
    geometry : PathGeometry
        Constraint geometry and limits.
    n_harmonics : int
        K of the Fourier path.
    n_periods : int
        Horizon in street periods ``a/U``.
    sample_rate : float
        Controller (sample-and-hold) and measurement rate of the objective
        [Hz] (20 Hz, §5.3.3).
    constraint_rate : float
        Rate of the constraint nodes [Hz], an integer multiple of
        ``sample_rate`` (denser than the samples so the path cannot slip a
        vortex between two samples).
    phi_start : float
        Street phase at t = 0 [rad].
    rk4_steps : int
        RK4 steps per sample interval of the gramian's variational equations.
    evaluation : {"auto", "compiled", "virtual-machine"}
        How the NLP evaluates the gramian and its Jacobian
        (:func:`~workbench.observability.compiled.compile_function`; the
        numbers are the same either way).
    cache_dir : path-like, optional
        Folder of the compiled libraries (default: the user cache).

    Attributes
    ----------
    gramian_fn : casadi.Function
        ``c -> W̃`` (MX over SX pieces): symbolic-callable (SX or MX) and
        differentiable, for derivations and tests.
    nlp_gramian_fn : casadi.Function
        The same map as the NLP and every numeric evaluation call it: compiled
        with its exact Jacobian, or ``gramian_fn`` itself (MX arguments only).
    compiled : CompiledFunction
        How ``nlp_gramian_fn`` was obtained (evaluation, cache hit, compile time).
    """

    def __init__(
        self,
        setup,
        dynamics,
        geometry: PathGeometry,
        *,
        n_harmonics: int,
        n_periods: int = 1,
        sample_rate: float = 20.0,
        constraint_rate: float = 100.0,
        phi_start: float = 0.0,
        rk4_steps: int = PATH_RK4_STEPS,
        evaluation: str = "auto",
        cache_dir=None,
    ):
        from workbench.models.foil import phase_rate

        self.setup, self.dynamics, self.geometry = setup, dynamics, geometry
        self.path = FourierPath(n_harmonics)
        if isinstance(n_periods, bool) or not isinstance(n_periods, int) or n_periods < 1:
            raise ParameterError(
                "n_periods", f"n_periods must be an integer >= 1 (got {n_periods!r})", n_periods
            )
        self.n_periods = n_periods
        self.tau = n_periods * setup.period
        self.omega = phase_rate(dynamics)
        self.phi_start = float(phi_start)
        self.sample_rate = float(sample_rate)
        self.n_holds = self._count(self.sample_rate, "sample_rate")
        self.constraint_rate = float(constraint_rate)
        sub = self.constraint_rate / self.sample_rate
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ParameterError(
                "constraint_rate",
                f"constraint_rate must be an integer multiple "
                f"of sample_rate (got {constraint_rate!r} Hz and "
                f"{sample_rate!r} Hz)",
                constraint_rate,
            )
        self.substeps = int(round(sub))
        self.rk4_steps = rk4_steps
        nc = self.path.n_coefficients
        self._c = ca.SX.sym("c", nc)
        #: gramian evaluators of other measurement rates (check_rate, ...), each built once
        self._rate_fns: dict = {}
        # the loop along y_ref(·; c) in symbols, once: its commands feed the gramian and its
        # trajectory at the constraint nodes the constraints
        self._run = self._loop(self._c, self.substeps)
        self.gramian_fn = self._gramian_function(self.sample_rate)
        self.compiled = compile_function(
            self.gramian_fn, evaluation=evaluation, cache_dir=cache_dir
        )
        self.nlp_gramian_fn = self.compiled.function
        g, fam = self._constraint_expressions(self._c)
        self.constraint_families = fam
        self.constraint_fn = ca.Function("path_constraints", [self._c], [g], ["c"], ["g"])

    # ------------------------------------------------------------ building
    def _count(self, rate: float, name: str) -> int:
        n = self.tau * rate
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ParameterError(
                name,
                f"tau * rate must be a positive integer (got {self.tau!r} s x {rate!r} Hz)",
                rate,
            )
        return int(round(n))

    def start_state(self, c):
        """``(φ_s, y_ref(φ_s), ẏ_ref(φ_s), γ)``: the loop starts on the reference (§5.4.1)."""
        ref = FourierReference(self.path, c)
        return [
            self.phi_start,
            ref.value(self.phi_start),
            ref.rate(self.phi_start, self.omega),
            self.setup.gamma,
        ]

    def _loop(self, c, substeps: int = 1) -> dict:
        """The sample-and-hold loop along ``y_ref(·; c)`` from the reference (symbols or numbers)."""
        from workbench.observability.foil_horizon import sample_and_hold

        return sample_and_hold(
            self.dynamics,
            FourierReference(self.path, c),
            self.start_state(c),
            self.n_holds,
            1.0 / self.sample_rate,
            substeps=substeps,
        )

    def _gramian_function(self, rate: float) -> ca.Function:
        """``W(c) -> W̃`` (3×3, scaled, MX) of the objective: pressures sampled at ``rate`` along the loop.

        The loop's commands ``α_k(c)`` are the held inputs of a
        :func:`~workbench.observability.foil_horizon.foil_horizon_gramian`, which
        integrates the plant and its variational equations between samples (RK4).
        """
        from workbench.observability.foil_horizon import foil_horizon_gramian

        self._count(rate, "rate")
        horizon = foil_horizon_gramian(
            self.setup,
            self.dynamics,
            self.tau,
            control_rate=self.sample_rate,
            sample_rate=rate,
            rk4_steps=self.rk4_steps,
            expand=False,
        )
        c = self._c
        start = _affine_function("start_state", c, ca.vertcat(*self.start_state(c)))
        holds = _affine_function("alpha_holds", c, ca.vertcat(*self._run["alpha_holds"]))
        cm = ca.MX.sym("c", c.numel())
        W = horizon.gramian_function(start(cm), holds(cm))
        return ca.Function(f"gramian_{rate:g}Hz", [cm], [W], ["c"], ["W"])

    def _check_horizon(self, rate: float):
        """The loop's gramian at another measurement rate, evaluated numerically (MX graph:
        a check rate is evaluated a few times, its larger graph is not worth expanding)."""
        from workbench.observability.foil_horizon import foil_horizon_gramian

        g = self._rate_fns.get(rate)
        if g is None:
            self._count(rate, "rate")
            g = self._rate_fns[rate] = foil_horizon_gramian(
                self.setup,
                self.dynamics,
                self.tau,
                control_rate=self.sample_rate,
                sample_rate=rate,
                rk4_steps=self.rk4_steps,
                expand=False,
            )
        return g

    def _scales(self) -> dict:
        """Scale of each constraint family (so that every scaled constraint is O(1))."""
        geo = self.geometry
        return {
            "wall_upper": geo.wall_half_width,
            "wall_lower": geo.wall_half_width,
            "alpha_upper": geo.alpha_max,
            "alpha_lower": geo.alpha_max,
            "sensor_vortex": max(geo.min_sensor_vortex_distance, 1e-3) ** 2,
            "vortex_body": (geo.r0 + geo.min_vortex_body_clearance) ** 2,
            "vortex_trailing_edge": max(geo.min_vortex_trailing_edge_distance, 1e-3) ** 2,
        }

    def _node_values(self, run):
        """(φ, y_v, α in force) at the constraint nodes ``t_j = j / constraint_rate``."""
        n = self.n_holds * self.substeps
        return zip(run["phi"][:n], run["y"][:n], run["alpha"][:n])

    def _constraint_expressions(self, c):
        run = self._run
        scale = self._scales()
        exprs, fams = [], []
        for j, (p, y, alpha) in enumerate(self._node_values(run)):
            # α is held over the hold: its limits once per hold
            for fam, g in node_constraints(
                self.geometry, float(p), y, alpha, alpha_limits=j % self.substeps == 0
            ):
                exprs.append(g / scale[fam])
                fams.append(fam)
        return ca.vertcat(*exprs), tuple(fams)

    # ------------------------------------------------------------ evaluation
    def gramian(self, c, rate: float | None = None) -> np.ndarray:
        """Scaled gramian of path ``c`` along the loop, sampled at ``rate`` (default: the objective's)."""
        rate = self.sample_rate if rate is None else float(rate)
        c = np.asarray(c, dtype=float)
        if rate == self.sample_rate:
            return np.asarray(self.nlp_gramian_fn(c))
        run = self._loop(c)
        return self._check_horizon(rate).gramian(
            [float(v) for v in self.start_state(c)], np.array(run["alpha_holds"], dtype=float)
        )

    def on_reference_gramian(self, c, rate: float) -> np.ndarray:
        """The ideal-tracking gramian at ``rate`` (the foil exactly on ``y_ref``, α of Eq. 5.27 on it).

        With the foil on the reference the transition matrix of (φ, y_v, γ)
        is the identity, so ``W̃ = (1/f) Σ_k D H_xᵀ H_x D / R_p`` at
        ``φ_k = φ_s + ωk/f``: the Δt → 0 limit of the sample-and-hold loop
        (its difference from :meth:`gramian` is the hold error, errata E5.4-3).
        """
        from workbench.models.foil import feedback_linearising_alpha

        c = np.asarray(c, dtype=float)
        ref = FourierReference(self.path, c)
        phis = self.phi_start + self.omega * np.arange(self._count(float(rate), "rate")) / rate
        ys = ref.value(phis)
        # Eq. 5.27 is arithmetic: one vectorised evaluation over all nodes
        alphas = np.asarray(
            feedback_linearising_alpha(phis, ys, ref.rate(phis, self.omega), ref, self.dynamics),
            dtype=float,
        )
        X = np.vstack([phis, ys, np.full(phis.size, self.setup.gamma)])
        J = np.asarray(
            self.setup.model().measurement_jacobian_function().map(phis.size)(X, alphas[None, :])[1]
        )  # n_p × 3K
        D = np.diag(self.setup.state_scale)
        G = np.vstack(np.hsplit(J, phis.size)) @ D
        W = (G.T @ G) / (rate * self.setup.R_p)
        return 0.5 * (W + W.T)

    def constraints(self, c) -> np.ndarray:
        """Scaled constraint values (≥ 0 when admissible)."""
        return np.asarray(self.constraint_fn(np.asarray(c, dtype=float))).ravel()

    def violation(self, c) -> float:
        """Largest scaled violation ``max(0, −min g)``."""
        return float(max(0.0, -np.min(self.constraints(c))))

    def violation_at_rate(self, c, rate: float) -> float:
        """Largest scaled violation on an independent node grid at ``rate`` [Hz], in floats.

        The loop is simulated without the CasADi graph
        (``workbench.models.foil.simulate_closed_loop``, with saturation) and
        the state between its samples from the exact hold solution, so this
        checks both the optimum between the NLP's nodes and the graph.
        """
        from workbench.models.foil import cross_stream_step, simulate_closed_loop

        sub = rate / self.sample_rate
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ParameterError(
                "rate", f"rate must be an integer multiple of sample_rate (got {rate!r} Hz)", rate
            )
        sub = int(round(sub))
        c = np.asarray(c, dtype=float)
        x0 = [float(v) for v in self.start_state(c)]
        hold = 1.0 / self.sample_rate
        run = simulate_closed_loop(
            self.dynamics,
            FourierReference(self.path, c),
            t_final=self.tau,
            x0=x0,
            control_period=hold,
        )
        geo, scale = self.geometry, self._scales()
        worst = 0.0
        for k in range(self.n_holds):
            for j in range(sub):
                y, _ = cross_stream_step(
                    run.y_v[k], run.y_dot[k], run.alpha[k], j * hold / sub, self.dynamics
                )
                phi = run.phi[k] + self.omega * j * hold / sub
                # the motion follows the applied (saturated) α; the α limit judges the command
                for fam, g in node_constraints(geo, float(phi), y, float(run.alpha_command[k])):
                    worst = max(worst, -g / scale[fam])
        return float(worst)

    def active_families(self, c, tol: float = ACTIVE_TOL) -> list[str]:
        """Constraint families with a scaled slack below ``tol`` at ``c``."""
        g = self.constraints(c)
        fams = np.array(self.constraint_families)
        return sorted(set(fams[g < tol].tolist()))

    def nu(self, c, rate: float | None = None) -> float:
        """ν = 1/λ_min of :meth:`gramian`."""
        return observability_indices(self.gramian(c, rate)).nu


def _affine_function(name: str, c: ca.SX, expr: ca.SX) -> ca.Function:
    """``c -> expr`` as ``A c + b`` when ``expr`` is affine in ``c``, else as the expression.

    The loop's start and commands are affine in the Fourier coefficients (the
    reference is linear in them at fixed phases, Eq. 5.27 and the hold
    solution of Eq. 5.25 are linear in the state and the reference): the
    80 commands of the §5.5.1 horizon are then one 80 × 9 product instead of
    a 7 000-operation recursion, in the graph and in its derivatives (the
    generated Jacobian's C shrinks by half).
    """
    J = ca.jacobian(expr, c)
    if ca.depends_on(J, c):
        return ca.Function(name, [c], [expr])
    A = ca.evalf(J)
    b = ca.evalf(ca.substitute(expr, c, ca.SX.zeros(c.sparsity())))
    return ca.Function(name, [c], [ca.mtimes(A, c) + b])


@dataclass(frozen=True)
class SinusoidSearch(Result):
    """Grid search over sinusoids ``A0 cos(φ + φ0) − h/2`` under the constraints.

    ``success`` is False (status ``"none-admissible"``) when no grid sinusoid
    satisfies the constraints; ``best`` is then None and ``nu_best`` infinite.
    """

    A0: np.ndarray
    phi0: np.ndarray
    nu: np.ndarray  # (nA, nP)
    violation: np.ndarray  # (nA, nP), scaled
    best: tuple[float, float] | None
    nu_best: float
    coefficients_best: np.ndarray | None


def best_admissible_sinusoid(model: PathObservabilityModel, A0_grid, phi0_grid) -> SinusoidSearch:
    """Best ν among admissible sinusoids on the grid (``best=None`` if none is)."""
    A0_grid, phi0_grid = np.asarray(A0_grid, float), np.asarray(phi0_grid, float)
    K = model.path.n_harmonics
    C = np.array(
        [
            [
                sinusoid_coefficients(a, p, offset=-0.5 * model.geometry.h, n_harmonics=K)
                for p in phi0_grid
            ]
            for a in A0_grid
        ]
    ).reshape(-1, 2 * K + 1)
    Wm = model.nlp_gramian_fn.map(C.shape[0])
    Gm = model.constraint_fn.map(C.shape[0])
    # column block n of the mapped output is W of grid point n
    W = np.asarray(Wm(C.T)).reshape(3, 3, C.shape[0], order="F").transpose(2, 0, 1)
    g = np.asarray(Gm(C.T))
    viol = np.maximum(0.0, -g.min(axis=0)).reshape(A0_grid.size, phi0_grid.size)
    nu = np.array([observability_indices(w).nu for w in W]).reshape(viol.shape)
    ok = (viol == 0.0) & np.isfinite(nu)
    if not np.any(ok):
        return SinusoidSearch(
            A0_grid,
            phi0_grid,
            nu,
            viol,
            None,
            math.inf,
            None,
            success=False,
            status="none-admissible",
            message=f"no admissible sinusoid among {nu.size} grid points",
        )
    i, j = np.unravel_index(np.argmin(np.where(ok, nu, np.inf)), nu.shape)
    return SinusoidSearch(
        A0_grid,
        phi0_grid,
        nu,
        viol,
        (float(A0_grid[i]), float(phi0_grid[j])),
        float(nu[i, j]),
        C.reshape(A0_grid.size, phi0_grid.size, -1)[i, j],
        status="found",
        message=f"{int(np.count_nonzero(ok))} admissible of "
        f"{nu.size}; best nu = {float(nu[i, j]):.6g}",
    )


@dataclass(frozen=True)
class PathSolve(Result):
    """One IPOPT run (``status`` = ``ipopt_status``, ``success`` = IPOPT's).

    ``warm_start``: the run started from the multipliers of an earlier
    converged run (its coefficients are still its own start's).
    """

    coefficients: np.ndarray
    nu: float
    ipopt_status: str
    iterations: int
    solve_time: float
    constraint_violation: float
    warm_start: bool = False


@dataclass(frozen=True)
class PathOptimizationResult(Result):
    """Best of several IPOPT starts, with its certificates.

    ``success``: at least one start converged (the coefficients are then
    the best converged start's); ``status`` is that start's IPOPT status;
    ``n_starts_converged`` counts the converged starts and ``message`` names
    every start that did not converge with its IPOPT status.
    """

    coefficients: np.ndarray
    nu: float
    ipopt_status: str
    iterations: int
    solve_time: float
    constraint_violation: float
    active_constraints: list[str]
    solves: list[PathSolve] = field(default_factory=list)
    derived = ("n_starts_converged",)

    @property
    def n_starts_converged(self) -> int:
        """Number of starts whose IPOPT run succeeded."""
        return sum(1 for s in self.solves if s.success)


@dataclass
class _PathNLP:
    """The NLP of one objective, its bounds, and its IPOPT solvers (cold, warm: built once)."""

    problem: dict
    bounds: tuple
    n_c: int
    lam_ref: float
    ipopt_options: dict
    solvers: dict = field(default_factory=dict)

    def solver(self, warm: bool) -> ca.Function:
        s = self.solvers.get(warm)
        if s is None:
            ipopt = dict(self.ipopt_options, **({"warm_start_init_point": "yes"} if warm else {}))
            s = self.solvers[warm] = ca.nlpsol(
                "observability_path",
                "ipopt",
                self.problem,
                {"ipopt": ipopt, "print_time": False, "error_on_fail": False},
            )
        return s


def _initial_point(model, nlp: _PathNLP, c0, objective) -> np.ndarray:
    """``z0`` of a start: its coefficients and, for the epigraph, ``t0 = λ_min/2`` and
    the Cholesky factor of ``W̃/s − t0 I`` (strictly feasible)."""
    if objective != "lambda_min":
        return np.asarray(c0, dtype=float)
    W0 = model.gramian(c0) / nlp.lam_ref
    lam0 = float(np.linalg.eigvalsh(W0)[0])
    t0 = 0.5 * lam0
    M = W0 - t0 * np.eye(3)
    L0 = np.linalg.cholesky(M + 1e-12 * np.eye(3)) if lam0 > 0 else np.eye(3) * 1e-3
    return np.concatenate([c0, [t0], L0[np.tril_indices(3)]])


def _solve_once(model, nlp: _PathNLP, c0, objective, multipliers=None):
    """One IPOPT run from ``c0`` (with ``multipliers`` = (lam_x, lam_g) of a converged run:
    a warm start of the duals); returns the PathSolve and this run's multipliers."""
    z0 = _initial_point(model, nlp, c0, objective)
    lbx, ubx, lbg, ubg = nlp.bounds
    solver = nlp.solver(multipliers is not None)
    args = dict(x0=z0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if multipliers is not None:
        args.update(lam_x0=multipliers[0], lam_g0=multipliers[1])
    t_start = time.perf_counter()
    sol = solver(**args)
    elapsed = time.perf_counter() - t_start
    stats = solver.stats()
    c = np.asarray(sol["x"]).ravel()[: nlp.n_c]
    status = stats.get("return_status", "unknown")
    iterations = int(stats.get("iter_count", -1))
    warm = multipliers is not None
    run = PathSolve(
        c,
        model.nu(c),
        status,
        iterations,
        elapsed,
        model.violation(c),
        warm,
        success=bool(stats.get("success", False)),
        status=status,
        message=f"IPOPT {status} after {iterations} iterations"
        + (" (multipliers warm-started)" if warm else ""),
    )
    return run, (np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())


def _build_nlp(
    model: PathObservabilityModel, objective: str, lam_ref: float, ipopt_options
) -> _PathNLP:
    nc = model.path.n_coefficients
    c = ca.MX.sym("c", nc)
    W = model.nlp_gramian_fn(c) / lam_ref
    g_path = model.constraint_fn(c)
    n_g = g_path.shape[0]
    if objective == "lambda_min":
        t = ca.MX.sym("t")
        Lv = ca.MX.sym("L", 6)
        idx = list(zip(*np.tril_indices(3)))
        L = ca.vertcat(
            *[
                ca.horzcat(*[Lv[idx.index((i, j))] if j <= i else 0 for j in range(3)])
                for i in range(3)
            ]
        )
        E = W - t * ca.MX.eye(3) - L @ L.T
        eq = ca.vertcat(*[E[i, j] for i, j in idx])
        z = ca.vertcat(c, t, Lv)
        f = -t
        g = ca.vertcat(g_path, eq)
        lbg = np.concatenate([np.zeros(n_g), np.zeros(6)])
        ubg = np.concatenate([np.full(n_g, np.inf), np.zeros(6)])
        lbx = np.full(nc + 7, -np.inf)
        lbx[nc] = EPIGRAPH_T_LOWER
        for k, (i, j) in enumerate(idx):
            if i == j:
                lbx[nc + 1 + k] = 0.0
        ubx = np.full(nc + 7, np.inf)
    elif objective == "log_det":
        z, f, g = c, -ca.log(ca.det(W)), g_path
        lbg, ubg = np.zeros(n_g), np.full(n_g, np.inf)
        lbx, ubx = np.full(nc, -np.inf), np.full(nc, np.inf)
    else:
        raise ParameterError(
            "objective",
            f"objective must be one of ('lambda_min', 'log_det') (got {objective!r})",
            objective,
        )
    return _PathNLP(
        {"x": z, "f": f, "g": g}, (lbx, ubx, lbg, ubg), nc, lam_ref, dict(ipopt_options)
    )


def optimize_path(
    model: PathObservabilityModel,
    start,
    *,
    n_starts: int = 4,
    start_spread: float = 0.01,
    rng: np.random.Generator,
    objective: str = "lambda_min",
    ipopt_options=None,
    warm_start_multipliers: bool = True,
) -> PathOptimizationResult:
    """Maximise λ_min of the path gramian from ``start`` and ``n_starts − 1`` perturbations.

    Parameters
    ----------
    model : PathObservabilityModel
    start : array_like
        Warm start coefficients (the best admissible sinusoid).
    n_starts : int
        Number of IPOPT runs: the warm start, then perturbations
        ``start + N(0, start_spread²)`` drawn from ``rng``.
    start_spread : float
        Standard deviation of the perturbations [m].
    rng : numpy.random.Generator
    objective : {"lambda_min", "log_det"}
    ipopt_options : dict, optional
        Overrides of :data:`DEFAULT_IPOPT`.
    warm_start_multipliers : bool
        Start every run after the first converged one from that run's
        multipliers (IPOPT ``warm_start_init_point``; the primal start is
        still the run's own).  False: every run from IPOPT's default
        initialisation.

    Returns
    -------
    PathOptimizationResult
        The best *successful* run (``success=False`` with the failing status
        if none succeeded; its coefficients are then not to be used).
    """
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(
            "rng", f"rng must be a numpy.random.Generator (got {type(rng).__name__})"
        )
    if isinstance(n_starts, bool) or not isinstance(n_starts, int) or n_starts < 1:
        raise ParameterError(
            "n_starts", f"n_starts must be an integer >= 1 (got {n_starts!r})", n_starts
        )
    if not (math.isfinite(start_spread) and start_spread >= 0):
        raise ParameterError(
            "start_spread", f"start_spread must be >= 0 (got {start_spread!r}) m", start_spread
        )
    if not isinstance(warm_start_multipliers, bool):
        raise ParameterError(
            "warm_start_multipliers",
            f"warm_start_multipliers must be True or False (got {warm_start_multipliers!r})",
        )
    start = np.asarray(start, dtype=float)
    opts = dict(DEFAULT_IPOPT, **(ipopt_options or {}))
    lam_ref = float(np.linalg.eigvalsh(model.gramian(start))[0])
    if not (math.isfinite(lam_ref) and lam_ref > 0):
        lam_ref = float(np.linalg.eigvalsh(model.gramian(start))[-1]) or 1.0
    nlp = _build_nlp(model, objective, lam_ref, opts)
    starts = [start] + [
        start + rng.normal(0.0, start_spread, size=start.size) for _ in range(n_starts - 1)
    ]
    solves, duals = [], None
    for s in starts:
        run, mult = _solve_once(model, nlp, s, objective, duals)
        solves.append(run)
        if warm_start_multipliers and duals is None and run.success:
            duals = mult
    good = [s for s in solves if s.success]
    if good:
        best = min(good, key=lambda s: s.nu)
        msg = f"{len(good)}/{len(solves)} starts converged; best nu = {best.nu:.6g}"
        failed = [
            f"start {i}: {s.ipopt_status} after {s.iterations} iterations"
            for i, s in enumerate(solves)
            if not s.success
        ]
        if failed:
            msg += " (" + "; ".join(failed) + ")"
    else:
        best = solves[0]
        msg = (
            f"no start converged (statuses {[s.ipopt_status for s in solves]}); "
            "the coefficients are the last iterate of the warm start and must not be used"
        )
    return PathOptimizationResult(
        best.coefficients,
        best.nu,
        best.ipopt_status,
        best.iterations,
        best.solve_time,
        best.constraint_violation,
        model.active_families(best.coefficients),
        solves,
        success=bool(good),
        status=best.ipopt_status,
        message=msg,
    )
