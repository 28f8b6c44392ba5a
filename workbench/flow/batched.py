"""The lateral-line measurement ``H(x, alpha)`` evaluated at many states at once, compiled.

A filter evaluates the pressure differences (Eqs. 5.18-5.20) at hundreds or
thousands of states per step, all at one angle of attack: the particles of a
particle filter, the moving nodes of a point-mass grid, the sigma points of a
UKF.  :class:`BatchedMeasurement` compiles
:meth:`FoilInStreet.measurement_function` -- the one formula, the same
CasADi graph the optimisers differentiate -- with
:func:`workbench.numeric.batch_kernel.batch_kernel`: the angle of attack is a
shared input (everything that depends on it only is computed once per call),
``(phi, y_v)`` are per point and ``gamma`` is the innermost loop (so a tensor
grid evaluates its ``gamma`` axis without repeating the rest), and the
street's complex cotangents are split by their addition theorems so that one
sine/cosine of the phase and one exponential of ``y_v`` per point replace the
48 transcendental functions CasADi evaluates per state (156 with its repeated
subgraphs); the arithmetic between them runs vectorised over blocks of
points.  Measured: ~0.07 us per state at 1000-3000 states (0.13-0.2 us before
the vectorised phases; the first version was 18x the vectorised numpy path and
50x CasADi's own evaluation); agreement with the CasADi Function ~1e-13
relative (tests/test_flow_batched.py).

On a tensor grid (:meth:`BatchedMeasurement.on_grid`: the nodes of a fixed or
a moved grid) the same Function is compiled by
:func:`workbench.numeric.batch_kernel.tensor_kernel`: terms of ``phi`` alone
are computed once per ``phi`` node, of ``y_v`` alone once per ``y_v`` node,
and ``H``, quadratic in ``gamma``, is evaluated by Horner's rule from
coefficients per ``(phi, y_v)`` pair: 392,000 operations on a 30 x 30 x 15
grid instead of 948,000, 2.4-3x faster than the point kernel at its nodes
(docs/numerics.md, "The moving grid's H").

A state that puts a sensor on a vortex core gives a non-finite value, written
as NaN inside the kernel (as :meth:`FoilInStreet.pressure_differences` does).

Examples
--------
>>> import numpy as np
>>> from workbench.flow import FoilInStreet
>>> flow = FoilInStreet()
>>> H = BatchedMeasurement(flow)
>>> x = np.array([[0.3, -0.05, 0.0605], [1.2, -0.1, 0.05]])
>>> ref = flow.pressure_differences(x[:, 0], x[:, 1], x[:, 2], 0.1)
>>> bool(np.allclose(H(x, 0.1), ref, rtol=1e-11, atol=1e-11))
True
"""

from __future__ import annotations

import math

import numpy as np

from workbench.numeric.batch_kernel import batch_kernel
from workbench.numeric.tensor_kernel import tensor_kernel
from workbench.params import ParameterError, check_finite

from .model import FoilInStreet

__all__ = ["BatchedMeasurement"]


class BatchedMeasurement:
    """Compiled batched ``H`` of a :class:`FoilInStreet` (Eqs. 5.18-5.20), Pa.

    Parameters
    ----------
    flow : FoilInStreet
    heave : bool
        Use ``measurement_function(heave=True)`` (the oncoming flow of a heaving foil,
        ``y_v_dot`` a shared input beside ``alpha``).

    The kernel is compiled on first use (seconds, once per machine: the generated
    source and Numba's cache are kept, see :func:`~workbench.numeric.batch_kernel.kernel_cache_dir`).
    """

    def __init__(self, flow: FoilInStreet, heave: bool = False) -> None:
        if not isinstance(flow, FoilInStreet):
            raise ParameterError("flow", f"flow must be a FoilInStreet (got {type(flow).__name__})")
        self.flow = flow
        self.heave = bool(heave)
        self._kernel = None
        self._grid_kernel = None

    def _levels(self, x_level: str) -> dict:
        levels = {"x": x_level, "alpha": "shared"}
        if self.heave:
            levels["y_v_dot"] = "shared"
        return levels

    @property
    def kernel(self):
        """The :class:`~workbench.numeric.batch_kernel.BatchKernel` of :meth:`__call__` (built on
        first use)."""
        if self._kernel is None:
            self._kernel = batch_kernel(
                self.flow.measurement_function(heave=self.heave),
                self._levels(("point", "point", "inner")),
                nonfinite_to_nan=True,
            )
        return self._kernel

    @property
    def grid_kernel(self):
        """The :class:`~workbench.numeric.batch_kernel.TensorKernel` of :meth:`on_grid` (built on
        first use): each term computed once per ``phi`` node, ``y_v`` node or ``(phi, y_v)`` pair
        it depends on, ``H`` a quadratic in ``gamma`` by Horner's rule."""
        if self._grid_kernel is None:
            self._grid_kernel = tensor_kernel(
                self.flow.measurement_function(heave=self.heave),
                self._levels("axis"),
                nonfinite_to_nan=True,
            )
        return self._grid_kernel

    def __getstate__(self):
        return {
            "flow": self.flow,
            "heave": self.heave,
            "_kernel": None,
            "_grid_kernel": None,
        }  # recompiled (cached) on use

    def _shared(self, alpha, y_v_dot) -> np.ndarray:
        # the common case (a finite Python float) without check_finite's array round trip
        a = alpha if type(alpha) is float and math.isfinite(alpha) else None
        if a is None:
            a = float(check_finite("alpha", alpha, what="the angle of attack in rad"))
        if not self.heave:
            return np.array([a])
        v = y_v_dot if type(y_v_dot) is float and math.isfinite(y_v_dot) else None
        if v is None:
            v = float(check_finite("y_v_dot", y_v_dot, what="the cross-stream rate in m/s"))
        return np.array([a, v])

    def __call__(self, x, alpha: float, *, y_v_dot: float = 0.0) -> np.ndarray:
        """``H`` at the states ``x`` (N, 3) = ``(phi, y_v, gamma)`` rows, one ``alpha``: (N, n_p)."""
        x = np.asarray(x, float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ParameterError(
                "x", f"x must be an (N, 3) array of (phi, y_v, gamma) rows (got shape {x.shape})"
            )
        return self.kernel(self._shared(alpha, y_v_dot), x[:, :2], x[:, 2:3, None])[:, 0, :]

    def on_grid(
        self, phi, y_v, gamma, alpha: float, *, y_v_dot: float = 0.0, out=None
    ) -> np.ndarray:
        """``H`` on the tensor grid ``phi x y_v x gamma``: (m_phi, m_y, m_gamma, n_p), as
        :meth:`FoilInStreet.pressure_differences_on_grid`.

        The axes may be any nodes (a moved grid, an irregular one).  ``out``: a C-contiguous
        float64 array of that shape to write into (a preallocated buffer), else a new one.
        """
        axes = []
        for name, a in (("phi", phi), ("y_v", y_v), ("gamma", gamma)):
            a = np.asarray(a, dtype=float)
            if a.ndim != 1:
                raise ParameterError(name, f"{name} must be a 1-D grid axis (got shape {a.shape})")
            axes.append(a if a.flags.c_contiguous else np.ascontiguousarray(a))
        return self.grid_kernel._evaluate(self._shared(alpha, y_v_dot), axes, out)
