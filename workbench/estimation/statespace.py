"""The discrete-time state-space model shared by every estimator.

A model states what a filter needs and nothing else: the state names and
which components are angles (periodic), the transition ``x' = f(x, u, dt)``
(vectorised over rows), the measurement ``z = h(x, u) + eta`` with
``eta ~ N(0, R)``, and the process noise as a diagonal diffusion rate
(``Q = diag(q) dt``, the Fokker--Planck diffusion of §2.3.4). A model whose
transition is a uniform translation ``x' = x + s(u, dt)`` (the vortex street:
phase advance Eq. 5.26 plus the foil's known cross-stream motion) also
provides ``translation`` so the grid filter can shift exactly.

Circular statistics for the periodic components live here too, so every
filter wraps, subtracts and averages angles the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ._validation import ParameterError, check_spd

Transition = Callable[[np.ndarray, Any, float], np.ndarray]
Measurement = Callable[[np.ndarray, Any], np.ndarray]
Translation = Callable[[Any, float], np.ndarray]


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """A nonlinear Gaussian state-space model, vectorised over state rows.

    Parameters
    ----------
    state_names : tuple of str
        One name per state component, e.g. ``("phi", "y_v", "gamma")``.
    periods : tuple of (float or None)
        The period of each component (``2*pi`` for the phase ``phi`` of
        Eq. 5.23), ``None`` for a non-periodic component.
    transition : callable ``(x[N, n], u, dt) -> x'[N, n]``
        The deterministic part of the dynamics over one step ``dt`` with
        the input ``u`` held constant (§5.2.3).
    measurement : callable ``(x[N, n], u) -> z[N, m]``
        The measurement function ``H(X)`` of Eq. 5.19, for the input in
        effect when the measurement is taken.
    R : array (m, m)
        Measurement-noise covariance (Eq. 5.21), SPD.
    diffusion : array (n,)
        Process-noise variance rate of each component (units^2 / s); the
        covariance added over a step ``dt`` is ``diag(diffusion) * dt``.
    translation : callable ``(u, dt) -> s[n]``, optional
        Given only when ``transition(x, u, dt) == x + s(u, dt)`` for all
        ``x``; lets the grid filter shift the density exactly.
    measurement_grid : callable ``(nodes, u) -> z[m1, ..., mn, m]``, optional
        A faster evaluation of ``measurement`` on the tensor grid of the 1-D
        node arrays ``nodes`` (e.g. the flow model's grid evaluation).
    measurement_key : callable ``u -> hashable``, optional
        The part of ``u`` the measurement depends on (default ``repr(u)``);
        the grid filter re-evaluates ``H`` on the grid only when it changes.
    measurement_table : callable ``(nodes, max_bytes) -> (u -> z[m1, ..., mn, m])``, optional
        Builds, once, a tabulated ``H`` on the fixed tensor grid ``nodes``
        (e.g. :class:`~workbench.estimation.alpha_table.AlphaTable` over the
        angle of attack); the fixed-grid filter then calls it instead of
        ``measurement_grid`` every step.
    """

    state_names: tuple[str, ...]
    periods: tuple[float | None, ...]
    transition: Transition
    measurement: Measurement
    R: np.ndarray
    diffusion: np.ndarray
    translation: Translation | None = None
    measurement_grid: Callable[[Sequence[np.ndarray], Any], np.ndarray] | None = None
    measurement_key: Callable[[Any], Any] = repr
    measurement_table: Callable[[Sequence[np.ndarray], float], Callable[[Any], np.ndarray]] | None = None
    n_measurements: int = field(init=False)

    def __post_init__(self) -> None:
        n = len(self.state_names)
        if n < 1:
            raise ParameterError("state_names", "state_names must name at least one state (got ())")
        if len(self.periods) != n:
            raise ParameterError("periods", 
                f"periods must have one entry per state ({n}: {self.state_names}) "
                f"(got {len(self.periods)}: {self.periods})")
        for name, p in zip(self.state_names, self.periods):
            if p is not None and not (np.isfinite(p) and p > 0):
                raise ParameterError("periods", f"period of {name} must be > 0 or None (got {p!r})")
        R = check_spd("R", self.R, what="measurement-noise covariance, Eq. 5.21")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "n_measurements", R.shape[0])
        q = np.asarray(self.diffusion, dtype=float).reshape(-1)
        if q.shape != (n,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ParameterError("diffusion", 
                f"diffusion must be {n} finite rates >= 0, one per state {self.state_names} "
                f"(got {np.asarray(self.diffusion).tolist()}); it is the process-noise variance per second")
        object.__setattr__(self, "diffusion", q)

    @property
    def n_states(self) -> int:
        """Number of state components ``n``."""
        return len(self.state_names)

    @property
    def periodic(self) -> np.ndarray:
        """Boolean mask of the periodic components."""
        return np.array([p is not None for p in self.periods])

    def process_noise(self, dt: float) -> np.ndarray:
        """Process-noise covariance ``Q = diag(diffusion) dt`` over one step."""
        return np.diag(self.diffusion * dt)

    def wrap(self, x: np.ndarray) -> np.ndarray:
        """Wrap the periodic components of ``x`` (..., n) into ``[-P/2, P/2)``."""
        return wrap_periodic(x, self.periods)

    def residual(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` with periodic components wrapped into ``[-P/2, P/2)``."""
        return wrap_periodic(np.asarray(a, float) - np.asarray(b, float), self.periods)

    def mean(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted mean of rows ``x`` (N, n); circular on periodic components."""
        return weighted_mean(x, weights, self.periods)


def wrap_periodic(x: np.ndarray, periods: Sequence[float | None]) -> np.ndarray:
    """Wrap each periodic column of ``x`` into ``[-P/2, P/2)``; others unchanged."""
    x = np.array(x, dtype=float, copy=True)
    for i, p in enumerate(periods):
        if p is not None:
            x[..., i] = (x[..., i] + 0.5 * p) % p - 0.5 * p
    return x


def weighted_mean(x: np.ndarray, weights: np.ndarray,
                  periods: Sequence[float | None]) -> np.ndarray:
    """Weighted mean of rows of ``x``; the circular mean on periodic columns.

    The circular mean is ``atan2(sum w sin, sum w cos)`` scaled to the
    period. Weights may be negative (unscented-transform weights) as long
    as they sum to one.
    """
    x = np.asarray(x, dtype=float)
    w = np.asarray(weights, dtype=float)
    out = w @ x
    for i, p in enumerate(periods):
        if p is not None:
            ang = x[:, i] * (2 * np.pi / p)
            out[i] = np.arctan2(w @ np.sin(ang), w @ np.cos(ang)) * (p / (2 * np.pi))
    return out


def weighted_cov(x: np.ndarray, weights: np.ndarray, mean: np.ndarray,
                 periods: Sequence[float | None]) -> np.ndarray:
    """Weighted covariance of rows ``x`` about ``mean`` (angle-wrapped deviations)."""
    d = wrap_periodic(np.asarray(x, float) - mean, periods)
    return (d * np.asarray(weights, float)[:, None]).T @ d
