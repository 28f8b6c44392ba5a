"""Particle filters over filterpy's resampling: bootstrap (SIR) and regularised.

Both filters propagate particles through the model's transition plus
Gaussian process noise, weight them by Eq. 5.21 in the log domain, and
resample when the effective sample size ``1 / sum w^2`` drops below
``ess_threshold * N``, with filterpy's systematic, stratified, residual or
multinomial scheme. The regularised filter (Musso, Oudjane & Le Gland 2001)
then roughens the resampled cloud with a Gaussian kernel of the optimal
bandwidth ``h = A N^(-1/(n+4))``, ``A = (4/(n+2))^(1/(n+4))``, shaped by
the weighted covariance, which keeps the cloud from collapsing onto a few
copies when the likelihood is much sharper than the particle spacing. With
``shrink=True`` (default) the kernel is applied with Liu & West (2001)
shrinkage, ``x <- mu + a (x - mu) + h L eps`` with ``a = sqrt(1 - h^2)``, so
the roughening keeps the cloud's mean and covariance instead of inflating
the covariance by ``1 + h^2`` at every resampling.

Randomness: filterpy's resamplers draw from numpy's legacy global state
(``numpy.random.random``). To keep ``rng`` the only source of randomness,
:func:`resample_indices` lends the caller's ``Generator.random`` to
filterpy's multinomial scheme for the duration of one call, under a lock, and
restores it; the global state is never read or advanced. The systematic and
stratified schemes are filterpy's algorithms with the same draws, vectorised
(``searchsorted`` instead of filterpy's Python loop over the particles, 100x
faster at N = 1000; tested index for index against filterpy).

filterpy 2.0's ``residual_resample`` is biased: it forms the residuals as
``w - floor(N w)`` instead of ``N w - floor(N w)`` (rlabbe/filterpy#290),
which shrank the posterior variance by ~30% in our linear-Gaussian check.
The residual scheme is therefore done here: ``floor(N w)`` deterministic
copies, then ``N - sum floor(N w)`` multinomial draws from the normalised
residuals ``N w - floor(N w)``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from filterpy.monte_carlo import resampling as _fp_resampling

from workbench.params import ParameterError, check_choice, check_int, check_range

from .protocol import ScreenedFilter, StateEstimate, gaussian_loglik
from .statespace import StateSpaceModel, weighted_cov, weighted_mean, wrap_periodic

RESAMPLING_SCHEMES = ("systematic", "stratified", "residual", "multinomial")


def logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` of a 1-D array, stably (scipy's general version costs ~20x more here)."""
    m = float(np.max(a))
    if not np.isfinite(m):
        return m
    return m + float(np.log(np.sum(np.exp(a - m))))


def _residual_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling with the correct residuals ``N w - floor(N w)``."""
    N = len(weights)
    Nw = N * weights
    copies = np.floor(Nw).astype(np.int64)
    idx = np.repeat(np.arange(N), copies)
    k = N - len(idx)
    if k > 0:
        res = Nw - copies
        cdf = np.cumsum(res / res.sum())
        cdf[-1] = 1.0
        idx = np.concatenate([idx, np.searchsorted(cdf, rng.random(k))])
    return idx


def _positions_resample(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """filterpy's systematic/stratified loop, vectorised: the first ``j`` with ``pos < cumsum(w)[j]``."""
    return np.searchsorted(np.cumsum(w), positions, side="right")


_LOCK = threading.Lock()


def resample_indices(weights: np.ndarray, scheme: str, rng: np.random.Generator) -> np.ndarray:
    """Indices of a resample of normalised ``weights`` by filterpy's ``scheme``.

    The weights are renormalised and the last one raised by the round-off
    deficit, because filterpy's systematic and stratified loops index past
    the end when ``cumsum(w)[-1] < 1`` by round-off.
    """
    check_choice("resampling", scheme, RESAMPLING_SCHEMES, what="particle resampling scheme")
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    deficit = 1.0 - np.cumsum(w)[-1]
    if deficit > 0:
        w[-1] += 2 * deficit
    N = len(w)
    if scheme == "residual":
        return np.minimum(_residual_resample(w, rng), N - 1)
    if scheme == "systematic":  # filterpy's draws and loop, vectorised (tested equal)
        return np.minimum(_positions_resample(w, (rng.random() + np.arange(N)) / N), N - 1)
    if scheme == "stratified":
        return np.minimum(_positions_resample(w, (rng.random(N) + np.arange(N)) / N), N - 1)
    with _LOCK:
        saved = _fp_resampling.random
        _fp_resampling.random = rng.random
        try:
            idx = _fp_resampling.multinomial_resample(w)
        finally:
            _fp_resampling.random = saved
    return np.minimum(np.asarray(idx, dtype=np.int64), N - 1)


