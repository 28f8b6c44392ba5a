"""``make_estimator``: any registered estimator, for any model, from a prior.

Each name builds one filter on the same model and prior, so a problem or a
test can loop over ``ESTIMATORS`` and demand comparable answers. The
built-in specs (registered here; see :mod:`workbench.estimation.registry`
for the registration hook other modules use):

``grid``              fixed grid, order-1 shift / semi-Lagrangian forecast, node likelihood
``grid-tempered``     the same with ``R`` inflated by ``tempering`` (default 4)
``grid-cell``         fixed grid, cell-averaged likelihood (R + in-cell variance of h)
``grid-moving``       grid moving with the dynamics (a translation: no interpolation), node likelihood
``grid-moving-cell``  moving grid and cell-averaged likelihood
``grid-fine``         moving grid on a fine grid (default 2^18 cells; 100 x 100 x 50 in the benchmark)
``ukf``               unscented Kalman filter from the prior's mean and covariance
``particle``          bootstrap (SIR) filter, systematic resampling
``particle-regularised``  regularised filter (Liu--West-shrunk kernel roughening)
``particle-progressive``  regularised filter with progressive correction of sharp likelihoods
``ukf-local``         (special: needs ``truth``) the UKF started near the truth, mean drawn from
                      ``N(truth, diag(local_prior_sd^2))``, covariance ``diag(local_prior_sd^2)`` --
                      the UKF's local performance, not a fair global competitor

The legacy names of the vortex-street benchmark stay valid: :class:`PriorBox`
(the §5.2.2 box over ``phi``, ``y_v``, ``gamma``, converted to a
:class:`~workbench.estimation.priors.BoxPrior`), :class:`GridSize` and
:class:`EstimatorSettings` (passed as ``settings=``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.params import ParameterError, check_int, check_positive

from .grid import DEFAULT_MAX_BYTES, GridAxis, GridBayesFilter, GridFilterOptions
from .particle import ParticleFilter, ParticleOptions
from .priors import BoxPrior, as_prior
from .registry import (
    ESTIMATORS,
    EstimatorRequest,
    EstimatorSpec,
    estimator_spec,
    register_estimator,
)
from .statespace import StateSpaceModel
from .ukf import UKFOptions, UnscentedFilter

__all__ = [
    "ESTIMATORS",
    "EstimatorSettings",
    "GridSize",
    "PriorBox",
    "default_grid_size",
    "grid_axes",
    "make_estimator",
]

#: Cells of a grid when ``grid_size`` is not given: ``round(DEFAULT_GRID_CELLS ** (1/n))``
#: nodes per axis (16384 in 1-D, 128 x 128 in 2-D, 25^3 in 3-D).
DEFAULT_GRID_CELLS = 2**14
#: Cells of ``grid-fine`` when no size is given.
DEFAULT_FINE_GRID_CELLS = 2**18
#: Particles when ``n_particles`` is not given.
DEFAULT_N_PARTICLES = 2000
#: ``R`` multiplier of ``grid-tempered``.
DEFAULT_TEMPERING = 4.0
#: Prior standard deviations of ``ukf-local`` on the vortex street (rad, m, m^2/s).
DEFAULT_LOCAL_PRIOR_SD = (0.3, 0.02, 0.01)


# --------------------------------------------------------------------------- legacy names
@dataclass(frozen=True)
class GridSize:
    """Grid sizes of the Bayesian filter, ``(m_phi, m_y, m_gamma)`` (30 x 30 x 15, §5.5.1)."""

    m_phi: int = 30  #: nodes on the periodic phase axis
    m_y: int = 30  #: nodes on the cross-stream axis
    m_gamma: int = 15  #: nodes on the strength axis

    def __post_init__(self) -> None:
        for name in ("m_phi", "m_y", "m_gamma"):
            # Local names: from_mapping prefixes the key the user wrote (grid., fine_grid.).
            check_int(name, getattr(self, name), minimum=2, what="grid nodes on this axis")

    @property
    def sizes(self) -> tuple[int, int, int]:
        return (self.m_phi, self.m_y, self.m_gamma)


@dataclass(frozen=True)
class PriorBox:
    """The uniform prior over ``phi in [-pi, pi)``, ``y_v`` and ``gamma`` ranges (§5.2.2).

    The vortex-street form of :class:`~workbench.estimation.priors.BoxPrior`
    (see :meth:`to_box_prior`); ``make_estimator`` accepts either.
    """

    y_v_min: float
    y_v_max: float
    gamma_min: float
    gamma_max: float

    def __post_init__(self) -> None:
        # Keys are the local field names (from_mapping prefixes a nested box's, "prior.").
        if not (self.y_v_min < self.y_v_max):
            raise ParameterError(
                "y_v_min",
                f"y_v_min must be < y_v_max (got {self.y_v_min!r} >= {self.y_v_max!r})",
                self.y_v_min,
            )
        if not (self.gamma_min > 0.0):
            raise ParameterError(
                "gamma_min",
                f"gamma_min must be > 0 (got {self.gamma_min!r}); "
                "the vortex strength gamma is positive (§5.2.2)",
                self.gamma_min,
            )
        if not (self.gamma_max > self.gamma_min):
            raise ParameterError(
                "gamma_max",
                f"gamma_max must be > gamma_min (got {self.gamma_max!r} <= {self.gamma_min!r})",
                self.gamma_max,
            )

    @property
    def lower(self) -> np.ndarray:
        return np.array([-np.pi, self.y_v_min, self.gamma_min])

    @property
    def upper(self) -> np.ndarray:
        return np.array([np.pi, self.y_v_max, self.gamma_max])

    def to_box_prior(self) -> BoxPrior:
        """The equivalent :class:`BoxPrior` (``phi`` over its whole period)."""
        return BoxPrior([None, self.y_v_min, self.gamma_min], [None, self.y_v_max, self.gamma_max])

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Per-state flags: ``x`` is inside the box (phi always is)."""
        x = np.asarray(x, float)
        return (x >= self.lower) & (x <= self.upper) | np.array([True, False, False])

    def axes(self, sizes: tuple[int, int, int]) -> list[GridAxis]:
        """Grid axes of the box with ``sizes = (m_phi, m_y, m_gamma)``."""
        return [
            GridAxis("phi", -np.pi, np.pi, sizes[0], periodic=True),
            GridAxis("y_v", self.y_v_min, self.y_v_max, sizes[1]),
            GridAxis("gamma", self.gamma_min, self.gamma_max, sizes[2]),
        ]


