"""Floquet multipliers of a periodic orbit from its monodromy matrix.

For an autonomous system the flow direction ``f(x_0)`` is an eigenvector of
the monodromy matrix with eigenvalue exactly 1 (the trivial multiplier): a
perturbation along the orbit neither grows nor decays.  Its distance from 1
and ``|M f - f| / |f|`` measure how accurate the monodromy matrix is; the other
multipliers decide orbital stability (all ``|lambda| < 1``: stable).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FloquetResult", "floquet_analysis"]


@dataclass(frozen=True)
class FloquetResult:
    """Floquet multipliers of one orbit.

    Attributes
    ----------
    multipliers : ndarray (complex)
        All eigenvalues of the monodromy matrix, trivial one first, the rest
        by decreasing modulus.
    trivial : complex
        The multiplier closest to 1.
    trivial_error : float
        ``|trivial - 1|``.
    eigvec_residual : float
        ``|M f - f| / |f|`` at the orbit's first point.
    nontrivial : ndarray (complex)
    max_nontrivial_modulus : float
    stable : bool
        ``max_nontrivial_modulus < 1``.
    """

    multipliers: np.ndarray
    trivial: complex
    trivial_error: float
    eigvec_residual: float
    nontrivial: np.ndarray
    max_nontrivial_modulus: float
    stable: bool

    def to_dict(self) -> dict:
        def enc(z):
            return [float(z.real), float(z.imag)]
        return {"multipliers": [enc(z) for z in self.multipliers],
                "trivial_error": self.trivial_error, "eigvec_residual": self.eigvec_residual,
                "max_nontrivial_modulus": self.max_nontrivial_modulus, "stable": self.stable}


def floquet_analysis(monodromy: np.ndarray, f0: np.ndarray) -> FloquetResult:
    """Multipliers of ``monodromy`` with the trivial one identified.

    Parameters
    ----------
    monodromy : (n, n) array
        ``d phi_T / d x_0`` at the orbit point ``x_0``.
    f0 : (n,) array
        Vector field at ``x_0`` (the trivial eigenvector).

    Returns
    -------
    FloquetResult
    """
    M = np.asarray(monodromy, dtype=float)
    lam = np.linalg.eigvals(M)
    k = int(np.argmin(np.abs(lam - 1.0)))
    rest = np.delete(lam, k)
    rest = rest[np.argsort(-np.abs(rest))]
    f0 = np.asarray(f0, dtype=float)
    res = float(np.linalg.norm(M @ f0 - f0) / np.linalg.norm(f0))
    max_mod = float(np.max(np.abs(rest))) if rest.size else 0.0
    return FloquetResult(np.concatenate([[lam[k]], rest]), complex(lam[k]),
                         float(abs(lam[k] - 1.0)), res, rest, max_mod, bool(max_mod < 1.0))
