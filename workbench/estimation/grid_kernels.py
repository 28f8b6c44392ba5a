"""Compiled (Numba) inner loops of the grid filter: one call per stage of a step.

A 30 x 30 x 15 step is a few passes over 13,500 cells -- tens of
microseconds of arithmetic -- but formulated in numpy it is ~40 array
operations, each a few microseconds of dispatch and a temporary. Here each
stage of the step is one compiled call:

* :func:`bayes_update` / :func:`bayes_update_expanded`: residual, quadratic
  form with a diagonal ``R``, exponential scaled by the largest log-likelihood
  on the support, product and normalisation (the expanded variant forms the
  predicted measurements from the tabulated ``gamma`` slices on the fly);
* :func:`bayes_update_cell`: the same with the cell likelihood (``R`` plus the
  in-cell variance of ``h`` from the neighbouring nodes, formed on the fly);
  all three exponentiate in one vectorised pass (:func:`exp_into`, within 1 ulp
  of libm: a scalar libm ``exp`` per cell was a third of the update);
* :func:`cubic_rows`: the angle-of-attack table's cubic interpolation;
* :func:`translate_and_blur`: the whole forecast of a translating model with
  a narrow diagonal blur, every axis's shift and exact-variance blur fused
  into one pass per axis, then normalisation;
* :func:`grid_summary`: MAP, mean, covariance and credible intervals from
  one pass (marginals and pairwise marginals) plus small loops;
* :func:`predictive_pvalue`: the innovation gate's posterior predictive
  p-values over the support cells, the in-cell variance of ``h`` from the
  neighbouring nodes on the fly;
* the semi-Lagrangian push-forwards of non-translating models.

The numpy formulations stay the reference in the tests
(tests/test_estimation_grid.py); docs/numerics.md says why Numba earns its
place. All kernels take float64 C-contiguous arrays (the grid flat in C
order, or its ``(pre, m, post)`` view for an axis).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "bayes_update",
    "bayes_update_cell",
    "bayes_update_expanded",
    "cubic_rows",
    "exp_into",
    "grid_summary",
    "predictive_pvalue",
    "semi_lagrangian_affine_2d",
    "semi_lagrangian_points",
    "translate_and_blur",
]

_JIT = dict(cache=True, nogil=True, error_model="numpy")
#: Below this, ``exp`` underflows to exactly 0 in float64 (``exp(-745.2) = 0``).
EXP_UNDERFLOW = -745.2


@numba.njit(**_JIT)
def _cubic_weights4(t):  # pragma: no cover - compiled
    """4-point cubic Lagrange weights of the nodes -1, 0, 1, 2 at ``t`` in [0, 1) (reproduces cubics),
    as four scalars (kept in registers in the hot loops)."""
    return (
        -t * (t - 1.0) * (t - 2.0) / 6.0,
        (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0,
        -(t + 1.0) * t * (t - 2.0) / 2.0,
        (t + 1.0) * t * (t - 1.0) / 6.0,
    )


@numba.njit(**_JIT)
def _cubic_weights(t, w):  # pragma: no cover - compiled
    """:func:`_cubic_weights4` into the array ``w`` (4,)."""
    w[0], w[1], w[2], w[3] = _cubic_weights4(t)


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
    n_taps = 4**n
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
    the coordinates computed on the fly and the taps unrolled by dimension (the fast case).

    A node whose 4 x 4 stencil lies inside the grid (most of them) reads its sixteen taps
    directly, the weights in registers; a stencil across an edge wraps (periodic) or drops
    the taps outside (bounded) as :func:`semi_lagrangian_points`. Same sums in the same order
    either way."""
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
            bx = np.int64(fx) - 1
            by = np.int64(fy) - 1
            tx = x - fx
            ty = y - fy
            if bx >= 0 and bx + 3 < m0 and by >= 0 and by + 3 < m1 and ty == 0.0:
                # on a node of the second axis (a shear, e.g. the constant-velocity tracker): the
                # weights there are (0, 1, 0, 0), so the sixteen taps are four (same value)
                a0, a1, a2, a3 = _cubic_weights4(tx)
                acc = 0.0
                acc += a0 * p2[bx, by + 1]
                acc += a1 * p2[bx + 1, by + 1]
                acc += a2 * p2[bx + 2, by + 1]
                acc += a3 * p2[bx + 3, by + 1]
            elif bx >= 0 and bx + 3 < m0 and by >= 0 and by + 3 < m1:
                a0, a1, a2, a3 = _cubic_weights4(tx)
                b0, b1, b2, b3 = _cubic_weights4(ty)
                r0 = p2[bx, by : by + 4]
                r1 = p2[bx + 1, by : by + 4]
                r2 = p2[bx + 2, by : by + 4]
                r3 = p2[bx + 3, by : by + 4]
                acc = 0.0
                acc += a0 * (((0.0 + b0 * r0[0]) + b1 * r0[1]) + b2 * r0[2] + b3 * r0[3])
                acc += a1 * (((0.0 + b0 * r1[0]) + b1 * r1[1]) + b2 * r1[2] + b3 * r1[3])
                acc += a2 * (((0.0 + b0 * r2[0]) + b1 * r2[1]) + b2 * r2[2] + b3 * r2[3])
                acc += a3 * (((0.0 + b0 * r3[0]) + b1 * r3[1]) + b2 * r3[2] + b3 * r3[3])
            else:
                _cubic_weights(tx, wa)
                _cubic_weights(ty, wb)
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