@dataclass(frozen=True)
class ParticleOptions:
    """Settings of the particle filters.

    Parameters
    ----------
    n_particles : int, optional
        Number of particles ``N``, only as a consistency check: the filter
        takes its count from the particles it is given.
    resampling : {"systematic", "stratified", "residual", "multinomial"}
    ess_threshold : float
        Resample when ``ESS < ess_threshold * N`` (0 < threshold <= 1).
    regularise : bool
        Kernel roughening after resampling (regularised particle filter).
    bandwidth_scale : float
        Multiplier on the optimal kernel bandwidth (1 = Musso et al.).
    shrink : bool
        Liu--West shrinkage of the roughened cloud (keeps mean and covariance).
    progressive : bool
        Progressive correction (Oudjane & Musso 2000): apply the likelihood in
        stages ``pi(Y|X)^lambda_j`` (``sum lambda_j = 1``), each as large as keeps
        the ESS above ``ess_threshold * N``, resampling (and roughening, if
        ``regularise``) between stages, so a likelihood far sharper than the
        cloud does not collapse it onto one particle.
    max_stages : int
        Most stages of one progressive update; the last takes what remains.
    credible_mass : float
        Mass of the equal-tailed weighted-quantile intervals.
    """

    n_particles: int | None = None
    resampling: Literal["systematic", "stratified", "residual", "multinomial"] = "systematic"
    ess_threshold: float = 0.5
    regularise: bool = False
    bandwidth_scale: float = 1.0
    shrink: bool = True
    progressive: bool = False
    max_stages: int = 20
    credible_mass: float = 0.95

    def __post_init__(self) -> None:
        if self.n_particles is not None:
            check_int("n_particles", self.n_particles, minimum=2, what="number of particles")
        check_choice("resampling", self.resampling, RESAMPLING_SCHEMES)
        check_range(
            "ess_threshold",
            self.ess_threshold,
            0.0,
            1.0,
            lo_inclusive=False,
            what="resample when ESS < ess_threshold * N",
        )
        check_range(
            "bandwidth_scale",
            self.bandwidth_scale,
            0.0,
            1.0 / _optimal_bandwidth(1, 2),
            lo_inclusive=False,
            hi_inclusive=False,
            what="kernel bandwidth multiplier (h must stay < 1)",
        )
        check_range(
            "credible_mass", self.credible_mass, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False
        )
        check_int("max_stages", self.max_stages, minimum=1, what="stages of a progressive update")


def _ess_of(log_w: np.ndarray) -> float:
    """Effective sample size of unnormalised log-weights."""
    w = np.exp(log_w - log_w.max())
    return float(w.sum() ** 2 / np.sum(w * w))


def _optimal_bandwidth(n: int, N: int) -> float:
    """Musso et al.'s optimal Gaussian-kernel bandwidth ``A N^(-1/(n+4))``."""
    return (4.0 / (n + 2)) ** (1.0 / (n + 4)) * N ** (-1.0 / (n + 4))