@dataclass(frozen=True)
class EstimatorSettings:
    """Numerical settings of the vortex-street benchmark, passed as ``settings=`` (legacy bundle).

    Parameters
    ----------
    grid : (m_phi, m_y, m_gamma)
        Coarse grid (30 x 30 x 15, §5.5.1).
    fine_grid : (m_phi, m_y, m_gamma)
        Grid of ``grid-fine``.
    tempering : float
        ``R`` multiplier of ``grid-tempered``.
    n_particles : int
    gate_sigma : float or None
        Innovation gate, predictive standard deviations (None: off).
    max_bytes : float
        Memory budget of a grid.
    local_prior_sd : (phi, y_v, gamma)
        Prior standard deviations of ``ukf-local`` (rad, m, m^2/s).
    """

    grid: tuple[int, ...] = (30, 30, 15)
    fine_grid: tuple[int, ...] = (100, 100, 50)
    tempering: float = DEFAULT_TEMPERING
    n_particles: int = 1000
    gate_sigma: float | None = None
    max_bytes: float = DEFAULT_MAX_BYTES
    local_prior_sd: tuple[float, ...] = DEFAULT_LOCAL_PRIOR_SD

    def __post_init__(self) -> None:
        for name in ("grid", "fine_grid"):
            for s in getattr(self, name):
                check_int(f"{name} size", s, minimum=2, what="grid nodes per axis")
        check_positive("tempering", self.tempering, what="R inflation of grid-tempered")
        check_int("n_particles", self.n_particles, minimum=2, what="number of particles")


# --------------------------------------------------------------------------- the factory
def default_grid_size(n: int, cells: int = DEFAULT_GRID_CELLS) -> tuple[int, ...]:
    """``n`` equal axis sizes with about ``cells`` cells in all (at least 4 per axis)."""
    return (max(4, int(round(cells ** (1.0 / n)))),) * n