# -- the fused step (update, forecast, summary): one call each ------------------------------


#: :func:`exp_into` is exact to 1 ulp down to here; below it (to :data:`EXP_UNDERFLOW`) the
#: result is subnormal and :func:`_scale_into` calls ``math.exp`` for those few cells.
EXP_NORMAL = -708.0
_LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts for the Cody-Waite reduction (fdlibm)
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00


#: ``2^52 + 2^51``: adding it to a float of magnitude below ``2^51`` rounds it to an integer held
#: in the low bits of the mantissa (round to nearest even), so ``k`` needs no float-to-int
#: conversion, which has no vector instruction before AVX-512.
_ROUND_MAGIC = 6755399441055744.0
_ROUND_MAGIC_BITS = np.int64(np.float64(_ROUND_MAGIC).view(np.int64))


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _exp_reduced(xi):  # pragma: no cover - compiled
    """``(exp(r), t)`` for ``xi`` in ``[EXP_NORMAL, 0]``: ``r`` the Cody-Waite remainder and ``t``
    the float whose low mantissa bits hold ``k`` (:func:`exp_into`: ``exp(xi) = exp(r) 2^k``)."""
    t = xi * _INV_LN2 + _ROUND_MAGIC  # k = round(x / ln 2), in the low mantissa bits of t
    kf = t - _ROUND_MAGIC
    r = (xi - kf * _LN2_HI) - kf * _LN2_LO
    e = 1.0 / 6227020800.0
    e = e * r + 1.0 / 479001600.0
    e = e * r + 1.0 / 39916800.0
    e = e * r + 1.0 / 3628800.0
    e = e * r + 1.0 / 362880.0
    e = e * r + 1.0 / 40320.0
    e = e * r + 1.0 / 5040.0
    e = e * r + 1.0 / 720.0
    e = e * r + 1.0 / 120.0
    e = e * r + 1.0 / 24.0
    e = e * r + 1.0 / 6.0
    e = e * r + 0.5
    e = e * r + 1.0
    return e * r + 1.0, t


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def exp_into(x, out, bits):  # pragma: no cover - compiled
    """``out = exp(max(x, EXP_NORMAL))`` for ``x <= 0`` in loops the compiler vectorises.

    A scalar ``math.exp`` is a libm call per cell (~10 ns: 13,500 of them were a third of a
    30 x 30 x 15 update); here ``x = k ln 2 + r`` with ``|r| <= ln 2 / 2`` (Cody-Waite, ln 2 in
    two parts), ``exp(r)`` is its Taylor series to ``r^13`` (remainder < 1e-17 relative, Horner
    with fused multiply-adds) and ``2^k`` is written into the exponent bits of ``bits`` (an int64
    work array of ``x``'s length). ``k`` is rounded by the magic-number addition
    (:data:`_ROUND_MAGIC`) and read back as an integer from the float's bits, so every loop is
    vector code. Within 1 ulp of ``math.exp`` on ``[EXP_NORMAL, 0]``
    (tests/test_estimation_grid.py); ``x`` must not be NaN."""
    n = x.shape[0]
    kb = bits.view(np.float64)
    for i in range(n):
        out[i], kb[i] = _exp_reduced(max(x[i], EXP_NORMAL))
    for i in range(n):  # the bits of t less those of the magic number are k; 2^k's exponent
        bits[i] = (bits[i] - _ROUND_MAGIC_BITS + 1023) << 52
    scale = bits.view(np.float64)
    for i in range(n):
        out[i] *= scale[i]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc"})
def _sum(x):  # pragma: no cover - compiled
    """``sum(x)`` with the additions reassociated into vector lanes (a sequential sum waits on
    each addition's latency; the lanes' result differs from it by rounding only)."""
    total = 0.0
    for i in range(x.shape[0]):
        total += x[i]
    return total


#: Cells :func:`_scale_into` exponentiates at a time: its two work arrays (16 kB each) stay in
#: the first-level cache instead of streaming through memory (a 100 x 100 x 50 grid is 4 MB).
SCALE_CHUNK = 2048


