"""E-optimal pressure-port placement on the foil (issue 6, after Free 2019 §5.4, Fig. 5.2).

Choose ``k`` of ``N`` candidate surface ports, each measuring its pressure
against a reference port at the leading edge, to maximise λ_min of the
summed information matrix of (φ, y_v, γ) along a reference path (the closed
loop of §5.3 at 20 Hz): cvxpy SDP relaxation (an upper bound), top-k
rounding, swap search and brute force over all C(N, k) subsets, compared
with the dissertation's four-sensor layout (ports at 7 % and 20 % of the
chord on each side, Fig. 5.2 as documented by the flow model).

Information matrices: per-port exact gramians of ``(p_LE − p_i)/√R_p`` for
states / (1 rad, 0.1 m, 0.05 m²/s), sampled at ``sample_rate``.  Their
eigenvalues span ~9 decades (6e6 to 6e15 along Eq. 5.29), so the SDP is
solved in congruence-preconditioned form with a numpy-recomputed dual bound
and an SCS fallback (``workbench.optimize.sensor_placement``).

No validation catalogue: the dissertation publishes no port coordinates (Fig.
5.2 shows four sensors "distributed on the forefront of the body"; the 7 % /
20 % chord layout is the flow model's documented reading of it) and no
information measure of any layout, so there is no published number to compare
with.  The dissertation's layout is the reference instead: its λ_min as a
subset of the candidates (``lambda_min_dissertation_layout``) and with its own
consecutive differences.  The text's remark (§5.2, citing [126]) that the most
effective placement is near the leading edge is *not* reproduced by this
criterion: along both Eq. 5.29 and Eq. 5.30 (1 and 2 periods) the E-optimal
four ports are the aftmost candidates, 45 % and 55 % of the chord on each side
(``chosen_mean_chord_fraction``), because a longer baseline to the leading-edge
reference port sees larger pressure differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from problems._lateral_line import LateralLineParams
from workbench.params import ParameterError, check_int, check_range
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Chord fractions of the dissertation's layout (workbench.flow.sensors.DEFAULT_LAYOUT).
DISSERTATION_FRACTIONS = (0.07, 0.20)
#: Size limits: candidate fractions per side (the SDP has 2x as many weights) and
#: subsets enumerated by the exact check (~10^5 per second).
MAX_CANDIDATES_PER_SIDE = 256
MAX_BRUTE_FORCE = 10**8


@dataclass(frozen=True)
class SensorPlacementParams(LateralLineParams):
    """Candidate ports, the path along which they are scored, and k (shared fields:
    :class:`LateralLineParams`; ``sample_rate`` is also the controller's rate)."""

    path: Literal["eq_5_29", "eq_5_30"] = "eq_5_29"  #: reference path scored along
    k: int = 4  #: ports chosen (four in Fig. 5.2)
    #: chord fractions of the candidate ports, on each side (2 x 8 = 16 candidates);
    #: includes the dissertation's 0.07 and 0.20
    candidate_fractions: tuple[float, ...] = (0.03, 0.07, 0.12, 0.20, 0.28, 0.36, 0.45, 0.55)
    brute_force_limit: int = 200_000  #: largest C(N, k) enumerated
    sdp_solver: str = "CLARABEL"  #: cvxpy solver of the relaxation (interior point)
    sdp_fallback_solver: str = "SCS"  #: cvxpy solver tried when sdp_solver fails
    #: largest relative duality gap (numpy dual bound vs lambda_min at the weights) accepted
    sdp_gap_rtol: float = 1e-6

    def __post_init__(self):
        super().__post_init__()
        fr = self.candidate_fractions
        if len(fr) > MAX_CANDIDATES_PER_SIDE:
            raise ParameterError(
                "candidate_fractions",
                f"candidate_fractions must list at most "
                f"{MAX_CANDIDATES_PER_SIDE} chord fractions (got {len(fr)}); "
                "each adds two ports to the SDP relaxation",
                fr,
            )
        if len(fr) < 1 or any(not (0.0 < f < 1.0) for f in fr) or len(set(fr)) != len(fr):
            raise ParameterError(
                "candidate_fractions",
                f"candidate_fractions must be distinct chord fractions in (0, 1) (got {fr!r})",
                fr,
            )
        N = 2 * len(fr)
        check_int("k", self.k, minimum=1, what="the number of ports to choose")
        if self.k > N:
            raise ParameterError(
                "k",
                f"k must be an integer in [1, {N}] (got {self.k}); k is the "
                f"number of ports chosen from N = {N} candidates",
                self.k,
            )
        check_int(
            "brute_force_limit",
            self.brute_force_limit,
            minimum=1,
            maximum=MAX_BRUTE_FORCE,
            what="a subset count",
        )
        import cvxpy as cp

        for name in ("sdp_solver", "sdp_fallback_solver"):
            value = getattr(self, name)
            if value not in cp.installed_solvers():
                raise ParameterError(
                    name,
                    f"{name} must be one of the installed cvxpy solvers "
                    f"{cp.installed_solvers()} (got {value!r})",
                    value,
                )
        check_range(
            "sdp_gap_rtol",
            self.sdp_gap_rtol,
            0.0,
            1.0,
            lo_inclusive=False,
            hi_inclusive=False,
            what="the largest accepted relative duality gap",
        )
        if self.path not in ("eq_5_29", "eq_5_30"):
            raise ParameterError(
                "path", f"path must be one of ['eq_5_29', 'eq_5_30'] (got {self.path!r})"
            )


def solve(params: SensorPlacementParams, ctx: RunContext) -> ProblemResult:
    import dataclasses

    from workbench.models.foil import karman_gait_reference, optimal_observability_reference
    from workbench.observability.foil_setup import (
        closest_trailing_edge_approach,
        leading_edge,
        port_information,
        port_positions,
    )
    from workbench.optimize.sensor_placement import lambda_min_of_subsets, place_sensors

    base, dyn = params.setup(), params.dynamics()
    fr = tuple(params.candidate_fractions)
    sides = ["upper"] * len(fr) + ["lower"] * len(fr)
    fractions = list(fr) * 2
    ports = port_positions(base, fractions, sides)
    ref_port = leading_edge(base)
    setup = dataclasses.replace(base, sensors=tuple([ref_port] + [complex(z) for z in ports]))
    h = base.model().h
    ref = (
        optimal_observability_reference(h) if params.path == "eq_5_29" else karman_gait_reference(h)
    )
    info = port_information(
        setup,
        dyn,
        ref,
        n_periods=params.n_periods,
        sample_rate=params.sample_rate,
        control_rate=params.sample_rate,
    )
    M = info["M"]
    res = place_sensors(
        M,
        params.k,
        solver=params.sdp_solver,
        fallback_solvers=(params.sdp_fallback_solver,),
        gap_rtol=params.sdp_gap_rtol,
        brute_force_limit=params.brute_force_limit,
    )
    # the dissertation's layout as a subset of the candidates (if they are candidates)
    diss = [
        i
        for i, (f, s) in enumerate(zip(fractions, sides))
        if any(abs(f - d) < 1e-12 for d in DISSERTATION_FRACTIONS)
    ]
    lam_diss = (
        float(lambda_min_of_subsets(M, [diss])[0]) if len(diss) == 4 and params.k == 4 else math.nan
    )
    # the dissertation's own measurement: 3 consecutive differences of its 4 sensors
    from workbench.observability.foil_setup import long_term_gramian

    lt = long_term_gramian(
        base,
        dyn,
        ref,
        n_periods=params.n_periods,
        sample_rate=params.sample_rate,
        control_rate=params.sample_rate,
    )
    lam_diss_consecutive = float(np.linalg.eigvalsh(lt["W"])[0])
    values = {
        "lambda_min_relaxed": res.lambda_min_relaxed,
        "lambda_min_rounded": res.lambda_min_rounded,
        "lambda_min_swapped": res.lambda_min_swapped,
        "lambda_min_bruteforce": res.lambda_min_bruteforce,
        "chosen_sensors": list(res.chosen),
        "lambda_min_dissertation_layout": lam_diss,
        "lambda_min_dissertation_consecutive_differences": lam_diss_consecutive,
        "gap_to_bound": res.gap_to_bound,
        "gap_to_bruteforce": res.gap_to_bruteforce,
        "sdp_status": res.relaxation.status,
        "sdp_solver_used": res.relaxation.solver,
        "sdp_duality_gap": res.relaxation.duality_gap,
        "sdp_attempts": [
            {"solver": a.solver, "status": a.status, "success": a.success, "message": a.message}
            for a in res.relaxation.attempts
        ],
        "b": params.b,
        "relaxed_weights": res.relaxation.weights.tolist(),
        "n_subsets": res.n_subsets,
        "n_swaps": res.n_swaps,
        "chosen_positions_m": [[float(ports[i].real), float(ports[i].imag)] for i in res.chosen],
        "chosen_chord_fractions": [[fractions[i], sides[i]] for i in res.chosen],
        "chosen_mean_chord_fraction": float(np.mean([fractions[i] for i in res.chosen])),
        # context for the size of lambda: the Kutta singularity (errata E5.4-4)
        "closest_trailing_edge_approach_m": closest_trailing_edge_approach(
            base, info["closed_loop"]
        ),
        "dissertation_layout_indices": diss,
        "candidate_positions_m": [[float(z.real), float(z.imag)] for z in ports],
        "reference_port_m": [ref_port.real, ref_port.imag],
        "lambda_scaling": (
            f"per-port differences to the leading edge / sqrt(R_p), sampled at "
            f"{params.sample_rate:g} Hz over {params.n_periods} period(s) along "
            f"{params.path}; {base.scaling_note()}; lambda in 1/s"
        ),
    }
    tol_bound = 1e-6 * abs(res.lambda_min_relaxed)
    comparisons = [
        Comparison(
            "SDP bound >= brute-force optimum (bound certificate)",
            {
                "bound holds": bool(res.lambda_min_bruteforce <= res.lambda_min_relaxed + tol_bound)
                if np.isfinite(res.lambda_min_bruteforce)
                else True,
                "required": True,
            },
            reference="required",
        ),
        Comparison(
            "swap search reaches the brute-force optimum",
            {
                "swap search": res.lambda_min_swapped,
                "brute force": res.lambda_min_bruteforce
                if np.isfinite(res.lambda_min_bruteforce)
                else res.lambda_min_swapped,
            },
            reference="brute force",
            rtol=1e-9,
        ),
        Comparison(
            "chosen ports at least as informative as the dissertation layout",
            {
                "ours >= dissertation": bool(
                    not np.isfinite(lam_diss) or res.lambda_min_swapped >= lam_diss
                ),
                "required": True,
            },
            reference="required",
        ),
    ]
    data = {
        "surface": base.model().surface(400),
        "ports": ports,
        "chosen": res.chosen,
        "reference": ref_port,
        "weights": res.relaxation.weights,
        "dissertation": base.model().sensors,
    }
    success = bool(res.success and info["success"])
    return ProblemResult(
        values=values, comparisons=comparisons, data=data, success=success, message=res.message
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import observability_plots as op

    d = result.data
    return {
        "sensor_placement": op.sensor_layout(
            d["surface"],
            d["ports"],
            d["chosen"],
            reference=d["reference"],
            dissertation=d["dissertation"],
            weights=d["weights"],
        )
    }


PROBLEM = Problem(
    name="sensor-placement",
    summary="E-optimal choice of k pressure ports on the foil: SDP bound, rounding, swaps, brute force",
    section="§5.4 with the sensor layout of Fig. 5.2 (extension)",
    Params=SensorPlacementParams,
    solve=solve,
    figures=figures,
    numerical_fields=("brute_force_limit", "sdp_solver", "sdp_fallback_solver", "sdp_gap_rtol"),
)
