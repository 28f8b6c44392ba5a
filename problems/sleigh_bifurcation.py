"""sleigh-bifurcation: bifurcations of the reduced pendulum Eqs. 4.12–4.15
(§4.1.3, Figs. 4.4–4.5): the Hopf point a = 0, the global bifurcation a*,
continuation of the cycle in K1 through its fold to the heteroclinic loop
(period -> inf), and the boundary map K1_max(K2) two ways."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.models.sleigh import CLOSED_LOOP_PARAMS, SleighParams
from workbench.params import ParameterError, check_increasing, check_int, check_positive, check_size
from workbench.periodic.boundary import k1_max, k1_max_map
from workbench.periodic.continuation import ContinuationOptions, continue_periodic_orbit
from workbench.periodic.global_bifurcation import (
    BoundaryOptions,
    a_star,
    boundary_by_continuation,
    eq_4_15_flow,
    pendulum_flow,
)
from workbench.periodic.shooting import ShootingOptions, limit_cycle_by_shooting
from workbench.periodic.sleigh_orbit import forward_swimming_cycle, sleigh_flow
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Size limits: values per map axis and cells of the Fig. 4.5 map (12 published),
#: shooting segments, simulated natural periods of the simulation criterion, the K1
#: continuation's period cap, and natural-continuation steps through the Hopf point.
MAX_MAP_AXIS = 1000
MAX_MAP_CELLS = 10_000
MAX_SEGMENTS = 1000
MAX_SIM_PERIODS = 1.0e5
MAX_BRANCH_PERIOD = 1.0e4
MAX_STEPS = 10**5


@dataclass(frozen=True)
class Params:
    """Parameters of the bifurcation study (Eq. 4.12 in a, K1, K2)."""

    a_values: tuple[float, ...] = (0.1, 0.5, 1.0)  #: rows of Fig. 4.5, a = m l^2/(b d) [s]
    K2_values: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)  #: columns of Fig. 4.5 [1/s^2]
    K2_star: float = 1.0  #: K2 of the a* computation (K1 = a, Eq. 4.15)
    a_branch: float = 0.5  #: a of the K1-continuation demonstration
    K2_branch: float = 0.5  #: K2 of the K1-continuation demonstration
    k1_tol: float = 1e-5  #: K1 tolerance of bisection and of the connection root [1/s]
    sim_periods: float = 100.0  #: simulated natural periods in the simulation criterion
    start_offset: float = 1e-3  #: initial heading of the simulation criterion [rad]
    branch_period_max: float = 40.0  #: stop the K1 continuation at this period [s]
    branch_h0: float = 0.05  #: initial arclength step of the K1 continuation
    branch_segments: int = 6  #: multiple-shooting segments along the K1 branch
    hopf_step: float = 0.1  #: step in a of the natural continuation through a = 0
    hopf_a_start: float = 0.97  #: start of that continuation (off the step grid through 0)

    def __post_init__(self):
        for name in ("a_values", "K2_values"):
            vals = getattr(self, name)
            if len(vals) == 0:
                raise ParameterError(name, f"{name} must be a non-empty list (got {vals!r})", vals)
            if len(vals) > MAX_MAP_AXIS:
                raise ParameterError(
                    name, f"{name} must list at most {MAX_MAP_AXIS} values (got {len(vals)})", vals
                )
            for i, v in enumerate(vals):
                check_positive(f"{name}[{i}]", v, what="a positive value (Eq. 4.12)")
        check_increasing("K2_values", self.K2_values, what="the map's columns")
        check_size(
            "a_values x K2_values",
            len(self.a_values) * len(self.K2_values),
            MAX_MAP_CELLS,
            limit_name="MAX_MAP_CELLS",
            unit="boundary cells",
            what="each is a bisection of long simulations; map fewer cells",
        )
        for name in (
            "K2_star",
            "a_branch",
            "K2_branch",
            "k1_tol",
            "sim_periods",
            "start_offset",
            "branch_period_max",
            "branch_h0",
            "hopf_step",
            "hopf_a_start",
        ):
            check_positive(name, getattr(self, name), what="a bifurcation-study setting")
        check_int(
            "branch_segments",
            self.branch_segments,
            minimum=1,
            maximum=MAX_SEGMENTS,
            what="the shooting segments along the K1 branch",
        )
        check_size(
            "sim_periods",
            self.sim_periods,
            MAX_SIM_PERIODS,
            limit_name="MAX_SIM_PERIODS",
            unit="periods",
            what="the simulation criterion's length",
        )
        check_size(
            "branch_period_max",
            self.branch_period_max,
            MAX_BRANCH_PERIOD,
            limit_name="MAX_BRANCH_PERIOD",
            unit="s",
            what="where the K1 continuation stops",
        )
        check_size(
            "hopf_step (hopf_a_start / hopf_step)",
            self.hopf_a_start / self.hopf_step,
            MAX_STEPS,
            limit_name="MAX_STEPS",
            unit="continuation steps",
            what="the natural continuation through a = 0; take larger steps",
        )

    def boundary_options(self) -> BoundaryOptions:
        return BoundaryOptions(
            k1_tol=self.k1_tol, sim_periods=self.sim_periods, start_offset=self.start_offset
        )


def _simulation_worker(item):
    """One cell by the dissertation's criterion (simulation + bisection), a cross-check."""
    a, K2, options = item
    return k1_max(a, K2, method="simulation", options=options).K1_max


