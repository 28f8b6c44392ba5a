"""sleigh-pursuit: pursuit with the Chaplygin fish (§4.2–4.3, Figs. 4.6, 4.7, 4.13):
the four tactics, the capture guarantee Eq. 4.32 validated by simulation, and
the DC-motor implementation with IMU heading drift."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from workbench.models.dc_motor import DCMotorParams
from workbench.models.sleigh import SleighParams
from workbench.params import (
    ParameterError,
    check_finite,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
    check_size,
)
from workbench.periodic.sleigh_orbit import forward_swimming_cycle
from workbench.problem import Comparison, Problem, ProblemResult, RunContext
from workbench.pursuit.capture import capture_guaranteed, simulate_case, validation_cases
from workbench.pursuit.motor_pursuit import (
    MotorPursuitOptions,
    simulate_motor_pursuit,
    simulate_motor_step,
)
from workbench.pursuit.simulate import PursuitOptions, simulate_pursuit
from workbench.pursuit.tactics import (
    DeviatedPurePursuit,
    Intercept,
    ParallelNavigation,
    Prey,
    PurePursuit,
)

#: Size limits: values per sweep list, engagements of the validation sweep (60 published),
#: simulated horizon of one engagement, and controller steps of one motor pursuit.
MAX_SWEEP_VALUES = 1000
MAX_SWEEP_ENGAGEMENTS = 100_000
MAX_HORIZON = 1.0e5
MAX_MOTOR_STEPS = 10**7


@dataclass(frozen=True)
class Params:
    """Pursuer (Table 4.1, chosen l, d), engagements, validation sweep and motor (§4.3.1)."""

    m: float = 1.4  #: robot mass [kg] (Table 4.1)
    J: float = 0.005  #: body inertia [kg m^2] (Table 4.1)
    J_d: float = 0.0003  #: wheel inertia [kg m^2] (Table 4.1)
    l: float = 0.05  #: tail-to-centre-of-mass distance [m] (chosen)
    d: float = 0.5  #: drag per unit mass [1/s] (chosen)
    K1: float = 1.0  #: rate gain [1/s]
    K2: float = 10.0  #: heading gain [1/s^2]
    delta_star_dpp: float = -0.3  #: deviated-pure-pursuit angle [rad] (Fig. 4.7b)
    r0: float = 2.0  #: initial range [m]
    theta0: float = 0.3  #: initial line-of-sight angle [rad]
    v2: float = 0.05  #: prey speed in the Fig. 4.6/4.7 engagements [m/s]
    prey_heading: float = 1.5  #: prey initial heading [rad]
    omega2: float = 0.05  #: turning rate of the slowly manoeuvring prey [rad/s]
    r_capture: float = 0.15  #: capture radius [m]
    t_max: float = 400.0  #: horizon of the Fig. 4.6/4.7 engagements [s]
    sweep_speed_ratios: tuple[float, ...] = (0.2, 0.5, 0.8, 0.95, 1.1)  #: v2_max / v_bar
    sweep_turn_rates: tuple[float, ...] = (0.0, 0.2, 0.6, 1.5)  #: omega2_max [rad/s]
    sweep_geometries: int = 3  #: random geometries per sweep cell
    sweep_horizon_factor: float = 3.0  #: horizon = factor r0 / guaranteed closing speed
    sweep_t_cap: float = 1500.0  #: longest simulated engagement [s]
    slow_ratio: float = 0.25  #: slow prey: omega2_max <= slow_ratio sqrt(K2)
    seed: int = 0
    K_tau: float = 0.01  #: motor torque constant [N m/A] (§4.3.1)
    K_e: float = 0.01  #: back-EMF constant [V s] (§4.3.1)
    K_g: float = 20.4  #: gear ratio (§4.3.1)
    R: float = 4.0  #: winding resistance [ohm] (12 V / 3 A stall, §4.3.1)
    V_max: float = 11.1  #: supply voltage [V] (LiPo, §4.3.2)
    control_rate: float = 100.0  #: controller rate [Hz] (>> 1 / (J_d / C2) = 35 Hz)
    drift_deg_per_min: tuple[float, ...] = (0.0, 2.0, 10.0)  #: IMU drift cases (§4.3.4)
    K1_motor: float = 0.35  #: rate gain of the motor runs [1/s] (keeps the wheel below back-EMF)
    K2_motor: float = 10.0  #: heading gain of the motor runs [1/s^2]
    v2_motor_ratio: float = 0.3  #: virtual prey speed / mean speed (Eq. 4.20) in Fig. 4.13
    r0_motor: float = 3.0  #: initial range to the virtual prey [m]
    t_max_motor: float = 400.0  #: horizon of the motor pursuits [s]
    step_deg: float = 20.0  #: heading step of Fig. 4.12 [deg]
    deviation_window_start: float = 5.0  #: start of the Fig. 4.6 deviation window [s]
    #: feed-forward mu of Eq. 4.8 in the simulated pursuits: "theta_ddot" (mu = theta'',
    #: the dissertation's choice, §4.2.1) or "none" (mu = 0)
    mu_feedforward: Literal["theta_ddot", "none"] = "theta_ddot"

    def __post_init__(self):
        self.sleigh()
        self.motor()
        # The sub-objects name their own fields (delta_star, heading, ...): check the keys
        # the user wrote first.
        for name in ("delta_star_dpp", "theta0", "prey_heading"):
            check_finite(name, getattr(self, name), what="an angle in rad")
        DeviatedPurePursuit(self.delta_star_dpp)
        Prey(self.v2, self.omega2, "weave", self.prey_heading)
        for name in (
            "r0",
            "r_capture",
            "t_max",
            "sweep_horizon_factor",
            "sweep_t_cap",
            "slow_ratio",
            "control_rate",
            "deviation_window_start",
            "K1_motor",
            "K2_motor",
            "v2_motor_ratio",
            "r0_motor",
            "t_max_motor",
        ):
            check_positive(name, getattr(self, name), what="a pursuit setting")
        if self.r0 <= self.r_capture:
            raise ParameterError(
                "r0", f"r0 must be > r_capture = {self.r_capture} (got {self.r0!r})", self.r0
            )
        for name in ("sweep_speed_ratios", "sweep_turn_rates", "drift_deg_per_min"):
            values = getattr(self, name)
            if not 1 <= len(values) <= MAX_SWEEP_VALUES:
                raise ParameterError(
                    name,
                    f"{name} must list 1 to {MAX_SWEEP_VALUES} values "
                    f"(got {len(values)}); an empty sweep validates nothing",
                    values,
                )
        for i, v in enumerate(self.sweep_speed_ratios):
            check_positive(f"sweep_speed_ratios[{i}]", v, what="a prey-to-pursuer speed ratio")
        for i, w in enumerate(self.sweep_turn_rates):
            check_nonnegative(
                f"sweep_turn_rates[{i}]", w, what="a prey turning-rate bound omega2_max in rad/s"
            )
        for i, w in enumerate(self.drift_deg_per_min):
            check_finite(f"drift_deg_per_min[{i}]", w, what="an IMU drift rate in deg/min")
        check_int(
            "sweep_geometries",
            self.sweep_geometries,
            minimum=1,
            maximum=MAX_SWEEP_ENGAGEMENTS,
            what="random geometries per cell",
        )
        cells = len(self.sweep_speed_ratios) * len(self.sweep_turn_rates) * self.sweep_geometries
        check_size(
            "sweep_geometries",
            cells,
            MAX_SWEEP_ENGAGEMENTS,
            limit_name="MAX_SWEEP_ENGAGEMENTS",
            unit="engagements",
            what="the Eq. 4.32 validation sweep (speed ratios x turn rates x "
            "geometries); sweep fewer cells",
        )
        for name in ("t_max", "sweep_t_cap", "t_max_motor"):
            check_size(
                name,
                getattr(self, name),
                MAX_HORIZON,
                limit_name="MAX_HORIZON",
                unit="s",
                what="a simulated engagement's horizon",
            )
        check_size(
            "control_rate",
            self.control_rate * self.t_max_motor,
            MAX_MOTOR_STEPS,
            limit_name="MAX_MOTOR_STEPS",
            unit="controller steps",
            what="a motor pursuit at control_rate over t_max_motor",
        )
        check_range("step_deg", self.step_deg, -360.0, 360.0, what="the Fig. 4.12 heading step")
        check_int("seed", self.seed, minimum=0, what="the random seed")
        PursuitOptions(mu_feedforward=self.mu_feedforward)

    def sleigh(self) -> SleighParams:
        return SleighParams(
            m=self.m, J=self.J, J_d=self.J_d, l=self.l, d=self.d, K1=self.K1, K2=self.K2
        )

    def motor(self) -> DCMotorParams:
        return DCMotorParams(
            K_tau=self.K_tau, K_e=self.K_e, K_g=self.K_g, R=self.R, V_max=self.V_max
        )


def _tactics(params: Params):
    return {
        "pure_pursuit": PurePursuit(),
        "deviated_pure_pursuit": DeviatedPurePursuit(params.delta_star_dpp),
        "intercept": Intercept(),
        "parallel_navigation": ParallelNavigation(),
    }


def _horizon(prm: SleighParams, assess, v2: float, params: Params) -> float:
    v_bar = prm.mean_speed_theory()
    if assess.guaranteed:
        closing = v_bar * math.cos(assess.alpha - assess.margin) - v2
    else:
        closing = max(v_bar - v2, 0.2 * v_bar)
    t = params.sweep_horizon_factor * params.r0 / closing
    return min(params.sweep_t_cap, 50.0 * math.ceil(t / 50.0))


def solve(params: Params, ctx: RunContext) -> ProblemResult:
    prm = params.sleigh()
    # the tactics and Eq. 4.32 need the forward-swimming cycle: ParameterError
    # (with the boundary K1_max) if the gains make the fish spin
    cycle = forward_swimming_cycle(prm)
    if not cycle.success:
        return ProblemResult(
            values={"status": cycle.shooting.status},
            success=False,
            message=f"forward-swimming cycle not found: {cycle.message}",
        )
    v_bar = prm.mean_speed_theory()
    tactics = _tactics(params)
    opts = PursuitOptions(
        r_capture=params.r_capture, t_max=params.t_max, mu_feedforward=params.mu_feedforward
    )
    # Fig. 4.7: (a) PP and (b) DPP against a non-manoeuvring prey, (c) intercept and
    # (d) parallel navigation against a slowly manoeuvring (weaving) prey.
    straight = Prey(params.v2, 0.0, "straight", params.prey_heading)
    weave = Prey(params.v2, params.omega2, "weave", params.prey_heading)
    engagements = {
        "pure_pursuit": straight,
        "deviated_pure_pursuit": straight,
        "intercept": weave,
        "parallel_navigation": weave,
    }
    runs, values_runs = {}, {}
    for kind, prey in engagements.items():
        res = simulate_pursuit(prm, tactics[kind], prey, params.r0, params.theta0, opts)
        assess = capture_guaranteed(
            prm, prey.v2, prey.omega2, tactics[kind], slow_ratio=params.slow_ratio
        )
        runs[kind] = res
        values_runs[kind] = {
            **res.to_dict(),
            "guaranteed": assess.guaranteed,
            "margin": assess.margin,
        }
    # every tactic against both prey of §4.2.2: non-manoeuvring and slowly manoeuvring
    by_prey = {}
    for kind in engagements:
        by_prey[kind] = {}
        for label, prey in (("non_manoeuvring", straight), ("slowly_manoeuvring", weave)):
            res = (
                runs[kind]
                if engagements[kind] is prey
                else simulate_pursuit(prm, tactics[kind], prey, params.r0, params.theta0, opts)
            )
            g = capture_guaranteed(
                prm, prey.v2, prey.omega2, tactics[kind], slow_ratio=params.slow_ratio
            ).guaranteed
            by_prey[kind][label] = {
                "captured": res.captured,
                "capture_time": res.capture_time,
                "status": res.status,
                "guaranteed": g,
            }
    # Fig. 4.6: the deviation from delta* stays near the bound max eps (Eq. 4.31)
    pn = runs["parallel_navigation"]
    t_end = pn.capture_time if pn.captured else pn.t[-1]
    window = (pn.t > params.deviation_window_start) & (pn.t < 0.5 * t_end)
    pn_dev = (
        float(np.max(np.abs(pn.delta1[window] - pn.delta_star[window])))
        if np.any(window)
        else float("nan")
    )
    # validation sweep of Eq. 4.32
    rng = np.random.default_rng(params.seed)
    ratios = params.sweep_speed_ratios
    turns = params.sweep_turn_rates
    behaviours = ("straight", "weave", "evade", "circle")
    sweep_tactics = ("pure_pursuit", "parallel_navigation") if ctx.quick else tuple(tactics)
    if ctx.quick:
        ratios, turns, behaviours = ratios[1::2], turns[::2], ("straight", "evade")
    cases, verdicts, verdicts_cycle = [], [], []
    for kind in sweep_tactics:
        for ratio in ratios:
            for w2 in turns:
                v2 = ratio * v_bar
                assess = capture_guaranteed(
                    prm, v2, w2, tactics[kind], slow_ratio=params.slow_ratio
                )
                assess_cycle = capture_guaranteed(
                    prm, v2, w2, tactics[kind], slow_ratio=params.slow_ratio, cycle=cycle
                )
                o = PursuitOptions(
                    r_capture=params.r_capture,
                    t_max=_horizon(prm, assess, v2, params),
                    dt=0.1,
                    mu_feedforward=params.mu_feedforward,
                )
                new = validation_cases(
                    prm,
                    tactics[kind],
                    [v2],
                    [w2],
                    behaviours,
                    1 if ctx.quick else params.sweep_geometries,
                    rng,
                    params.r0,
                    o,
                )
                cases += new
                verdicts += [(kind, assess.guaranteed)] * len(new)
                verdicts_cycle += [assess_cycle.guaranteed] * len(new)
    outcomes = ctx.sweep(simulate_case, cases, desc="Eq. 4.32 validation")
    n_guar = sum(g for _, g in verdicts)
    false_g = sum(1 for (_, g), o in zip(verdicts, outcomes) if g and not o["captured"])
    n_not = len(verdicts) - n_guar
    captured_anyway = sum(1 for (_, g), o in zip(verdicts, outcomes) if not g and o["captured"])
    failures = sum(1 for o in outcomes if o["status"] == "integrator")
    n_guar_cycle = sum(verdicts_cycle)
    false_cycle = sum(1 for g, o in zip(verdicts_cycle, outcomes) if g and not o["captured"])
    # how conservative: per (tactic, speed ratio, turning rate) cell
    cells: dict[tuple, dict] = {}
    for (kind, g), o in zip(verdicts, outcomes):
        key = (kind, round(o["v2"] / v_bar, 6), o["omega2"])
        c = cells.setdefault(
            key,
            {
                "tactic": kind,
                "v2_ratio": key[1],
                "omega2": o["omega2"],
                "guaranteed": g,
                "cases": 0,
                "captured": 0,
            },
        )
        c["cases"] += 1
        c["captured"] += int(o["captured"])
    validation_table = [
        {**c, "captured_fraction": c["captured"] / c["cases"]} for c in cells.values()
    ]
    fg_rate = false_g / n_guar if n_guar else 0.0
    conservative = captured_anyway / n_not if n_not else 0.0
    # DC motor (§4.3.1) and Fig. 4.13
    motor = params.motor()
    motor_prm = SleighParams(
        m=params.m,
        J=params.J,
        J_d=params.J_d,
        l=params.l,
        d=params.d,
        K1=params.K1_motor,
        K2=params.K2_motor,
    )
    drifts = params.drift_deg_per_min
    if ctx.quick:
        drifts = (drifts[0], drifts[-1])
    motor_runs = {}
    for drift in drifts:
        mo = MotorPursuitOptions(
            control_rate=params.control_rate,
            r_capture=params.r_capture,
            r0=params.r0_motor,
            t_max=params.t_max_motor,
            v2=params.v2_motor_ratio * motor_prm.mean_speed_theory(),
            drift_deg_per_min=drift,
        )
        motor_runs[drift] = simulate_motor_pursuit(motor_prm, motor, mo)
    # the main gains through the same motor: the wheel outruns the back-EMF limit
    strong = simulate_motor_pursuit(
        prm,
        motor,
        MotorPursuitOptions(
            control_rate=params.control_rate,
            r_capture=params.r_capture,
            r0=params.r0_motor,
            t_max=min(params.t_max_motor, 150.0),
            v2=params.v2_motor_ratio * v_bar,
        ),
    )
    steps = {
        drift: simulate_motor_step(
            motor_prm,
            motor,
            step_deg=params.step_deg,
            control_rate=params.control_rate,
            drift_deg_per_min=drift,
        )
        for drift in (drifts if not ctx.quick else drifts[:1])
    }
    values = {
        "mean_speed_theory": v_bar,
        "mean_speed_cycle": cycle.stats.mean_speed,
        "max_heading_deviation_cycle": cycle.stats.max_heading_deviation,
        "max_heading_deviation_theory": prm.max_heading_deviation_theory(),
        "engagements": values_runs,
        "deviation_max_parallel_navigation": pn_dev,
        "capture_times": {k: r.capture_time for k, r in runs.items()},
        "capture_times_by_prey": by_prey,
        "validation_cases": len(cases),
        "validation_guaranteed": n_guar,
        "false_guarantees": false_g,
        "false_guarantee_rate": fg_rate,
        "integrator_failures": failures,
        "validation_guaranteed_cycle": n_guar_cycle,
        "false_guarantees_cycle": false_cycle,
        "validation_table": validation_table,
        "validation_by_tactic": {
            kind: {
                "cases": sum(1 for k, _ in verdicts if k == kind),
                "guaranteed": sum(1 for k, g in verdicts if k == kind and g),
                "captured": sum(
                    1 for (k, _), o in zip(verdicts, outcomes) if k == kind and o["captured"]
                ),
            }
            for kind in sweep_tactics
        },
        "captured_without_guarantee": captured_anyway,
        "conservativeness": conservative,
        "C1": motor.C1,
        "C2": motor.C2,
        "motor_capture_time": {f"{k:g}": r.capture_time for k, r in motor_runs.items()},
        "motor_captured": {f"{k:g}": r.captured for k, r in motor_runs.items()},
        "motor_saturation_fraction": {
            f"{k:g}": r.saturation_fraction for k, r in motor_runs.items()
        },
        "motor_max_abs_pwm": {f"{k:g}": r.max_abs_pwm for k, r in motor_runs.items()},
        "motor_main_gains": {**strong.to_dict(), "K1": params.K1, "K2": params.K2},
        "step_response": {f"{k:g}": r.to_dict() for k, r in steps.items()},
    }
    drift_max = max(drifts)
    comparisons = [
        Comparison(
            "false-guarantee rate of Eq. 4.32",
            {"simulation sweep": fg_rate, "required": 0.0},
            reference="required",
            atol=0.0,
            note=f"{n_guar} guaranteed of {len(cases)} engagements",
        ),
        Comparison(
            "false-guarantee rate, Eq. 4.32 with the shooting orbit's v_bar, max eps",
            {
                "simulation sweep": false_cycle / n_guar_cycle if n_guar_cycle else 0.0,
                "required": 0.0,
            },
            reference="required",
            atol=0.0,
            note=f"{n_guar_cycle} guaranteed of {len(cases)} engagements",
        ),
        Comparison(
            "max |delta1 - delta*| under parallel navigation (Fig. 4.6)",
            {"simulation": pn_dev, "Eq. 4.31": prm.max_heading_deviation_theory()},
            reference="Eq. 4.31",
            rtol=0.25,
            unit="rad",
            note="first half of the engagement after the start transient; the line of "
            "sight turns, so the quasi-static bound is exceeded slightly",
        ),
        Comparison("C1 (Eq. 4.41)", {"K_tau K_g / R": motor.C1}, published="C1", unit="N m/V"),
        Comparison(
            "C2 (Eq. 4.41)", {"K_tau K_e K_g^2 / R": motor.C2}, published="C2", unit="N m s"
        ),
        Comparison(
            "virtual prey captured with the motor (Fig. 4.13)",
            {f"drift {k:g} deg/min": r.captured for k, r in motor_runs.items()},
            published="virtual_prey_captured",
        ),
        Comparison(
            "guaranteed engagements of Fig. 4.7 are captured",
            {k: (not v["guaranteed"]) or v["captured"] for k, v in values_runs.items()},
            published="virtual_prey_captured",
        ),
        Comparison(
            "guaranteed engagements are captured, both prey of §4.2.2",
            {
                f"{k}, {lab}": (not c["guaranteed"]) or c["captured"]
                for k, row in by_prey.items()
                for lab, c in row.items()
            },
            published="virtual_prey_captured",
        ),
        Comparison(
            "motor capture time, drift vs none",
            {
                f"drift {drift_max:g} deg/min": motor_runs[drift_max].capture_time,
                "no drift": motor_runs[drifts[0]].capture_time,
            },
            reference="no drift",
            rtol=0.25,
            unit="s",
            note="drift rotates the heading the pursuer aims at; a slower capture, not a miss",
        ),
        Comparison(
            "stroke-averaged heading after the Fig. 4.12 step (no drift)",
            {"motor-in-the-loop": math.degrees(steps[drifts[0]].final_error), "command": 0.0},
            reference="command",
            atol=2.0,
            unit="deg",
            note="offset of the stroke mean from the 20 deg command at the end",
        ),
    ]
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data={
            "runs": runs,
            "motor_runs": motor_runs,
            "steps": steps,
            "max_eps": prm.max_heading_deviation_theory(),
        },
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import sleigh_plots

    runs = result.data["runs"]
    labels = {
        "pure_pursuit": "(a) pure pursuit",
        "deviated_pure_pursuit": "(b) deviated PP",
        "intercept": "(c) intercept",
        "parallel_navigation": "(d) parallel navigation",
    }
    pn = runs["parallel_navigation"]
    return {
        "fig4_7_tactics": sleigh_plots.pursuit_trajectories(
            [{"states": r.states, "label": labels[k]} for k, r in runs.items()]
        ),
        "fig4_6_deviation": sleigh_plots.deviation_bounds(
            pn.t, pn.delta1, pn.delta_star, result.data["max_eps"]
        ),
        "fig4_12_step": sleigh_plots.step_response(
            [
                {
                    "t": r.t,
                    "heading": r.heading,
                    "heading_estimate": r.heading_estimate,
                    "mean_heading": r.mean_heading,
                    "label": f"drift {k:g} deg/min",
                }
                for k, r in result.data["steps"].items()
            ]
        ),
        "fig4_13_motor": sleigh_plots.motor_pursuit(
            [
                {
                    "states": r.states,
                    "prey": r.prey,
                    "label": f"drift {k:g} deg/min",
                    "t": r.t,
                    "desired_heading": r.desired_heading,
                    "heading_estimate": r.heading_estimate,
                }
                for k, r in result.data["motor_runs"].items()
            ]
        ),
    }


PROBLEM = Problem(
    name="sleigh-pursuit",
    summary="Chaplygin-fish pursuit: tactics, capture guarantee Eq. 4.32 by simulation, DC motor",
    section="§4.2–4.3, Figs. 4.6, 4.7, 4.12, 4.13",
    Params=Params,
    solve=solve,
    figures=figures,
    numerical_fields=(
        "sweep_geometries",
        "sweep_horizon_factor",
        "sweep_t_cap",
        "seed",
        "t_max",
        "control_rate",
        "deviation_window_start",
    ),
)
