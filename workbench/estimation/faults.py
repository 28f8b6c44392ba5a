"""Fault injection for measurement sequences.

Faults a real lateral line shows (§5.5: Millar sensors on a laptop DAQ):
NaN samples, dropped samples (nothing delivered that step), 10-sigma
outliers, one dead sensor (a pressure port whose reading is stuck at a
constant, by default the reference pressure: gauge 0 Pa), and -- not a
measurement fault but tested alongside -- a vortex strength outside the
filter's prior range. :func:`plan_faults` draws which steps and channels fail and
the returned :class:`FaultPlan` records exactly what it does, so a test or report can compare what a filter
flagged with what was injected.

A dead *sensor* corrupts every channel that uses it: with the adjacent
differences ``dp_k = p_k - p_{k+1}`` (Eq. 5.18) sensor ``s`` reading ``c``
instead of ``p_s`` turns ``dp_{s-1}`` into ``dp_{s-1} + (p_s - c)`` and ``dp_s``
into ``dp_s - (p_s - c)``: a middle sensor feeds two channels, an end sensor
one. The plan therefore needs the true sensor pressures of each step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.params import ParameterError, check_int, check_nonnegative, check_range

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
    dead_sensor : int or None
        Sensor (pressure port, ``0 .. m``) whose reading is stuck at
        ``dead_reading`` from step ``dead_from`` on.
    dead_from : int
        First step of the dead sensor.
    dead_reading : float
        Stuck reading of the dead sensor, gauge pressure in Pa (0: the
        reference pressure ``p_inf``).
    """

    nan_fraction: float = 0.0
    drop_fraction: float = 0.0
    outlier_fraction: float = 0.0
    outlier_sigma: float = 10.0
    dead_sensor: int | None = None
    dead_from: int = 0
    dead_reading: float = 0.0

    def __post_init__(self) -> None:
        for name in ("nan_fraction", "drop_fraction", "outlier_fraction"):
            check_range(name, getattr(self, name), 0.0, 1.0, what="fraction of steps")
        if self.nan_fraction + self.drop_fraction > 1.0:
            raise ParameterError(
                "nan_fraction",
                "nan_fraction + drop_fraction must be <= 1 "
                f"(got {self.nan_fraction} + {self.drop_fraction})",
            )
        check_nonnegative("outlier_sigma", self.outlier_sigma, what="outlier size in sigma")
        check_int("dead_from", self.dead_from, minimum=0, what="first step of the dead sensor")
        if self.dead_sensor is not None:
            check_int(
                "dead_sensor", self.dead_sensor, minimum=0, what="index of the dead pressure sensor"
            )
        if not np.isfinite(self.dead_reading):
            raise ParameterError(
                "dead_reading",
                f"dead_reading must be finite (got {self.dead_reading!r}); "
                "it is the stuck gauge reading in Pa",
                self.dead_reading,
            )

    @classmethod
    def of_kind(
        cls,
        kind: str,
        *,
        fraction: float = 0.1,
        dead_sensor: int = 1,
        dead_from: int = 0,
        dead_reading: float = 0.0,
    ) -> "FaultSpec":
        """The spec of one named fault kind (``FAULT_KINDS``); ``gamma_out_of_prior``
        and ``none`` inject no measurement fault."""
        if kind not in FAULT_KINDS:
            raise ParameterError(
                "faults", f"fault kind must be one of {list(FAULT_KINDS)} (got {kind!r})", kind
            )
        if kind == "nan":
            return cls(nan_fraction=fraction)
        if kind == "drop":
            return cls(drop_fraction=fraction)
        if kind == "outlier":
            return cls(outlier_fraction=fraction)
        if kind == "dead_sensor":
            return cls(dead_sensor=dead_sensor, dead_from=dead_from, dead_reading=dead_reading)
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
        Steps where ``dead_sensor`` reads ``dead_reading``.
    dead_sensor : int or None
    dead_reading : float
    """

    delivered: np.ndarray
    nan_steps: np.ndarray
    outlier_offset: np.ndarray
    dead_steps: np.ndarray
    dead_sensor: int | None
    dead_reading: float

    @property
    def dead_channels(self) -> tuple[int, ...]:
        """Channels fed by the dead sensor (``s - 1`` and ``s`` where they exist)."""
        if self.dead_sensor is None:
            return ()
        m = self.outlier_offset.shape[1]
        return tuple(k for k in (self.dead_sensor - 1, self.dead_sensor) if 0 <= k < m)

    @property
    def outlier_steps(self) -> np.ndarray:
        """Steps carrying an outlier."""
        return np.any(self.outlier_offset != 0.0, axis=1)

    def apply(
        self, k: int, z: np.ndarray, p_sensors: np.ndarray | None = None
    ) -> np.ndarray | None:
        """The measurement delivered at step ``k`` (``None`` when dropped).

        Parameters
        ----------
        k : int
        z : (m,) array
            Clean (noisy) pressure differences ``dp_j = p_j - p_{j+1}``, Pa.
        p_sensors : (m + 1,) array, optional
            The true gauge pressures at the sensors at step ``k`` (Pa); required
            on the steps of a dead sensor.
        """
        if not self.delivered[k]:
            return None
        z = np.array(z, dtype=float, copy=True) + self.outlier_offset[k]
        if self.dead_steps[k]:
            if p_sensors is None or np.shape(p_sensors) != (z.size + 1,):
                raise ParameterError(
                    "p_sensors",
                    f"a dead-sensor plan needs the {z.size + 1} true sensor "
                    f"pressures of step {k} (got {None if p_sensors is None else np.shape(p_sensors)})",
                )
            s = self.dead_sensor
            e = float(p_sensors[s]) - self.dead_reading  # p_s replaced by the stuck reading
            if s - 1 >= 0:
                z[s - 1] += e
            if s < z.size:
                z[s] -= e
        if self.nan_steps[k]:
            z[:] = np.nan
        return z

    def apply_all(
        self, z: np.ndarray, p_sensors: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corrupt a whole sequence ``z`` (K, m) (``p_sensors`` (K, m + 1) for a dead sensor);
        returns ``(z, delivered)`` (NaN rows where dropped)."""
        out = np.full(np.shape(z), np.nan)
        for k in range(len(z)):
            zk = self.apply(k, z[k], None if p_sensors is None else p_sensors[k])
            if zk is not None:
                out[k] = zk
        return out, self.delivered.copy()


