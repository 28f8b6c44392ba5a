"""foil-flow: the lateral-line flow model of §5.1 with its invariants, and §5.3 control.

Reproduces Fig. 5.3 (flow in the circle and foil planes, streamlines and
gauge pressure), a Fig. 1.2-style street, the invariants' residuals (surface
streamline, Kutta condition, street-vortex circulations, circulation about
the foil, far field, classical Joukowski circulation), the pressure
differences at documented states, and closed-loop tracking of Eqs. 5.29-5.30
on the true state.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from workbench.flow import FoilInStreet, StreetSetup, VortexCoreWarning
from workbench.flow.kutta import solve_kutta_numerically
from workbench.flow.unsteady import unsteady_pressure_differences
from workbench.models.foil import (
    FoilDynamicsParams,
    SinusoidalReference,
    karman_gait_reference,
    max_trackable_damping,
    optimal_observability_reference,
    phase_rate,
    simulate_closed_loop,
)
from workbench.numeric import Complex
from workbench.params import (
    ParameterError,
    check_finite,
    check_int,
    check_positive,
    check_range,
    check_size,
)
from workbench.problem import Comparison, Problem, ProblemResult, RunContext

#: Documented states (phi rad, y_v m, gamma m^2/s, alpha rad) for the pressure differences:
#: street centred on the foil; primary vortex upstream-above; downstream-below with
#: negative incidence; weaker street close to the chord line.
DOCUMENTED_STATES = (
    (0.0, -0.0841, 0.0605, 0.0),
    (math.pi / 2, 0.05, 0.0605, 0.1),
    (-math.pi / 2, -0.15, 0.0605, -0.1),
    (math.pi / 4, -0.02, 0.03, 0.05),
)


@dataclass(frozen=True)
class FoilFlowParams:
    chord: float = StreetSetup.chord  #: foil chord l, m (§5.5.1)
    thickness: float = StreetSetup.thickness  #: maximum thickness t_a, m (§5.5.1)
    U: float = StreetSetup.U  #: freestream speed, m/s (§5.5.1)
    a: float = StreetSetup.spacing  #: street spacing, m (§5.5.1)
    gamma: float = StreetSetup.gamma  #: vortex strength, m^2/s (§5.5.1)
    rho: float = StreetSetup.rho  #: water density, kg/m^3
    m: float = 0.5  #: moving mass, kg (not in the dissertation; our estimate)
    b: float = 15.0  #: damping, kg/s (§5.3.3)
    b_trackable: float = 1.5  #: damping of the trackable demonstration, kg/s (< max_trackable_damping; errata E5.3-1)
    S: float = 0.015  #: lifting area chord x wetted span, m^2 (§5.5.1)
    k_p: float = 5.0  #: tracking gain, 1/s^2 (§5.3.3)
    k_d: float = 5.0  #: tracking gain, 1/s (§5.3.3)
    alpha_max: float = math.radians(15.0)  #: angle-of-attack limit, rad (pre-stall)
    t_final: float = 35.0  #: closed-loop duration, s (700 steps at 20 Hz, §5.5.1)
    control_period: float = 0.05  #: controller sample-and-hold period, s (20 Hz, §5.3.3)
    states: tuple[tuple[float, ...], ...] = DOCUMENTED_STATES  #: (phi, y_v, gamma, alpha) rows
    figure_state: tuple[float, ...] = (0.6, -0.06, 0.0605, 0.1)  #: state of Fig. 5.3
    seed: int = 2019  #: seed of the random invariant states
    n_random_states: int = 24  #: random states for the invariants (quick: 6)
    n_surface: int = 200  #: surface points of the streamline check (issue 4)
    n_contour: int = 256  #: trapezoid nodes of each circulation contour
    contour_radius: float = 0.004  #: radius of the contour about each street vortex, m
    min_clearance: float = 0.03  #: random states keep vortices this far from the foil, m
    far_radius: float = 100.0  #: distance of the far-field check, m
    n_grid: int = 161  #: figure grid points per axis (quick: 61)
    max_memory_bytes: float = 2e9  #: memory budget of the figure grids, bytes (refused above)

    def __post_init__(self):
        for name in (
            "chord",
            "thickness",
            "U",
            "a",
            "rho",
            "m",
            "S",
            "k_p",
            "k_d",
            "alpha_max",
            "t_final",
            "contour_radius",
            "min_clearance",
            "far_radius",
        ):
            check_positive(name, getattr(self, name))
        check_range("b", self.b, 0.0, None)
        check_range("b_trackable", self.b_trackable, 0.0, None)
        check_range("control_period", self.control_period, 0.0, None)
        check_range("gamma", self.gamma, -10.0, 10.0, what="the vortex strength in m^2/s")
        check_int("seed", self.seed, minimum=0)
        check_int("n_random_states", self.n_random_states, minimum=1, maximum=MAX_STATES)
        check_int("n_surface", self.n_surface, minimum=8, maximum=MAX_POINTS)
        check_int("n_contour", self.n_contour, minimum=16, maximum=MAX_POINTS)
        check_int("n_grid", self.n_grid, minimum=11, maximum=MAX_POINTS)
        check_positive("max_memory_bytes", self.max_memory_bytes, what="the memory budget in bytes")
        check_size(
            "n_grid",
            self.n_grid**2 * BYTES_PER_GRID_POINT,
            self.max_memory_bytes,
            limit_name="max_memory_bytes",
            unit="B",
            what=f"the {self.n_grid} x {self.n_grid} figure grids; use fewer points or "
            "raise max_memory_bytes",
        )
        if self.control_period > 0:
            check_size(
                "t_final / control_period",
                self.t_final / self.control_period,
                MAX_STEPS,
                limit_name="MAX_STEPS",
                unit="controller steps",
                what="shorten t_final or lengthen control_period",
            )
        check_size(
            "t_final",
            self.t_final * self.U / self.a,
            MAX_CYCLES,
            limit_name="MAX_CYCLES",
            unit="street periods",
            what="the closed-loop runs' length; shorten t_final",
        )
        if not 1 <= len(self.states) <= MAX_STATES:
            raise ParameterError(
                "states",
                f"states must list 1 to {MAX_STATES} rows (phi, y_v, "
                f"gamma, alpha) (got {len(self.states)})",
                self.states,
            )
        for i, row in enumerate(self.states):
            _check_state(f"states[{i}]", row)
        _check_state("figure_state", self.figure_state)


#: Size limits: random states, points of a contour / surface / grid axis, controller steps
#: of a closed-loop run, and its length in street periods a/U.
MAX_STATES = 10_000
MAX_POINTS = 100_000
MAX_STEPS = 10**7
MAX_CYCLES = 10**5
#: Upper estimate of the float64 words per point of the figure grids (circle- and
#: foil-plane stream function and pressure, masks, complex coordinates, street grids).
BYTES_PER_GRID_POINT = 8 * 24
STATE_FIELDS = ("phi", "y_v", "gamma", "alpha")


def _check_state(key: str, row) -> None:
    """A (phi, y_v, gamma, alpha) row: four finite numbers, each named by its dotted key."""
    if len(row) != len(STATE_FIELDS):
        raise ParameterError(key, f"{key} must be (phi, y_v, gamma, alpha) (got {row!r})", row)
    for name, value in zip(STATE_FIELDS, row):
        check_finite(
            f"{key}.{name}", value, what=f"entry {name} of the (phi, y_v, gamma, alpha) state"
        )


#: sampling of the foil contour used to measure vortex clearance and to draw the foil
CONTOUR_SAMPLES = 400
#: random invariant states: y_v in [lo, hi] * h, |gamma| in [lo, hi] * gamma (either sign)
Y_V_RANGE_H = (-1.5, 0.5)
GAMMA_RANGE = (0.2, 1.5)
#: radius of the contour about the whole foil, in chords (the mapped half-chord is ~0.5)
FOIL_CONTOUR_CHORDS = 0.6
#: direction of the far-field probe above the street, rad from the street-normal
FAR_FIELD_TILT = 0.3
#: samples of the pressure traces along the reference paths
TRACE_SAMPLES = 181
#: duration of the feedback-linearisation certificate run, s
CERTIFICATE_DURATION = 6.0
#: relative distance from max_trackable_damping below which the saturation yes/no row is skipped
SATURATION_MARGIN = 0.1
#: accepted tail RMS tracking error / amplitude with continuous unsaturated feedback (exact: 0)
TRACKING_TOLERANCE = 1e-6
#: half-width of the Fig. 5.3 window, in street spacings
FIGURE_HALF_WIDTH_A = 0.8

NUMERICAL_FIELDS = (
    "t_final",
    "control_period",
    "states",
    "figure_state",
    "seed",
    "n_random_states",
    "n_surface",
    "n_contour",
    "contour_radius",
    "min_clearance",
    "far_radius",
    "n_grid",
    "max_memory_bytes",
)


def _model(p: FoilFlowParams) -> FoilInStreet:
    return StreetSetup(chord=p.chord, thickness=p.thickness, U=p.U, spacing=p.a, rho=p.rho).model()


def _random_states(model, p: FoilFlowParams, n: int, rng: np.random.Generator):
    """States (phi, y_v, gamma, alpha) whose vortices keep ``min_clearance`` from the foil."""
    surf = model.surface(CONTOUR_SAMPLES)
    out = []
    while len(out) < n:
        phi = rng.uniform(-np.pi, np.pi)
        y_v = rng.uniform(Y_V_RANGE_H[0] * model.h, Y_V_RANGE_H[1] * model.h)
        gamma = p.gamma * rng.uniform(*GAMMA_RANGE) * rng.choice([-1.0, 1.0])
        alpha = rng.uniform(-p.alpha_max, p.alpha_max)
        _, z, _ = model.street_vortices(phi, y_v, alpha)
        # clear of the circle in the circle plane and of the contour in the foil plane
        if (
            model.clearance(phi, y_v, alpha) > p.min_clearance
            and np.min(np.abs(z[:, None] - surf[None, :])) > p.min_clearance
        ):
            out.append((phi, y_v, gamma, alpha))
    return out


def _contour(model, centre, radius, state, n):
    t = 2 * np.pi * np.arange(n) / n
    z = centre + radius * np.exp(1j * t)
    w = model.conjugate_velocity(z, *state)
    return complex(np.sum(w * 1j * radius * np.exp(1j * t)) * (2 * np.pi / n))


def _invariants(model: FoilInStreet, p: FoilFlowParams, states):
    f = model.foil
    theta = 2 * np.pi * np.arange(p.n_surface) / p.n_surface
    z_surf = model.surface(p.n_surface)
    zeta = f.zeta0 + f.r0 * np.exp(1j * theta[1:])
    tangent = (1 - f.c**2 / zeta**2) * 1j * np.exp(1j * theta[1:])
    tangent /= np.abs(tangent)
    normal, kutta, root_dev, circ_err, foil_err = [], [], [], [], []
    for st in states:
        w = model.conjugate_velocity(z_surf, *st)
        normal.append(np.max(np.abs((w[1:] * tangent).imag)) / model.U)
        w_te = complex(model.conjugate_velocity_circle_plane(f.zeta_te, *st))
        kutta.append(abs(w_te) / model.U)
        gam_c = float(model.circulation(*st))
        w0_te = w_te + 1j * gam_c / (2 * np.pi * (f.zeta_te - f.zeta0))

        def u_theta(g, w0_te=w0_te):
            return -(
                (w0_te - 1j * g / (2 * np.pi * (f.zeta_te - f.zeta0))) * np.exp(1j * f.theta_te)
            ).imag

        root = solve_kutta_numerically(u_theta, scale=max(abs(gam_c), 1e-3))
        if not root.success:
            return None, f"Kutta root solve failed at state {st}: {root.message}"
        root_dev.append(abs(root.circulation - gam_c) / max(abs(gam_c), 1e-12))
        zeta_k, z_k, sign = model.street_vortices(st[0], st[1], st[3], n_periods=1)
        for zk, sk, zetak in zip(z_k, sign, zeta_k):
            if abs(zetak - f.zeta0) > f.r0 + p.min_clearance:
                val = _contour(model, zk, p.contour_radius, st, p.n_contour)
                circ_err.append(abs(val.real - sk * st[2]) / abs(st[2]))
        # a circle about the foil that encloses no street vortex
        r_in = FOIL_CONTOUR_CHORDS * f.measured_chord
        if np.all(np.abs(z_k) > r_in + 2 * p.contour_radius):
            val = _contour(model, 0.0, r_in, st, 4 * p.n_contour)
            foil_err.append(abs(val.real - gam_c) / max(abs(gam_c), 1e-12))
    return {
        "max_normal_velocity_ratio": float(np.max(normal)),
        "kutta_residual": float(np.max(kutta)),
        "kutta_closed_form_vs_root": float(np.max(root_dev)),
        "vortex_circulation_error": float(np.max(circ_err)) if circ_err else math.nan,
        "n_vortex_contours": len(circ_err),
        "foil_circulation_error": float(np.max(foil_err)) if foil_err else math.nan,
        "n_foil_contours": len(foil_err),
    }, ""


def _flow_grids(model: FoilInStreet, state, n: int):
    """Stream function and gauge pressure on circle- and foil-plane grids (Fig. 5.3)."""
    f = model.foil
    half = FIGURE_HALF_WIDTH_A * model.spacing
    xs = np.linspace(-half, half, n)
    ys = np.linspace(-half * 0.75, half * 0.75, n)
    X, Y = np.meshgrid(xs, ys)
    zeta = X + 1j * Y
    outside = np.abs(zeta - f.zeta0) > f.r0 * (1 + 1e-9)
    psi_c = np.full(zeta.shape, np.nan)
    p_c = np.full(zeta.shape, np.nan)
    psi_c[outside] = model.stream_function_circle_plane(zeta[outside], *state)
    w = model.conjugate_velocity_circle_plane(zeta[outside], *state)
    p_c[outside] = 0.5 * model.rho * (model.U**2 - np.abs(w) ** 2)
    z = X + 1j * Y
    zeta_z = f.to_circle_plane(Complex.from_complex(z)).to_numpy()
    outside_z = np.abs(zeta_z - f.zeta0) > f.r0 * (1 + 1e-9)
    psi_z = np.full(z.shape, np.nan)
    p_z = np.full(z.shape, np.nan)
    psi_z[outside_z] = model.stream_function_circle_plane(zeta_z[outside_z], *state)
    with warnings.catch_warnings():  # grid nodes may fall on a core: NaN, shown blank
        warnings.simplefilter("ignore", VortexCoreWarning)
        p_z[outside_z] = model.pressure(z[outside_z], *state)
    zeta_k, z_k, sign = model.street_vortices(state[0], state[1], state[3], n_periods=2)
    return {
        "x": xs,
        "y": ys,
        "psi_circle": psi_c,
        "p_circle": p_c,
        "psi_foil": psi_z,
        "p_foil": p_z,
        "circle": f.zeta0 + f.r0 * np.exp(1j * np.linspace(0, 2 * np.pi, CONTOUR_SAMPLES)),
        "foil": model.surface(CONTOUR_SAMPLES),
        "vortices_circle": zeta_k,
        "vortices_foil": z_k,
        "vortex_sign": sign,
        "sensors": model.sensors,
        "state": state,
        "dynamic_pressure": 0.5 * model.rho * model.U**2,
    }


def _street_grids(model: FoilInStreet, gamma: float, n: int):
    """Fig. 1.2-style street in the frame moving with the vortices (steady, exact Bernoulli)."""
    a, h = model.spacing, model.h
    xs = np.linspace(-a, a, n)
    ys = np.linspace(-1.2 * h, 2.2 * h, n)
    X, Y = np.meshgrid(xs, ys)
    s = Complex(X, Y)
    out = {"x": xs, "y": ys, "h": h, "a": a}
    for label, g in (("karman", gamma), ("reverse", -gamma)):
        zv = Complex(0.0, 0.0)
        psi = model.street.stream_function(s, zv, g)
        w = model.street.conjugate_velocity(s, zv, g).to_numpy()
        out[label] = {"psi": psi, "p": -0.5 * model.rho * np.abs(w) ** 2, "gamma": g}
    pos, sign = model.street.vortices(0j, 2)
    out["vortices"], out["vortex_sign"] = pos, sign
    return out


def _trace_along_references(model, dyn, gamma: float, n_phase: int, min_clearance: float):
    """Pressure differences along Eqs. 5.29-5.30 at alpha = 0, without and with the foil's heave."""
    phi = np.linspace(-np.pi, np.pi, n_phase)
    traces = {}
    for ref in (optimal_observability_reference(dyn.h), karman_gait_reference(dyn.h)):
        y_v, y_dot = ref.value(phi), ref.rate(phi, phase_rate(dyn))
        clear = np.array([model.clearance(f, y, 0.0) > min_clearance for f, y in zip(phi, y_v)])
        traces[ref.name] = {
            "phi": phi,
            "y_v": y_v,
            "clear": clear,
            "gamma": gamma,
            "dp": model.pressure_differences(phi, y_v, gamma, 0.0),
            "dp_heave": model.pressure_differences(phi, y_v, gamma, 0.0, y_v_dot=y_dot),
        }
    return traces


