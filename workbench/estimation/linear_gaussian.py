"""A linear-Gaussian test model and its exact Kalman-filter reference.

On ``x' = F x + G u + w``, ``z = H x + v`` with Gaussian noise the posterior
is Gaussian and the Kalman filter (filterpy's :class:`KalmanFilter`) is
exact, so the grid, unscented and particle filters can be checked against
it (the cross-method tests of STYLE.md, after filterpy's
``test_ukf_ekf_comparison``). The dynamics is ``dx/dt = A x + B u`` held
over a step: ``F = expm(A dt)``, ``G = int_0^dt expm(A s) ds B``; the process
noise is ``w ~ N(0, diag(q) dt)`` added after the step, as every filter here
does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from filterpy.kalman import KalmanFilter

from ._validation import ParameterError, check_spd
from .statespace import StateSpaceModel


@dataclass(frozen=True, eq=False)
class LinearGaussianSystem:
    """``dx/dt = A x + B u`` (u held over a step), ``z = H x + v``.

    Parameters
    ----------
    A : array (n, n)
    B : array (n, k)
    H : array (m, n)
    R : array (m, m)
        Measurement-noise covariance.
    q : array (n,)
        Process-noise variance rates; ``Q = diag(q) dt``.
    """

    A: np.ndarray
    B: np.ndarray
    H: np.ndarray
    R: np.ndarray
    q: np.ndarray

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, float))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParameterError("A", f"A must be square (got shape {A.shape})")
        B = np.asarray(self.B, float).reshape(n, -1)
        H = np.atleast_2d(np.asarray(self.H, float))
        if H.shape[1] != n:
            raise ParameterError("H", f"H must have {n} columns (got shape {H.shape})")
        R = check_spd("R", self.R, size=H.shape[0], what="measurement-noise covariance")
        q = np.asarray(self.q, float).reshape(n)
        for name, v in (("A", A), ("B", B), ("H", H), ("R", R)):
            object.__setattr__(self, name, v)
        object.__setattr__(self, "q", q)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, G)`` of the step ``dt`` by the augmented matrix exponential (Van Loan)."""
        n, k = self.B.shape
        M = np.zeros((n + k, n + k))
        M[:n, :n], M[:n, n:] = self.A, self.B
        E = scipy.linalg.expm(M * dt)
        return E[:n, :n], E[:n, n:]

    def is_translation(self) -> bool:
        """True when ``A == 0``: the step is a uniform translation ``x + B u dt``."""
        return not np.any(self.A)

    def model(self) -> StateSpaceModel:
        """The system as a :class:`StateSpaceModel` (non-periodic states)."""
        names = tuple(f"x{i}" for i in range(self.n))

        def transition(x, u, dt):
            F, G = self.discretise(dt)
            return x @ F.T + G @ np.atleast_1d(u)

        def measurement(x, u):
            return x @ self.H.T

        translation = None
        if self.is_translation():
            def translation(u, dt):
                return self.B @ np.atleast_1d(u) * dt
        return StateSpaceModel(names, (None,) * self.n, transition, measurement, self.R,
                               self.q, translation=translation)

    def simulate(self, x0: np.ndarray, inputs: np.ndarray, dt: float,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Truth after each step and the measurement taken there.

        Returns ``x`` (K, n) and ``z`` (K, m) for the K rows of ``inputs``.
        """
        F, G = self.discretise(dt)
        x = np.asarray(x0, float).copy()
        xs, zs = [], []
        Lr = np.linalg.cholesky(self.R)
        for u in np.atleast_2d(inputs):
            x = F @ x + G @ u + rng.standard_normal(self.n) * np.sqrt(self.q * dt)
            xs.append(x.copy())
            zs.append(self.H @ x + Lr @ rng.standard_normal(self.H.shape[0]))
        return np.array(xs), np.array(zs)


def kalman_reference(system: LinearGaussianSystem, x0: np.ndarray, P0: np.ndarray,
                     inputs: np.ndarray, measurements: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact posterior means (K, n) and covariances (K, n, n) by filterpy's Kalman filter."""
    F, G = system.discretise(dt)
    kf = KalmanFilter(dim_x=system.n, dim_z=system.H.shape[0], dim_u=system.B.shape[1])
    kf.x, kf.P = np.asarray(x0, float).copy(), np.asarray(P0, float).copy()
    kf.F, kf.B, kf.H, kf.R = F, G, system.H, system.R
    kf.Q = np.diag(system.q * dt)
    means, covs = [], []
    for u, z in zip(np.atleast_2d(inputs), measurements):
        kf.predict(u=u)
        kf.update(z)
        means.append(kf.x.copy())
        covs.append(kf.P.copy())
    return np.array(means), np.array(covs)
