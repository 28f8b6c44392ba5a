"""The zebrafish escape of one recorded approach, fitted to its kinematics (§3.4.1, Fig. 3.6).

A trial in the CSV format of ``docs/pam_csv_format.rst`` that records one
approach of the hybrid model: the prey rests until it detects the predator at
time t0 (range l), escapes along a straight line with the sawtooth speed
profile of Fig. 3.6 (linear rise to its maximum speed v_t at χη, linear fall
to rest at η), and rests again.  Its displacement along the escape direction
is

    x(t) = x0 + D(t − t0),   D(τ) = 0                                  (τ ≤ 0),
                             D(τ) = v_t τ² / (2χη)                     (0 ≤ τ ≤ χη),
                             D(τ) = v_t χη/2 + v_t (τ' − τ'²/(2(1−χ)η)),
                                    τ' = τ − χη                        (χη ≤ τ ≤ η),
                             D(τ) = v_t η / 2                          (τ ≥ η),

and (x0, t0, η, χ, v_t) are fitted by bounded least squares
(:func:`scipy.optimize.least_squares`; D is continuously differentiable in
all five, so Gauss–Newton converges quadratically on clean data).  From the
fit: the sensing distance l = the range at t0 (the predator position
interpolated linearly in time, the prey at its rest point), the escape angle
θ between the escape direction and the line of sight pointing away from the
predator at t0 (0 = straight away, §3.4.4.2), and the predator speed v_p, the
speed of the least-squares constant-velocity fit of its track (the model's
predator closes at constant speed; unlike finite-difference speeds, this is
not biased upwards by position noise).  These are the per-approach samples
of Table 3.2 (l and η lognormal; v_p, v_t, χ deterministic).

:func:`simulate_escape_trial` / :func:`synthetic_escape_trials` write such
approaches from known parameters (the predator closes straight at constant
speed, the prey flees straight away).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from workbench.pam.densities import Lognormal, wrap_angle
from workbench.pam.trials import Trial
from workbench.params import (
    ParameterError,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
)
from workbench.results import Result

__all__ = ["EscapeFit", "fit_escape_trial", "simulate_escape_trial", "synthetic_escape_trials"]

#: Default onset threshold: fraction of the total escape displacement that marks the
#: first moving sample and the last sample before rest in the initial guess.
REST_FRACTION = 0.02


def _displacement(tau, eta, chi, v_t):
    """D(τ) of the sawtooth speed profile (module docstring), vectorised over τ."""
    tau = np.asarray(tau, dtype=float)
    a, b = chi * eta, (1.0 - chi) * eta
    t1 = np.clip(tau, 0.0, a)
    t2 = np.clip(tau - a, 0.0, b)
    rise = v_t * t1**2 / (2.0 * a) if a > 0 else np.zeros_like(t1)
    fall = v_t * (t2 - t2**2 / (2.0 * b)) if b > 0 else np.zeros_like(t2)
    return rise + fall


@dataclass(frozen=True)
class EscapeFit(Result):
    """The escape of one approach fitted by :func:`fit_escape_trial`.

    Attributes
    ----------
    trial_id : str
    l : float
        Sensing (flush) distance: range at the onset of the escape, m.
    eta : float
        Escape duration η, s.
    chi : float
        Fraction of η at which the prey reaches its maximum speed, χ.
    v_t : float
        Maximum prey speed (peak of the sawtooth), m/s.
    v_p : float
        Predator speed: of the least-squares constant-velocity fit of its track, m/s.
    escape_angle : float
        Angle θ in (−π, π] between the escape direction and the line of sight
        pointing away from the predator at the onset, rad (0 = straight away).
    t0 : float
        Onset of the escape, s (the time of the trial's clock).
    rms : float
        Root-mean-square residual of the prey displacement, m.
    nfev : int
        Residual evaluations of the least-squares solve.
    success : bool
        The solve converged and the whole escape (onset and return to rest)
        lies inside the record; ``status`` is ``"converged"``,
        ``"no-escape"``, ``"onset-not-recorded"``, ``"escape-not-completed"``
        or ``"not-converged"`` (the message says why).
    """

    trial_id: str
    l: float
    eta: float
    chi: float
    v_t: float
    v_p: float
    escape_angle: float
    t0: float
    rms: float
    nfev: int


def _failed(trial_id: str, status: str, message: str) -> EscapeFit:
    nan = float("nan")
    return EscapeFit(
        trial_id,
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
        0,
        success=False,
        status=status,
        message=message,
    )


def fit_escape_trial(
    trial: Trial,
    *,
    rest_fraction: float = REST_FRACTION,
    xtol: float = 1e-12,
    ftol: float = 1e-12,
    max_nfev: int = 200,
) -> EscapeFit:
    """Fit the sawtooth escape of Fig. 3.6 to one recorded approach.

    Parameters
    ----------
    trial : Trial
        One approach: the prey at rest, its escape, and rest again (the
        record must start before the onset and end after the prey stops).
    rest_fraction : float
        In (0, 0.5): the samples where the prey has covered ``rest_fraction``
        and ``1 − rest_fraction`` of its total displacement bracket the
        escape in the initial guess (default 0.02).
    xtol, ftol : float
        Tolerances of :func:`scipy.optimize.least_squares` (default 1e-12).
    max_nfev : int
        Residual evaluations allowed (default 200).

    Returns
    -------
    EscapeFit
        ``success`` False (with nan values) when the prey does not move, the
        onset or the end of the escape lies outside the record, or the solve
        did not converge.

    References
    ----------
    Free (2019), §3.4.1, Fig. 3.6 and Table 3.2.

    Examples
    --------
    >>> trial = simulate_escape_trial("A1", l=0.010, eta=0.25, v_p=0.13, v_t=0.4, chi=0.2,
    ...                               t_before=0.0517)
    >>> fit = fit_escape_trial(trial)
    >>> fit.status, round(fit.l, 6), round(fit.eta, 6), round(fit.chi, 6), round(fit.v_t, 6)
    ('converged', 0.01, 0.25, 0.2, 0.4)
    """
    check_range(
        "rest_fraction",
        rest_fraction,
        0.0,
        0.5,
        lo_inclusive=False,
        hi_inclusive=False,
        what="fraction of the escape displacement",
    )
    check_positive("xtol", xtol)
    check_positive("ftol", ftol)
    check_int("max_nfev", max_nfev, minimum=1)
    t = trial.t
    prey = np.stack([trial.x_t, trial.y_t], axis=1)
    pred = np.stack([trial.x_p, trial.y_p], axis=1)
    step = prey[-1] - prey[0]
    total = float(np.hypot(*step))
    if total == 0.0:
        return _failed(
            trial.trial_id, "no-escape", "the prey ends where it starts: no escape to fit"
        )
    e = step / total
    x = (prey - prey[0]) @ e
    lo = np.flatnonzero(x > rest_fraction * total)
    hi = np.flatnonzero(x >= (1.0 - rest_fraction) * total)
    if lo.size == 0 or hi.size == 0 or lo[0] == 0:
        return _failed(
            trial.trial_id,
            "onset-not-recorded",
            "the prey is already moving at "
            "the first sample: the record must start before the escape",
        )
    # initial guess from the bracketing samples (for a clean sawtooth with chi = 0.2 the
    # 2 % and 98 % points lie 0.06 eta after the onset and 0.13 eta before the end)
    t_lo, t_hi = t[lo[0]], t[hi[0]]
    eta_g = max((t_hi - t_lo) / 0.8, 2.0 * float(np.min(np.diff(t))))
    t0_g = t_lo - 0.06 * eta_g
    speed = np.gradient(x, t)
    chi_g = float(np.clip((t[int(np.argmax(speed))] - t0_g) / eta_g, 0.05, 0.95))
    z0 = np.array([0.0, t0_g, eta_g, chi_g, 2.0 * total / eta_g])
    span = t[-1] - t[0]
    lower = [-np.inf, t[0] - span, 1e-9 * span, 0.0, 0.0]
    upper = [np.inf, t[-1], 2.0 * span, 1.0, np.inf]
    z0 = np.clip(z0, lower, upper)

    def residual(z):
        x0, t0, eta, chi, v_t = z
        return x0 + _displacement(t - t0, eta, chi, v_t) - x

    sol = least_squares(
        residual,
        z0,
        bounds=(lower, upper),
        method="trf",
        x_scale="jac",
        xtol=xtol,
        ftol=ftol,
        gtol=1e-15,
        max_nfev=max_nfev,
    )
    x0, t0, eta, chi, v_t = (float(v) for v in sol.x)
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    if sol.status <= 0:
        return _failed(trial.trial_id, "not-converged", f"least squares: {sol.message}")
    if t0 <= t[0]:
        return _failed(
            trial.trial_id,
            "onset-not-recorded",
            f"fitted onset t0 = {t0:.4g} s is not after the first sample ({t[0]:.4g} s)",
        )
    if t0 + eta >= t[-1]:
        return _failed(
            trial.trial_id,
            "escape-not-completed",
            f"the fitted escape ends at "
            f"{t0 + eta:.4g} s, after the last sample ({t[-1]:.4g} s): the prey "
            "must come to rest inside the record",
        )
    rest = prey[0] + x0 * e
    pred0 = np.array([np.interp(t0, t, pred[:, 0]), np.interp(t0, t, pred[:, 1])])
    los = rest - pred0
    l = float(np.hypot(*los))
    theta = float(wrap_angle(np.arctan2(los[0] * e[1] - los[1] * e[0], los @ e)))
    velocity = np.polyfit(t - t[0], pred, 1)[0]  # (vx, vy) of the best straight line
    v_p = float(np.hypot(*velocity))
    return EscapeFit(
        trial.trial_id,
        l,
        eta,
        chi,
        v_t,
        v_p,
        theta,
        t0,
        rms,
        int(sol.nfev),
        status="converged",
        message=f"least squares: {sol.message}",
    )


def simulate_escape_trial(
    trial_id: str,
    *,
    l: float,
    eta: float,
    v_p: float,
    v_t: float,
    chi: float,
    dt: float = 2e-3,
    t_before: float = 0.05,
    t_after: float = 0.05,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Trial:
    """A recorded approach from known parameters (Figs. 3.6–3.7, one approach).

    The prey rests at the origin; the predator starts on the negative x axis
    and closes along it at constant speed ``v_p``, reaching the range ``l`` at
    t0 = ``t_before``; the prey then flees straight away (+x) with the
    sawtooth profile (``eta``, ``chi``, peak ``v_t``) and rests again.
    Sampled every ``dt`` from t = 0 to t0 + η + ``t_after``; Gaussian noise
    of std ``noise`` (m) is added to every coordinate.

    Parameters
    ----------
    trial_id : str
    l, eta, v_p, v_t : float
        Sensing distance (m), escape duration (s), predator and maximum prey
        speeds (m/s), all > 0.
    chi : float
        In [0, 1].
    dt, t_before, t_after : float
        Sample spacing, recorded time before the onset and after the end of
        the escape, s (> 0).
    noise : float
        Position noise std, m (≥ 0; needs ``rng`` when > 0).
    rng : numpy.random.Generator, optional
    """
    for name, val in (
        ("l", l),
        ("eta", eta),
        ("v_p", v_p),
        ("v_t", v_t),
        ("dt", dt),
        ("t_before", t_before),
        ("t_after", t_after),
    ):
        check_positive(name, val)
    check_range("chi", chi, 0.0, 1.0, what="fraction of eta at which v_t is reached")
    check_nonnegative("noise", noise, what="position noise std in m")
    if noise > 0 and rng is None:
        raise ParameterError("rng", "rng (a numpy Generator) is required when noise > 0", rng)
    n = int(np.floor((t_before + eta + t_after) / dt)) + 1
    t = dt * np.arange(n)
    x_p = -(l + v_p * t_before) + v_p * t
    x_t = _displacement(t - t_before, eta, chi, v_t)
    pos = [x_p, np.zeros(n), x_t, np.zeros(n)]
    if noise > 0:
        pos = [p + noise * rng.standard_normal(n) for p in pos]
    return Trial(trial_id, t, *pos)


def synthetic_escape_trials(
    n_trials: int,
    *,
    l: Lognormal,
    eta: Lognormal,
    v_p: float,
    v_t: float,
    chi: float,
    rng: np.random.Generator,
    dt: float = 2e-3,
    t_before: float = 0.05,
    t_after: float = 0.05,
    noise: float = 0.0,
) -> tuple[list[Trial], dict]:
    """Approaches with l and η drawn from their lognormals (Table 3.2).

    Each onset falls at a uniformly random phase of the sampling grid
    (``t_before`` + U[0, ``dt``)), as in a real recording.

    Returns
    -------
    trials : list of Trial
        Ids ``A001``, ``A002``, ...
    truth : dict
        Arrays ``l`` and ``eta`` per trial, and the onset times ``t0``.
    """
    check_int("n_trials", n_trials, minimum=1)
    ls = l.sample(rng, n_trials)
    etas = eta.sample(rng, n_trials)
    t0s = t_before + dt * rng.random(n_trials)
    trials = [
        simulate_escape_trial(
            f"A{i + 1:03d}",
            l=float(ls[i]),
            eta=float(etas[i]),
            v_p=v_p,
            v_t=v_t,
            chi=chi,
            dt=dt,
            t_before=float(t0s[i]),
            t_after=t_after,
            noise=noise,
            rng=rng,
        )
        for i in range(n_trials)
    ]
    return trials, {"l": ls, "eta": etas, "t0": t0s}
