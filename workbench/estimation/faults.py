"""Fault injection for measurement sequences.

Faults a real lateral line shows (§5.5: Millar sensors on a laptop DAQ):
NaN samples, dropped samples (nothing delivered that step), 10-sigma
outliers, one dead sensor channel (stuck at a constant), and -- not a
measurement fault but tested alongside -- a vortex strength outside the
filter's prior range. :func:`plan_faults` draws which steps and channels fail and
the returned :class:`FaultPlan` records exactly what it does, so a test or report can compare what a filter
flagged with what was injected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import ParameterError, check_int, check_nonnegative, check_range

FAULT_KINDS = ("none", "nan", "drop", "outlier", "dead_sensor", "gamma_out_of_prior")


@dataclass(frozen=True)
class FaultSpec:
    """Which faults to inject.

    Parameters
    ----------
    nan_fraction : float
        Fraction of steps whose whole measurement is NaN.
    drop_fraction : float
        Fraction of steps whose measurement is not delivered at all.
    outlier_fraction : float
        Fraction of steps where one random channel is off by ``outlier_sigma``.
    outlier_sigma : float
        Outlier size in measurement standard deviations (10).
    dead_channel : int or None
        Channel stuck at ``dead_value`` from step ``dead_from`` on.
    dead_from : int
        First step of the dead channel.
    dead_value : float
        Reading of the dead channel (Pa).
    """

    nan_fraction: float = 0.0
    drop_fraction: float = 0.0
    outlier_fraction: float = 0.0
    outlier_sigma: float = 10.0
    dead_channel: int | None = None
    dead_from: int = 0
    dead_value: float = 0.0

    def __post_init__(self) -> None:
        for name in ("nan_fraction", "drop_fraction", "outlier_fraction"):
            check_range(name, getattr(self, name), 0.0, 1.0, what="fraction of steps")
        if self.nan_fraction + self.drop_fraction > 1.0:
            raise ParameterError("nan_fraction", "nan_fraction + drop_fraction must be <= 1 "
                                 f"(got {self.nan_fraction} + {self.drop_fraction})")
        check_nonnegative("outlier_sigma", self.outlier_sigma, what="outlier size in sigma")
        check_int("dead_from", self.dead_from, 0, what="first step of the dead channel")

    @classmethod
    def of_kind(cls, kind: str, *, fraction: float = 0.1, dead_channel: int = 0,
                dead_from: int = 0) -> "FaultSpec":
        """The spec of one named fault kind (``FAULT_KINDS``); ``gamma_out_of_prior``
        and ``none`` inject no measurement fault."""
        if kind not in FAULT_KINDS:
            raise ParameterError("faults", f"fault kind must be one of {list(FAULT_KINDS)} (got {kind!r})", kind)
        if kind == "nan":
            return cls(nan_fraction=fraction)
        if kind == "drop":
            return cls(drop_fraction=fraction)
        if kind == "outlier":
            return cls(outlier_fraction=fraction)
        if kind == "dead_sensor":
            return cls(dead_channel=dead_channel, dead_from=dead_from)
        return cls()


@dataclass(frozen=True, eq=False)
class FaultPlan:
    """Which steps and channels are corrupted, drawn once, applied to any measurement.

    A plan is independent of the clean measurements, so the same plan can be
    applied in open loop (to a precomputed sequence) and in closed loop (to
    each measurement as it is taken).

    Attributes
    ----------
    delivered : array of bool (K,)
        False where the sample is dropped (no update that step).
    nan_steps : array of bool (K,)
        Steps whose measurement is all NaN.
    outlier_offset : array (K, m)
        Added to the measurement (non-zero on outlier steps only), Pa.
    dead_steps : array of bool (K,)
        Steps where ``dead_channel`` reads ``dead_value``.
    dead_channel : int or None
    dead_value : float
    """

    delivered: np.ndarray
    nan_steps: np.ndarray
    outlier_offset: np.ndarray
    dead_steps: np.ndarray
    dead_channel: int | None
    dead_value: float

    @property
    def outlier_steps(self) -> np.ndarray:
        """Steps carrying an outlier."""
        return np.any(self.outlier_offset != 0.0, axis=1)

    def apply(self, k: int, z: np.ndarray) -> np.ndarray | None:
        """The measurement delivered at step ``k`` (``None`` when dropped)."""
        if not self.delivered[k]:
            return None
        z = np.array(z, dtype=float, copy=True) + self.outlier_offset[k]
        if self.dead_steps[k]:
            z[self.dead_channel] = self.dead_value
        if self.nan_steps[k]:
            z[:] = np.nan
        return z

    def apply_all(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corrupt a whole sequence ``z`` (K, m); returns ``(z, delivered)`` (NaN rows where dropped)."""
        out = np.full(np.shape(z), np.nan)
        for k in range(len(z)):
            zk = self.apply(k, z[k])
            if zk is not None:
                out[k] = zk
        return out, self.delivered.copy()


def plan_faults(n_steps: int, R: np.ndarray, spec: FaultSpec, rng: np.random.Generator) -> FaultPlan:
    """Draw the fault plan of ``spec`` over ``n_steps`` for noise covariance ``R``."""
    R = np.asarray(R, float)
    K, m = check_int("n_steps", n_steps, 1), R.shape[0]
    if spec.dead_channel is not None and not 0 <= spec.dead_channel < m:
        raise ParameterError("dead_channel", f"dead_channel must be in [0, {m - 1}] (got {spec.dead_channel})",
                             spec.dead_channel)
    sd = np.sqrt(np.diag(R))
    r = rng.random(K)
    nan_steps = r < spec.nan_fraction
    dropped = (r >= spec.nan_fraction) & (r < spec.nan_fraction + spec.drop_fraction)
    outlier = (rng.random(K) < spec.outlier_fraction) & ~nan_steps & ~dropped
    ch = rng.integers(0, m, K)
    sign = rng.choice([-1.0, 1.0], K)
    offset = np.zeros((K, m))
    offset[outlier, ch[outlier]] = sign[outlier] * spec.outlier_sigma * sd[ch[outlier]]
    dead_steps = np.zeros(K, bool)
    if spec.dead_channel is not None:
        dead_steps[spec.dead_from:] = True
    return FaultPlan(delivered=~dropped, nan_steps=nan_steps, outlier_offset=offset,
                     dead_steps=dead_steps, dead_channel=spec.dead_channel,
                     dead_value=float(spec.dead_value))
