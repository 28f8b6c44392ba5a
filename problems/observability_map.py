"""Unobservability maps of the foil in the street (Free 2019, §5.4.1, Figs. 5.4–5.5).

* Long-term index (Fig. 5.4): ν of the (φ, y_v, γ) gramian along the 20 Hz
  closed loop (Eq. 5.27, sample-and-hold α, saturation) tracking each
  sinusoid ``A0 cos(φ + φ0) − h/2`` for ``n_periods`` street periods,
  pressures sampled at ``sample_rate``; α is a known input (§5.2.3).
* Short-term index (Fig. 5.5): ν over ``τ = 0.1 s`` from each (φ, y_v) with
  α = 0 and the foil at rest (continuous Gauss–Legendre integral).
* The paths of Eqs. 5.29 (through the vortices) and 5.30 (Kármán gait).

A sinusoid is admissible in Fig. 5.4 when the closed loop stays ``wall_margin``
inside the walls (the street is centred in the tank, so the foil sits at
``−(y_v + h/2)``) and never saturates α; the best sinusoid is the best
admissible one (the vortex-distance constraints belong to ``observability-path``).

Scaling of every ν: states / (1 rad, 0.1 m, 0.05 m²/s), pressures / √R_p
(7 Pa); ν is in seconds.  Both maps are swept through the run's executor.

The damping defaults to ``workbench.models.foil.TRACKABLE_DAMPING`` (1.5 kg/s);
the printed 15 kg/s cannot track Eqs. 5.29–5.30 and is evaluated beside it
(``*_published_b`` keys; errata E5.3-1, E5.4-3).  The exact-vs-empirical
cross-check caps ε by the vortex's closest approach to the trailing edge
(errata E5.4-4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np

from problems._lateral_line import MAX_SAMPLES, PUBLISHED_DAMPING, LateralLineParams
from workbench.params import (
    ParameterError,
    check_finite,
    check_int,
    check_positive,
    check_range,
    check_size,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Quick-mode grid sizes (long-term A0 x phi0, short-term phi x y_v).
QUICK_LONG = (5, 8)
QUICK_SHORT = (24, 24)
#: Work limits of the maps, in gramians: 32x the published long-term map (312 closed
#: loops, each ~0.1-1 s) and 100x the published short-term map (10^4 cells).
MAX_LONG_CELLS = 10_000
MAX_SHORT_CELLS = 10**6


@dataclass(frozen=True)
class ObservabilityMapParams(LateralLineParams):
    """Parameters of the observability maps (shared fields: :class:`LateralLineParams`)."""

    control_rate: float = 20.0  #: controller sample-and-hold rate, Hz (§5.3.3)
    wall_half_width: float = 0.125  #: test-section half width, m (§5.5.1: 25 cm)
    wall_margin: float = 0.01  #: clearance kept from the walls, m (foil half thickness)
    A0_max: float = 0.12  #: largest sinusoid amplitude of Fig. 5.4, m
    n_A0: int = 13  #: amplitudes on [0, A0_max]
    n_phi0: int = 24  #: phase offsets on [-pi, pi)
    tau_short: float = 0.1  #: short-term horizon, s (§5.4.1)
    n_phi: int = 100  #: short-term grid in phi on [-pi, pi)
    n_y_v: int = 100  #: short-term grid in y_v
    y_v_min: float = -0.25  #: short-term grid lower y_v, m
    y_v_max: float = 0.08  #: short-term grid upper y_v, m
    #: largest perturbation of the empirical cross-check (scaled, dimensionless)
    eps: float = 1e-3
    #: the cross-check's y_v perturbation eps * scale_y_v is at most this fraction of the
    #: closest vortex approach to the trailing edge along Eq. 5.29 (the Kutta singularity
    #: sets the O(eps^2) remainder, ~3.5 (eps scale_y_v / d_TE)^2, errata E5.4-1)
    eps_te_fraction: float = 0.02
    #: short-term map points per sweep item (tile): each tile is one batched CasADi
    #: evaluation; tiles run on the run's executor and do not change the values
    tile_points: int = 2500
    #: short-term map points re-evaluated one by one by the adaptive CVODES evaluator
    #: (cross-check of the batched graph)
    n_check_points: int = 8

    def __post_init__(self):
        super().__post_init__()
        for name, what in (
            ("control_rate", "a rate in Hz"),
            ("wall_half_width", "a width in m"),
            ("A0_max", "an amplitude in m"),
            ("tau_short", "a horizon in s"),
        ):
            check_positive(name, getattr(self, name), what=what)
        check_range(
            "wall_margin",
            self.wall_margin,
            0.0,
            self.wall_half_width,
            hi_inclusive=False,
            what="the clearance kept from the walls in m",
        )
        for name in ("n_A0", "n_phi0", "n_phi", "n_y_v"):
            check_int(name, getattr(self, name), minimum=2, maximum=MAX_SHORT_CELLS, what="a count")
        check_int(
            "tile_points",
            self.tile_points,
            minimum=1,
            maximum=10_000_000,
            what="short-term map points per sweep item",
        )
        check_int(
            "n_check_points",
            self.n_check_points,
            minimum=1,
            maximum=10_000,
            what="short-term map points cross-checked by CVODES",
        )
        check_size(
            "n_A0 x n_phi0",
            self.n_A0 * self.n_phi0,
            MAX_LONG_CELLS,
            limit_name="MAX_LONG_CELLS",
            unit="long-term gramians",
            what="each is a closed-loop run; use a coarser map",
        )
        check_size(
            "n_phi x n_y_v",
            self.n_phi * self.n_y_v,
            MAX_SHORT_CELLS,
            limit_name="MAX_SHORT_CELLS",
            unit="short-term gramians",
            what="use a coarser map",
        )
        check_size(
            "tau_short",
            self.tau_short * self.sample_rate,
            MAX_SAMPLES,
            limit_name="MAX_SAMPLES",
            unit="samples",
            what="the short-term horizon",
        )
        check_finite("y_v_min", self.y_v_min, what="the lower y_v of the Fig. 5.5 grid in m")
        check_finite("y_v_max", self.y_v_max, what="the upper y_v of the Fig. 5.5 grid in m")
        if not self.y_v_min < self.y_v_max:
            raise ParameterError(
                "y_v_max",
                f"y_v_max must be > y_v_min (got {self.y_v_min!r}, "
                f"{self.y_v_max!r}); they bound the Fig. 5.5 grid in m",
            )
        r = self.sample_rate / self.control_rate
        if abs(r - round(r)) > 1e-9 or round(r) < 1:
            raise ParameterError(
                "sample_rate",
                f"sample_rate must be an integer multiple of "
                f"control_rate (got {self.sample_rate!r} Hz and "
                f"{self.control_rate!r} Hz)",
                self.sample_rate,
            )
        check_range("eps", self.eps, 1e-8, 1.0, what="the empirical-gramian perturbation")
        check_range(
            "eps_te_fraction",
            self.eps_te_fraction,
            0.0,
            0.5,
            lo_inclusive=False,
            what="the largest y_v perturbation as a fraction of the trailing-edge approach",
        )


# ------------------------------------------------------------------ sweep workers
#: Sinusoids per sweep item of the long-term map (one batched gramian evaluation each).
LONG_TERM_TILE = 64


def long_term_tile(
    items, *, setup, dynamics, n_periods, sample_rate, control_rate, h, wall_half_width, wall_margin
):
    """ν and admissibility of a tile of sinusoids (picklable sweep worker).

    The closed loops run in numpy; their gramians are one batched evaluation
    (:func:`workbench.observability.foil_setup.long_term_nu_batch`)."""
    from workbench.models.foil import SinusoidalReference
    from workbench.observability.foil_setup import long_term_nu_batch

    refs = [SinusoidalReference(A0, phi0, -0.5 * h) for A0, phi0 in items]
    nu, runs = long_term_nu_batch(
        setup,
        dynamics,
        refs,
        n_periods=n_periods,
        sample_rate=sample_rate,
        control_rate=control_rate,
    )
    return [
        {
            "nu": float(v),
            "success": bool(cl.success and not math.isnan(v)),
            "saturated": cl.saturated_fraction,
            "within_walls": bool(np.max(np.abs(cl.y_v + 0.5 * h)) <= wall_half_width - wall_margin),
            "tracking_rms": cl.tail_rms_error(1.0),
        }
        for v, cl in zip(nu, runs)
    ]


def _min_center_vortex_distance(phi, y, a, h):
    """Street-frame distance from the foil centre (origin) to the nearest vortex."""
    x_v = a * phi / (2 * math.pi)
    d = []
    for dx, dy in ((0.0, 0.0), (0.5 * a, h)):
        q = -(x_v + dx)
        xr = q - a * np.round(q / a)
        d.append(np.hypot(xr, y + dy))
    return np.minimum(d[0], d[1])


def grid_local_minima(nu: np.ndarray, admissible: np.ndarray) -> list[tuple[int, int]]:
    """Admissible cells lower than all 8 neighbours (periodic in φ0, axis 1), as Fig. 5.4's
    white circles mark the minima of the test grid."""
    val = np.where(admissible & np.isfinite(nu), nu, np.inf)
    out = []
    nA, nP = val.shape
    for i in range(nA):
        for j in range(nP):
            if not np.isfinite(val[i, j]):
                continue
            nb = [
                val[a, (j + dj) % nP]
                for a in range(max(0, i - 1), min(nA, i + 2))
                for dj in (-1, 0, 1)
                if (a, (j + dj) % nP) != (i, j)
            ]
            if all(val[i, j] < v for v in nb):
                out.append((i, j))
    return out


def solve(params: ObservabilityMapParams, ctx: RunContext) -> ProblemResult:
    from workbench.models.foil import karman_gait_reference, optimal_observability_reference
    from workbench.observability.evaluator import GramianError
    from workbench.observability.foil_setup import (
        closest_trailing_edge_approach,
        long_term_evaluator,
        long_term_gramian,
        map_tiles,
        short_term_evaluator,
        short_term_nu_tile,
    )

    setup, dyn = params.setup(), params.dynamics()
    model = setup.model()
    h = model.h
    nA, nP = QUICK_LONG if ctx.quick else (params.n_A0, params.n_phi0)
    nX, nY = QUICK_SHORT if ctx.quick else (params.n_phi, params.n_y_v)

    # ---- long-term map (Fig. 5.4)
    A0 = np.linspace(0.0, params.A0_max, nA)
    phi0 = np.linspace(-math.pi, math.pi, nP, endpoint=False)
    worker = partial(
        long_term_tile,
        setup=setup,
        dynamics=dyn,
        n_periods=params.n_periods,
        sample_rate=params.sample_rate,
        control_rate=params.control_rate,
        h=h,
        wall_half_width=params.wall_half_width,
        wall_margin=params.wall_margin,
    )
    items = [(a, p) for a in A0 for p in phi0]
    tiles = [items[k : k + LONG_TERM_TILE] for k in range(0, len(items), LONG_TERM_TILE)]
    rows = [r for tile in ctx.sweep(worker, tiles, desc="Fig. 5.4 tiles") for r in tile]
    nu_long = np.array([r["nu"] for r in rows]).reshape(nA, nP)
    admissible = np.array(
        [r["within_walls"] and r["saturated"] == 0.0 and r["success"] for r in rows]
    ).reshape(nA, nP)
    masked = np.where(admissible & np.isfinite(nu_long), nu_long, np.inf)
    i, j = np.unravel_index(int(np.argmin(masked)), masked.shape)
    best = {"A0": float(A0[i]), "phi0": float(phi0[j])}
    nu_best = float(masked[i, j])
    minima = [
        {"A0": float(A0[a]), "phi0": float(phi0[b]), "nu": float(nu_long[a, b])}
        for a, b in grid_local_minima(nu_long, admissible)
    ]

    # ---- the two published paths
    paths = {}
    for key, ref in (
        ("eq_5_29", optimal_observability_reference(h)),
        ("eq_5_30", karman_gait_reference(h)),
    ):
        r = long_term_gramian(
            setup,
            dyn,
            ref,
            n_periods=params.n_periods,
            sample_rate=params.sample_rate,
            control_rate=params.control_rate,
        )
        paths[key] = {
            "nu": r["indices"].nu,
            "indices": r["indices"],
            "run": r["closed_loop"],
            "ref": ref,
            "success": r["success"],
        }
    nu529, nu530 = paths["eq_5_29"]["nu"], paths["eq_5_30"]["nu"]

    # ---- the printed damping b = 15 kg/s beside ours (errata E5.3-1, E5.4-3)
    dyn_pub = params.dynamics(b=PUBLISHED_DAMPING)
    published_b = {
        key: long_term_gramian(
            setup,
            dyn_pub,
            paths[key]["ref"],
            n_periods=params.n_periods,
            sample_rate=params.sample_rate,
            control_rate=params.control_rate,
        )
        for key in ("eq_5_29", "eq_5_30")
    }

    # ---- empirical cross-check on Eq. 5.29's run (same evaluator, 2n simulations).
    # The central-difference remainder is ~3.5 (eps D_y / d_TE)^2 with d_TE the closest
    # vortex approach to the trailing edge (Kutta singularity, errata E5.4-1), so eps is
    # capped at eps_te_fraction d_TE / D_y.
    run = paths["eq_5_29"]["run"]
    d_te = closest_trailing_edge_approach(setup, run)
    from workbench.observability.evaluator import EPS_RANGE

    # never below the evaluator's range: a vortex (almost) on the edge then shows up as a
    # failed cross-check row, not as an error
    eps = max(min(params.eps, params.eps_te_fraction * d_te / params.scale_y_v), 2 * EPS_RANGE[0])
    ev = long_term_evaluator(
        setup,
        dyn,
        params.n_periods * setup.period,
        sample_rate=params.sample_rate,
        control_rate=params.control_rate,
    )
    x0 = np.array([run.phi[0], run.y_v[0], run.y_dot[0], setup.gamma])
    scale4 = np.array([params.scale_phi, params.scale_y_v, 1.0, params.scale_gamma])
    S = setup.output_scale(ev.n_outputs)
    u = run.alpha[: ev.rule.n_intervals, None]
    est = np.ix_([0, 1, 3], [0, 1, 3])
    W_exa = ev.exact(x0, u, state_scale=scale4, output_scale=S)[est]
    W_emp = ev.empirical(x0, u, eps=eps, state_scale=scale4, output_scale=S)[est]
    W_emp2 = ev.empirical(x0, u, eps=0.5 * eps, state_scale=scale4, output_scale=S)[est]
    from workbench.observability import observability_indices

    nu_emp = observability_indices(W_emp).nu
    nu_exa = observability_indices(W_exa).nu
    err1 = np.linalg.norm(W_emp - W_exa) / np.linalg.norm(W_exa)
    err2 = np.linalg.norm(W_emp2 - W_exa) / np.linalg.norm(W_exa)

    # ---- short-term map (Fig. 5.5)
    phis = np.linspace(-math.pi, math.pi, nX, endpoint=False)
    y_v = np.linspace(params.y_v_min, params.y_v_max, nY)
    tiles = map_tiles(phis, nY, params.tile_points)
    short = ctx.sweep(
        partial(short_term_nu_tile, setup=setup, y_v=y_v, tau=params.tau_short),
        tiles,
        desc="Fig. 5.5 tiles",
    )
    nu_short = np.vstack(short)
    # cross-check: points of the batched map against the adaptive CVODES evaluator, one by one
    check_rng = np.random.default_rng(2019)
    picks = [
        (int(i), int(j))
        for i, j in zip(
            check_rng.integers(0, nX, params.n_check_points),
            check_rng.integers(0, nY, params.n_check_points),
        )
    ]
    ev_short = short_term_evaluator(setup, params.tau_short)
    S_short = setup.output_scale(ev_short.n_outputs)
    nu_cvodes, nu_batched = [], []
    for i, j in picks:
        try:
            W_pt = ev_short.exact(
                [phis[i], y_v[j], setup.gamma],
                [0.0],
                state_scale=setup.state_scale,
                output_scale=S_short,
            )
            nu_cvodes.append(observability_indices(W_pt).nu)
        except GramianError:
            nu_cvodes.append(math.nan)
        nu_batched.append(float(nu_short[i, j]))
    finite = np.isfinite(nu_cvodes) & np.isfinite(nu_batched)
    short_dev = (
        float(np.max(np.abs(np.array(nu_batched)[finite] / np.array(nu_cvodes)[finite] - 1)))
        if np.any(finite)
        else math.nan
    )

    # ---- findings
    d_best = (
        float(
            np.min(
                _min_center_vortex_distance(
                    np.linspace(-math.pi, math.pi, 721),
                    best["A0"] * np.cos(np.linspace(-math.pi, math.pi, 721) + best["phi0"])
                    - 0.5 * h,
                    params.spacing,
                    h,
                )
            )
        )
        if np.isfinite(nu_best)
        else math.inf
    )
    through_vortices = bool(d_best < 0.5 * params.chord)
    ratio = nu530 / nu529
    walls = (-0.5 * h - params.wall_half_width, -0.5 * h + params.wall_half_width)
    note = setup.scaling_note()
    rate_note = (
        f"sampled at {params.sample_rate:g} Hz over {params.n_periods} period(s) "
        f"of {setup.period:g} s; {note}"
    )
    success = bool(
        paths["eq_5_29"]["success"] and paths["eq_5_30"]["success"] and np.isfinite(nu_best)
    )
    values = {
        "nu_best_sinusoid": nu_best,
        "best_sinusoid": best,
        "nu_path_eq_5_29": nu529,
        "nu_path_eq_5_30": nu530,
        "nu_ratio_eq_5_30_over_eq_5_29": ratio,
        "nu_scaling": rate_note,
        "short_term_scaling": f"continuous integral over {params.tau_short:g} s, alpha = 0; {note}",
        "best_sinusoid_min_center_vortex_distance": d_best,
        "weakest_direction_eq_5_29": paths["eq_5_29"]["indices"].weakest_direction.tolist(),
        "weakest_direction_eq_5_30": paths["eq_5_30"]["indices"].weakest_direction.tolist(),
        "tracking_rms_eq_5_29": paths["eq_5_29"]["run"].tail_rms_error(1.0),
        "saturated_fraction_eq_5_29": paths["eq_5_29"]["run"].saturated_fraction,
        "short_term_nu_min": float(np.nanmin(nu_short)),
        "short_term_tiles": len(tiles),
        "short_term_cvodes_max_rel_dev": short_dev,
        "short_term_nu_median": float(np.nanmedian(nu_short[np.isfinite(nu_short)])),
        "n_admissible_sinusoids": int(np.count_nonzero(admissible)),
        "grid_local_minima": minima,
        "empirical_gramian_rel_error": err1,
        "empirical_eps": eps,
        "closest_trailing_edge_approach_eq_5_29": d_te,
        "b": params.b,
        "b_published": PUBLISHED_DAMPING,
        "nu_path_eq_5_29_published_b": published_b["eq_5_29"]["indices"].nu,
        "nu_path_eq_5_30_published_b": published_b["eq_5_30"]["indices"].nu,
        "saturated_fraction_eq_5_29_published_b": published_b["eq_5_29"][
            "closed_loop"
        ].saturated_fraction,
        "tracking_rms_eq_5_29_published_b": published_b["eq_5_29"]["closed_loop"].tail_rms_error(
            1.0
        ),
    }
    comparisons = [
        Comparison(
            "Eq. 5.29 path more observable than the Kármán gait (Eq. 5.30)",
            {"ours": bool(nu529 < nu530)},
            published="eq_5_29_more_observable",
        ),
        Comparison(
            "Eq. 5.29 far (>= 10x in nu) more observable than Eq. 5.30",
            {"ours": bool(ratio >= 10.0)},
            published="eq_5_29_far_more_observable",
        ),
        Comparison(
            "most observable sinusoid passes the foil through a vortex",
            {"ours": through_vortices},
            published="best_paths_through_vortices",
        ),
        Comparison(
            "nu of Eq. 5.29: exact vs empirical gramian (eps = %.3g)" % eps,
            {"exact": nu_exa, "empirical": nu_emp},
            reference="exact",
            rtol=5e-3,
            note="central differences are O(eps^2) with remainder ~3.5 (eps D_y/d_TE)^2, "
            "d_TE = %.3g mm the closest vortex approach to the trailing edge; eps "
            "is capped at eps_te_fraction d_TE / D_y" % (1e3 * d_te),
        ),
        Comparison(
            "empirical-gramian error ratio when eps is halved (O(eps^2): 4)",
            {"error(eps)/error(eps/2)": err1 / err2, "O(eps^2)": 4.0},
            reference="O(eps^2)",
            rtol=0.1,
        ),
        Comparison(
            "short-term map: batched RK4 graph vs per-point CVODES at %d sampled points "
            "(max relative deviation of nu)" % len(picks),
            {"deviation": short_dev, "bound": 0.0},
            reference="bound",
            atol=1e-8,
            note="same Gauss-Legendre rule; CVODES tolerance 1e-10, RK4 exact for the "
            "street's constant phase rate",
        ),
        Comparison(
            "nu of Eq. 5.29: one evaluator vs long_term_gramian",
            {"long_term_gramian": nu529, "evaluator": nu_exa},
            reference="long_term_gramian",
            rtol=1e-10,
            note="same computation, two call paths",
        ),
    ]
    data = {
        "A0": A0,
        "phi0": phi0,
        "nu_long": nu_long,
        "admissible": admissible,
        "phi": phis,
        "y_v": y_v,
        "nu_short": nu_short,
        "walls": walls,
        "h": h,
        "best": best,
        "minima": minima,
        "scaling_note": note,
    }
    msg = "" if success else "a path evaluation failed or no sinusoid is admissible"
    return ProblemResult(
        values=values, comparisons=comparisons, data=data, success=success, message=msg
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import observability_plots as op

    d = result.data
    h = d["h"]
    minima = [(m["A0"], m["phi0"]) for m in d["minima"]] or [(d["best"]["A0"], d["best"]["phi0"])]
    fig4 = op.long_term_map(
        d["A0"],
        d["phi0"],
        np.where(d["admissible"], d["nu_long"], np.nan),
        minima=minima,
        chosen=(0.5 * h, 0.0),
        scaling_note="s",
    )
    ph = np.linspace(-math.pi, math.pi, 400)
    b = d["best"]
    paths = {
        "Eq. 5.29": (ph, 0.5 * h * np.cos(ph) - 0.5 * h, "k-"),
        "Eq. 5.30": (ph, 0.5 * h * np.cos(ph + math.pi) - 0.5 * h, "k--"),
        "best sinusoid": (ph, b["A0"] * np.cos(ph + b["phi0"]) - 0.5 * h, "w-"),
    }
    fig5 = op.short_term_map(
        d["phi"], d["y_v"], d["nu_short"], walls=d["walls"], paths=paths, scaling_note="s"
    )
    return {"fig5_4_long_term_index": fig4, "fig5_5_short_term_index": fig5}


PROBLEM = Problem(
    name="observability-map",
    summary="Long- and short-term unobservability maps of the lateral-line foil (Figs. 5.4-5.5)",
    section="§5.4.1-5.4.2, Figs. 5.4-5.5, Eqs. 5.28-5.30",
    Params=ObservabilityMapParams,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "n_A0",
        "n_phi0",
        "n_phi",
        "n_y_v",
        "y_v_min",
        "y_v_max",
        "A0_max",
        "eps",
        "eps_te_fraction",
        "tile_points",
        "n_check_points",
    ),
)
