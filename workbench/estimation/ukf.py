"""Unscented Kalman filter on the shared model, vectorised over the sigma points.

The scaled unscented transform of Julier (2002) / van der Merwe (2004) with
filterpy's conventions (:class:`filterpy.kalman.MerweScaledSigmaPoints`,
:class:`~filterpy.kalman.UnscentedKalmanFilter`), made angle-aware for the
periodic components (the phase ``phi`` of Eq. 5.23): the sigma points are
formed with a wrapped difference, the mean is circular, residuals are
wrapped and the correction is applied with a wrapping addition. The same
numbers as filterpy's UKF (tested to 1e-10 on a nonlinear model with an
angle), but each step evaluates the model once on all ``2n + 1`` sigma points
(filterpy calls ``fx`` and ``hx`` one point at a time) and does the
covariance algebra in a few array operations, so a step costs tens of
microseconds plus the model's own evaluations.

The covariance is symmetrised after every step and, if it is not numerically
positive definite, repaired by adding a diagonal jitter that grows until a
Cholesky factorisation succeeds; each repair is logged and counted
(``counters.n_covariance_repairs``), never silent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import lapack
from scipy.stats import norm

from workbench.params import (
    ParameterError,
    check_nonnegative,
    check_positive,
    check_range,
    check_spd,
)

from .protocol import ScreenedFilter, StateEstimate, logger
from .statespace import StateSpaceModel


def _cholesky_upper(A: np.ndarray) -> np.ndarray | None:
    """Upper Cholesky factor of the symmetric ``A`` (``None`` if it is not positive definite).

    LAPACK's ``potrf`` called directly: the same factor as ``np.linalg.cholesky(A).T``
    (same routine, lower triangle), without numpy's ~8 us of wrapping per call.
    """
    L, info = lapack.dpotrf(A, lower=1, clean=1)
    return L.T if info == 0 else None


@dataclass(frozen=True)
class UKFOptions:
    """Sigma-point and covariance-repair settings.

    Parameters
    ----------
    alpha, beta, kappa : float
        Merwe scaled sigma-point parameters (Julier's scaled UT); ``beta=2``
        is optimal for Gaussian priors, ``kappa = 3 - n`` is the classical
        choice but 0 keeps weights positive for n = 3.
    jitter : float
        First diagonal jitter, relative to ``max(1, mean diag P)``, tried when
        the covariance is not positive definite; multiplied by 10 until
        the Cholesky factorisation succeeds.
    max_jitter_tries : int
        Number of jitter increases before the repair gives up (raises).
    credible_mass : float
        Mass of the reported Gaussian credible intervals.
    """

    alpha: float = 0.5
    beta: float = 2.0
    kappa: float = 0.0
    jitter: float = 1e-12
    max_jitter_tries: int = 12
    credible_mass: float = 0.95

    def __post_init__(self) -> None:
        check_range("alpha", self.alpha, 0.0, 1.0, lo_inclusive=False, what="sigma-point spread")
        check_nonnegative("beta", self.beta, what="prior-distribution term of the UT")
        check_range("kappa", self.kappa, -2.0, 100.0, what="secondary sigma-point scaling")
        check_positive("jitter", self.jitter, what="relative diagonal jitter")
        check_range(
            "credible_mass", self.credible_mass, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False
        )


def merwe_weights(
    n: int, alpha: float, beta: float, kappa: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """``(lambda, Wm, Wc)`` of the scaled sigma points (filterpy's ``MerweScaledSigmaPoints``)."""
    lam = alpha**2 * (n + kappa) - n
    c = 0.5 / (n + lam)
    Wm = np.full(2 * n + 1, c)
    Wc = np.full(2 * n + 1, c)
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + (1.0 - alpha**2 + beta)
    return lam, Wm, Wc


class UnscentedFilter(ScreenedFilter):
    """Unscented Kalman filter with angle-aware mean, residual and state addition.

    Parameters
    ----------
    model : StateSpaceModel
    x0 : array (n,)
        Initial mean.
    P0 : array (n, n)
        Initial covariance (SPD).
    options : UKFOptions
    gate_sigma, max_consecutive_rejections
        Measurement screening (see ScreenedFilter).
    """

    def __init__(
        self,
        model: StateSpaceModel,
        x0: np.ndarray,
        P0: np.ndarray,
        options: UKFOptions = UKFOptions(),
        *,
        gate_sigma: float | None = None,
        max_consecutive_rejections: int = 10,
    ) -> None:
        super().__init__(
            model, gate_sigma=gate_sigma, max_consecutive_rejections=max_consecutive_rejections
        )
        n = model.n_states
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ParameterError("x0", f"x0 must be {n} finite numbers (got {x0.tolist()})")
        P0 = check_spd("P0", P0, size=n, diagonal=True, what="initial UKF covariance")
        self.options = options
        self._lam, self.Wm, self.Wc = merwe_weights(n, options.alpha, options.beta, options.kappa)
        # per periodic column: (index, period, half period, 2 pi / period, period / 2 pi)
        self._per = tuple(
            (i, p, 0.5 * p, 2 * np.pi / p, p / (2 * np.pi))
            for i, p in enumerate(model.periods)
            if p is not None
        )
        self._sqrt_c = float(np.sqrt(n + self._lam)) if n + self._lam > 0 else None
        self._R_diag = np.diag(model.R).copy()
        self._x = self._wrap(x0.copy())
        self._P = P0.copy()
        self._k_cred = float(norm.ppf(0.5 + 0.5 * options.credible_mass))
        self._sig_cache: tuple | None = None  # (x, P, sigma points), for update after predict
        self._chol: tuple | None = None  # (P, its upper Cholesky factor) from the last repair check
        self._q_cache: tuple | None = None  # (dt, Q(dt))
        self._z_cache: tuple | None = (
            None  # (sigma points, input key, their predicted measurements)
        )

    # -- small helpers (no-ops without periodic components) --------------------
    def _wrap(self, x: np.ndarray) -> np.ndarray:
        """Wrap the periodic columns of ``x`` *in place* (a temporary of this filter's own)
        into ``[-P/2, P/2)``: the arithmetic of :func:`wrap_periodic`, without its copy."""
        for i, p, h, _, _ in self._per:
            x[..., i] = (x[..., i] + h) % p - h
        return x

    def _mean(self, s: np.ndarray) -> np.ndarray:
        """Weighted mean of the sigma-point rows ``s``, circular on the periodic columns
        (the arithmetic of :func:`weighted_mean`, constants precomputed)."""
        w = self.Wm
        out = w @ s
        for i, _, _, to_ang, from_ang in self._per:
            ang = s[:, i] * to_ang
            out[i] = np.arctan2(w @ np.sin(ang), w @ np.cos(ang)) * from_ang
        return out

    def _make_pd(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Symmetrise ``A``; add growing diagonal jitter until Cholesky succeeds.

        Returns the (possibly repaired) matrix and its upper Cholesky factor.
        A repair is logged and counted.
        """
        A = 0.5 * (A + A.T)
        U = _cholesky_upper(A)
        if U is not None:
            return A, U
        scale = max(1.0, float(np.mean(np.abs(np.diag(A)))))
        eps = self.options.jitter * scale
        for _ in range(self.options.max_jitter_tries):
            Aj = A + eps * np.eye(len(A))
            U = _cholesky_upper(Aj)
            if U is None:
                eps *= 10.0
                continue
            self.counters.n_covariance_repairs += 1
            logger.warning("UKF covariance not positive definite: added jitter %.3g", eps)
            return Aj, U
        raise np.linalg.LinAlgError(
            f"UKF covariance could not be repaired with jitter up to {eps:.3g}; "
            f"eigenvalues {np.linalg.eigvalsh(A).tolist()}"
        )

    def _sigma_points(self) -> np.ndarray:
        """The ``2n + 1`` sigma points of the current mean and covariance (rows; wrapped)."""
        c = self._sig_cache
        if c is not None and c[0] is self._x and c[1] is self._P:
            return c[2]
        n = self.model.n_states
        c = self._chol
        if c is not None and c[0] is self._P and self._sqrt_c is not None:
            U = self._sqrt_c * c[1]  # chol((n + lam) P), P's factor already at hand
        else:
            U = self._make_pd((n + self._lam) * self._P)[1]
        s = np.empty((2 * n + 1, n))
        s[0] = self._x
        s[1 : n + 1] = self._x + U
        s[n + 1 :] = self._x - U
        self._wrap(s)
        self._sig_cache = (self._x, self._P, s)
        return s

    @property
    def x(self) -> np.ndarray:
        """Current mean."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """Current covariance."""
        return self._P.copy()

    def predict(self, u: Any, dt: float) -> None:
        """Unscented prediction over ``dt`` with input ``u`` and the model's ``Q(dt)``."""
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        sf = np.asarray(self.model.transition(self._sigma_points(), u, dt), dtype=float)
        x = self._mean(sf)
        d = self._wrap(sf - x)
        if self._q_cache is None or self._q_cache[0] != dt:
            self._q_cache = (dt, self.model.process_cov(dt))
        P = (d.T * self.Wc) @ d + self._q_cache[1]
        self._x = self._wrap(x)
        self._P, U = self._make_pd(P)
        self._chol = (self._P, U)

    def _predicted(self, u: Any):
        """Sigma points, their measurements, and the predicted measurement mean and covariance."""
        sig = self._sigma_points()
        key = self.model.input_key(u)
        c = self._z_cache  # the gate and the update share one evaluation of H
        if c is not None and c[0] is sig and c[1] == key:
            return c[2]
        zs = np.asarray(self.model.measurement(sig, u), dtype=float)
        zhat = self.Wm @ zs
        dz = zs - zhat
        self._z_cache = (sig, key, (sig, zs, zhat, dz))
        return sig, zs, zhat, dz

    def _predictive_mixture(self, u: Any):
        _, _, zhat, dz = self._predicted(u)
        S = self.Wc @ (dz * dz) + self._R_diag
        return np.ones(1), zhat[None, :], S[None, :]

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        sig, _, zhat, dz = self._predicted(u)
        if used.all():
            R = self.model.R
        else:
            dz, zhat, z = dz[:, used], zhat[used], z[used]
            R = self.model.R[np.ix_(used, used)]
        S = (dz.T * self.Wc) @ dz + R
        dx = self._wrap(sig - self._x)
        Pxz = (dx.T * self.Wc) @ dz
        _, _, Kt, info = lapack.dgesv(S, Pxz.T)  # LAPACK's gesv, as np.linalg.solve
        if info != 0:
            raise np.linalg.LinAlgError(f"UKF innovation covariance is singular: {S.tolist()}")
        K = Kt.T
        x = self._x + K @ (z - zhat)
        P = self._P - K @ S @ K.T
        self._x = self._wrap(x)
        self._P, U = self._make_pd(P)
        self._chol = (self._P, U)

    def estimate(self) -> StateEstimate:
        """Mean (= mode), covariance and Gaussian credible intervals."""
        x, P = self._x.copy(), 0.5 * (self._P + self._P.T)
        k = self._k_cred
        s = np.sqrt(np.maximum(P.diagonal(), 0.0))
        lo_w, hi_w = self._wrap(x - k * s), self._wrap(x + k * s)
        for i, p, h, _, _ in self._per:
            if 2 * k * s[i] >= p:  # interval covers the whole circle
                lo_w[i], hi_w[i] = -h, h - 1e-12
        return StateEstimate(mean=x, cov=P, mode=x.copy(), lower=lo_w, upper=hi_w)
