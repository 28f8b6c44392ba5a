"""The n-dimensional grid-based Bayesian filter (dissertation §2.3, §5.2).

The posterior ``pi(X | Y)`` is held as cell probabilities on a tensor grid,
in the log domain, so hundreds of sharp likelihoods (kilopascal signals
against 7 Pa of noise) never underflow. One step is

* update (Bayes, §5.2.2): ``log p += log pi(Y | X)`` (Eq. 5.21, in the log
  domain), then normalise (log-sum-exp: subtract the maximum before exponentiating);
* forecast (§5.2.3): move the density along the dynamics. For a model whose
  transition is a uniform translation (phase advance Eq. 5.26, the foil's
  known cross-stream motion) the density is shifted with linear
  interpolation (``scipy.ndimage.shift``, order 1: exactly mass-conserving,
  wrapping on periodic axes), or -- the ``"moving"`` remedy -- the grid
  nodes themselves move with the dynamics and no interpolation error is
  made (point-mass filter). A general transition is pushed forward by
  cloud-in-cell deposition, also mass-conserving;
* process noise (§5.2.4): a Gaussian blur (``scipy.ndimage.gaussian_filter``)
  of standard deviation ``sqrt(q dt)``, ``wrap`` on periodic axes and
  ``reflect`` (zero flux, mass-conserving) on bounded ones.

The likelihood remedies for a grid far coarser than the likelihood's width
(:class:`GridFilterOptions`): tempering (inflate ``R`` by a factor) and the
``"cell"`` likelihood, which adds to ``R`` the variance of the measurement
across each cell (``sum_k (dh/dx_k dx_k)^2 / 12``, the discretisation error
of a uniform distribution over the cell), so a coarse grid no longer snaps.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np
from scipy import ndimage

from ._validation import ParameterError, check_choice, check_int, check_positive, check_range
from .protocol import DEFAULT_GATE_SIGMA, ScreenedFilter, StateEstimate, gaussian_loglik
from .statespace import StateSpaceModel

#: Default memory budget for one grid filter (bytes); a grid needing more
#: is refused before anything is allocated.
DEFAULT_MAX_BYTES = 1.0e9
#: Gaussian blur kernels are truncated at this many standard deviations.
DEFAULT_BLUR_TRUNCATE = 4.0
#: Cells below this fraction of the posterior maximum are left out of the
#: predictive moments of the innovation gate.
PREDICTIVE_SUPPORT = 1e-15


@dataclass(frozen=True)
class GridAxis:
    """One axis of the state grid.

    Parameters
    ----------
    name : str
        State name (must match the model's ``state_names`` in order).
    lower, upper : float
        Range of the axis. A periodic axis covers ``[lower, upper)`` with
        ``upper - lower`` equal to the model's period and nodes at
        ``lower + i * d``; a bounded axis is split into ``size`` cells of
        width ``d = (upper - lower) / size`` with nodes at the cell centres.
    size : int
        Number of nodes ``m_i`` (>= 2).
    periodic : bool
    """

    name: str
    lower: float
    upper: float
    size: int
    periodic: bool = False

    def __post_init__(self) -> None:
        check_int(f"size of axis {self.name}", self.size, 2, what="grid nodes on this axis")
        if not (np.isfinite(self.lower) and np.isfinite(self.upper) and self.upper > self.lower):
            raise ParameterError("axes", 
                f"axis {self.name} needs finite lower < upper (got lower={self.lower!r}, "
                f"upper={self.upper!r})")

    @property
    def spacing(self) -> float:
        """Node spacing ``d``."""
        return (self.upper - self.lower) / self.size

    def nearest(self, x: np.ndarray) -> np.ndarray:
        """The node nearest to each ``x`` (wrapped on a periodic axis)."""
        d = self.spacing
        x = np.asarray(x, float)
        if self.periodic:
            period = self.upper - self.lower
            i = np.round((x - self.lower) / d) % self.size
            return (self.lower + i * d + 0.5 * period) % period - 0.5 * period
        i = np.clip(np.floor((x - self.lower) / d), 0, self.size - 1)
        return self.lower + (i + 0.5) * d

    @property
    def nodes(self) -> np.ndarray:
        """Node coordinates (before any moving-grid offset)."""
        i = np.arange(self.size, dtype=float)
        return self.lower + (i if self.periodic else i + 0.5) * self.spacing


@dataclass(frozen=True)
class GridFilterOptions:
    """Numerical choices of the grid filter (the benchmark's remedies).

    Parameters
    ----------
    forecast : {"interpolate", "moving"}
        ``"interpolate"`` shifts the density on a fixed grid (order-1,
        mass-conserving); ``"moving"`` moves the grid with a translating
        dynamics instead (no interpolation error). Models without a
        ``translation`` always use cloud-in-cell deposition.
    likelihood : {"point", "cell"}
        ``"point"`` evaluates Eq. 5.21 at the nodes; ``"cell"`` adds the
        in-cell variance of the measurement to ``R`` (requires diagonal R).
    tempering : float
        Factor >= 1 multiplying ``R`` in the likelihood (1: none).
    max_bytes : float
        Memory budget; larger grids are refused before allocation.
    blur_truncate : float
        Gaussian kernel truncation in standard deviations.
    credible_mass : float
        Mass of the equal-tailed credible intervals (0.95).
    tabulate : bool
        On a fixed grid (``forecast="interpolate"``), use the model's
        ``measurement_table`` (built once at construction) instead of
        re-evaluating ``H`` on the grid whenever the input changes. Ignored
        on a moving grid, whose nodes are not on a fixed lattice.
    """

    forecast: Literal["interpolate", "moving"] = "interpolate"
    likelihood: Literal["point", "cell"] = "point"
    tempering: float = 1.0
    max_bytes: float = DEFAULT_MAX_BYTES
    blur_truncate: float = DEFAULT_BLUR_TRUNCATE
    credible_mass: float = 0.95
    tabulate: bool = True

    def __post_init__(self) -> None:
        check_choice("forecast", self.forecast, ("interpolate", "moving"),
                     what="how the grid filter moves the density")
        check_choice("likelihood", self.likelihood, ("point", "cell"),
                     what="node likelihood or cell-averaged (discretisation-inflated) likelihood")
        check_range("tempering", self.tempering, 1.0, 1e12, what="factor inflating R")
        check_positive("max_bytes", self.max_bytes, what="memory budget of the grid filter")
        check_positive("blur_truncate", self.blur_truncate, what="kernel truncation in std")
        check_range("credible_mass", self.credible_mass, 0.0, 1.0, lo_open=True, hi_open=True)


def grid_memory_bytes(sizes: Sequence[int], n_measurements: int, likelihood: str = "point") -> int:
    """Estimate the peak memory of a grid filter (bytes of float64 arrays).

    Counts the log posterior, the linear density and two work arrays, the
    predicted measurement grid (m channels), the node coordinates of every
    cell (n columns) and, for the ``"cell"`` likelihood, the in-cell
    variance and one gradient per channel.
    """
    n_cells = math.prod(int(s) for s in sizes)  # Python ints: no int64 overflow
    n = len(sizes)
    per_cell = 4 + 2 * n_measurements + n + (2 * n_measurements if likelihood == "cell" else 0)
    return 8 * n_cells * per_cell


class GridBayesFilter(ScreenedFilter):
    """Recursive grid-based Bayesian filter over an n-dimensional grid.

    Parameters
    ----------
    model : StateSpaceModel
        The model; its ``periods`` must match the axes' ``periodic`` flags.
    axes : sequence of GridAxis
        One axis per state, in the model's order.
    options : GridFilterOptions
    gate_sigma, max_consecutive_rejections
        Measurement screening (see :class:`~workbench.estimation.protocol.ScreenedFilter`).

    Examples
    --------
    >>> f = GridBayesFilter(model, [GridAxis("phi", -np.pi, np.pi, 30, True), ...])
    >>> f.predict(u, 0.05); f.update(z); f.estimate().mode
    """

    def __init__(self, model: StateSpaceModel, axes: Sequence[GridAxis],
                 options: GridFilterOptions = GridFilterOptions(), *,
                 gate_sigma: float | None = DEFAULT_GATE_SIGMA,
                 max_consecutive_rejections: int = 10) -> None:
        super().__init__(model, gate_sigma=gate_sigma,
                         max_consecutive_rejections=max_consecutive_rejections)
        axes = tuple(axes)
        if tuple(a.name for a in axes) != model.state_names:
            raise ParameterError("axes", 
                f"grid axes must be {model.state_names} in this order "
                f"(got {tuple(a.name for a in axes)})")
        for a, p in zip(axes, model.periods):
            if a.periodic != (p is not None):
                raise ParameterError("axes", 
                    f"axis {a.name} periodic={a.periodic} but the model's period is {p!r}")
            if a.periodic and not np.isclose(a.upper - a.lower, p, rtol=1e-12):
                raise ParameterError("axes", 
                    f"periodic axis {a.name} must span one period {p} (got {a.upper - a.lower})")
        if options.likelihood == "cell" and np.count_nonzero(model.R - np.diag(np.diag(model.R))):
            raise ParameterError("likelihood", "likelihood='cell' needs a diagonal R (got off-diagonal terms)")
        self.axes = axes
        self.options = options
        self.shape = tuple(a.size for a in axes)
        need = grid_memory_bytes(self.shape, model.n_measurements, options.likelihood)
        if need > options.max_bytes:
            raise ParameterError("grid", 
                f"grid {'x'.join(map(str, self.shape))} needs about {need / 2**20:.0f} MiB, "
                f"above max_bytes={options.max_bytes:.3g} B ({options.max_bytes / 2**20:.0f} MiB); "
                f"use a coarser grid or raise max_bytes")
        self.spacing = np.array([a.spacing for a in axes])
        self.offset = np.zeros(len(axes))  # displacement of the moving grid
        self.h_table = None
        if options.tabulate and options.forecast == "interpolate" and model.measurement_table is not None:
            self.h_table = model.measurement_table([a.nodes for a in axes], options.max_bytes)
        n_cells = int(np.prod(self.shape))
        self.log_p = np.full(self.shape, -np.log(n_cells))  # uniform prior (§5.2.2)
        self._p: np.ndarray | None = None  # cached exp(log_p), normalised
        self._h_ok: np.ndarray | None = None
        self._cell_var: np.ndarray | None = None
        self.mass_lost = 0.0  # probability pushed out of bounded axes by forecasts
        self._h_key: tuple | None = None
        self._h: np.ndarray | None = None
        self._modes = [("wrap" if a.periodic else "reflect") for a in axes]

    # -- grid geometry -------------------------------------------------------
    def nodes(self, i: int) -> np.ndarray:
        """Current node coordinates of axis ``i`` (moving-grid offset applied)."""
        x = self.axes[i].nodes + self.offset[i]
        p = self.model.periods[i]
        return x if p is None else (x + 0.5 * p) % p - 0.5 * p

    def points(self) -> np.ndarray:
        """All node coordinates as rows (N, n), in C order of the grid."""
        mesh = np.meshgrid(*[self.nodes(i) for i in range(len(self.axes))], indexing="ij")
        return np.stack([g.ravel() for g in mesh], axis=1)

    def posterior(self) -> np.ndarray:
        """Normalised cell probabilities (sum 1), shape ``self.shape``."""
        if self._p is None:
            p = np.exp(self.log_p - self.log_p.max())
            self._p = p / p.sum()
        return self._p

    def _set_log(self, lp: np.ndarray) -> None:
        """Normalise the unnormalised log density ``lp`` (log-sum-exp) and cache its exponential."""
        m = lp.max()
        if not np.isfinite(m):
            raise FloatingPointError("grid posterior has no node with finite log density")
        e = np.exp(lp - m)
        total = e.sum()
        self.log_p = lp - (m + np.log(total))
        self._p = e / total

    def set_log_prior(self, log_density: np.ndarray) -> None:
        """Replace the uniform prior by ``log_density`` at the nodes (any constant offset).

        Parameters
        ----------
        log_density : array, shape ``self.shape`` or ``(N,)`` in C order
            Log of an (unnormalised) prior density at the nodes; ``-inf`` is allowed.
        """
        lp = np.asarray(log_density, dtype=float).reshape(self.shape)
        if np.any(np.isnan(lp)) or not np.any(np.isfinite(lp)):
            raise ParameterError("log_density", "log_density must be free of NaN with at least one finite value")
        self._set_log(lp)
        self._h_key = None

    def reset(self) -> None:
        """Return to the uniform prior."""
        self.log_p.fill(-np.log(self.log_p.size))
        self._p = None
        self.offset[:] = 0.0
        self._h_key = None

    # -- forecast --------------------------------------------------------------
    def predict(self, u: Any, dt: float) -> None:
        """Forecast over ``dt``: move the density along the dynamics, then blur."""
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        p = self.posterior()
        if self.model.translation is not None:
            s = np.asarray(self.model.translation(u, dt), dtype=float).reshape(-1)
            if self.options.forecast == "moving":
                self.offset += s
            else:
                p = self._shift(p, s / self.spacing)
        else:
            p = self._deposit(p, u, dt)
        sigma = np.sqrt(self.model.diffusion * dt) / self.spacing
        if np.any(sigma > 0):
            p = ndimage.gaussian_filter(p, sigma, mode=self._modes, truncate=self.options.blur_truncate)
        total = p.sum()
        if not total > 0:
            raise FloatingPointError("grid forecast lost all probability mass")
        p = p / total
        with np.errstate(divide="ignore"):
            self.log_p = np.log(p)
        self._p = p

    def _shift(self, p: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Shift ``p`` by ``cells`` (fractional) along each axis, order-1, mass-conserving.

        Along an axis a shift by ``k + f`` cells (integer ``k``, ``0 <= f < 1``)
        is ``(1 - f) p[i - k] + f p[i - k - 1]``: linear interpolation, the
        same result as ``scipy.ndimage.shift(order=1, mode="grid-wrap")`` on
        a periodic axis (tested), but a two-term stencil instead of the
        general spline machinery (30x faster on 30 x 30 x 15 when profiled).
        On a bounded axis mass shifted past the edge leaves the window.
        """
        before = p.sum()
        for i, c in enumerate(cells):
            if c == 0.0:
                continue
            k = int(np.floor(c))
            f = c - k
            if self.axes[i].periodic:
                p = (1.0 - f) * np.roll(p, k, axis=i) + f * np.roll(p, k + 1, axis=i)
            else:
                p = (1.0 - f) * _shift_zero(p, k, i) + f * _shift_zero(p, k + 1, i)
        after = p.sum()
        self.mass_lost += float(max(before - after, 0.0) / before)
        return p

    def _deposit(self, p: np.ndarray, u: Any, dt: float) -> np.ndarray:
        """Push ``p`` forward through ``model.transition`` by cloud-in-cell deposition."""
        x_new = np.asarray(self.model.transition(self.points(), u, dt), dtype=float)
        origin = np.array([self.nodes(i)[0] for i in range(len(self.axes))])
        idx = (x_new - origin) / self.spacing
        i0 = np.floor(idx).astype(np.int64)
        frac = idx - i0
        w_src = p.ravel()
        out = np.zeros(p.size)
        n = len(self.axes)
        sizes = np.array(self.shape)
        for corner in range(2 ** n):
            bits = np.array([(corner >> k) & 1 for k in range(n)])
            ii = i0 + bits
            w = np.prod(np.where(bits, frac, 1.0 - frac), axis=1) * w_src
            ok = np.ones(len(w), bool)
            for k, a in enumerate(self.axes):
                if a.periodic:
                    ii[:, k] %= sizes[k]
                else:
                    ok &= (ii[:, k] >= 0) & (ii[:, k] < sizes[k])
            flat = np.ravel_multi_index(tuple(ii[ok].T), self.shape)
            out += np.bincount(flat, weights=w[ok], minlength=p.size)
        self.mass_lost += float(max(w_src.sum() - out.sum(), 0.0) / w_src.sum())
        return out.reshape(self.shape)

    # -- likelihood and update -----------------------------------------------
    def predicted_measurements(self, u: Any) -> np.ndarray:
        """``H(X)`` at every node for input ``u``, shape ``(*self.shape, m)`` (cached)."""
        key = (self.model.measurement_key(u), tuple(self.offset))
        if self._h_key == key and self._h is not None:
            return self._h
        if self.h_table is not None:
            h = self.h_table(u)
        elif self.model.measurement_grid is not None:
            h = self.model.measurement_grid([self.nodes(i) for i in range(len(self.axes))], u)
        else:
            h = self.model.measurement(self.points(), u)
        h = np.asarray(h, dtype=float).reshape(self.shape + (self.model.n_measurements,))
        self._h_key, self._h = key, h
        self._h_ok = None  # finite-prediction mask, computed when the gate first needs it
        self._cell_var = None
        return h

    def log_likelihood(self, z: np.ndarray, u: Any, used: np.ndarray | None = None) -> np.ndarray:
        """Log of Eq. 5.21 at every node (with the options' remedies), shape ``self.shape``."""
        m = self.model.n_measurements
        used = np.ones(m, bool) if used is None else np.asarray(used, bool)
        h = self.predicted_measurements(u)[..., used]
        R = self.model.R[np.ix_(used, used)] * self.options.tempering
        d = np.asarray(z, float)[used] - h
        if self.options.likelihood == "point":
            if np.count_nonzero(R - np.diag(np.diag(R))) == 0:
                r = np.diag(R)
                return (-0.5 * np.einsum("...i,i->...", d * d, 1.0 / r)
                        - 0.5 * np.sum(np.log(2 * np.pi * r)))
            return gaussian_loglik(d, R)
        var = np.diag(R) + self.cell_variance(u)[..., used]
        return -0.5 * np.sum(d * d / var + np.log(2 * np.pi * var), axis=-1)

    def cell_variance(self, u: Any) -> np.ndarray:
        """Variance of each channel across each cell, ``sum_k (dh/dx_k d_k)^2 / 12``.

        The derivative is the central difference between neighbouring nodes
        (wrapped on periodic axes, one-sided at bounded edges); the result is
        the variance of a linearised ``h`` under a uniform distribution over
        the cell, i.e. the discretisation error the node likelihood ignores.
        """
        h = self.predicted_measurements(u)
        if self._cell_var is not None:
            return self._cell_var
        var = np.zeros_like(h)
        for k, a in enumerate(self.axes):
            if a.periodic:
                dh = 0.5 * (np.roll(h, -1, axis=k) - np.roll(h, 1, axis=k))
            else:
                dh = np.gradient(h, axis=k)
            var += dh * dh / 12.0
        self._cell_var = var
        return var

    def _predictive(self, u: Any) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance of each channel under the current posterior (no R),
        including the in-cell variance of the measurement (used by the innovation gate).

        Only the support of the posterior (cells above ``PREDICTIVE_SUPPORT`` times
        the maximum; the rest holds less than ``N * PREDICTIVE_SUPPORT`` of the mass)
        enters, so the gate costs little once the posterior has concentrated.
        """
        m = self.model.n_measurements
        p = self.posterior().reshape(-1)
        h = self.predicted_measurements(u).reshape(-1, m)
        if self._h_ok is None:
            self._h_ok = np.all(np.isfinite(h), axis=-1)
        keep = (p > PREDICTIVE_SUPPORT * p.max()) & self._h_ok
        # the state is continuous within each cell: whatever the likelihood option, the
        # predictive spread of z includes the in-cell variance of h (else a posterior
        # snapped onto one node gates out good data)
        if np.count_nonzero(keep) > 0.05 * p.size:  # broad posterior: whole-grid arrays
            w = np.where(keep, p, 0.0)
            w /= w.sum()
            hs = np.where(keep[:, None], h, 0.0)
            zhat = w @ hs
            var = w @ (hs - zhat) ** 2 + w @ self.cell_variance(u).reshape(-1, m)
        else:
            idx = np.flatnonzero(keep)
            w = p[idx] / p[idx].sum()
            hs = h[idx]
            zhat = w @ hs
            var = w @ (hs - zhat) ** 2 + w @ self._cell_variance_at(idx, h)
        var = var * self.options.tempering + np.diag(self.model.R) * (self.options.tempering - 1.0)
        return zhat, var

    def _cell_variance_at(self, idx: np.ndarray, h: np.ndarray) -> np.ndarray:
        """:meth:`cell_variance` at the flat indices ``idx`` only (same differences)."""
        ii = np.array(np.unravel_index(idx, self.shape))
        var = np.zeros((len(idx), h.shape[1]))
        for k, a in enumerate(self.axes):
            n = a.size
            if a.periodic:
                hi, lo, span = (ii[k] + 1) % n, (ii[k] - 1) % n, 2.0
            else:
                hi, lo = np.minimum(ii[k] + 1, n - 1), np.maximum(ii[k] - 1, 0)
                span = (hi - lo).astype(float)
            jp, jm = ii.copy(), ii.copy()
            jp[k], jm[k] = hi, lo
            dh = (h[np.ravel_multi_index(jp, self.shape)] - h[np.ravel_multi_index(jm, self.shape)])
            dh = dh / np.reshape(span, (-1, 1)) if np.ndim(span) else dh / span
            var += dh * dh / 12.0
        return var

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        ll = self.log_likelihood(z, u, used)
        # a node whose prediction is undefined (a sensor on a vortex core) has zero likelihood
        ll[np.isnan(ll)] = -np.inf
        self._set_log(self.log_p + ll)

    # -- estimates -------------------------------------------------------------
    def marginal(self, i: int) -> np.ndarray:
        """Marginal cell probabilities of axis ``i`` (sums to one)."""
        others = tuple(k for k in range(len(self.axes)) if k != i)
        return self.posterior().sum(axis=others)

    def estimate(self) -> StateEstimate:
        """MAP, mean (circular on periodic axes), covariance and credible intervals.

        The covariance is that of the piecewise-constant density: the node
        covariance plus ``d_i^2 / 12`` on the diagonal (the resolution floor:
        a grid cannot locate a state better than its cell).
        """
        p = self.posterior()
        n = len(self.axes)
        nodes = [self.nodes(i) for i in range(n)]
        mode = np.array([nodes[i][j] for i, j in enumerate(np.unravel_index(np.argmax(p), self.shape))])
        if n == 1:
            pairs, marg = {}, [p]
        else:
            # each pairwise marginal once; the 1-D marginals follow from them
            pairs = {(i, j): p.sum(axis=tuple(k for k in range(n) if k not in (i, j)))
                     for i in range(n) for j in range(i + 1, n)}
            marg = [pairs[(0, 1)].sum(axis=1), pairs[(0, 1)].sum(axis=0)] + \
                [pairs[(0, i)].sum(axis=0) for i in range(2, n)]
        mean, lower, upper, dev = np.empty(n), np.empty(n), np.empty(n), []
        for i in range(n):
            w, per = marg[i], self.model.periods[i]
            if per is None:
                mean[i] = w @ nodes[i]
                dev.append(nodes[i] - mean[i])
            else:
                ang = nodes[i] * (2 * np.pi / per)
                mean[i] = np.arctan2(w @ np.sin(ang), w @ np.cos(ang)) * per / (2 * np.pi)
                dev.append((nodes[i] - mean[i] + 0.5 * per) % per - 0.5 * per)
            lower[i], upper[i] = _equal_tailed(nodes[i], w, self.spacing[i], per, mean[i],
                                               self.options.credible_mass)
        cov = np.empty((n, n))
        for i in range(n):
            cov[i, i] = marg[i] @ dev[i] ** 2 + self.spacing[i] ** 2 / 12.0
            for j in range(i + 1, n):
                cov[i, j] = cov[j, i] = dev[i] @ pairs[(i, j)] @ dev[j]
        return StateEstimate(mean=mean, cov=cov, mode=mode, lower=lower, upper=upper)


def _shift_zero(p: np.ndarray, k: int, axis: int) -> np.ndarray:
    """``p`` shifted by ``k`` cells along ``axis`` with zeros shifted in."""
    out = np.zeros_like(p)
    n = p.shape[axis]
    if abs(k) >= n:
        return out
    src = [slice(None)] * p.ndim
    dst = [slice(None)] * p.ndim
    if k >= 0:
        src[axis], dst[axis] = slice(0, n - k), slice(k, n)
    else:
        src[axis], dst[axis] = slice(-k, n), slice(0, n + k)
    out[tuple(dst)] = p[tuple(src)]
    return out


def _equal_tailed(nodes: np.ndarray, w: np.ndarray, d: float, period: float | None,
                  centre: float, mass: float) -> tuple[float, float]:
    """Equal-tailed interval of a piecewise-constant density on cells of width ``d``.

    On a periodic axis the circle is cut opposite ``centre`` (the circular
    mean) and unrolled first; the returned bounds are wrapped back.
    """
    x = np.asarray(nodes, float)
    w = np.asarray(w, float)
    if period is not None:
        x = centre + ((x - centre + 0.5 * period) % period) - 0.5 * period
    order = np.argsort(x)
    x, w = x[order], w[order]
    edges = np.concatenate([x - 0.5 * d, [x[-1] + 0.5 * d]])
    cdf = np.concatenate([[0.0], np.cumsum(w)])
    cdf /= cdf[-1]
    q = 0.5 * (1.0 - mass)
    lo, hi = np.interp([q, 1.0 - q], cdf, edges)
    if period is not None:
        lo = (lo + 0.5 * period) % period - 0.5 * period
        hi = (hi + 0.5 * period) % period - 0.5 * period
    return float(lo), float(hi)
