"""The CasADi parts of a state-space model that the moving-horizon estimator needs."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Any, Callable

import casadi as ca
import numpy as np

from workbench.params import ParameterError

from ..statespace import StateSpaceModel

__all__ = ["SymbolicModel", "vortex_street_symbolic"]


@dataclass(frozen=True, eq=False)
class SymbolicModel:
    """The CasADi parts of a :class:`StateSpaceModel` that the MHE needs.

    Parameters
    ----------
    measurement : casadi.Function
        ``h(x[n]) -> z[m]`` or ``h(x[n], p[k]) -> z[m]``, the same map as the
        model's ``measurement`` (its exact derivatives come from CasADi's AD).
    measurement_parameters : callable ``u -> p[k]``, optional
        The numeric parameter of ``h`` for the input ``u`` in effect at the
        measurement (the angle of attack for the vortex street).  Required
        when ``h`` takes two inputs.
    transition : casadi.Function, optional
        ``f(x[n], q[l]) -> x'[n]`` for a model without ``translation``; the
        MHE then uses it instead of the exact translation.
    transition_parameters : callable ``(u, dt) -> q[l]``, optional
        Its numeric parameter for the step ``(u, dt)``.
    traced : tuple of str
        The parts (``"measurement"``, ``"transition"``) that
        :meth:`of_model` traced from the model's Python callables with the
        input ``u = None``; the MHE checks them against those callables at
        every node it adds and refuses a model whose parts depend on ``u``.
    """

    measurement: ca.Function
    measurement_parameters: Callable[[Any], np.ndarray] | None = None
    transition: ca.Function | None = None
    transition_parameters: Callable[[Any, float], np.ndarray] | None = None
    traced: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        h = self.measurement
        if not isinstance(h, ca.Function) or h.n_in() not in (1, 2) or h.n_out() < 1:
            raise ParameterError(
                "measurement", "measurement must be a casadi.Function h(x) -> z or h(x, p) -> z"
            )
        if h.n_in() == 2 and self.measurement_parameters is None:
            raise ParameterError(
                "measurement_parameters",
                "measurement takes a parameter p; give measurement_parameters: u -> p",
            )
        f = self.transition
        if f is not None:
            if not isinstance(f, ca.Function) or f.n_in() not in (1, 2):
                raise ParameterError(
                    "transition", "transition must be a casadi.Function f(x) -> x' or f(x, q) -> x'"
                )
            if f.n_in() == 2 and self.transition_parameters is None:
                raise ParameterError(
                    "transition_parameters",
                    "transition takes a parameter q; give transition_parameters: (u, dt) -> q",
                )
        object.__setattr__(self, "traced", tuple(self.traced))
        unknown = [t for t in self.traced if t not in ("measurement", "transition")]
        if unknown:
            raise ParameterError(
                "traced", f"traced entries must be 'measurement' or 'transition' (got {unknown})"
            )

    @classmethod
    def of_model(cls, model: StateSpaceModel) -> "SymbolicModel":
        """The CasADi parts of any :class:`StateSpaceModel`, exact where the model says so.

        * measurement: the model's ``casadi_measurement`` ``(Function (x, p) -> z,
          u -> p)`` when set; else ``model.measurement`` traced with a CasADi
          symbol for ``x`` and ``u = None`` (a callable written with
          arithmetic, indexing and numpy ufuncs traces);
        * transition (only without ``translation``, which the MHE uses
          exactly): ``affine_transition`` ``x -> F x + b`` with ``(F, b)`` its
          per-step parameter; else ``model.transition`` traced with
          ``u = None`` and ``dt`` the parameter.

        Traced parts are listed in ``traced`` and checked at run time.  A
        callable that cannot be traced is refused with the fix (pass
        ``symbolic=SymbolicModel(...)``).
        """
        cm = getattr(model, "casadi_measurement", None)
        traced = []
        if cm is not None:
            h, hp = cm[0], (cm[1] if cm[0].n_in() == 2 else None)
        else:
            h, hp = _traced_measurement(model), None
            traced.append("measurement")
        f = fp = None
        if model.translation is None:
            if model.affine_transition is not None:
                f, fp = _affine_function(model.n_states), partial(_affine_parameters, model)
            else:
                f, fp = _traced_transition(model), _dt_parameter
                traced.append("transition")
        if not traced and f is None:
            return _symbolic_of(h, hp)
        return cls(h, hp, f, fp, tuple(traced))

    @property
    def n_states(self) -> int:
        return self.measurement.size1_in(0)

    @property
    def n_measurement_parameters(self) -> int:
        return self.measurement.size1_in(1) if self.measurement.n_in() == 2 else 0

    @property
    def n_transition_parameters(self) -> int:
        f = self.transition
        return 0 if f is None or f.n_in() == 1 else f.size1_in(1)

    def h_parameters(self, u: Any) -> np.ndarray:
        if self.n_measurement_parameters == 0:
            return np.zeros(0)
        return np.asarray(self.measurement_parameters(u), float).reshape(-1)

    def f_parameters(self, u: Any, dt: float) -> np.ndarray:
        if self.n_transition_parameters == 0:
            return np.zeros(0)
        return np.asarray(self.transition_parameters(u, dt), float).reshape(-1)


@lru_cache(maxsize=8)
def vortex_street_symbolic(flow) -> SymbolicModel:
    """The vortex street's CasADi measurement ``H(x, alpha)`` (Eqs. 5.18-5.20).

    ``flow`` is the :class:`workbench.flow.FoilInStreet` of the model; the
    parameter of ``H`` is the angle of attack ``u.alpha`` in effect at the
    measurement (:class:`~workbench.estimation.vortex_street.FoilInput`).
    """
    return SymbolicModel(flow.measurement_function(), _alpha_of)


def _alpha_of(u) -> np.ndarray:
    return np.array([float(u.alpha)])


#: Probe point of the trace check: ``x_i = TRACE_PROBE * i`` (and ``dt = TRACE_PROBE``).
TRACE_PROBE = 0.1
_TRACE_ERRORS = (
    TypeError,
    ValueError,
    IndexError,
    AttributeError,
    NotImplementedError,
    RuntimeError,
)


def _as_column(out, size: int, what: str) -> ca.SX:
    """The traced output of a model callable as an SX column of ``size`` entries."""
    if isinstance(out, np.ndarray) and out.dtype == object:
        out = ca.vertcat(*[ca.SX(e) for e in out.ravel()])
    out = ca.SX(out) if not isinstance(out, ca.SX) else out
    if out.numel() != size:
        raise ParameterError(
            "symbolic", f"the model's {what} traced to {out.numel()} outputs, expected {size}"
        )
    return ca.reshape(out, size, 1)


def _trace(fn, symbols: list, extra: tuple, size: int, what: str, name: str) -> ca.Function:
    """``fn(x row, *extra)`` traced over the CasADi ``symbols`` (``x`` first, then ``dt``).

    The trace is checked against the callable at a probe point: an operation
    that reads a symbol as a number (``float(x)`` gives NaN) is refused here.
    """
    x, rest = symbols[0], symbols[1:]
    args = [x.T, *extra[:1], *rest]
    try:
        with warnings.catch_warnings():  # casadi's notice on numpy functions of SX (checked below)
            warnings.simplefilter("ignore", FutureWarning)
            out = _as_column(fn(*args), size, what)
        traced = ca.Function(name, symbols, [out])
        probe = [TRACE_PROBE * np.arange(1.0, s.numel() + 1.0) for s in symbols]
        direct = np.asarray(fn(probe[0][None], *extra[:1], *probe[1:]), float).reshape(-1)
        value = np.asarray(traced(*probe), float).reshape(-1)
    except _TRACE_ERRORS as exc:
        raise ParameterError(
            "symbolic",
            f"the model's {what} cannot be traced with CasADi "
            f"symbols ({type(exc).__name__}: {exc}); give the MHE "
            f"symbolic=SymbolicModel(...) with CasADi Functions",
        ) from None
    if not (np.all(np.isfinite(value)) and np.allclose(value, direct, rtol=1e-9, atol=1e-12)):
        raise ParameterError(
            "symbolic",
            f"the model's {what} cannot be traced with CasADi "
            f"symbols (the trace gives {value.tolist()} at the probe point, the "
            f"callable {direct.tolist()}); give the MHE "
            f"symbolic=SymbolicModel(...) with CasADi Functions",
        )
    return traced


def _traced_measurement(model: StateSpaceModel) -> ca.Function:
    x = ca.SX.sym("x", model.n_states)
    return _trace(model.measurement, [x], (None,), model.n_measurements, "measurement", "h_traced")


def _traced_transition(model: StateSpaceModel) -> ca.Function:
    x = ca.SX.sym("x", model.n_states)
    dt = ca.SX.sym("dt")
    return _trace(model.transition, [x, dt], (None,), model.n_states, "transition", "f_traced")


def _dt_parameter(u, dt: float) -> np.ndarray:
    return np.array([float(dt)])


def _affine_function(n: int) -> ca.Function:
    """``f(x, q) = F x + b`` with ``q = (vec F column-major, b)``."""
    x = ca.SX.sym("x", n)
    q = ca.SX.sym("q", n * n + n)
    F = ca.reshape(q[: n * n], n, n)
    return ca.Function("f_affine", [x, q], [F @ x + q[n * n :]], ["x", "q"], ["x_next"])


def _affine_parameters(model: StateSpaceModel, u, dt: float) -> np.ndarray:
    F, b = model.affine_transition(u, dt)
    n = model.n_states
    F = np.asarray(F, float).reshape(n, n)
    return np.concatenate([F.ravel(order="F"), np.asarray(b, float).reshape(n)])


@lru_cache(maxsize=32)
def _symbolic_of(h, parameters) -> SymbolicModel:
    """One SymbolicModel per (Function, parameter map): the window NLPs are cached on it."""
    return SymbolicModel(h, parameters if h.n_in() == 2 else None)


def _with_jacobian(fn: ca.Function, n: int, k: int, name: str, value: bool) -> ca.Function:
    """``(x[, p]) -> ([fn,] d fn / d x)`` for a Function of ``x[n]`` and an optional ``p[k]``."""
    x = ca.SX.sym("x", n)
    args = [x, ca.SX.sym("p", k)] if k else [x]
    y = fn(*args)
    return ca.Function(name, args, ([y] if value else []) + [ca.jacobian(y, x)])


@lru_cache(maxsize=8)
def _h_jacobian(sym: SymbolicModel) -> ca.Function:
    """``(x[, p]) -> (h, d h / d x)`` of the CasADi measurement."""
    return _with_jacobian(
        sym.measurement, sym.n_states, sym.n_measurement_parameters, "h_jac", True
    )


@lru_cache(maxsize=8)
def _f_jacobian(sym: SymbolicModel) -> ca.Function:
    """``(x[, q]) -> d f / d x`` of the CasADi transition."""
    return _with_jacobian(sym.transition, sym.n_states, sym.n_transition_parameters, "f_jac", False)


class _BufferedFunction:
    """A numeric Function evaluated through preallocated numpy buffers.

    ``casadi.Function.buffer`` skips the DM conversions of a Python call
    (~70 us of the ~90 us of an (h, dh/dx) call; the evaluation itself is the
    same).  Inputs are dense; outputs come back as dense arrays (a structural
    zero is 0.0, as in ``DM.full()``) of the Function's output shapes.  One
    object per user: its buffers are overwritten by every call.
    """

    def __init__(self, fn: ca.Function) -> None:
        if not all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())):
            raise ValueError(f"{fn.name()}: buffered evaluation needs dense inputs")
        self._buffer, self._evaluate = fn.buffer()
        self._inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(a))
        self._layout = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            rows, cols = sp.get_triplet()
            self._layout.append((sp.shape, None if sp.is_dense() else (rows, cols)))

    def __call__(self, *args) -> list[np.ndarray]:
        for a, v in zip(self._inputs, args):
            a[:] = np.asarray(v, float).reshape(-1, order="F")
        self._evaluate()
        out = []
        for a, (shape, where) in zip(self._outputs, self._layout):
            if where is None:
                out.append(a.reshape(shape, order="F").copy())
            else:
                full = np.zeros(shape)
                full[where] = a
                out.append(full)
        return out
