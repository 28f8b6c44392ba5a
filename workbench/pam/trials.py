"""Pursuit-trial time series: the CSV format, derived kinematics, synthetic trials.

The format (see ``docs/pam_csv_format.rst``): a header line with exactly the
columns ``trial_id,t,x_p,y_p,x_t,y_t`` (any order), one row per sample;
``t`` in s, positions in m; rows of a trial may be interleaved with other
trials but their times must be strictly increasing in file order; every
trial needs at least 3 samples. Any violation is an
:class:`workbench.io.InputFileError` naming the line and column.

Derived quantities (Fig. 3.1 of Free 2019): speeds v_p, v_t from
second-order finite differences (:func:`numpy.gradient`, non-uniform t),
line-of-sight range r and angle λ, headings γ_p, γ_t, the geometric pursuit
angle δ = γ_p − λ and the prey bearing θ = γ_t − λ (both wrapped to (−π, π]).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from workbench.io import InputFileError, atomic_write_text, read_text_file
from workbench.pam.densities import BivariateLognormal, VonMises, wrap_angle
from workbench.params import (
    ParameterError,
    check_finite,
    check_int,
    check_nonnegative,
    check_positive,
)

__all__ = [
    "COLUMNS",
    "Trial",
    "TrialKinematics",
    "read_trials_csv",
    "write_trials_csv",
    "kinematics",
    "simulate_dpp_trial",
    "synthetic_trials",
]

#: Required CSV columns, in the canonical order.
COLUMNS = ("trial_id", "t", "x_p", "y_p", "x_t", "y_t")
#: Minimum samples per trial (central differences need three).
MIN_SAMPLES = 3


@dataclass(frozen=True)
class Trial:
    """One pursuit trial: sample times and predator/prey positions (SI units)."""

    trial_id: str
    t: np.ndarray
    x_p: np.ndarray
    y_p: np.ndarray
    x_t: np.ndarray
    y_t: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.t).size
        for name in COLUMNS[1:]:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise ParameterError(
                    name,
                    f"{name} of trial {self.trial_id!r} must have "
                    f"{n} samples like t (got shape {arr.shape})",
                    arr.shape,
                )
            check_finite(name, arr, what=f"trial {self.trial_id!r}")
            object.__setattr__(self, name, arr)
        if n < MIN_SAMPLES:
            raise ParameterError(
                "t", f"trial {self.trial_id!r} needs at least {MIN_SAMPLES} samples (got {n})", n
            )
        if np.any(np.diff(self.t) <= 0):
            raise ParameterError(
                "t", f"t of trial {self.trial_id!r} must be strictly increasing", self.t
            )


@dataclass(frozen=True)
class TrialKinematics:
    """Derived quantities of one trial (arrays over its samples)."""

    trial_id: str
    t: np.ndarray
    v_p: np.ndarray
    v_t: np.ndarray
    r: np.ndarray
    lam: np.ndarray
    gamma_p: np.ndarray
    gamma_t: np.ndarray
    delta: np.ndarray
    theta: np.ndarray


def kinematics(trial: Trial) -> TrialKinematics:
    """Speeds, line-of-sight range/angle, headings, δ(t) and θ(t) of a trial."""
    t = trial.t
    vxp, vyp = np.gradient(trial.x_p, t), np.gradient(trial.y_p, t)
    vxt, vyt = np.gradient(trial.x_t, t), np.gradient(trial.y_t, t)
    dx, dy = trial.x_t - trial.x_p, trial.y_t - trial.y_p
    lam = np.arctan2(dy, dx)
    gp, gt = np.arctan2(vyp, vxp), np.arctan2(vyt, vxt)
    return TrialKinematics(
        trial.trial_id,
        t,
        np.hypot(vxp, vyp),
        np.hypot(vxt, vyt),
        np.hypot(dx, dy),
        lam,
        gp,
        gt,
        wrap_angle(gp - lam),
        wrap_angle(gt - lam),
    )


def _parse_float(path, line: int, column: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputFileError(
            path, f"{column} must be a number (got {text!r})", line=line, column=column
        ) from None
    if not math.isfinite(x):
        raise InputFileError(
            path, f"{column} must be finite (got {text!r})", line=line, column=column
        )
    return x


def read_trials_csv(path: str | Path) -> list[Trial]:
    """Read pursuit trials from the documented CSV format.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of Trial
        In order of first appearance of each ``trial_id``.

    Raises
    ------
    workbench.io.InputFileError
        Missing, duplicate or unknown columns; empty fields; non-numeric or
        non-finite values; time not strictly increasing within a trial; a
        trial with fewer than 3 samples; an empty file.
    """
    path = Path(path)
    text = read_text_file(path, what="trials CSV")
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        raise InputFileError(
            path, f"the file is empty; expected a header {','.join(COLUMNS)}", line=1
        )
    header = [h.strip() for h in header]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputFileError(
            path,
            f"missing column(s) {', '.join(missing)}; the header must "
            f"contain exactly {','.join(COLUMNS)} (got {','.join(header)})",
            line=1,
            column=missing[0],
        )
    extra = [h for h in header if h not in COLUMNS]
    dup = [c for c in COLUMNS if header.count(c) > 1]
    if extra or dup:
        col = (extra or dup)[0]
        raise InputFileError(
            path,
            f"{'unknown' if extra else 'duplicate'} column {col!r}; "
            f"the header must contain exactly {','.join(COLUMNS)}",
            line=1,
            column=col,
        )
    idx = {c: header.index(c) for c in COLUMNS}
    data: dict[str, dict[str, list]] = {}
    first_line: dict[str, int] = {}
    for row in reader:
        line = reader.line_num
        if not row or all(not f.strip() for f in row):
            continue
        if len(row) != len(header):
            raise InputFileError(path, f"expected {len(header)} fields, got {len(row)}", line=line)
        tid = row[idx["trial_id"]].strip()
        if not tid:
            raise InputFileError(path, "trial_id is empty", line=line, column="trial_id")
        rec = data.setdefault(tid, {c: [] for c in COLUMNS[1:]})
        first_line.setdefault(tid, line)
        vals = {}
        for c in COLUMNS[1:]:
            field = row[idx[c]].strip()
            if not field:
                raise InputFileError(path, f"{c} is empty", line=line, column=c)
            vals[c] = _parse_float(path, line, c, field)
        if rec["t"] and vals["t"] <= rec["t"][-1]:
            raise InputFileError(
                path,
                f"t must be strictly increasing within trial {tid!r} "
                f"(got {vals['t']!r} after {rec['t'][-1]!r})",
                line=line,
                column="t",
            )
        for c in COLUMNS[1:]:
            rec[c].append(vals[c])
    if not data:
        raise InputFileError(path, "no data rows after the header", line=2)
    trials = []
    for tid, rec in data.items():
        if len(rec["t"]) < MIN_SAMPLES:
            raise InputFileError(
                path,
                f"trial {tid!r} has {len(rec['t'])} sample(s); at least {MIN_SAMPLES} are needed",
                line=first_line[tid],
                column="trial_id",
            )
        trials.append(Trial(tid, *(np.array(rec[c]) for c in COLUMNS[1:])))
    return trials


def write_trials_csv(path: str | Path, trials: list[Trial]) -> Path:
    """Write trials in the documented format (atomically), full float precision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for tr in trials:
        for i in range(tr.t.size):
            w.writerow([tr.trial_id] + [repr(float(getattr(tr, c)[i])) for c in COLUMNS[1:]])
    return atomic_write_text(path, buf.getvalue())