def _continuation_worker(item):
    """One row of the map: the fold curve g(s) at s = a sqrt(K2) (errata E4.8), the
    heteroclinic continuation alongside.  A cell where the fold curve fails is reported
    as failed (nan, the reason in ``method``); nothing falls back to another method."""
    a, K2_values, options = item
    curve = k1_max_map([a], K2_values)
    het = boundary_by_continuation(a, K2_values, options)
    return [
        {
            "K1_max_continuation": c.K1_max,
            "K1_fold": c.K1_max,
            "K1_heteroclinic": float(h),
            "method": (
                f"fold curve g(a sqrt(K2)), quarter orbits (residual {c.residual:.1e}, "
                f"{c.iterations} Newton iterations)"
            )
            if c.success
            else f"fold curve FAILED: {c.message}",
        }
        for c, h in zip(curve, het)
    ]


def _hopf_scan(params: Params, quick: bool):
    """Continue the cycle of Eqs. 4.14–4.15 in a through 0 (natural continuation).

    The start ``hopf_a_start`` keeps the steps off ``a = 0`` itself, where the
    orbits form a continuum (the conservative pendulum) and Newton is singular.
    """
    flow = eq_4_15_flow()
    p = np.array([params.hopf_a_start, 1.0])
    warm = flow.trajectory(np.array([0.5, 0.0]), p, 100.0, 1000)
    start = limit_cycle_by_shooting(flow, p, warm[-1], 2 * math.pi, ShootingOptions(n_segments=2))
    if not start.success:
        return None, start.message
    step = params.hopf_step * (2.0 if quick else 1.0)
    branch = continue_periodic_orbit(
        flow,
        p,
        0,
        start,
        ContinuationOptions(
            method="natural", h0=-step, h_max=step, lam_min=-0.5, n_segments=2, max_points=60
        ),
    )
    return branch, branch.message


def _hopf_point(branch) -> float:
    lam = branch.lam
    logm = np.log(branch.max_nontrivial_modulus)
    k = np.nonzero(np.diff(np.sign(logm)) != 0)[0]
    if not k.size:
        return math.nan
    i = k[0]
    return float(lam[i] - logm[i] * (lam[i + 1] - lam[i]) / (logm[i + 1] - logm[i]))


def _k1_branch(params: Params, quick: bool):
    flow = pendulum_flow()
    a, K2 = params.a_branch, params.K2_branch
    p = np.array([a, 0.5 * a * math.sqrt(K2), K2])  # well inside the region
    warm = flow.trajectory(np.array([0.5, 0.0]), p, 200.0, 2000)
    start = limit_cycle_by_shooting(
        flow, p, warm[-1], 2 * math.pi / math.sqrt(K2), ShootingOptions(n_segments=4)
    )
    if not start.success:
        return None
    return continue_periodic_orbit(
        flow,
        p,
        1,
        start,
        ContinuationOptions(
            h0=params.branch_h0,
            h_max=1.0,
            n_segments=params.branch_segments,
            tol=1e-9,
            period_max=params.branch_period_max * (0.8 if quick else 1.0),
            max_points=300,
        ),
    )


