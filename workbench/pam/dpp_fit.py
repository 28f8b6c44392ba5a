"""Per-trial fit of the desired pursuit angle δ* (and optionally the gain k), Eq. (3.1).

For each trial the DPP steering law

    ẋ_p = v_p(t) cos γ_p,  ẏ_p = v_p(t) sin γ_p,  γ̇_p = k wrap(λ + δ* − γ_p),

driven by the measured predator speed and the measured prey track (both
linearly interpolated between samples), is integrated from the first
measured predator position and heading with a fixed-step RK4 scheme
(``substeps`` per sample interval) written in CasADi. δ* (and k) minimise the
mean squared distance between simulated and measured predator positions; the
NLP is solved by IPOPT with exact derivatives. Free (2019, §3.3.1) swept δ*
over (−π, π]; the optional coarse sweep here only seeds IPOPT.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.pam.densities import wrap_angle
from workbench.pam.trials import Trial, kinematics
from workbench.params import check_int, check_positive
from workbench.results import Result

__all__ = ["DPPFitSettings", "DPPFit", "fit_dpp_trial", "fit_dpp_trials"]


@dataclass(frozen=True)
class DPPFitSettings:
    """Settings of the δ* fit.

    Parameters
    ----------
    fit_gain : bool
        Also fit k (default False: k is fixed at ``k``).
    k : float
        Gain in 1/s used when ``fit_gain`` is False, and the initial guess otherwise.
    k_bounds : (float, float)
        Bounds on k when fitted, 1/s.
    substeps : int
        RK4 steps per sample interval (default 4).
    fit_heading : bool
        Also fit the initial predator heading γ_p(0) (default True): the
        finite-difference heading at the first sample is the least accurate.
    n_sweep : int
        Coarse δ* grid on (−π, π] evaluated to seed IPOPT (default 24; 0: seed with the
        circular mean of the geometric δ(t)).
    tol : float
        IPOPT tolerance.
    """

    fit_gain: bool = False
    k: float = 5.0
    k_bounds: tuple = (0.1, 100.0)
    fit_heading: bool = True
    substeps: int = 4
    n_sweep: int = 24
    tol: float = 1e-10

    def __post_init__(self):
        check_positive("k", self.k, what="DPP feedback gain in 1/s, Eq. (3.1)")
        lo, hi = self.k_bounds
        check_positive("k_bounds", lo)
        if not hi > lo:
            raise ValueError(f"k_bounds must be increasing (got {self.k_bounds!r})")
        check_int("substeps", self.substeps, minimum=1)
        check_int("n_sweep", self.n_sweep, minimum=0)
        check_positive("tol", self.tol)


@dataclass(frozen=True)
class DPPFit(Result):
    """Result of one trial's fit (scipy OptimizeResult-like)."""

    trial_id: str
    delta_star: float
    k: float
    rms: float
    iterations: int


@lru_cache(maxsize=8)
def _step_function(substeps: int) -> ca.Function:
    x = ca.SX.sym("x", 3)  # x_p, y_p, gamma_p
    th = ca.SX.sym("theta", 2)  # delta_star, k
    v = ca.SX.sym("v", 2)  # v_p at both ends of the interval
    q = ca.SX.sym("q", 4)  # prey x, y at both ends
    h = ca.SX.sym("h")

    def f(z, s):  # s in [0, 1] along the interval
        vp = v[0] + s * (v[1] - v[0])
        qx = q[0] + s * (q[2] - q[0])
        qy = q[1] + s * (q[3] - q[1])
        lam = ca.atan2(qy - z[1], qx - z[0])
        e = lam + th[0] - z[2]
        return ca.vertcat(
            vp * ca.cos(z[2]), vp * ca.sin(z[2]), th[1] * ca.atan2(ca.sin(e), ca.cos(e))
        )

    z = x
    dt = h / substeps
    for i in range(substeps):
        s0 = i / substeps
        k1 = f(z, s0)
        k2 = f(z + dt / 2 * k1, s0 + 0.5 / substeps)
        k3 = f(z + dt / 2 * k2, s0 + 0.5 / substeps)
        k4 = f(z + dt * k3, s0 + 1.0 / substeps)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "dpp_interval", [x, th, v, q, h], [z], ["x", "theta", "v", "q", "h"], ["x_next"]
    )


