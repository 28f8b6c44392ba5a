"""Baseline of ``bench_observability``: the path NLP as it was before issue 15.

Frozen copy of the pre-issue-15 ``workbench.optimize.observability_path``
formulation, kept only so that ``make bench`` measures the new one against it
in the same run (issue 15: "ratio in one run against the current formulation
kept as the baseline").  The model: the objective is the explicit
on-reference gramian (the foil exactly on ``y_ref``), the constraints
on-reference at ``constraint_rate`` nodes within the old fixed 0.45 m
relevance window, every expression built on MX symbols node by node,
evaluated by CasADi's virtual machine.  The sinusoid search and the IPOPT
driver are frozen as they were too (every start from IPOPT's default
initialisation); only the result types are the library's.
Not part of the library; do not import it elsewhere.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from workbench.observability.indices import observability_indices
from workbench.optimize.fourier_path import FourierPath, FourierReference, sinusoid_coefficients
from workbench.optimize.observability_path import (
    DEFAULT_IPOPT,
    PathOptimizationResult,
    PathSolve,
    SinusoidSearch,
)
from workbench.optimize.path_constraints import RELEVANCE_WINDOW, PathGeometry, node_constraints
from workbench.params import ParameterError

__all__ = ["PathObservabilityModel", "best_admissible_sinusoid", "optimize_path"]

#: A scaled constraint with slack below this is reported as active.
ACTIVE_TOL = 1e-4


class PathObservabilityModel:
    """CasADi Functions of the path coefficients, built once.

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
        Measurement rate of the objective [Hz] (20 Hz, §5.3.3).
    constraint_rate : float
        Rate of the constraint nodes [Hz] (denser than the samples so the
        path cannot slip a vortex between two samples).
    phi_start : float
        Street phase at t = 0 [rad].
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
        self.constraint_rate = float(constraint_rate)
        nc = self.path.n_coefficients
        self._c = ca.MX.sym("c", nc)
        self.gramian_fn = self._gramian_function(self.sample_rate)
        #: gramian Functions of other rates (check_rate, ...), each built once
        self._rate_fns = {self.sample_rate: self.gramian_fn}
        g, fam = self._constraint_expressions(self._c, self.constraint_rate)
        self.constraint_families = fam
        self.constraint_fn = ca.Function("path_constraints", [self._c], [g], ["c"], ["g"])

    # ------------------------------------------------------------ building
    def _nodes(self, rate: float) -> np.ndarray:
        n = self.tau * rate
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ParameterError(
                "sample_rate",
                f"tau * rate must be a positive integer (got {self.tau!r} s x {rate!r} Hz)",
                rate,
            )
        return self.phi_start + self.omega * np.arange(int(round(n))) / rate

    def _alpha(self, c, phi):
        from workbench.models.foil import feedback_linearising_alpha

        ref = FourierReference(self.path, c)
        y = ref.value(phi)
        return y, feedback_linearising_alpha(phi, y, ref.rate(phi, self.omega), ref, self.dynamics)

    def _gramian_function(self, rate: float) -> ca.Function:
        """``W(c) -> W̃`` (3×3, scaled) for pressures sampled at ``rate``."""
        phis = self._nodes(rate)
        c = self._c
        ys, alphas = zip(*(self._alpha(c, float(p)) for p in phis))
        X = ca.vertcat(ca.DM(phis).T, ca.horzcat(*ys), ca.DM.ones(1, len(phis)) * self.setup.gamma)
        A = ca.horzcat(*alphas)
        Hj = self.setup.model().measurement_jacobian_function().map(len(phis))
        J = Hj(x=X, alpha=A)["dp_dx"]  # n_p × 3N
        D = ca.DM(np.diag(self.setup.state_scale))
        G = ca.vertcat(*ca.horzsplit(J, 3)) @ D  # (n_p N) × 3
        W = (G.T @ G) / (rate * self.setup.R_p)
        return ca.Function(f"gramian_{rate:g}Hz", [c], [0.5 * (W + W.T)], ["c"], ["W"])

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

    def _constraint_expressions(self, c, rate):
        geo = self.geometry
        scale = self._scales()
        exprs, fams = [], []
        for p in self._nodes(rate):
            y, alpha = self._alpha(c, float(p))
            for fam, g in node_constraints(geo, float(p), y, alpha, window=RELEVANCE_WINDOW):
                exprs.append(g / scale[fam])
                fams.append(fam)
        return ca.vertcat(*exprs), tuple(fams)

    # ------------------------------------------------------------ evaluation
    def gramian(self, c, rate: float | None = None) -> np.ndarray:
        """Scaled gramian of path ``c`` sampled at ``rate`` (default: the objective's)."""
        rate = self.sample_rate if rate is None else float(rate)
        fn = self._rate_fns.get(rate)
        if fn is None:
            fn = self._rate_fns[rate] = self._gramian_function(rate)
        return np.asarray(fn(np.asarray(c, dtype=float)))

    def constraints(self, c) -> np.ndarray:
        """Scaled constraint values (≥ 0 when admissible)."""
        return np.asarray(self.constraint_fn(np.asarray(c, dtype=float))).ravel()

    def violation(self, c) -> float:
        """Largest scaled violation ``max(0, −min g)``."""
        return float(max(0.0, -np.min(self.constraints(c))))

    def violation_at_rate(self, c, rate: float) -> float:
        """Largest scaled violation on an independent node grid at ``rate`` [Hz], in floats.

        Evaluated without the CasADi graph (numpy path, numeric feedback law),
        so it checks both the optimum between the NLP's nodes and the graph.
        """
        from workbench.models.foil import feedback_linearising_alpha

        geo = self.geometry
        ref = FourierReference(self.path, np.asarray(c, dtype=float))
        scale = self._scales()
        worst = 0.0
        for p in self._nodes(rate):
            y = ref.value(float(p))
            a = feedback_linearising_alpha(
                float(p), y, ref.rate(float(p), self.omega), ref, self.dynamics
            )
            for fam, g in node_constraints(geo, float(p), y, a, window=RELEVANCE_WINDOW):
                worst = max(worst, -g / scale[fam])
        return float(worst)

    def active_families(self, c, tol: float = ACTIVE_TOL) -> list[str]:
        g = self.constraints(c)
        fams = np.array(self.constraint_families)
        return sorted(set(fams[g < tol].tolist()))

    def nu(self, c, rate: float | None = None) -> float:
        return observability_indices(self.gramian(c, rate)).nu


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
    Wm = model.gramian_fn.map(C.shape[0])
    Gm = model.constraint_fn.map(C.shape[0])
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
    )


