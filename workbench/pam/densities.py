"""Probability densities of probabilistic analytical modeling, with ML fits.

The three families of chapter 3 of Free (2019):

* :class:`VonMises` — the pursuit angle δ, Eq. (3.2);
* :class:`Lognormal` — strike distance, sensing range and escape duration of
  the zebrafish case (Table 3.2, §3.4.2);
* :class:`BivariateLognormal` — the joint predator/prey speeds, Eq. (3.3).

Each is a small frozen dataclass validated at construction, evaluated with
:mod:`scipy.stats`, sampled from a caller-supplied
:class:`numpy.random.Generator`, and fitted from samples by maximum
likelihood (:func:`fit_von_mises`, :func:`fit_lognormal`,
:func:`fit_bivariate_lognormal`).

References
----------
B. Free, *Bioinspired sensing and control for underwater pursuit*, 2019,
Eqs. (3.2), (3.3), §3.4.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, special, stats

from workbench.params import (
    ParameterError,
    check_finite,
    check_nonnegative,
    check_positive,
    check_spd,
)

__all__ = [
    "VonMises",
    "Lognormal",
    "BivariateLognormal",
    "fit_von_mises",
    "fit_lognormal",
    "fit_bivariate_lognormal",
    "wrap_angle",
]


def wrap_angle(x):
    """Wrap angles to the interval (-π, π].

    Parameters
    ----------
    x : array_like
        Angles in radians.

    Returns
    -------
    numpy.ndarray or float
        ``x`` shifted by a multiple of 2π into (-π, π].
    """
    y = np.pi - np.mod(np.pi - np.asarray(x, dtype=float), 2.0 * np.pi)
    return y if np.ndim(y) else float(y)


def _samples(name: str, x, *, positive: bool = False, min_count: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.size < min_count:
        raise ParameterError(
            name,
            f"{name} must be a 1-D array of at least {min_count} samples (got shape {arr.shape})",
            x,
        )
    check_finite(name, arr, what="samples to fit")
    if positive and np.any(arr <= 0):
        bad = float(arr[arr <= 0][0])
        raise ParameterError(
            name, f"{name} must contain only values > 0 for a lognormal fit (got {bad!r})", bad
        )
    return arr


@dataclass(frozen=True)
class VonMises:
    """Von Mises density of an angle, Eq. (3.2).

    Parameters
    ----------
    mu : float
        Mean direction μ_δ in radians (any real; used modulo 2π).
    kappa : float
        Concentration κ_δ ≥ 0; κ = 0 is the uniform density on the circle.

    Examples
    --------
    >>> d = VonMises(0.0720, 73.8049)        # Table 3.1
    >>> round(float(d.pdf(0.0720)), 3)     # exp(kappa) / (2 pi I0(kappa)) at the mode
    3.421
    """

    mu: float
    kappa: float

    def __post_init__(self):
        check_finite("mu_delta", self.mu, what="mean pursuit angle in rad, Eq. (3.2)")
        check_nonnegative("kappa_delta", self.kappa, what="von Mises concentration, Eq. (3.2)")

    def pdf(self, x):
        """Density on (-π, π] (2π-periodic), Eq. (3.2)."""
        # exp(k cos(x-mu)) / (2 pi I0(k)) written with i0e so large k cannot overflow
        x = np.asarray(x, dtype=float)
        return np.exp(self.kappa * (np.cos(x - self.mu) - 1.0)) / (
            2.0 * np.pi * special.i0e(self.kappa)
        )

    def logpdf(self, x):
        """Natural log of :meth:`pdf`."""
        x = np.asarray(x, dtype=float)
        return self.kappa * (np.cos(x - self.mu) - 1.0) - np.log(
            2.0 * np.pi * special.i0e(self.kappa)
        )

    def sample(self, rng: np.random.Generator, size) -> np.ndarray:
        """Draw samples wrapped to (-π, π] from ``rng``."""
        return wrap_angle(rng.vonmises(wrap_angle(self.mu), self.kappa, size=size))

    @property
    def circular_std(self) -> float:
        """Width scale 1/√κ (∞ for the uniform density)."""
        return np.inf if self.kappa == 0 else 1.0 / np.sqrt(self.kappa)


@dataclass(frozen=True)
class Lognormal:
    """Lognormal density: ln x ~ N(μ, σ²) (§3.4.2).

    Parameters
    ----------
    mu : float
        Mean of ln x (x in its stated unit, metres or seconds).
    sigma : float
        Standard deviation of ln x, > 0.
    name : str
        Symbol used in error messages (e.g. ``"s"`` gives ``mu_s``/``sigma_s``).
    """

    mu: float
    sigma: float
    name: str = "x"

    def __post_init__(self):
        check_finite(f"mu_{self.name}", self.mu, what=f"mean of ln {self.name}")
        check_positive(f"sigma_{self.name}", self.sigma, what=f"std of ln {self.name}")

    @property
    def frozen(self):
        """The equivalent :func:`scipy.stats.lognorm` distribution."""
        return stats.lognorm(s=self.sigma, scale=np.exp(self.mu))

    def pdf(self, x):
        """Density f_X(x) (zero for x ≤ 0); equals :attr:`frozen` ``.pdf``, without its overhead."""
        x = np.asarray(x, dtype=float)
        pos = x > 0
        xs = np.where(pos, x, 1.0)
        z = (np.log(xs) - self.mu) / self.sigma
        return np.where(pos, np.exp(-0.5 * z * z) / (xs * self.sigma * np.sqrt(2 * np.pi)), 0.0)

    def cdf(self, x):
        """Distribution function F_X(x) (zero for x ≤ 0)."""
        x = np.asarray(x, dtype=float)
        pos = x > 0
        return np.where(
            pos, special.ndtr((np.log(np.where(pos, x, 1.0)) - self.mu) / self.sigma), 0.0
        )

    def mean(self) -> float:
        """E[X] = exp(μ + σ²/2)."""
        return float(np.exp(self.mu + 0.5 * self.sigma**2))

    def median(self) -> float:
        """exp(μ)."""
        return float(np.exp(self.mu))

    def sample(self, rng: np.random.Generator, size) -> np.ndarray:
        """Draw samples from ``rng``."""
        return np.exp(self.mu + self.sigma * rng.standard_normal(size))

    def shifted_mean(self, factor: float) -> "Lognormal":
        """The lognormal whose mean is ``factor`` times this one (σ kept).

        This is the perturbation of §3.2 step 5: the mean of the density is
        shifted by moving μ by ln(factor).
        """
        check_positive("factor", factor, what="ratio of perturbed to nominal mean")
        return Lognormal(self.mu + float(np.log(factor)), self.sigma, self.name)


@dataclass(frozen=True)
class BivariateLognormal:
    """Bivariate lognormal density of (v_p, v_t), Eq. (3.3).

    Parameters
    ----------
    mu : tuple of 2 floats
        μ_v, mean of (ln v_p, ln v_t).
    Sigma : 2×2 tuple
        Σ_v, covariance of (ln v_p, ln v_t); symmetric positive definite.
    """

    mu: tuple
    Sigma: tuple

    def __post_init__(self):
        mu = np.asarray(self.mu, dtype=float)
        if mu.shape != (2,):
            raise ParameterError(
                "mu_v",
                f"mu_v must have 2 entries (got {self.mu!r}); "
                "mu_v is the mean of (ln v_p, ln v_t), Table 3.1",
                self.mu,
            )
        check_finite("mu_v", mu, what="mean of (ln v_p, ln v_t), Table 3.1")
        S = np.asarray(self.Sigma, dtype=float)
        if S.shape != (2, 2):
            raise ParameterError(
                "Sigma_v",
                f"Sigma_v must be a 2x2 matrix (got {self.Sigma!r}); Table 3.1",
                self.Sigma,
            )
        check_spd("Sigma_v", S, what="covariance of (ln v_p, ln v_t), Table 3.1")
        object.__setattr__(self, "mu", tuple(float(m) for m in mu))
        object.__setattr__(self, "Sigma", tuple(tuple(float(v) for v in row) for row in S))

    @property
    def mu_array(self) -> np.ndarray:
        return np.array(self.mu)

    @property
    def Sigma_array(self) -> np.ndarray:
        return np.array(self.Sigma)

    def pdf(self, v_p, v_t):
        """Joint density f_{Vp,Vt}(v_p, v_t), Eq. (3.3) with the Jacobian 1/(v_p v_t).

        Eq. (3.3) as printed is the density of (ln v_p, ln v_t); the density
        of the speeds themselves carries the factor 1/(v_p v_t) (see
        docs/errata.md).
        """
        v_p = np.asarray(v_p, dtype=float)
        v_t = np.asarray(v_t, dtype=float)
        ok = (v_p > 0) & (v_t > 0)
        z = np.stack([np.log(np.where(ok, v_p, 1.0)), np.log(np.where(ok, v_t, 1.0))], -1)
        dens = stats.multivariate_normal(self.mu_array, self.Sigma_array).pdf(z)
        return np.where(ok, dens / np.where(ok, v_p * v_t, 1.0), 0.0)

    def mean(self) -> np.ndarray:
        """E[(V_p, V_t)] = exp(μ_i + Σ_ii / 2)."""
        return np.exp(self.mu_array + 0.5 * np.diag(self.Sigma_array))

    def marginal(self, i: int) -> Lognormal:
        """Marginal lognormal of component ``i`` (0 = v_p, 1 = v_t)."""
        return Lognormal(self.mu[i], float(np.sqrt(self.Sigma[i][i])), ("v_p", "v_t")[i])

    def log_difference(self) -> tuple[float, float]:
        """Mean and std of w = ln v_p − ln v_t (so P(v_p > v_t) = Φ(mean/std))."""
        S = self.Sigma_array
        return (self.mu[0] - self.mu[1], float(np.sqrt(S[0, 0] + S[1, 1] - 2 * S[0, 1])))

    def sample(self, rng: np.random.Generator, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``size`` pairs (v_p, v_t) from ``rng``."""
        L = np.linalg.cholesky(self.Sigma_array)
        z = self.mu_array + rng.standard_normal((size, 2)) @ L.T
        return np.exp(z[:, 0]), np.exp(z[:, 1])


