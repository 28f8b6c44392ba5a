"""Priors over the state: a uniform box, a Gaussian, or any log-density on a box.

Every prior answers the four questions the estimators ask, so
:func:`~workbench.estimation.factory.make_estimator` can start any filter
from any prior:

* ``log_density(x[N, n])`` -- the (unnormalised) log prior at state rows, for
  the grid filter's nodes (``-inf`` outside the support);
* ``sample(N, rng)`` -- ``N`` draws with their log-weights (equal for the
  box and the Gaussian; importance weights for a log-density on a box), for
  the particle filters;
* ``moments()`` -- mean and covariance, for the unscented filter;
* ``bounds()`` -- a finite box, or ``None`` (a Gaussian has none: a grid then
  needs ``grid_bounds``).

A prior is declared without a model; :meth:`resolve` checks it against one
(dimension, periodic components) and returns a copy that knows the model's
periods. Periodic components of a :class:`BoxPrior` may be given as
``None``: they cover the whole period ``[-P/2, P/2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.stats import qmc

from workbench.params import ParameterError, check_int

from .statespace import (
    StateSpaceModel,
    check_covariance,
    weighted_cov,
    weighted_mean,
    wrap_periodic,
)

__all__ = ["BoxPrior", "GaussianPrior", "LogDensityPrior", "Prior", "as_prior"]

#: Quasi-random points used for the moments of a :class:`LogDensityPrior` (2^14).
DEFAULT_MOMENT_POINTS = 2**14


def _vector(name: str, value: Any, n: int | None, *, allow_none: bool) -> np.ndarray:
    """A float vector, ``None`` entries as NaN when allowed."""
    if value is None:
        raise ParameterError(name, f"{name} must be a sequence of numbers (got None)")
    items = np.atleast_1d(np.asarray(value, dtype=object)).reshape(-1)
    out = np.empty(len(items))
    for i, v in enumerate(items):
        if v is None and allow_none:
            out[i] = np.nan
            continue
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            raise ParameterError(name, f"{name}[{i}] must be a number (got {v!r})", value) from None
    if n is not None and out.size != n:
        raise ParameterError(
            name, f"{name} must have {n} entries, one per state (got {out.size})", value
        )
    return out


class Prior:
    """Base class of the priors (see the module docstring for the protocol)."""

    #: Number of state components.
    n_states: int
    periods: tuple[float | None, ...] | None = None

    def resolve(self, model: StateSpaceModel) -> "Prior":  # pragma: no cover - abstract
        raise NotImplementedError

    def log_density(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def sample(
        self, n: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def moments(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def _check_model(self, model: StateSpaceModel) -> None:
        if not isinstance(model, StateSpaceModel):
            raise ParameterError(
                "model", f"model must be a StateSpaceModel (got {type(model).__name__})"
            )
        if self.n_states != model.n_states:
            raise ParameterError(
                "prior",
                f"prior has {self.n_states} components but the model has {model.n_states} "
                f"states {model.state_names}; give one prior entry per state",
            )

    def _require_resolved(self) -> tuple[float | None, ...]:
        if self.periods is None:
            raise ParameterError(
                "prior",
                f"{type(self).__name__} is not resolved against a model; "
                "call prior.resolve(model) first (make_estimator does)",
            )
        return self.periods


@dataclass(frozen=True, eq=False)
class BoxPrior(Prior):
    """The uniform prior over the box ``lower <= x <= upper`` (§5.2.2).

    Parameters
    ----------
    lower, upper : sequence of float (or None on periodic components)
        Box corners, one entry per state. On a periodic component ``None``
        (or both ends ``None``) means the whole period ``[-P/2, P/2)``, taken
        from the model; numbers give an arc from ``lower`` to ``upper``.

    Examples
    --------
    >>> BoxPrior([None, -0.25, 0.02], [None, 0.15, 0.10]).n_states
    3
    """

    lower: Any
    upper: Any
    periods: tuple[float | None, ...] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        lo = _vector("lower", self.lower, None, allow_none=True)
        hi = _vector("upper", self.upper, lo.size, allow_none=True)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "n_states", lo.size)
        for i in range(lo.size):
            a, b = lo[i], hi[i]
            if np.isnan(a) != np.isnan(b):
                raise ParameterError(
                    "lower",
                    f"component {i}: give both ends or neither "
                    f"(got lower={float(a)!r}, upper={float(b)!r})",
                )
            if np.isnan(a):
                if self.periods is not None and self.periods[i] is None:
                    raise ParameterError(
                        "lower",
                        f"component {i} is not periodic: its bounds must be "
                        "finite numbers (None is allowed on periodic components only)",
                    )
                continue
            if not (np.isfinite(a) and np.isfinite(b)):
                raise ParameterError(
                    "lower",
                    f"box bounds must be finite (got lower[{i}]={float(a)!r}, "
                    f"upper[{i}]={float(b)!r})",
                    self.lower,
                )
            # the order is checked once the model says which components are periodic (arcs may wrap)
            if self.periods is not None and self.periods[i] is None and not a < b:
                raise ParameterError(
                    "lower",
                    f"lower[{i}] must be < upper[{i}] (got {float(a)!r} >= {float(b)!r})",
                    self.lower,
                )

    def resolve(self, model: StateSpaceModel) -> "BoxPrior":
        self._check_model(model)
        return BoxPrior(self.lower, self.upper, periods=model.periods)

    def _arcs(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and length of each component's interval (periodic: the arc, wrapped)."""
        periods = self._require_resolved()
        start, width = np.empty(self.n_states), np.empty(self.n_states)
        for i, p in enumerate(periods):
            a, b = self.lower[i], self.upper[i]
            if p is None:
                start[i], width[i] = a, b - a
            elif np.isnan(a):
                start[i], width[i] = -0.5 * p, p
            else:
                w = (b - a) % p
                start[i], width[i] = a, (p if w == 0.0 else w)
        return start, width

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box; a periodic component always spans its period ``[-P/2, P/2)``."""
        periods = self._require_resolved()
        lo, hi = self.lower.copy(), self.upper.copy()
        for i, p in enumerate(periods):
            if p is not None:
                lo[i], hi[i] = -0.5 * p, 0.5 * p
        return lo, hi

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Rows of ``x`` (..., n) inside the box (arcs on periodic components)."""
        start, width = self._arcs()
        x = np.asarray(x, float)
        periods = self.periods
        inside = np.ones(x.shape[:-1], bool)
        for i, p in enumerate(periods):
            d = x[..., i] - start[i]
            if p is not None:
                d = d % p
            inside &= (d >= 0) & (d <= width[i])
        return inside

    def log_density(self, x: np.ndarray) -> np.ndarray:
        _, width = self._arcs()
        lv = -float(np.sum(np.log(width)))
        return np.where(self.contains(x), lv, -np.inf)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        start, width = self._arcs()
        x = wrap_periodic(start + width * rng.random((n, self.n_states)), self.periods)
        return x, np.full(n, -np.log(n))

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the uniform box (``width^2 / 12`` per component; circular
        mean of an arc; a full circle has mean 0 and variance ``P^2 / 12``)."""
        start, width = self._arcs()
        mean = wrap_periodic(start + 0.5 * width, self.periods)
        return mean, np.diag(width**2 / 12.0)


@dataclass(frozen=True, eq=False)
class GaussianPrior(Prior):
    """The Gaussian prior ``N(mean, cov)`` (wrapped on periodic components).

    Parameters
    ----------
    mean : sequence of float (n,)
    cov : array (n, n)
        Symmetric positive definite; a vector or scalar is read as a diagonal.

    A grid has no natural box for it: give ``grid_bounds=(lower, upper)`` to
    :func:`~workbench.estimation.factory.make_estimator`.
    """

    mean: Any
    cov: Any
    periods: tuple[float | None, ...] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        m = _vector("mean", self.mean, None, allow_none=False)
        if not np.all(np.isfinite(m)):
            raise ParameterError("mean", f"mean must be finite (got {m.tolist()})", self.mean)
        object.__setattr__(self, "mean", m)
        object.__setattr__(self, "n_states", m.size)
        object.__setattr__(
            self,
            "cov",
            check_covariance(
                "cov", self.cov, m.size, semidefinite=False, what="the prior covariance"
            ),
        )
        object.__setattr__(self, "_chol", np.linalg.cholesky(self.cov))

    def resolve(self, model: StateSpaceModel) -> "GaussianPrior":
        self._check_model(model)
        return GaussianPrior(self.mean, self.cov, periods=model.periods)

    def log_density(self, x: np.ndarray) -> np.ndarray:
        periods = self._require_resolved()
        d = wrap_periodic(np.asarray(x, float) - self.mean, periods)
        w = np.linalg.solve(self._chol, d.reshape(-1, self.n_states).T)
        return (-0.5 * np.sum(w * w, axis=0)).reshape(d.shape[:-1])

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        periods = self._require_resolved()
        x = self.mean + rng.standard_normal((n, self.n_states)) @ self._chol.T
        return wrap_periodic(x, periods), np.full(n, -np.log(n))

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        self._require_resolved()
        return self.mean.copy(), self.cov.copy()


@dataclass(frozen=True, eq=False)
class LogDensityPrior(Prior):
    """A prior given by its (unnormalised) log-density on a box.

    Parameters
    ----------
    log_density : callable ``x[N, n] -> log p[N]``
        Vectorised over rows; ``-inf`` where the density vanishes.
    lower, upper : sequence of float
        A box holding (practically) all of the prior mass; on a periodic
        component ``None`` means the whole period. The grid filter uses it
        as its default box, the particle filters draw uniformly in it with
        importance weights ``p(x)``, the UKF takes the moments computed on
        ``n_moment_points`` scrambled Sobol points in it.
    n_moment_points : int
        Quasi-random points for :meth:`moments` (default 2^14).
    """

    log_density_fn: Callable[[np.ndarray], np.ndarray]
    lower: Any
    upper: Any
    n_moment_points: int = DEFAULT_MOMENT_POINTS
    periods: tuple[float | None, ...] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not callable(self.log_density_fn):
            raise ParameterError(
                "log_density", f"log_density must be callable (got {self.log_density_fn!r})"
            )
        box = BoxPrior(self.lower, self.upper, periods=self.periods)
        object.__setattr__(self, "_box", box)
        object.__setattr__(self, "n_states", box.n_states)
        check_int(
            "n_moment_points",
            self.n_moment_points,
            minimum=16,
            what="quasi-random points for the prior moments",
        )

    def resolve(self, model: StateSpaceModel) -> "LogDensityPrior":
        self._check_model(model)
        return LogDensityPrior(
            self.log_density_fn, self.lower, self.upper, self.n_moment_points, periods=model.periods
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._box.bounds()

    def log_density(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        lp = np.asarray(self.log_density_fn(x.reshape(-1, self.n_states)), float).reshape(
            x.shape[:-1]
        )
        if np.any(np.isnan(lp)):
            raise ParameterError(
                "log_density", "log_density returned NaN (use -inf where the prior vanishes)"
            )
        return np.where(self._box.contains(x), lp, -np.inf)

    def _weighted(self, x: np.ndarray) -> np.ndarray:
        lw = self.log_density(x)
        if not np.any(np.isfinite(lw)):
            raise ParameterError(
                "log_density",
                "log_density is -inf at every point drawn in the box "
                f"[{self.lower}, {self.upper}]: the box misses the prior",
            )
        return lw

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        x, _ = self._box.sample(n, rng)
        lw = self._weighted(x)
        return x, lw - np.logaddexp.reduce(lw)

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        start, width = self._box._arcs()
        u = qmc.Sobol(self.n_states, scramble=True, seed=12345).random(self.n_moment_points)
        x = wrap_periodic(start + width * u, self.periods)
        lw = self._weighted(x)
        w = np.exp(lw - lw.max())
        w /= w.sum()
        mean = weighted_mean(x, w, self.periods)
        return mean, weighted_cov(x, w, mean, self.periods)


def as_prior(prior: Any) -> Prior:
    """``prior`` as a :class:`Prior` (a legacy :class:`~workbench.estimation.factory.PriorBox` is
    converted to the equivalent :class:`BoxPrior`)."""
    if isinstance(prior, Prior):
        return prior
    to_box = getattr(prior, "to_box_prior", None)
    if callable(to_box):
        return to_box()
    raise ParameterError(
        "prior",
        f"prior must be a BoxPrior, GaussianPrior or LogDensityPrior (got {type(prior).__name__})",
    )
