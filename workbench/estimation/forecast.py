"""Moving a grid density along the dynamics (the forecast of §2.3.4 / §5.2.3).

Three push-forwards, chosen by what the model declares (never by its name):

* ``translation`` -- the step moves every state by the same ``s``: the
  density is shifted (:func:`shift_density`, two-term linear stencil,
  mass-conserving), or the grid itself moves and nothing is interpolated;
* ``affine_transition`` / ``inverse_transition`` -- the step is invertible
  and its pre-image is known: semi-Lagrangian (:func:`semi_lagrangian`), the
  density at each node is the old density at the node's pre-image, times
  ``|det D f^-1|``, interpolated by the tensor 4-point cubic Lagrange
  stencil (exact for cubic polynomials, so the mean and covariance of a
  smooth density are carried without the ``f (1 - f) d^2`` per-step
  diffusion of linear interpolation; compiled, see ``grid_kernels``);
* anything else (any map, even a non-invertible one such as the 1-D growth
  model): cloud-in-cell deposition of each cell's mass at its image
  (:func:`deposit`), which keeps the mean exactly and adds, per axis, the
  variance ``sum_i p_i f_i (1 - f_i) d^2`` (``f_i`` the fractional cell
  position of the image). That variance is returned so the filter takes it
  off the process-noise blur that follows (see ``GridBayesFilter.predict``):
  the predicted covariance is then exact whenever ``Q`` is at least that
  large (about ``d^2 / 6`` per axis), as it must be for the grid to
  represent the noise at all.
"""

from __future__ import annotations

import numpy as np

from .grid_kernels import semi_lagrangian_affine_2d, semi_lagrangian_points

__all__ = ["deposit", "semi_lagrangian", "semi_lagrangian_affine", "shift_density"]


def shift_zero(p: np.ndarray, k: int, axis: int) -> np.ndarray:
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


def shift_density(p: np.ndarray, cells: np.ndarray, periodic) -> tuple[np.ndarray, float]:
    """Shift ``p`` by ``cells`` (fractional) along each axis, order 1; returns ``(p, mass lost)``.

    Along an axis a shift by ``k + f`` cells (integer ``k``, ``0 <= f < 1``)
    is ``(1 - f) p[i - k] + f p[i - k - 1]``: linear interpolation, the same
    result as ``scipy.ndimage.shift(order=1, mode="grid-wrap")`` on a periodic
    axis (tested), but a two-term stencil instead of the general spline
    machinery. On a bounded axis mass shifted past the edge leaves the window.
    """
    before = p.sum()
    for i, c in enumerate(cells):
        if c == 0.0:
            continue
        k = int(np.floor(c))
        f = c - k
        if periodic[i]:
            p = (1.0 - f) * np.roll(p, k, axis=i) + f * np.roll(p, k + 1, axis=i)
        else:
            p = (1.0 - f) * shift_zero(p, k, i) + f * shift_zero(p, k + 1, i)
    after = p.sum()
    return p, float(max(before - after, 0.0) / before)


def deposit(p: np.ndarray, idx: np.ndarray, periodic) -> tuple[np.ndarray, float, np.ndarray]:
    """Cloud-in-cell deposition of the cell masses ``p`` at fractional node indices ``idx`` (N, n).

    Returns the new masses, the fraction of mass that left bounded axes, and
    the variance the deposition added along each axis, in cells^2
    (``sum_i p_i f_i (1 - f_i)``, ``f_i`` the fractional part of ``idx``).
    """
    shape = p.shape
    n = len(shape)
    i0 = np.floor(idx).astype(np.int64)
    frac = idx - i0
    w_src = p.ravel()
    added = np.array([w_src @ (frac[:, k] * (1.0 - frac[:, k])) for k in range(n)]) / max(
        w_src.sum(), 1e-300
    )
    out = np.zeros(p.size)
    sizes = np.array(shape)
    for corner in range(2**n):
        bits = np.array([(corner >> k) & 1 for k in range(n)])
        ii = i0 + bits
        w = np.prod(np.where(bits, frac, 1.0 - frac), axis=1) * w_src
        ok = np.ones(len(w), bool)
        for k in range(n):
            if periodic[k]:
                ii[:, k] %= sizes[k]
            else:
                ok &= (ii[:, k] >= 0) & (ii[:, k] < sizes[k])
        flat = np.ravel_multi_index(tuple(ii[ok].T), shape)
        out += np.bincount(flat, weights=w[ok], minlength=p.size)
    total = w_src.sum()
    return out.reshape(shape), float(max(total - out.sum(), 0.0) / total), added


def semi_lagrangian(p: np.ndarray, idx: np.ndarray, periodic, jacobian) -> tuple[np.ndarray, float]:
    """The masses ``p`` carried to nodes whose pre-images sit at fractional indices ``idx`` (N, n).

    ``new[j] = interp(p)(idx[j]) * jacobian[j]`` (``jacobian = |det D f^-1|``, a scalar for an
    affine step), by tensor 4-point cubic Lagrange interpolation (exact for cubic polynomials in
    each axis); periodic axes wrap, bounded axes read zero outside, negative overshoots next to
    a sharp edge are set to zero. Returns ``(new, |mass change| / mass)``.
    """
    shape = np.array(p.shape, np.int64)
    jac = np.broadcast_to(np.asarray(jacobian, float), (idx.shape[0],)).copy()
    vals = semi_lagrangian_points(
        np.ascontiguousarray(p).ravel(),
        shape,
        np.array(periodic, np.bool_),
        np.ascontiguousarray(idx, float),
        jac,
    )
    before = p.sum()
    return vals.reshape(p.shape), float(abs(before - vals.sum()) / before)


def semi_lagrangian_affine(
    p: np.ndarray, M: np.ndarray, c: np.ndarray, periodic, jacobian: float
) -> tuple[np.ndarray, float]:
    """:func:`semi_lagrangian` for the affine pre-image ``M i + c`` of node index ``i``."""
    if p.ndim == 2:
        vals = semi_lagrangian_affine_2d(
            np.ascontiguousarray(p),
            np.array(periodic, np.bool_),
            np.asarray(M, float),
            np.asarray(c, float),
            float(jacobian),
        )
        before = p.sum()
        return vals, float(abs(before - vals.sum()) / before)
    idx = np.indices(p.shape).reshape(p.ndim, -1).T @ np.asarray(M, float).T + np.asarray(c, float)
    return semi_lagrangian(p, idx, periodic, jacobian)