def _mean_resultant_inverse(rbar: float, kappa_max: float) -> float:
    """Solve A(κ) = I1(κ)/I0(κ) = r̄ for κ (the ML equation of the von Mises)."""

    def a_minus(k):
        return special.i1e(k) / special.i0e(k) - rbar

    if rbar <= 0.0:
        return 0.0
    if a_minus(kappa_max) < 0:
        raise ParameterError(
            "delta",
            f"the angles are too concentrated to fit a von Mises "
            f"(mean resultant length {rbar!r}); kappa would exceed "
            f"kappa_max={kappa_max:g}",
            rbar,
        )
    return float(optimize.brentq(a_minus, 0.0, kappa_max, xtol=1e-12, rtol=1e-14))


def fit_von_mises(delta, *, kappa_max: float = 1e8) -> VonMises:
    """Maximum-likelihood von Mises fit of angles.

    Parameters
    ----------
    delta : array_like
        Angles in radians.
    kappa_max : float
        Upper end of the bracket for κ (default 1e8); a sample more
        concentrated than that is reported as an error, not clipped.

    Returns
    -------
    VonMises
        μ = atan2(mean sin, mean cos); κ solves I1(κ)/I0(κ) = r̄ (the mean
        resultant length), the exact ML equations.
    """
    x = _samples("delta", delta)
    C, S = np.cos(x).mean(), np.sin(x).mean()
    rbar = float(np.hypot(C, S))
    return VonMises(float(np.arctan2(S, C)), _mean_resultant_inverse(rbar, kappa_max))


