"""The grid filter's process-noise blur: a positive kernel of covariance exactly ``Q``.

The forecast of §2.3.4 convolves the density with ``N(0, Q)``. On a grid of
spacings ``d`` the covariance in cell units is ``D = diag(1/d) Q diag(1/d)``.
It is written as a non-negative sum of rank-one terms along integer lattice
directions,

    ``D = sum_j rho_j v_j v_j^T``,  ``rho_j >= 0``,  ``v_j`` in ``Z^n``,

and the blur is one 1-D pass per term: along ``v_j`` the density is
convolved with a symmetric, positive, unit-mass kernel whose variance (in
steps of ``v_j``) is exactly ``rho_j``. Variances of independent passes add,
so the whole blur adds exactly ``D`` to the covariance of any density away
from bounded edges, for any ``Q`` -- diagonal or correlated, wider or far
narrower than a cell -- and it is positive and mass-conserving (a sampled,
truncated Gaussian of ``scipy.ndimage.gaussian_filter`` adds less than
``sigma^2`` below about one cell, and nothing at all below 1/8 cell).

The decomposition (Fehrenbach & Mirebeau 2014, "Sparse non-negative stencils
for anisotropic diffusion", J. Math. Imaging Vis. 49) comes from Selling's
reduction: in 2-D and 3-D every SPD ``D`` has an obtuse superbase
``b_0..b_n`` (``sum b_i = 0``, ``b_i^T D b_j <= 0``), and then
``D = sum_{i<j} -(b_i^T D b_j) e_ij e_ij^T`` with ``e_ij`` the integer vector
orthogonal to the other superbase members (3 directions in 2-D, 6 in 3-D).
A diagonal ``D`` needs the axes only. For ``n >= 4`` a diagonally dominant
``D`` is split over the axes and the diagonals ``e_i +- e_j``; any other is
refused (a correlated Q on a 4-D grid: refine the axis that is too coarse).

A wide blur (every eigenvalue of ``D`` above ``FFT_MIN_EIGENVALUE`` = 1 cell^2)
is applied instead as the Fourier multiplier ``exp(-w^T D w / 2)``
(:func:`fft_gaussian_blur`): same covariance, cost independent of the width;
bounded axes are zero-padded by four standard deviations and the mass blurred
past them leaves the window (counted by the filter).

Kernels: ``[rho/2, 1 - rho, rho/2]`` for ``rho <= 1/4`` (exact variance,
positive), else a sampled Gaussian on ``|k| <= ceil(truncate sqrt(rho))``
whose width is solved so its discrete variance is exactly ``rho``. On a
bounded axis a move that would leave the grid is not made (the mass stays:
zero flux, mass-conserving); on a periodic axis it wraps.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from scipy import fft as sp_fft

from workbench.params import ParameterError

__all__ = ["lattice_decomposition", "directional_kernel", "fft_gaussian_blur", "LatticeBlur"]

#: Terms with ``rho`` below this (in cells^2) are dropped: they add under 1e-14 of a cell^2.
RHO_FLOOR = 1e-14
#: A blur whose covariance has every eigenvalue above this (cells^2) goes by FFT: its kernel is
#: then wide and smooth (the Fourier multiplier's aliasing is below exp(-2 pi^2) = 3e-9) and the
#: lattice passes, whose cost grows with the width, would cost more.
FFT_MIN_EIGENVALUE = 1.0


def lattice_decomposition(D: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """Non-negative terms ``(rho, v)`` with ``sum rho v v^T == D`` (cell units), zero terms dropped.

    Parameters
    ----------
    D : (n, n) symmetric positive semi-definite
        The blur covariance in cell units.

    Raises
    ------
    ParameterError
        For ``n >= 4`` when ``D`` is not diagonally dominant (see module docstring).
    """
    D = 0.5 * (np.asarray(D, float) + np.asarray(D, float).T)
    n = D.shape[0]
    off = D - np.diag(np.diag(D))
    if not np.any(off):
        return [
            (float(D[i, i]), np.eye(n, dtype=np.int64)[i]) for i in range(n) if D[i, i] > RHO_FLOOR
        ]
    if n in (2, 3):
        scale = max(np.trace(D), 1e-300)
        # a singular D (noise-free direction) is reduced with a vanishing ridge, removed after
        ridge = 1e-13 * scale
        terms = _selling(D + ridge * np.eye(n))
        terms = _refit(D, terms)
        return [(r, v) for r, v in terms if r > RHO_FLOOR]
    dominance = np.diag(D) - np.sum(np.abs(off), axis=1)
    if np.any(dominance < -1e-12 * np.abs(D).max()):
        raise ParameterError(
            "process_noise",
            f"the grid filter applies a correlated Q on a {n}-D grid only when Q in "
            f"cell units is diagonally dominant (got diag - sum|off| = {dominance.tolist()}); refine the "
            "coarse axes or use a UKF / particle filter",
        )
    terms = []
    eye = np.eye(n, dtype=np.int64)
    for i, j in itertools.combinations(range(n), 2):
        if off[i, j] != 0:
            terms.append((abs(float(off[i, j])), eye[i] + int(np.sign(off[i, j])) * eye[j]))
    terms += [(float(max(dominance[i], 0.0)), eye[i]) for i in range(n)]
    return [(r, v) for r, v in terms if r > RHO_FLOOR]


def _selling(D: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """Selling's reduction of an SPD ``D`` (n = 2 or 3) into ``(rho, v)`` terms."""
    n = D.shape[0]
    b = [np.eye(n, dtype=np.int64)[i] for i in range(n)]
    b.append(-np.sum(b, axis=0))
    tol = 1e-14 * np.trace(D)
    for _ in range(1000):
        hit = next(
            ((i, j) for i, j in itertools.combinations(range(n + 1), 2) if b[i] @ D @ b[j] > tol),
            None,
        )
        if hit is None:
            break
        i, j = hit
        old = b
        b = list(old)
        if n == 2:
            k = 3 - i - j
            b[i], b[j], b[k] = -old[i], old[j], old[i] - old[j]
        else:
            k, l = [m for m in range(4) if m not in (i, j)]
            b[i], b[j], b[k], b[l] = -old[i], old[j], old[k] + old[i], old[l] + old[i]
    else:  # pragma: no cover - Selling's algorithm terminates for SPD input
        raise RuntimeError("Selling's reduction did not terminate")
    terms = []
    for i, j in itertools.combinations(range(n + 1), 2):
        others = [b[m] for m in range(n + 1) if m not in (i, j)]
        v = np.array([-others[0][1], others[0][0]]) if n == 2 else np.cross(others[0], others[1])
        terms.append((max(-float(b[i] @ D @ b[j]), 0.0), v.astype(np.int64)))
    return terms


