"""Phase-periodic reference paths ``y_ref(φ)`` as truncated Fourier series.

``y_ref(φ) = c₀ + Σ_{k=1}^{K} (a_k cos kφ + b_k sin kφ)`` with the coefficient
vector ``c = (c₀, a₁ … a_K, b₁ … b_K)`` [m].  The sinusoids of Fig. 5.4,
``A₀ cos(φ + φ₀) − h/2``, are the K ≥ 1 series with
``c₀ = −h/2``, ``a₁ = A₀ cos φ₀``, ``b₁ = −A₀ sin φ₀``; Eqs. 5.29 and 5.30 are
``A₀ = h/2`` with ``φ₀ = 0`` and ``φ₀ = π``.

Everything is written once over numpy or CasADi (the coefficients may be
symbols), so the same code gives values, the NLP's expressions and its
exact derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import ParameterError

__all__ = ["FourierPath", "FourierReference", "sinusoid_coefficients"]


def _backend(c):
    return ca if isinstance(c, (ca.SX, ca.MX, ca.DM)) else np


@dataclass(frozen=True)
class FourierPath:
    """A K-harmonic phase-periodic path.

    Parameters
    ----------
    n_harmonics : int
        K ≥ 1.

    Examples
    --------
    >>> import numpy as np
    >>> path = FourierPath(2)
    >>> c = sinusoid_coefficients(0.05, 0.0, offset=-0.084, n_harmonics=2)
    >>> float(path.value(c, 0.0)), float(path.value(c, np.pi))
    (-0.034, -0.134)
    """

    n_harmonics: int

    def __post_init__(self):
        if (
            isinstance(self.n_harmonics, bool)
            or not isinstance(self.n_harmonics, (int, np.integer))
            or not 1 <= self.n_harmonics <= 64
        ):
            raise ParameterError(
                "n_harmonics",
                f"n_harmonics must be an integer in [1, 64] "
                f"(got {self.n_harmonics!r}); it is the number K "
                "of Fourier harmonics of y_ref(phi)",
                self.n_harmonics,
            )

    @property
    def n_coefficients(self) -> int:
        """2K + 1."""
        return 2 * self.n_harmonics + 1

    def _split(self, c):
        K = self.n_harmonics
        return c[0], c[1 : K + 1], c[K + 1 : 2 * K + 1]

    def derivative(self, c, phi, order: int = 0):
        """``dᵒʳᵈᵉʳ y_ref / dφᵒʳᵈᵉʳ`` at phase ``phi`` (scalar phase; c and phi numpy or CasADi)."""
        K = self.n_harmonics
        c0, a, b = self._split(c)
        k = np.arange(1, K + 1, dtype=float)
        # d^n/dφ^n cos(kφ) = k^n cos(kφ + nπ/2), likewise for sin
        shift = order * np.pi / 2
        if _backend(phi) is ca:  # symbolic phase: CasADi trigonometry
            arg = ca.DM(k) * phi + shift
            cos_t = ca.DM(k**order) * ca.cos(arg)
            sin_t = ca.DM(k**order) * ca.sin(arg)
            if _backend(c) is np:
                a, b = ca.DM(np.asarray(a, dtype=float)), ca.DM(np.asarray(b, dtype=float))
            val = ca.dot(cos_t, a) + ca.dot(sin_t, b)
            return val + c0 if order == 0 else val
        cos_t = (k**order) * np.cos(k * phi + shift)
        sin_t = (k**order) * np.sin(k * phi + shift)
        if _backend(c) is ca:
            val = ca.dot(ca.DM(cos_t), a) + ca.dot(ca.DM(sin_t), b)
        else:
            val = float(np.dot(cos_t, a) + np.dot(sin_t, b))
        return val + c0 if order == 0 else val

    def value(self, c, phi):
        """``y_ref(φ)`` [m]."""
        return self.derivative(c, phi, 0)

    def values(self, c, phi) -> np.ndarray:
        """Numpy ``y_ref`` on an array of phases."""
        c = np.asarray(c, dtype=float)
        K = self.n_harmonics
        k = np.arange(1, K + 1)
        ph = np.asarray(phi, dtype=float)[..., None]
        return c[0] + (np.cos(k * ph) @ c[1 : K + 1]) + (np.sin(k * ph) @ c[K + 1 :])


def sinusoid_coefficients(
    A0: float, phi0: float, *, offset: float, n_harmonics: int = 1
) -> np.ndarray:
    """Coefficients of ``A0 cos(φ + φ0) + offset`` in a K-harmonic series.

    Parameters
    ----------
    A0 : float
        Amplitude [m].
    phi0 : float
        Phase offset [rad].
    offset : float
        Mean [m] (``−h/2`` for the paths of Fig. 5.4).
    n_harmonics : int
        K of the series the coefficients are embedded in.
    """
    K = FourierPath(n_harmonics).n_harmonics
    c = np.zeros(2 * K + 1)
    c[0] = offset
    c[1] = A0 * np.cos(phi0)
    c[K + 1] = -A0 * np.sin(phi0)
    return c


@dataclass(frozen=True)
class FourierReference:
    """A Fourier path with fixed coefficients, in the reference interface of
    ``workbench.models.foil`` (``value``, ``rate``, ``acceleration``), so the
    foil's closed-loop simulation and feedback law accept it.

    ``coefficients`` may be a numpy vector or a CasADi symbol, and a phase a
    number, a numpy array (numeric coefficients) or a scalar CasADi symbol;
    symbolic inputs give expressions.
    """

    path: FourierPath
    coefficients: object
    name: str = "Fourier path"

    def _numeric(self) -> bool:
        return not isinstance(self.coefficients, (ca.SX, ca.MX, ca.DM))

    def _eval(self, phi, order):
        if _backend(phi) is ca:
            return self.path.derivative(self.coefficients, phi, order)
        if self._numeric():
            c = np.asarray(self.coefficients, dtype=float)
            ph = np.asarray(phi, dtype=float)
            K = self.path.n_harmonics
            k = np.arange(1, K + 1, dtype=float)
            shift = order * np.pi / 2
            arg = k * ph[..., None] + shift
            val = (k**order * np.cos(arg)) @ c[1 : K + 1] + (k**order * np.sin(arg)) @ c[K + 1 :]
            val = val + (c[0] if order == 0 else 0.0)
            return float(val) if np.ndim(val) == 0 else val
        return self.path.derivative(self.coefficients, float(phi), order)

    def value(self, phi):
        """``y_ref(φ)`` [m]."""
        return self._eval(phi, 0)

    def rate(self, phi, phi_dot):
        """``dy_ref/dt = y_ref'(φ) φ̇`` [m/s]."""
        return self._eval(phi, 1) * phi_dot

    def acceleration(self, phi, phi_dot):
        """``d²y_ref/dt² = y_ref''(φ) φ̇²`` for constant φ̇ [m/s²]."""
        return self._eval(phi, 2) * phi_dot**2