@numba.njit(**_JIT)
def _scale_into(p, ll, c, q):  # pragma: no cover - compiled
    """``q = p exp(ll - c)`` on the support (``p > 0``), normalised in place when the sum is
    representable; returns the sum before normalisation. ``ll`` may be ``q`` itself (a NaN in
    ``ll`` gives 0). Chunk by chunk (:data:`SCALE_CHUNK`): the masked exponents, one vectorised
    :func:`exp_into`, the product and the chunk's sum; the rare subnormal results (``ll - c`` in
    ``(EXP_UNDERFLOW, EXP_NORMAL)``) are redone by ``math.exp``. (Fusing the masking into
    :func:`exp_into`'s loop measured 1.7x slower: it no longer vectorised.)"""
    n = p.shape[0]
    C = min(SCALE_CHUNK, n)
    e = np.empty(C)
    x = np.empty(C)
    bits = np.empty(C, np.int64)
    total = 0.0
    for s0 in range(0, n, C):
        nc = min(C, n - s0)
        ec, xc = e[:nc], x[:nc]
        lc, pc, qc = ll[s0 : s0 + nc], p[s0 : s0 + nc], q[s0 : s0 + nc]  # range-indexed views
        for i in range(nc):  # off the support (or no finite value anywhere): -inf, nothing
            d = lc[i] - c
            ec[i] = d if (pc[i] > 0.0) & (d > EXP_UNDERFLOW) else -np.inf
        exp_into(ec, xc, bits[:nc])  # the chunk of ll is read in full: q may be written now
        subnormal = 0
        for i in range(nc):
            d = ec[i]
            qc[i] = pc[i] * xc[i] if d >= EXP_NORMAL else 0.0
            subnormal += (d < EXP_NORMAL) & (d > EXP_UNDERFLOW)
        if subnormal:
            for i in range(nc):
                d = ec[i]
                if d < EXP_NORMAL and d > EXP_UNDERFLOW:
                    qc[i] = pc[i] * math.exp(d)
        total += _sum(qc)
    if total > 1e-250:
        inv = 1.0 / total
        for i in range(n):
            q[i] *= inv
    return total


@numba.njit(**_JIT)
def _support_max(p, ll):  # pragma: no cover - compiled
    """``max(ll[p > 0])`` (``-inf`` if none; a NaN, a sensor on a vortex core, is never the
    maximum) in four independent running maxima: one running maximum waits on the previous
    comparison every element."""
    n = p.shape[0]
    c0 = c1 = c2 = c3 = -np.inf
    n4 = n - n % 4
    for i in range(0, n4, 4):
        if p[i] > 0.0 and ll[i] > c0:
            c0 = ll[i]
        if p[i + 1] > 0.0 and ll[i + 1] > c1:
            c1 = ll[i + 1]
        if p[i + 2] > 0.0 and ll[i + 2] > c2:
            c2 = ll[i + 2]
        if p[i + 3] > 0.0 and ll[i + 3] > c3:
            c3 = ll[i + 3]
    for i in range(n4, n):
        if p[i] > 0.0 and ll[i] > c0:
            c0 = ll[i]
    return max(max(c0, c1), max(c2, c3))


@numba.njit(**_JIT)
def bayes_update(p, h, z, inv_r, channels):  # pragma: no cover - compiled
    """Bayes update with a diagonal ``R`` in one call: ``q = p exp(ll - c) / sum``.

    ``ll = -1/2 sum_{c in channels} inv_r_c (z_c - h_c)^2``, accumulated channel by channel
    over all cells (vector loops; a cell without mass stays without: its ``ll`` is never
    used), ``c`` its largest value on the support (``p > 0``), so the largest factor is one and
    hundreds of sharp likelihoods never underflow. A NaN prediction (a sensor on a vortex core)
    has zero likelihood. Returns ``(q, total, c)``: ``total`` is the sum before normalising
    (``<= 1e-250``: the support moved beyond float range; ``q`` is then unnormalised and the
    caller redoes the update in the log domain).
    """
    n = p.shape[0]
    q = np.empty(n)
    ll = q  # the log-likelihood is held in the output until the scaling overwrites it
    for i in range(n):
        ll[i] = 0.0
    for t in range(channels.shape[0]):
        k = channels[t]
        zk, rk = z[k], inv_r[k]
        hk = h[:, k]
        for i in range(n):
            d = zk - hk[i]
            ll[i] += d * d * rk
    for i in range(n):
        ll[i] = -0.5 * ll[i]
    c = _support_max(p, ll)
    return q, _scale_into(p, ll, c, q), c


#: Rows of :func:`bayes_update_expanded` formed together: their work arrays (``L.shape[1]`` x
#: this many values) stay in the first-level cache while the block's log-likelihoods are
#: written out row by row (contiguously).
EXPAND_BLOCK_ROWS = 128


@numba.njit(**_JIT)
def bayes_update_expanded(p, v, L, z, inv_r, channels):  # pragma: no cover - compiled
    """:func:`bayes_update` with ``h[a, g, c] = sum_t L[t, g] v[a, t, c]`` formed on the fly
    (the last grid axis expanded from ``L.shape[0]`` tabulated values; ``p`` flat over ``(a, g)``).

    The rows ``a`` are taken in blocks of :data:`EXPAND_BLOCK_ROWS`; within a block they are
    the inner, contiguous loop (a channel-major copy of the block's ``v``): per last-axis node
    ``g`` and channel the block's predictions are a few vector multiply-adds (loops over the
    ``n_g`` = 15 nodes of a row vectorised badly), then the block is written out row by row.
    Rows without mass cost the same (vector arithmetic is cheaper than testing them); their
    likelihood is never used (``p = 0`` stays 0)."""
    n_a, n_t, m = v.shape
    n_g = L.shape[1]
    n_c = channels.shape[0]
    N = p.shape[0]
    B = EXPAND_BLOCK_ROWS
    q = np.empty(N)
    ll = q  # as in bayes_update: the output holds the log-likelihood first
    vb = np.empty((n_t, n_c, B))
    acc = np.empty((n_g, B))
    h = np.empty(B)
    for a0 in range(0, n_a, B):
        nb = min(B, n_a - a0)
        for t in range(n_t):
            for j in range(n_c):
                k = channels[j]
                for ai in range(nb):
                    vb[t, j, ai] = v[a0 + ai, t, k]
        for g in range(n_g):
            for ai in range(nb):
                acc[g, ai] = 0.0
            for j in range(n_c):
                k = channels[j]
                zk, rk = z[k], inv_r[k]
                if n_t == 3:  # the quadratic basis (three tabulated values): one pass in registers
                    l0, l1, l2 = L[0, g], L[1, g], L[2, g]
                    for ai in range(nb):
                        d = zk - (l0 * vb[0, j, ai] + l1 * vb[1, j, ai] + l2 * vb[2, j, ai])
                        acc[g, ai] += d * d * rk
                    continue
                lt = L[0, g]
                for ai in range(nb):
                    h[ai] = lt * vb[0, j, ai]
                for t in range(1, n_t):
                    lt = L[t, g]
                    for ai in range(nb):
                        h[ai] += lt * vb[t, j, ai]
                for ai in range(nb):
                    d = zk - h[ai]
                    acc[g, ai] += d * d * rk
        for ai in range(nb):
            base = (a0 + ai) * n_g
            for g in range(n_g):
                ll[base + g] = -0.5 * acc[g, ai]
    c = _support_max(p, ll)
    return q, _scale_into(p, ll, c, q), c