def _refit(D: np.ndarray, terms: list[tuple[float, np.ndarray]]) -> list[tuple[float, np.ndarray]]:
    """Least-squares weights of the chosen directions for ``D`` itself (removes the ridge), >= 0."""
    V = np.array([np.outer(v, v)[np.triu_indices(len(v))] for _, v in terms], float).T
    target = D[np.triu_indices(D.shape[0])]
    rho = np.linalg.lstsq(V, target, rcond=None)[0]
    return [(max(float(r), 0.0), v) for r, (_, v) in zip(rho, terms)]


@lru_cache(maxsize=256)
def directional_kernel(rho: float, truncate: float = 4.0) -> np.ndarray:
    """Symmetric positive unit-mass kernel on ``-r..r`` with ``sum k^2 w_k == rho`` (to 1e-12)."""
    if rho <= 0.25:
        return np.array([0.5 * rho, 1.0 - rho, 0.5 * rho])
    r = int(np.ceil(truncate * np.sqrt(rho))) + 1
    k = np.arange(-r, r + 1, dtype=float)

    def var(s):
        w = np.exp(-0.5 * (k / s) ** 2)
        return float(w @ k**2 / w.sum())

    lo, hi = 1e-3, 2.0 * np.sqrt(rho) + 1.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if var(mid) < rho else (lo, mid)
    w = np.exp(-0.5 * (k / (0.5 * (lo + hi))) ** 2)
    return w / w.sum()


