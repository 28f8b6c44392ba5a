"""A CasADi SX Function compiled for batched evaluation, its shared inputs hoisted.

Evaluating one small SX Function at many points (the particles of a filter,
the nodes of a moving grid) through CasADi costs its full instruction list
per point, transcendental functions included, even when some inputs are the
same for every point (an angle of attack held over a step).  Most of the
work of such a function then depends on the shared inputs only.
:func:`batch_kernel` reads the Function's instruction list once and builds a
compiled (Numba) loop nest mechanically from it:

* every input component is given a level -- ``"shared"`` (one value per
  call), ``"point"`` (one per point) or ``"inner"`` (several per point: a
  tensor-grid axis, evaluated in the innermost loop) -- and every
  instruction is placed at the outermost level it depends on (loop-invariant
  code motion); identical subexpressions are merged (hash-consing, which
  also removes the repeated subgraphs a formula written per sensor builds);
* a transcendental function of an argument that is *affine* in pieces of
  different levels, ``f(L + c x)`` with ``L`` of a lower level, is split by
  its addition theorem so that only ``f``-values of ``c x`` are evaluated per
  point, once for every instruction that shares that term:
  ``sin(L + H) = sin L cos H + cos L sin H`` (and ``cos``),
  ``exp(L + H) = e^L e^H``, ``cosh``/``sinh`` from ``e^{+-L} e^{+-H}``, and
  ``tanh(y) = (E - 1)/(E + 1)`` with ``E = (e^L e^H)^2 = e^{2y}`` for
  ``E <= 1``, else ``(1 - F)/(1 + F)`` with ``F = e^{-2y}`` (no overflow
  for any ``y``).  These identities are exact; their rounding is that of
  forming the argument ``L + H`` itself (absolute ``~eps max(|L|, |H|)`` in
  the phase of a sine, ``~eps`` in a hyperbolic tangent), so the kernel
  agrees with CasADi's own evaluation to ~1e-13 relative away from
  singularities (tested on the flow model's measurement function);
* the points are processed in blocks of :data:`POINT_BLOCK`, the
  point-level instructions in phases -- arithmetic, then the library calls
  it feeds (``sin``, ``exp``, ...), then the arithmetic after them -- one
  loop over the block each, with a small block table between phases: the
  arithmetic phases are straight unit-stride loops the compiler vectorises
  (AVX2), which a loop with a libm call inside never is (the flow's ``H``:
  3 calls and ~480 arithmetic operations a point, 2x faster so).

:func:`workbench.numeric.tensor_kernel.tensor_kernel` compiles the same
graph (:mod:`workbench.numeric.kernel_graph`) for a *tensor grid* (every
non-shared input component is an axis): an operation depends on a set of
axes (a bit mask) and is computed once per combination of them, one loop
nest per combination with tables in between, so a term of ``phi`` alone
costs one evaluation per ``phi`` node, not one per grid node.  Outputs that
are polynomials of low degree in the last axis are evaluated by Horner's
rule from coefficients computed on the other axes.  Both compilers replace
a division by a constant by a product with its reciprocal and share one
reciprocal among the divisions by the same value (each within an ulp).

The generated Python source is written once (atomically) into a cache
folder, ``$WORKBENCH_CACHE_DIR`` or ``~/.cache/workbench/kernels``, keyed by
its own hash, and compiled with ``numba.njit(cache=True)``, so a process
that finds it compiled loads it in milliseconds.  See docs/numerics.md
("The moving grid's H: a tensor-grid kernel") for the operation counts,
timings and the floor.

Examples
--------
>>> import casadi as ca, numpy as np
>>> x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
>>> f = ca.Function("f", [x, a], [ca.sin(x[0] + a) * x[1]], ["x", "a"], ["y"])
>>> k = batch_kernel(f, {"x": ("point", "point"), "a": "shared"})
>>> X = np.array([[0.1, 2.0], [0.3, -1.0]])
>>> bool(np.allclose(k(shared=[0.5], points=X)[:, 0], np.sin(X[:, 0] + 0.5) * X[:, 1], rtol=1e-14))
True
"""

from __future__ import annotations

import os
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from workbench.params import ParameterError

from .kernel_graph import (
    _HEADER,
    _INNER,
    _LEVEL_NAME,
    _OPS,
    _POINT,
    _SHARED,
    _TRANSCENDENTAL,
    LEVELS,
    _build_graph,
    _Graph,
    _layout,
    _live,
    _load,
    _ref,
    _rhs,
    _stores,
    _strength_reduced,
    kernel_cache_dir,
)

