"""File input and output shared by every reader and writer.

Every result file of the workbench goes through :func:`atomic_write_text` or
:func:`atomic_write_json`: the content is written to a temporary file in the
destination folder, flushed to disk, given the mode the user's umask asks
for, and moved over the destination with :func:`os.replace`, so an
interrupted run never leaves a half-written file.

A run's result files are owned by a :class:`RunOutputs`: afterwards each is
this run's, whole, or absent -- a run that ends without writing its results
(interrupted, failed) removes an earlier run's files at those paths instead
of leaving them to be mistaken for its own (make's ``.DELETE_ON_ERROR``),
and a set of files read together (a report) is replaced whole.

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
import shutil
import struct
import tempfile
import threading
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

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
    "PNG_SOURCE_KEY",
    "png_with_text",
    "png_text",
    "RunOutputs",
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

    def __init__(self, path, message: str, *, line: int | None = None, column: str | None = None):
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
        raise OutputPathError(
            name,
            given,
            f"{base} is a file, not a folder; choose a location that is not below a file",
        )
    # The only reliable test (read-only mounts, /proc, ACLs, root) is to try: create a
    # uniquely named empty file and remove it at once; nothing is left behind.
    try:
        fd, probe = tempfile.mkstemp(prefix=".workbench-probe-", dir=base)
    except OSError as exc:
        raise OutputPathError(
            name, given, f"cannot create files in {base} ({exc.strerror}); choose a writable folder"
        ) from None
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


def read_text_file(
    path: str | os.PathLike, *, what: str = "file", max_bytes: int = MAX_INPUT_BYTES
) -> str:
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
        raise InputFileError(
            path,
            f"the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} "
            f"at column {col}); save it as UTF-8",
            line=line,
        ) from None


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


def load_json_file(
    path: str | os.PathLike, *, what: str = "JSON file", max_depth: int = MAX_JSON_DEPTH
) -> Any:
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
        raise InputFileError(
            path, f"nested deeper than {max_depth} levels of objects and lists"
        ) from None
    except _RepeatedKey as exc:
        raise InputFileError(
            path, f"the key {exc.args[0]!r} appears more than once in one object; keep one"
        ) from None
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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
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
    import numpy as np  # here, not at the top: the CLI imports this module before numpy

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
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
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


# --------------------------------------------------------------------------
# PNG text chunks: which run wrote a figure
# --------------------------------------------------------------------------

#: PNG ``tEXt`` keyword naming what wrote a figure (``workbench solve NAME``), so that
#: the figures of an earlier run can be told from a user's own files in the same folder.
PNG_SOURCE_KEY = "workbench-source"

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def png_with_text(data: bytes, key: str, value: str) -> bytes:
    """``data`` (a PNG) with a ``tEXt`` chunk ``key: value`` right after its header.

    Raises
    ------
    ValueError
        ``data`` is not a PNG, or ``key`` / ``value`` are not Latin-1 (``key``:
        1 to 79 characters, no NUL).
    """
    if not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    k, v = key.encode("latin-1"), value.encode("latin-1")
    if not 1 <= len(k) <= 79 or b"\0" in k + v:
        raise ValueError(f"invalid PNG text keyword {key!r}")
    end_of_header = 8 + 12 + struct.unpack(">I", data[8:12])[0]
    return data[:end_of_header] + _png_chunk(b"tEXt", k + b"\0" + v) + data[end_of_header:]


def png_text(path: str | os.PathLike) -> dict[str, str]:
    """The ``tEXt`` entries before the image data of the PNG at ``path``.

    Only chunk headers are read up to the first ``IDAT``; a file that is not a
    PNG (or cannot be read) gives ``{}``.
    """
    out: dict[str, str] = {}
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != _PNG_SIGNATURE:
                return out
            while True:
                head = fh.read(8)
                if len(head) < 8:
                    return out
                length, kind = struct.unpack(">I", head[:4])[0], head[4:]
                if kind in (b"IDAT", b"IEND"):
                    return out
                if kind == b"tEXt" and length <= 1 << 16:
                    key, _, value = fh.read(length).partition(b"\0")
                    out[key.decode("latin-1")] = value.decode("latin-1")
                    fh.seek(4, os.SEEK_CUR)
                else:
                    fh.seek(length + 4, os.SEEK_CUR)
    except OSError:
        return out


# --------------------------------------------------------------------------
# The result files of one run
# --------------------------------------------------------------------------


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass


class RunOutputs:
    """The result files one run was asked to write: afterwards this run's (whole), or absent.

    A run declares what it owns before any work -- a file (:meth:`claim_file`,
    ``--json``), the figures of one source in a folder (:meth:`claim_figures`,
    ``--plots``; told apart from a user's own files by their PNG text
    :data:`PNG_SOURCE_KEY`), or a set of entries of a folder that are read
    together (:meth:`claim_set`, a report) -- and commits them with
    :meth:`write_file`, :meth:`write_figures` or :meth:`swap_in` (written
    into :meth:`staging` first, then renamed into place).  A run that ends
    without committing calls :meth:`discard`: whatever an earlier run left at
    the claimed paths is removed (and named), so nobody mistakes it for this
    run's result.  Committed paths are never removed.  Thread-safe (the
    interrupt deadline may discard while the main thread unwinds).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "out.json").write_text('{"old": true}')
    >>> outputs = RunOutputs()
    >>> outputs.claim_file(d / "out.json")
    >>> [p.name for p in outputs.discard()]  # the run ended without a result
    ['out.json']
    >>> (d / "out.json").exists()
    False
    """

    def __init__(self) -> None:
        self._files: list[Path] = []
        self._figures: list[tuple[Path, str]] = []
        self._sets: list[tuple[Path, tuple[str, ...]]] = []
        self._committed: set[Path] = set()
        self._scratch: list[Path] = []
        self._lock = threading.RLock()
        #: Set once the up-front checks passed: from then on any failure discards.
        self.armed = False

    def claim_file(self, path: str | os.PathLike) -> None:
        """Own the result file ``path``."""
        self._files.append(Path(path))

    def claim_figures(self, folder: str | os.PathLike, source: str) -> None:
        """Own the PNGs in ``folder`` whose :data:`PNG_SOURCE_KEY` text is ``source``."""
        self._figures.append((Path(folder), source))

    def claim_set(self, folder: str | os.PathLike, names: tuple[str, ...]) -> None:
        """Own the entries ``names`` (files or folders) of ``folder``, replaced together."""
        self._sets.append((Path(folder), tuple(names)))

    def _figures_of(self, folder: Path, source: str) -> list[Path]:
        if not folder.is_dir():
            return []
        return sorted(p for p in folder.glob("*.png") if png_text(p).get(PNG_SOURCE_KEY) == source)

    def stale(self) -> list[Path]:
        """Claimed paths that exist now and were not written by this run."""
        with self._lock:
            found = [p for p in self._files if os.path.lexists(p)]
            for folder, source in self._figures:
                found += self._figures_of(folder, source)
            for folder, names in self._sets:
                found += [folder / n for n in names if os.path.lexists(folder / n)]
            return [p for p in found if p not in self._committed]

    def discard(self) -> list[Path]:
        """Remove every stale claimed path and this run's scratch folders; return the former."""
        with self._lock:
            removed = self.stale()
            for path in removed:
                _remove(path)
            for path in self._scratch:
                _remove(path)
            self._scratch.clear()
            return removed

    def write_file(self, path: str | os.PathLike, data: bytes | str) -> Path:
        """Commit the claimed file ``path`` (atomically, see :func:`atomic_write_bytes`)."""
        with self._lock:
            path = atomic_write_bytes(path, data.encode("utf-8") if isinstance(data, str) else data)
            self._committed.add(path)
            return path

    def write_figures(
        self, folder: str | os.PathLike, pngs: dict[str, bytes], source: str
    ) -> tuple[list[Path], list[Path]]:
        """Commit ``folder/NAME.png`` for each of ``pngs``, tagged with ``source``.

        Figures of ``source`` that an earlier run left in ``folder`` and this run
        does not make are removed, so the folder holds this run's figures only.

        Returns
        -------
        written, removed : list of Path
        """
        folder = Path(folder)
        with self._lock:
            written = []
            for name, data in pngs.items():
                written.append(
                    atomic_write_bytes(
                        folder / f"{name}.png", png_with_text(data, PNG_SOURCE_KEY, source)
                    )
                )
                self._committed.add(written[-1])
            removed = [p for p in self._figures_of(folder, source) if p not in self._committed]
            for path in removed:
                _remove(path)
            return written, removed

    def staging(self, folder: str | os.PathLike) -> Path:
        """A new empty scratch folder inside ``folder`` (created) to write a set into."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with self._lock:
            path = Path(tempfile.mkdtemp(prefix=".workbench-new-", dir=folder))
            self._scratch.append(path)
            return path

    def swap_in(
        self, staging: str | os.PathLike, folder: str | os.PathLike, names: tuple[str, ...]
    ) -> list[Path]:
        """Move the set ``names`` from ``staging`` into ``folder``, replacing the old set.

        Each entry is one rename (a folder such as ``figures/`` moves whole), done
        in the order given: call it with signals held
        (:func:`workbench.sweeps.interrupts.deferred`) and the old and the new set
        are never mixed.  An entry of the old set that the new one lacks is
        removed.  ``staging`` is removed afterwards.

        Returns
        -------
        list of Path
            Entries of the old set removed because the new set has no such entry.
        """
        staging, folder = Path(staging), Path(folder)
        removed = []
        with self._lock:
            for i, name in enumerate(names):
                new, dest = staging / name, folder / name
                old = staging / f".old-{i}"  # removed with the staging folder
                existed = os.path.lexists(dest)
                if os.path.lexists(new):
                    if existed and (new.is_dir() or (dest.is_dir() and not dest.is_symlink())):
                        os.rename(dest, old)  # rename cannot replace a folder: move it away
                    os.replace(new, dest)
                elif existed:
                    os.rename(dest, old)
                    removed.append(dest)
                self._committed.add(dest)
            _remove(staging)
            if staging in self._scratch:
                self._scratch.remove(staging)
            return removed