@numba.njit(**_JIT)
def _strides(shape):  # pragma: no cover - compiled
    """C-order strides (in elements) of a grid of ``shape``."""
    n = shape.shape[0]
    strides = np.empty(n, np.int64)
    s = 1
    for k in range(n - 1, -1, -1):
        strides[k] = s
        s *= shape[k]
    return strides


@numba.njit(**_JIT)
def _neighbour_tables(shape, periodic):  # pragma: no cover - compiled
    """Per axis ``k`` and node index ``i_k``: the flat offsets of the upper and lower neighbours
    used for the slope of ``h`` (wrapped on a periodic axis, one-sided at a bounded edge) and
    ``1 / span`` (0 across a one-node axis: no slope), as :meth:`GridBayesFilter.cell_variance`."""
    n = shape.shape[0]
    strides = _strides(shape)
    width = 1
    for k in range(n):
        width = max(width, shape[k])
    up = np.zeros((n, width), np.int64)
    down = np.zeros((n, width), np.int64)
    inv_span = np.zeros((n, width))
    for k in range(n):
        mk = shape[k]
        for ik in range(mk):
            if periodic[k]:
                hi = (ik + 1) % mk
                lo = (ik - 1) % mk
                span = 2.0
            else:
                hi = min(ik + 1, mk - 1)
                lo = max(ik - 1, 0)
                span = float(hi - lo)
            if hi != lo:
                up[k, ik] = (hi - ik) * strides[k]
                down[k, ik] = (lo - ik) * strides[k]
                inv_span[k, ik] = 1.0 / span
    return up, down, inv_span


@numba.njit(**_JIT)
def _advance(idx, shape):  # pragma: no cover - compiled
    """The next node's multi-index in C order (an odometer: no division per node)."""
    k = idx.shape[0] - 1
    while k >= 0:
        idx[k] += 1
        if idx[k] < shape[k]:
            return
        idx[k] = 0
        k -= 1


@numba.njit(**_JIT)
def _add_cell_variance(h, i, idx, up, down, inv_span, channels, var):  # pragma: no cover - compiled
    """``var[c] += sum_axes (dh_c)^2 / 12`` at flat node ``i`` (multi-index ``idx``), the slope
    along each axis from :func:`_neighbour_tables`."""
    for k in range(idx.shape[0]):
        ik = idx[k]
        w = inv_span[k, ik]
        if w == 0.0:
            continue
        jp = i + up[k, ik]
        jm = i + down[k, ik]
        for t in range(channels.shape[0]):
            c = channels[t]
            dh = (h[jp, c] - h[jm, c]) * w
            var[c] += dh * dh / 12.0


@numba.njit(**_JIT)
def _slope_along(hc, dv, pre, m, post, up, down, inv_span):  # pragma: no cover - compiled
    """``dv`` = the slope term ``(h[hi] - h[lo]) / (hi - lo)`` of ``hc`` along one axis of the
    ``(pre, m, post)`` view, the neighbours ``up`` / ``down`` (flat offsets) and ``inv_span`` of
    that axis from :func:`_neighbour_tables` (0 where there is no slope). The interior nodes
    (all with ``inv_span`` 1/2) are one contiguous loop across all blocks, the neighbours at
    flat offsets ``+- post``; the two edge rows of each block are then recomputed."""
    N = pre * m * post
    for x in range(N):
        dv[x] = 0.0
    if m < 2:
        return
    lo_x, hi_x = post, N - post
    if m > 2 and hi_x > lo_x:
        w = inv_span[1]
        above = hc[lo_x + post : hi_x + post]
        below = hc[lo_x - post : hi_x - post]
        d = dv[lo_x:hi_x]
        for x in range(hi_x - lo_x):
            d[x] = (above[x] - below[x]) * w
    blk = m * post
    for e in range(2):
        ik = 0 if e == 0 else m - 1
        w = inv_span[ik]
        for a in range(pre):
            for b in range(post):
                x = a * blk + ik * post + b
                dv[x] = (hc[x + up[ik]] - hc[x + down[ik]]) * w if w != 0.0 else 0.0


