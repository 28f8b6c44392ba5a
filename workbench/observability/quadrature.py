"""Time rules for the gramian integral ∫₀^τ … dt.

A :class:`TimeRule` splits the horizon ``[0, τ]`` into ``n_intervals`` equal
intervals (the zero-order-hold intervals of a time-varying input such as the
foil's angle of attack, which the experiment updates at 20 Hz) and places the
same nodes, with the same weights, inside each interval.  Two rules exist:

* :func:`gauss_legendre_rule` — composite Gauss–Legendre quadrature of the
  continuous-time integral: each hold interval is split into ``panels``
  equal panels with ``order`` nodes each.  The integrand is smooth inside
  every interval (the input is constant there), so the rule is exact for
  polynomials of degree ``2·order − 1`` on each panel and its error falls
  like ``h^{2·order}`` with the panel length h: with the defaults (order 8,
  4 panels) a horizon of a few periods of the fastest output oscillation is
  integrated to ~1e-12 relative, below the integrator tolerance.
* :func:`sampled_rule` — the gramian of *sampled* measurements
  ``Δt · Σ_k`` over the sample times ``t_k = k/f_s`` (``k = 0 … N−1``), which
  is what a filter running at ``f_s`` actually sees.  Multiplying by ``Δt``
  keeps it comparable across sampling rates: it tends to the continuous
  integral as ``f_s → ∞``, so a path whose sampled gramian differs much
  between 20 Hz and 200 Hz is exploiting aliasing.

Nodes come from :func:`scipy.special.roots_legendre`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import roots_legendre

from workbench.params import ParameterError, check_int, check_range

__all__ = [
    "TimeRule",
    "gauss_legendre_rule",
    "sampled_rule",
    "DEFAULT_QUADRATURE_ORDER",
    "DEFAULT_PANELS",
    "MAX_HORIZON",
]

#: Gauss–Legendre nodes per panel (exact to degree 15 on each panel).
DEFAULT_QUADRATURE_ORDER = 8
#: Gauss–Legendre panels per hold interval.
DEFAULT_PANELS = 4
#: Longest horizon accepted [s]; a guard against unit mistakes (ms for s).
MAX_HORIZON = 1.0e4


@dataclass(frozen=True)
class TimeRule:
    """Nodes and weights of a composite rule on ``[0, τ]``.

    Attributes
    ----------
    tau : float
        Horizon τ [s].
    n_intervals : int
        Number of equal intervals; a time-varying input is constant on each.
    offsets : numpy.ndarray
        Node times inside one interval, relative to its start, in ``[0, Δ)``
        or ``(0, Δ)`` [s], increasing.
    weights : numpy.ndarray
        Weight of each node [s]; the same in every interval.
    kind : str
        ``"gauss-legendre"`` or ``"sampled"``.
    """

    tau: float
    n_intervals: int
    offsets: np.ndarray
    weights: np.ndarray
    kind: str

    @property
    def interval(self) -> float:
        """Length Δ = τ / n_intervals of one interval [s]."""
        return self.tau / self.n_intervals

    @property
    def nodes_per_interval(self) -> int:
        """Number of nodes in each interval."""
        return int(self.offsets.size)

    @property
    def times(self) -> np.ndarray:
        """All node times on ``[0, τ]``, interval by interval [s]."""
        starts = self.interval * np.arange(self.n_intervals)
        return (starts[:, None] + self.offsets[None, :]).reshape(-1)

    @property
    def all_weights(self) -> np.ndarray:
        """The weight of every node in :attr:`times` order [s]."""
        return np.tile(self.weights, self.n_intervals)


def _check_tau(tau: float) -> float:
    tau = float(tau) if np.isscalar(tau) else tau
    if not isinstance(tau, float) or not np.isfinite(tau) or tau <= 0 or tau > MAX_HORIZON:
        raise ParameterError(
            "tau",
            f"tau must be a horizon in (0, {MAX_HORIZON:g}] s (got {tau!r}); "
            "tau is the length of the gramian integral, Eq. 5.28",
        )
    return tau


def gauss_legendre_rule(
    tau: float,
    n_intervals: int = 1,
    *,
    order: int = DEFAULT_QUADRATURE_ORDER,
    panels: int = DEFAULT_PANELS,
) -> TimeRule:
    """Composite Gauss–Legendre rule for ``∫₀^τ g(t) dt``.

    Parameters
    ----------
    tau : float
        Horizon τ > 0 [s].
    n_intervals : int, optional
        Number of equal intervals (input hold intervals), default 1.
    order : int, optional
        Nodes per panel, 1 … 64 (default :data:`DEFAULT_QUADRATURE_ORDER`).
    panels : int, optional
        Equal panels per hold interval (default :data:`DEFAULT_PANELS`).

    Returns
    -------
    TimeRule

    Examples
    --------
    >>> rule = gauss_legendre_rule(2.0, 4, order=3, panels=2)
    >>> float(rule.all_weights.sum())
    2.0
    """
    tau = _check_tau(tau)
    n_intervals = check_int(
        "n_intervals", n_intervals, minimum=1, what="number of input hold intervals on [0, tau]"
    )
    order = check_int("order", order, minimum=1, what="Gauss-Legendre nodes per panel")
    panels = check_int("panels", panels, minimum=1, what="Gauss-Legendre panels per hold interval")
    if order > 64:
        raise ParameterError(
            "order",
            f"order must be in [1, 64] (got {order}); "
            "order is the number of Gauss-Legendre nodes per interval",
        )
    xi, w = roots_legendre(order)
    hp = tau / n_intervals / panels
    starts = hp * np.arange(panels)
    offsets = (starts[:, None] + 0.5 * hp * (xi[None, :] + 1.0)).reshape(-1)
    weights = np.tile(0.5 * hp * w, panels)
    return TimeRule(
        tau=tau, n_intervals=n_intervals, offsets=offsets, weights=weights, kind="gauss-legendre"
    )


def sampled_rule(tau: float, sample_rate: float, n_intervals: int | None = None) -> TimeRule:
    """Rule of sampled measurements: ``Σ_k (1/f_s) g(k/f_s)``, ``k = 0 … N−1``.

    Parameters
    ----------
    tau : float
        Horizon τ > 0 [s]; ``τ · f_s`` must be an integer N (the number of
        samples).
    sample_rate : float
        Sampling rate f_s [Hz], in (0, 1e6].
    n_intervals : int, optional
        Input hold intervals; ``N`` must be a multiple of it.  Default: one
        interval per sample (the input is held between samples, as the
        experiment's servo command is).

    Returns
    -------
    TimeRule
    """
    tau = _check_tau(tau)
    fs = check_range(
        "sample_rate",
        sample_rate,
        1e-9,
        1e6,
        what="measurement sampling rate in Hz (the experiment used 20 Hz)",
    )
    n_samples_f = tau * fs
    n_samples = int(round(n_samples_f))
    if n_samples < 1 or abs(n_samples_f - n_samples) > 1e-9 * max(1.0, n_samples_f):
        raise ParameterError(
            "tau",
            f"tau * sample_rate must be a positive integer number of samples "
            f"(got tau={tau!r} s, sample_rate={sample_rate!r} Hz, product {n_samples_f!r})",
        )
    if n_intervals is None:
        n_intervals = n_samples
    n_intervals = check_int(
        "n_intervals", n_intervals, minimum=1, what="number of input hold intervals on [0, tau]"
    )
    if n_samples % n_intervals:
        raise ParameterError(
            "n_intervals",
            f"n_intervals must divide the number of samples {n_samples} "
            f"(got {n_intervals}); each hold interval must contain whole samples",
        )
    per = n_samples // n_intervals
    dt = 1.0 / fs
    return TimeRule(
        tau=tau,
        n_intervals=n_intervals,
        offsets=dt * np.arange(per),
        weights=np.full(per, dt),
        kind="sampled",
    )