def uniform_particles(
    lower: np.ndarray, upper: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """``n`` particles uniform in the box ``[lower, upper]`` (the uniform prior)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return lower + (upper - lower) * rng.random((n, len(lower)))


class ParticleFilter(ScreenedFilter):
    """Bootstrap (SIR) or regularised particle filter.

    Parameters
    ----------
    model : StateSpaceModel
    particles : array (N, n)
        Initial particles (equal weights), e.g. from :func:`uniform_particles`.
    rng : numpy.random.Generator
        The only source of randomness.
    options : ParticleOptions
    log_weights : array (N,), optional
        Initial log-weights (default equal), e.g. importance weights of a prior.

    See :meth:`from_prior` to draw the particles from a prior.
    """

    def __init__(
        self,
        model: StateSpaceModel,
        particles: np.ndarray,
        rng: np.random.Generator,
        options: ParticleOptions = ParticleOptions(),
        *,
        log_weights: np.ndarray | None = None,
        gate_sigma: float | None = None,
        max_consecutive_rejections: int = 10,
    ) -> None:
        super().__init__(
            model, gate_sigma=gate_sigma, max_consecutive_rejections=max_consecutive_rejections
        )
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(
                "rng", f"rng must be a numpy.random.Generator (got {type(rng).__name__})"
            )
        x = np.asarray(particles, dtype=float)
        if x.ndim != 2 or x.shape[1] != model.n_states or not np.all(np.isfinite(x)):
            raise ParameterError(
                "particles",
                f"particles must be a finite (N, {model.n_states}) array (got shape {x.shape})",
            )
        if options.n_particles is not None and x.shape[0] != options.n_particles:
            raise ParameterError(
                "n_particles",
                f"n_particles={options.n_particles} but {x.shape[0]} particles were given "
                "(leave ParticleOptions.n_particles unset: the count is len(particles))",
            )
        if x.shape[0] < 2:
            raise ParameterError(
                "particles", f"particles must hold at least 2 rows (got {x.shape[0]})"
            )
        self.options = options
        self.rng = rng
        self.x = model.wrap(x)
        if log_weights is None:
            self.log_w = np.full(len(x), -np.log(len(x)))
        else:
            lw = np.asarray(log_weights, float).reshape(-1)
            if lw.shape != (len(x),) or np.any(np.isnan(lw)) or not np.any(np.isfinite(lw)):
                raise ParameterError(
                    "log_weights",
                    f"log_weights must be {len(x)} numbers (no NaN, at least one finite)",
                )
            self.log_w = lw - logsumexp(lw)
        self._noise_cache: tuple | None = None

    @classmethod
    def from_prior(
        cls,
        model: StateSpaceModel,
        prior,
        n_particles: int,
        rng: np.random.Generator,
        options: ParticleOptions = ParticleOptions(),
        **kwargs,
    ) -> "ParticleFilter":
        """``n_particles`` drawn from ``prior`` (with its importance weights, if any)."""
        from .priors import as_prior

        n = check_int("n_particles", n_particles, minimum=2, what="number of particles")
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(
                "rng", f"rng must be a numpy.random.Generator (got {type(rng).__name__})"
            )
        p = as_prior(prior)
        if p.periods is None:
            p = p.resolve(model)
        x, lw = p.sample(n, rng)
        return cls(model, x, rng, options, log_weights=lw, **kwargs)

    def _noise_factor(self, dt: float) -> np.ndarray:
        """A square root ``L`` of ``Q(dt)`` (``L L^T = Q``; semi-definite Q allowed), cached per ``dt``."""
        c = self._noise_cache
        if c is not None and c[0] == dt:
            return c[1]
        Q = self.model.process_cov(dt)
        try:
            L = np.linalg.cholesky(Q)
        except np.linalg.LinAlgError:
            lam, V = np.linalg.eigh(Q)
            L = V * np.sqrt(np.clip(lam, 0.0, None))
        self._noise_cache = (dt, L)
        return L

    @property
    def log_w(self) -> np.ndarray:
        """Log-weights of the particles (unnormalised in general)."""
        return self._log_w

    @log_w.setter
    def log_w(self, value: np.ndarray) -> None:
        # every change of the log-weights goes through here (``self.log_w -= c`` included),
        # so the normalised weights are computed once per change, not once per use
        self._log_w = value
        self._weights = None

    @property
    def weights(self) -> np.ndarray:
        """Normalised weights (read-only; computed once per change of ``log_w``)."""
        if self._weights is None:
            w = np.exp(self._log_w - logsumexp(self._log_w))
            w.flags.writeable = False
            self._weights = w
        return self._weights

    @property
    def ess(self) -> float:
        """Effective sample size ``1 / sum w^2``."""
        w = self.weights
        return float(1.0 / np.sum(w * w))

    def predict(self, u: Any, dt: float) -> None:
        """Propagate every particle and add process noise ``N(0, Q(dt))``."""
        dt = self._check_dt(dt)
        self._u_last = u
        self.counters.n_predict += 1
        x = np.asarray(self.model.transition(self.x, u, dt), dtype=float)
        L = self._noise_factor(dt)
        self.x = self.model.wrap(x + self.rng.standard_normal(x.shape) @ L.T)

    def _measure(self, u: Any) -> np.ndarray:
        """``H`` at the particles, computed once per particle set and input (the gate's
        predictive moments and the update share it; ``self.x`` is only ever rebound)."""
        key = self.model.input_key(u)
        c = getattr(self, "_h_cache", None)
        if c is None or c[0] is not self.x or c[1] != key:
            c = (self.x, key, np.asarray(self.model.measurement(self.x, u), dtype=float))
            self._h_cache = c
        return c[2]

    def _predictive_mixture(self, u: Any):
        w = self.weights
        h = self._measure(u)
        ok = np.all(np.isfinite(h), axis=1)
        if ok.all():  # the usual case: no masked copies (the same numbers)
            w = w / max(w.sum(), 1e-300)
        else:
            w, h = w[ok] / max(w[ok].sum(), 1e-300), h[ok]
        return w, h, np.broadcast_to(np.diag(self.model.R), h.shape)

    def _assimilate(self, z: np.ndarray, used: np.ndarray, u: Any) -> None:
        h = self._measure(u)[:, used]
        R = self.model.R[np.ix_(used, used)]
        ll = gaussian_loglik(z[used] - h, R)
        ll[np.isnan(ll)] = -np.inf  # prediction undefined (a sensor on a vortex core)
        if not np.any(np.isfinite(self.log_w + ll)):
            # every particle is incompatible: keep the prior weights, say so
            self.counters.n_rejected_gate += 1
            return
        if not self.options.progressive:
            self.log_w = self.log_w + ll
            self.log_w -= logsumexp(self.log_w)
            if self.ess < self.options.ess_threshold * len(self.x):
                self._resample()
            return
        target = self.options.ess_threshold * len(self.x)
        remaining = 1.0
        for stage in range(self.options.max_stages):
            lam = remaining
            if stage < self.options.max_stages - 1 and _ess_of(self.log_w + lam * ll) < target:
                lo, hi = 0.0, remaining  # bisection for the largest admissible exponent
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if _ess_of(self.log_w + mid * ll) >= target else (lo, mid)
                lam = max(lo, 1e-6 * remaining)
            self.log_w = self.log_w + lam * ll
            self.log_w -= logsumexp(self.log_w)
            remaining -= lam
            if remaining <= 1e-12:
                if self.ess < target:
                    self._resample()
                break
            # the next stage needs the likelihood at the resampled (roughened) particles
            self._resample()
            h = self._measure(u)[:, used]
            ll = gaussian_loglik(z[used] - h, R)
            ll[np.isnan(ll)] = -np.inf

    def _resample(self) -> None:
        w = self.weights
        if self.options.regularise:
            mu = weighted_mean(self.x, w, self.model.periods)
            cov = weighted_cov(self.x, w, mu, self.model.periods)
        idx = resample_indices(w, self.options.resampling, self.rng)
        self.x = self.x[idx]
        self.log_w = np.full(len(self.x), -np.log(len(self.x)))
        self.counters.n_resampled += 1
        if self.options.regularise:
            h = min(
                self.options.bandwidth_scale * _optimal_bandwidth(self.model.n_states, len(self.x)),
                0.99,
            )
            evals, evecs = np.linalg.eigh(0.5 * (cov + cov.T))
            D = evecs * np.sqrt(np.clip(evals, 0.0, None))  # a square root of cov, PSD-safe
            kick = h * self.rng.standard_normal(self.x.shape) @ D.T
            if self.options.shrink:
                dev = wrap_periodic(self.x - mu, self.model.periods)
                self.x = self.model.wrap(mu + np.sqrt(1.0 - h * h) * dev + kick)
            else:
                self.x = self.model.wrap(self.x + kick)

    def estimate(self) -> StateEstimate:
        """Weighted mean (circular), covariance, highest-weight particle, quantile intervals."""
        w = self.weights
        mu = weighted_mean(self.x, w, self.model.periods)
        cov = weighted_cov(self.x, w, mu, self.model.periods)
        mode = self.x[np.argmax(w)].copy() if np.ptp(w) > 0 else mu.copy()
        q = 0.5 * (1.0 - self.options.credible_mass)
        lo, hi = np.empty(len(mu)), np.empty(len(mu))
        for i, p in enumerate(self.model.periods):
            xi = self.x[:, i]
            if p is not None:  # unroll around the circular mean
                xi = mu[i] + wrap_periodic((xi - mu[i])[:, None], (p,))[:, 0]
            order = np.argsort(xi)
            cdf = np.cumsum(w[order])
            lo[i] = xi[order][np.searchsorted(cdf, q)]
            hi[i] = xi[order][min(np.searchsorted(cdf, 1.0 - q), len(cdf) - 1)]
        return StateEstimate(
            mean=mu,
            cov=cov,
            mode=mode,
            lower=wrap_periodic(lo, self.model.periods),
            upper=wrap_periodic(hi, self.model.periods),
        )