@numba.njit(**_JIT)
def bayes_update_cell(p, h, shape, periodic, z, r_var, channels):  # pragma: no cover - compiled
    """:func:`bayes_update` with the cell likelihood: channel ``c`` of node ``i`` has variance
    ``S_ic = r_var_c + in-cell variance of h_c`` (``sum_axes (dh_c)^2 / 12``, the slope from the
    neighbouring nodes from :func:`_neighbour_tables`) and
    ``ll_i = -1/2 sum_c ((z_c - h_ic)^2 / S_ic + log(2 pi S_ic))`` (NaN, e.g. a neighbour on a
    vortex core: zero likelihood). ``p``, ``h`` flat in C order over the grid of ``shape``.

    Channel by channel over all cells, each axis's slopes by :func:`_slope_along` (vector
    loops; a per-cell loop gathering six neighbours was four times the point update); one
    logarithm per cell for the log-determinant (the product of the channels' ``2 pi S``,
    folded into the sum whenever it leaves ``(1e-250, 1e250)``)."""
    N = p.shape[0]
    n = shape.shape[0]
    s = np.zeros(N)
    prod = np.ones(N)
    hc = np.empty(N)
    var = np.empty(N)
    dv = np.empty(N)
    up, down, inv_span = _neighbour_tables(shape, periodic)
    for t in range(channels.shape[0]):
        c = channels[t]
        rc, zc = r_var[c], z[c]
        for i in range(N):
            hc[i] = h[i, c]
            var[i] = rc
        pre = 1
        post = N
        for k in range(n):
            m = shape[k]
            post //= m
            _slope_along(hc, dv, pre, m, post, up[k], down[k], inv_span[k])
            for i in range(N):
                var[i] += dv[i] * dv[i] / 12.0
            pre *= m
        out_of_range = 0
        for i in range(N):
            d = zc - hc[i]
            s[i] += d * d / var[i]
            prod[i] *= 2.0 * math.pi * var[i]
            out_of_range += not (1e-250 < prod[i] < 1e250)
        if out_of_range:  # keep the product representable (many channels)
            for i in range(N):
                if not 1e-250 < prod[i] < 1e250:
                    s[i] += math.log(prod[i])
                    prod[i] = 1.0
    q = np.empty(N)
    ll = q
    for i in range(N):
        ll[i] = -0.5 * (s[i] + math.log(prod[i]))
    c = _support_max(p, ll)
    return q, _scale_into(p, ll, c, q), c


@numba.njit(**_JIT)
def cubic_rows(table, a0, h, n, alpha, out, index):  # pragma: no cover - compiled
    """Cubic Lagrange interpolation in ``alpha`` of the rows of ``table`` (nodes ``a0 + h k``,
    ``k = 0..n+1``, ``(n + 2, K)``): ``out[index[j]] = interp(table[:, j])`` (``index`` empty:
    ``out[j]``). The stencil is kept inside the table (as :func:`alpha_table._interpolate`)."""
    s = (alpha - a0) / h
    k = int(math.floor(s))
    if k < 1:
        k = 1
    if k > n - 1:
        k = n - 1
    w = np.empty(4)
    _cubic_weights(s - k, w)
    K = table.shape[1]
    direct = index.shape[0] == 0
    for j in range(K):
        val = (
            w[0] * table[k - 1, j]
            + w[1] * table[k, j]
            + w[2] * table[k + 1, j]
            + w[3] * table[k + 2, j]
        )
        if direct:
            out[j] = val
        else:
            out[index[j]] = val


