"""Unobservability index, condition number and weakest-observed direction (§5.4).

``ν = 1 / σ_min(W_o)`` (Free 2019, text after Eq. 5.28): the larger ν, the
worse the least-observable combination of states is observed.  Its
direction — the right singular vector of ``σ_min`` — says *which*
combination that is.  A singular or zero gramian is not an error: ν = ∞,
the condition number is ∞ and the unobservable subspace is returned.

Absolute values of ν depend on the horizon, the sampling rule and the state
and output scales; compare ν only between gramians computed the same way,
and report it with its scaling (``GramianEvaluator`` documents both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.io import to_jsonable
from workbench.params import ParameterError
from workbench.results import Result

__all__ = [
    "unobservability_indices",
    "ObservabilityIndices",
    "observability_indices",
    "unobservability_index",
    "DEFAULT_RANK_RTOL",
]

#: Singular values below ``rank_rtol · σ_max`` count as zero (unobservable).
#: Gramians from integrators carry relative errors ~1e-10, so directions
#: observed 1e12 times more weakly than the best one are numerically absent.
DEFAULT_RANK_RTOL = 1e-12


@dataclass(frozen=True)
class ObservabilityIndices(Result):
    """Scalar measures of one gramian.

    Attributes
    ----------
    singular_values : numpy.ndarray
        σ₁ ≥ … ≥ σ_n of the gramian.
    nu : float
        Unobservability index 1/σ_min; ``inf`` when singular, ``nan`` when
        the gramian is not finite.
    condition_number : float
        σ_max / σ_min; ``inf`` when singular (also for the zero gramian).
    weakest_direction : numpy.ndarray
        Unit vector of the least-observed state combination (largest-magnitude
        component positive).
    unobservable_directions : numpy.ndarray, shape (n, n − rank)
        Orthonormal basis of the numerically unobservable subspace.
    rank : int
        Number of singular values above ``rank_rtol · σ_max``.
    success : bool
        True when the gramian is finite (ν itself may be ∞).
    status : str
        ``"observable"``, ``"singular"``, ``"zero"`` or ``"non-finite"``.
    message : str
        Human-readable summary.
    """

    singular_values: np.ndarray
    nu: float
    condition_number: float
    weakest_direction: np.ndarray
    unobservable_directions: np.ndarray
    rank: int

    @property
    def observable(self) -> bool:
        """True when the gramian has full numerical rank."""
        return self.status == "observable"

    def to_dict(self) -> dict:
        """The fields as JSON data (:meth:`Result.to_dict`), the unobservable basis as a
        list of its direction vectors (one row per direction, not the matrix's columns)."""
        return {
            **super().to_dict(),
            "unobservable_directions": to_jsonable(self.unobservable_directions.T),
        }


def _normalise_sign(v: np.ndarray) -> np.ndarray:
    k = int(np.argmax(np.abs(v)))
    return v if v[k] >= 0 else -v


def observability_indices(W, *, rank_rtol: float = DEFAULT_RANK_RTOL) -> ObservabilityIndices:
    """ν, condition number, weakest direction and unobservable subspace of ``W``.

    Parameters
    ----------
    W : array_like, shape (n, n)
        Observability gramian (square; symmetric PSD for a true gramian).
    rank_rtol : float, optional
        Relative threshold in ``[0, 1)``: singular values ``≤ rank_rtol·σ_max``
        are treated as zero (default :data:`DEFAULT_RANK_RTOL`).

    Returns
    -------
    ObservabilityIndices

    Examples
    --------
    >>> r = observability_indices([[4.0, 0.0], [0.0, 0.5]])
    >>> r.nu, r.condition_number, r.weakest_direction.tolist()
    (2.0, 8.0, [0.0, 1.0])
    >>> observability_indices([[1.0, 0.0], [0.0, 0.0]]).nu
    inf
    """
    W = np.asarray(W, dtype=float)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] == 0:
        raise ParameterError("W", f"W must be a non-empty square matrix (got shape {W.shape})")
    if not (np.isfinite(rank_rtol) and 0.0 <= rank_rtol < 1.0):
        raise ParameterError(
            "rank_rtol",
            f"rank_rtol must be in [0, 1) (got {rank_rtol!r}); it is the "
            "relative singular-value threshold for 'unobservable'",
        )
    n = W.shape[0]
    if not np.all(np.isfinite(W)):
        nan_vec = np.full(n, np.nan)
        return ObservabilityIndices(
            np.full(n, np.nan),
            np.nan,
            np.nan,
            nan_vec,
            np.zeros((n, 0)),
            0,
            success=False,
            status="non-finite",
            message="gramian has non-finite entries (a simulation hit a "
            "singularity, e.g. a vortex core); nothing is reported",
        )
    _, s, Vt = np.linalg.svd(W)
    s_max = s[0]
    threshold = rank_rtol * s_max
    rank = int(np.sum(s > threshold)) if s_max > 0 else 0
    weakest = _normalise_sign(Vt[-1].copy())
    null = Vt[rank:].T.copy()
    if rank == n:
        nu = 1.0 / s[-1]
        cond = s_max / s[-1]
        status, msg = "observable", f"full rank {n}; nu = {nu:.6g}, cond = {cond:.6g}"
    elif rank == 0:
        nu, cond = np.inf, np.inf
        status, msg = "zero", "zero gramian: no direction is observed (nu = inf)"
    else:
        nu, cond = np.inf, np.inf
        status = "singular"
        msg = (
            f"rank {rank} < {n}: {n - rank} unobservable direction(s) (nu = inf); "
            f"weakest direction {np.round(weakest, 6).tolist()}"
        )
    return ObservabilityIndices(
        s, float(nu), float(cond), weakest, null, rank, status=status, message=msg
    )


