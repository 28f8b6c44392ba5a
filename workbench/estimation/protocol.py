"""The estimator protocol, the estimate it returns, and measurement screening.

Every filter here (grid, unscented, particle) implements
``predict(u, dt)``, ``update(z, u=None)`` and ``estimate()``, so a closed
loop or a benchmark can swap them (a small strategy object, not a flag).
The shared base class screens each measurement before it is used:

* a measurement vector of the wrong length is a programming error and
  raises ``ParameterError``;
* non-finite channels (NaN, inf: dropped or corrupted samples) are left out;
  if none is finite the update is skipped and the prior kept;
* when a gate is asked for (``gate_sigma``; none by default), a channel is
  rejected only when the filter's own posterior predictive finds it
  implausible: its posterior predictive p-value
  ``p_k = E_x[P(|Z_k - h_k(x)| >= |z_k - h_k(x)|)] = sum_i w_i erfc(|z_k - h_k(x_i)| / sqrt(2 S_k(x_i)))``
  (Gelman, Meng & Stern 1996; the expectation over the posterior mixture:
  grid cells, particles, or the UKF's Gaussian) is below
  ``erfc(gate_sigma / sqrt 2)`` (5.7e-7 at 5 sigma). For a Gaussian predictive this is the
  classical ``|innovation| > gate_sigma sd`` gate; for a multimodal posterior a
  measurement near any mode of non-negligible weight is kept (a moment-matched
  Gaussian gate would reject one from a minor mode);
* after ``max_consecutive_rejections`` fully rejected updates the gate is
  re-opened for one update, so an overconfident filter cannot lock itself
  out of the data (recovery rather than silent divergence).

Everything rejected is counted in :class:`FilterCounters` and reported by
the returned :class:`UpdateOutcome`; nothing is dropped silently.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.special import erfc

from workbench.params import ParameterError, check_int, check_positive

from .statespace import StateSpaceModel

logger = logging.getLogger("workbench.estimation")

#: The vortex-street problems' innovation gate in predictive standard deviations: a
#: Gaussian channel exceeds 5 sigma with probability 5.7e-7, so over 700 steps x 3
#: channels a consistent filter rejects a good sample with probability 1e-3. Filters
#: built for a generic model have no gate unless one is asked for (``gate_sigma=None``).
DEFAULT_GATE_SIGMA = 5.0
#: Fully rejected updates in a row after which the gate re-opens once.
DEFAULT_MAX_CONSECUTIVE_REJECTIONS = 10


@dataclass(frozen=True, eq=False)
class StateEstimate:
    """A filter's summary of its posterior at one time.

    Attributes
    ----------
    mean : array (n,)
        Posterior mean (circular mean on periodic components).
    cov : array (n, n)
        Posterior covariance (angle-wrapped deviations).
    mode : array (n,)
        Maximum a-posteriori point (the mean for the Gaussian UKF).
    lower, upper : array (n,)
        Equal-tailed 95% marginal credible interval of each component; on a
        periodic component ``lower > upper`` means the interval wraps.
    """

    mean: np.ndarray
    cov: np.ndarray
    mode: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def contains(self, truth: np.ndarray, periods) -> np.ndarray:
        """Per-component flags: ``truth`` lies inside the 95% interval."""
        t = np.asarray(truth, float)
        inside = np.empty(t.shape, bool)
        for i, p in enumerate(periods):
            lo, hi, x = self.lower[i], self.upper[i], t[i]
            if p is None:
                inside[i] = lo <= x <= hi
            else:
                # measure from lo along the positive direction around the circle
                width = (hi - lo) % p
                inside[i] = ((x - lo) % p) <= width
        return inside


@dataclass
class FilterCounters:
    """What a filter did with its inputs, for fault reports.

    Not a :class:`workbench.results.Result`: it is the filter's live tally, incremented in
    place on every step (and extended by subclasses such as the moving-horizon estimator's
    counters); ``success``/``status``/``message`` would mean nothing here. The result that
    carries it is the closed loop's :class:`~workbench.estimation.closed_loop.LoopRun`
    (``counters`` = :meth:`to_dict`, the JSON keys below).
    """

    n_predict: int = 0
    n_update: int = 0
    n_skipped_nonfinite: int = 0
    n_channels_nonfinite: int = 0
    n_rejected_gate: int = 0
    n_channels_gated: int = 0
    n_gate_reopened: int = 0
    n_covariance_repairs: int = 0
    n_resampled: int = 0
    channel_gated: list[int] = field(
        default_factory=list
    )  #: updates in which each channel was gated

    def to_dict(self) -> dict[str, int]:
        """Plain-dict copy (JSON-able)."""
        return asdict(self)


@dataclass(frozen=True)
class UpdateOutcome:
    """What happened to one measurement.

    Attributes
    ----------
    accepted : bool
        Whether any channel was assimilated.
    used : array of bool (m,)
        Channels assimilated.
    reason : str
        ``"ok"``, ``"partial"``, ``"nonfinite"``, ``"gated"`` or ``"gate-reopened"``.
    """

    accepted: bool
    used: np.ndarray
    reason: str


@runtime_checkable
class Estimator(Protocol):
    """The protocol every filter implements."""

    model: StateSpaceModel
    counters: FilterCounters

    def predict(self, u: Any, dt: float) -> None:
        """Forecast the posterior over ``dt`` with the input ``u`` held."""

    def update(self, z: np.ndarray, u: Any = None) -> UpdateOutcome:
        """Assimilate ``z``, taken with input ``u`` (default: the last predict's)."""

    def estimate(self) -> StateEstimate:
        """Summarise the current posterior."""


class ScreenedFilter:
    """Base class: input checks and measurement screening shared by all filters.

    Subclasses implement ``_predictive_mixture(u) -> (w[K], h[K, m], S[K, m])``
    (the posterior predictive of each channel as a mixture: component weights,
    means and variances *including* R), ``_assimilate(z, used, u)``,
    ``predict`` and ``estimate``.

    Parameters
    ----------
    model : StateSpaceModel
    gate_sigma : float or None
        Innovation gate in predictive standard deviations; ``None`` (the
        default) disables gating (non-finite channels are still left out).
    max_consecutive_rejections : int
        Fully rejected updates in a row before the gate re-opens once.
    """

    def __init__(
        self,
        model: StateSpaceModel,
        *,
        gate_sigma: float | None = None,
        max_consecutive_rejections: int = DEFAULT_MAX_CONSECUTIVE_REJECTIONS,
    ) -> None:
        if not isinstance(model, StateSpaceModel):
            raise ParameterError(
                "model", f"model must be a StateSpaceModel (got {type(model).__name__})"
            )
        self.model = model
        self.gate_sigma = (
            None
            if gate_sigma is None
            else check_positive(
                "gate_sigma", gate_sigma, what="innovation gate in predictive standard deviations"
            )
        )
        self._gate_level = (
            None if gate_sigma is None else float(erfc(self.gate_sigma / np.sqrt(2.0)))
        )
        self.max_consecutive_rejections = check_int(
            "max_consecutive_rejections",
            max_consecutive_rejections,
            minimum=1,
            what="fully rejected updates before the gate re-opens",
        )
        self.counters = FilterCounters(channel_gated=[0] * model.n_measurements)
        self._u_last: Any = None
        self._rejected_in_a_row = 0

    # -- to be provided by subclasses -------------------------------------
    def _predictive_mixture(
        self, u: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def predictive_pvalue(self, z: np.ndarray, u: Any = None) -> np.ndarray:
        """Posterior predictive p-value of each channel of ``z`` (see the module docstring)."""
        w, h, S = self._predictive_mixture(self._u_last if u is None else u)
        with np.errstate(invalid="ignore"):
            t = erfc(np.abs(np.asarray(z, float) - h) / np.sqrt(2.0 * S))
        t = np.where(np.isfinite(t), t, 0.0)
        return w @ t

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:  # pragma: no cover
        raise NotImplementedError

    # -- shared ------------------------------------------------------------
    def _check_dt(self, dt: float) -> float:
        return check_positive("dt", dt, what="time step in s")

    def update(self, z: np.ndarray, u: Any = None) -> UpdateOutcome:
        """Screen ``z`` (length, finiteness, innovation gate) and assimilate it."""
        m = self.model.n_measurements
        z = np.asarray(z, dtype=float)
        if z.shape != (m,):
            raise ParameterError(
                "z",
                f"z must be a measurement vector of length {m} (got shape {z.shape}); "
                f"the model has {m} channels",
            )
        u = self._u_last if u is None else u
        self.counters.n_update += 1
        finite = np.isfinite(z)
        if finite.all():  # the usual case: one reduction instead of three
            used, reason = finite, "ok"
        else:
            self.counters.n_channels_nonfinite += int(m - finite.sum())
            if not finite.any():
                self.counters.n_skipped_nonfinite += 1
                return UpdateOutcome(False, finite, "nonfinite")
            used, reason = finite.copy(), "partial"
        if self.gate_sigma is not None:
            pval = self.predictive_pvalue(np.where(finite, z, 0.0), u)
            bad = finite & (pval < self._gate_level)
            if bad.any():
                if bad.sum() == finite.sum():
                    if self._rejected_in_a_row + 1 >= self.max_consecutive_rejections:
                        self.counters.n_gate_reopened += 1
                        self._rejected_in_a_row = 0
                        logger.info(
                            "innovation gate re-opened after %d rejected updates",
                            self.max_consecutive_rejections,
                        )
                        self._assimilate(z, finite, u)
                        return UpdateOutcome(True, finite, "gate-reopened")
                    self._rejected_in_a_row += 1
                    self.counters.n_rejected_gate += 1
                    self._count_gated(bad)
                    return UpdateOutcome(False, np.zeros(m, bool), "gated")
                self._count_gated(bad)
                used = finite & ~bad
                reason = "partial"
        self._rejected_in_a_row = 0
        self._assimilate(z, used, u)
        return UpdateOutcome(True, used, reason)

    def _count_gated(self, bad: np.ndarray) -> None:
        self.counters.n_channels_gated += int(bad.sum())
        for k in np.flatnonzero(bad):
            self.counters.channel_gated[k] += 1


def gaussian_loglik(residual: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Log of the Gaussian likelihood Eq. 5.21 for residual rows (..., m).

    Uses ``(2 pi)^m`` with ``m`` the number of *measurements* (the text's
    ``(2 pi)^n``, ``n`` the state dimension, is an erratum; it only shifts a
    constant here but matters when channels are dropped).
    """
    m = R.shape[0]
    if not np.count_nonzero(R - np.diag(np.diag(R))):  # diagonal R (the usual case): no solve
        r = np.diag(R)
        return -0.5 * (
            (residual * residual) @ (1.0 / r) + np.sum(np.log(r)) + m * np.log(2 * np.pi)
        )
    L = np.linalg.cholesky(R)
    w = np.linalg.solve(L, np.moveaxis(residual, -1, 0).reshape(m, -1)).reshape(
        (m,) + residual.shape[:-1]
    )
    maha = np.sum(w * w, axis=0)
    logdet = 2.0 * np.sum(np.log(np.diag(L)))
    return -0.5 * (maha + logdet + m * np.log(2 * np.pi))
