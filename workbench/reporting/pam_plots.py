"""Figures of chapter 3 (PAM): bluefish Figs. 3.5a/b, zebrafish Figs. 3.9–3.10, Eq. 3.12.

Every function takes precomputed arrays (never computes) and an optional
``ax``, and returns the figure.
"""

from __future__ import annotations

import numpy as np

from workbench.reporting.figures import new_axes

__all__ = [
    "mc_convergence",
    "zebrafish_perturbation",
    "survival",
    "hybrid_trajectory",
    "bluefish_perturbation",
    "pursuit_angle_sweep",
]

_LABELS = {
    "s": "strike distance s",
    "l": "sensing range l",
    "eta": r"escape duration $\eta$",
    "v_t": r"escape speed $v_t$",
    "chi": r"$\chi$",
    "theta": r"escape angle $\theta$",
    "v_p": r"predator speed $v_p$",
    "delta": r"pursuit angle $\delta$",
}


def mc_convergence(n, p, se, p_analytic, ax=None):
    """Fig. 3.9: running Monte Carlo P_CoA with ±2 SE band, and the Eq. (3.11) value."""
    fig, ax = new_axes(ax)
    ax.semilogx(n, p, color="C0", label="Monte Carlo")
    ax.fill_between(n, p - 2 * se, p + 2 * se, color="C0", alpha=0.25, label=r"$\pm 2$ SE")
    ax.axhline(p_analytic, color="k", ls="--", label="Eq. (3.11)")
    ax.set_xlabel("number of simulated approaches")
    ax.set_ylabel(r"$P_{\mathrm{CoA}}$")
    ax.legend()
    return fig


def zebrafish_perturbation(fractions, survival_by_name, ax=None):
    """Fig. 3.10: P_SnA(1) against the relative change of each parameter mean."""
    fig, ax = new_axes(ax)
    for name, surv in survival_by_name.items():
        ax.plot(100 * np.asarray(fractions), surv, marker=".", label=_LABELS.get(name, name))
    ax.set_xlabel("change of the parameter mean (%)")
    ax.set_ylabel(r"$P_{\mathrm{SnA}}(1) = 1 - P_{\mathrm{CoA}}$")
    ax.legend(fontsize="small")
    return fig


def survival(sim, sim_carry, eq312, ax=None):
    """P_SnA(n): Eq. (3.12) against simulated repeated approaches."""
    fig, ax = new_axes(ax)
    ax.plot(sim.n, eq312, "k--", label="Eq. (3.12)")
    ax.errorbar(sim.n, sim.survival, yerr=2 * sim.stderr, fmt="o", ms=3, label="simulated")
    ax.plot(
        sim_carry.n,
        sim_carry.survival,
        "s",
        ms=3,
        mfc="none",
        label="simulated, range carried over",
    )
    ax.set_xlabel("approach n")
    ax.set_ylabel(r"$P_{\mathrm{SnA}}(n)$")
    ax.legend()
    return fig


def bluefish_perturbation(fractions, probabilistic, deterministic, ax=None):
    """Fig. 3.5a: truncated E[T_c] (solid) and deterministic t_c (dashed) vs parameter change."""
    fig, ax = new_axes(ax)
    x = 100 * np.asarray(fractions)
    labels = {**_LABELS, "v_t": r"prey speed $v_t$"}
    for i, name in enumerate(probabilistic):
        ax.plot(x, probabilistic[name], color=f"C{i}", label=labels.get(name, name))
        ax.plot(x, deterministic[name], color=f"C{i}", ls="--")
    ax.set_xlabel("change of the parameter mean (%)")
    ax.set_ylabel(r"time to capture (s)")
    ax.set_title(
        r"solid: $E[T_c \mid$ capture, $T_c \leq t_{max}]$; dashed: Eq. (3.4) at the means",
        fontsize="small",
    )
    ax.legend()
    return fig


def pursuit_angle_sweep(mu_delta, expected, deterministic, optimum, intercept, ax=None):
    """Fig. 3.5b: time to capture against the (mean) pursuit angle, with the optima."""
    fig, ax = new_axes(ax)
    deg = np.degrees(np.asarray(mu_delta))
    ax.plot(deg, expected, label=r"$E[T_c \mid$ capture, $T_c \leq t_{max}]$")
    ax.plot(deg, deterministic, "--", label="Eq. (3.4) at the mean speeds")
    ax.plot(np.degrees(optimum[0]), optimum[1], "ko", label="IPOPT optimum (probabilistic)")
    ax.plot(np.degrees(intercept[0]), intercept[1], "k^", label="intercept angle")
    ax.set_xlabel(r"(mean) pursuit angle $\mu_\delta$ (deg)")
    ax.set_ylabel("time to capture (s)")
    ax.legend(fontsize="small")
    return fig


def hybrid_trajectory(traj, ax=None):
    """Fig. 3.8: range and prey speed of one simulated prey, escapes and strikes marked."""
    fig, axes = new_axes(ax, nrows=2, figsize=(6.4, 5.0), sharex=True)
    a0, a1 = axes[0], axes[1]
    a0.plot(traj.t, 1e3 * traj.r, color="C0")
    for te in traj.escape_times:
        a0.axvline(te, color="0.7", lw=0.6)
    for t, r, ok in traj.strikes:
        a0.plot(t, 1e3 * r, "kx" if ok else "k.", ms=8 if ok else 5)
    a0.set_ylabel("range r (mm)")
    a0.set_title("x: successful strike, dot: failed strike, grey: escape onsets", fontsize="small")
    a1.plot(traj.t, traj.prey_speed, color="C1")
    a1.set_xlabel("time t (s)")
    a1.set_ylabel("prey speed (m/s)")
    return fig