def _solve_once(model, nlp_fns, c0, objective) -> PathSolve:
    solver, lbx_fn, n_c, lam_ref = nlp_fns
    W0 = model.gramian(c0) / lam_ref
    if objective == "lambda_min":
        lam0 = float(np.linalg.eigvalsh(W0)[0])
        t0 = 0.5 * lam0
        M = W0 - t0 * np.eye(3)
        L0 = np.linalg.cholesky(M + 1e-12 * np.eye(3)) if lam0 > 0 else np.eye(3) * 1e-3
        z0 = np.concatenate([c0, [t0], L0[np.tril_indices(3)]])
    else:
        z0 = np.asarray(c0, dtype=float)
    lbx, ubx, lbg, ubg = lbx_fn
    t_start = time.perf_counter()
    sol = solver(x0=z0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    elapsed = time.perf_counter() - t_start
    stats = solver.stats()
    c = np.asarray(sol["x"]).ravel()[:n_c]
    status = stats.get("return_status", "unknown")
    iterations = int(stats.get("iter_count", -1))
    return PathSolve(
        c,
        model.nu(c),
        status,
        iterations,
        elapsed,
        model.violation(c),
        success=bool(stats.get("success", False)),
        status=status,
    )


def _build_solver(model: PathObservabilityModel, objective: str, lam_ref: float, ipopt_options):
    nc = model.path.n_coefficients
    c = ca.MX.sym("c", nc)
    W = model.gramian_fn(c) / lam_ref
    g_path = model.constraint_fn(c)
    n_g = g_path.shape[0]
    if objective != "lambda_min":
        raise ParameterError("objective", "the baseline keeps only objective='lambda_min'")
    t = ca.MX.sym("t")
    Lv = ca.MX.sym("L", 6)
    idx = list(zip(*np.tril_indices(3)))
    L = ca.vertcat(
        *[ca.horzcat(*[Lv[idx.index((i, j))] if j <= i else 0 for j in range(3)]) for i in range(3)]
    )
    E = W - t * ca.MX.eye(3) - L @ L.T
    eq = ca.vertcat(*[E[i, j] for i, j in idx])
    z = ca.vertcat(c, t, Lv)
    g = ca.vertcat(g_path, eq)
    lbg = np.concatenate([np.zeros(n_g), np.zeros(6)])
    ubg = np.concatenate([np.full(n_g, np.inf), np.zeros(6)])
    lbx = np.full(nc + 7, -np.inf)
    for k, (i, j) in enumerate(idx):
        if i == j:
            lbx[nc + 1 + k] = 0.0
    ubx = np.full(nc + 7, np.inf)
    opts = {"ipopt": dict(ipopt_options), "print_time": False, "error_on_fail": False}
    solver = ca.nlpsol("observability_path", "ipopt", {"x": z, "f": -t, "g": g}, opts)
    return solver, (lbx, ubx, lbg, ubg), nc, lam_ref


def optimize_path(
    model: PathObservabilityModel,
    start,
    *,
    n_starts: int = 4,
    start_spread: float = 0.01,
    rng: np.random.Generator,
    objective: str = "lambda_min",
    ipopt_options=None,
) -> PathOptimizationResult:
    """Maximise λ_min from ``start`` and ``n_starts − 1`` perturbations, each start cold."""
    start = np.asarray(start, dtype=float)
    opts = dict(DEFAULT_IPOPT, **(ipopt_options or {}))
    lam_ref = float(np.linalg.eigvalsh(model.gramian(start))[0])
    if not (math.isfinite(lam_ref) and lam_ref > 0):
        lam_ref = float(np.linalg.eigvalsh(model.gramian(start))[-1]) or 1.0
    fns = _build_solver(model, objective, lam_ref, opts)
    starts = [start] + [
        start + rng.normal(0.0, start_spread, size=start.size) for _ in range(n_starts - 1)
    ]
    solves = [_solve_once(model, fns, s, objective) for s in starts]
    good = [s for s in solves if s.success]
    best = min(good, key=lambda s: s.nu) if good else solves[0]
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
    )