@numba.njit(**_JIT)
def _axis_operator(m, k, f, w, periodic):  # pragma: no cover - compiled
    """One axis of the forecast, blur(shift(.)), as 4 taps per output node on the consecutive
    sources ``i - k - 2 .. i - k + 1`` (wrapped on a periodic axis; a tap off a bounded axis has
    weight 0): the shift ``s[j] = (1 - f) p[j - k] + f p[j - k - 1]`` (zero outside a bounded
    axis: that mass is lost), then ``out[i] = (1 - 2w) s[i] + w (s[i - 1] + s[i + 1])`` where on
    a bounded axis ``s[i -+ 1]`` past the edge is ``s[i]`` (a blocked move stays)."""
    idx = np.zeros((m, 4), np.int64)
    wt = np.zeros((m, 4))
    g = 1.0 - f
    for i in range(m):
        for t in range(4):
            jj = i - k - 2 + t
            idx[i, t] = jj % m if periodic else min(max(jj, 0), m - 1)
        for t in range(3):
            j = i - 1 + t
            if not periodic and (j < 0 or j >= m):
                j = i  # the blocked move stays
            beta = (1.0 - 2.0 * w) if t == 1 else w
            for r in range(2):
                jj = j - k - r  # source of this term; its tap is jj - (i - k - 2)
                if periodic or 0 <= jj < m:
                    wt[i, jj - (i - k - 2)] += beta * (g if r == 0 else f)
    return idx, wt


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _shift_blur_pass(src, dst, pre, m, post, k, f, w, periodic):  # pragma: no cover - compiled
    """One axis of the forecast (:func:`_axis_operator`) over the ``(pre, m, post)`` view;
    returns the sum of ``dst`` (the last pass's sum is the normalisation, no extra pass).

    The interior nodes ``i`` (taps ``i - k - 2 .. i - k + 1`` inside the axis, the interior's
    weights) read their four sources at fixed flat offsets ``(t - k - 2) post``, so one
    contiguous vector loop over the whole array computes them, across the ``pre`` blocks (loops
    of one block's length -- 15 on the last axis -- vectorised badly). It also writes the other
    nodes from wrong sources; those rows (wrapped taps, a bounded edge's blocked moves: a few
    nodes per block) are then recomputed from :func:`_axis_operator`'s taps."""
    idx, wt = _axis_operator(m, k, f, w, periodic)
    N = pre * m * post
    i_lo = max(k + 2, 0)  # interior: i - k - 2 >= 0 and i - k + 1 <= m - 1
    i_hi = min(m + k - 2, m - 1)
    edge = np.ones(m, np.bool_)
    if i_lo <= i_hi:
        g0, g1, g2, g3 = wt[i_lo, 0], wt[i_lo, 1], wt[i_lo, 2], wt[i_lo, 3]
        for i in range(i_lo, i_hi + 1):
            edge[i] = not (wt[i, 0] == g0 and wt[i, 1] == g1 and wt[i, 2] == g2 and wt[i, 3] == g3)
        o0 = (-k - 2) * post  # flat offsets of the four taps
        x0 = max(0, -o0)
        x1 = min(N, N - (1 - k) * post)
        n_x = x1 - x0
        if n_x > 0:
            s0 = src[x0 + o0 : x1 + o0]
            s1 = src[x0 + o0 + post : x1 + o0 + post]
            s2 = src[x0 + o0 + 2 * post : x1 + o0 + 2 * post]
            s3 = src[x0 + o0 + 3 * post : x1 + o0 + 3 * post]
            d = dst[x0:x1]
            for x in range(n_x):
                d[x] = g0 * s0[x] + g1 * s1[x] + g2 * s2[x] + g3 * s3[x]
    blk = m * post
    for i in range(m):  # each edge node across the blocks, its taps at flat offsets
        if not edge[i]:
            continue
        o0, o1 = (idx[i, 0] - i) * post, (idx[i, 1] - i) * post
        o2, o3 = (idx[i, 2] - i) * post, (idx[i, 3] - i) * post
        w0, w1, w2, w3 = wt[i, 0], wt[i, 1], wt[i, 2], wt[i, 3]
        for a in range(pre):
            for b in range(post):
                # unsigned: the flat indices are in range, and no negative-index wrap is emitted
                y = np.uint64(a * blk + i * post + b)
                dst[y] = (
                    w0 * src[np.uint64(y + o0)]
                    + w1 * src[np.uint64(y + o1)]
                    + w2 * src[np.uint64(y + o2)]
                    + w3 * src[np.uint64(y + o3)]
                )
    total = 0.0
    for x in range(N):
        total += dst[x]
    return total


@numba.njit(**_JIT)
def translate_and_blur(p, shape, k, f, w, periodic):  # pragma: no cover - compiled
    """The forecast of a translating model with a diagonal blur narrower than half a cell,
    every axis in one call: per axis ``i`` a shift by ``k_i + f_i`` cells and the blur
    ``[w_i, 1 - 2 w_i, w_i]`` (on a bounded axis the shift loses the mass moved past the edge,
    and a blur move that would leave the grid is not made; a periodic axis wraps), then
    normalisation. Returns ``(result, before, after)``: the normalised density and the sums
    before and after the axis passes."""
    n = shape.shape[0]
    N = p.shape[0]
    buf_a = np.empty(N)
    buf_b = np.empty(N)
    before = _sum(p)
    after = before
    passes = 0
    for ax in range(n):
        if k[ax] == 0 and f[ax] == 0.0 and w[ax] == 0.0:
            continue
        pre = 1
        for t in range(ax):
            pre *= shape[t]
        post = 1
        for t in range(ax + 1, n):
            post *= shape[t]
        if passes == 0:
            after = _shift_blur_pass(
                p, buf_a, pre, shape[ax], post, k[ax], f[ax], w[ax], periodic[ax]
            )
        elif passes % 2 == 1:
            after = _shift_blur_pass(
                buf_a, buf_b, pre, shape[ax], post, k[ax], f[ax], w[ax], periodic[ax]
            )
        else:
            after = _shift_blur_pass(
                buf_b, buf_a, pre, shape[ax], post, k[ax], f[ax], w[ax], periodic[ax]
            )
        passes += 1
    if passes == 0:
        for i in range(N):
            buf_a[i] = p[i]
        after = before
    src = buf_b if passes > 0 and passes % 2 == 0 else buf_a
    if after > 0.0:
        inv = 1.0 / after
        for i in range(N):
            src[i] *= inv
    return src, before, after


