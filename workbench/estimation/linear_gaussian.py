"""A linear-Gaussian test model and its exact Kalman-filter reference.

On ``x' = F x + G u + w``, ``z = H x + v`` with Gaussian noise the posterior
is Gaussian and the Kalman filter (filterpy's :class:`KalmanFilter`) is
exact, so the grid, unscented and particle filters can be checked against
it (the cross-method tests of STYLE.md, after filterpy's
``test_ukf_ekf_comparison``). The dynamics is ``dx/dt = A x + B u`` held
over a step: ``F = expm(A dt)``, ``G = int_0^dt expm(A s) ds B``; the process
noise added after the step is ``w ~ N(0, Q)`` with either ``Q = diag(q) dt``
(diffusion rates ``q``, as the dissertation's blur) or the exact
discretisation of a continuous white-noise intensity ``Qc``,
``Q = int_0^dt expm(A s) Qc expm(A s)^T ds`` (Van Loan 1978), which is
correlated in general (the white-noise-acceleration tracker:
``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from filterpy.kalman import KalmanFilter

from workbench.params import ParameterError, check_spd

from .statespace import StateSpaceModel, check_covariance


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
    q : array (n,), optional
        Process-noise variance rates; ``Q = diag(q) dt``.
    Qc : array (n, n), optional
        Continuous white-noise intensity (symmetric positive semi-definite);
        ``Q`` is its exact discretisation. Exactly one of ``q`` and ``Qc``.
    """

    A: np.ndarray
    B: np.ndarray
    H: np.ndarray
    R: np.ndarray
    q: np.ndarray | None = None
    Qc: np.ndarray | None = None

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, float))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParameterError("A", f"A must be square (got shape {A.shape})")
        B = np.asarray(self.B, float).reshape(n, -1)
        H = np.atleast_2d(np.asarray(self.H, float))
        if H.shape[1] != n:
            raise ParameterError("H", f"H must have {n} columns (got shape {H.shape})")
        R = check_spd(
            "R", self.R, size=H.shape[0], diagonal=True, what="measurement-noise covariance"
        )
        for name, v in (("A", A), ("B", B), ("H", H), ("R", R)):
            object.__setattr__(self, name, v)
        if (self.q is None) == (self.Qc is None):
            raise ParameterError(
                "q",
                "give exactly one of q (diffusion rates) and Qc (continuous white-noise intensity)",
            )
        if self.q is not None:
            q = np.asarray(self.q, float).reshape(-1)
            if q.shape != (n,) or not np.all(np.isfinite(q)) or np.any(q < 0):
                raise ParameterError(
                    "q", f"q must be {n} finite rates >= 0 (got {np.asarray(self.q).tolist()})"
                )
            object.__setattr__(self, "q", q)
        else:
            object.__setattr__(
                self,
                "Qc",
                check_covariance("Qc", self.Qc, n, what="continuous white-noise intensity"),
            )
        object.__setattr__(self, "_cache", {})

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, G)`` of the step ``dt`` by the augmented matrix exponential (Van Loan), cached per ``dt``."""
        key = ("FG", float(dt))
        if key not in self._cache:
            n, k = self.B.shape
            M = np.zeros((n + k, n + k))
            M[:n, :n], M[:n, n:] = self.A, self.B
            E = scipy.linalg.expm(M * dt)
            self._cache[key] = (E[:n, :n], E[:n, n:])
        return self._cache[key]

    def process_cov(self, dt: float) -> np.ndarray:
        """``Q`` of the step ``dt``: ``diag(q) dt``, or Van Loan's exact discretisation of ``Qc``."""
        if self.q is not None:
            return np.diag(self.q * dt)
        key = ("Q", float(dt))
        if key not in self._cache:
            n = self.n
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n], M[:n, n:], M[n:, n:] = -self.A, self.Qc, self.A.T
            E = scipy.linalg.expm(M * dt)
            F = E[n:, n:].T
            Q = F @ E[:n, n:]
            self._cache[key] = 0.5 * (Q + Q.T)
        return self._cache[key]

    def is_translation(self) -> bool:
        """True when ``A == 0``: the step is a uniform translation ``x + B u dt``."""
        return not np.any(self.A)

    def model(self) -> StateSpaceModel:
        """The system as a :class:`StateSpaceModel` (non-periodic states)."""
        names = tuple(f"x{i}" for i in range(self.n))

        def affine(u, dt):
            F, G = self.discretise(dt)
            return F, G @ np.atleast_1d(np.asarray(u, float))

        def transition(x, u, dt):
            F, b = affine(u, dt)
            return x @ F.T + b

        def measurement(x, u):
            return x @ self.H.T

        translation = None
        if self.is_translation():

            def translation(u, dt):
                return self.B @ np.atleast_1d(u) * dt

        noise = (
            dict(diffusion=self.q) if self.q is not None else dict(process_noise=self.process_cov)
        )
        return StateSpaceModel(
            names,
            (None,) * self.n,
            transition,
            measurement,
            self.R,
            **noise,
            translation=translation,
            affine_transition=affine,
            measurement_key=lambda u: None,
        )

    def simulate(
        self, x0: np.ndarray, inputs: np.ndarray, dt: float, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Truth after each step and the measurement taken there.

        Returns ``x`` (K, n) and ``z`` (K, m) for the K rows of ``inputs``.
        """
        F, G = self.discretise(dt)
        x = np.asarray(x0, float).copy()
        xs, zs = [], []
        Lr = np.linalg.cholesky(self.R)
        lam, V = np.linalg.eigh(self.process_cov(dt))
        Lq = V * np.sqrt(np.clip(lam, 0.0, None))
        for u in np.atleast_2d(inputs):
            x = F @ x + G @ u + Lq @ rng.standard_normal(self.n)
            xs.append(x.copy())
            zs.append(self.H @ x + Lr @ rng.standard_normal(self.H.shape[0]))
        return np.array(xs), np.array(zs)


def kalman_reference(
    system: LinearGaussianSystem,
    x0: np.ndarray,
    P0: np.ndarray,
    inputs: np.ndarray,
    measurements: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact posterior means (K, n) and covariances (K, n, n) by filterpy's Kalman filter."""
    F, G = system.discretise(dt)
    kf = KalmanFilter(dim_x=system.n, dim_z=system.H.shape[0], dim_u=system.B.shape[1])
    kf.x, kf.P = np.asarray(x0, float).copy(), np.asarray(P0, float).copy()
    kf.F, kf.B, kf.H, kf.R = F, G, system.H, system.R
    kf.Q = system.process_cov(dt)
    means, covs = [], []
    for u, z in zip(np.atleast_2d(inputs), measurements):
        kf.predict(u=u)
        kf.update(z)
        means.append(kf.x.copy())
        covs.append(kf.P.copy())
    return np.array(means), np.array(covs)
