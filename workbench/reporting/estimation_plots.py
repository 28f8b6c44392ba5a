"""Figures of the estimators: marginal posteriors over time (Fig. 5.8), tracking
errors (Fig. 5.9) and the estimator benchmark. Plot functions draw only."""

from __future__ import annotations


from workbench.reporting.figures import new_axes

_LABELS = (r"$\phi_0$ (rad)", r"$y_v$ (m)", r"$\gamma$ (m$^2$/s)")


def marginals_over_time(run, *, path: int, ax=None):
    """Fig. 5.8: marginal posteriors (phi_0 by Eq. 5.31, y_v, gamma; each step scaled to
    its maximum) over time, with the ground truth in white."""
    fig, axes = new_axes(ax, nrows=3, ncols=1, figsize=(7.0, 7.5), sharex=True)
    d = run.display
    if not d or "marginals" not in d:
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
    """Fig. 5.9: (a) tracking error y_v - y_ref with estimate, true-state and idle feedback;
    (b) the MAP estimate's errors in x_v (= a phi / 2 pi) and y_v."""
    fig, axes = new_axes(ax, nrows=2, ncols=1, figsize=(7.0, 5.6), sharex=True)
    a = axes[0]
    for run, label in ((est_run, "estimate feedback"), (true_run, "true-state feedback"),
                       (idle_run, "idle foil")):
        a.plot(run.t, run.tracking_error(), label=label, lw=1.0)
    a.set_ylabel(r"$y_v - y_{v,\mathrm{ref}}$ (m)")
    a.set_title(f"Tracking and estimation errors, path {path}")
    a.legend(fontsize=8)
    b = axes[1]
    d = est_run.display or {}
    if "x_v_error" in d:
        b.plot(est_run.t, d["x_v_error"], label=r"$\hat x_v - x_v$", lw=1.0)
        b.plot(est_run.t, d["y_v_error"], label=r"$\hat y_v - y_v$", lw=1.0)
        b.legend(fontsize=8)
    b.set_ylabel("estimate error (m)")
    b.set_xlabel("t (s)")
    for x in axes:
        x.axvline(5.0, color="k", ls="--", lw=0.8)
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


_BENCH_COLS = ("rmse_phi", "rmse_y_v", "rmse_gamma", "coverage95", "nees_mean", "wrong_mode_rate",
               "failure_rate", "converge_time_median", "ms_per_step")


def benchmark_tables_markdown(estimators: dict, faults: list[dict]) -> str:
    """The estimator table and the fault table as Markdown (formatting only)."""
    lines = ["| estimator | " + " | ".join(_BENCH_COLS) + " |", "|---" * (len(_BENCH_COLS) + 1) + "|"]
    for name, m in estimators.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[c]:.4g}" for c in _BENCH_COLS) + " |")
    lines += ["", "| fault | estimator | completed | injected | flagged: non-finite updates / gated channels "
              "/ gated updates | RMSE (phi, y_v, gamma) | clean RMSE | recovered | warning |",
              "|---|---|---|---|---|---|---|---|---|"]
    for f in faults:
        rm = ", ".join(f"{x:.3g}" for x in f["rmse"])
        rc = ", ".join(f"{x:.3g}" for x in f["rmse_clean"]) if f.get("rmse_clean") else "—"
        inj = ", ".join(f"{k} {v}" for k, v in f["injected"].items() if v) or "—"
        lines.append(f"| {f['fault']} | {f['estimator']} | {f['completed']} | {inj} | "
                     f"{f['flagged_nonfinite_updates']} / {f['flagged_channels_gated']} / "
                     f"{f['flagged_updates_gated']} | {rm} | {rc} | {f['recovered']} | {f['warning']} |")
    return "\n".join(lines)


def write_benchmark_report(values: dict, figures: dict, out_dir, *, title: str = "Estimator benchmark"):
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
    intro = (f"{values['n_seeds']} seeds x {values['n_steps']} steps per estimator and loop; RMSE over the "
             "second half; coverage of the 95% credible intervals; NEES (3 for a consistent filter).")
    md = [f"# {title}", "", intro, "", md_table, ""]
    md += [f"![{n}](estimator-benchmark__{n}.png)" for n in pngs]
    md_path = out / "estimator-benchmark.md"
    atomic_write_text(md_path, "\n".join(md) + "\n")
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in line.strip("|").split("|"))
                   + "</tr>" for line in md_table.splitlines() if line.startswith("|") and "---" not in line)
    imgs = "".join(f"<figure><img src='data:image/png;base64,{base64.b64encode(d).decode()}' "
                   f"alt='{html.escape(n)}'><figcaption>{html.escape(n)}</figcaption></figure>"
                   for n, d in pngs.items())
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            "<style>table{border-collapse:collapse;font-size:0.85em}td{border:1px solid #ccc;padding:2px 6px}"
            "img{max-width:100%}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p><table>{rows}</table>{imgs}</body></html>")
    html_path = out / "estimator-benchmark.html"
    atomic_write_text(html_path, page)
    return md_path, html_path