__all__ = ["BatchKernel", "LEVELS", "POINT_BLOCK", "batch_kernel", "kernel_cache_dir"]


#: Points are processed in blocks of this many: the point-level operations run in one loop per
#: phase over a block, the values crossing phases in a block table at compile-time row distances.
POINT_BLOCK = 32


#: Operations evaluated by a library call that the compiler does not vectorise (``sqrt`` is an
#: instruction).
_CALLS = _TRANSCENDENTAL - {"sqrt"}


def _phases(g: _Graph, live: list[int]) -> dict[int, int]:
    """Phase of each point-level node: ``2 k`` for arithmetic after ``k`` transcendental calls
    on its longest path, ``2 k - 1`` for the ``k``-th call.  A phase of arithmetic only is a
    straight loop over the block that the compiler vectorises; the calls (libm, not vectorised)
    get loops of their own."""
    phase: dict[int, int] = {}
    for i in live:
        if g.level[i] != _POINT or g.ops[i] == "const":
            continue
        d = max([phase[a] for a in g.args[i] if a in phase] + [0])
        if g.ops[i] in _CALLS:
            phase[i] = d + 1 if d % 2 == 0 else d + 2  # the next call phase
        else:
            phase[i] = d if d % 2 == 0 else d + 1  # the arithmetic phase after it
    return phase


def _source(
    g: _Graph, outputs: list[int], live: list[int], fname: str, nonfinite_to_nan: bool = False
) -> str:
    """Shared values once; the point-level nodes in blocks of :data:`POINT_BLOCK` points, one
    loop per phase (:func:`_phases`) with a block table ``t[row * B + jj]`` between phases;
    then per point the inner loop, which writes ``out[i, j, k]``."""
    B = POINT_BLOCK
    phase = _phases(g, live)
    n_phases = max(phase.values(), default=-1) + 1
    exported: dict[int, int] = {}  # point node read by a later phase or the inner level -> row
    for i in live:
        if g.ops[i] == "const":
            continue
        for a in g.args[i]:
            if a in phase and (i not in phase or phase[i] != phase[a]):
                exported.setdefault(a, len(exported))
    for o in outputs:
        if o in phase:
            exported.setdefault(o, len(exported))
    lines = _HEADER + [f"def {fname}(s, p, q, out):", "    n, m = q.shape[0], q.shape[1]"]
    for i in live:
        if g.ops[i] != "const" and g.level[i] <= _SHARED:
            rhs = f"s[{g.column[i]}]" if g.ops[i] == "in" else _rhs(g, i)
            lines.append(f"    v{i} = {rhs}")
    lines.append(f"    t = np.empty({max(len(exported), 1) * B})")
    lines.append(f"    for ib in range((n + {B - 1}) // {B}):")
    lines.append(f"        lo = ib * {B}")
    lines.append(f"        nb = min({B}, n - lo)")
    for ph in range(n_phases):
        nodes = [i for i in live if phase.get(i) == ph]
        if not nodes:
            continue
        lines.append("        for jj in range(nb):")
        body = ["i = lo + jj"]
        reads = sorted({a for i in nodes for a in g.args[i] if a in phase and phase[a] != ph})
        body += [f"v{a} = t[{exported[a] * B} + jj]" for a in reads]
        for i in nodes:
            rhs = f"p[i, {g.column[i]}]" if g.ops[i] == "in" else _rhs(g, i)
            body.append(f"v{i} = {rhs}")
        body += [f"t[{exported[i] * B} + jj] = v{i}" for i in nodes if i in exported]
        lines += ["            " + ln for ln in body]
    inner = [i for i in live if g.ops[i] != "const" and g.level[i] == _INNER]
    reads = sorted(
        {a for i in inner for a in g.args[i] if a in phase} | {o for o in outputs if o in phase}
    )
    lines.append("        for jj in range(nb):")
    lines.append("            i = lo + jj")
    lines += [f"            v{a} = t[{exported[a] * B} + jj]" for a in reads]
    lines.append("            for j in range(m):")
    for i in inner:
        rhs = f"q[i, j, {g.column[i]}]" if g.ops[i] == "in" else _rhs(g, i)
        lines.append(f"                v{i} = {rhs}")
    stores = _stores(
        [f"out[i, j, {k}]" for k in range(len(outputs))],
        [_ref(g, o) for o in outputs],
        nonfinite_to_nan,
    )
    lines += ["                " + ln for ln in stores]
    return "\n".join(lines) + "\n"