def grid_axes(model: StateSpaceModel, size, bounds) -> list[GridAxis]:
    """Axes of a grid over ``bounds = (lower, upper)`` with ``size`` nodes per axis.

    Periodic components always span their period ``[-P/2, P/2)`` (their bounds
    may be ``None``/NaN); the other bounds must be finite with ``lower < upper``.
    """
    n = model.n_states
    lower, upper = bounds
    axes = []
    for i, (name, p) in enumerate(zip(model.state_names, model.periods)):
        if p is not None:
            axes.append(GridAxis(name, -0.5 * p, 0.5 * p, int(size[i]), periodic=True))
            continue
        lo, hi = float(lower[i]), float(upper[i])
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ParameterError(
                "grid_bounds",
                f"grid_bounds must be finite on the non-periodic "
                f"component {name} (got lower={lo!r}, upper={hi!r})",
                bounds,
            )
        if not lo < hi:
            raise ParameterError(
                "grid_bounds",
                f"grid_bounds need lower < upper on {name} (got {lo!r} >= {hi!r})",
                bounds,
            )
        axes.append(GridAxis(name, lo, hi, int(size[i])))
    return axes


def _check_bounds(model: StateSpaceModel, grid_bounds) -> tuple[np.ndarray, np.ndarray] | None:
    """``grid_bounds`` as two float vectors (NaN on periodic components given as None), or raise."""
    if grid_bounds is None:
        return None
    n = model.n_states
    try:
        lower, upper = grid_bounds
        lo = np.array(
            [np.nan if v is None else float(v) for v in np.atleast_1d(np.asarray(lower, object))]
        )
        hi = np.array(
            [np.nan if v is None else float(v) for v in np.atleast_1d(np.asarray(upper, object))]
        )
    except (TypeError, ValueError):
        raise ParameterError(
            "grid_bounds",
            f"grid_bounds must be a pair (lower, upper) of {n} numbers each (got {grid_bounds!r})",
            grid_bounds,
        ) from None
    if lo.size != n or hi.size != n:
        raise ParameterError(
            "grid_bounds",
            f"grid_bounds must give {n} lower and {n} upper bounds, one "
            f"per state {model.state_names} (got {lo.size} and {hi.size})",
            grid_bounds,
        )
    for i, (name, p) in enumerate(zip(model.state_names, model.periods)):
        if p is None and not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] < hi[i]):
            raise ParameterError(
                "grid_bounds",
                f"grid_bounds on {name} must be finite with lower < upper "
                f"(got lower={lo[i]!r}, upper={hi[i]!r})",
                grid_bounds,
            )
    return lo, hi