def plan_faults(
    n_steps: int, R: np.ndarray, spec: FaultSpec, rng: np.random.Generator
) -> FaultPlan:
    """Draw the fault plan of ``spec`` over ``n_steps`` for noise covariance ``R``."""
    R = np.asarray(R, float)
    K, m = check_int("n_steps", n_steps, minimum=1), R.shape[0]
    if spec.dead_sensor is not None and not 0 <= spec.dead_sensor <= m:
        raise ParameterError(
            "dead_sensor",
            f"dead_sensor must be in [0, {m}] for {m} difference channels "
            f"({m + 1} sensors) (got {spec.dead_sensor})",
            spec.dead_sensor,
        )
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
    if spec.dead_sensor is not None:
        dead_steps[spec.dead_from :] = True
    return FaultPlan(
        delivered=~dropped,
        nan_steps=nan_steps,
        outlier_offset=offset,
        dead_steps=dead_steps,
        dead_sensor=spec.dead_sensor,
        dead_reading=float(spec.dead_reading),
    )


def suspect_sensors(channel_gated: np.ndarray, n_updates: int, threshold: float = 0.5) -> list[int]:
    """Sensors a filter's persistent gating points at.

    A sensor is suspect when every channel it feeds (``s - 1`` and ``s``) was
    gated in at least ``threshold`` of the updates; an interior sensor is
    preferred to the end sensors, which feed one channel only and so would
    also explain a gated channel at the end whose other sensor is the interior one.

    Parameters
    ----------
    channel_gated : (m,) int array
        Updates in which each channel was gated (``FilterCounters.channel_gated``).
    n_updates : int
    threshold : float
        Fraction of updates (default 0.5).
    """
    g = np.asarray(channel_gated, float)
    check_range("threshold", threshold, 0.0, 1.0, what="fraction of updates gated")
    if n_updates <= 0:
        return []
    hot = g / n_updates >= threshold
    m = g.size
    interior = [s for s in range(1, m) if hot[s - 1] and hot[s]]
    covered = {k for s in interior for k in (s - 1, s)}
    ends = [s for s, k in ((0, 0), (m, m - 1)) if hot[k] and k not in covered]
    return sorted(interior + ends)