class BatchKernel:
    """A compiled batched evaluator of an SX Function (build with :func:`batch_kernel`).

    Attributes
    ----------
    function : casadi.Function
        The Function it evaluates.
    n_shared, n_point, n_inner : int
        Input components at each level (columns of ``shared``, ``points``, ``inner``).
    n_out : int
        Output entries (all outputs' nonzeros, concatenated in order).
    source : str
        The generated Numba source.
    transcendentals : dict
        Transcendental operations per call (``"shared"``), per point and per inner value,
        after hoisting and separation; ``"casadi"`` is the Function's own count per evaluation.
    """

    def __init__(self, function, layout, graph, outputs, source, kernel) -> None:
        self.function = function
        self._layout = layout
        self.n_shared, self.n_point, self.n_inner = layout.n
        self.n_out = len(outputs)
        self.source = source
        self._kernel = kernel
        live = _live(graph, outputs)
        counts = {"shared": 0, "point": 0, "inner": 0}
        for i in live:
            if graph.ops[i] in _TRANSCENDENTAL:
                counts[_LEVEL_NAME[max(graph.level[i], _SHARED)]] += 1
        counts["casadi"] = sum(
            1
            for k in range(function.n_instructions())
            if _OPS.get(function.instruction_id(k), ("",))[0] in _TRANSCENDENTAL
        )
        self.transcendentals = counts
        self.n_operations = len(live)

    def __call__(self, shared=(), points=None, inner=None) -> np.ndarray:
        """Evaluate at ``points`` (N, n_point) and, per point, at ``inner`` values.

        Parameters
        ----------
        shared : array (n_shared,)
            The shared inputs' components.
        points : array (N, n_point)
        inner : array (M, n_inner) or (N, M, n_inner), optional
            Inner values: the same M for every point, or M per point. Required when
            ``n_inner > 0``.

        Returns
        -------
        numpy.ndarray
            ``(N, M, n_out)`` with ``inner``, else ``(N, n_out)``.
        """
        s = np.ascontiguousarray(np.asarray(shared, float).reshape(-1))
        if s.size != self.n_shared:
            raise ParameterError(
                "shared", f"shared must have {self.n_shared} components (got {s.size})"
            )
        p = np.ascontiguousarray(
            np.asarray(points, float).reshape(-1, self.n_point)
            if self.n_point
            else np.zeros((1 if points is None else len(points), 0))
        )
        n = p.shape[0]
        if inner is None:
            if self.n_inner:
                raise ParameterError(
                    "inner", f"inner values are required ({self.n_inner} per point)"
                )
            q = np.zeros((n, 1, 0))
        else:
            q = np.asarray(inner, float)
            if q.ndim == 2:
                q = np.broadcast_to(q, (n,) + q.shape)
            if q.ndim != 3 or q.shape[0] != n or q.shape[2] != self.n_inner:
                raise ParameterError(
                    "inner",
                    f"inner must be (M, {self.n_inner}) or (N={n}, M, "
                    f"{self.n_inner}) (got shape {np.shape(inner)})",
                )
            q = np.ascontiguousarray(q)
        out = np.empty((n, q.shape[1], self.n_out))
        self._kernel(s, p, q, out)
        return out if inner is not None else out[:, 0, :]


def batch_kernel(
    function: ca.Function,
    levels: Mapping[str, str | Sequence[str]],
    *,
    separate: bool = True,
    nonfinite_to_nan: bool = False,
    cache_dir: str | os.PathLike | None = None,
) -> BatchKernel:
    """Compile ``function`` (an SX Function) for batched evaluation.

    Parameters
    ----------
    function : casadi.Function
        An SX Function (``MX`` Functions: ``.expand()`` first) of scalar operations.
    levels : mapping input name -> level or one level per component
        ``"shared"``, ``"point"`` or ``"inner"`` (see the module notes); every input needs one.
    separate : bool
        Split transcendental functions of affine arguments by their addition theorems
        (module notes); ``False`` keeps CasADi's operations (hoisting and merging only).
    nonfinite_to_nan : bool
        Write an infinite output as NaN (inside the kernel: a measurement model's "undefined").
    cache_dir : path, optional
        Where the generated source and Numba's cache go (default :func:`kernel_cache_dir`).

    Returns
    -------
    BatchKernel

    Raises
    ------
    ParameterError
        For a non-SX Function, an unsupported operation or a bad ``levels`` mapping.
    """
    layout = _layout(function, levels)
    graph, outputs = _build_graph(function, layout, separate)
    graph, outputs = _strength_reduced(graph, outputs)
    live = _live(graph, outputs)
    fname = "evaluate"
    source = _source(graph, outputs, live, fname, bool(nonfinite_to_nan))
    kernel = _load(source, fname, cache_dir)
    return BatchKernel(function, layout, graph, outputs, source, kernel)