@lru_cache(maxsize=64)
def _trajectory_function(n_intervals: int, substeps: int) -> ca.Function:
    return _step_function(substeps).mapaccum("dpp_trajectory", n_intervals, ["x"], ["x_next"])


def fit_dpp_trial(trial: Trial, settings: DPPFitSettings = DPPFitSettings()) -> DPPFit:
    """Fit δ* (and k) of Eq. (3.1) to one trial by least squares with IPOPT."""
    kin = kinematics(trial)
    n = trial.t.size
    F = _trajectory_function(n - 1, settings.substeps)
    dsym = ca.MX.sym("delta_star")
    ksym = ca.MX.sym("k") if settings.fit_gain else settings.k
    th = ca.vertcat(dsym, ksym)
    V = np.vstack([kin.v_p[:-1], kin.v_p[1:]])
    Q = np.vstack([trial.x_t[:-1], trial.y_t[:-1], trial.x_t[1:], trial.y_t[1:]])
    H = np.diff(trial.t)[None, :]
    gsym = ca.MX.sym("gamma_p0") if settings.fit_heading else kin.gamma_p[0]
    x0 = ca.vertcat(trial.x_p[0], trial.y_p[0], gsym)
    X = F(x=x0, theta=ca.repmat(th, 1, n - 1), v=V, q=Q, h=H)["x_next"]
    ex = X[0, :] - trial.x_p[None, 1:]
    ey = X[1, :] - trial.y_p[None, 1:]
    obj = (ca.sumsqr(ex) + ca.sumsqr(ey)) / (n - 1)
    parts = (
        [dsym] + ([ksym] if settings.fit_gain else []) + ([gsym] if settings.fit_heading else [])
    )
    dec = ca.vertcat(*parts)
    g0 = float(kin.gamma_p[0])
    lbx = (
        [-np.pi]
        + ([settings.k_bounds[0]] if settings.fit_gain else [])
        + ([g0 - np.pi] if settings.fit_heading else [])
    )
    ubx = (
        [np.pi]
        + ([settings.k_bounds[1]] if settings.fit_gain else [])
        + ([g0 + np.pi] if settings.fit_heading else [])
    )
    c, s = np.cos(kin.delta).mean(), np.sin(kin.delta).mean()
    d0 = float(np.arctan2(s, c))
    if settings.n_sweep:
        J = ca.Function("objective", [dec], [obj])
        grid = (
            np.linspace(-np.pi, np.pi, settings.n_sweep, endpoint=False) + np.pi / settings.n_sweep
        )
        tail = ([settings.k] if settings.fit_gain else []) + ([g0] if settings.fit_heading else [])
        vals = [float(J(np.r_[g, tail])) for g in grid]
        d0 = float(grid[int(np.argmin(vals))])
    guess = (
        [d0] + ([settings.k] if settings.fit_gain else []) + ([g0] if settings.fit_heading else [])
    )
    solver = ca.nlpsol(
        "dpp_fit",
        "ipopt",
        {"x": dec, "f": obj},
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": settings.tol},
    )
    sol = solver(x0=guess, lbx=lbx, ubx=ubx)
    st = solver.stats()
    xs = np.atleast_1d(np.array(sol["x"]).ravel())
    status = st["return_status"]
    ok = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    return DPPFit(
        trial.trial_id,
        float(wrap_angle(xs[0])),
        float(xs[1]) if settings.fit_gain else settings.k,
        float(np.sqrt(float(sol["f"]))),
        int(st["iter_count"]),
        success=ok,
        status=status,
        message=f"IPOPT: {status}",
    )


def fit_dpp_trials(
    trials: list[Trial], settings: DPPFitSettings = DPPFitSettings()
) -> list[DPPFit]:
    """:func:`fit_dpp_trial` for each trial (serial; use a sweep for many)."""
    return [fit_dpp_trial(tr, settings) for tr in trials]