@numba.njit(**_JIT)
def _equal_tailed_interval(x, w, d, period, centre, mass):  # pragma: no cover - compiled
    """Equal-tailed interval of a piecewise-constant density on cells of width ``d``.

    On a periodic axis (``period > 0``) the circle is cut opposite ``centre`` (the circular
    mean) and unrolled first (a rotation of the node order); the bounds are wrapped back.
    """
    m = x.shape[0]
    xs = x.copy()
    ws = w.copy()
    if period > 0.0:
        for i in range(m):
            xs[i] = centre + ((x[i] - centre + 0.5 * period) % period) - 0.5 * period
        k = 0
        for i in range(1, m):
            if xs[i] < xs[k]:
                k = i
        xr = np.empty(m)
        wr = np.empty(m)
        for i in range(m):
            xr[i] = xs[(i + k) % m]
            wr[i] = ws[(i + k) % m]
        xs, ws = xr, wr
    edges = np.empty(m + 1)
    cdf = np.empty(m + 1)
    cdf[0] = 0.0
    for i in range(m):
        edges[i] = xs[i] - 0.5 * d
        cdf[i + 1] = cdf[i] + ws[i]
    edges[m] = xs[m - 1] + 0.5 * d
    last = cdf[m]
    for i in range(m + 1):
        cdf[i] /= last
    q = 0.5 * (1.0 - mass)
    lo = np.interp(q, cdf, edges)
    hi = np.interp(1.0 - q, cdf, edges)
    if period > 0.0:
        lo = (lo + 0.5 * period) % period - 0.5 * period
        hi = (hi + 0.5 * period) % period - 0.5 * period
    return lo, hi


@numba.njit(**_JIT)
def _argmax(p):  # pragma: no cover - compiled
    """The first index of the largest of ``p`` (``p >= 0``; 0 when all are 0 or ``p`` is empty),
    in four independent running maxima (as :func:`_support_max`); ties go to the lowest index."""
    n = p.shape[0]
    b0 = b1 = b2 = b3 = -1.0
    i0 = i1 = i2 = i3 = 0
    n4 = n - n % 4
    for i in range(0, n4, 4):
        if p[i] > b0:
            b0, i0 = p[i], i
        if p[i + 1] > b1:
            b1, i1 = p[i + 1], i + 1
        if p[i + 2] > b2:
            b2, i2 = p[i + 2], i + 2
        if p[i + 3] > b3:
            b3, i3 = p[i + 3], i + 3
    for i in range(n4, n):
        if p[i] > b0:
            b0, i0 = p[i], i
    best, idx = b0, i0
    for b, j in ((b1, i1), (b2, i2), (b3, i3)):
        if b > best or (b == best and j < idx):
            best, idx = b, j
    return idx


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc"})
def _pairwise_marginals(p, shape, poff, pairs):  # pragma: no cover - compiled
    """Every pairwise marginal of ``p`` (flat, C order, ``n >= 2`` axes) into
    ``pairs[poff[t] : poff[t + 1]]``, pair ``t`` in the order ``(0, 1), (0, 2), ..., (n-2, n-1)``,
    C order ``(m_i, m_j)``. Three axes (the common case) take one pass: each last-axis row adds
    into pairs ``(0, 2)`` and ``(1, 2)`` and its sum is pair ``(0, 1)``'s entry; other dimensions
    sum each pair over its ``(pre, m_i, mid, m_j, post)`` view. Multi-dimensional views (not
    flat offsets) let the compiler prove the indices in range and vectorise."""
    n = shape.shape[0]
    if n == 3:
        m0, m1, m2 = shape[0], shape[1], shape[2]
        p3 = p.reshape((m0, m1, m2))
        p01 = pairs[poff[0] : poff[1]].reshape((m0, m1))
        p02 = pairs[poff[1] : poff[2]].reshape((m0, m2))
        p12 = pairs[poff[2] : poff[3]].reshape((m1, m2))
        for x in range(m0):
            for y in range(m1):
                s = 0.0
                for z in range(m2):
                    v = p3[x, y, z]
                    s += v
                    p02[x, z] += v
                    p12[y, z] += v
                p01[x, y] = s
        return
    t = 0
    for i in range(n):
        for j in range(i + 1, n):
            pre = 1
            for r in range(i):
                pre *= shape[r]
            mid = 1
            for r in range(i + 1, j):
                mid *= shape[r]
            post = 1
            for r in range(j + 1, n):
                post *= shape[r]
            mi, mj = shape[i], shape[j]
            p5 = p.reshape((pre, mi, mid, mj, post))
            blk = pairs[poff[t] : poff[t + 1]].reshape((mi, mj))
            for x in range(pre):
                for a in range(mi):
                    for y in range(mid):
                        if post == 1:  # contiguous in b: vectorised
                            for b in range(mj):
                                blk[a, b] += p5[x, a, y, b, 0]
                        else:
                            for b in range(mj):
                                sb = 0.0
                                for z in range(post):
                                    sb += p5[x, a, y, b, z]
                                blk[a, b] += sb
            t += 1


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc"})
def grid_summary(p, shape, nodes, periods, spacing, mass):  # pragma: no cover - compiled
    """MAP node, mean (circular on periodic axes), covariance (plus ``d^2/12``) and equal-tailed
    intervals of the cell probabilities ``p`` (flat, C order, sum 1) in one pass over the grid:
    :meth:`GridBayesFilter.estimate`, compiled. ``nodes`` holds the axes' node coordinates
    concatenated; ``periods[i] <= 0`` marks a bounded axis."""
    n = shape.shape[0]
    off = np.zeros(n + 1, np.int64)
    for i in range(n):
        off[i + 1] = off[i] + shape[i]
    n_pairs = n * (n - 1) // 2
    poff = np.zeros(n_pairs + 1, np.int64)
    t = 0
    for i in range(n):
        for j in range(i + 1, n):
            poff[t + 1] = poff[t] + shape[i] * shape[j]
            t += 1
    marg = np.zeros(off[n])
    pairs = np.zeros(poff[n_pairs])
    N = p.shape[0]
    best_flat = _argmax(p)
    if n == 1:
        for a in range(N):
            marg[a] = p[a]
    if n >= 2:
        _pairwise_marginals(p, shape, poff, pairs)
    t = 0
    for i in range(n):  # the 1-D marginals from the first pair and the first row of pairs
        for j in range(i + 1, n):
            mi, mj = shape[i], shape[j]
            blk = pairs[poff[t] : poff[t + 1]]
            if t == 0:
                for a in range(mi):
                    for b in range(mj):
                        marg[off[i] + a] += blk[a * mj + b]
                        marg[off[j] + b] += blk[a * mj + b]
            elif i == 0:
                for a in range(mi):
                    for b in range(mj):
                        marg[off[j] + b] += blk[a * mj + b]
            t += 1
    mode = np.empty(n)
    rem = best_flat
    for i in range(n - 1, -1, -1):
        mode[i] = nodes[off[i] + rem % shape[i]]
        rem //= shape[i]
    mean = np.empty(n)
    lower = np.empty(n)
    upper = np.empty(n)
    dev = np.empty(off[n])
    for i in range(n):
        x = nodes[off[i] : off[i + 1]]
        w = marg[off[i] : off[i + 1]]
        per = periods[i]
        if per <= 0.0:
            mu = 0.0
            for a in range(shape[i]):
                mu += w[a] * x[a]
            for a in range(shape[i]):
                dev[off[i] + a] = x[a] - mu
        else:
            sn = 0.0
            cs = 0.0
            for a in range(shape[i]):
                ang = x[a] * (2 * np.pi / per)
                sn += w[a] * math.sin(ang)
                cs += w[a] * math.cos(ang)
            mu = math.atan2(sn, cs) * per / (2 * np.pi)
            for a in range(shape[i]):
                dev[off[i] + a] = (x[a] - mu + 0.5 * per) % per - 0.5 * per
        mean[i] = mu
        lower[i], upper[i] = _equal_tailed_interval(x, w, spacing[i], per, mu, mass)
    cov = np.empty((n, n))
    for i in range(n):
        s = 0.0
        for a in range(shape[i]):
            s += marg[off[i] + a] * dev[off[i] + a] ** 2
        cov[i, i] = s + spacing[i] ** 2 / 12.0
    t = 0
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.0
            for a in range(shape[i]):
                row = 0.0
                for b in range(shape[j]):
                    row += pairs[poff[t] + a * shape[j] + b] * dev[off[j] + b]
                s += dev[off[i] + a] * row
            cov[i, j] = s
            cov[j, i] = s
            t += 1
    return mode, mean, cov, lower, upper


