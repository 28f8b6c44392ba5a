"""Figures of the estimators: marginal posteriors over time (Fig. 5.8), tracking
errors (Fig. 5.9) and the estimator benchmark. Plot functions draw only."""

from __future__ import annotations

import numpy as np

from workbench.reporting.figures import new_axes

_LABELS = (r"$\phi_0$ (rad)", r"$y_v$ (m)", r"$\gamma$ (m$^2$/s)")


def marginals_over_time(run, *, path: int, ax=None):
    """Fig. 5.8: marginal posteriors (phi_0 by Eq. 5.31, y_v, gamma; each step scaled to
    its maximum) over time, with the ground truth in white."""
    fig, axes = new_axes(ax, nrows=3, ncols=1, figsize=(7.0, 7.5), sharex=True)
    d = run.display
    if d is None:
        axes[0].text(0.5, 0.5, "no grid marginals for this estimator", ha="center",
                     transform=axes[0].transAxes)
        return fig
    for i, a in enumerate(axes):
        a.pcolormesh(d["t"], d["nodes"][i], d["marginals"][i].T, shading="nearest", cmap="viridis")
        a.plot(d["t"], d["truth"][i], color="w", lw=1.2)
        a.set_ylabel(_LABELS[i])
    axes[-1].set_xlabel("t (s)")
    for a in axes:
        a.axvline(5.0, color="w", ls="--", lw=0.6)
    axes[0].set_title(f"Marginal posteriors, path {path}")
    return fig


def tracking_errors(est_run, true_run, idle_run, *, path: int, ax=None):
    """Fig. 5.9: tracking error y_v - y_ref for estimate, true-state and idle feedback."""
    fig, a = new_axes(ax, figsize=(7.0, 3.6))
    for run, label in ((est_run, "estimate feedback"), (true_run, "true-state feedback"),
                       (idle_run, "idle foil")):
        a.plot(run.t, run.tracking_error(), label=label, lw=1.0)
    a.axvline(5.0, color="k", ls="--", lw=0.8)
    a.set_xlabel("t (s)")
    a.set_ylabel(r"$y_v - y_{v,\mathrm{ref}}$ (m)")
    a.set_title(f"Tracking error, path {path}")
    a.legend(fontsize=8)
    return fig


def benchmark_bars(table: dict, metric: str, *, ax=None, log: bool = False):
    """Bar chart of one metric across estimators (``table[name][metric]``)."""
    fig, a = new_axes(ax, figsize=(7.0, 3.6))
    names = list(table)
    vals = [float(table[n][metric]) for n in names]
    a.bar(range(len(names)), vals)
    a.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=8)
    a.set_ylabel(metric)
    if log:
        a.set_yscale("log")
    fig.tight_layout()
    return fig
