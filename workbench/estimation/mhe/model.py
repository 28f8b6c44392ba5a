"""The CasADi parts of a state-space model that the moving-horizon estimator needs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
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
    """

    measurement: ca.Function
    measurement_parameters: Callable[[Any], np.ndarray] | None = None
    transition: ca.Function | None = None
    transition_parameters: Callable[[Any, float], np.ndarray] | None = None

    def __post_init__(self) -> None:
        h = self.measurement
        if not isinstance(h, ca.Function) or h.n_in() not in (1, 2) or h.n_out() < 1:
            raise ParameterError("measurement", "measurement must be a casadi.Function "
                                 "h(x) -> z or h(x, p) -> z")
        if h.n_in() == 2 and self.measurement_parameters is None:
            raise ParameterError("measurement_parameters", "measurement takes a parameter p; "
                                 "give measurement_parameters: u -> p")
        f = self.transition
        if f is not None:
            if not isinstance(f, ca.Function) or f.n_in() not in (1, 2):
                raise ParameterError("transition", "transition must be a casadi.Function "
                                     "f(x) -> x' or f(x, q) -> x'")
            if f.n_in() == 2 and self.transition_parameters is None:
                raise ParameterError("transition_parameters", "transition takes a parameter q; "
                                     "give transition_parameters: (u, dt) -> q")

    @classmethod
    def of_model(cls, model: StateSpaceModel) -> "SymbolicModel":
        """From the model's ``casadi_measurement`` ``(Function (x, p) -> z, u -> p)``."""
        cm = getattr(model, "casadi_measurement", None)
        if cm is None:
            raise ParameterError("symbolic", "the model has no casadi_measurement; give the MHE a "
                                 "SymbolicModel (the CasADi measurement Function h(x[, p]) -> z)")
        return _symbolic_of(cm[0], cm[1])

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


@lru_cache(maxsize=32)
def _symbolic_of(h, parameters) -> SymbolicModel:
    """One SymbolicModel per (Function, parameter map): the window NLPs are cached on it."""
    return SymbolicModel(h, parameters if h.n_in() == 2 else None)


def _cse_measurement(sym: SymbolicModel) -> ca.Function:
    """The measurement with common subexpressions eliminated (``casadi.cse``)."""
    h = sym.measurement
    x = ca.SX.sym("x", sym.n_states)
    if sym.n_measurement_parameters:
        p = ca.SX.sym("p", sym.n_measurement_parameters)
        return ca.Function("h_cse", [x, p], [ca.cse(h(x, p))])
    return ca.Function("h_cse", [x], [ca.cse(h(x))])


def _with_jacobian(fn: ca.Function, n: int, k: int, name: str, value: bool) -> ca.Function:
    """``(x[, p]) -> ([fn,] d fn / d x)`` for a Function of ``x[n]`` and an optional ``p[k]``."""
    x = ca.SX.sym("x", n)
    args = [x, ca.SX.sym("p", k)] if k else [x]
    y = fn(*args)
    return ca.Function(name, args, ([y] if value else []) + [ca.jacobian(y, x)])


@lru_cache(maxsize=8)
def _h_jacobian(sym: SymbolicModel) -> ca.Function:
    """``(x[, p]) -> (h, d h / d x)`` of the CasADi measurement."""
    return _with_jacobian(sym.measurement, sym.n_states, sym.n_measurement_parameters, "h_jac", True)


@lru_cache(maxsize=8)
def _f_jacobian(sym: SymbolicModel) -> ca.Function:
    """``(x[, q]) -> d f / d x`` of the CasADi transition."""
    return _with_jacobian(sym.transition, sym.n_states, sym.n_transition_parameters, "f_jac", False)