def unobservability_index(W, *, rank_rtol: float = DEFAULT_RANK_RTOL) -> float:
    """ν = 1/σ_min(W), ``inf`` for a singular gramian (Free 2019, §5.4).

    Examples
    --------
    >>> unobservability_index([[2.0, 0.0], [0.0, 0.25]])
    4.0
    """
    return observability_indices(W, rank_rtol=rank_rtol).nu


def unobservability_indices(W, *, rank_rtol: float = DEFAULT_RANK_RTOL) -> np.ndarray:
    """ν = 1/σ_min of every gramian of a stack, by the rules of :func:`observability_indices`.

    Parameters
    ----------
    W : array_like, shape (K, n, n)
        Gramians (e.g. a map's, from :meth:`HorizonGramian.batch`).
    rank_rtol : float, optional
        As for :func:`observability_indices`.

    Returns
    -------
    numpy.ndarray, shape (K,)
        ν of each; ``inf`` when singular (σ_min ≤ rank_rtol·σ_max, or zero),
        ``nan`` when the gramian has non-finite entries — one batched SVD,
        equal to ``observability_indices(W[k]).nu`` for every k.

    Examples
    --------
    >>> unobservability_indices([[[2.0, 0.0], [0.0, 0.25]], [[1.0, 0.0], [0.0, 0.0]]]).tolist()
    [4.0, inf]
    """
    W = np.asarray(W, dtype=float)
    if W.ndim != 3 or W.shape[1] != W.shape[2] or W.shape[1] == 0:
        raise ParameterError(
            "W", f"W must be a stack of square matrices, shape (K, n, n) (got shape {W.shape})"
        )
    if not (np.isfinite(rank_rtol) and 0.0 <= rank_rtol < 1.0):
        raise ParameterError(
            "rank_rtol",
            f"rank_rtol must be in [0, 1) (got {rank_rtol!r}); it is "
            "the relative singular-value threshold for 'unobservable'",
        )
    finite = np.all(np.isfinite(W), axis=(1, 2))
    nu = np.full(W.shape[0], np.nan)
    if np.any(finite):
        s = np.linalg.svd(W[finite], compute_uv=False)
        s_max, s_min = s[:, 0], s[:, -1]
        full = (s_max > 0) & (s_min > rank_rtol * s_max)
        with np.errstate(divide="ignore"):
            nu[finite] = np.where(full, 1.0 / np.where(full, s_min, 1.0), np.inf)
    return nu
