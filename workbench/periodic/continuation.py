"""Continuation of periodic orbits in one parameter, tracking Floquet multipliers.

Two predictor–corrector schemes over the shooting equations of
:mod:`workbench.periodic.shooting` (``z = (x_0, ..., x_{N-1}, T)``, parameter
``lam = p[k]``):

* natural continuation: step ``lam``, secant predictor in ``z``, Newton in ``z``;
* pseudo-arclength: unknowns ``y = (z, lam)``, tangent predictor
  ``y + h t`` with ``t`` spanning the null space of ``[R_z  R_lam]``, Newton on
  ``R(y) = 0`` plus ``t . (y - y_pred) = 0``; passes folds.

The phase condition's reference is the previous point on the branch.  Every
accepted point carries its Newton residual and Floquet multipliers; the run
stops at a parameter bound, a period bound (the approach of a homoclinic or
heteroclinic orbit, where ``T -> inf``), or when the step size falls below
``h_min`` (reported as such, never silently).

References
----------
Allgower & Georg, *Introduction to Numerical Continuation Methods* (2003);
Seydel (2010), ch. 4 and 7.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from workbench.params import ParameterError, check_finite, check_positive
from workbench.periodic.floquet import floquet_analysis
from workbench.numeric.flow_map import FlowMap
from workbench.periodic.shooting import ShootingResult, ShootingSystem

__all__ = ["ContinuationOptions", "BranchPoint", "Branch", "continue_periodic_orbit"]


@dataclass(frozen=True)
class ContinuationOptions:
    """Continuation settings.

    Parameters
    ----------
    method : {"pseudo-arclength", "natural"}
    h0, h_min, h_max : float
        Initial, minimum and maximum step (in the parameter for natural
        continuation, in arclength of ``(z, lam)`` otherwise).
    max_points : int
        Maximum number of accepted points.
    lam_min, lam_max : float
        Parameter bounds (stop when left).
    period_max : float
        Stop once the period exceeds this [s] (``inf``: never).
    tol : float
        Newton residual tolerance of the corrector.
    max_newton : int
        Corrector iterations before the step is halved.
    n_segments : int
        Shooting segments (multiple shooting keeps long periods well conditioned).
    """

    method: Literal["pseudo-arclength", "natural"] = "pseudo-arclength"
    h0: float = 0.05
    h_min: float = 1e-6
    h_max: float = 0.5
    max_points: int = 200
    lam_min: float = -np.inf
    lam_max: float = np.inf
    period_max: float = np.inf
    tol: float = 1e-10
    max_newton: int = 8
    n_segments: int = 4

    def __post_init__(self) -> None:
        if self.method not in ("pseudo-arclength", "natural"):
            raise ParameterError("method", f"method must be one of ['pseudo-arclength', 'natural'] "
                                 f"(got {self.method!r})", self.method)
        for name in ("h_min", "h_max", "tol"):
            check_positive(name, getattr(self, name), what="a continuation setting")
        check_finite("h0", self.h0, what="the signed initial step")
        if not self.h_min <= abs(self.h0) <= self.h_max:
            raise ParameterError("h0", f"h0 must satisfy h_min <= |h0| <= h_max (got h0={self.h0}, "
                                 f"h_min={self.h_min}, h_max={self.h_max})", self.h0)


@dataclass(frozen=True)
class BranchPoint:
    """One accepted point of a branch."""

    lam: float
    period: float
    x0: np.ndarray
    residual_norm: float
    newton_iterations: int
    multipliers: np.ndarray
    trivial_error: float
    stable: bool


@dataclass
class Branch:
    """A continued branch of periodic orbits."""

    points: list[BranchPoint] = field(default_factory=list)
    status: str = ""
    message: str = ""

    @property
    def lam(self) -> np.ndarray:
        return np.array([pt.lam for pt in self.points])

    @property
    def period(self) -> np.ndarray:
        return np.array([pt.period for pt in self.points])

    @property
    def max_residual(self) -> float:
        return float(max(pt.residual_norm for pt in self.points))

    def to_dict(self) -> dict:
        return {"status": self.status, "message": self.message,
                "lam": self.lam.tolist(), "period": self.period.tolist(),
                "stable": [pt.stable for pt in self.points],
                "max_nontrivial_modulus": [float(np.max(np.abs(pt.multipliers[1:])))
                                           for pt in self.points],
                "max_residual": self.max_residual}


def continue_periodic_orbit(flow: FlowMap, p: np.ndarray, index: int, start: ShootingResult,
                            options: ContinuationOptions | None = None) -> Branch:
    """Continue a converged orbit in the parameter ``p[index]``.

    Parameters
    ----------
    flow : FlowMap
        Flow map of the vector field.
    p : array_like
        Parameter vector at the start (``p[index]`` is the start value).
    index : int
        Index of the continuation parameter in ``p``.
    start : ShootingResult
        A converged orbit at ``p`` (``start.success`` must be true).
    options : ContinuationOptions, optional
        The sign of ``h0`` sets the direction (towards larger or smaller ``lam``).

    Returns
    -------
    Branch
        Accepted points with period, residual and Floquet multipliers;
        ``status`` is ``"lam_bound"``, ``"period_bound"``, ``"max_points"`` or
        ``"step_too_small"``.
    """
    options = options or ContinuationOptions()
    if not start.success:
        raise ParameterError("start", f"start must be a converged orbit (got status "
                             f"{start.status!r}: {start.message})", start.status)
    p = np.array(p, dtype=float)
    system = ShootingSystem(flow, options.n_segments)
    nodes = system.initial_nodes(start.x0, start.period, p)
    z = system.pack(nodes, start.period)
    lam = float(p[index])
    branch = Branch()
    ok, point, z, _ = _correct_fixed(system, z, p, lam, options)
    if not ok:
        branch.status, branch.message = "start_failed", "the start orbit did not re-converge"
        return branch
    branch.points.append(point)
    direction = np.sign(options.h0)
    h = abs(options.h0)
    tangent = None
    z_prev, lam_prev = None, None
    while len(branch.points) < options.max_points:
        if options.method == "natural":
            lam_new = lam + direction * h
            z_pred = z if z_prev is None else z + (z - z_prev) * (lam_new - lam) / (lam - lam_prev)
            p_new = p.copy()
            p_new[index] = lam_new
            ok, point, z_new, iters = _correct_fixed(system, z_pred, p_new, lam_new, options)
        else:
            if tangent is None:
                tangent = _tangent(system, z, p, index, direction)
            y_pred = np.concatenate([z, [lam]]) + h * tangent
            ok, point, z_new, lam_new, iters = _correct_arclength(
                system, y_pred, tangent, p, index, options)
        if not ok:
            h *= 0.5
            if h < options.h_min:
                branch.status = "step_too_small"
                branch.message = (f"corrector failed with step below h_min={options.h_min:g} "
                                  f"at lam={lam:.10g}")
                return branch
            continue
        if options.method != "natural":
            p_new = p.copy()
            p_new[index] = lam_new
            new_tangent = _tangent(system, z_new, p_new, index, None)
            tangent = new_tangent if new_tangent @ tangent > 0 else -new_tangent
        z_prev, lam_prev, z, lam = z, lam, z_new, lam_new
        p[index] = lam
        branch.points.append(point)
        if not options.lam_min <= lam <= options.lam_max:
            branch.status, branch.message = "lam_bound", f"parameter left bounds at {lam:.10g}"
            return branch
        if point.period > options.period_max:
            branch.status = "period_bound"
            branch.message = f"period {point.period:.4g} > period_max at lam={lam:.10g}"
            return branch
        if iters <= 3:
            h = min(2.0 * h, options.h_max)
    branch.status, branch.message = "max_points", f"{options.max_points} points"
    return branch


def _point(system: ShootingSystem, z: np.ndarray, p: np.ndarray, lam: float, rnorm: float,
           iters: int, jx: np.ndarray) -> BranchPoint:
    nodes, T = system.unpack(z)
    fl = floquet_analysis(system.monodromy(jx), system.flow.f(nodes[0], p))
    return BranchPoint(lam, T, nodes[0].copy(), rnorm, iters, fl.multipliers,
                       fl.trivial_error, fl.stable)


def _phase_ref(system: ShootingSystem, z: np.ndarray, p: np.ndarray):
    nodes, _ = system.unpack(z)
    f = system.flow.f(nodes[0], p)
    return nodes[0].copy(), f / np.linalg.norm(f)


def _correct_fixed(system, z, p, lam, options):
    x_ref, f_ref = _phase_ref(system, z, p)
    for it in range(options.max_newton + 1):
        try:
            R, DR, jx, _ = system.evaluate(z, p, x_ref, f_ref)
        except RuntimeError:
            return False, None, z, it
        rnorm = float(np.max(np.abs(R)))
        if not np.isfinite(rnorm):
            return False, None, z, it
        if rnorm < options.tol:
            return True, _point(system, z, p, float(lam), rnorm, it, jx), z, it
        if it == options.max_newton:
            break
        try:
            z = z + np.linalg.solve(DR, -R)
        except np.linalg.LinAlgError:
            return False, None, z, it
        if z[-1] <= 0:
            return False, None, z, it
    return False, None, z, options.max_newton


def _tangent(system, z, p, index, direction):
    x_ref, f_ref = _phase_ref(system, z, p)
    _, DR, _, DRp = system.evaluate(z, p, x_ref, f_ref, with_param_jac=True)
    A = np.hstack([DR, DRp[:, [index]]])
    _, _, vt = np.linalg.svd(A)
    t = vt[-1]
    if direction is not None and np.sign(t[-1]) != direction and t[-1] != 0:
        t = -t
    return t / np.linalg.norm(t)


def _correct_arclength(system, y_pred, tangent, p, index, options):
    y = y_pred.copy()
    p_try = p.copy()
    p_try[index] = y[-1]
    x_ref, f_ref = _phase_ref(system, y[:-1], p_try)
    for it in range(options.max_newton + 1):
        p_try[index] = y[-1]
        try:
            R, DR, jx, DRp = system.evaluate(y[:-1], p_try, x_ref, f_ref, with_param_jac=True)
        except RuntimeError:
            return False, None, y[:-1], y[-1], it
        G = np.concatenate([R, [tangent @ (y - y_pred)]])
        rnorm = float(np.max(np.abs(R)))
        if not np.isfinite(rnorm):
            return False, None, y[:-1], y[-1], it
        if rnorm < options.tol and abs(G[-1]) < options.tol:
            pt = _point(system, y[:-1], p_try, float(y[-1]), rnorm, it, jx)
            return True, pt, y[:-1], float(y[-1]), it
        if it == options.max_newton:
            break
        A = np.vstack([np.hstack([DR, DRp[:, [index]]]), tangent[None, :]])
        try:
            y = y + np.linalg.solve(A, -G)
        except np.linalg.LinAlgError:
            return False, None, y[:-1], y[-1], it
        if y[-2] <= 0:
            return False, None, y[:-1], y[-1], it
    return False, None, y[:-1], y[-1], options.max_newton