def _unsteady_effect(model, dyn, traces: dict) -> dict:
    """RMS of the neglected unsteady Bernoulli term along the paths (errata E5.1-7)."""
    out = {}
    for name, tr in traces.items():
        clear = tr["clear"]
        ref = (
            optimal_observability_reference(dyn.h)
            if name.startswith("Eq. 5.29")
            else karman_gait_reference(dyn.h)
        )
        phi = tr["phi"][clear]
        unsteady = unsteady_pressure_differences(
            model,
            phi,
            tr["y_v"][clear],
            tr["gamma"],
            0.0,
            phi_dot=phase_rate(dyn),
            y_v_dot=ref.rate(phi, phase_rate(dyn)),
        )
        out[name] = {
            "rms_dp": float(np.sqrt(np.mean(tr["dp"][clear] ** 2))),
            "rms_unsteady_neglected": float(np.sqrt(np.mean(unsteady**2))),
        }
    return out


def _heave_effect(traces: dict) -> dict:
    """RMS of the signal and of the change the ignored heave makes (vortices min_clearance outside)."""
    out = {}
    for name, tr in traces.items():
        base, heave = tr["dp"][tr["clear"]], tr["dp_heave"][tr["clear"]]
        out[name] = {
            "rms_dp": float(np.sqrt(np.mean(base**2))),
            "rms_heave_change": float(np.sqrt(np.mean((heave - base) ** 2))),
        }
    return out


