"""Accuracy and consistency metrics of a filter run.

Errors are angle-wrapped on periodic components. NEES is
``e^T P^-1 e`` (mean ``n`` for a consistent filter); coverage is the
fraction of (step, component) pairs whose truth lies in the filter's 95%
credible interval (0.95 for a consistent filter); the time to converge is
the first time after which every component's error stays inside its
tolerance; a run has settled on a wrong mode when, over the second half,
the median error of a watched component (``phi`` or ``gamma``) exceeds its
tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .protocol import StateEstimate
from .statespace import StateSpaceModel, wrap_periodic


@dataclass
class TrackRecord:
    """Everything recorded in one filter run (arrays over K steps)."""

    t: np.ndarray
    truth: np.ndarray
    mean: np.ndarray
    mode: np.ndarray
    cov: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    step_seconds: np.ndarray
    counters: dict[str, int] = field(default_factory=dict)
    failed: bool = False
    message: str = ""

    @classmethod
    def empty(cls, K: int, n: int) -> "TrackRecord":
        """Allocate a record of K steps for n states, filled with NaN."""
        nan = np.full((K, n), np.nan)
        return cls(t=np.full(K, np.nan), truth=nan.copy(), mean=nan.copy(), mode=nan.copy(),
                   cov=np.full((K, n, n), np.nan), lower=nan.copy(), upper=nan.copy(),
                   step_seconds=np.full(K, np.nan))

    def store(self, k: int, t: float, truth: np.ndarray, est: StateEstimate, seconds: float) -> None:
        """Store step ``k``."""
        self.t[k], self.truth[k] = t, truth
        self.mean[k], self.mode[k], self.cov[k] = est.mean, est.mode, est.cov
        self.lower[k], self.upper[k] = est.lower, est.upper
        self.step_seconds[k] = seconds


def errors(truth: np.ndarray, estimate: np.ndarray, periods: Sequence[float | None]) -> np.ndarray:
    """``estimate - truth`` (K, n), wrapped on periodic components."""
    return wrap_periodic(np.asarray(estimate, float) - np.asarray(truth, float), periods)


def rmse(err: np.ndarray, start: int = 0) -> np.ndarray:
    """Root-mean-square of each component of ``err[start:]`` (NaN rows skipped)."""
    e = np.asarray(err, float)[start:]
    return np.sqrt(np.nanmean(e * e, axis=0))


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` per step (inf if P singular)."""
    out = np.full(len(err), np.inf)
    for k, (e, P) in enumerate(zip(err, cov)):
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(P))):
            out[k] = np.nan
            continue
        try:
            L = np.linalg.cholesky(0.5 * (P + P.T))
        except np.linalg.LinAlgError:
            continue
        w = np.linalg.solve(L, e)
        out[k] = float(w @ w)
    return out


def coverage(truth: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             periods: Sequence[float | None]) -> float:
    """Fraction of (step, component) pairs with the truth inside the credible interval."""
    hits = []
    for k in range(len(truth)):
        est = StateEstimate(mean=lower[k], cov=np.eye(len(periods)), mode=lower[k],
                            lower=lower[k], upper=upper[k])
        if np.all(np.isfinite(lower[k])):
            hits.append(est.contains(truth[k], periods))
    return float(np.mean(hits)) if hits else float("nan")


def converge_time(t: np.ndarray, err: np.ndarray, tolerance: np.ndarray) -> float:
    """First time after which ``|err_i| <= tolerance_i`` for every i until the end (inf: never)."""
    ok = np.all(np.abs(np.asarray(err, float)) <= np.asarray(tolerance, float), axis=1)
    if not ok[-1]:
        return float("inf")
    bad = np.flatnonzero(~ok)
    return float(t[0] if len(bad) == 0 else t[bad[-1] + 1])


def wrong_mode(err: np.ndarray, tolerance: Sequence[float | None], start: int) -> bool:
    """True when the median |error| of any watched component over ``err[start:]`` exceeds its tolerance."""
    e = np.abs(np.asarray(err, float)[start:])
    for i, tol in enumerate(tolerance):
        if tol is not None and np.nanmedian(e[:, i]) > tol:
            return True
    return False


def chi2_at(model: StateSpaceModel, x: np.ndarray, z: np.ndarray, u: Any) -> np.ndarray:
    """Measurement chi-square ``(z - h(x))^T R^-1 (z - h(x))`` at rows ``x`` (N, n)."""
    d = np.asarray(z, float) - model.measurement(np.atleast_2d(x), u)
    L = np.linalg.cholesky(model.R)
    w = np.linalg.solve(L, d.T)
    return np.sum(w * w, axis=0)


def summarise(record: TrackRecord, periods: Sequence[float | None], *, tolerance: np.ndarray,
              wrong_mode_tolerance: Sequence[float | None], second_half: bool = True) -> dict[str, Any]:
    """Metrics of one run: RMSE per state (second half), NEES, coverage, convergence, wrong mode."""
    K = len(record.t)
    start = K // 2 if second_half else 0
    err = errors(record.truth, record.mean, periods)
    ne = nees(err[start:], record.cov[start:])
    return {
        "rmse": rmse(err, start),
        "nees_mean": float(np.nanmean(ne)) if np.any(np.isfinite(ne)) else float("inf"),
        "coverage95": coverage(record.truth[start:], record.lower[start:], record.upper[start:], periods),
        "converge_time": converge_time(record.t, err, tolerance),
        "wrong_mode": wrong_mode(err, wrong_mode_tolerance, start),
        "ms_per_step": float(1e3 * np.nanmedian(record.step_seconds)),
        "failed": record.failed,
    }
