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

from typing import Any, Sequence

import numpy as np

from .protocol import StateEstimate
from .statespace import StateSpaceModel, wrap_periodic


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


def coverage(
    truth: np.ndarray, lower: np.ndarray, upper: np.ndarray, periods: Sequence[float | None]
) -> float:
    """Fraction of (step, component) pairs with the truth inside the credible interval."""
    hits = []
    for k in range(len(truth)):
        est = StateEstimate(
            mean=lower[k], cov=np.eye(len(periods)), mode=lower[k], lower=lower[k], upper=upper[k]
        )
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


def snapping_chi2(model: StateSpaceModel, axes, truth: np.ndarray, z: np.ndarray, inputs) -> dict:
    """How much sharper the likelihood is than a grid: chi-square at the truth and at its nearest node.

    For each step ``k`` the measurement chi-square of ``z_k`` is evaluated at the
    true state and at the grid node nearest to it. A consistent model gives a
    median near ``m`` (the number of channels) at the truth; a nearest-node value
    far above that means the node likelihood of the true cell is negligible and
    the posterior snaps between cells (§5.5.2: "only one grid-division away").

    Returns medians and the fraction of steps whose nearest node has chi2 > 100.
    """
    truth = np.atleast_2d(truth)
    nearest = np.stack([ax.nearest(truth[:, i]) for i, ax in enumerate(axes)], axis=1)
    c_true = np.array([chi2_at(model, truth[k], z[k], inputs[k])[0] for k in range(len(truth))])
    c_node = np.array([chi2_at(model, nearest[k], z[k], inputs[k])[0] for k in range(len(truth))])
    return {
        "chi2_truth_median": float(np.median(c_true)),
        "chi2_nearest_node_median": float(np.median(c_node)),
        "fraction_nearest_node_chi2_above_100": float(np.mean(c_node > 100.0)),
    }
