"""Unscented Kalman filter on the shared model, built on filterpy.

filterpy's :class:`~filterpy.kalman.UnscentedKalmanFilter` with
:class:`~filterpy.kalman.MerweScaledSigmaPoints`, made angle-aware for the
periodic components (the phase ``phi`` of Eq. 5.23): the sigma points are
formed with a wrapped ``subtract``, the mean is circular (``x_mean_fn``),
residuals are wrapped (``residual_x``) and the correction is applied with a
wrapping ``state_add``. The covariance is symmetrised after every step and,
if it is not numerically positive definite, repaired by adding a diagonal
jitter that grows until a Cholesky factorisation succeeds; each repair is
logged and counted (``counters.n_covariance_repairs``), never silent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.stats import norm

from ._validation import ParameterError, check_nonnegative, check_positive, check_range, check_spd
from .protocol import ScreenedFilter, StateEstimate, logger
from .statespace import StateSpaceModel, weighted_mean, wrap_periodic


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
        check_range("alpha", self.alpha, 0.0, 1.0, lo_open=True, what="sigma-point spread")
        check_nonnegative("beta", self.beta, what="prior-distribution term of the UT")
        check_range("kappa", self.kappa, -2.0, 100.0, what="secondary sigma-point scaling")
        check_positive("jitter", self.jitter, what="relative diagonal jitter")
        check_range("credible_mass", self.credible_mass, 0.0, 1.0, lo_open=True, hi_open=True)


class UnscentedFilter(ScreenedFilter):
    """filterpy UKF with angle-aware mean, residual and state addition.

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

    def __init__(self, model: StateSpaceModel, x0: np.ndarray, P0: np.ndarray,
                 options: UKFOptions = UKFOptions(), *,
                 gate_sigma: float | None = None,
                 max_consecutive_rejections: int = 10) -> None:
        super().__init__(model, gate_sigma=gate_sigma,
                         max_consecutive_rejections=max_consecutive_rejections)
        n = model.n_states
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ParameterError("x0", f"x0 must be {n} finite numbers (got {x0.tolist()})")
        P0 = check_spd("P0", P0, size=n, what="initial UKF covariance")
        self.options = options
        periods = model.periods

        def subtract(a, b):
            return wrap_periodic(np.asarray(a) - np.asarray(b), periods)

        def add(a, b):
            return wrap_periodic(np.asarray(a) + np.asarray(b), periods)

        self._points = MerweScaledSigmaPoints(n, alpha=options.alpha, beta=options.beta,
                                              kappa=options.kappa, sqrt_method=self._sqrt,
                                              subtract=subtract)
        self._ukf = UnscentedKalmanFilter(
            dim_x=n, dim_z=model.n_measurements, dt=1.0, hx=self._hx, fx=self._fx,
            points=self._points, sqrt_fn=self._sqrt,
            x_mean_fn=lambda s, w: weighted_mean(s, w, periods),
            residual_x=subtract, state_add=add)
        self._ukf.x = wrap_periodic(x0, periods)
        self._ukf.P = P0.copy()
        self._ukf.R = model.R.copy()

    # filterpy calls fx/hx one sigma point at a time; the model is vectorised
    def _fx(self, x, dt, u=None):
        return self.model.transition(np.atleast_2d(x), u, dt)[0]

    def _hx(self, x, u=None, used=None):
        z = self.model.measurement(np.atleast_2d(x), u)[0]
        return z if used is None else z[used]

    def _make_pd(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Symmetrise ``A``; add growing diagonal jitter until Cholesky succeeds.

        Returns the (possibly repaired) matrix and its upper Cholesky factor.
        A repair is logged and counted.
        """
        A = 0.5 * (A + A.T)
        try:
            return A, scipy.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            pass
        scale = max(1.0, float(np.mean(np.abs(np.diag(A)))))
        eps = self.options.jitter * scale
        for _ in range(self.options.max_jitter_tries):
            Aj = A + eps * np.eye(len(A))
            try:
                U = scipy.linalg.cholesky(Aj)
            except np.linalg.LinAlgError:
                eps *= 10.0
                continue
            self.counters.n_covariance_repairs += 1
            logger.warning("UKF covariance not positive definite: added jitter %.3g", eps)
            return Aj, U
        raise np.linalg.LinAlgError(
            f"UKF covariance could not be repaired with jitter up to {eps:.3g}; "
            f"eigenvalues {np.linalg.eigvalsh(A).tolist()}")

    def _sqrt(self, A: np.ndarray) -> np.ndarray:
        return self._make_pd(A)[1]

    def _repair(self) -> None:
        self._ukf.P = self._make_pd(self._ukf.P)[0]

    @property
    def x(self) -> np.ndarray:
        """Current mean."""
        return self._ukf.x.copy()

    @property
    def P(self) -> np.ndarray:
        """Current covariance."""
        return self._ukf.P.copy()

    def predict(self, u: Any, dt: float) -> None:
        """Unscented prediction over ``dt`` with input ``u`` and the model's ``Q(dt)``."""
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        self._ukf.Q = self.model.process_cov(dt)
        self._ukf.predict(dt=dt, u=u)
        self._ukf.x = self.model.wrap(self._ukf.x)
        self._repair()

    def _predictive(self, u: Any) -> tuple[np.ndarray, np.ndarray]:
        sig = self._points.sigma_points(self._ukf.x, self._ukf.P)
        zs = self.model.measurement(sig, u)
        zhat = self._points.Wm @ zs
        d = zs - zhat
        return zhat, self._points.Wc @ (d * d)

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        # refresh sigma points from the current (predicted) mean and covariance
        self._ukf.sigmas_f = self._points.sigma_points(self._ukf.x, self._ukf.P)
        R = self.model.R[np.ix_(used, used)]
        self._ukf.update(z[used], R=R, u=u, used=used)
        self._ukf.x = self.model.wrap(self._ukf.x)
        self._repair()

    def estimate(self) -> StateEstimate:
        """Mean (= mode), covariance and Gaussian credible intervals."""
        x, P = self.model.wrap(self._ukf.x), 0.5 * (self._ukf.P + self._ukf.P.T)
        k = norm.ppf(0.5 + 0.5 * self.options.credible_mass)
        s = np.sqrt(np.clip(np.diag(P), 0.0, None))
        lo, hi = x - k * s, x + k * s
        lo_w, hi_w = wrap_periodic(lo, self.model.periods), wrap_periodic(hi, self.model.periods)
        for i, p in enumerate(self.model.periods):
            if p is not None and 2 * k * s[i] >= p:  # interval covers the whole circle
                lo_w[i], hi_w[i] = -0.5 * p, 0.5 * p - 1e-12
        return StateEstimate(mean=x, cov=P, mode=x.copy(), lower=lo_w, upper=hi_w)