@numba.njit(**_JIT)
def predictive_pvalue(p, h, shape, periodic, r_var, z, support):  # pragma: no cover - compiled
    """Posterior predictive p-value of each channel of ``z`` over the grid's support cells.

    ``pv_k = sum_i w_i erfc(|z_k - h_ik| / sqrt(2 S_ik))`` over the cells with
    ``p_i > support * max p`` and a finite prediction, ``w_i = p_i / sum``, and
    ``S_ik = r_var_k + sum_axes (dh_k / 2)^2 / 3`` -- ``r_var`` the (tempered) channel
    variance plus the in-cell variance of a linearised ``h``, its slope the central
    difference between the neighbouring nodes (wrapped on a periodic axis, one-sided at a
    bounded edge; :meth:`GridBayesFilter.cell_variance`). A term that is not finite (a
    neighbour on a vortex core) counts zero. ``p`` and ``h`` flat in C order, ``(N,)`` and
    ``(N, m)``.
    """
    N, m = h.shape
    up, down, inv_span = _neighbour_tables(shape, periodic)
    idx = np.zeros(shape.shape[0], np.int64)
    everyone = np.arange(m)
    pmax = 0.0
    for i in range(N):
        if p[i] > pmax:
            pmax = p[i]
    level = support * pmax
    pv = np.zeros(m)
    var = np.empty(m)
    wsum = 0.0
    for i in range(N):
        if i > 0:
            _advance(idx, shape)
        if not p[i] > level:
            continue
        ok = True
        for c in range(m):
            if not math.isfinite(h[i, c]):
                ok = False
        if not ok:
            continue
        for c in range(m):
            var[c] = 0.0
        _add_cell_variance(h, i, idx, up, down, inv_span, everyone, var)
        wsum += p[i]
        for c in range(m):
            t = math.erfc(abs(z[c] - h[i, c]) / math.sqrt(2.0 * (r_var[c] + var[c])))
            if math.isfinite(t):
                pv[c] += p[i] * t
    if wsum > 0.0:
        for c in range(m):
            pv[c] /= wsum
    return pv
