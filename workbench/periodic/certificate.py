"""The certificate of a periodic-orbit solution: is this zero of the shooting equations an orbit?

See :mod:`workbench.periodic.shooting` (module docstring) for the tests and why
each is needed; :func:`certify_orbit` runs them on a converged solution and
returns an :class:`OrbitCertificate` saying which failed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from workbench.periodic.floquet import FloquetResult
from workbench.results import Result

if TYPE_CHECKING:
    from workbench.periodic.shooting import ShootingOptions, ShootingSystem

__all__ = ["OrbitCertificate", "certify_orbit", "sample_orbit"]


@dataclass(frozen=True)
class OrbitCertificate(Result):
    """Why an orbit is (or is not) trusted.

    Attributes
    ----------
    trivial_error : float
        ``|trivial multiplier - 1|``.
    diameter : float
        Size of the orbit: the diagonal of the sampled points' bounding box
        (between the diameter and ``sqrt(n)`` times it).
    scale : float
        The reference scale the diameter is compared with.
    min_speed_ratio : float
        ``min |f| / mean |f|`` over the samples.
    periodicity_error : float
        Largest gap of a segment re-integrated by the plain flow.
    """

    trivial_error: float
    diameter: float
    scale: float
    min_speed_ratio: float
    periodicity_error: float


def sample_orbit(system: ShootingSystem, z: np.ndarray, p: np.ndarray, m: int):
    """Segments sampled at ``m + 1`` points each, all samples, and the orbit's size."""
    nodes, T = system.unpack(z)
    segs = system.flow.trajectories(nodes, p, T / system.N, m)
    samples = segs[:, :-1].reshape(-1, system.n)
    # the bounding box's diagonal: within sqrt(n) of the diameter, linear in the samples
    diameter = float(np.linalg.norm(np.ptp(samples, axis=0)))
    return segs, samples, diameter


def certify_orbit(
    system: ShootingSystem,
    z: np.ndarray,
    p: np.ndarray,
    fl: FloquetResult,
    seg_jac: np.ndarray,
    scale: float,
    options: ShootingOptions,
    period_scale: float | None = None,
    check_isolation: bool = False,
) -> OrbitCertificate:
    """The certificate of a converged shooting solution (module docstring).

    Parameters
    ----------
    system : ShootingSystem
    z : array
        Converged unknowns.
    p : array
    fl : FloquetResult
        Its multipliers.
    seg_jac : (N, n, n) array
        Segment state Jacobians (their norms scale the periodicity test).
    scale : float
        Reference scale for the equilibrium test (e.g. the distance from the guess).
    options : ShootingOptions
    period_scale : float, optional
        A typical period (the guess): a collapse of ``T`` below ``equilibrium_tol``
        times it is reported as such.
    check_isolation : bool
        Also require no nontrivial multiplier within ``isolation_tol`` of 1 (a
        lone shooting solve; continuation passes folds on purpose).
    """
    nodes, T = system.unpack(z)
    flow, N = system.flow, system.N
    try:
        segs, samples, diameter = sample_orbit(system, z, p, options.check_points)
    except RuntimeError as exc:
        return OrbitCertificate(
            fl.trivial_error,
            math.nan,
            scale,
            math.nan,
            math.inf,
            success=False,
            status="integrator",
            message=f"certificate integration failed: {exc}",
        )
    samples = np.vstack([s[:-1] for s in segs])
    size = max(1.0, float(np.max(np.abs(samples))))
    gaps = np.array([np.max(np.abs(segs[i][-1] - nodes[(i + 1) % N])) for i in range(N)])
    per_err = float(np.max(gaps))
    growth = np.array([max(1.0, float(np.linalg.norm(J, 2))) for J in seg_jac])
    allowed = options.tol + options.periodicity_factor * flow.options.reltol * growth * size
    worst = int(np.argmax(gaps / allowed))
    m_norm = max(1.0, float(np.linalg.norm(system.monodromy(seg_jac), 2)))
    ref = max(scale, diameter)
    speeds = np.linalg.norm(flow.f_many(samples, p), axis=1)
    mean_speed = float(np.mean(speeds))
    ratio = float(np.min(speeds) / mean_speed) if mean_speed > 0 else 0.0
    status, msg = "certified", ""
    if not diameter > options.equilibrium_tol * ref:
        status = "equilibrium"
        what = (
            "the period collapsed to 0"
            if period_scale is not None and T < options.equilibrium_tol * period_scale
            else "converged to an equilibrium"
        )
        msg = (
            f"{what}: the orbit's diameter {diameter:.2e} is below equilibrium_tol = "
            f"{options.equilibrium_tol:g} times its scale {ref:.2e} (x0 = "
            f"{np.array2string(nodes[0], precision=6)}, T = {T:.6g}, |f| <= "
            f"{float(np.max(speeds)):.1e})"
        )
    elif not fl.eigvec_residual <= options.trivial_tol * m_norm:
        status = "trivial_multiplier"
        msg = (
            f"trivial multiplier {fl.trivial:.6g}, not 1 (|M f - f|/|f| = "
            f"{fl.eigvec_residual:.1e} > trivial_tol {options.trivial_tol:g} x max(1, ||M||)"
            f" = {options.trivial_tol * m_norm:.1e}): the monodromy is not that of an orbit "
            "through x0, or is inaccurate (tighten the CVODES tolerances)"
        )
    elif not ratio >= options.stall_tol:
        status = "stalls"
        msg = (
            f"the speed |f| falls to {ratio:.1e} of its mean along the orbit (stall_tol "
            f"{options.stall_tol:g}): it passes (through) an equilibrium"
        )
    elif (
        check_isolation
        and _near_one(fl) is not None
        and abs(_near_one(fl) - 1.0) <= options.isolation_tol
    ):
        status = "not_isolated"
        msg = (
            f"a nontrivial multiplier {_near_one(fl):.10g} equals 1 within isolation_tol "
            f"{options.isolation_tol:g}: the orbit is not isolated (a fold of cycles or a "
            "centre), so this zero of the shooting equations is not unique"
        )
    elif not np.all(gaps <= allowed):
        status = "periodicity"
        msg = (
            f"segment {worst} re-integrated without sensitivities misses the next node by "
            f"{gaps[worst]:.1e} > {allowed[worst]:.1e} (tol + periodicity_factor x reltol x "
            f"growth {growth[worst]:.3g} x size {size:.3g}): the Newton solution is not "
            "an orbit of the plain flow"
        )
    ok = status == "certified"
    if ok:
        msg = (
            f"trivial multiplier error {fl.trivial_error:.1e}, diameter {diameter:.3g}, "
            f"min/mean speed {ratio:.1e}, periodicity {per_err:.1e}"
        )
    return OrbitCertificate(
        fl.trivial_error, diameter, ref, ratio, per_err, success=ok, status=status, message=msg
    )


def _near_one(fl: FloquetResult) -> complex | None:
    """The nontrivial multiplier closest to 1 (resolved value, else raw eigenvalue)."""
    lam = np.where(fl.resolved[1:], fl.multipliers[1:], fl.eigenvalues[1:])
    if lam.size == 0:
        return None
    return complex(lam[np.argmin(np.abs(lam - 1.0))])
