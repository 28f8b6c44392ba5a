"""Compiled (Numba) inner loops of the grid filter's hot path.

Each kernel does in one pass over the grid what the numpy formulation does
in several (a fresh temporary per operation): the Bayes update with a
diagonal ``R`` (residual, quadratic form, exponential, product and sum
fused), the fractional shift along one axis and the 3-point exact-variance
blur along one axis. On a 30 x 30 x 15 grid every numpy operation costs a
few microseconds of dispatch and a pass through memory; fused, the whole
filter step is a handful of passes (see ``benchmarks/bench_estimation.py``
for the measured ratio and docs/numerics.md for why Numba earns its place).
The numpy formulations stay the reference in the tests.

All kernels take and return float64 C-contiguous arrays; an axis operation
works on the ``(pre, m, post)`` view of the grid.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["blur3_axis", "likelihood_product", "semi_lagrangian_affine_2d", "semi_lagrangian_points",
           "shift_axis"]

_JIT = dict(cache=True, nogil=True)
#: Below this, ``exp`` underflows to exactly 0 in float64 (``exp(-745.2) = 0``).
EXP_UNDERFLOW = -745.2


@numba.njit(**_JIT)
def _scaled_product(p, ll, c):  # pragma: no cover - compiled
    """``q = p exp(ll - c)`` (0 where it underflows or ``p = 0``) and its sum."""
    n = p.shape[0]
    q = np.empty(n)
    total = 0.0
    for i in range(n):
        e = ll[i] - c
        if p[i] > 0.0 and e > EXP_UNDERFLOW:  # exp(e) is exactly 0 below: skip the exponential
            x = p[i] * math.exp(e)
        else:
            x = 0.0
        q[i] = x
        total += x
    return q, total


@numba.njit(**_JIT)
def likelihood_product(p, h, z, inv_r, used):  # pragma: no cover - compiled
    """``q = p * exp(ll - c)`` with ``ll = -1/2 sum_c used_c inv_r_c (z_c - h_c)^2`` (diagonal R).

    ``c`` is the largest ``ll`` over the cells with ``p > 0``, so the largest
    factor is one. A cell whose prediction is NaN gets ``q = 0``. Returns
    ``(q, total, c, n_finite)``: ``total = sum q`` (the caller falls back to the
    log domain when it underflows), ``c`` the offset, ``n_finite`` the cells
    with a finite ``ll``.
    """
    n, m = h.shape
    ll = np.empty(n)
    c = -np.inf
    n_finite = 0
    for i in range(n):
        s = 0.0
        for k in range(m):
            if used[k]:
                d = z[k] - h[i, k]
                s += d * d * inv_r[k]
        v = -0.5 * s
        if math.isnan(v):
            v = -np.inf
        else:
            n_finite += 1
        ll[i] = v
        if p[i] > 0.0 and v > c:
            c = v
    q, total = _scaled_product(p, ll, c)
    return q, total, c, n_finite


@numba.njit(**_JIT)
def shift_axis(p3, k, f, periodic):  # pragma: no cover - compiled
    """``out[:, i, :] = (1 - f) p[:, i - k, :] + f p[:, i - k - 1, :]`` (wrapped, or zero outside)."""
    pre, m, post = p3.shape
    out = np.zeros_like(p3)
    g = 1.0 - f
    for a in range(pre):
        for i in range(m):
            j0 = i - k
            j1 = i - k - 1
            if periodic:
                j0 %= m
                j1 %= m
                for b in range(post):
                    out[a, i, b] = g * p3[a, j0, b] + f * p3[a, j1, b]
            else:
                ok0 = 0 <= j0 < m
                ok1 = 0 <= j1 < m
                for b in range(post):
                    s = 0.0
                    if ok0:
                        s += g * p3[a, j0, b]
                    if ok1:
                        s += f * p3[a, j1, b]
                    out[a, i, b] = s
    return out


@numba.njit(**_JIT)
def blur3_axis(p3, w, periodic):  # pragma: no cover - compiled
    """The kernel ``[w, 1 - 2w, w]`` along the middle axis; on a bounded axis a move that would
    leave the grid is not made (the mass stays), as :class:`~workbench.estimation.kernels.LatticeBlur`."""
    pre, m, post = p3.shape
    out = np.empty_like(p3)
    c = 1.0 - 2.0 * w
    for a in range(pre):
        for i in range(m):
            im = i - 1
            ip = i + 1
            if periodic:
                im %= m
                ip %= m
                for b in range(post):
                    out[a, i, b] = c * p3[a, i, b] + w * (p3[a, im, b] + p3[a, ip, b])
            else:
                for b in range(post):
                    s = c * p3[a, i, b]
                    s += w * (p3[a, im, b] if im >= 0 else p3[a, i, b])
                    s += w * (p3[a, ip, b] if ip < m else p3[a, i, b])
                    out[a, i, b] = s
    return out


@numba.njit(**_JIT)
def _cubic_weights(t, w):  # pragma: no cover - compiled
    """4-point cubic Lagrange weights of the nodes -1, 0, 1, 2 at ``t`` in [0, 1) (reproduces cubics)."""
    w[0] = -t * (t - 1.0) * (t - 2.0) / 6.0
    w[1] = (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0
    w[2] = -(t + 1.0) * t * (t - 2.0) / 2.0
    w[3] = (t + 1.0) * t * (t - 1.0) / 6.0


@numba.njit(**_JIT)
def semi_lagrangian_points(p, shape, periodic, coords, jac):  # pragma: no cover - compiled
    """Tensor cubic-Lagrange semi-Lagrangian step of the flat masses ``p`` on a grid of ``shape``.

    Output node ``j`` takes ``jac[j] * interp(p)(coords[j])`` (fractional index space; any
    dimension). Periodic axes wrap, bounded axes read zero outside; negative interpolants
    (overshoot next to a sharp edge) are set to zero.
    """
    n = shape.shape[0]
    N = coords.shape[0]
    strides = np.empty(n, np.int64)
    s = 1
    for k in range(n - 1, -1, -1):
        strides[k] = s
        s *= shape[k]
    out = np.empty(N)
    base = np.empty(n, np.int64)
    w = np.empty((n, 4))
    n_taps = 4 ** n
    for j in range(N):
        for k in range(n):
            x = coords[j, k]
            f = math.floor(x)
            base[k] = np.int64(f) - 1
            _cubic_weights(x - f, w[k])
        acc = 0.0
        for t in range(n_taps):
            q = t
            off = 0
            wt = 1.0
            ok = True
            for k in range(n - 1, -1, -1):
                tk = q % 4
                q //= 4
                ik = base[k] + tk
                m = shape[k]
                if periodic[k]:
                    ik %= m
                elif ik < 0 or ik >= m:
                    ok = False
                    break
                off += ik * strides[k]
                wt *= w[k, tk]
            if ok:
                acc += wt * p[off]
        v = acc * jac[j]
        out[j] = v if v > 0.0 else 0.0
    return out


@numba.njit(**_JIT)
def semi_lagrangian_affine_2d(p2, periodic, M, c, jac):  # pragma: no cover - compiled
    """:func:`semi_lagrangian_points` for an affine pre-image ``M i + c`` (index space) on a 2-D grid,
    the coordinates computed on the fly and the taps unrolled by dimension (the fast case)."""
    m0, m1 = p2.shape
    out = np.empty_like(p2)
    wa = np.empty(4)
    wb = np.empty(4)
    per0, per1 = periodic[0], periodic[1]
    for i in range(m0):
        for j in range(m1):
            x = c[0] + M[0, 0] * i + M[0, 1] * j
            y = c[1] + M[1, 0] * i + M[1, 1] * j
            fx = math.floor(x)
            fy = math.floor(y)
            _cubic_weights(x - fx, wa)
            _cubic_weights(y - fy, wb)
            bx = np.int64(fx) - 1
            by = np.int64(fy) - 1
            acc = 0.0
            for a in range(4):
                ia = bx + a
                if per0:
                    ia %= m0
                elif ia < 0 or ia >= m0:
                    continue
                row = 0.0
                for b in range(4):
                    jb = by + b
                    if per1:
                        jb %= m1
                    elif jb < 0 or jb >= m1:
                        continue
                    row += wb[b] * p2[ia, jb]
                acc += wa[a] * row
            v = acc * jac
            out[i, j] = v if v > 0.0 else 0.0
    return out


@numba.njit(**_JIT)
def likelihood_product_expanded(p, v, L, z, inv_r, used):  # pragma: no cover - compiled
    """:func:`likelihood_product` with ``h`` expanded on the fly along the last grid axis:
    ``h[a, g, c] = sum_t L[t, g] v[a, t, c]`` (``p`` flat in C order over ``(a, g)``; the
    vortex street's exact quadratic in ``gamma``, :class:`~workbench.estimation.alpha_table.
    QuadraticAxisExpansion`), so the full ``H`` grid is never formed."""
    n_a, n_t, m = v.shape
    n_g = L.shape[1]
    N = n_a * n_g
    ll = np.empty(N)
    c = -np.inf
    n_finite = 0
    for a in range(n_a):
        for g in range(n_g):
            s = 0.0
            for k in range(m):
                if used[k]:
                    h = 0.0
                    for t in range(n_t):
                        h += L[t, g] * v[a, t, k]
                    d = z[k] - h
                    s += d * d * inv_r[k]
            val = -0.5 * s
            i = a * n_g + g
            if math.isnan(val):
                val = -np.inf
            else:
                n_finite += 1
            ll[i] = val
            if p[i] > 0.0 and val > c:
                c = val
    q, total = _scaled_product(p, ll, c)
    return q, total, c, n_finite
