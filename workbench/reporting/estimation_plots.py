"""Figures of the estimators: marginal posteriors over time (Fig. 5.8), tracking
errors (Fig. 5.9) and the estimator benchmark. Plot functions draw only."""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import ScalarFormatter

from workbench.reporting.figures import new_axes

_LABELS = (r"$\phi_0$ (rad)", r"$y_v$ (m)", r"$\gamma$ (m$^2$/s)")


def marginals_over_time(display: dict, *, path: int, ax=None):
    """Fig. 5.8: marginal posteriors (phi_0 by Eq. 5.31, y_v, gamma; each step scaled to
    its maximum) over time, with the ground truth in white.

    ``display`` is the problem's display data (``t``, ``nodes``, ``marginals``,
    ``truth``; empty when the estimator has no grid).
    """
    fig, axes = new_axes(ax, nrows=3, ncols=1, figsize=(7.0, 7.5), sharex=True)
    d = display
    if not d or "marginals" not in d:
        axes[0].text(
            0.5,
            0.5,
            "no grid marginals for this estimator",
            ha="center",
            transform=axes[0].transAxes,
        )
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


def tracking_errors(
    est_run, true_run, idle_run, *, path: int, display: dict | None = None, ax=None
):
    """Fig. 5.9: (a) tracking error y_v - y_ref with estimate, true-state and idle feedback;
    (b) the MAP estimate's errors in x_v (= a phi / 2 pi) and y_v (``display``)."""
    fig, axes = new_axes(ax, nrows=2, ncols=1, figsize=(7.0, 5.6), sharex=True)
    a = axes[0]
    for run, label in (
        (est_run, "estimate feedback"),
        (true_run, "true-state feedback"),
        (idle_run, "idle foil"),
    ):
        a.plot(run.t, run.tracking_error(), label=label, lw=1.0)
    a.set_ylabel(r"$y_v - y_{v,\mathrm{ref}}$ (m)")
    a.set_title(f"Tracking and estimation errors, path {path}")
    a.legend(fontsize=8)
    b = axes[1]
    d = display or {}
    if "x_v_error" in d:
        b.plot(est_run.t, d["x_v_error"], label=r"$\hat x_v - x_v$", lw=1.0)
        b.plot(est_run.t, d["y_v_error"], label=r"$\hat y_v - y_v$", lw=1.0)
        b.legend(fontsize=8)
    b.set_ylabel("estimate error (m)")
    b.set_xlabel("t (s)")
    for x in axes:
        x.axvline(5.0, color="k", ls="--", lw=0.8)
    return fig


def benchmark_bars(
    table: dict,
    metric: str,
    *,
    ax=None,
    log: bool = False,
    reference: float | None = None,
    reference_label: str = "",
    ylabel: str | None = None,
):
    """Bar chart of one metric across estimators (``table[name][metric]``), values on the bars.

    Parameters
    ----------
    table : dict
        ``table[name][metric]`` per estimator.
    metric : str
    ax : Axes, optional
    log : bool
        Logarithmic value axis.
    reference : float, optional
        Draw this value as a dashed line (e.g. the nominal 0.95 of a coverage).
    reference_label : str
        Its legend entry.
    ylabel : str, optional
        Axis label (default: ``metric``).
    """
    fig, a = new_axes(ax, figsize=(7.0, 3.6))
    names = list(table)
    vals = [float(table[n][metric]) for n in names]
    bars = a.bar(range(len(names)), vals)
    # A zero or missing bar is invisible: its number says which it is.
    a.bar_label(bars, labels=[f"{v:.2g}" for v in vals], fontsize=7, padding=1)
    a.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=8)
    a.set_ylabel(ylabel or metric)
    if reference is not None:
        a.axhline(reference, color="k", ls="--", lw=1, label=reference_label or None)
        if reference_label:
            a.legend(fontsize=8, loc="upper right", framealpha=0.9)
    if log:
        a.set_yscale("log")
    else:
        finite = [v for v in vals + [reference or 0.0] if np.isfinite(v)]
        a.set_ylim(0, 1.15 * max(finite + [1e-12]))
    fig.tight_layout()
    return fig


