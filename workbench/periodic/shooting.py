"""Periodic orbits of autonomous ODEs by Newton shooting, with a certificate.

Unknowns are the state(s) on the orbit and the period ``T``.  The phase of an
autonomous orbit is free, so one scalar phase condition closes the system:

    (x_0 - x_ref) . f(x_ref) = 0,

the orbit starts on the hyperplane through the reference point orthogonal to
the flow there (a Poincaré section).  Single shooting solves

    phi_T(x_0) - x_0 = 0,    phase(x_0) = 0

and multiple shooting with ``N`` segments of duration ``T / N`` solves

    phi_{T/N}(x_i) - x_{i+1} = 0 (i = 0..N-1, x_N := x_0),    phase(x_0) = 0.

Jacobians are exact (variational equations, :class:`~workbench.numeric.FlowMap`);
the monodromy matrix is the product of the segment Jacobians.

Multiple shooting starts from a simulation of the guess (the nodes on the
simulated trajectory).  On one trajectory its Newton step in ``(x_0, T)`` is the
single-shooting step, but after a step the nodes sit at their linear
predictions, which for strongly nonlinear orbits (relaxation oscillations) can
be far off: from a period guess 5 % off, plain multiple shooting failed where
single shooting converged.  So the iteration is globalised on one trajectory:
until a full multiple-shooting step contracts the residual fourfold, the
line-search trials have their nodes re-simulated from the trial ``x_0`` (each
step is then the single-shooting step); after that, plain multiple-shooting
steps converge quadratically with the conditioning of short segments, and a
failed step returns to the globalised phase.  N > 1 is thereby as robust as
N = 1 from the same guess (tested on the Van der Pol oscillator).

Certificate.  A zero of the shooting equations is not yet an orbit: an
equilibrium solves them for every ``T`` and so does any point as ``T -> 0``.
``success`` requires, besides the Newton residual,

* the trivial multiplier 1 with the flow direction as eigenvector:
  ``|M f - f| / |f|`` within ``trivial_tol`` (relative to ``max(1, ||M||)``);
* an orbit, not an equilibrium: its diameter (sampled) at least
  ``equilibrium_tol`` times the reference scale (the distance the Newton
  iteration travelled from the guess, or the diameter itself), and the speed
  ``|f|`` along it at least ``stall_tol`` times its mean;
* the periodicity residual: every segment re-integrated by the plain flow
  closes to within its expected integration error (``periodicity_factor``).

Otherwise ``status`` says which test failed and why.

References
----------
Seydel, *Practical Bifurcation and Stability Analysis* (2010), §7.3;
Free (2019), §4.1.2–4.1.3 for the orbit this is applied to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import ParameterError, check_int, check_positive
from workbench.periodic.certificate import OrbitCertificate, certify_orbit, sample_orbit
from workbench.periodic.floquet import DEFAULT_RESOLUTION_RTOL, FloquetResult, floquet_analysis
from workbench.results import Result, data_field

#: A full multiple-shooting step that divides the residual by this factor (or more) ends the
#: globalised phase of :func:`_newton` (the iteration is then in Newton's quadratic regime).
LOCAL_CONTRACTION = 0.25

__all__ = [
    "ShootingOptions",
    "ShootingResult",
    "ShootingSystem",
    "OrbitCertificate",
    "limit_cycle_by_shooting",
    "as_flow_map",
    "certify_orbit",
]


@dataclass(frozen=True)
class ShootingOptions:
    """Newton-shooting and certificate settings.

    Parameters
    ----------
    n_segments : int
        1 for single shooting, ``N > 1`` for multiple shooting.
    tol : float
        Newton convergence when the infinity norm of the residual (periodicity
        and phase) is below ``tol`` times ``min(1, diameter)`` of the orbit
        (default 1e-10: absolute for orbits of unit size or more, relative for
        smaller ones, so a small orbit is resolved as well as a unit one and a
        slow spiral near a focus is not mistaken for an orbit).
    max_iter : int
        Maximum Newton iterations (default 30).
    max_halvings : int
        Backtracking steps of the damped Newton line search (default 8).
    trivial_tol : float
        Certificate: the flow direction is an eigenvector of ``M`` with
        multiplier 1, ``|M f - f| / |f|`` at most this times ``max(1, ||M||_2)``
        (default 1e-6; ``M`` carries an error proportional to ``||M||``, large on
        unstable orbits).  The residual, not the eigenvalue, is tested: at a fold
        the multiplier 1 is double (a Jordan block) and its computed eigenvalues
        split by ``sqrt(error)``, while ``M f = f`` stays accurate.
    periodicity_factor : float
        Certificate: each segment, re-integrated without sensitivities, closes
        to ``tol`` plus this times the CVODES ``reltol`` times the segment's
        growth ``max(1, ||d phi / d x_0||)`` times ``max(1, max |x|)`` (default
        1e3: the global error of an integration is a modest multiple of the local
        tolerance, amplified by the segment's growth).
    equilibrium_tol : float
        Certificate: the orbit's diameter must exceed this times its reference
        scale (default 1e-6; module docstring).
    stall_tol : float
        Certificate: ``min |f| / mean |f|`` along the orbit at least this
        (default 1e-10).
    isolation_tol : float
        Certificate of :func:`limit_cycle_by_shooting`: no nontrivial multiplier
        within this of 1 (default 1e-8; otherwise the orbit is not isolated --
        a fold of cycles or a centre -- and Newton's answer is not unique).
    check_points : int
        Samples per segment of the certificate and of the orbit's diameter
        (default 64).
    error_tol_ratio : float
        The monodromy's error is estimated by a second integration at CVODES
        tolerances this many times looser (default 100; the difference, a
        conservative bound on the tight solution's error, is ``E`` of
        :func:`~workbench.periodic.floquet.floquet_analysis`).
    resolution_rtol : float
        Multipliers whose error bound exceeds this fraction of their modulus are
        reported as unresolved bounds (default 0.1).
    """

    n_segments: int = 1
    tol: float = 1e-10
    max_iter: int = 30
    max_halvings: int = 8
    trivial_tol: float = 1e-6
    periodicity_factor: float = 1e3
    equilibrium_tol: float = 1e-6
    stall_tol: float = 1e-10
    isolation_tol: float = 1e-8
    check_points: int = 64
    error_tol_ratio: float = 100.0
    resolution_rtol: float = DEFAULT_RESOLUTION_RTOL

    def __post_init__(self) -> None:
        if (
            not isinstance(self.n_segments, (int, np.integer))
            or isinstance(self.n_segments, bool)
            or self.n_segments < 1
        ):
            raise ParameterError(
                "n_segments",
                f"n_segments must be an integer >= 1 (got {self.n_segments!r}); "
                "1 is single shooting, N > 1 multiple shooting",
                self.n_segments,
            )
        check_positive("tol", self.tol, what="Newton residual tolerance")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ParameterError(
                "max_iter",
                f"max_iter must be an integer >= 1 (got {self.max_iter!r})",
                self.max_iter,
            )
        check_int("max_halvings", self.max_halvings, minimum=0, what="line-search halvings")
        for name in (
            "trivial_tol",
            "periodicity_factor",
            "equilibrium_tol",
            "stall_tol",
            "isolation_tol",
            "resolution_rtol",
        ):
            check_positive(name, getattr(self, name), what="a shooting certificate tolerance")
        check_int(
            "check_points", self.check_points, minimum=4, what="the certificate samples per segment"
        )
        check_positive(
            "error_tol_ratio",
            self.error_tol_ratio,
            what="the tolerance ratio of the monodromy error estimate",
        )
        if not self.error_tol_ratio > 1.0:
            raise ParameterError(
                "error_tol_ratio",
                f"error_tol_ratio must be > 1 (got {self.error_tol_ratio!r})",
                self.error_tol_ratio,
            )


@dataclass(frozen=True)
class ShootingResult(Result):
    """Outcome of a shooting solve (``success`` False means: do not use the orbit).

    Attributes
    ----------
    x0 : ndarray
        The orbit's point on the phase section (last iterate on failure).
    period : float
    iterations : int
    residual_norm : float
        Infinity norm of the shooting residual.
    periodicity_error : float
        Largest segment gap re-integrated by the plain flow (``inf`` if the
        Newton iteration failed).
    nodes : ndarray (N, n)
    monodromy : ndarray or None
        Filled when Newton converged (also when the certificate failed).
    floquet : FloquetResult or None
        Filled when Newton converged.
    certificate : OrbitCertificate or None
        Filled when Newton converged.
    residual_history : list of float
    """

    x0: np.ndarray
    period: float
    iterations: int
    residual_norm: float
    periodicity_error: float
    nodes: np.ndarray = data_field()
    monodromy: np.ndarray | None = None
    floquet: FloquetResult | None = None
    certificate: OrbitCertificate | None = None
    residual_history: list[float] = field(default_factory=list)


def as_flow_map(flow) -> FlowMap:
    """A :class:`FlowMap` from a FlowMap (returned as is) or a vector-field Function."""
    if isinstance(flow, FlowMap):
        return flow
    if isinstance(flow, ca.Function):
        return FlowMap(flow)
    raise ParameterError(
        "flow",
        f"flow must be a FlowMap or a casadi.Function f(x, p) -> xdot "
        f"(got {type(flow).__name__}); for SX/MX expressions build "
        "FlowMap(xdot, x=x, p=p)",
        flow,
    )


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
        """Nodes on the simulated trajectory from ``x0`` over ``period``."""
        if self.N == 1:
            return np.asarray(x0, dtype=float).reshape(1, -1)
        traj = self.flow.trajectory(np.asarray(x0, float), p, period, self.N)
        return traj[:-1]

    def project(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``z`` with the nodes re-simulated from ``x_0`` over ``T`` (on one trajectory)."""
        nodes, T = self.unpack(z)
        return self.pack(self.initial_nodes(nodes[0], T, p), T)

    def evaluate(
        self,
        z: np.ndarray,
        p: np.ndarray,
        x_ref: np.ndarray,
        f_ref: np.ndarray,
        with_param_jac: bool = False,
    ):
        """Residual ``R(z)``, Jacobian ``dR/dz`` and segment data.

        Returns
        -------
        R : (N n + 1,) array
        DR : (N n + 1, N n + 1) array
        seg_jac : (N, n, n) array of segment state Jacobians
        DRp : (N n + 1, n_p) array or None
            ``dR/dp`` when ``with_param_jac`` (for continuation).
        """
        R, DR, jx, DRp, _ = self._evaluate(z, p, x_ref, f_ref, with_param_jac)
        return R, DR, jx, DRp

    def _evaluate(self, z, p, x_ref, f_ref, with_param_jac=False):
        nodes, T = self.unpack(z)
        N, n = self.N, self.n
        out = self.flow.sens_map(N, with_param_jac)(x0=nodes.T, p=np.asarray(p), tau=T / N)
        xf = np.asarray(out["xf"]).T  # (N, n)
        jx = np.asarray(out["dxf_dx0"]).reshape(n, N, n).transpose(1, 0, 2)
        jt = np.asarray(out["dxf_dtau"]).T  # (N, n)
        log_det = float(np.sum(np.asarray(out["log_det"])))
        nxt = np.roll(np.arange(N), -1)
        R = np.empty(N * n + 1)
        DR = np.zeros((N * n + 1, N * n + 1))
        for i in range(N):
            rows = slice(i * n, (i + 1) * n)
            R[rows] = xf[i] - nodes[nxt[i]]
            DR[rows, i * n : (i + 1) * n] += jx[i]
            DR[rows, nxt[i] * n : (nxt[i] + 1) * n] -= np.eye(n)
            DR[rows, -1] = jt[i] / N
        R[-1] = (nodes[0] - x_ref) @ f_ref
        DR[-1, :n] = f_ref
        DRp = None
        if with_param_jac:
            n_p = self.flow.n_p
            jp = np.asarray(out["dxf_dp"]).reshape(n, N, n_p).transpose(1, 0, 2)
            DRp = np.zeros((N * n + 1, n_p))
            for i in range(N):
                DRp[i * n : (i + 1) * n] = jp[i]
        return R, DR, jx, DRp, log_det

    def monodromy(self, seg_jac: np.ndarray) -> np.ndarray:
        """``M = J_{N-1} ... J_1 J_0`` from the segment Jacobians."""
        M = np.eye(self.n)
        for Ji in seg_jac:
            M = Ji @ M
        return M

    def floquet(
        self,
        z: np.ndarray,
        p: np.ndarray,
        seg_jac: np.ndarray,
        log_det: float,
        options: ShootingOptions,
        estimate_error: bool = True,
    ) -> FloquetResult:
        """Multipliers at a converged ``z`` with the monodromy's error estimate.

        ``estimate_error`` re-integrates the segments at ``error_tol_ratio`` looser
        CVODES tolerances; otherwise the trivial residual is the estimate.
        """
        nodes, T = self.unpack(z)
        M = self.monodromy(seg_jac)
        E, log_err = None, 0.0
        if estimate_error:
            o = self.flow.options
            r = options.error_tol_ratio
            loose = self.flow.with_options(
                IntegratorOptions(
                    reltol=o.reltol * r,
                    abstol=o.abstol * r,
                    max_num_steps=o.max_num_steps,
                    multistep=o.multistep,
                )
            )
            out = loose.sens_map(self.N)(x0=nodes.T, p=np.asarray(p), tau=T / self.N)
            jl = np.asarray(out["dxf_dx0"]).reshape(self.n, self.N, self.n).transpose(1, 0, 2)
            E = float(np.linalg.norm(M - self.monodromy(jl), 2))
            log_err = abs(float(np.sum(np.asarray(out["log_det"]))) - log_det)
        return floquet_analysis(
            M,
            self.flow.f(nodes[0], p),
            monodromy_error=E,
            log_product=log_det,
            log_product_error=log_err,
            resolution_rtol=options.resolution_rtol,
        )


def limit_cycle_by_shooting(
    flow, p, x0_guess, period_guess: float, options: ShootingOptions | None = None, x_ref=None
) -> ShootingResult:
    """Find and certify a periodic orbit of ``x' = f(x, p)`` by damped Newton shooting.

    Parameters
    ----------
    flow : FlowMap or casadi.Function
        Flow map of the vector field, or the vector field itself (a Function
        ``f(x, p) -> xdot`` taken by position; a FlowMap is then built, so pass
        the FlowMap when solving repeatedly).
    p : array_like
        Numeric parameter vector (``[]`` for a field without parameters).
    x0_guess : array_like
        A point near the orbit.
    period_guess : float
        Guess of the period [s], > 0.
    options : ShootingOptions, optional
        Segments, tolerances, iteration limits, certificate.
    x_ref : array_like, optional
        Reference point of the phase condition (default ``x0_guess``).

    Returns
    -------
    ShootingResult
        ``success`` only when Newton converged and the certificate holds (module
        docstring).  ``status``: ``"converged"``; Newton failures ``"max_iter"``,
        ``"line_search"``, ``"singular"``, ``"integrator"``,
        ``"nonpositive_period"`` (last iterate reported, not an orbit); certificate
        failures ``"equilibrium"``, ``"trivial_multiplier"``, ``"stalls"``,
        ``"periodicity"`` (``monodromy``, ``floquet`` and ``certificate`` filled
        so the reason can be inspected).

    Raises
    ------
    ParameterError
        For inputs of the wrong shape, a non-positive period guess, or a
        reference point where the field vanishes.

    Examples
    --------
    >>> from workbench.models.sleigh import SleighParams, autonomous_function
    >>> prm = SleighParams()
    >>> res = limit_cycle_by_shooting(FlowMap(autonomous_function()),
    ...     prm.closed_loop_vector(), prm.theory_guess(), prm.natural_period())
    >>> res.success, res.status
    (True, 'converged')
    """
    options = options or ShootingOptions()
    flow = as_flow_map(flow)
    check_positive("period_guess", period_guess, what="initial period guess in s")
    p = flow.params(p)
    x0_guess = flow.state(x0_guess, "x0_guess")
    x_ref = x0_guess if x_ref is None else flow.state(x_ref, "x_ref")
    f_ref = flow.f(x_ref, p)
    if not np.linalg.norm(f_ref) > 0:
        raise ParameterError(
            "x_ref",
            "x_ref is an equilibrium (f(x_ref) = 0); the phase "
            "condition needs a point where the flow is nonzero (got "
            f"x_ref={x_ref.tolist()})",
            x_ref,
        )
    f_ref = f_ref / np.linalg.norm(f_ref)
    system = ShootingSystem(flow, options.n_segments)
    try:
        z = system.pack(system.initial_nodes(x0_guess, period_guess, p), period_guess)
    except RuntimeError as exc:  # CVODES failure inside CasADi
        return ShootingResult(
            x0_guess,
            float(period_guess),
            0,
            math.inf,
            math.inf,
            nodes=np.atleast_2d(x0_guess),
            success=False,
            status="integrator",
            message=f"CVODES failed simulating the guess: {exc}",
        )
    newton = _newton(system, z, p, x_ref, f_ref, options, x0_guess)
    if not newton.success:
        return newton
    z = system.pack(newton.nodes, newton.period)
    scale = float(np.max(np.abs(newton.x0 - x0_guess)))
    return _certified(system, z, p, newton, scale, options, float(period_guess))


def _certified(
    system,
    z,
    p,
    newton: ShootingResult,
    scale: float,
    options: ShootingOptions,
    period_scale: float | None,
) -> ShootingResult:
    R, DR, jx, _, log_det = system._evaluate(z, p, newton.x0, system.flow.f(newton.x0, p))
    fl = system.floquet(z, p, jx, log_det, options)
    cert = certify_orbit(system, z, p, fl, jx, scale, options, period_scale, check_isolation=True)
    ok = cert.success
    msg = (
        f"{newton.message}; certified: {cert.message}"
        if ok
        else f"Newton converged but the result is not an orbit: {cert.message}"
    )
    return ShootingResult(
        newton.x0,
        newton.period,
        newton.iterations,
        newton.residual_norm,
        cert.periodicity_error,
        nodes=newton.nodes,
        monodromy=system.monodromy(jx),
        floquet=fl,
        certificate=cert,
        residual_history=newton.residual_history,
        success=ok,
        status="converged" if ok else cert.status,
        message=msg,
    )


def _newton(
    system: ShootingSystem,
    z: np.ndarray,
    p: np.ndarray,
    x_ref: np.ndarray,
    f_ref: np.ndarray,
    options: ShootingOptions,
    x0_guess: np.ndarray,
) -> ShootingResult:
    """Damped Newton, globalised on one trajectory (module docstring); ``success`` = converged.

    Global phase (nodes on one simulated trajectory): the trial points of the line
    search are projected (nodes re-simulated from the trial ``x_0`` over the trial
    ``T``), which makes every step the single-shooting step.  Once a full
    multiple-shooting step contracts the residual by ``LOCAL_CONTRACTION``, the
    local phase takes plain multiple-shooting steps (quadratic convergence, the
    conditioning of short segments); a failed local line search projects the
    current iterate and returns to the global phase.
    """
    history: list[float] = []
    local = system.N == 1  # single shooting has nothing to project
    it = 0

    def result(ok: bool, status: str, message: str, rnorm: float) -> ShootingResult:
        nodes, T = system.unpack(z)
        return ShootingResult(
            nodes[0].copy(),
            T,
            it,
            rnorm,
            math.inf,
            nodes=nodes.copy(),
            residual_history=list(history),
            success=ok,
            status=status,
            message=message,
        )

    def merit(trial, project: bool):
        if trial[-1] <= 0:
            return None
        try:
            if project:
                trial = system.project(trial, p)
            R_t, DR_t, _, _ = system.evaluate(trial, p, x_ref, f_ref)
        except RuntimeError:  # CVODES failure at a wild trial
            return None
        r_t = float(np.max(np.abs(R_t)))
        return (trial, r_t, R_t, DR_t) if np.isfinite(r_t) else None

    try:
        R, DR, _, _ = system.evaluate(z, p, x_ref, f_ref)
    except RuntimeError as exc:
        return result(False, "integrator", f"CVODES failed at the guess: {exc}", math.inf)
    rnorm = float(np.max(np.abs(R)))
    history.append(rnorm)
    saw_positive = False

    def converged() -> bool:
        if not rnorm < options.tol:
            return False
        try:
            D = sample_orbit(system, z, p, options.check_points)[2]
        except RuntimeError:
            return False
        scale = float(np.max(np.abs(system.unpack(z)[0][0] - x0_guess)))
        if D <= options.equilibrium_tol * max(scale, D):
            return True  # collapsed: the certificate says so
        return rnorm < options.tol * min(1.0, D)

    while not converged():
        if it == options.max_iter:
            return result(
                False,
                "max_iter",
                f"no convergence in {options.max_iter} Newton "
                f"iterations (residual {rnorm:.3e} > tol {options.tol:.1e})",
                rnorm,
            )
        try:
            step = np.linalg.solve(DR, -R)
        except np.linalg.LinAlgError:
            return result(
                False,
                "singular",
                "singular shooting Jacobian (orbit not isolated "
                f"or phase condition degenerate); residual {rnorm:.3e}",
                rnorm,
            )
        if not np.all(np.isfinite(step)):
            return result(False, "singular", f"non-finite Newton step; residual {rnorm:.3e}", rnorm)
        accepted = None
        if not local:
            full = merit(z + step, project=False)
            if full is not None and full[1] < LOCAL_CONTRACTION * rnorm:
                accepted, local = full, True
        if accepted is None:
            lam = 1.0
            for _ in range(options.max_halvings + 1):
                trial = z + lam * step
                saw_positive = saw_positive or trial[-1] > 0
                m = merit(trial, project=not local)
                if m is not None and m[1] < rnorm:
                    accepted = m
                    break
                lam *= 0.5
        if accepted is None and local and system.N > 1:
            back = merit(z, project=True)  # leave the local phase from the projected iterate
            if back is not None:
                z, rnorm, R, DR = back
                local = False
                it += 1
                history.append(rnorm)
                continue
        if accepted is None:
            if not saw_positive:
                return result(
                    False,
                    "nonpositive_period",
                    f"Newton steps drive the period to <= 0; residual {rnorm:.3e}",
                    rnorm,
                )
            return result(
                False,
                "line_search",
                "damped Newton could not reduce the residual "
                f"{rnorm:.3e}; the guess is outside the basin",
                rnorm,
            )
        z, rnorm, R, DR = accepted
        it += 1
        history.append(rnorm)
    return result(
        True,
        "newton_converged",
        f"converged in {it} Newton iterations (residual {rnorm:.2e})",
        rnorm,
    )