def simulate_dpp_trial(
    trial_id: str,
    *,
    delta_star: float,
    k: float,
    v_p: float,
    v_t: float,
    r0: float = 1.0,
    theta0: float = np.pi / 2,
    gamma_p0: float = 0.0,
    dt: float = 0.01,
    t_end: float = 3.0,
    r_stop: float = 0.05,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Trial:
    """A synthetic trial from the DPP steering law, Eq. (3.1).

    The predator starts at the origin with heading ``gamma_p0`` and speed
    ``v_p``; the prey starts at (r0, 0) (λ0 = 0) and swims straight with
    heading θ0 at speed ``v_t``. Integrated with DOP853 (``rtol``, ``atol``)
    and sampled every ``dt`` until r < ``r_stop`` or ``t_end``; Gaussian
    position noise of std ``noise`` (m) is added to every coordinate.
    """
    for name, val in (
        ("k", k),
        ("v_p", v_p),
        ("v_t", v_t),
        ("r0", r0),
        ("dt", dt),
        ("t_end", t_end),
        ("r_stop", r_stop),
    ):
        check_positive(name, val)
    check_nonnegative("noise", noise, what="position noise std in m")
    if noise > 0 and rng is None:
        raise ParameterError("rng", "rng (a numpy Generator) is required when noise > 0", rng)
    gt = theta0

    def rhs(t, z):
        xp, yp, gp = z
        lam = np.arctan2(-yp + v_t * np.sin(gt) * t, r0 + v_t * np.cos(gt) * t - xp)
        return [v_p * np.cos(gp), v_p * np.sin(gp), k * wrap_angle(lam + delta_star - gp)]

    def close(t, z):
        return np.hypot(r0 + v_t * np.cos(gt) * t - z[0], v_t * np.sin(gt) * t - z[1]) - r_stop

    close.terminal = True

    sol = solve_ivp(
        rhs,
        (0.0, t_end),
        [0.0, 0.0, gamma_p0],
        method="DOP853",
        dense_output=True,
        events=close,
        rtol=rtol,
        atol=atol,
    )
    t_final = sol.t[-1]
    t = np.arange(0.0, t_final + 1e-12, dt)
    if t.size < MIN_SAMPLES:
        raise ParameterError(
            "dt",
            f"dt={dt!r} gives fewer than {MIN_SAMPLES} samples before "
            f"capture at t={t_final:.3g} s; use a smaller dt",
            dt,
        )
    xp, yp, _ = sol.sol(t)
    xt, yt = r0 + v_t * np.cos(gt) * t, v_t * np.sin(gt) * t
    pos = [xp, yp, xt, yt]
    if noise > 0:
        pos = [p + noise * rng.standard_normal(p.size) for p in pos]
    return Trial(trial_id, t, *pos)


def synthetic_trials(
    n_trials: int,
    *,
    delta: VonMises,
    speeds: BivariateLognormal,
    k: float,
    rng: np.random.Generator,
    r0: float = 1.0,
    theta0: float = np.pi / 2,
    dt: float = 0.01,
    t_end: float = 3.0,
    r_stop: float = 0.05,
    noise: float = 0.0,
    min_speed_ratio: float = 1.05,
) -> tuple[list[Trial], dict]:
    """Draw trials from known densities (δ* von Mises, speeds bivariate lognormal).

    Engagements without capture (v_p < ``min_speed_ratio`` · v_t) are
    redrawn, as trials in the data always end with a strike; the drawn truths
    are returned so that tests can check the fit recovers them.

    Returns
    -------
    trials : list of Trial
    truth : dict
        Arrays ``delta_star``, ``v_p``, ``v_t`` per trial.
    """
    check_int("n_trials", n_trials, minimum=1)
    check_positive("min_speed_ratio", min_speed_ratio)
    trials, ds, vps, vts = [], [], [], []
    while len(trials) < n_trials:
        vp, vt = (float(a[0]) for a in speeds.sample(rng, 1))
        if vp < min_speed_ratio * vt:
            continue
        d = float(delta.sample(rng, 1)[0])
        gamma_p0 = d + 0.1 * float(rng.standard_normal())
        trials.append(
            simulate_dpp_trial(
                f"T{len(trials) + 1:03d}",
                delta_star=d,
                k=k,
                v_p=vp,
                v_t=vt,
                r0=r0,
                theta0=theta0,
                gamma_p0=gamma_p0,
                dt=dt,
                t_end=t_end,
                r_stop=r_stop,
                noise=noise,
                rng=rng,
            )
        )
        ds.append(d)
        vps.append(vp)
        vts.append(vt)
    return trials, {"delta_star": np.array(ds), "v_p": np.array(vps), "v_t": np.array(vts)}
