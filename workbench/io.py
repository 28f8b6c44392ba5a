"""File input and output shared by every reader and writer.

Every result file of the workbench goes through :func:`atomic_write_text` or
:func:`atomic_write_json`: the content is written to a temporary file in the
destination folder, flushed to disk, given the mode the user's umask asks
for, and moved over the destination with :func:`os.replace`, so an
interrupted run never leaves a half-written file.

Every output location is checked before any work with
:func:`check_output_file` / :func:`check_output_dir` (a folder where a file
is wanted, a path below a file, a folder nobody may write to:
:class:`OutputPathError`), and every user input file is read with
:func:`read_text_file` / :func:`load_json_file` (missing, unreadable, not
UTF-8, not JSON, nested too deeply: :class:`InputFileError` naming the file
and the line).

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
    "OutputPathError",
    "MAX_JSON_DEPTH",
    "check_output_file",
    "check_output_dir",
    "read_text_file",
    "load_json_file",
    "current_umask",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "to_json_text",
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


class OutputPathError(ValueError):
    """An output location cannot be written (checked before any work).

    Parameters
    ----------
    name : str
        The option or parameter naming the location (``--json``, ``report_dir``).
    path : str or Path
        The location as given.
    message : str
        What is wrong and how to fix it.
    """

    def __init__(self, name: str, path, message: str):
        self.name = name
        self.path = str(path)
        super().__init__(f"{name} {self.path}: {message}")


#: Deepest nesting of objects and lists accepted in a user JSON file.  Parameter
#: files nest a few levels (``truth.phi0``, a matrix of rows); anything deeper is a
#: mistake, and refusing it here keeps the parser's recursion limit out of sight.
MAX_JSON_DEPTH = 32

#: Largest user input file read into memory, bytes.
MAX_INPUT_BYTES = 256 * 2**20


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        if p.parent == p:
            break
        p = p.parent
    return p


def _check_writable_folder(name: str, given, folder: Path) -> None:
    """``folder`` (or the nearest folder above it that exists) accepts new files."""
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise OutputPathError(name, given, f"{base} is a file, not a folder; "
                                           "choose a location that is not below a file")
    # The only reliable test (read-only mounts, /proc, ACLs, root) is to try: create a
    # uniquely named empty file and remove it at once; nothing is left behind.
    try:
        fd, probe = tempfile.mkstemp(prefix=".workbench-probe-", dir=base)
    except OSError as exc:
        raise OutputPathError(name, given, f"cannot create files in {base} "
                                           f"({exc.strerror}); choose a writable folder") from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | os.PathLike, *, name: str = "output") -> Path:
    """Check, before any work, that a result file can be written at ``path``.

    The file may exist (it is replaced atomically); its folder may be missing
    (it is created), but not below a file, and the nearest existing folder
    must accept new files.  Nothing is left on disk.

    Parameters
    ----------
    path : path-like
        The destination file.
    name : str
        The option or parameter that named it (quoted in the error).

    Returns
    -------
    Path

    Raises
    ------
    OutputPathError
    """
    given = os.fspath(path)
    if not given:
        raise OutputPathError(name, repr(given), "an empty path; give a file name")
    p = Path(given)
    if p.is_dir():
        raise OutputPathError(name, given, "is a folder; give a file name inside it")
    if given.endswith(("/", os.sep)):
        raise OutputPathError(name, given, "ends with a separator; give a file name")
    _check_writable_folder(name, given, p.parent)
    return p


def check_output_dir(path: str | os.PathLike, *, name: str = "output folder") -> Path:
    """Check, before any work, that files can be written into the folder ``path``.

    The folder may be missing (it is created when results are written), but
    not be a file, not lie below a file, and the nearest existing folder must
    accept new files.  Nothing is left on disk.

    Raises
    ------
    OutputPathError
    """
    given = os.fspath(path)
    if not given:
        raise OutputPathError(name, repr(given), "an empty path; give a folder")
    p = Path(given)
    if os.path.lexists(p) and not p.is_dir():
        raise OutputPathError(name, given, "is a file, not a folder")
    _check_writable_folder(name, given, p)
    return p


def read_text_file(path: str | os.PathLike, *, what: str = "file",
                   max_bytes: int = MAX_INPUT_BYTES) -> str:
    """Read a user input file as UTF-8 text.

    Raises
    ------
    InputFileError
        The file is missing, unreadable, a folder, larger than ``max_bytes``,
        or not UTF-8 (the line and byte of the first bad byte are named).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(path, f"cannot read the {what} ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise InputFileError(path, f"the {what} is larger than {max_bytes / 2**20:.0f} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputFileError(path, f"the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} "
                                   f"at column {col}); save it as UTF-8", line=line) from None


def _json_depth_exceeds(obj: Any, limit: int) -> bool:
    stack = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list)):
            if depth > limit:
                return True
            children = node.values() if isinstance(node, dict) else node
            stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return False


class _RepeatedKey(ValueError):
    pass


def _no_duplicate_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _RepeatedKey(k)
        out[k] = v
    return out


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def load_json_file(path: str | os.PathLike, *, what: str = "JSON file",
                   max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse a user JSON file (UTF-8, at most ``max_depth`` levels, no repeated keys).

    Raises
    ------
    InputFileError
        Unreadable, not UTF-8, not valid JSON (with the line), an object with
        a repeated key, or nested deeper than ``max_depth``.
    """
    text = read_text_file(path, what=what)
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    except RecursionError:
        raise InputFileError(path, f"nested deeper than {max_depth} levels of objects and "
                                   "lists") from None
    except _RepeatedKey as exc:
        raise InputFileError(path, f"the key {exc.args[0]!r} appears more than once in one "
                                   "object; keep one") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's 4300-digit limit
        raise InputFileError(path, f"not valid JSON: {_first_line(exc)}") from None
    if _json_depth_exceeds(data, max_depth):
        raise InputFileError(path, f"nested deeper than {max_depth} levels of objects and lists")
    return data


def current_umask() -> int:
    """The process's file-mode creation mask (read without changing it where possible)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # no way to read it without setting it elsewhere
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file + ``os.replace``).

    Parameters
    ----------
    path : path-like
        Destination; its parent folder is created if missing.
    data : bytes
        Content.

    The file gets mode ``0o666 & ~umask`` (what ``open()`` would give it), not
    the temporary file's private 0600.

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
        os.chmod(tmp, 0o666 & ~current_umask())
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


def to_json_text(obj: Any, *, indent: int = 2) -> str:
    """Strict JSON text of ``obj`` (through :func:`to_jsonable`), ending in a newline."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False, sort_keys=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2) -> Path:
    """Encode ``obj`` with :func:`to_jsonable` and write it atomically."""
    return atomic_write_text(path, to_json_text(obj, indent=indent))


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
