"""Atomic file output and JSON encoding shared by every writer.

Every result file of the workbench goes through :func:`atomic_write_text` or
:func:`atomic_write_json`: the content is written to a temporary file in the
destination folder, flushed to disk, and moved over the destination with
:func:`os.replace`, so an interrupted run never leaves a half-written file.

JSON conventions (documented in ``docs/architecture.md``):

* numpy scalars become Python numbers, numpy arrays nested lists;
* non-finite floats are written as the strings ``"inf"``, ``"-inf"`` and
  ``"nan"`` (strict JSON has no literal for them; an unobservable system's
  index is legitimately infinite);
* dataclasses become objects of their fields, tuples become lists.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "InputFileError",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "to_jsonable",
    "from_jsonable_float",
]


class InputFileError(ValueError):
    """A user-supplied input file (CSV, JSON) is malformed.

    Parameters
    ----------
    path : str or Path
        The offending file.
    message : str
        What is wrong and how to fix it.
    line : int, optional
        1-based line number in the file (the header is line 1 of a CSV).
    column : str, optional
        Column or key name.
    """

    def __init__(self, path, message: str, *, line: int | None = None,
                 column: str | None = None):
        self.path = str(path)
        self.line = line
        self.column = column
        where = self.path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!r}"
        super().__init__(f"{where}: {message}")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file + ``os.replace``).

    Parameters
    ----------
    path : path-like
        Destination; its parent folder is created if missing.
    data : bytes
        Content.

    Returns
    -------
    Path
        The destination path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                               dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # The temp file is ours; never leave it behind on failure.
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2) -> Path:
    """Encode ``obj`` with :func:`to_jsonable` and write it atomically."""
    text = json.dumps(to_jsonable(obj), indent=indent, allow_nan=False,
                      sort_keys=False)
    return atomic_write_text(path, text + "\n")


def _float(x: float) -> float | str:
    if math.isfinite(x):
        return x
    if math.isnan(x):
        return "nan"
    return "inf" if x > 0 else "-inf"


def to_jsonable(obj: Any) -> Any:
    """Convert numpy / dataclass / tuple content into strict-JSON data.

    Non-finite floats become ``"inf"``, ``"-inf"`` or ``"nan"``; complex
    numbers become ``{"re": ..., "im": ...}``.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _float(float(obj))
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _float(float(obj.real)), "im": _float(float(obj.imag))}
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()] if obj.ndim else to_jsonable(obj.item())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        if hasattr(obj, "to_dict"):
            return to_jsonable(obj.to_dict())
        return {f.name: to_jsonable(getattr(obj, f.name))
                for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    raise TypeError(f"cannot encode object of type {type(obj).__name__} as JSON")


def from_jsonable_float(x: Any) -> float:
    """Inverse of the non-finite float encoding: ``"inf"`` → ``math.inf`` etc."""
    if isinstance(x, str):
        table = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}
        if x in table:
            return table[x]
        raise ValueError(f"not an encoded float: {x!r}")
    return float(x)