def fit_lognormal(x, *, name: str = "x") -> Lognormal:
    """Maximum-likelihood lognormal fit: μ = mean(ln x), σ = std(ln x) (ddof = 0)."""
    lx = np.log(_samples(name, x, positive=True))
    sigma = float(lx.std())
    if sigma == 0.0:
        raise ParameterError(
            name,
            f"{name} has no spread (all samples equal "
            f"{float(np.exp(lx[0]))!r}); a lognormal needs sigma > 0",
            x,
        )
    return Lognormal(float(lx.mean()), sigma, name)


def fit_bivariate_lognormal(v_p, v_t) -> BivariateLognormal:
    """Maximum-likelihood bivariate lognormal fit of (v_p, v_t) pairs, Eq. (3.3).

    μ_v is the mean of the log-speeds and Σ_v their covariance with
    divisor n (the ML estimate).
    """
    a = np.log(_samples("v_p", v_p, positive=True, min_count=3))
    b = np.log(_samples("v_t", v_t, positive=True, min_count=3))
    if a.shape != b.shape:
        raise ParameterError(
            "v_t", f"v_p and v_t must have the same length (got {a.size} and {b.size})", b.size
        )
    z = np.stack([a, b])
    return BivariateLognormal(tuple(z.mean(axis=1)), tuple(map(tuple, np.cov(z, ddof=0))))
