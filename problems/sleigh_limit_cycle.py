"""sleigh-limit-cycle: the forward-swimming limit cycle of the Chaplygin fish
(§4.1.2–4.1.4, Fig. 4.2) by Newton shooting, with Floquet multipliers, the
averaging predictions Eqs. 4.20, 4.21, 4.31 and a brute-force long simulation.

Floquet multipliers in the JSON
-------------------------------
``floquet_multipliers`` holds the multipliers themselves (eigenvalues of the
monodromy matrix of the 3-state loop Eqs. 4.4, 4.5, 4.9), the trivial one
first, the others by decreasing modulus.  A real multiplier is a plain signed
number (a negative one means the perturbation flips sign every period, which a
modulus would hide); a complex pair is written by ``workbench.io`` as
``{"re": ..., "im": ...}`` objects.  ``floquet_multiplier_moduli`` gives
``|lambda|`` in the same order (stability: every nontrivial modulus < 1) and
``floquet_multipliers_complex`` the same values uniformly as ``[re, im]`` pairs.
A multiplier below the monodromy's resolution (``floquet_resolved`` false; error
bounds in ``floquet_error_bounds``, from the monodromy error estimate
``floquet_monodromy_error``) appears in all three lists as its bound
``{"modulus_at_most": ...}``, never as a number.  ``floquet_log_product`` is
``oint tr f_x dt`` integrated alongside (``log det M``, Liouville).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from workbench.models.sleigh import SleighParams, full_closed_loop_function
from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import check_int, check_positive, check_size
from workbench.periodic.boundary import k1_max
from workbench.periodic.floquet import multiplier_entries
from workbench.periodic.shooting import ShootingOptions
from workbench.periodic.sleigh_orbit import (
    cycle_by_long_simulation,
    forward_swimming_cycle,
    sleigh_flow,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Size limits: shooting segments, samples per period of the orbit averages (float64
#: state samples: 10^7 x 6 x 8 B = 480 MB), and natural periods drawn in Fig. 4.3.
MAX_SEGMENTS = 1000
MAX_GRID = 10**7
MAX_FIGURE_PERIODS = 1.0e4


@dataclass(frozen=True)
class Params:
    """Physical parameters (Table 4.1; l, d chosen, see SleighParams) and gains."""

    m: float = 1.4  #: robot mass [kg] (Table 4.1)
    J: float = 0.005  #: body inertia [kg m^2] (Table 4.1)
    J_d: float = 0.0003  #: wheel inertia [kg m^2] (Table 4.1)
    l: float = 0.05  #: tail-to-centre-of-mass distance [m] (chosen, not in the text)
    d: float = 0.5  #: drag per unit mass zeta_d/m [1/s] (chosen, not in the text)
    K1: float = 1.0  #: rate gain [1/s] (Eq. 4.8)
    K2: float = 10.0  #: heading gain [1/s^2] (Eq. 4.8)
    n_segments: int = 4  #: segments of the multiple-shooting solve
    newton_tol: float = 1e-10  #: Newton residual tolerance (infinity norm)
    reltol: float = 1e-12  #: CVODES relative and absolute tolerance
    long_sim_tol: float = 1e-8  #: periodicity error that ends the brute-force simulation
    n_grid: int = 2048  #: samples per period for the orbit averages
    fig_4_3_periods: float = 15.0  #: natural periods drawn in Fig. 4.3

    def __post_init__(self):
        self.sleigh()  # validates the physics and gains
        check_int("n_segments", self.n_segments, minimum=2, what="the multiple-shooting segments")
        check_int(
            "n_segments",
            self.n_segments,
            maximum=MAX_SEGMENTS,
            what="the multiple-shooting segments",
        )
        check_positive("newton_tol", self.newton_tol, what="the Newton tolerance")
        check_positive("reltol", self.reltol, what="the CVODES tolerance")
        check_positive("long_sim_tol", self.long_sim_tol, what="the brute-force tolerance")
        check_int(
            "n_grid", self.n_grid, minimum=16, maximum=MAX_GRID, what="the samples per period"
        )
        check_positive("fig_4_3_periods", self.fig_4_3_periods, what="the Fig. 4.3 length")
        check_size(
            "fig_4_3_periods",
            self.fig_4_3_periods,
            MAX_FIGURE_PERIODS,
            limit_name="MAX_FIGURE_PERIODS",
            unit="periods",
            what="the Fig. 4.3 length",
        )

    def sleigh(self) -> SleighParams:
        return SleighParams(
            m=self.m, J=self.J, J_d=self.J_d, l=self.l, d=self.d, K1=self.K1, K2=self.K2
        )


def _moduli(fl) -> list:
    """``|lambda|`` per multiplier; an unresolved one as its bound ``{"modulus_at_most": b}``."""
    return [
        float(abs(z)) if ok else {"modulus_at_most": float(b)}
        for z, ok, b in zip(fl.multipliers, fl.resolved, fl.modulus_bounds)
    ]


def solve(params: Params, ctx: RunContext) -> ProblemResult:
    prm = params.sleigh()
    single = forward_swimming_cycle(
        prm,
        ShootingOptions(n_segments=1, tol=params.newton_tol),
        n_grid=params.n_grid,
        reltol=params.reltol,
    )
    multi = forward_swimming_cycle(
        prm,
        ShootingOptions(n_segments=params.n_segments, tol=params.newton_tol),
        n_grid=params.n_grid,
        reltol=params.reltol,
    )
    failed = [
        name
        for name, c in (("single shooting", single), ("multiple shooting", multi))
        if not c.success
    ]
    if failed:
        c = single if not single.success else multi
        return ProblemResult(
            values={"newton_residual": c.shooting.residual_norm, "status": c.shooting.status},
            success=False,
            message=f"{', '.join(failed)} failed: {c.message}",
        )
    sim = cycle_by_long_simulation(prm, tol=params.long_sim_tol, reltol=params.reltol)
    s, st, fl = single.shooting, single.stats, single.shooting.floquet
    values = {
        "period": s.period,
        "period_multiple_shooting": multi.shooting.period,
        "period_long_simulation": sim.period if sim.success else float("nan"),
        "floquet_multipliers": multiplier_entries(fl),
        "floquet_multiplier_moduli": _moduli(fl),
        "floquet_multipliers_complex": multiplier_entries(fl, pairs=True),
        "floquet_resolved": [bool(r) for r in fl.resolved],
        "floquet_error_bounds": [float(e) for e in fl.error_bounds],
        "floquet_monodromy_error": fl.monodromy_error,
        "floquet_log_product": fl.log_product,
        "trivial_multiplier_error": fl.trivial_error,
        "monodromy": s.monodromy.tolist(),
        "x0": s.x0.tolist(),
        "stable": fl.stable,
        "newton_residual": s.residual_norm,
        "newton_iterations": s.iterations,
        "newton_residual_multiple_shooting": multi.shooting.residual_norm,
        "newton_iterations_multiple_shooting": multi.shooting.iterations,
        "periodicity_error": s.periodicity_error,
        "periodicity_error_multiple_shooting": multi.shooting.periodicity_error,
        "long_simulation_periods": sim.periods_simulated,
        "long_simulation_periodicity_error": sim.periodicity_error,
        "mean_speed": st.mean_speed,
        "mean_speed_theory": prm.mean_speed_theory(),
        "omega_sq_weighted_mean_speed": st.weighted_mean_speed,
        "mean_omega_sq": st.mean_omega_sq,
        "mean_omega_sq_theory": prm.mean_omega_sq_theory(),
        "max_heading_deviation": st.max_heading_deviation,
        "max_heading_deviation_theory": prm.max_heading_deviation_theory(),
        "max_heading_deviation_theory_sqrt": prm.max_heading_deviation_theory("sqrt"),
        "natural_period_theory": prm.natural_period(),
        "a": prm.a,
        "b": prm.b,
    }
    comparisons = [
        Comparison(
            "period T",
            {
                "single shooting": s.period,
                f"multiple shooting (N={params.n_segments})": multi.shooting.period,
                "long simulation": values["period_long_simulation"],
            },
            reference="single shooting",
            rtol=1e-7,
            unit="s",
            note="same orbit three ways; the long simulation stops at a 1e-8 return change",
        ),
        Comparison(
            "trivial Floquet multiplier",
            {
                "single shooting": abs(fl.trivial),
                "multiple shooting": abs(multi.shooting.floquet.trivial),
                "exact": 1.0,
            },
            reference="exact",
            atol=1e-8,
            note="autonomous orbit: M f = f",
        ),
        Comparison(
            "det M (Liouville)",
            {
                "monodromy": float(np.linalg.det(s.monodromy)),
                "exp(oint tr f_x dt), integrated alongside": math.exp(fl.log_product),
                "exp(T (K1 - d - m l mean(v) / b))": math.exp(
                    s.period * (prm.K1 - prm.d - prm.m * prm.l / prm.b * st.mean_speed)
                ),
            },
            reference="exp(T (K1 - d - m l mean(v) / b))",
            rtol=1e-6,
            note="product of the multipliers = exp of the divergence integral",
        ),
        Comparison(
            "stable forward-swimming cycle",
            {"max nontrivial |multiplier| < 1": fl.stable},
            published="stable_limit_cycle",
        ),
        Comparison(
            "mean speed v_bar",
            {"orbit average": st.mean_speed, "Eq. 4.20": prm.mean_speed_theory()},
            reference="Eq. 4.20",
            rtol=0.02,
            unit="m/s",
            note="Eq. 4.20 assumes v constant over a stroke; 2 % at d << sqrt(K2)",
        ),
        Comparison(
            "omega^2-weighted mean speed (exact identity)",
            {"orbit average": st.weighted_mean_speed, "b K1/(m l)": prm.mean_speed_theory()},
            reference="b K1/(m l)",
            rtol=1e-7,
            unit="m/s",
            note="mean(v w^2)/mean(w^2) = b K1/(m l) on any periodic orbit",
        ),
        Comparison(
            "mean omega^2",
            {"orbit average": st.mean_omega_sq, "Eq. 4.21": prm.mean_omega_sq_theory()},
            reference="Eq. 4.21",
            rtol=0.02,
            unit="1/s^2",
        ),
        Comparison(
            "mean omega^2 = (d/l) mean v (exact identity)",
            {"orbit average": st.mean_omega_sq, "(d/l) mean v": prm.d / prm.l * st.mean_speed},
            reference="(d/l) mean v",
            rtol=1e-8,
            unit="1/s^2",
            note="average of Eq. 4.4 over a period",
        ),
        Comparison(
            "max heading deviation",
            {
                "orbit": st.max_heading_deviation,
                "Eq. 4.31 (arccos)": prm.max_heading_deviation_theory(),
            },
            reference="Eq. 4.31 (arccos)",
            rtol=0.03,
            unit="rad",
            note="small-angle pendulum estimate",
        ),
    ]
    flow = sleigh_flow(params.reltol)
    transient = flow.trajectory(
        prm.theory_guess() * np.array([0.3, 0.2, 1.0]), prm.closed_loop_vector(), 6 * s.period, 1200
    )
    paths = _fig_4_3_paths(prm, params)
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data={"orbit": single.orbit, "transient": transient, **paths},
        message=f"{s.message}; {multi.shooting.message}; {sim.message}",
    )


def _fig_4_3_paths(prm: SleighParams, params: Params) -> dict:
    """Fig. 4.3: paths of the wheel model (§4.1.1) under Eq. 4.8 for the given gains
    and for K1 = 1.5 K1_max (the pendulum boundary at this K2): spinning."""
    flow = FlowMap(full_closed_loop_function(), IntegratorOptions(reltol=1e-9, abstol=1e-11))
    k1_spin = 1.5 * k1_max(prm.a, prm.K2).K1_max
    spin = dataclasses.replace(prm, K1=k1_spin)
    T = params.fig_4_3_periods * prm.natural_period()
    x0 = np.array([0.0, 0.0, 0.2, prm.mean_speed_theory(), 0.0, 0.0])
    return {
        "path_forward": flow.trajectory(x0, prm.full_closed_loop_vector(), T, 4000),
        "path_spinning": flow.trajectory(x0, spin.full_closed_loop_vector(), T, 4000),
        "K1_spinning": k1_spin,
    }


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import sleigh_plots

    v, d = result.values, result.data
    return {
        "fig4_2_limit_cycle": sleigh_plots.limit_cycle_plane(
            d["orbit"], v["mean_speed"], v["mean_speed_theory"], d["transient"]
        ),
        "fig4_3_paths": sleigh_plots.sleigh_paths(
            d["path_forward"], d["path_spinning"], d["K1_spinning"]
        ),
    }


PROBLEM = Problem(
    name="sleigh-limit-cycle",
    summary="Chaplygin-fish forward-swimming limit cycle: shooting, Floquet, averaging checks",
    section="§4.1.1–4.1.4, Figs. 4.2–4.3",
    Params=Params,
    solve=solve,
    figures=figures,
    numerical_fields=tuple(
        f.name
        for f in dataclasses.fields(Params)
        if f.name
        in ("n_segments", "newton_tol", "reltol", "long_sim_tol", "n_grid", "fig_4_3_periods")
    ),
)
