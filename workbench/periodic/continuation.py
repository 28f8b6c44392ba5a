"""Continuation of periodic orbits in one parameter, with fold and period-doubling detection.

Two predictor–corrector schemes over the shooting equations of
:mod:`workbench.periodic.shooting` (``z = (x_0, ..., x_{N-1}, T)``, parameter
``lam = p[k]``), for any autonomous vector field:

* natural continuation: step ``lam``, secant predictor in ``z``, Newton in ``z``;
* pseudo-arclength: unknowns ``y = (z, lam)``, tangent predictor
  ``y + h t`` with ``t`` spanning the null space of ``[R_z  R_lam]``, Newton on
  ``R(y) = 0`` plus ``t . (y - y_pred) = 0``; passes folds.

The phase condition's reference is the previous point on the branch.  Every
accepted point is certified like a shooting solution (trivial multiplier 1,
not an equilibrium, periodicity re-integrated; see
:func:`~workbench.periodic.certificate.certify_orbit`; a fold is passed on
purpose, so no isolation test) and carries its Floquet multipliers, with
Liouville's ``log_product``; their resolution is judged against the trivial
residual ``|M f - f| / |f|`` (no second integration per point, unlike
:func:`~workbench.periodic.shooting.limit_cycle_by_shooting`).  The run stops at a parameter bound, a period bound (the approach
of a homoclinic or heteroclinic orbit, where ``T -> inf``), ``max_points``, or
when the step size falls below ``h_min`` (reported as such, with the last
failure's reason, never silently).

Bifurcations, detected between consecutive points by sign changes of test
functions and located by a secant iteration on the arclength (or parameter)
step from the earlier point:

* ``"fold"``: the parameter component of the tangent changes sign (a turning
  point; a real multiplier passes through 1 there);
* ``"branch_point"``: the product of ``(lambda_i - 1)`` over the nontrivial
  multipliers changes sign without a turning point;
* ``"period_doubling"``: the product of ``(lambda_i + 1)`` changes sign (a real
  multiplier passes through -1);
* ``"torus"``: a complex pair crosses the unit circle (Neimark–Sacker).

References
----------
Allgower & Georg, *Introduction to Numerical Continuation Methods* (2003);
Seydel (2010), ch. 4 and 7; Kuznetsov, *Elements of Applied Bifurcation
Theory* (2004), §10.3 (test functions).

Examples
--------
The fold of cycles of ``r' = mu r + r^3 - r^5`` (Strogatz §8.2) at
``mu = -1/4``, ``r^2 = 1/2``, from the stable cycle at ``mu = -0.1``:

>>> import casadi as ca, math
>>> from workbench.numeric import FlowMap
>>> from workbench.periodic import limit_cycle_by_shooting
>>> x = ca.SX.sym("x", 2); mu = ca.SX.sym("mu")
>>> g = mu + (x[0]**2 + x[1]**2) - (x[0]**2 + x[1]**2)**2
>>> flow = FlowMap(ca.vertcat(g * x[0] - x[1], g * x[1] + x[0]), x=x, p=mu)
>>> r = math.sqrt((1 + math.sqrt(1 - 0.4)) / 2)
>>> start = limit_cycle_by_shooting(flow, [-0.1], [r, 0.0], 6.3)
>>> branch = continue_periodic_orbit(flow, [-0.1], 0, start, ContinuationOptions(
...     h0=-0.05, h_max=0.1, max_points=12, n_segments=1))
>>> fold = branch.bifurcations[0]
>>> fold.kind, round(fold.lam, 6)
('fold', -0.25)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from workbench.params import ParameterError, check_finite, check_int, check_positive
from workbench.periodic.floquet import FloquetResult
from workbench.periodic.shooting import (
    ShootingOptions,
    ShootingResult,
    ShootingSystem,
    as_flow_map,
    certify_orbit,
)
from workbench.results import Result, data_field

__all__ = [
    "ContinuationOptions",
    "BranchPoint",
    "Bifurcation",
    "Branch",
    "continue_periodic_orbit",
    "BIFURCATION_KINDS",
]

#: Kinds of detected bifurcations (module docstring).
BIFURCATION_KINDS = ("fold", "branch_point", "period_doubling", "torus")
#: A failed branch says "likely a fold" when the multiplier nearest 1 extrapolates to 1 within
#: this many of its last parameter steps ahead.
FOLD_HINT_STEPS = 3.0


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
    detect : bool
        Detect and locate bifurcations (default true).
    locate_tol : float
        Bifurcations are located until the bracket on the step is below this
        fraction of the step between the two points (default 1e-6).
    max_locate : int
        Secant iterations per located bifurcation (default 20).
    certificate : ShootingOptions, optional
        Certificate tolerances of every point (default ``ShootingOptions()``;
        its ``n_segments`` and ``tol`` are those above).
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
    detect: bool = True
    locate_tol: float = 1e-6
    max_locate: int = 20
    certificate: ShootingOptions | None = None

    def __post_init__(self) -> None:
        if self.method not in ("pseudo-arclength", "natural"):
            raise ParameterError(
                "method",
                f"method must be one of ['pseudo-arclength', 'natural'] (got {self.method!r})",
                self.method,
            )
        for name in ("h_min", "h_max", "tol", "locate_tol"):
            check_positive(name, getattr(self, name), what="a continuation setting")
        check_finite("h0", self.h0, what="the signed initial step")
        if not self.h_min <= abs(self.h0) <= self.h_max:
            raise ParameterError(
                "h0",
                f"h0 must satisfy h_min <= |h0| <= h_max (got h0={self.h0}, "
                f"h_min={self.h_min}, h_max={self.h_max})",
                self.h0,
            )
        for name in ("max_points", "max_newton", "n_segments", "max_locate"):
            check_int(name, getattr(self, name), minimum=1, what="a continuation setting")
        if self.certificate is not None and not isinstance(self.certificate, ShootingOptions):
            raise ParameterError(
                "certificate",
                f"certificate must be a ShootingOptions (got {type(self.certificate).__name__})",
                self.certificate,
            )

    def shooting(self) -> ShootingOptions:
        return replace(
            self.certificate or ShootingOptions(), n_segments=self.n_segments, tol=self.tol
        )


@dataclass(frozen=True)
class BranchPoint(Result):
    """One accepted (certified) point of a branch.

    Attributes
    ----------
    lam, period : float
    x0 : ndarray
    residual_norm : float
    newton_iterations : int
    multipliers : ndarray (complex)
        Floquet multipliers, trivial first (``nan`` where unresolved).
    trivial_error : float
    stable : bool
    tangent_lam : float
        Parameter component of the unit tangent (pseudo-arclength; ``nan`` for
        natural continuation).
    floquet : FloquetResult
    """

    lam: float
    period: float
    x0: np.ndarray
    residual_norm: float
    newton_iterations: int
    multipliers: np.ndarray
    trivial_error: float
    stable: bool
    tangent_lam: float = math.nan
    floquet: FloquetResult | None = data_field(default=None)
    nodes: np.ndarray | None = data_field(default=None)


@dataclass(frozen=True)
class Bifurcation(Result):
    """A bifurcation detected between two branch points and located on the branch.

    Attributes
    ----------
    kind : str
        One of :data:`BIFURCATION_KINDS`.
    lam, period : float
        At the located point (``success``) or interpolated between the two
        bracketing points (``success`` false: located only to the bracket).
    x0 : ndarray
    multiplier : complex
        The nontrivial multiplier closest to the critical value (+1, -1 or the
        unit circle).
    index : int
        The branch point after which it lies (between ``points[index]`` and
        ``points[index + 1]``).
    """

    kind: str
    lam: float
    period: float
    x0: np.ndarray
    multiplier: complex
    index: int


@dataclass(frozen=True)
class Branch(Result):
    """A continued branch of periodic orbits.

    ``success`` when the run stopped at a requested bound (``status``
    ``"lam_bound"``, ``"period_bound"`` or ``"max_points"``); ``"step_too_small"``
    (the corrector or a certificate failed down to ``h_min``, reason in
    ``message``) and ``"start_failed"`` are failures.
    """

    points: list[BranchPoint] = data_field(default_factory=list)
    bifurcations: list[Bifurcation] = field(default_factory=list)
    derived = ("lam", "period", "stable", "max_nontrivial_modulus", "max_residual")

    @property
    def lam(self) -> np.ndarray:
        return np.array([pt.lam for pt in self.points])

    @property
    def period(self) -> np.ndarray:
        return np.array([pt.period for pt in self.points])

    @property
    def stable(self) -> list[bool]:
        return [pt.stable for pt in self.points]

    @property
    def max_nontrivial_modulus(self) -> list[float]:
        return [
            pt.floquet.max_nontrivial_modulus
            if pt.floquet is not None
            else float(np.max(np.abs(pt.multipliers[1:])))
            for pt in self.points
        ]

    @property
    def max_residual(self) -> float:
        return float(max(pt.residual_norm for pt in self.points)) if self.points else math.inf


class _Context:
    """What every corrector call needs: the system, the parameter vector and index."""

    def __init__(
        self,
        system: ShootingSystem,
        p: np.ndarray,
        index: int,
        options: ContinuationOptions,
        scale: float,
    ):
        self.system, self.p, self.index, self.options = system, p, index, options
        self.shoot = options.shooting()
        self.scale = scale  # diameter of the start orbit (equilibrium test)
        self.last_failure = ""

    def params(self, lam: float) -> np.ndarray:
        q = self.p.copy()
        q[self.index] = lam
        return q

    def point(self, z, lam, rnorm, iters, jx, log_det, tangent_lam=math.nan):
        """A certified BranchPoint, or None (reason kept in ``last_failure``)."""
        system, q = self.system, self.params(lam)
        fl = system.floquet(z, q, jx, log_det, self.shoot, estimate_error=False)
        cert = certify_orbit(system, z, q, fl, jx, self.scale, self.shoot)
        if not cert.success:
            self.last_failure = f"lam={lam:.10g}: {cert.message}"
            return None
        nodes, T = system.unpack(z)
        return BranchPoint(
            float(lam),
            T,
            nodes[0].copy(),
            rnorm,
            iters,
            fl.multipliers,
            fl.trivial_error,
            fl.stable,
            float(tangent_lam),
            floquet=fl,
            nodes=nodes.copy(),
            status="certified",
            message=cert.message,
        )


def continue_periodic_orbit(
    flow, p, index: int, start: ShootingResult, options: ContinuationOptions | None = None
) -> Branch:
    """Continue a converged orbit in the parameter ``p[index]``, detecting bifurcations.

    Parameters
    ----------
    flow : FlowMap or casadi.Function
        Flow map of the vector field (or the field ``f(x, p) -> xdot`` itself).
    p : array_like
        Parameter vector at the start (``p[index]`` is the start value).
    index : int
        Index of the continuation parameter in ``p``.
    start : ShootingResult
        A certified orbit at ``p`` (``start.success`` must be true).
    options : ContinuationOptions, optional
        The sign of ``h0`` sets the direction (towards larger or smaller ``lam``).

    Returns
    -------
    Branch
        Certified points with period, residual and Floquet multipliers, and the
        located bifurcations; ``status`` is ``"lam_bound"``, ``"period_bound"``,
        ``"max_points"``, ``"step_too_small"`` or ``"start_failed"``.
    """
    options = options or ContinuationOptions()
    flow = as_flow_map(flow)
    if not isinstance(start, ShootingResult) or not start.success:
        raise ParameterError(
            "start",
            "start must be a certified orbit (a successful "
            "ShootingResult; got "
            f"{getattr(start, 'status', type(start).__name__)!r})",
            start,
        )
    p = flow.params(p)
    check_int(
        "index",
        index,
        minimum=0,
        maximum=flow.n_p - 1,
        what="the index of the continuation parameter in p",
    )
    system = ShootingSystem(flow, options.n_segments)
    scale = start.certificate.diameter if start.certificate is not None else 0.0
    ctx = _Context(system, p, index, options, scale)
    z = system.pack(system.initial_nodes(start.x0, start.period, p), start.period)
    lam = float(p[index])
    ok, point, z, _ = _correct_fixed(ctx, z, lam)
    if not ok:
        return Branch(
            [],
            success=False,
            status="start_failed",
            message=f"the start orbit did not re-converge ({ctx.last_failure})",
        )
    points = [point]
    direction = 1.0 if options.h0 > 0 else -1.0
    h = abs(options.h0)
    tangent = None
    z_prev, lam_prev = None, None
    status, message = "max_points", f"{options.max_points} points"
    while len(points) < options.max_points:
        if options.method == "natural":
            lam_new = lam + direction * h
            z_pred = z if z_prev is None else z + (z - z_prev) * (lam_new - lam) / (lam - lam_prev)
            ok, point, z_new, iters = _correct_fixed(ctx, z_pred, lam_new)
        else:
            if tangent is None:
                tangent = _tangent(ctx, z, lam, direction)
            y_pred = np.concatenate([z, [lam]]) + h * tangent
            ok, point, z_new, lam_new, iters, new_tangent = _correct_arclength(ctx, y_pred, tangent)
        if not ok:
            h *= 0.5
            if h < options.h_min:
                status = "step_too_small"
                message = (
                    f"corrector failed with step below h_min={options.h_min:g} at "
                    f"lam={lam:.10g}: {ctx.last_failure}"
                )
                ahead = _fold_ahead(points)
                if ahead is not None:
                    message += (
                        f"; the multiplier nearest 1 extrapolates to 1 at lam ~ "
                        f"{ahead:.6g}: likely a fold of cycles (pseudo-arclength "
                        "continuation passes it)"
                    )
                break
            continue
        if options.method != "natural":
            tangent = new_tangent if new_tangent @ tangent > 0 else -new_tangent
            point = replace(point, tangent_lam=float(tangent[-1]))
        z_prev, lam_prev, z, lam = z, lam, z_new, lam_new
        points.append(point)
        if not options.lam_min <= lam <= options.lam_max:
            status, message = "lam_bound", f"parameter left bounds at {lam:.10g}"
            break
        if point.period > options.period_max:
            status, message = (
                "period_bound",
                (f"period {point.period:.4g} > period_max at lam={lam:.10g}"),
            )
            break
        if iters <= 3:
            h = min(2.0 * h, options.h_max)
    bifurcations = _detect(ctx, points) if options.detect else []
    ok = status in ("lam_bound", "period_bound", "max_points")
    if bifurcations:
        message += "; " + ", ".join(f"{b.kind} at lam={b.lam:.8g}" for b in bifurcations)
    return Branch(points, bifurcations, success=ok, status=status, message=message)


def _fold_ahead(points: list[BranchPoint]) -> float | None:
    """Where ``(1 - lambda)^2`` of the real multiplier nearest 1 (linear in the parameter
    next to a fold) extrapolates to zero, if that is just ahead of the last point."""
    if len(points) < 2:
        return None
    (a, b) = points[-2:]
    la, lb = _critical("fold", a), _critical("fold", b)
    if abs(la.imag) > 0 or abs(lb.imag) > 0:
        return None
    ya, yb = (1.0 - la.real) ** 2, (1.0 - lb.real) ** 2
    step = b.lam - a.lam
    if not (step != 0 and yb < ya):
        return None
    root = b.lam - yb * step / (yb - ya)
    return float(root) if 0 <= (root - b.lam) / step <= FOLD_HINT_STEPS else None


def _phase_ref(system: ShootingSystem, z: np.ndarray, p: np.ndarray):
    nodes, _ = system.unpack(z)
    f = system.flow.f(nodes[0], p)
    return nodes[0].copy(), f / np.linalg.norm(f)


def _correct_fixed(ctx: _Context, z, lam):
    system, options = ctx.system, ctx.options
    q = ctx.params(lam)
    x_ref, f_ref = _phase_ref(system, z, q)
    for it in range(options.max_newton + 1):
        try:
            R, DR, jx, _, log_det = system._evaluate(z, q, x_ref, f_ref)
        except RuntimeError as exc:
            ctx.last_failure = f"lam={lam:.10g}: CVODES failed ({str(exc).splitlines()[-1]})"
            return False, None, z, it
        rnorm = float(np.max(np.abs(R)))
        if not np.isfinite(rnorm):
            ctx.last_failure = f"lam={lam:.10g}: non-finite residual"
            return False, None, z, it
        if rnorm < options.tol:
            pt = ctx.point(z, lam, rnorm, it, jx, log_det)
            return pt is not None, pt, z, it
        if it == options.max_newton:
            break
        try:
            z = z + np.linalg.solve(DR, -R)
        except np.linalg.LinAlgError:
            ctx.last_failure = f"lam={lam:.10g}: singular shooting Jacobian"
            return False, None, z, it
        if z[-1] <= 0:
            ctx.last_failure = f"lam={lam:.10g}: Newton drove the period to <= 0"
            return False, None, z, it
    ctx.last_failure = (
        f"lam={lam:.10g}: no convergence in {options.max_newton} Newton "
        f"iterations (residual {rnorm:.1e})"
    )
    return False, None, z, options.max_newton


def _tangent(ctx: _Context, z, lam, direction):
    q = ctx.params(lam)
    x_ref, f_ref = _phase_ref(ctx.system, z, q)
    _, DR, _, DRp = ctx.system.evaluate(z, q, x_ref, f_ref, with_param_jac=True)
    return _null_vector(DR, DRp[:, ctx.index], direction)


def _null_vector(DR, DR_lam, direction):
    A = np.hstack([DR, DR_lam[:, None]])
    _, _, vt = np.linalg.svd(A)
    t = vt[-1]
    if direction is not None and np.sign(t[-1]) != direction and t[-1] != 0:
        t = -t
    return t / np.linalg.norm(t)


def _correct_arclength(ctx: _Context, y_pred, tangent):
    """Newton on ``R(y) = 0``, ``t . (y - y_pred) = 0``; also returns the new tangent."""
    system, options, index = ctx.system, ctx.options, ctx.index
    y = y_pred.copy()
    x_ref, f_ref = _phase_ref(system, y[:-1], ctx.params(y[-1]))
    for it in range(options.max_newton + 1):
        q = ctx.params(y[-1])
        try:
            R, DR, jx, DRp, log_det = system._evaluate(y[:-1], q, x_ref, f_ref, True)
        except RuntimeError as exc:
            ctx.last_failure = f"lam={y[-1]:.10g}: CVODES failed ({str(exc).splitlines()[-1]})"
            return False, None, y[:-1], y[-1], it, None
        G = np.concatenate([R, [tangent @ (y - y_pred)]])
        rnorm = float(np.max(np.abs(R)))
        if not np.isfinite(rnorm):
            ctx.last_failure = f"lam={y[-1]:.10g}: non-finite residual"
            return False, None, y[:-1], y[-1], it, None
        if rnorm < options.tol and abs(G[-1]) < options.tol:
            # the tangent at the new point: null vector of [R_z R_lam] (same phase reference)
            t_new = _null_vector(DR, DRp[:, index], None)
            pt = ctx.point(y[:-1], float(y[-1]), rnorm, it, jx, log_det)
            return pt is not None, pt, y[:-1], float(y[-1]), it, t_new
        if it == options.max_newton:
            break
        A = np.vstack([np.hstack([DR, DRp[:, [index]]]), tangent[None, :]])
        try:
            y = y + np.linalg.solve(A, -G)
        except np.linalg.LinAlgError:
            ctx.last_failure = f"lam={y[-1]:.10g}: singular arclength Jacobian"
            return False, None, y[:-1], y[-1], it, None
        if y[-2] <= 0:
            ctx.last_failure = f"lam={y[-1]:.10g}: Newton drove the period to <= 0"
            return False, None, y[:-1], y[-1], it, None
    ctx.last_failure = (
        f"lam={y[-1]:.10g}: no convergence in {options.max_newton} Newton "
        f"iterations (residual {rnorm:.1e})"
    )
    return False, None, y[:-1], y[-1], options.max_newton, None


# -- bifurcation detection ------------------------------------------------------------
def _nontrivial(pt: BranchPoint) -> np.ndarray:
    """The nontrivial multipliers, resolved values where available (Liouville's for a
    planar orbit), raw eigenvalues elsewhere (noise far below 1 does not move the tests)."""
    fl = pt.floquet
    if fl is None:
        return np.asarray(pt.multipliers[1:], dtype=complex)
    return np.where(fl.resolved[1:], fl.multipliers[1:], fl.eigenvalues[1:]).astype(complex)


def _tests(pt: BranchPoint) -> dict[str, float]:
    """Test functions at a point: each changes sign at its bifurcation."""
    lam = _nontrivial(pt)
    out = {
        "branch_point": float(np.real(np.prod(lam - 1.0))),
        "period_doubling": float(np.real(np.prod(lam + 1.0))),
    }
    if lam.size >= 2:
        # product over pairs i < j of (lam_i lam_j - 1): continuous through collisions of
        # real multipliers; |lam|^2 - 1 for a complex pair (Kuznetsov §10.3); its zeros at
        # real pairs with product 1 (neutral saddles) are discarded after locating
        iu = np.triu_indices(lam.size, 1)
        out["torus"] = float(np.real(np.prod(lam[iu[0]] * lam[iu[1]] - 1.0)))
    if math.isfinite(pt.tangent_lam):
        out["fold"] = pt.tangent_lam
    return out


def _critical(kind: str, pt: BranchPoint) -> complex:
    lam = _nontrivial(pt)
    if lam.size == 0:
        return complex(math.nan, math.nan)
    if kind == "period_doubling":
        return complex(lam[np.argmin(np.abs(lam + 1.0))])
    if kind == "torus":
        return complex(lam[np.argmin(np.abs(np.abs(lam) - 1.0) + 10 * (lam.imag == 0))])
    return complex(lam[np.argmin(np.abs(lam - 1.0))])


def _detect(ctx: _Context, points: list[BranchPoint]) -> list[Bifurcation]:
    found: list[Bifurcation] = []
    for i in range(len(points) - 1):
        a, b = points[i], points[i + 1]
        ta, tb = _tests(a), _tests(b)
        turned = "fold" in ta and "fold" in tb and ta["fold"] * tb["fold"] < 0
        for kind in BIFURCATION_KINDS:
            if kind not in ta or kind not in tb or not ta[kind] * tb[kind] < 0:
                continue
            if kind == "branch_point" and turned:
                continue  # the multiplier through 1 of a fold, not a branch point
            bif = _locate(ctx, kind, i, a, b, ta[kind], tb[kind])
            if kind == "torus" and bif.success and abs(bif.multiplier.imag) <= 1e-9:
                continue  # a neutral saddle (real pair with product 1), not a torus
            found.append(bif)
    return found


def _locate(
    ctx: _Context, kind: str, i: int, a: BranchPoint, b: BranchPoint, ta: float, tb: float
) -> Bifurcation:
    """Secant (Illinois) on the step from ``a`` towards ``b`` until the test function's
    sign change is bracketed to ``locate_tol`` of the step."""
    system, options = ctx.system, ctx.options
    ya = np.concatenate([system.pack(a.nodes, a.period), [a.lam]])
    yb = np.concatenate([system.pack(b.nodes, b.period), [b.lam]])
    chord = yb - ya
    length = float(np.linalg.norm(chord))
    t = chord / length
    lo, hi, f_lo, f_hi = 0.0, length, ta, tb
    best, side = None, 0
    for _ in range(options.max_locate):
        if hi - lo <= options.locate_tol * length:
            break
        h = lo - f_lo * (hi - lo) / (f_hi - f_lo)
        if not lo < h < hi:
            h = 0.5 * (lo + hi)
        y_pred = ya + h * t
        if options.method == "natural" and kind != "fold":
            ok, pt, _, _ = _correct_fixed(ctx, y_pred[:-1], float(y_pred[-1]))
            if ok:
                pt = replace(pt, tangent_lam=math.nan)
        else:
            ok, pt, _, _, _, t_new = _correct_arclength(ctx, y_pred, t)
            if ok:
                t_new = t_new if t_new @ t > 0 else -t_new
                pt = replace(pt, tangent_lam=float(t_new[-1]))
        if not ok:
            break
        f = _tests(pt)[kind]
        best = pt
        if f * f_lo > 0:
            lo, f_lo = h, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = h, f
            if side == 1:
                f_lo *= 0.5
            side = 1
    located = best is not None and hi - lo <= options.locate_tol * length
    if best is None:
        w = ta / (ta - tb)
        return Bifurcation(
            kind,
            a.lam + w * (b.lam - a.lam),
            a.period + w * (b.period - a.period),
            a.x0 + w * (b.x0 - a.x0),
            _critical(kind, a),
            i,
            success=False,
            status="bracketed",
            message=f"{kind} between lam={a.lam:.8g} and "
            f"{b.lam:.8g} (locating failed: {ctx.last_failure})",
        )
    return Bifurcation(
        kind,
        best.lam,
        best.period,
        best.x0,
        _critical(kind, best),
        i,
        success=located,
        status="located" if located else "bracketed",
        message=f"{kind} at lam={best.lam:.10g}, T={best.period:.8g}, multiplier "
        f"{_critical(kind, best):.6g}",
    )
