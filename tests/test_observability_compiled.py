"""Compiled CasADi Functions: same numbers as the virtual machine, exact Jacobian, disk cache."""

import ctypes
import os

import casadi as ca
import numpy as np
import pytest

from workbench.observability.compiled import (
    CompilationWarning,
    compile_function,
    compile_functions,
    default_cache_dir,
    find_compiler,
)
from workbench.params import ParameterError

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")


def _example(name="compiled_example", k=1.0):
    """A small nonlinear map R^3 -> R^{2x2} (Jacobian 4 x 3, not constant)."""
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(
        ca.horzcat(ca.sin(x[0]) * x[1], ca.exp(k * x[2]) / (1 + x[0] ** 2)),
        ca.horzcat(x[0] * x[1] * x[2], ca.atan2(x[1], 1 + x[2] ** 2)),
    )
    return ca.Function(name, [x], [y], ["x"], ["y"])


@needs_cc
def test_compiled_equals_virtual_machine_with_exact_jacobian(tmp_path):
    f = _example()
    cf = compile_function(f, cache_dir=tmp_path, jacobian_directions=2)
    assert cf.evaluation == "compiled" and not cf.cache_hit and cf.compile_s > 0
    assert os.path.dirname(cf.library) == str(tmp_path)
    xm = ca.MX.sym("x", 3)
    J_vm = ca.Function("J_vm", [xm], [ca.jacobian(f(xm), xm)])
    J_c = ca.Function("J_c", [xm], [ca.jacobian(cf.function(xm), xm)])
    rng = np.random.default_rng(7)
    for x in rng.normal(size=(5, 3)):
        # the same operations in the same order: equal to round-off (bit-equal with gcc -O1
        # on x86-64, where no FMA contraction happens without -march)
        y, yc = np.asarray(f(x)), np.asarray(cf.function(x))
        assert np.allclose(yc, y, rtol=1e-14, atol=0)
        Jv, Jc = np.asarray(J_vm(x)), np.asarray(J_c(x))
        assert np.allclose(Jc, Jv, rtol=1e-13, atol=1e-15 * np.max(np.abs(Jv)))
        # and the Jacobian is the derivative: central differences
        d = 1e-6
        fd = np.column_stack(
            [
                (np.asarray(f(x + d * e)) - np.asarray(f(x - d * e))).ravel("F") / (2 * d)
                for e in np.eye(3)
            ]
        )
        assert np.allclose(Jc, fd, rtol=1e-6, atol=1e-8)
    # every temporary file is gone: only the library is left in the cache
    assert os.listdir(tmp_path) == [os.path.basename(cf.library)]


@needs_cc
def test_cache_hit_and_content_key(tmp_path):
    first = compile_function(_example(), cache_dir=tmp_path)
    again = compile_function(_example(), cache_dir=tmp_path)
    assert again.cache_hit and again.compile_s == 0.0 and again.library == first.library
    assert "cache hit" in again.message
    other = compile_function(_example(k=2.0), cache_dir=tmp_path)  # another graph
    assert not other.cache_hit and other.library != first.library
    flags = compile_function(_example(), cache_dir=tmp_path, flags=("-O0",))
    assert not flags.cache_hit and flags.library != first.library
    x = np.array([0.3, -0.2, 0.1])
    assert not np.allclose(np.asarray(other.function(x)), np.asarray(first.function(x)))


def test_virtual_machine_and_bad_input(tmp_path, monkeypatch):
    f = _example()
    vm = compile_function(f, evaluation="virtual-machine", cache_dir=tmp_path)
    assert vm.evaluation == "virtual-machine" and vm.function is f and vm.library is None
    assert os.listdir(tmp_path) == []
    with pytest.raises(ParameterError, match="evaluation must be one of"):
        compile_function(f, evaluation="jit")
    with pytest.raises(ParameterError, match=r"jacobian_directions must be"):
        compile_function(f, jacobian_directions=0)
    with pytest.raises(ParameterError, match="fn must be a casadi.Function"):
        compile_function(lambda x: x)
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(ParameterError, match="evaluation='compiled' needs a C compiler"):
        compile_function(f, evaluation="compiled", cache_dir=tmp_path)
    auto = compile_function(f, evaluation="auto", cache_dir=tmp_path)
    assert auto.evaluation == "virtual-machine" and "no C compiler" in auto.message