def make_estimator(
    name: str,
    model: StateSpaceModel,
    prior: Any,
    *,
    rng=None,
    grid_size=None,
    grid_bounds=None,
    n_particles=None,
    **options,
):
    """Build the estimator registered as ``name`` on ``model``, started from ``prior``.

    Parameters
    ----------
    name : str
        One of ``ESTIMATORS`` (or a special spec such as ``"ukf-local"``).
    model : StateSpaceModel
        Any dimension.
    prior : BoxPrior, GaussianPrior, LogDensityPrior (or the legacy PriorBox)
        Must have one component per state.
    rng : numpy.random.Generator or int, optional
        Source of randomness of the particle filters (and ``ukf-local``); an
        int seeds ``default_rng``; ``None`` uses ``default_rng(0)`` (reproducible).
    grid_size : sequence of int, optional
        Nodes per axis of a grid estimator (default :func:`default_grid_size`).
    grid_bounds : (lower, upper), optional
        The grid's box; required for a grid with a prior that has no box
        (a Gaussian). Periodic components always span their period.
    n_particles : int, optional
        Particles of a particle filter (default 2000).
    **options
        Estimator-specific options (``gate_sigma``, ``tempering``, ``max_bytes``,
        ``resampling``, ``alpha``, ...); unknown ones are refused with the list.

    ``rng``, ``grid_size``, ``grid_bounds`` and ``n_particles`` are accepted by
    every estimator and used by those they apply to, so one call can loop over
    ``ESTIMATORS``.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.estimation import GaussianPrior, StateSpaceModel
    >>> model = StateSpaceModel(("x",), (None,), lambda x, u, dt: x, lambda x, u: x, R=1.0,
    ...                         process_noise=0.1)
    >>> f = make_estimator("grid", model, GaussianPrior([0.0], [[1.0]]),
    ...                    grid_size=(401,), grid_bounds=([-8.0], [8.0]))
    >>> f.predict(None, 1.0); _ = f.update(np.array([1.0]))
    >>> round(float(f.estimate().mean[0]), 3)  # Kalman: 1.1 / 2.1
    0.524
    """
    spec = estimator_spec(name)
    if not isinstance(model, StateSpaceModel):
        raise ParameterError(
            "model", f"model must be a StateSpaceModel (got {type(model).__name__})"
        )
    settings = options.pop("settings", None)
    if settings is not None and not isinstance(settings, EstimatorSettings):
        raise ParameterError(
            "settings", f"settings must be an EstimatorSettings (got {type(settings).__name__})"
        )
    unknown = sorted(set(options) - set(spec.accepted_options))
    if unknown:
        raise ParameterError(
            unknown[0],
            f"unknown option(s) {unknown} for estimator {name!r}; valid: "
            f"{sorted(spec.accepted_options)} (and rng, grid_size, grid_bounds, n_particles)",
        )
    missing = [r for r in spec.requires if r not in options]
    if missing:
        raise ParameterError(missing[0], f"estimator {name!r} needs {missing}")
    p = as_prior(prior).resolve(model)
    if rng is None:
        rng = np.random.default_rng(0)
    elif isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        rng = np.random.default_rng(int(rng))
    elif not isinstance(rng, np.random.Generator):
        raise ParameterError(
            "rng", f"rng must be a numpy.random.Generator or an int seed (got {type(rng).__name__})"
        )
    if settings is not None:  # the legacy bundle fills what was not given explicitly
        if grid_size is None:
            grid_size = settings.fine_grid if name == "grid-fine" else settings.grid
        n_particles = settings.n_particles if n_particles is None else n_particles
        defaults = {
            "gate_sigma": settings.gate_sigma,
            "max_bytes": settings.max_bytes,
            "tempering": settings.tempering,
            "local_prior_sd": settings.local_prior_sd,
        }
        for k, v in defaults.items():
            if k in spec.accepted_options:
                options.setdefault(k, v)
    if grid_size is not None:
        gs = np.atleast_1d(np.asarray(grid_size, dtype=object))
        if gs.size != model.n_states:
            raise ParameterError(
                "grid_size",
                f"grid_size must have {model.n_states} entries, one per state "
                f"{model.state_names} (got {list(gs)})",
                grid_size,
            )
        for s in gs:
            check_int("grid_size", s, minimum=2, what="grid nodes per axis")
        grid_size = tuple(int(s) for s in gs)
    if n_particles is not None:
        n_particles = check_int("n_particles", n_particles, minimum=2, what="number of particles")
    req = EstimatorRequest(
        name=name,
        model=model,
        prior=p,
        rng=rng,
        grid_size=grid_size,
        grid_bounds=_check_bounds(model, grid_bounds),
        n_particles=n_particles,
        options=dict(options),
    )
    return spec.build(req)


# --------------------------------------------------------------------------- built-in specs
_SCREEN = ("gate_sigma", "max_consecutive_rejections")
_GRID_OPTIONS = ("tempering", "max_bytes", "blur_truncate", "credible_mass", "tabulate")
_UKF_OPTIONS = ("alpha", "beta", "kappa", "jitter", "max_jitter_tries", "credible_mass")
_PF_OPTIONS = (
    "resampling",
    "ess_threshold",
    "bandwidth_scale",
    "shrink",
    "max_stages",
    "credible_mass",
)


def _screen(req: EstimatorRequest) -> dict:
    return {k: req.options[k] for k in _SCREEN if k in req.options}


def _grid_builder(forecast: str, likelihood: str, *, tempered: bool = False, fine: bool = False):
    def build(req: EstimatorRequest) -> GridBayesFilter:
        model, prior = req.model, req.prior
        bounds = req.grid_bounds if req.grid_bounds is not None else prior.bounds()
        if bounds is None:
            raise ParameterError(
                "grid_bounds",
                f"estimator {req.name!r} needs a box: give grid_bounds="
                f"(lower, upper) for a {type(prior).__name__}, which has none",
            )
        size = req.grid_size or default_grid_size(
            model.n_states, DEFAULT_FINE_GRID_CELLS if fine else DEFAULT_GRID_CELLS
        )
        opts = GridFilterOptions(
            forecast=forecast,
            likelihood=likelihood,
            tempering=req.option("tempering", DEFAULT_TEMPERING) if tempered else 1.0,
            **{
                k: req.options[k]
                for k in ("max_bytes", "blur_truncate", "credible_mass", "tabulate")
                if k in req.options
            },
        )
        return GridBayesFilter(
            model, grid_axes(model, size, bounds), opts, prior=prior, **_screen(req)
        )

    return build


