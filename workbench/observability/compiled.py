"""CasADi Functions compiled to C with their exact Jacobian, cached on disk by content.

A CasADi Function evaluated by its virtual machine costs ~20–50 ns per
operation; the same graph compiled by a C compiler runs 4–13× faster (the
observability-path gramian: 2.2 ms → 0.4 ms, its Jacobian 32 ms → 2.5 ms on
this machine).  :func:`compile_function` generates C for a Function *and*
its Jacobian (``jac_<name>``, so the loaded Function has exact derivatives
inside an NLP), compiles it once into a shared library named by the SHA-256
of the source, the compiler and its flags, and loads it with
``casadi.external``.  A later run with the same graph finds the library and
pays only the code generation (~0.1 s); a changed graph has another hash and
is compiled anew.  The compiled code performs the virtual machine's
operations in the same order (no ``-ffast-math``), so its numbers equal the
virtual machine's — bit for bit on this machine (tested).

Compile cost grows faster than linearly with the size of the largest
generated function, so the Jacobian is generated with ``jacobian_directions``
forward directions per derivative call (3 by default: one ~20 000-line C
function compiled in ~5 s at ``-O1``, against ~20 s for all 9 directions of
the path NLP in one function, for the same evaluation time within 10 %).

Where to cache: ``cache_dir``, else ``$WORKBENCH_CACHE_DIR``, else
``$XDG_CACHE_HOME/pursuit-workbench/casadi`` (``~/.cache/...``) — never the
source tree.  The key also holds the CasADi version and the platform, so a
cache shared between machines or CasADi versions never loads a foreign
library.  The C compiler: ``$CC`` (a command, e.g. ``"ccache gcc"``), else
``gcc``, else ``cc``.  ``evaluation="auto"`` compiles when it can and
evaluates the Function on CasADi's virtual machine otherwise — no compiler,
an unwritable cache folder, a compiler that fails (say, no C library
headers) or a library that does not load (say, a ``noexec`` cache folder) —
with a :class:`CompilationWarning` for a failure, and the result's
``message`` says which and why.  The numbers are the same either way; only
the speed differs.  ``evaluation="compiled"`` makes each of these an error.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from workbench.params import ParameterError, check_choice, check_int

__all__ = [
    "CompiledFunction",
    "CompiledLibrary",
    "CompilationWarning",
    "compile_function",
    "compile_functions",
    "EVALUATIONS",
    "DEFAULT_FLAGS",
    "DEFAULT_JACOBIAN_DIRECTIONS",
    "default_cache_dir",
    "find_compiler",
]

#: How a Function is evaluated: compiled C when a compiler exists ("auto"), always compiled
#: ("compiled": no compiler is an error), or CasADi's virtual machine ("virtual-machine").
EVALUATIONS = ("auto", "compiled", "virtual-machine")
#: C compiler flags: -O1 is 2.5x faster than -O0 at runtime for 2.7x the compile time, and
#: -O2/-O3 add compile time for no measured gain on straight-line generated code.
DEFAULT_FLAGS = ("-O1",)
#: Forward directions per call of the generated Jacobian (compile time vs calls).
DEFAULT_JACOBIAN_DIRECTIONS = 3
#: Seconds a compilation may take before it is stopped (a runaway compiler is an error).
COMPILE_TIMEOUT = 600.0


class CompilationWarning(RuntimeWarning):
    """``evaluation="auto"`` could not compile or load a Function: it runs on the virtual
    machine instead (same numbers, slower)."""


@dataclass(frozen=True)
class CompiledFunction:
    """A Function ready to evaluate, and how it was obtained.

    Attributes
    ----------
    function : casadi.Function
        Same inputs and outputs as the source Function; its Jacobian is exact
        (the generated ``jac_<name>`` when compiled, CasADi's AD otherwise).
    evaluation : str
        ``"compiled"`` or ``"virtual-machine"``.
    library : str or None
        Path of the shared library (compiled only).
    cache_hit : bool
        The library was found in the cache (nothing was compiled).
    codegen_s, compile_s : float
        Wall time of the C generation and of the compiler [s] (0 on a cache hit).
    message : str
        One line for reports: compiler, flags, cache, or why not compiled.
    """

    function: ca.Function
    evaluation: str
    library: str | None
    cache_hit: bool
    codegen_s: float
    compile_s: float
    message: str

    @classmethod
    def on_virtual_machine(cls, fn: ca.Function, why: str) -> CompiledFunction:
        """``fn`` itself, evaluated by CasADi's virtual machine; ``why`` ends the message."""
        return cls(fn, "virtual-machine", None, False, 0.0, 0.0, f"CasADi virtual machine ({why})")


def default_cache_dir() -> Path:
    """``$WORKBENCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/pursuit-workbench/casadi``."""
    env = os.environ.get("WORKBENCH_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pursuit-workbench" / "casadi"


def find_compiler() -> str | None:
    """Path of ``$CC`` if set, else of ``gcc`` or ``cc`` on the PATH; None if not found.

    ``$CC`` may be a command with arguments (``"ccache gcc"``): its first word is
    looked up on the PATH and the rest is kept (the result is then a command line).
    """
    cc = os.environ.get("CC", "").strip()
    if cc:
        try:
            words = shlex.split(cc)
        except ValueError:
            return None
        path = shutil.which(words[0]) if words else None
        return None if path is None else shlex.join([path, *words[1:]])
    return shutil.which("gcc") or shutil.which("cc")


def _with_directions(fn: ca.Function, directions: int) -> tuple[ca.Function, ca.Function]:
    """``fn`` re-wrapped (MX) so that its Jacobian uses ``directions`` seeds per call."""
    ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    wrapped = ca.Function(
        fn.name(), ins, fn.call(ins), fn.name_in(), fn.name_out(), {"max_num_dir": directions}
    )
    jac = wrapped.jacobian()
    jin = jac.mx_in()
    jac = ca.Function("jac_" + fn.name(), jin, jac.call(jin), jac.name_in(), jac.name_out())
    return wrapped, jac


def compile_function(
    fn: ca.Function,
    *,
    evaluation: str = "auto",
    cache_dir=None,
    flags=DEFAULT_FLAGS,
    jacobian_directions: int = DEFAULT_JACOBIAN_DIRECTIONS,
) -> CompiledFunction:
    """``fn`` and its Jacobian compiled to C (cached by content), or ``fn`` itself.

    Parameters
    ----------
    fn : casadi.Function
        Any numeric-evaluable Function (SX, or MX over SX pieces); its name
        must be a valid C identifier.
    evaluation : {"auto", "compiled", "virtual-machine"}
        See :data:`EVALUATIONS`.
    cache_dir : path-like, optional
        Folder of the compiled libraries (default :func:`default_cache_dir`).
    flags : sequence of str
        C compiler flags (default :data:`DEFAULT_FLAGS`).
    jacobian_directions : int
        Forward directions per call of the generated Jacobian.

    Returns
    -------
    CompiledFunction

    Raises
    ------
    ParameterError
        Unknown ``evaluation``; ``evaluation="compiled"`` without a C compiler or
        with a cache folder that cannot be written.
    RuntimeError
        ``evaluation="compiled"`` and the compiler failed (its message is
        included) or the library did not load.

    Warns
    -----
    CompilationWarning
        ``evaluation="auto"`` and the cache folder cannot be written, the
        compiler failed or the library did not load: the virtual machine is
        used (the message says why).  No compiler at all is no warning (the
        message says so).

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f_example", [x], [ca.sin(x[0]) * x[1]], ["x"], ["y"])
    >>> cf = compile_function(f, evaluation="virtual-machine")
    >>> cf.evaluation, float(cf.function([0.5, 2.0]))
    ('virtual-machine', 0.958851077208406)
    """
    check_choice("evaluation", evaluation, EVALUATIONS)
    directions = check_int(
        "jacobian_directions",
        jacobian_directions,
        minimum=1,
        what="forward directions per call of the generated Jacobian",
    )
    if not isinstance(fn, ca.Function):
        raise ParameterError("fn", f"fn must be a casadi.Function (got {type(fn).__name__})")
    if evaluation == "virtual-machine":
        return CompiledFunction.on_virtual_machine(fn, "evaluation='virtual-machine'")
    cc = _compiler_for(evaluation)
    if cc is None:
        return CompiledFunction.on_virtual_machine(fn, "no C compiler found; set CC")
    flags = tuple(str(f) for f in flags)
    t0 = time.perf_counter()
    wrapped, jac = _with_directions(fn, directions)
    lib = _compiled_library(
        [wrapped, jac], fn.name(), (fn.name(),), evaluation, cc, flags, cache_dir, t0
    )
    if lib.evaluation != "compiled":
        return CompiledFunction.on_virtual_machine(fn, lib.reason)
    return CompiledFunction(
        lib.functions[0],
        "compiled",
        lib.library,
        lib.cache_hit,
        lib.codegen_s,
        lib.compile_s,
        f"{lib.message}; {directions} Jacobian directions per call)",
    )


@dataclass(frozen=True)
class CompiledLibrary:
    """Several Functions compiled into one shared library (or left on the virtual machine).

    Attributes
    ----------
    functions : tuple of casadi.Function
        The Functions, in the order given, with their inputs and outputs
        (loaded from the library when compiled, else the Functions themselves).
    evaluation : str
        ``"compiled"`` or ``"virtual-machine"``.
    library : str or None
        Path of the shared library (compiled only).
    cache_hit : bool
        The library was found in the cache (nothing was compiled).
    codegen_s, compile_s : float
        Wall time of the C generation and of the compiler [s] (0 on a cache hit).
    message : str
        One line for reports: compiler, flags, cache, or why not compiled.
    reason : str
        Why the virtual machine is used (empty when compiled).
    """

    functions: tuple
    evaluation: str
    library: str | None
    cache_hit: bool
    codegen_s: float
    compile_s: float
    message: str
    reason: str = ""


def compile_functions(
    functions,
    name: str,
    *,
    evaluation: str = "auto",
    cache_dir=None,
    flags=DEFAULT_FLAGS,
    external_options: dict | None = None,
) -> CompiledLibrary:
    """Several Functions compiled to C in one library (cached by content), or themselves.

    Like :func:`compile_function`, without generating any derivative: for
    Functions whose derivatives are never asked for (a solver given its
    Jacobian and Hessian as Functions of their own).  The library is named
    ``<name>-<hash>.so``; each Function is loaded under its own name, which
    must be a valid C identifier and unique among ``functions``.  Concurrent
    processes asking for the same library compile it once (the others wait
    for it on a lock of the cache folder).

    Parameters
    ----------
    functions : sequence of casadi.Function
    name : str
        Stem of the library's file name (a valid C identifier).
    evaluation, cache_dir, flags
        As in :func:`compile_function`.
    external_options : dict, optional
        Options of each loaded ``casadi.external`` (e.g. ``{"enable_fd": True}`` for
        a solver that builds, but never calls, a derivative of a Function).

    Returns
    -------
    CompiledLibrary

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> f = ca.Function("f_twice", [x], [2 * x])
    >>> lib = compile_functions([f], "example_lib", evaluation="virtual-machine")
    >>> lib.evaluation, float(lib.functions[0](1.5))
    ('virtual-machine', 3.0)
    """
    check_choice("evaluation", evaluation, EVALUATIONS)
    functions = tuple(functions)
    if not functions or not all(isinstance(f, ca.Function) for f in functions):
        raise ParameterError("functions", "functions must be one or more casadi.Function")
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise ParameterError("functions", f"function names must be unique (got {names})")
    if evaluation == "virtual-machine":
        return _on_virtual_machine(functions, "evaluation='virtual-machine'")
    cc = _compiler_for(evaluation)
    if cc is None:
        return _on_virtual_machine(functions, "no C compiler found; set CC")
    flags = tuple(str(f) for f in flags)
    lib = _compiled_library(
        functions,
        name,
        tuple(names),
        evaluation,
        cc,
        flags,
        cache_dir,
        time.perf_counter(),
        external_options or {},
    )
    if lib.evaluation != "compiled":
        return _on_virtual_machine(functions, lib.reason)
    return CompiledLibrary(
        lib.functions,
        "compiled",
        lib.library,
        lib.cache_hit,
        lib.codegen_s,
        lib.compile_s,
        f"{lib.message})",
    )


def _compiler_for(evaluation: str) -> str | None:
    """The C compiler (:func:`find_compiler`); None without one, an error if ``"compiled"``."""
    cc = find_compiler()
    if cc is None and evaluation == "compiled":
        raise ParameterError(
            "evaluation",
            "evaluation='compiled' needs a C compiler: none "
            f"found (CC={os.environ.get('CC')!r}; set CC or "
            "install gcc), or pass evaluation='auto' or "
            "'virtual-machine'",
            evaluation,
        )
    return cc


def _on_virtual_machine(functions: tuple, why: str) -> CompiledLibrary:
    return CompiledLibrary(
        functions, "virtual-machine", None, False, 0.0, 0.0, f"CasADi virtual machine ({why})", why
    )


def _compiled_library(
    functions,
    name: str,
    load: tuple,
    evaluation: str,
    cc: str,
    flags: tuple,
    cache_dir,
    t0: float,
    external_options: dict | None = None,
) -> CompiledLibrary:
    """Generate, compile (unless cached) and load ``load`` from one library of ``functions``.

    Failures are errors for ``evaluation="compiled"``; for ``"auto"`` they warn
    (:class:`CompilationWarning`) and return ``evaluation="virtual-machine"``
    with the reason (the caller then uses its own Functions).
    """
    cg = ca.CodeGenerator(f"{name}.c")
    for f in functions:
        cg.add(f)
    source = cg.dump()
    key = hashlib.sha256(
        "\0".join([source, cc, *flags, ca.__version__, sys.platform, platform.machine()]).encode()
    ).hexdigest()
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        writable = os.access(folder, os.W_OK)
    except OSError:
        writable = False
    if not writable:
        if evaluation == "compiled":
            raise ParameterError(
                "cache_dir",
                f"cache_dir {str(folder)!r} cannot be created or "
                "written; pass a writable folder (or set "
                "WORKBENCH_CACHE_DIR)",
                str(folder),
            )
        warnings.warn(
            f"{name}: evaluated on CasADi's virtual machine (same numbers, "
            f"slower): cache folder {folder} cannot be written (set "
            "WORKBENCH_CACHE_DIR)",
            CompilationWarning,
            stacklevel=3,
        )
        return _on_virtual_machine((), f"cache folder {folder} not writable")
    library = folder / f"{name}-{key[:20]}.so"
    codegen_s = time.perf_counter() - t0
    compile_s, hit = 0.0, library.exists()
    try:
        if not hit:
            with _folder_lock(folder):  # another process may be compiling the same library
                hit = library.exists()
                if not hit:
                    t1 = time.perf_counter()
                    _compile(cc, flags, source, library)
                    compile_s = time.perf_counter() - t1
        try:
            extra = (external_options,) if external_options else ()
            loaded = tuple(ca.external(n, str(library), *extra) for n in load)
        except RuntimeError as exc:
            lines = str(exc).strip().splitlines() or [type(exc).__name__]
            raise RuntimeError(
                f"the compiled library {library} of {name} did not load: {lines[-1]}"
            ) from exc
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        if evaluation == "compiled":
            raise
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        warnings.warn(
            f"{name}: evaluated on CasADi's virtual machine (same numbers, slower): {why}",
            CompilationWarning,
            stacklevel=3,
        )
        return _on_virtual_machine((), f"compilation failed: {why}")
    how = "cache hit" if hit else f"compiled in {compile_s:.1f} s"
    return CompiledLibrary(
        loaded,
        "compiled",
        str(library),
        hit,
        codegen_s,
        compile_s,
        f"C ({os.path.basename(shlex.split(cc)[0])} {' '.join(flags)}; {how}",
    )


@contextlib.contextmanager
def _folder_lock(folder: Path):
    """An exclusive ``flock`` of the cache folder itself (no lock file is left behind)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _compile(cc: str, flags: tuple[str, ...], source: str, library: Path) -> None:
    """Write ``source`` and compile it to ``library`` atomically (temp files, then rename)."""
    fd, c_path = tempfile.mkstemp(suffix=".c", prefix=library.stem + "-", dir=library.parent)
    so_path = c_path[:-2] + ".so"
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        proc = subprocess.run(
            [*shlex.split(cc), *flags, "-fPIC", "-shared", c_path, "-o", so_path, "-lm"],
            capture_output=True,
            text=True,
            timeout=COMPILE_TIMEOUT,
        )
        if proc.returncode != 0:
            first = next(
                (ln for ln in proc.stderr.splitlines() if "error" in ln.lower()),
                proc.stderr.strip().splitlines()[0] if proc.stderr.strip() else "",
            )
            raise RuntimeError(
                f"{cc} failed to compile the generated code of "
                f"{library.stem} (exit {proc.returncode}): {first}\n"
                f"{proc.stderr[-2000:]}"
            )
        os.replace(so_path, library)
    finally:
        for path in (c_path, so_path):
            if os.path.exists(path):
                os.unlink(path)
