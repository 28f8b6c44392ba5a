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
  singularities (tested on the flow model's measurement function).

:func:`tensor_kernel` compiles the same graph for a *tensor grid* (every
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

import functools
import hashlib
import importlib.util
import math
import operator
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from workbench.params import ParameterError

__all__ = [
    "BatchKernel",
    "LEVELS",
    "TENSOR_LEVELS",
    "TensorKernel",
    "batch_kernel",
    "kernel_cache_dir",
    "tensor_kernel",
]

#: Input levels of :func:`batch_kernel`, outermost first.
LEVELS = ("shared", "point", "inner")
#: Input levels of :func:`tensor_kernel`.
TENSOR_LEVELS = ("shared", "axis")
# A node's level is the set of loop indices it depends on, as a bit mask (constants: -1).
# batch_kernel: a point value depends on the point index i, an inner value on i and j;
# tensor_kernel: axis k is bit k.
_CONST, _SHARED, _POINT, _INNER = -1, 0, 0b01, 0b11
_LEVEL_MASK = {"shared": _SHARED, "point": _POINT, "inner": _INNER}
_LEVEL_NAME = {m: name for name, m in _LEVEL_MASK.items()}

# CasADi op code -> (our name, arity)
_OPS = {
    ca.OP_ADD: ("add", 2),
    ca.OP_SUB: ("sub", 2),
    ca.OP_MUL: ("mul", 2),
    ca.OP_DIV: ("div", 2),
    ca.OP_NEG: ("neg", 1),
    ca.OP_SQ: ("sq", 1),
    ca.OP_INV: ("inv", 1),
    ca.OP_TWICE: ("twice", 1),
    ca.OP_SQRT: ("sqrt", 1),
    ca.OP_SIN: ("sin", 1),
    ca.OP_COS: ("cos", 1),
    ca.OP_TAN: ("tan", 1),
    ca.OP_ASIN: ("asin", 1),
    ca.OP_ACOS: ("acos", 1),
    ca.OP_ATAN: ("atan", 1),
    ca.OP_SINH: ("sinh", 1),
    ca.OP_COSH: ("cosh", 1),
    ca.OP_TANH: ("tanh", 1),
    ca.OP_ASINH: ("asinh", 1),
    ca.OP_ACOSH: ("acosh", 1),
    ca.OP_ATANH: ("atanh", 1),
    ca.OP_EXP: ("exp", 1),
    ca.OP_LOG: ("log", 1),
    ca.OP_EXPM1: ("expm1", 1),
    ca.OP_LOG1P: ("log1p", 1),
    ca.OP_FABS: ("fabs", 1),
    ca.OP_SIGN: ("sign", 1),
    ca.OP_FLOOR: ("floor", 1),
    ca.OP_CEIL: ("ceil", 1),
    ca.OP_ERF: ("erf", 1),
    ca.OP_NOT: ("not", 1),
    ca.OP_POW: ("pow", 2),
    ca.OP_CONSTPOW: ("pow", 2),
    ca.OP_ATAN2: ("atan2", 2),
    ca.OP_HYPOT: ("hypot", 2),
    ca.OP_FMIN: ("fmin", 2),
    ca.OP_FMAX: ("fmax", 2),
    ca.OP_FMOD: ("fmod", 2),
    ca.OP_COPYSIGN: ("copysign", 2),
    ca.OP_LT: ("lt", 2),
    ca.OP_LE: ("le", 2),
    ca.OP_EQ: ("eq", 2),
    ca.OP_NE: ("ne", 2),
    ca.OP_AND: ("and", 2),
    ca.OP_OR: ("or", 2),
    ca.OP_IF_ELSE_ZERO: ("if_else_zero", 2),
}
# our op -> Numba source template; "select" is ours (tanh's overflow-free branch)
_SOURCE = {
    "add": "{0} + {1}",
    "sub": "{0} - {1}",
    "mul": "{0} * {1}",
    "div": "{0} / {1}",
    "neg": "-{0}",
    "sq": "{0} * {0}",
    "inv": "1.0 / {0}",
    "twice": "{0} + {0}",
    "sqrt": "math.sqrt({0})",
    "sin": "math.sin({0})",
    "cos": "math.cos({0})",
    "tan": "math.tan({0})",
    "asin": "math.asin({0})",
    "acos": "math.acos({0})",
    "atan": "math.atan({0})",
    "sinh": "math.sinh({0})",
    "cosh": "math.cosh({0})",
    "tanh": "math.tanh({0})",
    "asinh": "math.asinh({0})",
    "acosh": "math.acosh({0})",
    "atanh": "math.atanh({0})",
    "exp": "math.exp({0})",
    "log": "math.log({0})",
    "expm1": "math.expm1({0})",
    "log1p": "math.log1p({0})",
    "fabs": "abs({0})",
    "sign": "np.sign({0})",
    "floor": "np.floor({0})",
    "ceil": "np.ceil({0})",
    "erf": "math.erf({0})",
    "not": "(1.0 if {0} == 0.0 else 0.0)",
    "pow": "{0} ** {1}",
    "atan2": "math.atan2({0}, {1})",
    "hypot": "math.hypot({0}, {1})",
    "fmin": "np.fmin({0}, {1})",
    "fmax": "np.fmax({0}, {1})",
    "fmod": "math.fmod({0}, {1})",
    "copysign": "math.copysign({0}, {1})",
    "lt": "(1.0 if {0} < {1} else 0.0)",
    "le": "(1.0 if {0} <= {1} else 0.0)",
    "eq": "(1.0 if {0} == {1} else 0.0)",
    "ne": "(1.0 if {0} != {1} else 0.0)",
    "and": "(1.0 if {0} != 0.0 and {1} != 0.0 else 0.0)",
    "or": "(1.0 if {0} != 0.0 or {1} != 0.0 else 0.0)",
    "if_else_zero": "({1} if {0} != 0.0 else 0.0)",
    "select": "({1} if {0} != 0.0 else {2})",
}
_TRANSCENDENTAL = frozenset(
    {
        "sin",
        "cos",
        "tan",
        "asin",
        "acos",
        "atan",
        "sinh",
        "cosh",
        "tanh",
        "asinh",
        "acosh",
        "atanh",
        "exp",
        "log",
        "expm1",
        "log1p",
        "pow",
        "atan2",
        "hypot",
        "erf",
        "sqrt",
    }
)
_SEPARABLE = frozenset({"sin", "cos", "exp", "sinh", "cosh", "tanh"})
_FOLD = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "neg": lambda a: -a,
    "sq": lambda a: a * a,
    "twice": lambda a: a + a,
}


def kernel_cache_dir() -> Path:
    """Folder of the generated kernels: ``$WORKBENCH_CACHE_DIR`` or ``~/.cache/workbench/kernels``."""
    env = os.environ.get("WORKBENCH_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "workbench" / "kernels"


class _Graph:
    """SSA instruction graph with hash-consing, constant folding and levels."""

    def __init__(self) -> None:
        self.ops: list[str] = []
        self.args: list[tuple[int, ...]] = []
        self.value: list[float | None] = []  # constants
        self.level: list[int] = []
        self.column: list[int | None] = []  # inputs: column within their level
        self._memo: dict = {}
        self._linear: dict[int, tuple[dict, float]] = {}

    def _add(self, op, args, value=None, level=_CONST, column=None) -> int:
        key = (
            op,
            args,
            None if value is None else float(value).hex(),
            column,
            level if op == "in" else 0,
        )
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        self.ops.append(op)
        self.args.append(args)
        self.value.append(value)
        self.level.append(level)
        self.column.append(column)
        i = len(self.ops) - 1
        self._memo[key] = i
        return i

    def const(self, v: float) -> int:
        return self._add("const", (), float(v))

    def input(self, level: int, column: int) -> int:
        return self._add("in", (), None, level, column)

    def op(self, name: str, *args: int) -> int:
        vals = [self.value[a] if self.ops[a] == "const" else None for a in args]
        if all(v is not None for v in vals) and name in _FOLD:
            return self.const(_FOLD[name](*vals))
        masks = [self.level[a] for a in args if self.level[a] != _CONST]
        level = _CONST if not masks else functools.reduce(operator.or_, masks)
        return self._add(name, tuple(args), None, level)

    # -- affine decomposition ------------------------------------------------
    def linear(self, i: int) -> tuple[dict[int, float], float]:
        """``i = c0 + sum_j c_j atom_j``, descending only through nodes of ``i``'s own level
        (a lower-level node is an atom: its value is computed once at that level)."""
        hit = self._linear.get(i)
        if hit is not None:
            return hit
        op, args, top = self.ops[i], self.args[i], self.level[i]
        out: tuple[dict, float]
        if op == "const":
            out = ({}, self.value[i])
        elif op in ("add", "sub", "neg", "twice", "mul", "div") and self.level[i] >= _SHARED:
            parts = [
                self.linear(a)
                if self.level[a] == top
                else ({a: 1.0}, 0.0)
                if self.ops[a] != "const"
                else ({}, self.value[a])
                for a in args
            ]
            consts = [self.value[a] if self.ops[a] == "const" else None for a in args]
            if op == "add":
                out = _combine(parts[0], parts[1], 1.0)
            elif op == "sub":
                out = _combine(parts[0], parts[1], -1.0)
            elif op == "neg":
                out = _scale(parts[0], -1.0)
            elif op == "twice":
                out = _scale(parts[0], 2.0)
            elif op == "mul" and consts[0] is not None:
                out = _scale(parts[1], consts[0])
            elif op == "mul" and consts[1] is not None:
                out = _scale(parts[0], consts[1])
            elif op == "div" and consts[1] is not None:
                out = _scale(parts[0], 1.0 / consts[1])
            else:
                out = ({i: 1.0}, 0.0)
        else:
            out = ({i: 1.0}, 0.0)
        self._linear[i] = out
        return out

    def combination(self, terms: dict[int, float], c0: float) -> int:
        """A node for ``c0 + sum c_j atom_j`` (atoms in a canonical order, so equal sums share a node)."""
        acc = None
        for a, c in sorted(terms.items()):
            t = a if c == 1.0 else self.op("mul", self.const(c), a)
            acc = t if acc is None else self.op("add", acc, t)
        if acc is None:
            return self.const(c0)
        return acc if c0 == 0.0 else self.op("add", self.const(c0), acc)


def _combine(p, q, sign):
    terms = dict(p[0])
    for a, c in q[0].items():
        terms[a] = terms.get(a, 0.0) + sign * c
    return {a: c for a, c in terms.items() if c != 0.0}, p[1] + sign * q[1]


def _scale(p, s):
    return {a: c * s for a, c in p[0].items() if c * s != 0.0}, p[1] * s


def _separate(g: _Graph, name: str, arg: int) -> int:
    """``name(arg)`` with the top-level part of an affine ``arg`` split off (see module notes)."""
    top = g.level[arg]
    if name not in _SEPARABLE or top <= _SHARED:
        return g.op(name, arg)
    terms, c0 = g.linear(arg)
    if not terms:
        return g.op(name, arg)
    hi = max(g.level[a] for a in terms)  # = top for nested levels; a tensor axis may not reach it
    high = {a: c for a, c in terms.items() if g.level[a] == hi}
    low = {a: c for a, c in terms.items() if g.level[a] != hi}
    if not high or (not low and c0 == 0.0):
        return g.op(name, arg)
    L, H = g.combination(low, c0), g.combination(high, 0.0)
    if name in ("sin", "cos"):
        sL, cL, sH, cH = g.op("sin", L), g.op("cos", L), g.op("sin", H), g.op("cos", H)
        if name == "sin":
            return g.op("add", g.op("mul", sL, cH), g.op("mul", cL, sH))
        return g.op("sub", g.op("mul", cL, cH), g.op("mul", sL, sH))
    eL, eH = g.op("exp", L), g.op("exp", H)
    u = g.op("mul", eL, eH)  # e^{y}
    if name == "exp":
        return u
    v = g.op("mul", g.op("inv", eL), g.op("inv", eH))  # e^{-y}
    if name in ("cosh", "sinh"):
        return g.op("mul", g.const(0.5), g.op("add" if name == "cosh" else "sub", u, v))
    one = g.const(1.0)
    E, F = g.op("sq", u), g.op("sq", v)
    t_lo = g.op("div", g.op("sub", E, one), g.op("add", E, one))  # y <= 0: E <= 1
    t_hi = g.op("div", g.op("sub", one, F), g.op("add", one, F))  # y > 0: F < 1
    return g.op("select", g.op("le", E, one), t_lo, t_hi)


@dataclass(frozen=True)
class _Layout:
    """Where each input component goes: ``(level mask, column)`` per (input index, nonzero);
    ``n``: components per level (batch_kernel) or ``(n_shared, n_axes)`` (tensor_kernel)."""

    slots: dict
    n: tuple[int, ...]


def _layout(
    f: ca.Function, levels: Mapping[str, str | Sequence[str]], names_of_levels=LEVELS
) -> _Layout:
    """Level masks and columns of every input component: ``names_of_levels`` is
    :data:`LEVELS` (batch_kernel) or :data:`TENSOR_LEVELS` (each ``"axis"`` component is the
    next tensor axis, bit ``k`` of the mask)."""
    names = [f.name_in(i) for i in range(f.n_in())]
    unknown = sorted(set(levels) - set(names))
    if unknown:
        raise ParameterError(
            "levels",
            f"levels names inputs {unknown} that {f.name()} does not have (its inputs: {names})",
        )
    slots, count = {}, [0] * len(names_of_levels)
    for i, name in enumerate(names):
        nnz = f.nnz_in(i)
        spec = levels.get(name)
        if spec is None:
            raise ParameterError(
                "levels",
                f"levels must give a level for every input of {f.name()}; "
                f"missing {name!r} (levels are {list(names_of_levels)})",
            )
        spec = [spec] * nnz if isinstance(spec, str) else list(spec)
        if len(spec) != nnz:
            raise ParameterError(
                "levels",
                f"levels[{name!r}] needs {nnz} entries, one per component (got {len(spec)})",
            )
        for k, s in enumerate(spec):
            if s not in names_of_levels:
                raise ParameterError(
                    "levels",
                    f"levels[{name!r}] entries must be in {list(names_of_levels)} (got {s!r})",
                )
            lv = names_of_levels.index(s)
            mask = 1 << count[lv] if s == "axis" else _LEVEL_MASK[s]
            slots[(i, k)] = (mask, count[lv])
            count[lv] += 1
    return _Layout(slots, tuple(count))


def _build_graph(f: ca.Function, layout: _Layout, separate: bool) -> tuple[_Graph, list[int]]:
    if not f.is_a("SXFunction"):
        raise ParameterError(
            "function",
            f"batch_kernel needs an SX Function (got {f.class_name()} "
            f"{f.name()!r}); build it from casadi.SX symbols or call .expand()",
        )
    g = _Graph()
    work: dict[int, int] = {}
    outputs = [None] * f.nnz_out()
    offsets = np.concatenate([[0], np.cumsum([f.nnz_out(i) for i in range(f.n_out())])]).astype(int)
    for k in range(f.n_instructions()):
        code = f.instruction_id(k)
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if code == ca.OP_CONST:
            work[outs[0]] = g.const(f.instruction_constant(k))
        elif code == ca.OP_INPUT:
            lv, col = layout.slots[(ins[0], ins[1])]
            work[outs[0]] = g.input(lv, col)
        elif code == ca.OP_OUTPUT:
            outputs[offsets[outs[0]] + outs[1]] = work[ins[0]]
        elif code in _OPS:
            name, arity = _OPS[code]
            args = [work[s] for s in ins[:arity]]
            if separate and arity == 1:
                work[outs[0]] = _separate(g, name, args[0])
            else:
                work[outs[0]] = g.op(name, *args)
        else:
            raise ParameterError(
                "function",
                f"batch_kernel cannot compile instruction {k} of "
                f"{f.name()!r} (CasADi op code {code}); supported: the scalar "
                "arithmetic, comparison and elementary functions",
            )
    for j, o in enumerate(outputs):
        if o is None:  # a structurally zero output entry
            outputs[j] = g.const(0.0)
    return g, outputs


def _strength_reduced(g: _Graph, outputs: list[int]) -> tuple[_Graph, list[int]]:
    """A copy of the live graph with the divisions made cheaper (a division costs ~10x a
    product): ``x / c`` by a constant becomes ``x * (1/c)``, and the divisions by one value
    used as a divisor more than once share its reciprocal, ``x / d, y / d -> r = 1/d; x r, y r``
    (each rewrite moves a result by at most an ulp)."""
    live = _live(g, outputs)
    divisor_uses: dict[int, int] = {}
    for i in live:
        if g.ops[i] == "div":
            divisor_uses[g.args[i][1]] = divisor_uses.get(g.args[i][1], 0) + 1
        elif g.ops[i] == "inv":
            divisor_uses[g.args[i][0]] = divisor_uses.get(g.args[i][0], 0) + 1
    h = _Graph()
    new: dict[int, int] = {}
    for i in live:
        op, args = g.ops[i], [new[a] for a in g.args[i]]
        if op == "const":
            new[i] = h.const(g.value[i])
        elif op == "in":
            new[i] = h.input(g.level[i], g.column[i])
        elif op == "div" and g.ops[g.args[i][1]] == "const":
            c = g.value[g.args[i][1]]
            r = 1.0 / c if c != 0.0 else math.inf
            if math.isfinite(r) and r != 0.0 and math.isfinite(c):
                new[i] = h.op("mul", args[0], h.const(r))
            else:  # 1/0, 1/inf, a subnormal's overflowing reciprocal: keep the division
                new[i] = h.op("div", *args)
        elif op == "div" and divisor_uses[g.args[i][1]] > 1:
            new[i] = h.op("mul", args[0], h.op("inv", args[1]))
        else:
            new[i] = h.op(op, *args)
    return h, [new[o] for o in outputs]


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
    memo: dict[int, list | None] = {}

    def coeffs(i):  # list of coefficient nodes (None: exact zero), or None if not polynomial
        if i in memo:
            return memo[i]
        op, args = g.ops[i], g.args[i]
        out = None
        if g.level[i] < 0 or not g.level[i] & bit:
            out = [i]
        elif op == "in":
            out = [None, g.const(1.0)]
        elif op in ("add", "sub", "mul", "neg", "twice", "sq", "div"):
            ps = [coeffs(a) for a in args]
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
        return out

    if not any(g.level[o] >= 0 and g.level[o] & bit for o in outputs):
        return None  # no output depends on t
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


def _live(g: _Graph, outputs: list[int]) -> list[int]:
    seen, stack = set(), list(outputs)
    while stack:
        i = stack.pop()
        if i in seen:
            continue
        seen.add(i)
        stack.extend(g.args[i])
    return sorted(seen)


def _ref(g: _Graph, i: int) -> str:
    if g.ops[i] == "const":
        v = g.value[i]
        return repr(float(v)) if math.isfinite(v) else f"float({str(v)!r})"
    return f"v{i}"


def _rhs(g: _Graph, i: int) -> str:
    return _SOURCE[g.ops[i]].format(*[_ref(g, a) for a in g.args[i]])


def _stores(targets: list[str], values: list[str], nonfinite_to_nan: bool) -> list[str]:
    """Output assignments; ``nonfinite_to_nan``: +-inf written as NaN (``w - w`` is 0 only for
    a finite ``w``: one subtraction and a select, vectorisable)."""
    if not nonfinite_to_nan:
        return [f"{t} = {v}" for t, v in zip(targets, values)]
    lines = []
    for k, (t, v) in enumerate(zip(targets, values)):
        lines += [f"w{k} = {v}", f"{t} = w{k} if w{k} - w{k} == 0.0 else np.nan"]
    return lines


_HEADER = [
    "import math",
    "import numba",
    "import numpy as np",
    "",
    "",
    "@numba.njit(cache=True, nogil=True, error_model='numpy')",
]


def _source(
    g: _Graph, outputs: list[int], live: list[int], fname: str, nonfinite_to_nan: bool = False
) -> str:
    blocks = {_SHARED: [], _POINT: [], _INNER: []}
    arrays = {_SHARED: "s[{}]", _POINT: "p[i, {}]", _INNER: "q[i, j, {}]"}
    for i in live:
        op = g.ops[i]
        if op == "const":
            continue
        lv = max(g.level[i], _SHARED)
        rhs = arrays[g.level[i]].format(g.column[i]) if op == "in" else _rhs(g, i)
        blocks[lv].append(f"v{i} = {rhs}")
    lines = _HEADER + [f"def {fname}(s, p, q, out):", "    n, m = q.shape[0], q.shape[1]"]
    lines += ["    " + ln for ln in blocks[_SHARED]]
    lines += ["    for i in range(n):"]
    lines += ["        " + ln for ln in blocks[_POINT]]
    lines += ["        for j in range(m):"]
    lines += ["            " + ln for ln in blocks[_INNER]]
    stores = _stores(
        [f"out[i, j, {k}]" for k in range(len(outputs))],
        [_ref(g, o) for o in outputs],
        nonfinite_to_nan,
    )
    lines += ["            " + ln for ln in stores]
    return "\n".join(lines) + "\n"


def _axes_of(mask: int) -> list[int]:
    return [k for k in range(mask.bit_length()) if mask >> k & 1]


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


def _load(source: str, fname: str, cache_dir: Path | None):
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    folder = Path(cache_dir) if cache_dir is not None else kernel_cache_dir()
    modname = f"workbench_kernel_{digest}"
    if modname in sys.modules:
        return getattr(sys.modules[modname], fname)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{modname}.py"
        if not path.exists() or path.read_text() != source:
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            os.replace(tmp, path)  # atomic: a concurrent reader sees the old or the new file whole
    except OSError:  # read-only home: compile from a private folder (no cross-process cache)
        folder = Path(tempfile.mkdtemp(prefix="workbench-kernels-"))
        path = folder / f"{modname}.py"
        path.write_text(source)
    spec = importlib.util.spec_from_file_location(modname, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[modname] = module
    return getattr(module, fname)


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
            a = np.ascontiguousarray(a, dtype=float)
            if a.ndim != 1:
                raise ParameterError(
                    "axes", f"axes[{k}] must be a 1-D array of nodes (got shape {a.shape})"
                )
            arrays.append(a)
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
    :func:`batch_kernel` with the same splitting, so the two agree to rounding (tested).

    Parameters
    ----------
    function : casadi.Function
        An SX Function of scalar operations.
    levels : mapping input name -> ``"shared"`` / ``"axis"`` or one per component
    separate, nonfinite_to_nan, cache_dir
        As :func:`batch_kernel`.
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