def _build_ukf(req: EstimatorRequest) -> UnscentedFilter:
    mean, cov = req.prior.moments()
    opts = UKFOptions(**{k: req.options[k] for k in _UKF_OPTIONS if k in req.options})
    return UnscentedFilter(req.model, mean, cov, opts, **_screen(req))


def _build_ukf_local(req: EstimatorRequest) -> UnscentedFilter:
    model = req.model
    truth = np.asarray(req.options["truth"], float).reshape(-1)
    if truth.shape != (model.n_states,) or not np.all(np.isfinite(truth)):
        raise ParameterError(
            "truth", f"truth must be {model.n_states} finite numbers (got {truth.tolist()})"
        )
    sd = np.asarray(req.option("local_prior_sd", DEFAULT_LOCAL_PRIOR_SD), float).reshape(-1)
    if sd.shape != (model.n_states,) or not np.all(sd > 0):
        raise ParameterError(
            "local_prior_sd",
            f"local_prior_sd must be {model.n_states} numbers > 0 (got {sd.tolist()})",
        )
    mean = model.wrap(truth + sd * req.rng.standard_normal(model.n_states))
    opts = UKFOptions(**{k: req.options[k] for k in _UKF_OPTIONS if k in req.options})
    return UnscentedFilter(model, mean, np.diag(sd**2), opts, **_screen(req))


def _particle_builder(regularise: bool, progressive: bool):
    def build(req: EstimatorRequest) -> ParticleFilter:
        n = req.n_particles or DEFAULT_N_PARTICLES
        opts = ParticleOptions(
            regularise=regularise,
            progressive=progressive,
            **{k: req.options[k] for k in _PF_OPTIONS if k in req.options},
        )
        return ParticleFilter.from_prior(req.model, req.prior, n, req.rng, opts, **_screen(req))

    return build


for _spec in (
    EstimatorSpec(
        "grid",
        _grid_builder("interpolate", "point"),
        family="grid",
        options=_GRID_OPTIONS,
        summary="fixed grid, order-1 shift or semi-Lagrangian forecast, node likelihood",
    ),
    EstimatorSpec(
        "grid-tempered",
        _grid_builder("interpolate", "point", tempered=True),
        family="grid",
        options=_GRID_OPTIONS,
        summary="fixed grid, R inflated by `tempering`",
    ),
    EstimatorSpec(
        "grid-cell",
        _grid_builder("interpolate", "cell"),
        family="grid",
        options=_GRID_OPTIONS,
        summary="fixed grid, cell-averaged likelihood",
    ),
    EstimatorSpec(
        "grid-moving",
        _grid_builder("moving", "point"),
        family="grid",
        options=_GRID_OPTIONS,
        summary="grid moving with the dynamics, node likelihood",
    ),
    EstimatorSpec(
        "grid-moving-cell",
        _grid_builder("moving", "cell"),
        family="grid",
        options=_GRID_OPTIONS,
        summary="moving grid, cell-averaged likelihood",
    ),
    EstimatorSpec(
        "grid-fine",
        _grid_builder("moving", "point", fine=True),
        family="grid",
        options=_GRID_OPTIONS,
        summary="moving grid on a fine grid",
    ),
    EstimatorSpec(
        "ukf",
        _build_ukf,
        family="gaussian",
        options=_UKF_OPTIONS,
        summary="unscented Kalman filter from the prior's mean and covariance",
    ),
    EstimatorSpec(
        "particle",
        _particle_builder(False, False),
        family="particle",
        options=_PF_OPTIONS,
        summary="bootstrap (SIR) particle filter",
    ),
    EstimatorSpec(
        "particle-regularised",
        _particle_builder(True, False),
        family="particle",
        options=_PF_OPTIONS,
        summary="regularised particle filter (Liu-West kernel)",
    ),
    EstimatorSpec(
        "particle-progressive",
        _particle_builder(True, True),
        family="particle",
        options=_PF_OPTIONS,
        summary="regularised particle filter with progressive correction",
    ),
    EstimatorSpec(
        "ukf-local",
        _build_ukf_local,
        family="gaussian",
        options=_UKF_OPTIONS + ("truth", "local_prior_sd"),
        requires=("truth",),
        summary="UKF started near the truth (local performance; needs truth)",
    ),
):
    register_estimator(_spec, replace=True)
