"""Parameter parsing and validation: one error type, one message style.

Problem and model parameters are frozen dataclasses whose field names are the
dissertation's symbols. :func:`from_mapping` builds one from a JSON object
(type-checked, unknown keys rejected) and the ``check_*`` helpers validate
ranges in ``__post_init__``. Every failure is a :class:`ParameterError`
naming the key, echoing the value and stating the valid range, e.g.::

    sigma_s must be > 0 (got -1.0); sigma_s is the std of ln s (Table 3.2)
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np

__all__ = [
    "ParameterError",
    "from_mapping",
    "to_dict",
    "replace",
    "check_size",
    "check_positive",
    "check_nonnegative",
    "check_range",
    "check_probability",
    "check_int",
    "check_finite",
    "check_spd",
    "check_choice",
    "check_increasing",
    "check_vector",
]


class ParameterError(ValueError):
    """A parameter is missing, unknown, of the wrong type or out of range.

    Attributes
    ----------
    key : str
        Parameter name (dotted for nested keys, e.g. ``truth.phi0``).
    value : object
        The offending value (``None`` when the key itself is the problem).
    """

    def __init__(self, key: str, message: str, value: Any = None):
        self.key = key
        self.value = value
        super().__init__(message)


def _fmt(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        digits = len(str(abs(value))) if abs(value) < 10**4000 else None  # str() has a cap
        size = f"{digits} digits" if digits else "more than 4000 digits"
        return f"{'-' if value < 0 else ''}10**{(digits or 4001) - 1}-ish (an integer of {size})"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, np.ndarray):  # one line, whatever its length
        return " ".join(np.array2string(value, precision=6, threshold=20).split())
    return repr(value)


def _msg(
    name: str, requirement: str, value: Any, what: str, *, got: str | None = None, verb: str = "be"
) -> str:
    text = f"{name} must {verb} {requirement} (got {_fmt(value) if got is None else got})"
    if what:
        text += f"; {name} is {what}"
    return text


def _as_real(name: str, value: Any, what: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ParameterError(name, _msg(name, "a real number", value, what), value)
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range, e.g. 10**400
        raise ParameterError(name, _msg(name, "a finite real number", value, what), value) from None


def check_finite(name: str, value: Any, *, what: str = "") -> Any:
    """Return ``value`` as float (scalar) or float array; raise unless finite everywhere.

    Examples
    --------
    >>> check_finite("x", [1, 2.5])
    array([1. , 2.5])
    >>> check_finite("x", float("nan"))
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: x must be finite (got nan)
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            name, _msg(name, "a number or an array of numbers", value, what), value
        ) from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, _msg(name, "finite", value, what), value)
    return float(arr) if arr.ndim == 0 and not isinstance(value, np.ndarray) else arr


def check_positive(name: str, value: Any, *, what: str = "") -> float:
    """Return ``float(value)``; raise unless it is a finite real number > 0.

    Examples
    --------
    >>> check_positive("K2", 2)
    2.0
    >>> check_positive("K2", -1.0, what="the square of the heading natural frequency")
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: K2 must be > 0 and finite (got -1.0); K2 is the square of the heading natural frequency
    """
    x = _as_real(name, value, what)
    if not (math.isfinite(x) and x > 0):
        raise ParameterError(name, _msg(name, "> 0 and finite", value, what), value)
    return x


def check_nonnegative(name: str, value: Any, *, what: str = "") -> float:
    """Return ``float(value)``; raise unless it is a finite real number >= 0."""
    x = _as_real(name, value, what)
    if not (math.isfinite(x) and x >= 0):
        raise ParameterError(name, _msg(name, ">= 0 and finite", value, what), value)
    return x


def check_range(
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_inclusive: bool = True,
    hi_inclusive: bool = True,
    what: str = "",
) -> float:
    """Return ``float(value)``; raise unless ``lo <= value <= hi`` (bounds optional).

    Examples
    --------
    >>> check_range("alpha", 0.25, -0.5, 0.5)
    0.25
    >>> check_range("dt", 0.0, 0.0, None, lo_inclusive=False)
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: dt must be > 0 and finite (got 0.0)
    """
    x = _as_real(name, value, what)
    ok = math.isfinite(x)
    if lo is not None:
        ok = ok and (x >= lo if lo_inclusive else x > lo)
    if hi is not None:
        ok = ok and (x <= hi if hi_inclusive else x < hi)
    if not ok:
        left = "" if lo is None else ("[" if lo_inclusive else "(") + f"{lo:g}"
        right = "" if hi is None else f"{hi:g}" + ("]" if hi_inclusive else ")")
        if lo is None and hi is None:
            req = "a real number"
        elif lo is None:
            req = f"{'<=' if hi_inclusive else '<'} {hi:g}"
        elif hi is None:
            req = f"{'>=' if lo_inclusive else '>'} {lo:g}"
        else:
            req = f"in {left}, {right}"
        raise ParameterError(name, _msg(name, req + " and finite", value, what), value)
    return x