def _full_loop_branch(quick: bool):
    """The default fish's own cycle (Eqs. 4.4-4.9, 3 states) continued in K1 up to twice
    the pendulum boundary at its a and K2 (errata E4.12)."""
    prm = SleighParams()
    k1_pend = k1_max(prm.a, prm.K2).K1_max  # nan (no branch bound) if the curve failed
    start = forward_swimming_cycle(prm)
    if not start.success:
        return None, k1_pend
    step = 2.0 if quick else 1.0
    branch = continue_periodic_orbit(
        sleigh_flow(1e-10),
        prm.closed_loop_vector(),
        CLOSED_LOOP_PARAMS.index("K1"),
        start.shooting,
        ContinuationOptions(
            method="natural",
            h0=step,
            h_max=step,
            n_segments=4,
            tol=1e-8,
            lam_max=2.0 * k1_pend,
            max_points=60,
        ),
    )
    return branch, k1_pend


def solve(params: Params, ctx: RunContext) -> ProblemResult:
    opts = params.boundary_options()
    a_vals = params.a_values[:1] if ctx.quick else params.a_values
    K2_vals = params.K2_values[:3] if ctx.quick else params.K2_values
    sim = ctx.sweep(
        _simulation_worker,
        [(a, K2, opts) for a in a_vals for K2 in K2_vals],
        desc="Fig. 4.5 by simulation",
    )
    cont = ctx.sweep(
        _continuation_worker,
        [(a, tuple(K2_vals), opts) for a in a_vals],
        desc="Fig. 4.5 by continuation",
    )
    boundary = []
    i = 0
    for a, rows in zip(a_vals, cont):
        for K2, row in zip(K2_vals, rows):
            boundary.append({"a": a, "K2": K2, "K1_max_simulation": sim[i], **row})
            i += 1
    a_st = a_star(params.K2_star, opts)
    hopf_branch, hopf_msg = _hopf_scan(params, ctx.quick)
    a_hopf = _hopf_point(hopf_branch) if hopf_branch is not None else math.nan
    k1_branch = _k1_branch(params, ctx.quick)
    full_branch, k1_pend = _full_loop_branch(ctx.quick)
    values = {
        "boundary": boundary,
        "a_star": a_st,
        "a_star_over_2sqrtK2": a_st / (2 * math.sqrt(params.K2_star)),
        "hopf_a": a_hopf,
        "hopf_branch": hopf_branch.to_dict() if hopf_branch is not None else None,
        "k1_branch": k1_branch.to_dict() if k1_branch is not None else None,
        "full_loop_branch": full_branch.to_dict() if full_branch is not None else None,
        "full_loop_pendulum_K1_max": k1_pend,
        "full_loop_stable_beyond_pendulum": bool(
            full_branch is not None
            and any(pt.stable and pt.lam > k1_pend for pt in full_branch.points)
        ),
    }
    comparisons = []
    for row in boundary:
        comparisons.append(
            Comparison(
                f"K1_max (a={row['a']:g}, K2={row['K2']:g})",
                {
                    "simulation + bisection": row["K1_max_simulation"],
                    "continuation (max over cycle family)": row["K1_max_continuation"],
                },
                reference="continuation (max over cycle family)",
                atol=3 * params.k1_tol,
                unit="1/s",
                note=f"continuation cell by: {row['method']}; simulation bisection to k1_tol",
            )
        )
        comparisons.append(
            Comparison(
                f"heteroclinic vs fold (a={row['a']:g}, K2={row['K2']:g})",
                {
                    "heteroclinic connection": row["K1_heteroclinic"],
                    "continuation (max over cycle family)": row["K1_max_continuation"],
                },
                reference="continuation (max over cycle family)",
                rtol=1e-3,
                unit="1/s",
                note="the cycle meets an unstable cycle (fold) just after the unstable one is born "
                "at the heteroclinic loop; gap up to 5e-4 relative at small a",
            )
        )
    comparisons.append(
        Comparison(
            "a* > 2 sqrt(K2) (Fig. 4.4 caption)",
            {"connection root": bool(a_st > 2 * math.sqrt(params.K2_star))},
            published="a_star_exceeds_2sqrtK2",
        )
    )
    comparisons.append(
        Comparison(
            "Hopf bifurcation of Eq. 4.15 at a = 0",
            {"Floquet crossing (continuation in a)": a_hopf},
            published="hopf_a",
        )
    )
    ok = (
        math.isfinite(a_hopf)
        and hopf_branch is not None
        and k1_branch is not None
        and all(math.isfinite(r["K1_max_continuation"]) for r in boundary)
    )
    if k1_branch is not None:
        lam = k1_branch.lam
        folds = [b for b in k1_branch.bifurcations if b.kind == "fold" and b.success]
        values["k1_branch_fold"] = folds[0].lam if folds else float(lam.max())
        values["k1_branch_final_period"] = float(k1_branch.period[-1])
        fam = k1_max(params.a_branch, params.K2_branch)
        values["k1_branch_fold_family"] = fam.K1_max
        comparisons.append(
            Comparison(
                f"fold of the K1 branch (a={params.a_branch:g}, K2={params.K2_branch:g})",
                {
                    "pseudo-arclength (fold located on the branch)": values["k1_branch_fold"],
                    "max K1 among the branch points": float(lam.max()),
                    "fold curve (quarter orbits)": fam.K1_max,
                },
                reference="fold curve (quarter orbits)",
                atol=3 * params.k1_tol,
                unit="1/s",
                note="the fold is located on the branch by a secant on the test function "
                "(tangent's K1 component); the points sample it to ~step^2 x curvature",
            )
        )
        comparisons.append(
            Comparison(
                "period at the end of the K1 branch",
                {
                    "pseudo-arclength": float(k1_branch.period[-1]),
                    "period_max": params.branch_period_max * (0.8 if ctx.quick else 1.0),
                },
                reference="period_max",
                rtol=0.25,
                unit="s",
                note="the unstable branch runs into the heteroclinic loop: T grows without bound",
            )
        )
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data={"hopf_branch": hopf_branch, "k1_branch": k1_branch},
        success=ok,
        message="" if ok else _failure(boundary, hopf_msg),
    )


