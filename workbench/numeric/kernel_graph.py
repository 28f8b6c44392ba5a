"""The instruction graph shared by :mod:`~workbench.numeric.batch_kernel` and
:mod:`~workbench.numeric.tensor_kernel`: a CasADi SX Function's instruction list read into an
SSA graph (hash-consing, constant folding), each node labelled with the loop indices it depends
on (a bit mask), transcendental functions of affine arguments split by their addition theorems,
divisions strength-reduced, and the generated source compiled and cached.  See
:mod:`workbench.numeric.batch_kernel` for the method and its accuracy.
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

__all__ = ["LEVELS", "TENSOR_LEVELS", "kernel_cache_dir"]

#: Input levels of :func:`~workbench.numeric.batch_kernel.batch_kernel`, outermost first.
LEVELS = ("shared", "point", "inner")
#: Input levels of :func:`~workbench.numeric.tensor_kernel.tensor_kernel`.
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
    _AFFINE = ("add", "sub", "neg", "twice", "mul", "div")

    def _linear_args(self, i: int) -> list[int]:
        """The arguments :meth:`linear` descends into (same level, through an affine operation)."""
        if self.ops[i] not in self._AFFINE or self.level[i] < _SHARED:
            return []
        return [a for a in self.args[i] if self.level[a] == self.level[i]]

    def linear(self, i: int) -> tuple[dict[int, float], float]:
        """``i = c0 + sum_j c_j atom_j``, descending only through nodes of ``i``'s own level
        (a lower-level node is an atom: its value is computed once at that level).  A loop over
        an explicit stack (an affine chain may be deeper than Python's recursion limit)."""
        stack = [i]
        while stack:
            j = stack[-1]
            if j in self._linear:
                stack.pop()
                continue
            pending = [a for a in self._linear_args(j) if a not in self._linear]
            if pending:
                stack.extend(pending)
                continue
            self._linear[j] = self._linear_of(j)
            stack.pop()
        return self._linear[i]

    def _linear_of(self, i: int) -> tuple[dict[int, float], float]:
        """One step of :meth:`linear`, its arguments' decompositions already known."""
        op, args, top = self.ops[i], self.args[i], self.level[i]
        if op == "const":
            return ({}, self.value[i])
        if op not in self._AFFINE or top < _SHARED:
            return ({i: 1.0}, 0.0)
        parts = [
            self._linear[a]
            if self.level[a] == top
            else ({a: 1.0}, 0.0)
            if self.ops[a] != "const"
            else ({}, self.value[a])
            for a in args
        ]
        consts = [self.value[a] if self.ops[a] == "const" else None for a in args]
        if op == "add":
            return _combine(parts[0], parts[1], 1.0)
        if op == "sub":
            return _combine(parts[0], parts[1], -1.0)
        if op == "neg":
            return _scale(parts[0], -1.0)
        if op == "twice":
            return _scale(parts[0], 2.0)
        if op == "mul" and consts[0] is not None:
            return _scale(parts[1], consts[0])
        if op == "mul" and consts[1] is not None:
            return _scale(parts[0], consts[1])
        if op == "div" and consts[1] is not None:
            return _scale(parts[0], 1.0 / consts[1])
        return ({i: 1.0}, 0.0)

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


def _axes_of(mask: int) -> list[int]:
    return [k for k in range(mask.bit_length()) if mask >> k & 1]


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
