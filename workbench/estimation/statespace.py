"""The state-space model shared by every estimator.

A model states what a filter needs and nothing else: the state names and
which components are angles (periodic), the transition ``x' = f(x, u, dt)``
(vectorised over rows), the measurement ``z = h(x, u) + eta`` with
``eta ~ N(0, R)``, and the process noise ``w ~ N(0, Q(dt))`` added after the
step, given either as a diagonal diffusion rate (``Q = diag(q) dt``, the
Fokker--Planck diffusion of §2.3.4) or as a full covariance: a matrix per
step or a callable ``dt -> Q``. Optional structure lets the grid filter move
its density without interpolation error: ``translation`` (the step is a
uniform shift ``x + s(u, dt)``, as for the vortex street), ``affine_transition``
(the step is ``F x + b``) or ``inverse_transition`` (the pre-image of a point).

Discrete-time models
--------------------
A model given as ``x_{k+1} = f_k(x_k) + w_k`` is written with ``dt = 1``:
the transition ignores ``dt`` (or checks it), the input ``u`` carries the
step index ``k`` (``predict(u=k, dt=1.0)``), ``process_noise`` is the
per-step covariance matrix, and, when ``h`` does not depend on ``u``,
``measurement_key=lambda u: None`` tells the grid filter that its
predicted-measurement cache stays valid when ``k`` changes::

    model = StateSpaceModel(("x",), (None,),
                            transition=lambda x, k, dt: 0.5 * x + 25 * x / (1 + x**2)
                                                        + 8 * np.cos(1.2 * k),
                            measurement=lambda x, k: x**2 / 20, R=1.0,
                            process_noise=10.0, measurement_key=lambda k: None)

Circular statistics for the periodic components live here too, so every
filter wraps, subtracts and averages angles the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Hashable, Sequence

import numpy as np

from workbench.params import ParameterError, check_spd

Transition = Callable[[np.ndarray, Any, float], np.ndarray]
Measurement = Callable[[np.ndarray, Any], np.ndarray]
Translation = Callable[[Any, float], np.ndarray]
AffineTransition = Callable[[Any, float], tuple[np.ndarray, np.ndarray]]


def check_covariance(
    name: str, matrix: Any, size: int, what: str = "", *, semidefinite: bool = True
) -> np.ndarray:
    """Return ``matrix`` as a symmetric positive (semi-)definite ``size x size`` array, or raise.

    A scalar or 1-D array is read as a diagonal. With ``semidefinite=True`` (process
    noise: a state without noise is legitimate) eigenvalues down to
    ``-1e-12 * max|matrix|`` are accepted; a clearly negative one is refused.
    """
    try:
        a = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            name,
            f"{name} must be a {size}x{size} matrix of numbers (got {matrix!r})"
            + (f"; {name} is {what}" if what else ""),
            matrix,
        ) from None
    if a.ndim == 0:
        a = np.full(size, float(a)) if size == 1 else a
    if a.ndim == 0:
        raise ParameterError(
            name,
            f"{name} must be a {size}x{size} matrix (got the scalar {float(a)!r})"
            + (f"; {name} is {what}" if what else ""),
            matrix,
        )
    if a.ndim == 1:
        a = np.diag(a)
    if a.shape != (size, size):
        raise ParameterError(
            name,
            f"{name} must be {size}x{size}, one row and column per state "
            f"(got shape {a.shape})" + (f"; {name} is {what}" if what else ""),
            matrix,
        )
    if not np.all(np.isfinite(a)):
        raise ParameterError(
            name,
            f"{name} must be finite (got {a.tolist()})" + (f"; {name} is {what}" if what else ""),
            matrix,
        )
    scale = max(float(np.abs(a).max()), 1e-300)
    if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * scale):
        raise ParameterError(
            name,
            f"{name} must be symmetric (got {a.tolist()})"
            + (f"; {name} is {what}" if what else ""),
            matrix,
        )
    a = 0.5 * (a + a.T)
    lam = float(np.linalg.eigvalsh(a).min())
    floor = -1e-12 * scale if semidefinite else 0.0
    if lam < floor or (not semidefinite and lam <= 0):
        kind = "positive semi-definite" if semidefinite else "positive definite"
        raise ParameterError(
            name,
            f"{name} must be {kind} (smallest eigenvalue {lam:.3g}; got "
            f"{a.tolist()})" + (f"; {name} is {what}" if what else ""),
            matrix,
        )
    return a


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """A nonlinear Gaussian state-space model, vectorised over state rows.

    Parameters
    ----------
    state_names : tuple of str
        One name per state component, e.g. ``("phi", "y_v", "gamma")``.
    periods : tuple of (float or None)
        The period of each component (``2*pi`` for the phase ``phi`` of
        Eq. 5.23), ``None`` for a non-periodic component. Periodic
        components live in ``[-P/2, P/2)``.
    transition : callable ``(x[N, n], u, dt) -> x'[N, n]``
        The deterministic part of the dynamics over one step ``dt`` with
        the input ``u`` held constant (§5.2.3).
    measurement : callable ``(x[N, n], u) -> z[N, m]``
        The measurement function ``H(X)`` of Eq. 5.19, for the input in
        effect when the measurement is taken.
    R : array (m, m), (m,) or scalar
        Measurement-noise covariance (Eq. 5.21), SPD; a vector or scalar is
        read as a diagonal.
    diffusion : array (n,), optional
        Process-noise variance rate of each component (units^2 / s); the
        covariance added over a step is ``Q = diag(diffusion) * dt``.
    process_noise : array (n, n) or callable ``dt -> (n, n)``, optional
        The process-noise covariance added over one step: a symmetric
        positive semi-definite matrix (the same for every step; a vector or
        scalar is read as a diagonal), or a callable returning it for the
        step ``dt`` (e.g. the white-noise-acceleration
        ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``). Exactly one of
        ``diffusion`` and ``process_noise`` is given.
    translation : callable ``(u, dt) -> s[n]``, optional
        Given only when ``transition(x, u, dt) == x + s(u, dt)`` for all
        ``x``; lets the grid filter shift the density exactly.
    affine_transition : callable ``(u, dt) -> (F[n, n], b[n])``, optional
        Given only when ``transition(x, u, dt) == x @ F.T + b`` for all
        ``x`` (``F`` invertible); the grid filter then finds pre-images
        exactly (semi-Lagrangian forecast) instead of depositing mass.
    inverse_transition : callable ``(x[N, n], u, dt) -> x_prev[N, n]``, optional
        The pre-image of each row under ``transition`` (for an invertible
        nonlinear step, e.g. an ODE integrated backwards); used like
        ``affine_transition``.
    measurement_grid : callable ``(nodes, u) -> z[m1, ..., mn, m]``, optional
        A faster evaluation of ``measurement`` on the tensor grid of the 1-D
        node arrays ``nodes`` (e.g. the flow model's grid evaluation).
    measurement_key : callable ``u -> hashable``, optional
        The part of ``u`` the measurement depends on; the grid filter
        re-evaluates ``H`` on its nodes only when the key changes. Default:
        the whole input, compared by value (arrays element by element);
        ``lambda u: None`` declares that ``h`` does not depend on ``u``.
    measurement_table : callable ``(nodes, max_bytes) -> (u -> z[m1, ..., mn, m])``, optional
        Builds, once, a tabulated ``H`` on the fixed tensor grid ``nodes``
        (e.g. :class:`~workbench.estimation.alpha_table.AlphaTable` over the
        angle of attack); the fixed-grid filter then calls it instead of
        ``measurement_grid`` every step.
    casadi_measurement : (casadi.Function, callable ``u -> p[k]``), optional
        The measurement as a CasADi Function ``(x[n], p[k]) -> z[m]`` and the map
        from the input ``u`` to its numeric parameter vector ``p`` (for
        optimisation-based estimators such as moving-horizon estimation); the
        same function as ``measurement``.

    Examples
    --------
    The white-noise-acceleration tracker (position, velocity; position measured):

    >>> import numpy as np
    >>> q = 0.5
    >>> model = StateSpaceModel(
    ...     ("p", "v"), (None, None),
    ...     transition=lambda x, u, dt: x @ np.array([[1.0, dt], [0.0, 1.0]]).T,
    ...     measurement=lambda x, u: x[:, :1], R=0.04,
    ...     process_noise=lambda dt: q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))
    >>> model.process_cov(0.1).round(6).tolist()
    [[0.000167, 0.0025], [0.0025, 0.05]]
    """

    state_names: tuple[str, ...]
    periods: tuple[float | None, ...]
    transition: Transition
    measurement: Measurement
    R: np.ndarray
    diffusion: np.ndarray | None = None
    process_noise: np.ndarray | Callable[[float], np.ndarray] | None = None
    translation: Translation | None = None
    affine_transition: AffineTransition | None = None
    inverse_transition: Transition | None = None
    measurement_grid: Callable[[Sequence[np.ndarray], Any], np.ndarray] | None = None
    measurement_key: Callable[[Any], Hashable] | None = None
    measurement_table: (
        Callable[[Sequence[np.ndarray], float], Callable[[Any], np.ndarray]] | None
    ) = None
    casadi_measurement: tuple[Any, Callable[[Any], Any]] | None = None
    n_measurements: int = field(init=False)

    def __post_init__(self) -> None:
        names = (
            tuple(self.state_names)
            if not isinstance(self.state_names, str)
            else (self.state_names,)
        )
        object.__setattr__(self, "state_names", names)
        n = len(names)
        if n < 1:
            raise ParameterError("state_names", "state_names must name at least one state (got ())")
        periods = tuple(self.periods) if isinstance(self.periods, (tuple, list)) else None
        if periods is None or len(periods) != n:
            raise ParameterError(
                "periods",
                f"periods must have one entry per state ({n}: {names}) (got {self.periods!r})",
            )
        for name, p in zip(names, periods):
            if p is not None and not (
                isinstance(p, (int, float, np.number)) and np.isfinite(p) and p > 0
            ):
                raise ParameterError("periods", f"period of {name} must be > 0 or None (got {p!r})")
        object.__setattr__(self, "periods", tuple(None if p is None else float(p) for p in periods))
        for fname in ("transition", "measurement"):
            if not callable(getattr(self, fname)):
                raise ParameterError(
                    fname, f"{fname} must be callable (got {getattr(self, fname)!r})"
                )
        for fname in (
            "translation",
            "affine_transition",
            "inverse_transition",
            "measurement_grid",
            "measurement_key",
            "measurement_table",
        ):
            v = getattr(self, fname)
            if v is not None and not callable(v):
                raise ParameterError(fname, f"{fname} must be callable or None (got {v!r})")
        if self.casadi_measurement is not None:
            cm = self.casadi_measurement
            if not (isinstance(cm, tuple) and len(cm) == 2 and callable(cm[0]) and callable(cm[1])):
                raise ParameterError(
                    "casadi_measurement",
                    "casadi_measurement must be a pair "
                    f"(casadi.Function (x, p) -> z, callable u -> p) (got {cm!r})",
                )
        R = check_spd("R", self.R, diagonal=True, what="measurement-noise covariance, Eq. 5.21")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "n_measurements", R.shape[0])
        if (self.diffusion is None) == (self.process_noise is None):
            raise ParameterError(
                "process_noise",
                "give exactly one of diffusion (n variance rates, Q = diag(diffusion) dt) "
                f"and process_noise (an (n, n) covariance per step, or a callable dt -> (n, n)); got "
                f"diffusion={self.diffusion!r}, process_noise={self.process_noise!r}",
            )
        if self.diffusion is not None:
            q = np.asarray(self.diffusion, dtype=float).reshape(-1)
            if q.shape != (n,) or not np.all(np.isfinite(q)) or np.any(q < 0):
                raise ParameterError(
                    "diffusion",
                    f"diffusion must be {n} finite rates >= 0, one per state {names} "
                    f"(got {np.asarray(self.diffusion).tolist()}); it is the process-noise variance per second",
                )
            object.__setattr__(self, "diffusion", q)
        elif not callable(self.process_noise):
            Q = check_covariance(
                "process_noise",
                self.process_noise,
                n,
                what="the process-noise covariance added over one step",
            )
            object.__setattr__(self, "process_noise", Q)
        object.__setattr__(self, "_q_cache", [None, None])

    @property
    def n_states(self) -> int:
        """Number of state components ``n``."""
        return len(self.state_names)

    @property
    def periodic(self) -> np.ndarray:
        """Boolean mask of the periodic components."""
        return np.array([p is not None for p in self.periods])

    @property
    def noise_is_diagonal(self) -> bool:
        """True when ``Q`` is diagonal for every step (given as ``diffusion`` or a diagonal matrix)."""
        if self.diffusion is not None:
            return True
        if callable(self.process_noise):
            return False
        Q = self.process_noise
        return not np.count_nonzero(Q - np.diag(np.diag(Q)))

    def process_cov(self, dt: float) -> np.ndarray:
        """Process-noise covariance ``Q`` added over one step of length ``dt`` (n, n).

        ``diag(diffusion) dt``, the constant ``process_noise`` matrix, or
        ``process_noise(dt)``, checked (symmetric, positive semi-definite,
        finite, n x n) and cached for the last ``dt``.
        """
        if self.diffusion is not None:
            return np.diag(self.diffusion * dt)
        if not callable(self.process_noise):
            return self.process_noise
        cache = self._q_cache
        if cache[0] == dt:
            return cache[1]
        Q = check_covariance(
            "process_noise",
            self.process_noise(dt),
            self.n_states,
            what=f"the process-noise covariance returned for dt = {dt!r}",
        )
        cache[0], cache[1] = dt, Q
        return Q

    def input_key(self, u: Any) -> Hashable:
        """Cache key of the measurement's dependence on ``u`` (see ``measurement_key``)."""
        if self.measurement_key is not None:
            return self.measurement_key(u)
        return value_key(u)

    def wrap(self, x: np.ndarray) -> np.ndarray:
        """Wrap the periodic components of ``x`` (..., n) into ``[-P/2, P/2)``."""
        return wrap_periodic(x, self.periods)

    def residual(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` with periodic components wrapped into ``[-P/2, P/2)``."""
        return wrap_periodic(np.asarray(a, float) - np.asarray(b, float), self.periods)

    def mean(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted mean of rows ``x`` (N, n); circular on periodic components."""
        return weighted_mean(x, weights, self.periods)


class _Uncacheable:
    """A key equal to nothing (not even itself): an input that cannot be compared by value."""

    def __eq__(self, other):  # pragma: no cover - trivial
        return False

    def __hash__(self):
        return id(self)


def value_key(u: Any) -> Hashable:
    """A hashable key equal for equal inputs: arrays by dtype, shape and bytes, sequences by items.

    Objects that are neither hashable nor arrays/sequences get a key equal to
    nothing, so a cache keyed by it is always refreshed (never stale).
    """
    if isinstance(u, np.ndarray):
        return ("ndarray", u.dtype.str, u.shape, np.ascontiguousarray(u).tobytes())
    if isinstance(u, (list, tuple)):
        return (type(u).__name__,) + tuple(value_key(v) for v in u)
    if isinstance(u, np.generic):
        return ("scalar", u.dtype.str, u.tobytes())
    try:
        hash(u)
    except TypeError:
        return _Uncacheable()
    return (type(u).__name__, u)


def wrap_periodic(x: np.ndarray, periods: Sequence[float | None]) -> np.ndarray:
    """Wrap each periodic column of ``x`` into ``[-P/2, P/2)``; others unchanged."""
    x = np.array(x, dtype=float, copy=True)
    for i, p in enumerate(periods):
        if p is not None:
            x[..., i] = (x[..., i] + 0.5 * p) % p - 0.5 * p
    return x


def weighted_mean(
    x: np.ndarray, weights: np.ndarray, periods: Sequence[float | None]
) -> np.ndarray:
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


def weighted_cov(
    x: np.ndarray, weights: np.ndarray, mean: np.ndarray, periods: Sequence[float | None]
) -> np.ndarray:
    """Weighted covariance of rows ``x`` about ``mean`` (angle-wrapped deviations)."""
    d = wrap_periodic(np.asarray(x, float) - mean, periods)
    return (d * np.asarray(weights, float)[:, None]).T @ d