def _failure(boundary: list[dict], hopf_msg: str) -> str:
    bad = [
        f"a={r['a']:g}, K2={r['K2']:g}: {r['method']}"
        for r in boundary
        if not math.isfinite(r["K1_max_continuation"])
    ]
    return "; ".join(bad) if bad else f"a continuation failed: {hopf_msg}"


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import sleigh_plots

    figs = {"fig4_5_boundary": sleigh_plots.boundary_map(result.values["boundary"])}
    br = result.data.get("k1_branch")
    if br is not None:
        mods = np.array(br.max_nontrivial_modulus)
        figs["k1_continuation"] = sleigh_plots.continuation_branch(
            br.lam, br.period, mods, r"$K_1$ [1/s]"
        )
    hb = result.data.get("hopf_branch")
    if hb is not None:
        mods = np.array(hb.max_nontrivial_modulus)
        figs["hopf_continuation"] = sleigh_plots.continuation_branch(
            hb.lam, hb.period, mods, r"$a = K_1$ [s]"
        )
    return figs


PROBLEM = Problem(
    name="sleigh-bifurcation",
    summary="Hopf and global bifurcations of the Chaplygin-fish pendulum; Fig. 4.5 map two ways",
    section="§4.1.3, Figs. 4.4–4.5",
    Params=Params,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "k1_tol",
        "sim_periods",
        "start_offset",
        "branch_period_max",
        "branch_h0",
        "branch_segments",
        "hopf_step",
        "hopf_a_start",
    ),
)
