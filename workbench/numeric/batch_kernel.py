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

The generated Python source is written once (atomically) into a cache
folder, ``$WORKBENCH_CACHE_DIR`` or ``~/.cache/workbench/kernels``, keyed by
its own hash, and compiled with ``numba.njit(cache=True)``, so a process
that finds it compiled loads it in milliseconds.  See docs/numerics.md
("Batched measurement kernels") for why this beats CasADi's C code
generation on this problem.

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

import hashlib
import importlib.util
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from workbench.params import ParameterError

__all__ = ["BatchKernel", "batch_kernel", "LEVELS", "kernel_cache_dir"]

#: Input levels, outermost first.
LEVELS = ("shared", "point", "inner")
_CONST, _SHARED, _POINT, _INNER = -1, 0, 1, 2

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
        level = max([self.level[a] for a in args] + [_CONST])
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
    high = {a: c for a, c in terms.items() if g.level[a] == top}
    low = {a: c for a, c in terms.items() if g.level[a] < top}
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
    """Where each input component goes: ``(level, column)`` per (input index, nonzero)."""

    slots: dict
    n: tuple[int, int, int]


def _layout(f: ca.Function, levels: Mapping[str, str | Sequence[str]]) -> _Layout:
    names = [f.name_in(i) for i in range(f.n_in())]
    unknown = sorted(set(levels) - set(names))
    if unknown:
        raise ParameterError(
            "levels",
            f"levels names inputs {unknown} that {f.name()} does not have (its inputs: {names})",
        )
    slots, count = {}, [0, 0, 0]
    for i, name in enumerate(names):
        nnz = f.nnz_in(i)
        spec = levels.get(name)
        if spec is None:
            raise ParameterError(
                "levels",
                f"levels must give a level for every input of {f.name()}; "
                f"missing {name!r} (levels are {list(LEVELS)})",
            )
        spec = [spec] * nnz if isinstance(spec, str) else list(spec)
        if len(spec) != nnz:
            raise ParameterError(
                "levels",
                f"levels[{name!r}] needs {nnz} entries, one per component (got {len(spec)})",
            )
        for k, s in enumerate(spec):
            if s not in LEVELS:
                raise ParameterError(
                    "levels", f"levels[{name!r}] entries must be in {list(LEVELS)} (got {s!r})"
                )
            lv = LEVELS.index(s)
            slots[(i, k)] = (lv, count[lv])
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


def _live(g: _Graph, outputs: list[int]) -> list[int]:
    seen, stack = set(), list(outputs)
    while stack:
        i = stack.pop()
        if i in seen:
            continue
        seen.add(i)
        stack.extend(g.args[i])
    return sorted(seen)


def _source(g: _Graph, outputs: list[int], live: list[int], fname: str) -> str:
    def ref(i):
        if g.ops[i] == "const":
            return (
                repr(float(g.value[i]))
                if math.isfinite(g.value[i])
                else f"float({str(g.value[i])!r})"
            )
        return f"v{i}"

    blocks = {_SHARED: [], _POINT: [], _INNER: []}
    arrays = {_SHARED: "s[{}]", _POINT: "p[i, {}]", _INNER: "q[i, j, {}]"}
    for i in live:
        op = g.ops[i]
        if op == "const":
            continue
        lv = max(g.level[i], _SHARED)
        if op == "in":
            rhs = arrays[g.level[i]].format(g.column[i])
        else:
            rhs = _SOURCE[op].format(*[ref(a) for a in g.args[i]])
        blocks[lv].append(f"v{i} = {rhs}")
    lines = [
        "import math",
        "import numba",
        "import numpy as np",
        "",
        "",
        "@numba.njit(cache=True, nogil=True, error_model='numpy')",
        f"def {fname}(s, p, q, out):",
        "    n, m = q.shape[0], q.shape[1]",
    ]
    lines += ["    " + ln for ln in blocks[_SHARED]]
    lines += ["    for i in range(n):"]
    lines += ["        " + ln for ln in blocks[_POINT]]
    lines += ["        for j in range(m):"]
    lines += ["            " + ln for ln in blocks[_INNER]]
    lines += [f"            out[i, j, {k}] = {ref(o)}" for k, o in enumerate(outputs)]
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
                counts[LEVELS[max(graph.level[i], _SHARED)]] += 1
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
    live = _live(graph, outputs)
    fname = "evaluate"
    source = _source(graph, outputs, live, fname)
    kernel = _load(source, fname, cache_dir)
    return BatchKernel(function, layout, graph, outputs, source, kernel)