def solve(p: FoilFlowParams, ctx: RunContext) -> ProblemResult:
    model = _model(p)
    rng = np.random.default_rng(p.seed)
    n_states = min(p.n_random_states, 6) if ctx.quick else p.n_random_states
    states = _random_states(model, p, n_states, rng)
    inv, msg = _invariants(model, p, states)
    if inv is None:
        return ProblemResult(values={}, success=False, message=msg)

    dp_rows = []
    for phi, y_v, gamma, alpha in p.states:
        dp = model.pressure_differences(phi, y_v, gamma, alpha)
        dp_rows.append(
            {"phi": phi, "y_v": y_v, "gamma": gamma, "alpha": alpha, "dp": [float(v) for v in dp]}
        )
    H = model.measurement_function()
    dp_casadi = np.array([np.asarray(H(x=row[:3], alpha=row[3])["dp"]).ravel() for row in p.states])
    dp_numpy = np.array([r["dp"] for r in dp_rows])

    # γ = 0: classical Joukowski circulation -4 pi U r0 sin(alpha)
    alphas = np.linspace(-p.alpha_max, p.alpha_max, 7)
    gam0 = model.circulation(0.0, 0.0, 0.0, alphas)
    classical = -4 * np.pi * model.U * model.foil.r0 * np.sin(alphas)
    classical_err = float(np.max(np.abs(gam0 - classical)) / np.max(np.abs(classical)))

    # far field: W - U e^{-j alpha} -> -j Gamma_C / (2 pi z)
    st = states[0]
    z_far = p.far_radius * np.exp(1j * (np.pi / 2 - st[3] + FAR_FIELD_TILT))
    w_far = complex(model.conjugate_velocity(z_far, *st))
    far_dev = abs(w_far - model.U * np.exp(-1j * st[3])) / model.U
    far_lead = abs(float(model.circulation(*st))) / (2 * np.pi * p.far_radius * model.U)

    # vortex displacement by the map on the foil surface: |z - zeta| = c^2/|zeta| <= c
    circ = model.foil.circle_point(np.linspace(0, 2 * np.pi, 20001))
    disp = float(np.max(np.abs(model.foil.to_foil_plane(circ).to_numpy() - circ.to_numpy())))

    # closed loop on the true state, both references, published and trackable damping
    dyn = FoilDynamicsParams(
        m=p.m, b=p.b, U=p.U, rho=p.rho, S=p.S, a=p.a, k_p=p.k_p, k_d=p.k_d, alpha_max=p.alpha_max
    )
    dampings = {"published": dyn, "trackable": dataclasses.replace(dyn, b=p.b_trackable)}
    t_final = min(p.t_final, 10.0) if ctx.quick else p.t_final
    loops, loop_rows = {}, {}
    for key, ref in (
        ("ref1", optimal_observability_reference(dyn.h)),
        ("ref2", karman_gait_reference(dyn.h)),
    ):
        loops[key], loop_rows[key] = {}, {"max_trackable_damping": max_trackable_damping(dyn, ref)}
        for label, dp_ in dampings.items():
            res = simulate_closed_loop(
                dp_,
                ref,
                t_final=t_final,
                control_period=p.control_period,
                x0=(0.0, 0.0, 0.0, p.gamma),
            )
            if not res.success:
                return ProblemResult(
                    values={},
                    success=False,
                    message=f"closed loop {key} ({label} b): {res.message}",
                )
            loops[key][label] = res
            row = res.to_dict()
            row.pop("params")
            loop_rows[key][label] = {**row, "b": dp_.b}
    # feedback linearisation certificate: an unsaturated continuous loop obeys the linear error ODE.
    # The reference amplitude and the initial error are sized so that |alpha| <= alpha_max / 2.
    w = phase_rate(dyn)
    A_err = np.array([[0.0, 1.0], [-p.k_p, -p.k_d]])
    lam_max = float(np.max(np.abs(np.linalg.eigvals(A_err))))
    amp = 0.25 * p.alpha_max * dyn.lift_slope / (w * math.hypot(p.m * w, p.b))
    e0 = 0.25 * p.alpha_max * dyn.lift_slope / (p.m * p.k_p + (p.m * p.k_d + p.b) * lam_max)
    ref_cert = SinusoidalReference(amp, 0.0, -0.5 * dyn.h, name="certificate")
    x0 = (0.0, ref_cert.value(0.0) + e0, ref_cert.rate(0.0, w), p.gamma)
    cont = simulate_closed_loop(
        dyn, ref_cert, t_final=CERTIFICATE_DURATION, control_period=0.0, x0=x0, output_period=0.02
    )
    if not cont.success:
        return ProblemResult(values={}, success=False, message=f"certificate loop: {cont.message}")
    step = expm(
        A_err * (cont.t[1] - cont.t[0])
    )  # uniform output grid: propagate one step at a time
    e_state, e_lin = np.array([e0, 0.0]), np.empty(cont.t.size)
    for k in range(cont.t.size):
        e_lin[k] = e_state[0]
        e_state = step @ e_state
    lin_dev = float(np.max(np.abs(cont.error - e_lin)) / e0)
    lin_saturated = bool(np.any(np.abs(cont.alpha_command) > p.alpha_max))

    values = {
        **inv,
        "pressure_differences": dp_rows,
        "casadi_vs_numpy_dp": float(np.max(np.abs(dp_casadi - dp_numpy))),
        "classical_circulation_error": classical_err,
        "far_field_deviation": far_dev,
        "far_field_bound_vortex_prediction": far_lead,
        "h_over_a": model.h / model.spacing,
        # Lamb: the street drifts upstream through the fluid at (gamma/2a) tanh(pi h/a); Eq. 5.26 neglects it
        "street_self_induced_speed": model.street.self_induced_speed(p.gamma),
        "street_self_induced_speed_over_U": model.street.self_induced_speed(p.gamma) / p.U,
        "shedding_frequency": p.U / p.a,
        "obstacle_diameter": 0.2 * p.a,  # Eq. 5.22, St = 0.2 and f = U/a
        "cycles_per_run": p.t_final * p.U / p.a,
        "r0": model.foil.r0,
        "zeta0": model.foil.zeta0,
        "mapped_chord": model.foil.measured_chord,
        "mapped_thickness": model.foil.measured_thickness(),
        "max_vortex_displacement": disp,
        "sensors": [[float(z.real), float(z.imag)] for z in model.sensors],
        "closed_loop": loop_rows,
        "linear_error_dynamics_deviation": lin_dev,
        "n_random_states": len(states),
    }
    traces = _trace_along_references(model, dyn, p.gamma, TRACE_SAMPLES, p.min_clearance)
    values["heave_effect_along_references"] = _heave_effect(traces)
    values["unsteady_term_along_references"] = _unsteady_effect(model, dyn, traces)
    for row in dp_rows:  # the neglected rho dPhi/dt at the documented states (street advecting)
        row["dp_unsteady_neglected"] = [
            float(v)
            for v in unsteady_pressure_differences(
                model, row["phi"], row["y_v"], row["gamma"], row["alpha"], phi_dot=phase_rate(dyn)
            )
        ]
    n_grid = 61 if ctx.quick else p.n_grid
    data = {
        "flow": _flow_grids(model, p.figure_state, n_grid),
        "street": _street_grids(model, p.gamma, n_grid),
        "traces": traces,
        "loops": loops,
        "states": states,
    }
    eps = 1e-9
    comparisons = [
        Comparison(
            "max normal velocity / U on the foil surface",
            {"ours": values["max_normal_velocity_ratio"], "streamline": 0.0},
            reference="streamline",
            atol=eps,
            note="issue 4: below 1e-9 at 200 points",
        ),
        Comparison(
            "Kutta residual |W_T(zeta_TE)|/U",
            {"ours": values["kutta_residual"], "zero": 0.0},
            reference="zero",
            atol=1e-12,
            note="stagnation point at the trailing edge",
        ),
        Comparison(
            "Gamma_C closed form vs Brent root of u_theta = 0 (relative)",
            {"closed form": values["kutta_closed_form_vs_root"], "zero": 0.0},
            reference="zero",
            atol=1e-10,
            note="Eq. 5.16 corrected",
        ),
        Comparison(
            "gamma = 0: Gamma_C vs -4 pi U r0 sin(alpha) (relative)",
            {"ours": classical_err, "zero": 0.0},
            reference="zero",
            atol=1e-12,
        ),
        Comparison(
            "far field |W - U e^{-j alpha}|/U at far_radius",
            {"ours": far_dev, "bound vortex |Gamma_C|/(2 pi r U)": far_lead},
            reference="bound vortex |Gamma_C|/(2 pi r U)",
            rtol=0.02,
            note="the bound vortex dominates far away; O(1/r) relative remainder",
        ),
        Comparison(
            "CasADi H vs numpy pressure differences (Pa)",
            {"max |difference|": values["casadi_vs_numpy_dp"], "zero": 0.0},
            reference="zero",
            atol=1e-9,
        ),
        Comparison("h/a", {"asinh(1)/pi": values["h_over_a"]}, published="h_over_a"),
        Comparison(
            "shedding frequency U/a",
            {"ours": values["shedding_frequency"]},
            published="shedding_frequency",
            unit="Hz",
        ),
        Comparison(
            "obstacle diameter St a (Eq. 5.22)",
            {"ours": values["obstacle_diameter"]},
            published="obstacle_diameter",
            unit="m",
        ),
        Comparison(
            "cycles per 35 s run", {"ours": values["cycles_per_run"]}, published="cycles_per_run"
        ),
        Comparison(
            "max displacement of a vortex by the map, on the surface",
            {"sampled": disp, "c = chord/4": model.foil.c},
            reference="c = chord/4",
            rtol=1e-9,
            unit="m",
            note="text bound r0 - t/2 and '2 cm' are wrong (errata)",
        ),
        Comparison(
            "unsaturated loop: e1 vs linear error ODE (max |difference| / e1(0))",
            {"CVODES": lin_dev, "zero": 0.0},
            reference="zero",
            atol=1e-6,
            note="feedback linearisation, Eq. 5.27; CVODES rtol 1e-10",
        ),
        Comparison(
            "certificate loop stays unsaturated",
            {"simulation": lin_saturated, "design": False},
            reference="design",
        ),
    ]
    b_max = loop_rows["ref1"]["max_trackable_damping"]
    for label, b in (("published", p.b), ("trackable", p.b_trackable)):
        if not (math.isfinite(b_max) and abs(b / b_max - 1.0) > SATURATION_MARGIN) or ctx.quick:
            continue  # too close to the bound for a clean yes/no (or transient not over)
        res = loops["ref1"][label]
        tail = res.t > 0.5 * res.t[-1]
        comparisons.append(
            Comparison(
                f"Eq. 5.29 loop saturates in steady state, b = {b:g} kg/s ({label})",
                {
                    "simulation (second half)": bool(
                        np.any(np.abs(res.alpha_command[tail]) > p.alpha_max)
                    ),
                    "bound b > max_trackable_damping": bool(b > b_max),
                },
                reference="bound b > max_trackable_damping",
                note=f"max_trackable_damping = {b_max:.3g} kg/s; the published b needs |alpha| ~ 1.9 rad",
            )
        )
    # contour checks, when some random state admits them (street vortices clear of the contours)
    if inv["n_vortex_contours"]:
        comparisons.append(
            Comparison(
                "street vortex circulation error / |gamma|",
                {"contour integral": values["vortex_circulation_error"], "zero": 0.0},
                reference="zero",
                atol=1e-9,
                note=f"{inv['n_vortex_contours']} contours, trapezoid",
            )
        )
    if inv["n_foil_contours"]:
        comparisons.append(
            Comparison(
                "circulation about the foil vs Gamma_C (relative)",
                {"contour integral": values["foil_circulation_error"], "zero": 0.0},
                reference="zero",
                atol=1e-9,
                note=f"{inv['n_foil_contours']} contours; the images carry no net circulation",
            )
        )
    if p.b_trackable < (1.0 - SATURATION_MARGIN) * b_max and not ctx.quick:
        # continuous feedback started on the reference tracks it exactly (no transient to decay)
        for key, name in (("ref1", "Eq. 5.29"), ("ref2", "Eq. 5.30")):
            ref = loops[key]["trackable"].reference
            on_ref = (0.0, ref.value(0.0), ref.rate(0.0, phase_rate(dyn)), p.gamma)
            cont_track = simulate_closed_loop(
                dampings["trackable"], ref, t_final=t_final, control_period=0.0, x0=on_ref
            )
            if not cont_track.success:
                return ProblemResult(
                    values={},
                    success=False,
                    message=f"continuous tracking {key}: {cont_track.message}",
                )
            loop_rows[key]["trackable"]["continuous_tail_rms_error"] = cont_track.tail_rms_error()
            comparisons.append(
                Comparison(
                    f"RMS tracking error / amplitude, {name}, b = b_trackable, continuous, from the path",
                    {"CVODES": cont_track.tail_rms_error() / abs(ref.amplitude), "zero": 0.0},
                    reference="zero",
                    atol=TRACKING_TOLERANCE,
                    note="Eq. 5.27 tracks exactly when unsaturated; the 20 Hz hold adds a lag "
                    f"({loops[key]['trackable'].tail_rms_error():.2g} m RMS)",
                )
            )
    return ProblemResult(
        values=values,
        comparisons=comparisons,
        data=data,
        message=f"{len(states)} random states, {len(p.states)} documented states",
    )


def figures(result: ProblemResult) -> dict:
    from workbench.reporting import flow_plots

    d = result.data
    return {
        "fig5_3_flow": flow_plots.flow_planes(d["flow"]),
        "fig1_2_street": flow_plots.street(d["street"]),
        "pressure_along_references": flow_plots.pressure_traces(d["traces"]),
        "closed_loop_tracking": flow_plots.closed_loop(d["loops"]),
    }


PROBLEM = Problem(
    name="foil-flow",
    summary="Joukowski foil in a Kármán street: flow, invariants, pressure differences, control",
    section="§5.1, §5.3, Fig. 5.3, Fig. 1.2",
    Params=FoilFlowParams,
    solve=solve,
    figures=figures,
    numerical_fields=NUMERICAL_FIELDS,
)
