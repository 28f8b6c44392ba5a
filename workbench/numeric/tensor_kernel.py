"""A CasADi SX Function compiled for evaluation on tensor grids.

A grid filter whose nodes are a tensor product of per-axis nodes -- a fixed
grid, or a moving one (its axes shifted, a periodic axis wrapped) -- evaluates
its measurement at every node, but most terms of such a function depend on
one or two of the axes only.  :func:`tensor_kernel` compiles the Function's
instruction graph (:mod:`workbench.numeric.kernel_graph`, the one
:func:`~workbench.numeric.batch_kernel.batch_kernel` uses, with the same
splitting of transcendental functions) so that every operation is computed
once per combination of the axes it depends on:

* each node carries the set of axes it depends on (a bit mask); the nodes of
  one mask are evaluated in one loop nest over those axes, and the values a
  nest hands on are stored in a flat table, blocked along its last axis in
  runs of :data:`TABLE_BLOCK` (so the nests without transcendental functions
  are unit-stride loops at constant row offsets, which LLVM vectorises);
* outputs that are polynomials of degree at most
  :data:`MAX_POLYNOMIAL_DEGREE` in the last axis ``t`` are evaluated by
  Horner's rule from coefficients computed on the other axes (the flow's
  ``H`` is quadratic in ``gamma``: 12 operations a node instead of 38);
* divisions by constants and repeated divisors are strength-reduced and a
  non-finite output can be written as NaN, as in ``batch_kernel``.

docs/numerics.md ("The moving grid's H") gives the operation counts,
timings and the floor on the 30 x 30 x 15 moving grid.

Examples
--------
>>> import casadi as ca, numpy as np
>>> x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
>>> f = ca.Function("f", [x, a], [ca.sin(x[0] + a) * x[1]], ["x", "a"], ["y"])
>>> k = tensor_kernel(f, {"x": "axis", "a": "shared"})
>>> u, v = np.array([0.1, 0.2, 0.3]), np.array([2.0, -1.0])
>>> bool(np.allclose(k([0.5], [u, v])[..., 0], np.sin(u[:, None] + 0.5) * v, rtol=1e-14))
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
    _OPS,
    _SHARED,
    _TRANSCENDENTAL,
    TENSOR_LEVELS,
    _axes_of,
    _build_graph,
    _Graph,
    _layout,
    _live,
    _load,
    _ref,
    _rhs,
    _stores,
    _strength_reduced,
)

__all__ = [
    "MAX_POLYNOMIAL_DEGREE",
    "TABLE_BLOCK",
    "TENSOR_LEVELS",
    "TensorKernel",
    "tensor_kernel",
]


#: Highest degree in the last tensor axis that :func:`tensor_kernel` evaluates by Horner's rule.
MAX_POLYNOMIAL_DEGREE = 4


def _polynomial_in_last_axis(
    g: _Graph, outputs: list[int], n_axes: int
) -> tuple[list[int], int] | None:
    """The outputs rewritten as polynomials in the last axis ``t``, ``sum_k c_k t^k`` by Horner's
    rule with coefficients that do not depend on ``t`` (computed on the other axes), and the
    highest degree; None when an output depending on ``t`` is not a polynomial of degree
    <= MAX_POLYNOMIAL_DEGREE in it.

    Exact in exact arithmetic; the expanded form rounds differently (as the flow model's own
    ``[1, g, g^2] @ D`` grid path does)."""
    bit = 1 << (n_axes - 1)
    if not any(g.level[o] >= 0 and g.level[o] & bit for o in outputs):
        return None  # no output depends on t
    memo: dict[int, list | None] = {}  # coefficient nodes (None: exact zero), None: not polynomial

    def coeffs(i):
        return [i] if g.level[i] < 0 or not g.level[i] & bit else memo[i]

    for i in _live(g, outputs):  # in index order: arguments before their users, no recursion
        if g.level[i] < 0 or not g.level[i] & bit:
            continue
        op, out = g.ops[i], None
        if op == "in":
            out = [None, g.const(1.0)]
        elif op in ("add", "sub", "mul", "neg", "twice", "sq", "div"):
            ps = [coeffs(a) for a in g.args[i]]
            if all(p is not None for p in ps):
                if op == "add":
                    out = _padd(g, ps[0], ps[1], 1.0)
                elif op == "sub":
                    out = _padd(g, ps[0], ps[1], -1.0)
                elif op == "neg":
                    out = [None if c is None else g.op("neg", c) for c in ps[0]]
                elif op == "twice":
                    out = [None if c is None else g.op("twice", c) for c in ps[0]]
                elif op in ("mul", "sq"):
                    out = _pmul(g, ps[0], ps[-1])
                elif len(ps[1]) == 1 and ps[1][0] is not None:  # div by a t-free value
                    out = [None if c is None else g.op("div", c, ps[1][0]) for c in ps[0]]
        if out is not None and len(out) - 1 > MAX_POLYNOMIAL_DEGREE:
            out = None
        memo[i] = out
    polys = [coeffs(o) for o in outputs]
    if any(p is None for p in polys):
        return None
    t = next(i for i in range(len(g.ops)) if g.ops[i] == "in" and g.level[i] == bit)
    result = []
    for p in polys:
        acc = None  # Horner: ((c_D t + c_{D-1}) t + ...) t + c_0
        for c in reversed(p):
            if acc is not None:
                acc = g.op("mul", acc, t)
            if c is not None:
                acc = c if acc is None else g.op("add", acc, c)
        result.append(g.const(0.0) if acc is None else acc)
    return result, max(len(p) - 1 for p in polys)


def _padd(g: _Graph, p: list, q: list, sign: float) -> list:
    out = []
    for k in range(max(len(p), len(q))):
        a = p[k] if k < len(p) else None
        b = q[k] if k < len(q) else None
        if b is None:
            out.append(a)
        elif a is None:
            out.append(b if sign > 0 else g.op("neg", b))
        else:
            out.append(g.op("add" if sign > 0 else "sub", a, b))
    return out


def _pmul(g: _Graph, p: list, q: list) -> list:
    out: list = [None] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            if a is None or b is None:
                continue
            t = g.op("mul", a, b)
            out[i + j] = t if out[i + j] is None else g.op("add", out[i + j], t)
    return out


def _tensor_plan(g: _Graph, outputs: list[int], live: list[int], n_axes: int):
    """Group the live nodes by level mask; which nodes each group hands on (its table rows)."""
    full = (1 << n_axes) - 1
    groups: dict[int, list[int]] = {}
    for i in live:
        if g.ops[i] != "const" and g.level[i] > _SHARED:
            groups.setdefault(g.level[i], []).append(i)
    groups.setdefault(full, [])
    exported: dict[int, dict[int, int]] = {m: {} for m in groups}  # mask -> node -> table row

    def export(a: int) -> None:
        m = g.level[a]
        if g.ops[a] != "const" and m > _SHARED and m != full:
            exported[m].setdefault(a, len(exported[m]))

    for m, nodes in groups.items():
        for i in nodes:
            for a in g.args[i]:
                if g.level[a] != m:
                    export(a)
    for o in outputs:
        export(o)
    order = sorted(groups, key=lambda m: (bin(m).count("1"), m))  # subsets before supersets
    return full, groups, exported, order


#: Tables between the nests of :func:`tensor_kernel` are blocked along their last axis in runs of
#: this many values: rows of a block sit at compile-time distances, so LLVM's vectoriser checks
#: one address range per table rather than one per row (it gives up beyond ~128 checks).
TABLE_BLOCK = 32


def _linear_index(axes: list[int]) -> str:
    """C-order linear index of the loop variables of ``axes`` (``"0"`` for none)."""
    if not axes:
        return "0"
    expr = f"i{axes[0]}"
    for k in axes[1:]:
        expr = f"({expr}) * n{k} + i{k}"
    return expr


def _tensor_source(
    g: _Graph,
    outputs: list[int],
    live: list[int],
    n_axes: int,
    fname: str,
    nonfinite_to_nan: bool,
) -> str:
    """One loop nest per level mask over its axes (each value computed once per combination of
    the axes it depends on), flat tables between them; the nest over every axis writes
    ``out[i_0, ..., i_K-1, k]``.

    The table of mask ``m`` (axes ``a_1 < ... < a_d``, ``R`` rows) holds row ``r`` at
    ``((lin(i_a1..i_a(d-1)) * nb_ad + i_ad // B) * R + r) * B + i_ad % B`` with ``B`` =
    :data:`TABLE_BLOCK`; each nest runs its last axis in blocks of ``B``, so the loads of the
    tables sharing that axis and its own stores are unit-stride at constant row offsets."""
    B = TABLE_BLOCK
    full, groups, exported, order = _tensor_plan(g, outputs, live, n_axes)
    axis_args = ", ".join(f"a{k}" for k in range(n_axes))
    lines = _HEADER + [f"def {fname}(s, {axis_args}, out):"]
    lines += [f"    n{k} = a{k}.shape[0]" for k in range(n_axes)]
    lines += [f"    nb{k} = (n{k} + {B - 1}) // {B}" for k in range(n_axes)]
    for i in live:  # shared values: once per call
        if g.ops[i] != "const" and g.level[i] <= _SHARED:
            rhs = f"s[{g.column[i]}]" if g.ops[i] == "in" else _rhs(g, i)
            lines.append(f"    v{i} = {rhs}")
    for m in order:
        if m != full and exported[m]:
            ax = _axes_of(m)
            size = " * ".join(
                [f"n{k}" for k in ax[:-1]] + [f"nb{ax[-1]}", str(len(exported[m]) * B)]
            )
            lines.append(f"    t{m} = np.empty({size})")
    for m in order:
        if m != full and not exported[m]:
            continue
        axes = _axes_of(m)
        h = axes[-1]
        nodes = groups[m]
        foreign = {}  # value of another group -> the loop depth at which it is loaded
        used = [a for i in nodes for a in g.args[i]]
        if m == full:
            used += outputs
        for a in used:
            ma = g.level[a]
            if g.ops[a] != "const" and ma > _SHARED and ma != m:
                foreign[a] = max(axes.index(k) for k in _axes_of(ma))
        inner_tables = sorted({g.level[a] for a, d in foreign.items() if d == len(axes) - 1})
        if m != full:
            inner_tables.append(m)  # its own stores
        for d, k in enumerate(axes[:-1]):
            pad = "    " * (d + 1)
            lines.append(f"{pad}for i{k} in range(n{k}):")
            for a, depth in foreign.items():
                if depth == d:  # a table of outer axes only: one scalar load per outer index
                    ax = _axes_of(g.level[a])
                    rows = len(exported[g.level[a]])
                    idx = (
                        f"(({_linear_index(ax[:-1])}) * nb{ax[-1]} + i{ax[-1]} // {B}) * {rows * B}"
                        f" + {exported[g.level[a]][a] * B} + i{ax[-1]} % {B}"
                    )
                    lines.append(f"{pad}    v{a} = t{g.level[a]}[{idx}]")
        pad = "    " * len(axes)
        lines.append(f"{pad}for ib{h} in range(nb{h}):")
        lines.append(f"{pad}    lo{h} = ib{h} * {B}")
        for t in inner_tables:  # block offsets of the tables read or written per value of h
            ax = _axes_of(t)
            lines.append(
                f"{pad}    o{t} = (({_linear_index(ax[:-1])}) * nb{h} + ib{h}) * "
                f"{len(exported[t]) * B}"
            )
        lines.append(f"{pad}    for j{h} in range(min({B}, n{h} - lo{h})):")
        pad += "        "
        lines.append(f"{pad}i{h} = lo{h} + j{h}")
        for a, depth in foreign.items():
            if depth == len(axes) - 1:
                t = g.level[a]
                lines.append(f"{pad}v{a} = t{t}[o{t} + {exported[t][a] * B} + j{h}]")
        for i in nodes:
            rhs = f"a{axes[0]}[i{axes[0]}]" if g.ops[i] == "in" else _rhs(g, i)
            lines.append(f"{pad}v{i} = {rhs}")
        if m == full:
            idx = ", ".join(f"i{k}" for k in axes)
            targets = [f"out[{idx}, {k}]" for k in range(len(outputs))]
            lines += [
                pad + ln for ln in _stores(targets, [_ref(g, o) for o in outputs], nonfinite_to_nan)
            ]
        else:
            lines += [
                f"{pad}t{m}[o{m} + {row * B} + j{h}] = v{a}" for a, row in exported[m].items()
            ]
    return "\n".join(lines) + "\n"


class TensorKernel:
    """A compiled evaluator of an SX Function on a tensor grid (build with :func:`tensor_kernel`).

    Attributes
    ----------
    function : casadi.Function
    n_shared, n_axes, n_out : int
        Shared input components, tensor axes (one per ``"axis"`` component, in input order)
        and output entries (all outputs' nonzeros, concatenated).
    source : str
        The generated Numba source.
    operations, transcendentals : dict
        Operations (all, and transcendental ones) per evaluation of each loop nest, keyed by
        the axes it runs over (``()``: once per call); ``transcendentals["casadi"]`` is the
        Function's own count per evaluation.
    polynomial_degree : int or None
        Degree in the last axis when the outputs are evaluated by Horner's rule (see
        ``expand_polynomial``), else None.
    """

    def __init__(self, function, layout, graph, outputs, source, kernel, degree=None) -> None:
        self.function = function
        self.polynomial_degree = degree
        self.n_shared, self.n_axes = layout.n
        self.n_out = len(outputs)
        self.source = source
        self._kernel = kernel
        ops: dict[tuple[int, ...], int] = {}
        trans: dict = {}
        for i in _live(graph, outputs):
            if graph.ops[i] in ("const", "in"):
                continue
            key = tuple(_axes_of(max(graph.level[i], _SHARED)))
            ops[key] = ops.get(key, 0) + 1
            if graph.ops[i] in _TRANSCENDENTAL:
                trans[key] = trans.get(key, 0) + 1
        trans["casadi"] = sum(
            1
            for k in range(function.n_instructions())
            if _OPS.get(function.instruction_id(k), ("",))[0] in _TRANSCENDENTAL
        )
        self.operations = dict(sorted(ops.items(), key=lambda kv: (len(kv[0]), kv[0])))
        self.transcendentals = trans

    def operation_count(self, shape: Sequence[int]) -> int:
        """Scalar operations of one call on a grid of ``shape`` (one size per axis)."""
        return sum(n * int(np.prod([shape[k] for k in key])) for key, n in self.operations.items())

    def __call__(self, shared=(), axes=(), out: np.ndarray | None = None) -> np.ndarray:
        """Evaluate on the tensor grid ``axes[0] x ... x axes[K-1]``.

        Parameters
        ----------
        shared : array (n_shared,)
        axes : sequence of K 1-D arrays
            The grid's nodes along each axis (any values: a moved or irregular grid).
        out : array (n_0, ..., n_K-1, n_out), optional
            Float64 C-contiguous array to write into (else a new one).

        Returns
        -------
        numpy.ndarray
            ``(n_0, ..., n_K-1, n_out)``: entry ``[i_0, ..., i_K-1, k]`` is output ``k`` at
            ``(axes[0][i_0], ..., axes[K-1][i_K-1])``.
        """
        s = np.ascontiguousarray(shared, dtype=float).reshape(-1)
        if s.size != self.n_shared:
            raise ParameterError(
                "shared", f"shared must have {self.n_shared} components (got {s.size})"
            )
        if len(axes) != self.n_axes:
            raise ParameterError(
                "axes", f"axes must be {self.n_axes} 1-D arrays, one per axis (got {len(axes)})"
            )
        arrays = []
        for k, a in enumerate(axes):
            a = np.asarray(a, dtype=float)
            if a.ndim != 1:
                raise ParameterError(
                    "axes", f"axes[{k}] must be a 1-D array of nodes (got shape {a.shape})"
                )
            arrays.append(a if a.flags.c_contiguous else np.ascontiguousarray(a))
        return self._evaluate(s, arrays, out)

    def _evaluate(self, s: np.ndarray, arrays: list, out: np.ndarray | None) -> np.ndarray:
        """:meth:`__call__` after its checks of ``shared`` and ``axes`` (float64, C-contiguous,
        1-D, one per axis): for a caller that has made them so itself."""
        shape = tuple(a.size for a in arrays) + (self.n_out,)
        if out is None:
            out = np.empty(shape)
        elif (
            not isinstance(out, np.ndarray)
            or out.shape != shape
            or out.dtype != np.float64
            or not out.flags.c_contiguous
        ):
            raise ParameterError(
                "out",
                f"out must be a C-contiguous float64 array of shape {shape} "
                f"(got {type(out).__name__} {getattr(out, 'shape', '')})",
            )
        self._kernel(s, *arrays, out)
        return out


def tensor_kernel(
    function: ca.Function,
    levels: Mapping[str, str | Sequence[str]],
    *,
    separate: bool = True,
    expand_polynomial: bool = True,
    nonfinite_to_nan: bool = False,
    cache_dir: str | os.PathLike | None = None,
) -> TensorKernel:
    """Compile ``function`` (an SX Function) for evaluation on tensor grids.

    Every input component is ``"shared"`` (one value per call) or an ``"axis"`` (the next
    tensor axis, in input order).  Each operation is computed once per combination of the
    axes it depends on -- a value of ``phi`` alone once per ``phi`` node, not once per grid
    node -- in one loop nest per combination, with tables between the nests; the separation
    of transcendental functions (module notes) puts ``sin(c + phi)``'s sine and cosine of
    ``phi`` on the ``phi`` axis.  The nests without transcendental functions are straight
    loops over contiguous tables, which the compiler vectorises.  The operations are those of
    :func:`~workbench.numeric.batch_kernel.batch_kernel` with the same splitting, so the two
    agree to rounding (tested).

    Parameters
    ----------
    function : casadi.Function
        An SX Function of scalar operations.
    levels : mapping input name -> ``"shared"`` / ``"axis"`` or one per component
    separate, nonfinite_to_nan, cache_dir
        As :func:`~workbench.numeric.batch_kernel.batch_kernel`.
    expand_polynomial : bool
        When every output is a polynomial of degree at most :data:`MAX_POLYNOMIAL_DEGREE` in
        the last axis ``t`` (the flow's ``H`` is quadratic in ``gamma``), compute its
        coefficients on the other axes and evaluate it by Horner's rule on the grid (the
        expanded form rounds differently from the Function's own order, as a matrix product
        ``[1, t, t^2] @ C`` does).

    Returns
    -------
    TensorKernel

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
    >>> f = ca.Function("f", [x, a], [ca.sin(x[0] + a) * x[1]], ["x", "a"], ["y"])
    >>> k = tensor_kernel(f, {"x": "axis", "a": "shared"})
    >>> u, v = np.array([0.1, 0.2, 0.3]), np.array([2.0, -1.0])
    >>> ref = np.sin(u[:, None] + 0.5) * v[None, :]
    >>> bool(np.allclose(k([0.5], [u, v])[..., 0], ref, rtol=1e-14))
    True
    """
    layout = _layout(function, levels, TENSOR_LEVELS)
    if layout.n[1] == 0:
        raise ParameterError("levels", "tensor_kernel needs at least one 'axis' input component")
    graph, outputs = _build_graph(function, layout, separate)
    expanded = _polynomial_in_last_axis(graph, outputs, layout.n[1]) if expand_polynomial else None
    degree = None
    if expanded is not None:
        outputs, degree = expanded
    graph, outputs = _strength_reduced(graph, outputs)
    live = _live(graph, outputs)
    fname = "evaluate_tensor"
    source = _tensor_source(graph, outputs, live, layout.n[1], fname, bool(nonfinite_to_nan))
    kernel = _load(source, fname, cache_dir)
    return TensorKernel(function, layout, graph, outputs, source, kernel, degree)