@needs_cc
def test_compiler_failure_is_an_error_and_leaves_no_files(tmp_path):
    with pytest.raises(RuntimeError, match="failed to compile"):
        compile_function(
            _example(), evaluation="compiled", cache_dir=tmp_path, flags=("-fno-such-flag-xyz",)
        )
    assert os.listdir(tmp_path) == []
    # 'auto' falls back to the virtual machine, warns and says why (the compiler's error line)
    with pytest.warns(CompilationWarning, match="virtual machine.*failed to compile"):
        auto = compile_function(_example(), cache_dir=tmp_path, flags=("-fno-such-flag-xyz",))
    assert auto.evaluation == "virtual-machine" and auto.library is None
    assert "compilation failed" in auto.message and "no-such-flag-xyz" in auto.message
    assert float(auto.function([0.1, 0.2, 0.3])[0, 0]) == pytest.approx(np.sin(0.1) * 0.2)
    assert os.listdir(tmp_path) == []


@needs_cc
def test_library_that_does_not_load(tmp_path, monkeypatch):
    """A library that cannot be loaded (a noexec folder, a foreign file under the name):
    an error for 'compiled', the virtual machine with a warning for 'auto'."""

    def refuse(name, path):
        raise RuntimeError(
            f".../external.cpp: Cannot load shared library '{path}': "
            "failed to map segment from shared object"
        )

    monkeypatch.setattr(ca, "external", refuse)
    with pytest.raises(RuntimeError, match="did not load: .*failed to map segment"):
        compile_function(_example(), evaluation="compiled", cache_dir=tmp_path)
    with pytest.warns(CompilationWarning, match="did not load"):
        auto = compile_function(_example(), cache_dir=tmp_path)
    assert auto.evaluation == "virtual-machine" and "did not load" in auto.message


@needs_cc
def test_cc_with_arguments(tmp_path, monkeypatch):
    """``$CC`` is a command: its first word is found on the PATH, the rest passed on."""
    gcc = find_compiler()
    monkeypatch.setenv("CC", f"{gcc} -DWORKBENCH_UNUSED_MACRO=1")
    assert find_compiler().endswith("-DWORKBENCH_UNUSED_MACRO=1")
    cf = compile_function(_example(), evaluation="compiled", cache_dir=tmp_path)
    assert cf.evaluation == "compiled"
    x = np.array([0.4, -0.3, 0.2])
    assert np.allclose(np.asarray(cf.function(x)), np.asarray(_example()(x)), rtol=1e-14)
    monkeypatch.setenv("CC", "'unbalanced")
    assert find_compiler() is None


def test_default_cache_dir_is_the_user_cache_and_respects_settings(monkeypatch, tmp_path):
    monkeypatch.delenv("WORKBENCH_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "pursuit-workbench" / "casadi"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "pursuit-workbench" / "casadi"
    monkeypatch.setenv("WORKBENCH_CACHE_DIR", str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"


@needs_cc
def test_unwritable_cache_folder(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(ParameterError, match="cache_dir .* cannot be created or written"):
        compile_function(_example(), evaluation="compiled", cache_dir=blocker / "cache")
    with pytest.warns(CompilationWarning, match="cannot be written"):
        auto = compile_function(_example(), cache_dir=blocker / "cache")
    assert auto.evaluation == "virtual-machine" and "not writable" in auto.message


@needs_cc
def test_several_functions_in_one_library_without_derivatives(tmp_path):
    """``compile_functions``: each Function loaded by its name from one cached library,
    equal to the virtual machine; no Jacobian is generated; a second call is a cache hit."""
    f, g = _example("lib_f"), _example("lib_g", k=-0.5)
    lib = compile_functions([f, g], "example_library", cache_dir=tmp_path)
    assert lib.evaluation == "compiled" and not lib.cache_hit and lib.reason == ""
    assert [h.name() for h in lib.functions] == ["lib_f", "lib_g"]
    assert os.listdir(tmp_path) == [os.path.basename(lib.library)]  # no lock file left
    x = np.array([0.3, -0.7, 0.2])
    symbols = ctypes.CDLL(lib.library)
    for src, h in zip((f, g), lib.functions):
        assert np.array_equal(np.asarray(h(x)), np.asarray(src(x)))
        assert hasattr(symbols, src.name()) and not hasattr(symbols, "jac_" + src.name())
    again = compile_functions([f, g], "example_library", cache_dir=tmp_path)
    assert again.cache_hit and again.library == lib.library and "cache hit" in again.message
    vm = compile_functions([f, g], "example_library", evaluation="virtual-machine")
    assert vm.evaluation == "virtual-machine" and vm.functions == (f, g)
    with pytest.raises(ParameterError, match="unique"):
        compile_functions([f, f], "example_library", cache_dir=tmp_path)
    with pytest.raises(ParameterError, match="functions"):
        compile_functions([], "example_library", cache_dir=tmp_path)
