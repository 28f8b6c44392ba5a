"""Figures of the observability problems (Figs. 5.4, 5.5, optimised paths, sensors).

Every function takes arrays already computed by a problem (nothing is
computed here), an optional ``ax``, and returns the figure.  ν maps are drawn
as ``log10 ν`` (ν spans decades); non-finite cells (vortex cores) are left
blank.
"""

from __future__ import annotations

import numpy as np

from workbench.reporting.figures import new_axes

__all__ = ["long_term_map", "short_term_map", "path_comparison", "sensor_layout"]


def _log_nu(nu):
    nu = np.asarray(nu, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.log10(nu)
    out[~np.isfinite(out)] = np.nan
    return out


def long_term_map(A0, phi0, nu, *, minima=(), chosen=None, scaling_note="", ax=None):
    """Fig. 5.4: long-term ν of sinusoids ``A0 cos(φ + φ0) − h/2``.

    Parameters
    ----------
    A0 : array_like, shape (nA,)
        Amplitudes [m].
    phi0 : array_like, shape (nP,)
        Phase offsets [rad].
    nu : array_like, shape (nA, nP)
        Unobservability index; inadmissible sinusoids may be NaN.
    minima : sequence of (A0, phi0)
        Grid minima (white circles).
    chosen : (A0, phi0), optional
        The experiment's path, Eq. 5.29 (black circle).
    """
    fig, ax = new_axes(ax)
    mesh = ax.pcolormesh(
        np.asarray(phi0), 100 * np.asarray(A0), _log_nu(nu), shading="auto", cmap="viridis"
    )
    fig.colorbar(
        mesh, ax=ax, label=r"$\log_{10}\nu$" + (f" ({scaling_note})" if scaling_note else "")
    )
    for a, p in minima:
        ax.plot(p, 100 * a, "o", mfc="none", mec="white", ms=10, mew=2)
    if chosen is not None:
        ax.plot(chosen[1], 100 * chosen[0], "o", mfc="none", mec="black", ms=12, mew=2)
    ax.set_xlabel(r"phase offset $\phi_0$ [rad]")
    ax.set_ylabel(r"amplitude $A_0$ [cm]")
    ax.set_title(r"Long-term unobservability index, $A_0\cos(\phi+\phi_0)-h/2$")
    return fig


def short_term_map(phi, y_v, nu, *, walls=None, paths=None, scaling_note="", ax=None):
    """Fig. 5.5: short-term ν over the (φ, y_v) plane.

    Parameters
    ----------
    phi : array_like, shape (nP,)
    y_v : array_like, shape (nY,)
        Grid [rad], [m].
    nu : array_like, shape (nP, nY)
    walls : (float, float), optional
        y_v of the test-section walls [m] (dashed black lines).
    paths : dict[str, (phi, y_v, style)], optional
        Reference paths to overlay, e.g. Eqs. 5.29 and 5.30.
    """
    fig, ax = new_axes(ax)
    mesh = ax.pcolormesh(
        np.asarray(phi), 100 * np.asarray(y_v), _log_nu(nu).T, shading="auto", cmap="viridis"
    )
    fig.colorbar(
        mesh, ax=ax, label=r"$\log_{10}\nu$" + (f" ({scaling_note})" if scaling_note else "")
    )
    if walls is not None:
        for w in walls:
            ax.axhline(100 * w, color="black", ls="--", lw=1.2)
    for label, (p, y, style) in (paths or {}).items():
        ax.plot(p, 100 * np.asarray(y), style, lw=2, label=label)
    if paths:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(r"street phase $\phi$ [rad]")
    ax.set_ylabel(r"$y_\mathrm{v}$ [cm]")
    ax.set_title("Short-term unobservability index")
    return fig


def path_comparison(phi, paths, *, walls=None, ax=None):
    """Reference paths ``y_ref(φ)`` (optimised vs sinusoids), walls dashed.

    Parameters
    ----------
    phi : array_like
    paths : dict[str, (y, style)]
    """
    fig, ax = new_axes(ax)
    for label, (y, style) in paths.items():
        ax.plot(phi, 100 * np.asarray(y), style, lw=2, label=label)
    if walls is not None:
        for w in walls:
            ax.axhline(100 * w, color="black", ls="--", lw=1.2)
    ax.set_xlabel(r"street phase $\phi$ [rad]")
    ax.set_ylabel(r"$y_\mathrm{v,ref}$ [cm]")
    ax.legend(fontsize=8)
    ax.set_title("Observability-optimal reference path")
    return fig


def sensor_layout(
    surface, candidates, chosen, *, reference=None, dissertation=None, weights=None, ax=None
):
    """Foil contour, candidate ports (coloured by relaxed weight), chosen set.

    Parameters
    ----------
    surface : array_like of complex
        Foil contour [m].
    candidates : array_like of complex
        Candidate port positions [m].
    chosen : sequence of int
        Indices of the chosen candidates.
    reference : complex, optional
        The leading-edge reference port.
    dissertation : array_like of complex, optional
        The dissertation's four-sensor layout.
    weights : array_like, optional
        SDP relaxation weights per candidate.
    """
    fig, ax = new_axes(ax, figsize=(7.0, 3.0))
    s = np.asarray(surface)
    ax.plot(100 * s.real, 100 * s.imag, "k-", lw=1)
    c = np.asarray(candidates)
    sc = ax.scatter(
        100 * c.real,
        100 * c.imag,
        c=weights if weights is not None else "0.6",
        cmap="magma_r",
        vmin=0,
        vmax=1,
        s=30,
        zorder=3,
        label="candidates",
    )
    if weights is not None:
        fig.colorbar(sc, ax=ax, label="SDP weight")
    ch = c[list(chosen)]
    ax.plot(
        100 * ch.real, 100 * ch.imag, "o", mfc="none", mec="tab:red", ms=11, mew=2, label="chosen"
    )
    if dissertation is not None:
        d = np.asarray(dissertation)
        ax.plot(
            100 * d.real,
            100 * d.imag,
            "s",
            mfc="none",
            mec="tab:blue",
            ms=9,
            label="dissertation layout",
        )
    if reference is not None:
        ax.plot(
            100 * np.real(reference), 100 * np.imag(reference), "k*", ms=12, label="reference port"
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("E-optimal pressure ports")
    return fig
