"""The forward-swimming limit cycle of the Chaplygin fish (§4.1.2–4.1.4).

Shooting on the closed loop Eqs. 4.4, 4.5, 4.9 in ``(v, gamma, omega)`` with
``gamma_d = mu = 0``, orbit averages against the averaging predictions
Eqs. 4.20, 4.21, 4.31, and the same orbit by brute-force long simulation.

Exact averaging identities (used as invariants)
-----------------------------------------------
Averaging ``v' = l omega^2 - d v`` over a period gives ``mean(omega^2) =
(d / l) mean(v)`` exactly.  Multiplying Eq. 4.9 by ``omega`` and averaging
(``mean(omega omega') = 0``, ``mean(omega sin gamma) = mean(d(-cos gamma)/dt)
= 0``) gives ``mean(v omega^2) / mean(omega^2) = b K1 / (m l)`` exactly: Eq. 4.20
holds exactly for the ``omega^2``-weighted mean speed, and for the plain mean
only as far as ``v`` is constant over the stroke (``d << sqrt(K2)``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from workbench.models.sleigh import SleighParams, autonomous_function
from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import ParameterError, check_int, check_positive
from workbench.periodic.boundary import k1_max
from workbench.periodic.shooting import ShootingOptions, ShootingResult, limit_cycle_by_shooting
from workbench.results import Result, data_field

__all__ = [
    "OrbitStatistics",
    "SleighCycle",
    "sleigh_flow",
    "orbit_statistics",
    "forward_swimming_cycle",
    "LongSimulationResult",
    "cycle_by_long_simulation",
]


@functools.lru_cache(maxsize=None)
def sleigh_flow(reltol: float = 1e-12) -> FlowMap:
    """Flow map of the autonomous closed loop, built once per tolerance."""
    return FlowMap(autonomous_function(), IntegratorOptions(reltol=reltol, abstol=reltol))


@dataclass(frozen=True)
class OrbitStatistics:
    """Time averages over one period (uniform grid, spectrally accurate for periodic data)."""

    mean_speed: float
    mean_omega_sq: float
    weighted_mean_speed: float
    max_heading_deviation: float
    speed_range: tuple[float, float]


def orbit_statistics(
    flow: FlowMap, p: np.ndarray, x0: np.ndarray, period: float, n_grid: int = 2048
) -> tuple[OrbitStatistics, np.ndarray]:
    """Averages over one period and the sampled orbit.

    Returns
    -------
    (OrbitStatistics, ndarray)
        The statistics and the orbit sampled at ``n_grid + 1`` times (first and
        last rows coincide up to the periodicity error).
    """
    traj = flow.trajectory(x0, p, period, n_grid)
    v, omega = traj[:-1, 0], traj[:-1, 2]
    w2 = float(np.mean(omega**2))
    stats = OrbitStatistics(
        float(np.mean(v)),
        w2,
        float(np.mean(v * omega**2)) / w2,
        float(np.max(np.abs(traj[:, 1]))),
        (float(v.min()), float(v.max())),
    )
    return stats, traj


@dataclass(frozen=True)
class SleighCycle(Result):
    """The forward-swimming orbit and its averages (``success`` gates use).

    ``success``, ``status`` and ``message`` are those of the shooting solve
    (``success`` also needs the averages, which are computed only for a
    certified orbit).
    """

    shooting: ShootingResult
    stats: OrbitStatistics | None
    orbit: np.ndarray | None = data_field()
    params: SleighParams | None = None


def forward_swimming_cycle(
    prm: SleighParams,
    options: ShootingOptions | None = None,
    warmup_periods: float = 20.0,
    n_grid: int = 2048,
    reltol: float = 1e-12,
    warmup_steps_per_period: int = 16,
) -> SleighCycle:
    """The forward-swimming limit cycle by Newton shooting.

    The guess is the averaging prediction ``(v_bar, max eps, 0)`` carried
    ``warmup_periods`` natural periods forward (the cycle attracts, so this
    lands in Newton's basin); the period guess is ``2 pi / sqrt(K2)`` (Eq. 4.27).

    Parameters
    ----------
    prm : SleighParams
    options : ShootingOptions, optional
        Single (``n_segments=1``) or multiple shooting.
    warmup_periods : float
        Pre-simulation length in natural periods (default 20).
    n_grid : int
        Samples per period for the averages (default 2048).
    reltol : float
        CVODES tolerance (default 1e-12).
    warmup_steps_per_period : int
        Output points per period of the warm-up, on which ``|gamma| > pi``
        (spinning) is detected (default 16).

    Returns
    -------
    SleighCycle

    Raises
    ------
    ParameterError
        If the warm-up from the averaging guess or the orbit found has
        ``|gamma| > pi`` (the fish spins); the message quotes the Fig. 4.5
        boundary of the reduced pendulum, which is exact only in the
        fast-speed limit (errata E4.12).
    """
    check_positive("warmup_periods", warmup_periods, what="the warm-up length in periods")
    check_int("n_grid", n_grid, minimum=16, what="the samples per period")
    flow = sleigh_flow(reltol)
    p = prm.closed_loop_vector()
    T0 = prm.natural_period()
    check_int(
        "warmup_steps_per_period",
        warmup_steps_per_period,
        minimum=4,
        what="the warm-up output points per period",
    )
    n_warm = max(int(warmup_steps_per_period * warmup_periods), warmup_steps_per_period)
    warm = flow.trajectory(prm.theory_guess(), p, warmup_periods * T0, n_warm)
    if np.max(np.abs(warm[:, 1])) > math.pi:
        raise _spinning_error(prm)
    res = limit_cycle_by_shooting(flow, p, warm[-1], T0, options)
    if not res.success:
        return SleighCycle(
            res, None, orbit=None, params=prm, success=False, status=res.status, message=res.message
        )
    stats, orbit = orbit_statistics(flow, p, res.x0, res.period, n_grid)
    if stats.max_heading_deviation > math.pi:
        raise _spinning_error(prm)
    return SleighCycle(
        res, stats, orbit=orbit, params=prm, success=True, status=res.status, message=res.message
    )


def _spinning_error(prm: SleighParams) -> ParameterError:
    r = k1_max(prm.a, prm.K2)
    if r.success:
        bound = (
            f"the reduced pendulum Eq. 4.12 (fast-speed limit, Fig. 4.5; a = "
            f"{prm.a:.4g}) has its boundary at K1_max = {r.K1_max:.6g} for K2 = "
            f"{prm.K2:g} (the full closed loop can exceed it when d < sqrt(K2))"
        )
    else:
        bound = f"the Fig. 4.5 boundary could not be computed ({r.message})"
    return ParameterError(
        "K1",
        f"K1 = {prm.K1!r}, K2 = {prm.K2!r} are outside the forward-swimming region: "
        f"the closed loop spins (|gamma| > pi); {bound}; lower K1 or raise K2",
        prm.K1,
    )


@dataclass(frozen=True)
class LongSimulationResult(Result):
    """The cycle found by simulating until transients decay (``success``: settled)."""

    x0: np.ndarray
    period: float
    periodicity_error: float
    simulated_time: float
    periods_simulated: int


def cycle_by_long_simulation(
    prm: SleighParams,
    tol: float = 1e-8,
    max_periods: int = 2000,
    reltol: float = 1e-12,
    steps_per_period: int = 64,
) -> LongSimulationResult:
    """Brute force: simulate period after period until the return map settles.

    Successive upward crossings of the section ``gamma = 0`` (``omega > 0``)
    are located on the output grid and refined by Newton in time; the run
    stops when two successive returns differ by less than ``tol``
    (infinity norm), which is the periodicity error at that point.

    Returns
    -------
    LongSimulationResult
        ``success`` False if ``max_periods`` returns did not settle.
    """
    check_positive("tol", tol, what="the periodicity tolerance")
    flow = sleigh_flow(reltol)
    p = prm.closed_loop_vector()
    T0 = prm.natural_period()
    x = prm.theory_guess()
    t = 0.0
    prev_x, prev_t = None, None
    err = math.inf
    for k in range(max_periods):
        traj = flow.trajectory(x, p, T0, steps_per_period)
        g = traj[:, 1]
        up = np.nonzero((g[:-1] < 0.0) & (g[1:] >= 0.0))[0]
        if up.size:
            i = up[0]
            xc, tc = flow.section_crossing(traj[i], p, T0 / steps_per_period, index=1)
            t_cross = t + i * T0 / steps_per_period + tc
            if prev_x is not None:
                err = float(np.max(np.abs(xc - prev_x)))
                if err < tol:
                    return LongSimulationResult(
                        xc,
                        t_cross - prev_t,
                        err,
                        t_cross,
                        k + 1,
                        status="settled",
                        message=f"settled after {k + 1} periods",
                    )
            prev_x, prev_t = xc, t_cross
        x = traj[-1]
        t += T0
    return LongSimulationResult(
        prev_x if prev_x is not None else x,
        math.nan,
        err,
        t,
        max_periods,
        success=False,
        status="not_settled",
        message=f"return map did not settle below tol={tol:g} in "
        f"{max_periods} periods (last change {err:.3e})",
    )
