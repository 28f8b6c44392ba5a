"""Moving-horizon estimation (MHE) on the shared state-space model, with CasADi.

Beyond the dissertation (which filters on a grid, §5.2): over the last ``N``
nodes of the estimator's time line the MHE finds the maximum a-posteriori
state trajectory ``x_0 .. x_{L-1}`` (``L <= N`` nodes; a node per ``predict``,
carrying the measurement assimilated there, if any) by minimising one half
of the sum of squares of the whitened residuals

* arrival:      ``L_P^-1 rho(x_0 - xbar)``, the Gaussian ``N(xbar, P)`` carried forward;
* process:      ``L_Q^-1 rho(x_{j+1} - f_j(x_j))`` with ``Q = model.process_noise(dt_j)`` and
  ``f_j`` the model's exact translation ``x + s(u_j, dt_j)`` (Eq. 5.26 and the
  foil's known motion for the vortex street), or a CasADi transition;
* measurement:  ``M_j (z_j - h(x_j, p_j))``, ``h`` the model's CasADi measurement
  Function (the pressure differences of Eqs. 5.18-5.20 with their exact AD
  Jacobian), ``M_j`` the inverse Cholesky factor of ``R`` restricted to the
  channels used at node ``j`` (zero for NaN or gated channels);

subject to the prior box on the non-periodic components (bounds, not
penalties).  ``rho`` is the identity on ordinary components and the wrapped
residual ``rho(d) = (P / pi) sin(pi d / P)`` on a component of period ``P``
(the street phase ``phi``): ``d + O(d^3)``, smooth, and periodic, so an arrival
mean on the other side of ``+-pi`` costs what it should.

Solver (``MHEOptions.solver``): CasADi's ``sqpmethod`` with the ``qrqp`` QP
solver and the Gauss--Newton Hessian ``J^T J`` of the residuals (default; a
least-squares problem needs no second derivatives of ``h``, and the SQP has a
small fixed cost per iteration), or IPOPT with the same Hessian.  Each solve is
warm-started from the previous solution shifted by one node, the new node
predicted through the transition.

Arrival cost (our choice, documented): when node 0 leaves the window its
Gaussian ``N(xbar, P)`` is updated with its measurement by an extended-Kalman
step linearised at the window's current (smoothed) estimate of ``x_0``, then
carried to node 1 through the transition (``F = I`` for a translation) plus
``Q``.  On a linear-Gaussian model this is the Kalman filter's own recursion,
so the MHE equals the Kalman filter for every ``N``
(``tests/test_estimation_mhe.py``).

Covariance: the last node's block of ``(J^T J)^-1`` at the solution (the
Laplace approximation of the window posterior; exact for a linear-Gaussian
model).

Failure handling: a solve whose status is not success is never used.  Every
status is counted in ``counters.solver_status``; the fallback taken is
counted in ``counters.fallbacks``: ``"prediction"`` (keep the warm start, i.e.
the previous solution carried forward; the measurement stays in the window
for the next solve) or, after ``max_consecutive_failures`` failures in a row,
``"restart"`` (re-initialise the window from the arrival mean carried
forward).

Started from the prior's centre the MHE is a local method on a multimodal
posterior (the street is periodic in ``phi`` and a close weak vortex reads like
a far strong one, §5.5.2); :class:`GridStartedMHE` runs a global estimator
(the grid filter) until its posterior is concentrated and hands over to the
MHE with the grid's mode and covariance as the arrival cost.
"""

from __future__ import annotations

import numpy as np

from .estimator import GridStartedMHE, MHECounters, MovingHorizonEstimator
from .model import SymbolicModel, vortex_street_symbolic
from .window import DEFAULT_HORIZON, SOLVERS, MHEOptions

__all__ = [
    "MHEOptions",
    "SymbolicModel",
    "MHECounters",
    "MovingHorizonEstimator",
    "GridStartedMHE",
    "vortex_street_symbolic",
    "SOLVERS",
    "DEFAULT_HORIZON",
    "DEFAULT_HANDOVER_FRACTION",
]


# --------------------------------------------------------------------------- registry
#: Options of the two registered specs besides the screening ones (``gate_sigma``, ...).
_MHE_OPTIONS = (
    "horizon",
    "solver",
    "max_iter",
    "tol",
    "decrement_tol",
    "max_consecutive_failures",
    "evaluation",
    "symbolic",
)
#: ``mhe`` hands over when every posterior sd is below this fraction of the prior's.
DEFAULT_HANDOVER_FRACTION = 0.2


def _mhe_options(req) -> tuple[MHEOptions, SymbolicModel, dict]:
    o = req.options
    opts = MHEOptions(**{k: o[k] for k in _MHE_OPTIONS if k in o and k != "symbolic"})
    sym = o.get("symbolic") or SymbolicModel.of_model(req.model)
    screen = {k: o[k] for k in ("gate_sigma", "max_consecutive_rejections") if k in o}
    return opts, sym, screen


def _build_cold(req) -> MovingHorizonEstimator:
    """``mhe-cold``: the MHE alone, its arrival cost the prior's mean and covariance."""
    opts, sym, screen = _mhe_options(req)
    mean, cov = req.prior.moments()
    box = req.prior.bounds()
    lower, upper = (None, None) if box is None else box
    return MovingHorizonEstimator(
        req.model, mean, cov, sym, lower=lower, upper=upper, options=opts, **screen
    )


def _build_grid_started(req) -> GridStartedMHE:
    """``mhe``: the initialiser (``grid-moving-cell`` by default) until concentrated, then the MHE."""
    from ..factory import make_estimator

    opts, sym, screen = _mhe_options(req)
    o = req.options
    init = make_estimator(
        o.get("initialiser", "grid-moving-cell"),
        req.model,
        req.prior,
        rng=req.rng,
        grid_size=req.grid_size,
        grid_bounds=req.grid_bounds,
        n_particles=req.n_particles,
        **screen,
        **dict(o.get("initialiser_options", {})),
    )
    _, cov = req.prior.moments()
    sd = o.get("handover_sd")
    if sd is None:
        sd = o.get("handover_fraction", DEFAULT_HANDOVER_FRACTION) * np.sqrt(np.diag(cov))
    box = req.prior.bounds()
    lower, upper = (None, None) if box is None else box

    def make(x0, P0):
        return MovingHorizonEstimator(
            req.model, x0, P0, sym, lower=lower, upper=upper, options=opts, **screen
        )

    return GridStartedMHE(init, make, sd)


def _register() -> None:
    from ..registry import EstimatorSpec, register_estimator

    register_estimator(
        EstimatorSpec(
            "mhe",
            _build_grid_started,
            family="optimisation",
            summary="moving-horizon estimation (CasADi SQP, Gauss-Newton) started from a grid filter's "
            "mode and covariance once its posterior is concentrated",
            options=_MHE_OPTIONS
            + ("initialiser", "initialiser_options", "handover_sd", "handover_fraction"),
        ),
        replace=True,
    )
    register_estimator(
        EstimatorSpec(
            "mhe-cold",
            _build_cold,
            family="optimisation",
            summary="moving-horizon estimation from the prior's centre and covariance (local: may "
            "settle on a wrong mode of a multimodal posterior)",
            options=_MHE_OPTIONS,
        ),
        replace=True,
    )


_register()