def check_probability(name: str, value: Any, *, what: str = "") -> float:
    """Return ``float(value)``; raise unless it is in [0, 1]."""
    return check_range(name, value, 0.0, 1.0, what=what)


def check_int(
    name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None, what: str = ""
) -> int:
    """Return ``int(value)``; raise unless it is an integer within ``[minimum, maximum]``.

    Booleans and floats are refused (``2.0`` is not an integer count).

    Examples
    --------
    >>> check_int("n_particles", 500, minimum=1)
    500
    >>> check_int("n_particles", 0, minimum=1)
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: n_particles must be >= 1 (got 0)
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, _msg(name, "an integer", value, what), value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        if maximum is None:
            req = f">= {minimum}"
        elif minimum is None:
            req = f"<= {maximum}"
        else:
            req = f"an integer in [{minimum}, {maximum}]"
        raise ParameterError(name, _msg(name, req, value, what), value)
    return int(value)


def check_vector(
    name: str, value: Any, *, size: int | None = None, positive: bool = False, what: str = ""
) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array; raise on a wrong length or entry.

    Parameters
    ----------
    name, value : str, array_like
        The argument's name (for the message) and value; a scalar is a vector
        of length 1, a column or row matrix is flattened.
    size : int, optional
        Required length.
    positive : bool
        Require every entry > 0.
    what : str
        What the argument is, appended to the message.

    Examples
    --------
    >>> check_vector("x0", [[0.1], [0.2]], size=2)
    array([0.1, 0.2])
    >>> check_vector("weights", [1.0, 0.0], positive=True)
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: weights must have every entry > 0 (got [1.0, 0.0])
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, _msg(name, "a vector of numbers", value, what), value) from None
    if arr.ndim > 2 or (arr.ndim == 2 and min(arr.shape) > 1):
        raise ParameterError(
            name, _msg(name, "a vector", value, what, got=f"shape {arr.shape}"), value
        )
    arr = arr.reshape(-1)
    if size is not None and arr.size != size:
        raise ParameterError(
            name,
            _msg(name, f"a vector of length {size}", value, what, got=f"length {arr.size}"),
            value,
        )
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, _msg(name, "finite", arr.tolist(), what), value)
    if positive and np.any(arr <= 0):
        raise ParameterError(
            name, _msg(name, "every entry > 0", arr.tolist(), what, verb="have"), value
        )
    return arr


def check_spd(
    name: str, value: Any, *, size: int | None = None, diagonal: bool = False, what: str = ""
) -> np.ndarray:
    """Return ``value`` as a symmetric positive-definite float matrix; raise otherwise.

    Parameters
    ----------
    name, value : str, array_like
        The argument's name and value.
    size : int, optional
        Required dimension ``size x size``.
    diagonal : bool
        Also accept a scalar or a 1-D array, read as a diagonal matrix
        (``R = R_p`` or ``R = diag(R_1 ... R_m)``).
    what : str
        What the matrix is, appended to the message.

    Returns
    -------
    numpy.ndarray
        The matrix, symmetrised as ``(A + A^T) / 2`` (it passed a symmetry
        test to round-off).

    Examples
    --------
    >>> check_spd("R", [2.0, 3.0], diagonal=True)
    array([[2., 0.],
           [0., 3.]])
    >>> check_spd("P0", [[1.0, 2.0], [2.0, 1.0]])
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: P0 must be positive definite (smallest eigenvalue -1 <= 0) (got [[1.0, 2.0], [2.0, 1.0]])
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            name, _msg(name, "a square matrix of numbers", value, what), value
        ) from None
    if diagonal and a.ndim == 0:
        a = a.reshape(1, 1)
    elif diagonal and a.ndim == 1:
        a = np.diag(a)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise ParameterError(name, _msg(name, "a non-empty square matrix", value, what), value)
    if size is not None and a.shape[0] != size:
        raise ParameterError(
            name, _msg(name, f"{size}x{size}", value, what, got=f"{a.shape[0]}x{a.shape[1]}"), value
        )
    if not np.all(np.isfinite(a)):
        raise ParameterError(name, _msg(name, "finite", value, what), value)
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-14 * max(1.0, np.abs(a).max())):
        raise ParameterError(name, _msg(name, "symmetric", value, what), value)
    lam_min = float(np.linalg.eigvalsh(a).min())
    if lam_min <= 0:
        raise ParameterError(
            name,
            _msg(name, f"positive definite (smallest eigenvalue {lam_min:.3g} <= 0)", value, what),
            value,
        )
    return 0.5 * (a + a.T)