def _pareto(cost: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both cost and error, by cost."""
    order = np.lexsort((error, cost))
    front, best = [], np.inf
    for i in order:
        if np.isfinite(error[i]) and error[i] < best:
            front.append(i)
            best = error[i]
    return np.array(front, dtype=int)


def benchmark_accuracy_cost(table: dict, *, ax=None):
    """Accuracy vs cost of every estimator, with failure and wrong-mode rates beside it.

    Left: RMSE of φ against the median time per filter step (log-log), open
    loop (circles) and closed loop (squares) marked, the Pareto front of each
    loop drawn (no estimator is both cheaper and more accurate than a point
    on it).  Right: failure and wrong-mode rates of the same estimators.

    Parameters
    ----------
    table : dict
        ``table["<estimator>/<open|closed>-loop"]`` with ``rmse_phi``,
        ``ms_per_step``, ``failure_rate`` and ``wrong_mode_rate`` (the
        estimator benchmark's ``estimators``).
    ax : pair of Axes, optional
    """
    fig, axes = new_axes(ax, ncols=2, figsize=(11.0, 5.4), gridspec_kw={"width_ratios": [1.6, 1.0]})
    a, b = axes[0], axes[1]
    names = list(table)
    loops = sorted({n.rsplit("/", 1)[-1] for n in names})
    markers = {"open-loop": "o", "closed-loop": "s"}
    base_names = sorted({n.rsplit("/", 1)[0] for n in names})
    colors = {bn: f"C{i % 10}" for i, bn in enumerate(base_names)}
    for loop in loops:
        sel = [n for n in names if n.endswith("/" + loop)]
        cost = np.array([float(table[n]["ms_per_step"]) for n in sel])
        err = np.array([float(table[n]["rmse_phi"]) for n in sel])
        for n, c, r in zip(sel, cost, err):
            a.scatter(
                c,
                r,
                marker=markers.get(loop, "^"),
                s=46,
                color=colors[n.rsplit("/", 1)[0]],
                edgecolor="k",
                linewidth=0.5,
                zorder=3,
            )
        front = _pareto(cost, err)
        if front.size:
            a.plot(
                cost[front],
                err[front],
                "--" if loop == "open-loop" else "-",
                color="0.4",
                drawstyle="steps-post",
                zorder=2,
                label=f"Pareto front, {loop}",
            )
        a.scatter([], [], marker=markers.get(loop, "^"), color="w", edgecolor="k", label=loop)
    a.set_xscale("log")
    a.set_yscale("log")
    a.xaxis.set_major_formatter(ScalarFormatter())
    a.xaxis.set_minor_formatter(ScalarFormatter())
    a.tick_params(axis="x", which="minor", labelsize=7)
    a.set_xlabel("cost: median time per filter step [ms]")
    a.set_ylabel("accuracy: RMSE of φ [rad]")
    # Colour names the estimator (one legend below both panels, no labels to collide on
    # the points); marker and line style name the loop.
    fig.legend(
        handles=[
            Line2D(
                [],
                [],
                ls="",
                marker="o",
                markersize=7,
                color=colors[bn],
                markeredgecolor="k",
                markeredgewidth=0.5,
                label=bn,
            )
            for bn in base_names
        ],
        fontsize=8,
        loc="lower center",
        ncol=min(6, len(base_names)),
        frameon=False,
        title="estimator (colour of its points)",
        title_fontsize=8,
    )
    a.legend(fontsize=8, loc="best")
    a.grid(True, which="both", alpha=0.25)
    y = np.arange(len(names))
    fail = [float(table[n]["failure_rate"]) for n in names]
    wrong = [float(table[n]["wrong_mode_rate"]) for n in names]
    b.barh(y - 0.2, fail, height=0.4, color="C3", label="failure rate")
    b.barh(y + 0.2, wrong, height=0.4, color="C1", label="wrong-mode rate")
    b.set_yticks(y, names, fontsize=7)
    b.invert_yaxis()
    b.set_xlim(0, 1)
    b.set_xlabel("fraction of runs")
    b.legend(fontsize=8, loc="lower right")
    fig.tight_layout(rect=(0.0, 0.06 + 0.045 * ((len(base_names) + 5) // 6), 1.0, 1.0))
    return fig


_BENCH_COLS = (
    "rmse_phi",
    "rmse_y_v",
    "rmse_gamma",
    "coverage95",
    "nees_mean",
    "wrong_mode_rate",
    "failure_rate",
    "converge_time_median",
    "ms_per_step",
)


def benchmark_tables_markdown(estimators: dict, faults: list[dict]) -> str:
    """The estimator table and the fault table as Markdown (formatting only)."""
    lines = [
        "| estimator | " + " | ".join(_BENCH_COLS) + " |",
        "|---" * (len(_BENCH_COLS) + 1) + "|",
    ]
    for name, m in estimators.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[c]:.4g}" for c in _BENCH_COLS) + " |")
    lines += [
        "",
        "| fault | estimator | completed | injected | flagged: non-finite updates / gated channels "
        "/ gated updates | gated per channel | suspect sensors | RMSE (phi, y_v, gamma) | clean RMSE | "
        "recovered | warning |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for f in faults:
        rm = ", ".join(f"{x:.3g}" for x in f["rmse"])
        rc = ", ".join(f"{x:.3g}" for x in f["rmse_clean"]) if f.get("rmse_clean") else "—"
        inj = ", ".join(f"{k} {v}" for k, v in f["injected"].items() if v) or "—"
        lines.append(
            f"| {f['fault']} | {f['estimator']} | {f['completed']} | {inj} | "
            f"{f['flagged_nonfinite_updates']} / {f['flagged_channels_gated']} / "
            f"{f['flagged_updates_gated']} | {f.get('gated_per_channel', '—')} | "
            f"{f.get('suspect_sensors') or '—'} | {rm} | {rc} | {f['recovered']} | {f['warning']} |"
        )
    return "\n".join(lines)


def write_benchmark_report(
    values: dict, figures: dict, out_dir, *, title: str = "Estimator benchmark"
):
    """Write ``estimator-benchmark.md`` and ``.html`` (tables and PNG figures) into ``out_dir``.

    Returns the two paths.
    """
    import base64
    import html
    from pathlib import Path

    from workbench.io import atomic_write_bytes, atomic_write_text
    from workbench.reporting.figures import png_bytes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md_table = benchmark_tables_markdown(values["estimators"], values["faults"])
    pngs = {name: png_bytes(fig) for name, fig in figures.items()}
    for name, data in pngs.items():
        atomic_write_bytes(out / f"estimator-benchmark__{name}.png", data)
    intro = (
        f"{values['n_seeds']} seeds x {values['n_steps']} steps per estimator and loop; RMSE over the "
        "second half; coverage of the 95% credible intervals; NEES (3 for a consistent filter)."
    )
    md = [f"# {title}", "", intro, "", md_table, ""]
    md += [f"![{n}](estimator-benchmark__{n}.png)" for n in pngs]
    md_path = out / "estimator-benchmark.md"
    atomic_write_text(md_path, "\n".join(md) + "\n")
    rows = "".join(
        "<tr>"
        + "".join(f"<td>{html.escape(c.strip())}</td>" for c in line.strip("|").split("|"))
        + "</tr>"
        for line in md_table.splitlines()
        if line.startswith("|") and "---" not in line
    )
    imgs = "".join(
        f"<figure><img src='data:image/png;base64,{base64.b64encode(d).decode()}' "
        f"alt='{html.escape(n)}'><figcaption>{html.escape(n)}</figcaption></figure>"
        for n, d in pngs.items()
    )
    page = (
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        "<style>table{border-collapse:collapse;font-size:0.85em}td{border:1px solid #ccc;padding:2px 6px}"
        "img{max-width:100%}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p><table>{rows}</table>{imgs}</body></html>"
    )
    html_path = out / "estimator-benchmark.html"
    atomic_write_text(html_path, page)
    return md_path, html_path
