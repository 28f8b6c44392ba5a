"""The n-dimensional grid-based Bayesian filter (dissertation §2.3, §5.2).

The posterior ``pi(X | Y)`` is held as cell probabilities on a tensor grid.
One step is

* update (Bayes, §5.2.2): multiply by the likelihood (Eq. 5.21) scaled by its
  largest value on the support, ``p exp(ll - max ll)``, and normalise, so
  hundreds of sharp likelihoods (kilopascal signals against 7 Pa of noise)
  never underflow; should the support move beyond float range the update is
  redone in the log domain (log-sum-exp). A diagonal ``R`` goes through a
  compiled kernel (:mod:`.grid_kernels`);
* forecast (§5.2.3): move the density along the dynamics, by what the model
  declares (:mod:`~workbench.estimation.forecast`): a translation is shifted
  (order 1, mass-conserving, wrapping on periodic axes) or -- the ``"moving"``
  remedy -- the grid itself moves (point-mass filter, no interpolation); an
  affine or invertible step is semi-Lagrangian (cubic, no numerical
  diffusion); any other step is deposited by cloud-in-cell with its added
  variance taken off the process noise. On a model without a translation the
  ``"moving"`` grid follows the posterior mean through each step;
* process noise (§5.2.4): convolution with ``N(0, Q)`` for any ``Q``, diagonal
  or correlated (:mod:`~workbench.estimation.kernels`: positive lattice passes
  of exactly that covariance, or an FFT multiplier for wide blurs).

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

from workbench.params import ParameterError, check_choice, check_int, check_positive, check_range

from .forecast import deposit, semi_lagrangian, semi_lagrangian_affine
from .grid_kernels import (
    bayes_update,
    bayes_update_cell,
    bayes_update_expanded,
    grid_summary,
    predictive_pvalue,
    translate_and_blur,
)
from .kernels import FFT_MIN_EIGENVALUE, RHO_FLOOR, LatticeBlur, fft_gaussian_blur
from .protocol import ScreenedFilter, StateEstimate, gaussian_loglik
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
        check_int(f"size of axis {self.name}", self.size, minimum=2, what="grid nodes on this axis")
        if not (np.isfinite(self.lower) and np.isfinite(self.upper) and self.upper > self.lower):
            raise ParameterError(
                "axes",
                f"axis {self.name} needs finite lower < upper (got lower={self.lower!r}, "
                f"upper={self.upper!r})",
            )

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
        ``"interpolate"`` keeps the grid fixed and moves the density;
        ``"moving"`` moves the grid with a translating dynamics instead (no
        interpolation error) and, for any other model, with the posterior mean.
    likelihood : {"point", "cell"}
        ``"point"`` evaluates Eq. 5.21 at the nodes; ``"cell"`` adds the
        in-cell variance of the measurement to ``R`` (requires diagonal R).
    tempering : float
        Factor >= 1 multiplying ``R`` in the likelihood (1: none).
    max_bytes : float
        Memory budget; larger grids are refused before allocation.
    blur_truncate : float
        Process-noise kernel truncation in standard deviations.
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
        check_choice(
            "forecast",
            self.forecast,
            ("interpolate", "moving"),
            what="how the grid filter moves the density",
        )
        check_choice(
            "likelihood",
            self.likelihood,
            ("point", "cell"),
            what="node likelihood or cell-averaged (discretisation-inflated) likelihood",
        )
        check_range("tempering", self.tempering, 1.0, 1e12, what="factor inflating R")
        check_positive("max_bytes", self.max_bytes, what="memory budget of the grid filter")
        check_positive("blur_truncate", self.blur_truncate, what="kernel truncation in std")
        check_range(
            "credible_mass", self.credible_mass, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False
        )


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

    prior : Prior, optional
        Initial density (:class:`~workbench.estimation.priors.BoxPrior`,
        :class:`~workbench.estimation.priors.GaussianPrior`, ...); default uniform
        over the grid. :meth:`set_prior` and :meth:`set_log_prior` replace it later.

    Examples
    --------
    A scalar random walk measured directly, from the prior N(0, 1):

    >>> import numpy as np
    >>> from workbench.estimation import GaussianPrior, StateSpaceModel
    >>> model = StateSpaceModel(("x",), (None,), lambda x, u, dt: x, lambda x, u: x, R=1.0,
    ...                         process_noise=0.1)
    >>> f = GridBayesFilter(model, [GridAxis("x", -8.0, 8.0, 401)], prior=GaussianPrior([0.0], [[1.0]]))
    >>> f.predict(None, 1.0); _ = f.update(np.array([1.0]))
    >>> round(float(f.estimate().mean[0]), 3)  # Kalman: 1.1 / 2.1 = 0.524
    0.524
    """

    def __init__(
        self,
        model: StateSpaceModel,
        axes: Sequence[GridAxis],
        options: GridFilterOptions = GridFilterOptions(),
        *,
        prior=None,
        gate_sigma: float | None = None,
        max_consecutive_rejections: int = 10,
    ) -> None:
        super().__init__(
            model, gate_sigma=gate_sigma, max_consecutive_rejections=max_consecutive_rejections
        )
        axes = tuple(axes)
        if tuple(a.name for a in axes) != model.state_names:
            raise ParameterError(
                "axes",
                f"grid axes must be {model.state_names} in this order "
                f"(got {tuple(a.name for a in axes)})",
            )
        for a, p in zip(axes, model.periods):
            if a.periodic != (p is not None):
                raise ParameterError(
                    "axes", f"axis {a.name} periodic={a.periodic} but the model's period is {p!r}"
                )
            if a.periodic and not np.isclose(a.upper - a.lower, p, rtol=1e-12):
                raise ParameterError(
                    "axes",
                    f"periodic axis {a.name} must span one period {p} (got {a.upper - a.lower})",
                )
        if options.likelihood == "cell" and np.count_nonzero(model.R - np.diag(np.diag(model.R))):
            raise ParameterError(
                "likelihood", "likelihood='cell' needs a diagonal R (got off-diagonal terms)"
            )
        self.axes = axes
        self._axis_nodes = tuple(a.nodes for a in axes)  # the fixed nodes, built once
        # all axes' nodes concatenated, for the current offset in one vectorised pass (cached)
        sizes = [a.size for a in axes]
        self._node_stops = np.cumsum([0] + sizes)
        self._node_axis = np.repeat(np.arange(len(axes)), sizes)
        self._node_base = np.concatenate(self._axis_nodes)
        self._node_wrap = [  # (slice of the concatenation, period) of each periodic axis
            (slice(self._node_stops[i], self._node_stops[i + 1]), float(p))
            for i, p in enumerate(model.periods)
            if p is not None
        ]
        self._nodes_cache: tuple[bytes, np.ndarray] | None = None
        self.options = options
        self.shape = tuple(a.size for a in axes)
        need = grid_memory_bytes(self.shape, model.n_measurements, options.likelihood)
        if need > options.max_bytes:
            raise ParameterError(
                "grid",
                f"grid {'x'.join(map(str, self.shape))} needs about {need / 2**20:.0f} MiB, "
                f"above max_bytes={options.max_bytes:.3g} B ({options.max_bytes / 2**20:.0f} MiB); "
                f"use a coarser grid or raise max_bytes",
            )
        self.spacing = np.array([a.spacing for a in axes])
        self.offset = np.zeros(len(axes))  # displacement of the moving grid
        self.h_table = None
        if (
            options.tabulate
            and options.forecast == "interpolate"
            and model.measurement_table is not None
        ):
            self.h_table = model.measurement_table([a.nodes for a in axes], options.max_bytes)
        n_cells = int(np.prod(self.shape))
        self._p = np.full(self.shape, 1.0 / n_cells)  # uniform prior (§5.2.2); cell probabilities
        self._h_ok: np.ndarray | None = None
        self._cell_var: np.ndarray | None = None
        self.mass_lost = 0.0  # probability pushed out of bounded axes by forecasts
        self._h_key: tuple | None = None
        self._h: np.ndarray | None = None
        self._lattice_blur = LatticeBlur(
            self.shape, [a.periodic for a in axes], options.blur_truncate
        )
        self.deposit_excess_variance = np.zeros(
            len(axes)
        )  # cells^2 a deposit added beyond Q (last step)
        self._fft_cache: dict = {}
        self._r_diagonal = not np.count_nonzero(model.R - np.diag(np.diag(model.R)))
        self._r_var = np.diag(model.R) * options.tempering  # the (tempered) channel variances
        self._inv_r = 1.0 / self._r_var
        self._shape_arr = np.array(self.shape, np.int64)
        self._periodic_arr = np.array([a.periodic for a in axes], np.bool_)
        self._periods_arr = np.array([-1.0 if p is None else float(p) for p in model.periods])
        self._channels: dict[bytes, np.ndarray] = {}
        self._noise_plans: dict[float, tuple] = {}
        if prior is not None:
            self.set_prior(prior)

    def set_prior(self, prior) -> None:
        """Start from ``prior`` (a :class:`~workbench.estimation.priors.Prior`): its log-density at the nodes."""
        from .priors import as_prior

        p = as_prior(prior)
        if p.periods is None:
            p = p.resolve(self.model)
        lp = p.log_density(self.points()).reshape(self.shape)
        if not np.any(np.isfinite(lp)):
            raise ParameterError(
                "prior",
                "the prior has no mass on the grid's nodes: the grid box "
                f"{[(a.lower, a.upper) for a in self.axes]} misses its support",
            )
        self.set_log_prior(lp)

    # -- grid geometry -------------------------------------------------------
    def nodes(self, i: int) -> np.ndarray:
        """Current node coordinates of axis ``i`` (moving-grid offset applied)."""
        return self._all_nodes()[self._node_stops[i] : self._node_stops[i + 1]].copy()

    def _all_nodes(self) -> np.ndarray:
        """Every axis's current nodes, concatenated in axis order (periodic axes wrapped to
        ``[-P/2, P/2)``), computed once per offset (the moving grid's ``H`` and the summary
        both need them every step). Read-only: :meth:`nodes` hands out copies."""
        key = self.offset.tobytes()
        if self._nodes_cache is None or self._nodes_cache[0] != key:
            x = self._node_base + self.offset[self._node_axis]
            for sl, per in self._node_wrap:  # in place: (x + P/2) % P - P/2
                seg = x[sl]
                seg += 0.5 * per
                np.remainder(seg, per, out=seg)
                seg -= 0.5 * per
            x.flags.writeable = False
            self._nodes_cache = (key, x)
        return self._nodes_cache[1]

    def points(self) -> np.ndarray:
        """All node coordinates as rows (N, n), in C order of the grid."""
        mesh = np.meshgrid(*[self.nodes(i) for i in range(len(self.axes))], indexing="ij")
        return np.stack([g.ravel() for g in mesh], axis=1)

    def posterior(self) -> np.ndarray:
        """Normalised cell probabilities (sum 1), shape ``self.shape``."""
        return self._p

    @property
    def log_p(self) -> np.ndarray:
        """Log of the normalised cell probabilities (``-inf`` where a cell holds nothing)."""
        with np.errstate(divide="ignore"):
            return np.log(self._p)

    def _set_log(self, lp: np.ndarray) -> None:
        """Normalise the unnormalised log density ``lp`` (log-sum-exp) and cache its exponential."""
        m = lp.max()
        if not np.isfinite(m):
            raise FloatingPointError("grid posterior has no node with finite log density")
        e = np.exp(lp - m)
        total = e.sum()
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
            raise ParameterError(
                "log_density", "log_density must be free of NaN with at least one finite value"
            )
        self._set_log(lp)
        self._h_key = None

    def reset(self) -> None:
        """Return to the uniform prior."""
        self._p = np.full(self.shape, 1.0 / self._p.size)
        self.offset[:] = 0.0
        self._h_key = None

    # -- forecast --------------------------------------------------------------
    def predict(self, u: Any, dt: float) -> None:
        """Forecast over ``dt``: move the density along the dynamics, then add ``Q(dt)``.

        The push-forward is chosen by what the model declares (see
        :mod:`workbench.estimation.forecast`): a translation shifts (or moves
        the grid), an affine or invertible step is semi-Lagrangian, any other
        step deposits by cloud-in-cell. The process noise is then a positive
        lattice blur of covariance exactly ``Q`` (:mod:`~workbench.estimation.kernels`);
        after a deposit the variance the deposit added is taken off ``Q``.
        """
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        p = self.posterior()
        model = self.model
        added = None
        D, narrow = self._noise_plan(dt)
        if model.translation is not None:
            s = np.asarray(model.translation(u, dt), dtype=float).reshape(-1)
            if self.options.forecast == "moving":
                self.offset += s
                if narrow is not None:  # the blur alone, one compiled call
                    if narrow.any():
                        self._p = self._translate(p, np.zeros(len(s)), narrow).reshape(self.shape)
                    return
            else:
                if narrow is not None:  # shift and blur of every axis, one compiled call
                    self._p = self._translate(p, s / self.spacing, narrow).reshape(self.shape)
                    return
                p = self._translate(p, s / self.spacing, np.zeros(len(s))).reshape(self.shape)
        else:
            periodic = [a.periodic for a in self.axes]
            old_origin = self._origin()
            if self.options.forecast == "moving":
                # the window follows the posterior mean through the step
                m = self.estimate_mean()
                x1 = np.asarray(model.transition(m[None, :], u, dt), float)[0]
                self.offset = self.offset + model.residual(x1, m)
            if model.affine_transition is not None:
                F, b = model.affine_transition(u, dt)
                F, b = np.asarray(F, float), np.asarray(b, float).reshape(-1)
                Fi = np.linalg.inv(F)
                # pre-image of node i (index space): S^-1 F^-1 S i + S^-1 (F^-1 (o_new - b) - o_old)
                S = self.spacing
                M = (Fi * S[None, :]) / S[:, None]
                c = (Fi @ (self._origin() - b) - old_origin) / S
                p, lost = semi_lagrangian_affine(p, M, c, periodic, 1.0 / abs(np.linalg.det(F)))
            elif model.inverse_transition is not None:
                targets = self.points()
                pre = np.asarray(model.inverse_transition(targets, u, dt), float)
                jac = np.abs(self._inverse_jacobian_det(targets, u, dt))
                p, lost = semi_lagrangian(p, self._index(pre, old_origin), periodic, jac)
            else:
                src = self._points_at(old_origin)
                images = np.asarray(model.transition(src, u, dt), dtype=float)
                p, lost, added = deposit(p, self._index(images, self._origin()), periodic)
            self.mass_lost += lost
        if added is not None:
            D = self._compensated(D, added)
        if np.any(D):
            p = self._blur(p, D)
        total = p.sum()
        if not total > 0:
            raise FloatingPointError("grid forecast lost all probability mass")
        self._p = p / total

    def _noise_plan(self, dt: float) -> tuple[np.ndarray, np.ndarray | None]:
        """``D = Q(dt)`` in cell units and, when ``D`` is diagonal and at most 1/4 cell^2 per
        axis (the 3-point exact-variance kernel), its per-axis weights ``D_ii / 2``; cached per ``dt``."""
        plan = self._noise_plans.get(dt)
        if plan is None:
            D = self.model.process_cov(dt) / np.outer(self.spacing, self.spacing)
            d = np.diag(D)
            narrow = None
            if np.count_nonzero(D - np.diag(d)) == 0 and np.all(d <= 0.25):
                narrow = np.where(d > RHO_FLOOR, 0.5 * d, 0.0)
            plan = self._noise_plans[dt] = (D, narrow)
            if len(self._noise_plans) > 64:  # a model stepped at ever-new dt: keep the cache small
                self._noise_plans.pop(next(iter(self._noise_plans)))
        return plan

    def _translate(self, p: np.ndarray, cells: np.ndarray, w: np.ndarray) -> np.ndarray:
        """:func:`~workbench.estimation.grid_kernels.translate_and_blur`: shift by ``cells`` and
        blur with the 3-point weights ``w``, normalised; the mass shifted off bounded axes is counted."""
        k = np.floor(cells)
        out, before, after = translate_and_blur(
            np.ascontiguousarray(p).reshape(-1),
            self._shape_arr,
            k.astype(np.int64),
            cells - k,
            w,
            self._periodic_arr,
        )
        if not after > 0:
            raise FloatingPointError("grid forecast lost all probability mass")
        self.mass_lost += float(max(before - after, 0.0) / before)
        return out

    def _origin(self) -> np.ndarray:
        """Coordinates of node 0 on every axis (unwrapped, moving-grid offset included)."""
        return np.array([a.nodes[0] for a in self.axes]) + self.offset

    def _points_at(self, origin: np.ndarray) -> np.ndarray:
        """Node coordinates (N, n) of the grid whose node 0 is at ``origin``."""
        nodes = [origin[i] + self.spacing[i] * np.arange(a.size) for i, a in enumerate(self.axes)]
        mesh = np.meshgrid(*nodes, indexing="ij")
        return self.model.wrap(np.stack([g.ravel() for g in mesh], axis=1))

    def _index(self, x: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Fractional node indices of points ``x`` (N, n) on the grid with node 0 at ``origin``."""
        idx = (x - origin) / self.spacing
        for i, a in enumerate(self.axes):
            if a.periodic:
                idx[:, i] %= a.size
        return idx

    def _inverse_jacobian_det(self, y: np.ndarray, u: Any, dt: float) -> np.ndarray:
        """``det D f^-1`` at ``y`` by central differences of ``inverse_transition`` (steps of 1e-4 cell)."""
        n = len(self.axes)
        J = np.empty((y.shape[0], n, n))
        for k in range(n):
            h = 1e-4 * self.spacing[k]
            e = np.zeros(n)
            e[k] = h
            fp = np.asarray(self.model.inverse_transition(y + e, u, dt), float)
            fm = np.asarray(self.model.inverse_transition(y - e, u, dt), float)
            J[:, :, k] = self.model.residual(fp, fm) / (2 * h)
        return np.linalg.det(J)

    def _compensated(self, D: np.ndarray, added: np.ndarray) -> np.ndarray:
        """``D`` less the deposit's added variance ``diag(added)``, as far as ``D`` stays PSD.

        The part that cannot be taken off (``Q`` narrower than the deposit's
        spread) is kept in ``deposit_excess_variance`` (cells^2 per axis).
        """
        A = np.diag(added)
        if np.count_nonzero(D - np.diag(np.diag(D))) == 0:
            take = np.minimum(added, np.diag(D))
            self.deposit_excess_variance = added - take
            return D - np.diag(take)
        lo, hi = 0.0, 1.0
        if np.linalg.eigvalsh(D - A).min() >= -1e-12 * np.abs(D).max():
            lo = 1.0
        else:
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.linalg.eigvalsh(D - mid * A).min() >= 0 else (lo, mid)
        self.deposit_excess_variance = (1.0 - lo) * added
        return D - lo * A

    def _blur(self, p: np.ndarray, D: np.ndarray) -> np.ndarray:
        """Blur by the cell-unit covariance ``D``: compiled axis passes for a diagonal ``D`` narrower
        than half a cell (the 3-point kernel, the vortex street's case), else the lattice blur."""
        d = np.diag(D)
        if np.count_nonzero(D - np.diag(d)) == 0 and np.all(d <= 0.25):
            total = p.sum()
            w = np.where(d > RHO_FLOOR, 0.5 * d, 0.0)
            return total * self._translate(p, np.zeros(len(d)), w).reshape(self.shape)
        if np.linalg.eigvalsh(D).min() >= FFT_MIN_EIGENVALUE:
            before = p.sum()
            p = fft_gaussian_blur(
                p, D, [a.periodic for a in self.axes], self.options.blur_truncate, self._fft_cache
            )
            self.mass_lost += float(max(before - p.sum(), 0.0) / before)
            return p
        return self._lattice_blur(p, D)

    def estimate_mean(self) -> np.ndarray:
        """Posterior mean (circular on periodic axes) without the rest of :meth:`estimate`."""
        n = len(self.axes)
        mean = np.empty(n)
        for i in range(n):
            w = self.marginal(i)
            x, per = self.nodes(i), self.model.periods[i]
            if per is None:
                mean[i] = w @ x
            else:
                ang = x * (2 * np.pi / per)
                mean[i] = np.arctan2(w @ np.sin(ang), w @ np.cos(ang)) * per / (2 * np.pi)
        return mean

    # -- likelihood and update -----------------------------------------------
    def predicted_measurements(self, u: Any) -> np.ndarray:
        """``H(X)`` at every node for input ``u``, shape ``(*self.shape, m)`` (cached)."""
        key = (self.model.input_key(u), tuple(self.offset))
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
                return -0.5 * np.einsum("...i,i->...", d * d, 1.0 / r) - 0.5 * np.sum(
                    np.log(2 * np.pi * r)
                )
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

    def _predictive_mixture(self, u: Any):
        """The posterior predictive of each channel as a mixture over the support cells.

        Components: the cells above ``PREDICTIVE_SUPPORT`` times the maximum (the rest
        holds less than ``N * PREDICTIVE_SUPPORT`` of the mass), each with mean ``h`` at
        the node and variance ``tempering R + in-cell variance of h`` (the state is
        continuous within a cell: without it a posterior snapped onto one node gates
        out good data).
        """
        m = self.model.n_measurements
        p = self.posterior().reshape(-1)
        h = self.predicted_measurements(u).reshape(-1, m)
        if self._h_ok is None:
            self._h_ok = np.all(np.isfinite(h), axis=-1)
        keep = (p > PREDICTIVE_SUPPORT * p.max()) & self._h_ok
        idx = np.flatnonzero(keep)
        w = p[idx] / p[idx].sum()
        if idx.size > 0.05 * p.size:
            cv = self.cell_variance(u).reshape(-1, m)[idx]
        else:
            cv = self._cell_variance_at(idx, h)
        S = np.diag(self.model.R) * self.options.tempering + cv
        return w, h[idx], S

    def predictive_pvalue(self, z: np.ndarray, u: Any = None) -> np.ndarray:
        """Posterior predictive p-value of each channel of ``z`` (the gate, see
        :mod:`~workbench.estimation.protocol`): the mixture of :meth:`_predictive_mixture`
        summed in one compiled pass (:func:`~workbench.estimation.grid_kernels.predictive_pvalue`)."""
        u = self._u_last if u is None else u
        m = self.model.n_measurements
        h = np.ascontiguousarray(self.predicted_measurements(u).reshape(-1, m))
        return predictive_pvalue(
            self._p.reshape(-1),
            h,
            self._shape_arr,
            self._periodic_arr,
            self._r_var,
            np.asarray(z, float),
            PREDICTIVE_SUPPORT,
        )

    def _predictive(self, u: Any) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance of each channel (no R): the mixture's moments."""
        w, h, S = self._predictive_mixture(u)
        zhat = w @ h
        var = w @ (h - zhat) ** 2 + w @ S - np.diag(self.model.R)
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
            dh = h[np.ravel_multi_index(jp, self.shape)] - h[np.ravel_multi_index(jm, self.shape)]
            dh = dh / np.reshape(span, (-1, 1)) if np.ndim(span) else dh / span
            var += dh * dh / 12.0
        return var

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        if self._assimilate_fast(z, used, u):
            return
        ll = self.log_likelihood(z, u, used)
        # a node whose prediction is undefined (a sensor on a vortex core) has zero likelihood
        ll[np.isnan(ll)] = -np.inf
        self._set_log(self.log_p + ll)

    def _assimilate_fast(self, z: np.ndarray, used: np.ndarray, u: Any) -> bool:
        """The Bayes update with a diagonal ``R`` (the node or the cell likelihood) in one compiled
        call, in the linear domain (``p exp(ll - max ll)``); False when it does not apply or underflows."""
        if not self._r_diagonal:
            return False
        used = np.asarray(used, np.bool_)
        key = used.tobytes()
        channels = self._channels.get(key)
        if channels is None:
            channels = self._channels[key] = np.flatnonzero(used).astype(np.int64)
        factored = getattr(self.h_table, "factored", None)
        p = self._p.reshape(-1)
        if self.options.likelihood == "cell":
            h = self.predicted_measurements(u).reshape(-1, self.model.n_measurements)
            q, total, _ = bayes_update_cell(
                p,
                np.ascontiguousarray(h),
                self._shape_arr,
                self._periodic_arr,
                z,
                self._r_var,
                channels,
            )
        elif factored is not None and not (
            self._h is not None  # H formed (gate, estimate) for u
            and self._h_key == (self.model.input_key(u), tuple(self.offset))
        ):
            # H is never formed: the table's three gamma slices are expanded inside the kernel
            v, L = factored(u)
            q, total, _ = bayes_update_expanded(
                p, v.reshape(-1, L.shape[0], v.shape[-1]), L, z, self._inv_r, channels
            )
        else:
            h = self.predicted_measurements(u).reshape(-1, self.model.n_measurements)
            q, total, _ = bayes_update(p, np.ascontiguousarray(h), z, self._inv_r, channels)
        if not total > 1e-250:  # the support moved beyond float range: redo in the log domain
            return False
        self._p = q.reshape(self.shape)
        return True

    # -- estimates -------------------------------------------------------------
    def marginal(self, i: int) -> np.ndarray:
        """Marginal cell probabilities of axis ``i`` (sums to one)."""
        others = tuple(k for k in range(len(self.axes)) if k != i)
        return self.posterior().sum(axis=others)

    def estimate(self) -> StateEstimate:
        """MAP, mean (circular on periodic axes), covariance and credible intervals.

        The covariance is that of the piecewise-constant density: the node
        covariance plus ``d_i^2 / 12`` on the diagonal (the resolution floor:
        a grid cannot locate a state better than its cell). The intervals are
        equal-tailed (the circle cut opposite the circular mean). One compiled pass
        (:func:`~workbench.estimation.grid_kernels.grid_summary`).
        """
        nodes = self._all_nodes()
        mode, mean, cov, lower, upper = grid_summary(
            self._p.reshape(-1),
            self._shape_arr,
            nodes,
            self._periods_arr,
            self.spacing,
            float(self.options.credible_mass),
        )
        return StateEstimate(mean=mean, cov=cov, mode=mode, lower=lower, upper=upper)
