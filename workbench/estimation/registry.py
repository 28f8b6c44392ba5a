"""The registry of estimator specs behind :func:`~workbench.estimation.make_estimator`.

An estimator is registered once, as an :class:`EstimatorSpec`: its name, a
one-line summary, the options it accepts and a ``build(request)`` function
that returns a ready filter (``predict(u, dt)``, ``update(z, u=None)``,
``estimate()``). :func:`~workbench.estimation.make_estimator` looks the name
up, checks the request once (prior against model, bounds, unknown options)
and calls ``build``; nothing parses names.

Registration hook (public)
--------------------------
A module that provides an estimator calls, at import::

    from workbench.estimation.registry import EstimatorSpec, register_estimator

    def _build_mhe(request):      # request: EstimatorRequest
        return MovingHorizonEstimator(request.model, request.prior, **request.options)

    register_estimator(EstimatorSpec(
        name="mhe", summary="moving-horizon estimation (CasADi + IPOPT)",
        build=_build_mhe, family="optimisation", options=("horizon", "solver_options")))

and, so that ``make_estimator("mhe", ...)`` works without importing the
module first, its dotted name is listed in :data:`PROVIDER_MODULES` (those
modules are imported the first time the registry is read; a provider that
is missing is skipped, so the list may name a module before it lands).

``ESTIMATORS`` is a live, read-only sequence of the names that can be built
from ``(model, prior)`` alone, for any model; specs that need more (such as
``ukf-local``, which needs the truth) are registered with ``requires`` and
listed only in :func:`estimator_names` with ``include_special=True``.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from workbench.params import ParameterError

__all__ = [
    "ESTIMATORS",
    "EstimatorRequest",
    "EstimatorSpec",
    "PROVIDER_MODULES",
    "estimator_names",
    "estimator_spec",
    "register_estimator",
]

#: Modules imported on the first look-up of the registry; each registers its specs at import.
#: ``workbench.estimation.mhe`` (issue 14) registers ``mhe`` and its cold-start variant.
PROVIDER_MODULES: list[str] = ["workbench.estimation.factory", "workbench.estimation.mhe"]

#: Options every estimator accepts (measurement screening, see ``protocol.ScreenedFilter``).
COMMON_OPTIONS = ("gate_sigma", "max_consecutive_rejections")


@dataclass(frozen=True)
class EstimatorRequest:
    """Everything ``make_estimator`` was given, checked, for a spec's ``build``.

    Attributes
    ----------
    name : str
        The registered name asked for.
    model : StateSpaceModel
    prior : Prior
        Already resolved against ``model`` (dimension and periods checked).
    rng : numpy.random.Generator
        The only source of randomness (``default_rng(0)`` when none was given).
    grid_size : tuple of int or None
        Nodes per axis, one per state (checked >= 2), if given.
    grid_bounds : (lower, upper) arrays or None
        Finite box of a grid, if given (periodic components span the period).
    n_particles : int or None
        If given (checked >= 2).
    options : mapping
        The spec-specific keyword options, already checked against ``spec.options``.
    """

    name: str
    model: Any
    prior: Any
    rng: np.random.Generator
    grid_size: tuple[int, ...] | None
    grid_bounds: tuple[np.ndarray, np.ndarray] | None
    n_particles: int | None
    options: Mapping[str, Any] = field(default_factory=dict)

    def option(self, key: str, default: Any) -> Any:
        """``options[key]`` if given, else ``default``."""
        return self.options.get(key, default)


@dataclass(frozen=True)
class EstimatorSpec:
    """One registered estimator.

    Parameters
    ----------
    name : str
        The name ``make_estimator`` is called with (lower case, ``-`` separated).
    build : callable ``EstimatorRequest -> estimator``
    summary : str
        One line for listings and reports.
    family : str
        ``"grid"``, ``"gaussian"``, ``"particle"``, ``"optimisation"``, ... (for
        grouping in reports; never used to dispatch).
    options : tuple of str
        Keyword options accepted besides :data:`COMMON_OPTIONS`; anything else
        is refused with this list.
    requires : tuple of str
        Options that must be given (a spec with requirements is not listed in
        ``ESTIMATORS``, which holds the names buildable from ``(model, prior)``).
    """

    name: str
    build: Callable[[EstimatorRequest], Any]
    summary: str = ""
    family: str = "other"
    options: tuple[str, ...] = ()
    requires: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or self.name != self.name.strip():
            raise ParameterError(
                "name", f"an estimator name must be a non-empty string (got {self.name!r})"
            )
        if not callable(self.build):
            raise ParameterError("build", f"build of estimator {self.name!r} must be callable")
        object.__setattr__(self, "options", tuple(self.options))
        object.__setattr__(self, "requires", tuple(self.requires))
        missing = [r for r in self.requires if r not in self.options]
        if missing:
            raise ParameterError(
                "requires",
                f"required options {missing} of {self.name!r} must also be listed in options",
            )

    @property
    def accepted_options(self) -> tuple[str, ...]:
        """Every keyword option this spec accepts."""
        return COMMON_OPTIONS + tuple(o for o in self.options if o not in COMMON_OPTIONS)


_SPECS: dict[str, EstimatorSpec] = {}
_loaded = False
_loading = False


def register_estimator(spec: EstimatorSpec, *, replace: bool = False) -> EstimatorSpec:
    """Add ``spec`` to the registry (the public registration hook); returns it.

    Raises ``ParameterError`` if the name is taken, unless ``replace=True``.
    """
    if not isinstance(spec, EstimatorSpec):
        raise ParameterError("spec", f"spec must be an EstimatorSpec (got {type(spec).__name__})")
    if spec.name in _SPECS and not replace and _SPECS[spec.name] is not spec:
        raise ParameterError(
            "name",
            f"an estimator named {spec.name!r} is already registered; pass "
            "replace=True to replace it",
        )
    _SPECS[spec.name] = spec
    return spec


def _load_providers() -> None:
    global _loaded, _loading
    if _loaded or _loading:
        return
    _loading = True
    try:
        for mod in list(PROVIDER_MODULES):
            try:
                importlib.import_module(mod)
            except ModuleNotFoundError as exc:
                if exc.name != mod:  # a provider that exists but fails to import is a real error
                    raise
        _loaded = True
    finally:
        _loading = False


def estimator_names(*, include_special: bool = False) -> tuple[str, ...]:
    """Registered names in registration order; ``include_special`` adds specs with ``requires``."""
    _load_providers()
    return tuple(n for n, s in _SPECS.items() if include_special or not s.requires)


def estimator_spec(name: str) -> EstimatorSpec:
    """The spec registered as ``name``; ``ParameterError`` listing the names otherwise."""
    _load_providers()
    spec = _SPECS.get(name) if isinstance(name, str) else None
    if spec is None:
        listed = ", ".join(repr(n) for n in _SPECS)
        raise ParameterError("name", f"estimator must be one of {listed} (got {name!r})", name)
    return spec


class _Names(Sequence):
    """Live read-only view of the general estimator names (a tuple-like sequence)."""

    def _names(self) -> tuple[str, ...]:
        return estimator_names()

    def __getitem__(self, i):
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __eq__(self, other: object) -> bool:
        return (
            tuple(self) == tuple(other)
            if isinstance(other, (tuple, list, _Names))
            else NotImplemented
        )

    def __hash__(self) -> int:
        return hash(self._names())

    def __repr__(self) -> str:
        return repr(self._names())


#: The names buildable by ``make_estimator(name, model, prior)`` for any model (live view).
ESTIMATORS: Sequence[str] = _Names()