def check_choice(name: str, value: Any, options: Sequence[Any], *, what: str = "") -> Any:
    """Return ``value``; raise unless it is one of ``options`` (listed in the message).

    Examples
    --------
    >>> check_choice("method", "ukf", ("grid", "ukf"))
    'ukf'
    >>> check_choice("method", "pf", ("grid", "ukf"))
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: method must be one of 'grid', 'ukf' (got 'pf')
    """
    try:
        ok = value in options
    except TypeError:  # unhashable value against a set/dict of options
        ok = False
    if not ok:
        listed = ", ".join(repr(o) for o in options)
        raise ParameterError(name, _msg(name, f"one of {listed}", value, what), value)
    return value


def check_increasing(
    name: str, values: Sequence[float], *, strict: bool = True, what: str = ""
) -> np.ndarray:
    """Return ``values`` as a float array; raise unless (strictly) increasing and finite."""
    arr = np.asarray(check_finite(name, values, what=what), dtype=float)
    d = np.diff(arr)
    if np.any(d <= 0 if strict else d < 0):
        req = "strictly increasing" if strict else "non-decreasing"
        raise ParameterError(name, _msg(name, req, list(values), what), values)
    return arr


def _amount(x: float, unit: str) -> str:
    try:
        x = float(x)
    except OverflowError:  # an exact integer estimate beyond the float range
        return f">1e+308{' ' + unit if unit else ''}"
    if unit == "B":
        for k, u in ((2**40, "TiB"), (2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB")):
            if x >= k:
                return f"{x:.3g} B ({x / k:.3g} {u})"
        return f"{x:.3g} B"
    return f"{x:.3g}{' ' + unit if unit else ''}"


def check_size(
    name: str, need: float, limit: float, *, limit_name: str = "", unit: str = "", what: str = ""
) -> float:
    """Raise unless an estimated work or memory size ``need`` is at most ``limit``.

    Compute ``need`` with Python integers or floats (``math.prod`` of ints
    never overflows), never with fixed-width numpy integers, and check it
    *before* allocating.  The message states the estimate and the budget.

    Parameters
    ----------
    name : str
        The parameter(s) the estimate comes from, as the user wrote them
        (``"n_phi x n_y_v"``); the error's key is the first of them.
    need, limit : float
        Estimate and budget.
    limit_name : str
        The parameter or constant holding the budget (``max_memory_bytes``).
    unit : str
        ``"B"`` (bytes, shown in KiB ... TiB) or a plain unit (``"cells"``).
    what : str
        What the estimate counts and how to fix it.

    Examples
    --------
    >>> check_size("n", 10, 100, unit="cells")
    10
    >>> check_size("n_phi x n_y_v", 10**10 * 8, 2e9, limit_name="max_memory_bytes", unit="B")
    Traceback (most recent call last):
        ...
    workbench.params.ParameterError: n_phi x n_y_v needs about 8e+10 B (74.5 GiB), above max_memory_bytes = 2e+09 B (1.86 GiB)
    """
    if not need <= limit:
        key = name.split(" ")[0]
        text = (
            f"{name} needs about {_amount(need, unit)}, above "
            f"{limit_name + ' = ' if limit_name else 'the limit '}{_amount(limit, unit)}"
        )
        if what:
            text += f"; {what}"
        raise ParameterError(key, text, need)
    return need


# --------------------------------------------------------------------------
# Building dataclasses from JSON-like mappings
# --------------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list, each entry {_type_name(args[0])}"
        return "a list of exactly: " + ", ".join(_type_name(a) for a in args)
    if dataclasses.is_dataclass(tp):
        keys = ", ".join(f.name for f in dataclasses.fields(tp))
        return f"an object with keys {keys}"
    if tp is type(None):
        return "null"
    return {float: "a number", int: "an integer", bool: "true/false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(key: str, value: Any, tp: Any) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(key, value, arg)
            except ParameterError as exc:
                errors.append(exc)
        raise ParameterError(key, f"{key} must be {_type_name(tp)} (got {_fmt(value)})", value)
    if origin is Literal:
        check_choice(key, value, get_args(tp))
        return value
    if origin is tuple:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            raise ParameterError(key, f"{key} must be {_type_name(tp)} (got {_fmt(value)})", value)
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ParameterError(
                key, f"{key} must have {len(args)} entries (got {len(value)})", value
            )
        return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ParameterError(key, f"{key} must be {_type_name(tp)} (got {_fmt(value)})", value)
        return from_mapping(tp, value, prefix=key + ".")
    if tp is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(key, f"{key} must be true or false (got {_fmt(value)})", value)
        return bool(value)
    if tp is int:
        if isinstance(value, (bool, np.bool_)):
            raise ParameterError(key, f"{key} must be an integer (got {_fmt(value)})", value)
        if isinstance(value, (int, np.integer)):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ParameterError(key, f"{key} must be an integer (got {_fmt(value)})", value)
    if tp is float:
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)
        ):
            raise ParameterError(key, f"{key} must be a number (got {_fmt(value)})", value)
        try:
            x = float(value)
        except OverflowError:  # an int beyond the float range, e.g. 10**400
            raise ParameterError(
                key, f"{key} must be a finite number (got {_fmt(value)})", value
            ) from None
        if math.isnan(x):
            raise ParameterError(key, f"{key} must be a number, not NaN", value)
        return x
    if tp is str:
        if not isinstance(value, str):
            raise ParameterError(key, f"{key} must be a string (got {_fmt(value)})", value)
        return value
    if isinstance(value, tp):
        return value
    raise ParameterError(key, f"{key} must be {_type_name(tp)} (got {_fmt(value)})", value)


def from_mapping(cls: type, mapping: Mapping[str, Any] | None, *, prefix: str = ""):
    """Build the frozen dataclass ``cls`` from a JSON-like mapping.

    Keys absent from ``mapping`` keep their defaults. Unknown keys, wrong
    types and (through ``cls.__post_init__``) out-of-range values raise
    :class:`ParameterError` naming the (dotted) key.

    Parameters
    ----------
    cls : type
        A dataclass type.
    mapping : Mapping or None
        JSON object; ``None`` means all defaults.
    prefix : str
        Dotted prefix for nested keys in messages.

    Returns
    -------
    cls instance
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    mapping = {} if mapping is None else mapping
    if not isinstance(mapping, Mapping):
        raise ParameterError(
            prefix.rstrip(".") or "params",
            f"{prefix.rstrip('.') or 'params'} must be a JSON object (got {_fmt(mapping)})",
            mapping,
        )
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in mapping if k not in fields]
    if unknown:
        valid = ", ".join(sorted(fields))
        k = unknown[0]
        raise ParameterError(
            prefix + str(k), f"unknown parameter {prefix + str(k)!r}; valid keys are: {valid}", None
        )
    hints = get_type_hints(cls)
    kwargs = {}
    for k, v in mapping.items():
        kwargs[k] = _coerce(prefix + k, v, hints[k])
    missing = [
        name
        for name, f in fields.items()
        if name not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ParameterError(
            prefix + missing[0], f"missing required parameter {prefix + missing[0]!r}"
        )
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        if prefix and not exc.key.startswith(prefix):
            raise ParameterError(prefix + exc.key, f"{prefix}{exc}", exc.value) from None
        raise


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain-data view of a (nested) parameter dataclass."""
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        raise TypeError(f"{obj!r} is not a dataclass instance")
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = _tuple_to_list(v)
        out[f.name] = v
    return out


def _tuple_to_list(v):
    return [
        (
            _tuple_to_list(x)
            if isinstance(x, tuple)
            else (to_dict(x) if dataclasses.is_dataclass(x) else x)
        )
        for x in v
    ]


def replace(obj: Any, **changes: Any):
    """``dataclasses.replace`` through :func:`from_mapping` (so changes are validated)."""
    data = to_dict(obj)
    data.update(changes)
    return from_mapping(type(obj), data)


# Keep typing referenced for get_type_hints on modules using postponed annotations.
_ = typing
