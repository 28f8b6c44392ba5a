"""Tabulated predicted measurements ``H(X, alpha)`` on a fixed grid (the closed-loop hot path).

In the closed loop the angle of attack changes every step, so a grid filter
on a fixed grid would re-evaluate ``H`` at every node every step (the flow's
grid evaluation costs about 1.1--1.5 ms on 30 x 30 x 15, more than the
whole filter step should). But on a fixed grid ``H(X, alpha)`` is a smooth
function of one bounded scalar (``|alpha| <= alpha_max``, the saturation
limit), so it is tabulated once at ``n_alpha`` uniformly spaced angles and
interpolated each step with the 4-point cubic Lagrange stencil (error
``O(h^4)``, ``h = 2 alpha_max / (n_alpha - 1)``; one padding node on each side
keeps the stencil centred up to the limits).

Polynomial interpolation in ``alpha`` fails only where ``H`` is nearly singular
(a street vortex passing close to a sensor as the foil turns): the table's
error is measured at every mid-point between tabulated angles, where the
cubic's error peaks, and the leading-axis entries (the ``(phi, y_v)`` nodes)
whose error exceeds ``atol`` (about 2 % of the 30 x 30 nodes at the
defaults) get a ``refine`` times finer table of their own (error down by
``refine^4``), and so on for up to ``max_levels`` levels; entries that still
fail (a vortex core crossed) are evaluated directly every step.

The table holds whatever array the evaluator returns; for the vortex street
(:func:`workbench.estimation.vortex_street.vortex_street_model`) it is ``H``
at three ``gamma`` values only, since the pressure differences are exactly
quadratic in ``gamma`` (``W = (A + gamma B)/z'``, the Kutta circulation is
affine in ``gamma``): :class:`QuadraticAxisExpansion` expands the three
slices onto the full ``gamma`` axis with the Lagrange basis, which is exact
for a quadratic. The table is then ``m_gamma / 3`` times smaller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from workbench.params import ParameterError, check_int, check_positive

from .grid_kernels import cubic_rows

#: Default number of tabulated angles over ``[-alpha_max, alpha_max]``. Measured on the
#: 30 x 30 x 15 default box, alpha_max = 15 deg (h = 0.375 deg): the base table is within
#: 0.017 Pa (0.25 % of sqrt(R_p) = 7 Pa) on the 98.2 % of (phi, y_v) nodes that pass the
#: 0.07 Pa mid-point check (41 angles: 0.035 Pa on 97.4 %; 161: 98.9 %, at twice the
#: memory); the near-singular rest (errors up to kPa) goes to the refinement levels. With
#: them the worst error at 30 random angles is 0.033 Pa (tests/test_estimation_alpha_table.py).
DEFAULT_N_ALPHA = 81
#: Spacing ratio between refinement levels of the flagged entries' tables.
DEFAULT_REFINE = 4
#: Refinement levels: at the defaults three levels leave no direct evaluation on
#: the 30 x 30 x 15 and 100 x 100 x 50 default boxes (benchmarks/bench_estimation.py).
DEFAULT_MAX_LEVELS = 3


def cubic_lagrange_weights(t: float) -> np.ndarray:
    """Weights of the nodes ``-1, 0, 1, 2`` of the cubic through them, at ``t in [0, 1]``."""
    return np.array(
        [
            -t * (t - 1.0) * (t - 2.0) / 6.0,
            (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0,
            -(t + 1.0) * t * (t - 2.0) / 2.0,
            (t + 1.0) * t * (t - 1.0) / 6.0,
        ]
    )


def alpha_table_bytes(value_size: int, n_alpha: int) -> int:
    """Bytes of a table of ``n_alpha`` (+ 2 padding) float64 arrays of ``value_size`` entries."""
    return 8 * int(value_size) * (int(n_alpha) + 2)


@dataclass(frozen=True)
class QuadraticAxisExpansion:
    """Expand values at three nodes of one axis onto the full axis, exact for a quadratic.

    Parameters
    ----------
    nodes3 : (3,) array
        The three distinct abscissae the table is evaluated at.
    axis_nodes : (m,) array
        The full axis.
    axis : int
        Position of that axis in the tabulated array.
    """

    nodes3: np.ndarray
    axis_nodes: np.ndarray
    axis: int

    def __post_init__(self) -> None:
        g = np.asarray(self.nodes3, float)
        if g.shape != (3,) or len(np.unique(g)) != 3:
            raise ParameterError("nodes3", f"nodes3 must be 3 distinct values (got {g!r})", g)
        x = np.asarray(self.axis_nodes, float)
        L = np.empty((3, x.size))
        for j in range(3):
            others = [g[k] for k in range(3) if k != j]
            L[j] = (x - others[0]) * (x - others[1]) / ((g[j] - others[0]) * (g[j] - others[1]))
        object.__setattr__(
            self, "basis", L
        )  # L[j, i] = l_j(axis_nodes[i]), the quadratic Lagrange basis

    def __call__(self, values3: np.ndarray) -> np.ndarray:
        """Values on the full axis from ``values3`` (size 3 along ``axis``)."""
        v = np.moveaxis(values3, self.axis, -2)
        return np.moveaxis(
            np.matmul(self.basis.T, v), -2, self.axis
        )  # (..., m, k) per trailing column


class AlphaTable:
    """Cubic interpolation table of an array-valued function of the angle of attack.

    Parameters
    ----------
    evaluate : callable ``alpha -> ndarray``
        The direct evaluation (same shape for every ``alpha``).
    alpha_max : float
        Table covers ``[-alpha_max, alpha_max]`` (rad), the saturation limit.
    n_alpha : int
        Tabulated angles (>= 4), uniformly spaced, end points included.
    max_bytes : float
        Memory budget; a larger table is refused before it is filled.
    atol : float
        Largest interpolation error accepted at a leading-axis entry, in the
        evaluator's units (Pa for ``H``); entries whose mid-point error exceeds
        it are evaluated directly.
    n_lead : int
        Number of leading axes whose entries are flagged individually.
    refine : int
        Spacing ratio between successive refinement levels (>= 2).
    evaluate_subset_batch : callable ``(alphas, index) -> ndarray``, optional
        ``evaluate_subset`` at many angles at once, shape ``(len(alphas), n_flagged, ...)``;
        used to build the refinement levels (one call per level instead of one per angle).
    max_levels : int
        Refinement levels beyond the base table (>= 0).
    evaluate_subset : callable ``(alpha, index) -> ndarray``
        Direct evaluation at the flagged entries ``index`` (a tuple of
        ``n_lead`` integer arrays), shape ``(n_flagged,) + trailing shape``.
    expand : callable ``ndarray -> ndarray``, optional
        Applied to the interpolated value (e.g. :class:`QuadraticAxisExpansion`).

    Examples
    --------
    >>> f = lambda a: np.sin(a) * np.ones((2, 3))
    >>> tab = AlphaTable(f, 0.3, 41, 1e6, atol=1e-9, n_lead=1,
    ...                  evaluate_subset=lambda a, idx: f(a)[idx])
    >>> bool(np.allclose(tab(0.1), np.sin(0.1), atol=1e-9)), tab.direct_fraction
    (True, 0.0)
    """

    def __init__(
        self,
        evaluate: Callable[[float], np.ndarray],
        alpha_max: float,
        n_alpha: int,
        max_bytes: float,
        *,
        atol: float,
        n_lead: int,
        evaluate_subset: Callable[[float, tuple], np.ndarray],
        refine: int = DEFAULT_REFINE,
        max_levels: int = DEFAULT_MAX_LEVELS,
        evaluate_subset_batch: Callable[[np.ndarray, tuple], np.ndarray] | None = None,
        expand: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.alpha_max = check_positive(
            "alpha_max", alpha_max, what="table half-range of alpha, rad"
        )
        self.n_alpha = check_int("n_alpha", n_alpha, minimum=4, what="tabulated angles of attack")
        check_positive("max_bytes", max_bytes, what="memory budget of the alpha table")
        self.h = 2.0 * self.alpha_max / (self.n_alpha - 1)
        first = np.asarray(evaluate(-self.alpha_max - self.h), dtype=float)
        need = alpha_table_bytes(first.size, self.n_alpha)
        if need > max_bytes:
            raise ParameterError(
                "n_alpha",
                f"an alpha table of {self.n_alpha} angles x {first.size} values needs "
                f"{need / 1e6:.1f} MB > max_bytes = {max_bytes / 1e6:.1f} MB; lower n_alpha, "
                "use a coarser grid or raise max_bytes",
                self.n_alpha,
            )
        self.alphas = -self.alpha_max + self.h * np.arange(-1, self.n_alpha + 1)
        table = np.empty((self.alphas.size,) + first.shape)
        table[0] = first
        for k in range(1, self.alphas.size):
            table[k] = evaluate(float(self.alphas[k]))
        self.table = table
        self.expand = expand
        self.atol = check_positive(
            "atol", atol, what="accepted interpolation error of the alpha table"
        )
        self.n_lead = check_int(
            "n_lead", n_lead, minimum=1, what="leading axes flagged individually"
        )
        self.evaluate_subset = evaluate_subset
        self.refine = check_int(
            "refine", refine, minimum=2, what="spacing ratio of the finer table"
        )
        self.midpoint_error = self._midpoint_error(self.table, self.h, evaluate)
        self.flagged = tuple(np.nonzero(~(self.midpoint_error <= self.atol)))
        self.max_levels = check_int("max_levels", max_levels, minimum=0, what="refinement levels")
        #: per level: (indices into the leading axes, its h, its table (n + 2, n_entries, ...))
        self.levels: list[tuple[tuple, float, np.ndarray]] = []
        todo = self.flagged
        h = self.h
        for _ in range(self.max_levels):
            if not todo[0].size:
                break
            h = h / self.refine
            n = int(round(2.0 * self.alpha_max / h)) + 1
            idx = todo
            nodes = -self.alpha_max + h * np.arange(-1, n + 1)
            mids = -self.alpha_max + h * (np.arange(n - 1) + 0.5)
            if evaluate_subset_batch is not None:  # all angles of the level in one call
                fine = np.asarray(evaluate_subset_batch(nodes, idx), float)
                at_mid = np.asarray(evaluate_subset_batch(mids, idx), float)
                direct = lambda a, at_mid=at_mid, mids=mids: at_mid[
                    int(np.argmin(np.abs(mids - a)))
                ]
            else:
                fine = np.stack([np.asarray(evaluate_subset(float(a), idx), float) for a in nodes])
                direct = lambda a, idx=idx: evaluate_subset(float(a), idx)
            err = self._midpoint_error(fine, h, direct, lead_axes=1)
            self.levels.append((idx, h, fine))
            todo = tuple(ix[~(err <= self.atol)] for ix in idx)
        self.direct = todo
        # per level: the flat positions in the interpolated value of its entries (for cubic_rows)
        trail = int(np.prod(table.shape[1 + self.n_lead :], dtype=np.int64))
        lead_shape = table.shape[1 : 1 + self.n_lead]
        self._level_rows = []
        for idx, h, fine in self.levels:
            lead = np.ravel_multi_index(idx, lead_shape)
            flat = (lead[:, None] * trail + np.arange(trail)[None, :]).reshape(-1).astype(np.int64)
            self._level_rows.append((fine.reshape(fine.shape[0], -1), h, flat))

    def _midpoint_error(self, table, h, evaluate, lead_axes=None) -> np.ndarray:
        """Largest |table - direct| at the mid-points between angles, per leading entry."""
        n_lead = self.n_lead if lead_axes is None else lead_axes
        lead = table.shape[1 : 1 + n_lead]
        trail = tuple(range(n_lead, table.ndim - 1))
        err = np.zeros(lead)
        n = table.shape[0] - 2
        for a in -self.alpha_max + h * (np.arange(n - 1) + 0.5):
            with np.errstate(invalid="ignore"):
                d = np.abs(
                    _interpolate(table, -self.alpha_max - h, h, n, a)
                    - np.asarray(evaluate(float(a)), float)
                )
            d = np.where(np.isnan(d), np.inf, d)  # a NaN (vortex core) entry is always direct
            err = np.maximum(err, d.max(axis=trail) if trail else d)
        return err

    @property
    def flagged_fraction(self) -> float:
        """Fraction of leading entries on finer tables."""
        return float(self.flagged[0].size / self.midpoint_error.size)

    @property
    def direct_fraction(self) -> float:
        """Fraction of leading entries evaluated directly each step."""
        return float(self.direct[0].size / self.midpoint_error.size)

    @property
    def nbytes(self) -> int:
        """Bytes of the base table and the refinement levels."""
        return int(self.table.nbytes + sum(f.nbytes for _, _, f in self.levels))

    def raw(self, alpha: float) -> np.ndarray:
        """Interpolated value before ``expand``."""
        a = float(alpha)
        if not (abs(a) <= self.alpha_max * (1.0 + 1e-12)):
            raise ParameterError(
                "alpha",
                f"alpha = {a!r} is outside the tabulated range "
                f"[-{self.alpha_max:.6g}, {self.alpha_max:.6g}] rad (alpha_max)",
                a,
            )
        v = _interpolate(self.table, self.alphas[0], self.h, self.n_alpha, a)
        flat = v.reshape(-1)
        for fine, h, rows in self._level_rows:  # one compiled call per refinement level
            cubic_rows(fine, -self.alpha_max - h, h, fine.shape[0] - 2, a, flat, rows)
        if self.direct[0].size:
            v[self.direct] = self.evaluate_subset(a, self.direct)
        return v

    def __call__(self, alpha: float) -> np.ndarray:
        v = self.raw(alpha)
        return v if self.expand is None else self.expand(v)


def _interpolate(table: np.ndarray, a0: float, h: float, n: int, a: float) -> np.ndarray:
    """Cubic Lagrange interpolation of ``table`` (nodes ``a0 + h k``, ``k = 0..n+1``) at ``a``."""
    out = np.empty(table.shape[1:])  # stencil k-1..k+2 kept inside the table (compiled)
    cubic_rows(
        table.reshape(table.shape[0], -1),
        float(a0),
        float(h),
        int(n),
        float(a),
        out.reshape(-1),
        _ALL_ROWS,
    )
    return out


_ALL_ROWS = np.zeros(0, np.int64)
