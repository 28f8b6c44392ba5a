"""Figures of chapter 4 (the Chaplygin fish).  Plot only: every function takes
arrays computed elsewhere and an optional ``ax``, and returns the figure."""

from __future__ import annotations

import numpy as np

from workbench.reporting.figures import new_axes

__all__ = [
    "step_response",
    "sleigh_paths",
    "limit_cycle_plane",
    "boundary_map",
    "continuation_branch",
    "pursuit_trajectories",
    "deviation_bounds",
    "motor_pursuit",
]


def limit_cycle_plane(
    orbit: np.ndarray,
    mean_speed: float,
    mean_speed_theory: float,
    transient: np.ndarray | None = None,
    ax=None,
):
    """Fig. 4.2: the cycle in the (v, omega) plane with the mean speed dashed."""
    fig, ax = new_axes(ax)
    if transient is not None:
        ax.plot(transient[:, 0], transient[:, 2], color="0.75", lw=0.8, label="transient")
    ax.plot(orbit[:, 0], orbit[:, 2], color="C0", lw=2, label="limit cycle (shooting)")
    ax.axvline(mean_speed, ls="--", color="k", label=r"$\bar v$ (orbit)")
    ax.axvline(mean_speed_theory, ls=":", color="C3", label=r"$bK_1/(ml)$ (Eq. 4.20)")
    ax.set_xlabel("v [m/s]")
    ax.set_ylabel(r"$\omega$ [rad/s]")
    ax.legend(fontsize=8)
    return fig


def boundary_map(rows: list[dict], ax=None):
    """Fig. 4.5: K1_max(K2) per a; above each curve (larger K2) the desired cycle."""
    fig, ax = new_axes(ax)
    for i, a in enumerate(sorted({r["a"] for r in rows})):
        sel = sorted((r for r in rows if r["a"] == a), key=lambda r: r["K2"])
        k2 = [r["K2"] for r in sel]
        ax.plot(
            [r["K1_max_continuation"] for r in sel],
            k2,
            "-",
            color=f"C{i}",
            label=f"a = {a:g} (continuation)",
        )
        ax.plot(
            [r["K1_max_simulation"] for r in sel],
            k2,
            "o",
            mfc="none",
            color=f"C{i}",
            label=f"a = {a:g} (simulation)",
        )
    ax.set_xlabel(r"$K_1$ [1/s]")
    ax.set_ylabel(r"$K_2$ [1/s$^2$]")
    ax.legend(fontsize=7)
    return fig


def continuation_branch(
    lam: np.ndarray, period: np.ndarray, max_modulus: np.ndarray, lam_label: str, ax=None
):
    """Period and largest nontrivial Floquet modulus along a continued branch."""
    fig, axes = new_axes(ax, nrows=2, ncols=1, figsize=(6.4, 5.5), sharex=True)
    stable = max_modulus < 1
    axes[0].plot(lam, period, "-", color="0.6")
    axes[0].plot(lam[stable], period[stable], ".", color="C0", label="stable")
    axes[0].plot(lam[~stable], period[~stable], ".", color="C3", label="unstable")
    axes[0].set_ylabel("period T [s]")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(lam, max_modulus, ".-")
    axes[1].axhline(1.0, ls="--", color="k")
    axes[1].set_ylabel("max nontrivial |multiplier|")
    axes[1].set_xlabel(lam_label)
    return fig


def pursuit_trajectories(runs: list[dict], ax=None):
    """Fig. 4.7: predator (solid) and prey (dashed) paths, one panel per tactic."""
    n = len(runs)
    fig, axes = new_axes(ax, nrows=1, ncols=n, figsize=(3.2 * n, 3.4))
    axes = np.atleast_1d(axes)
    for a, run in zip(axes, runs):
        s = run["states"]
        a.plot(s[:, 0], s[:, 1], "-", color="C0", label="predator")
        a.plot(s[:, 5], s[:, 6], "--", color="C3", label="prey")
        for k in np.linspace(0, len(s) - 1, 6).astype(int):
            a.plot([s[k, 0], s[k, 5]], [s[k, 1], s[k, 6]], ":", color="0.6", lw=0.8)
        a.set_title(run["label"], fontsize=9)
        a.set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=7)
    return fig


def deviation_bounds(
    t: np.ndarray, delta1: np.ndarray, delta_star: np.ndarray, max_eps: float, ax=None
):
    """Fig. 4.6: deviation angle against delta* +- max eps (Eq. 4.31)."""
    fig, ax = new_axes(ax)
    ax.plot(t, delta1, color="C0", lw=0.8, label=r"$\delta_1$")
    ax.plot(t, delta_star, color="k", label=r"$\delta^*$")
    ax.plot(t, delta_star + max_eps, "--", color="C3", label=r"$\delta^* \pm \max\epsilon$")
    ax.plot(t, delta_star - max_eps, "--", color="C3")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle [rad]")
    ax.legend(fontsize=8)
    return fig


def motor_pursuit(runs: list[dict], ax=None):
    """Fig. 4.13: motor-in-the-loop pursuit paths (left) and, for the first run, the
    desired heading (line of sight) against the IMU heading estimate (right)."""
    fig, axes = new_axes(ax, nrows=1, ncols=2, figsize=(10.0, 4.0))
    for i, run in enumerate(runs):
        s, prey = run["states"], run["prey"]
        axes[0].plot(s[:, 0], s[:, 1], color=f"C{i}", label=run["label"])
        axes[0].plot(prey[:, 0], prey[:, 1], "--", color=f"C{i}", lw=0.8)
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=8)
    first = runs[0]
    t = first["t"][: len(first["desired_heading"])]
    axes[1].plot(t, np.degrees(np.unwrap(first["desired_heading"])), label="desired (LOS)")
    axes[1].plot(t, np.degrees(first["heading_estimate"]), lw=0.8, label="IMU heading")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("heading [deg]")
    axes[1].legend(fontsize=8)
    return fig


def sleigh_paths(forward: np.ndarray, spinning: np.ndarray, K1_spinning: float, ax=None):
    """Fig. 4.3: (a) forward swimming and (b) spinning paths of the centre of mass."""
    fig, axes = new_axes(ax, nrows=1, ncols=2, figsize=(9.0, 3.8))
    for a, path, title in (
        (axes[0], forward, "(a) forward swimming"),
        (axes[1], spinning, f"(b) spinning, K1 = {K1_spinning:.3g}"),
    ):
        a.plot(path[:, 0], path[:, 1], color="C0")
        a.set_title(title, fontsize=9)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    return fig


def step_response(runs: list[dict], ax=None):
    """Fig. 4.12: heading step through the motor; true heading (motion capture),
    IMU estimate and the stroke-averaged true heading."""
    fig, ax = new_axes(ax)
    for i, run in enumerate(runs):
        ax.plot(
            run["t"],
            np.degrees(run["heading"]),
            color=f"C{i}",
            lw=0.7,
            label=f"true heading, {run['label']}",
        )
        ax.plot(run["t"], np.degrees(run["mean_heading"]), color=f"C{i}", lw=2)
        ax.plot(
            run["t"],
            np.degrees(run["heading_estimate"]),
            "--",
            color=f"C{i}",
            lw=0.7,
            label=f"IMU heading, {run['label']}",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heading [deg]")
    ax.legend(fontsize=7)
    return fig
