"""Figures of the foil-flow problem (Fig. 5.3, Fig. 1.2, pressure traces, tracking).

Every function takes arrays computed by ``problems/foil_flow.py`` (the
problem's ``result.data``), draws, and returns the figure; nothing here
computes flow quantities.
"""

from __future__ import annotations

import numpy as np

from .figures import new_axes

__all__ = ["flow_planes", "street", "pressure_traces", "closed_loop"]


def _pressure_levels(q):
    """Gauge-pressure levels from -2q to the stagnation value q = rho U^2 / 2."""
    return np.linspace(-2.0 * q, q, 31)


def _stream_levels(psi, n=41):
    lo, hi = np.nanpercentile(psi, [2, 98])
    return np.linspace(lo, hi, n)


def _vortex_marks(ax, pos, sign):
    for z, s in zip(pos, sign):
        ax.plot(z.real, z.imag, "o", ms=6, mfc="w" if s > 0 else "k", mec="k")


def flow_planes(d: dict, ax=None):
    """Fig. 5.3: streamlines and gauge pressure in (a) the circle plane, (b) the foil plane."""
    fig, axes = new_axes(ax, ncols=2, figsize=(12.0, 4.6), constrained_layout=True)
    q = d["dynamic_pressure"]
    x, y = d["x"], d["y"]
    for axi, psi, p, body, vort, title in (
        (
            axes[0],
            d["psi_circle"],
            d["p_circle"],
            d["circle"],
            d["vortices_circle"],
            r"(a) $\zeta$-plane",
        ),
        (axes[1], d["psi_foil"], d["p_foil"], d["foil"], d["vortices_foil"], r"(b) $z$-plane"),
    ):
        cs = axi.contourf(
            x, y, np.clip(p, -2 * q, q), levels=_pressure_levels(q), cmap="RdBu_r", extend="both"
        )
        axi.contour(
            x, y, psi, levels=_stream_levels(psi), colors="w", linewidths=0.6, linestyles="solid"
        )
        axi.fill(body.real, body.imag, color="0.3")
        _vortex_marks(axi, vort, d["vortex_sign"])
        if axi is axes[1]:
            axi.plot(d["sensors"].real, d["sensors"].imag, "o", color="r", ms=3)
        axi.set_xlim(x[0], x[-1])
        axi.set_ylim(y[0], y[-1])
        axi.set_aspect("equal")
        axi.set_title(title)
        axi.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    phi, y_v, gamma, alpha = d["state"]
    fig.suptitle(
        rf"$\phi$={phi:.2f} rad, $y_v$={y_v:.3f} m, $\gamma$={gamma:.4f} m$^2$/s, "
        rf"$\alpha$={alpha:.2f} rad (foil frame)"
    )
    fig.colorbar(cs, ax=axes, label=r"$p - p_\infty$ (Pa)", shrink=0.85)
    return fig


def street(d: dict, ax=None):
    """Fig. 1.2 style: (a) Kármán and (b) reverse Kármán street, frame moving with the vortices."""
    fig, axes = new_axes(ax, ncols=2, figsize=(11.0, 4.0), constrained_layout=True)
    for axi, key, title in (
        (axes[0], "karman", "(a) Kármán street"),
        (axes[1], "reverse", "(b) reverse Kármán street"),
    ):
        e = d[key]
        p = e["p"]
        lim = np.nanpercentile(np.abs(p), 95)
        axi.contourf(
            d["x"],
            d["y"],
            np.clip(p, -lim, lim),
            levels=np.linspace(-lim, 0, 21),
            cmap="Blues_r",
            extend="min",
        )
        axi.contour(
            d["x"],
            d["y"],
            e["psi"],
            levels=_stream_levels(e["psi"], 31),
            colors="w",
            linewidths=0.6,
        )
        sign = d["vortex_sign"] * np.sign(e["gamma"])
        _vortex_marks(axi, d["vortices"], sign)
        axi.set_xlim(d["x"][0], d["x"][-1])
        axi.set_ylim(d["y"][0], d["y"][-1])
        axi.set_aspect("equal")
        axi.set_title(title + " (white: anticlockwise)")
        axi.set_xlabel(r"$x - x_v$ (m)")
    axes[0].set_ylabel(r"$y - y_v$ (m)")
    return fig


def pressure_traces(traces: dict, ax=None):
    """Pressure differences along the reference paths of Eqs. 5.29-5.30 (alpha = 0).

    Dotted: with the foil's heave in the oncoming flow (``y_v_dot`` of the path).
    """
    fig, axes = new_axes(
        ax, ncols=len(traces), figsize=(11.0, 3.8), sharey=False, constrained_layout=True
    )
    for axi, (name, tr) in zip(np.atleast_1d(axes), traces.items()):
        for k in range(tr["dp"].shape[-1]):
            (line,) = axi.plot(tr["phi"], tr["dp"][:, k], label=rf"$\Delta p_{k + 1}$")
            if "dp_heave" in tr:
                axi.plot(
                    tr["phi"],
                    tr["dp_heave"][:, k],
                    color=line.get_color(),
                    ls=":",
                    lw=0.9,
                    label=rf"$\Delta p_{k + 1}$ with heave" if k == 0 else None,
                )
        axi.set_title(name)
        axi.set_xlabel(r"$\phi$ (rad)")
    np.atleast_1d(axes)[0].set_ylabel("pressure difference (Pa)")
    np.atleast_1d(axes)[0].legend()
    return fig


def closed_loop(loops: dict, ax=None):
    """Closed-loop tracking on the true state: y_v, y_ref and alpha against time.

    ``loops[reference][damping_label]`` are :class:`~workbench.models.foil.ClosedLoopResult`.
    """
    fig, axes = new_axes(
        ax, nrows=2, ncols=len(loops), figsize=(11.0, 5.5), sharex=True, constrained_layout=True
    )
    axes = np.asarray(axes).reshape(2, -1)
    for j, runs in enumerate(loops.values()):
        first = next(iter(runs.values()))
        axes[0, j].plot(first.t, first.y_ref, "k--", label=r"$y_{v,ref}$")
        for label, res in runs.items():
            (line,) = axes[0, j].plot(
                res.t, res.y_v, label=rf"$y_v$, b = {res.params.b:g} kg/s ({label})"
            )
            axes[1, j].plot(
                res.t, res.alpha, color=line.get_color(), label=f"applied, b = {res.params.b:g}"
            )
            axes[1, j].plot(res.t, res.alpha_command, color=line.get_color(), alpha=0.35, lw=0.8)
        axes[1, j].axhline(first.params.alpha_max, color="0.5", lw=0.6, ls=":")
        axes[1, j].axhline(-first.params.alpha_max, color="0.5", lw=0.6, ls=":")
        axes[1, j].set_ylim(-3 * first.params.alpha_max, 3 * first.params.alpha_max)
        axes[0, j].set_title(first.reference.name)
        axes[1, j].set_xlabel("t (s)")
    axes[0, 0].set_ylabel(r"$y_v$ (m)")
    axes[1, 0].set_ylabel(r"$\alpha$ (rad; faint: Eq. 5.27 command)")
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    return fig