class LatticeBlur:
    """Convolution with ``N(0, Q)`` on a grid, by one positive 1-D pass per lattice direction.

    Parameters
    ----------
    shape : tuple of int
        Grid shape.
    periodic : sequence of bool
        Which axes wrap.
    truncate : float
        Kernel radius in standard deviations (beyond the 3-point regime).
    """

    def __init__(self, shape, periodic, truncate: float = 4.0) -> None:
        self.shape = tuple(int(s) for s in shape)
        self.periodic = tuple(bool(p) for p in periodic)
        self.truncate = float(truncate)
        self._stay: dict[tuple[int, ...], np.ndarray | None] = {}
        self._plan_key: tuple | None = None
        self._plan: list[tuple[np.ndarray, np.ndarray]] = []

    def plan(self, D: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(v, kernel)`` passes for the cell-unit covariance ``D`` (cached for the last ``D``)."""
        key = tuple(np.asarray(D, float).ravel())
        if key != self._plan_key:
            self._plan = [
                (v, directional_kernel(rho, self.truncate)) for rho, v in lattice_decomposition(D)
            ]
            self._plan_key = key
        return self._plan

    def __call__(self, p: np.ndarray, D: np.ndarray) -> np.ndarray:
        """``p`` blurred by the covariance ``D`` (cells^2)."""
        for v, w in self.plan(D):
            p = self._pass(p, v, w)
        return p

    def _stay_mask(self, s: tuple[int, ...]) -> np.ndarray | None:
        """Float mask of the cells whose move by ``s`` would leave a bounded axis (None: none do)."""
        if s not in self._stay:
            mask = np.zeros(self.shape, bool)
            for ax, (si, m, per) in enumerate(zip(s, self.shape, self.periodic)):
                if per or si == 0:
                    continue
                idx = [slice(None)] * len(self.shape)
                idx[ax] = slice(m - si, m) if si > 0 else slice(0, -si)
                mask[tuple(idx)] = True
            self._stay[s] = mask.astype(float) if mask.any() else None
        return self._stay[s]

    def _moved(self, p: np.ndarray, s: tuple[int, ...]) -> np.ndarray:
        """``out[x] = p[x - s]``: wrapped on periodic axes, zero where ``x - s`` leaves a bounded axis."""
        out = p
        bounded = []
        for ax, (si, per) in enumerate(zip(s, self.periodic)):
            if si == 0:
                continue
            if per:
                out = np.roll(out, si, axis=ax)
            else:
                bounded.append((ax, si))
        if not bounded:
            return out if out is not p else p.copy()
        res = np.zeros_like(p)
        src = [slice(None)] * p.ndim
        dst = [slice(None)] * p.ndim
        for ax, si in bounded:
            m = p.shape[ax]
            if abs(si) >= m:
                return res
            src[ax], dst[ax] = (
                (slice(0, m - si), slice(si, m)) if si > 0 else (slice(-si, m), slice(0, m + si))
            )
        res[tuple(dst)] = out[tuple(src)]
        return res

    def _pass(self, p: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        r = (len(w) - 1) // 2
        out = w[r] * p
        for k in range(1, r + 1):
            for sign in (1, -1):
                s = tuple(int(sign * k * c) for c in v)
                out += w[r + k] * self._moved(p, s)
                stay = self._stay_mask(s)
                if stay is not None:
                    out += w[r + k] * stay * p
        return out


def fft_gaussian_blur(
    p: np.ndarray, D: np.ndarray, periodic, truncate: float = 4.0, cache: dict | None = None
) -> np.ndarray:
    """Convolution with the Gaussian of cell-unit covariance ``D`` by FFT (wide blurs).

    Periodic axes wrap; bounded axes are zero-padded by at least ``ceil(truncate sqrt(D_kk))``
    cells on each side (to a size with small prime factors, ``scipy.fft.next_fast_len``) and
    cropped back (mass blurred beyond them is lost). Tiny negative round-off is set to zero.
    ``cache`` (a dict owned by the caller) keeps the last Fourier multiplier: a filter whose
    ``Q`` and step do not change builds it once.
    """
    D = np.asarray(D, float)
    shape, lead = [], []
    for k, (m, per) in enumerate(zip(p.shape, periodic)):
        if per:
            shape.append(m)
            lead.append(0)
            continue
        w = int(np.ceil(truncate * np.sqrt(max(D[k, k], 0.0)))) + 1
        shape.append(sp_fft.next_fast_len(m + 2 * w, real=True))
        lead.append(w)
    q = np.zeros(shape)
    crop = tuple(slice(w, w + m) for w, m in zip(lead, p.shape))
    q[crop] = p
    key = (D.tobytes(), tuple(shape))
    if cache is not None and cache.get("key") == key:
        mult = cache["multiplier"]
    else:
        freqs = [2 * np.pi * np.fft.fftfreq(m) for m in shape[:-1]] + [
            2 * np.pi * np.fft.rfftfreq(shape[-1])
        ]
        grids = np.meshgrid(*freqs, indexing="ij", sparse=True)
        quad = sum(
            D[k, l] * grids[k] * grids[l] for k in range(len(shape)) for l in range(len(shape))
        )
        mult = np.exp(-0.5 * quad)
        if cache is not None:
            cache.update(key=key, multiplier=mult)
    axes = tuple(range(len(shape)))
    spec = sp_fft.rfftn(q, axes=axes)
    spec *= mult
    out = sp_fft.irfftn(spec, s=shape, axes=axes)
    return np.maximum(out[crop], 0.0)
