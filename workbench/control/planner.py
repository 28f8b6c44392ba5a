"""Observability-seeking reference planning over a receding horizon (beyond Free 2019, §5.3-5.4).

At a re-plan the foil knows its estimate ``(phi_0, y_0, gamma)`` of the street
(the estimator's MAP, §5.3.3) and its own cross-stream rate ``ydot_0``.  It
chooses the reference for the next ``T`` seconds,

    y_plan(tau) = y_task(phi(tau)) + delta(tau),   phi(tau) = phi_0 + omega tau,
    delta(tau)  = c_a h00(s) + c_b T h10(s) + sum_j c_j s (1 - s) sin(j pi s),   s = tau / T,

(``h00``, ``h10`` the cubic Hermite bases set the reference's value and slope at
the re-plan: the planner may start it at the foil, ``c_a = y_0 - y_task(phi_0)``,
``c_b = ydot_0 - y_task'``, or elsewhere; the sine terms vanish with their slope at
both ends; every basis function and its slope vanish at ``s = 1``, so the reference rejoins the task
path ``y_task`` (Eq. 5.30 by default, the Kármán gait) with C1 continuity at the
end of the horizon), by IPOPT over ``c = (c_a, c_b, c_1 .. c_K)``:

    minimise  - w log det (W(c) + eps I) + mean_k ((y_k - y_task(phi_k)) / sigma_y)^2
              + w_e mean_k (alpha_k / alpha_max)^2

subject to the constraints of ``observability-path``
(:mod:`workbench.optimize.path_constraints`: walls, no saturation, minimum
sensor-vortex distance, no vortex through the foil or near its trailing
edge) at every hold of the horizon (and ``substeps`` points inside it).

The model of the horizon is exact for the loop that runs it: the 20 Hz
sample-and-hold Eq. 5.27 tracking ``y_plan`` from the current state
(``workbench.models.foil.feedback_linearising_alpha`` and the exact hold
solution ``cross_stream_step``, on CasADi symbols), so the transient from the
foil's state to the reference is part of the plan.  ``W(c)`` is the scaled
gramian of the ``(phi, y_v, gamma)`` estimate from the pressures sampled at
the holds, ``W = (1/f_s) sum_k D H_x(x_k, alpha_{k-1})^T H_x D / R_p`` with
the flow model's exact AD Jacobian ``H_x`` (the street only translates
given the known alpha, so the transition of the estimated state is the
identity and the sum is the exact sampled gramian; the same quantity
``workbench.observability.GramianEvaluator`` integrates by CVODES, tested to
agree).  ``eps`` (``information_floor``) keeps ``log det`` finite far from
the vortices.

The phase ``phi_0`` is an NLP parameter, so the solver is built once: the
street-frame positions of the vortices near the foil at every node (the set
``PathGeometry.relevant_vortices`` would choose at that phase) are passed as
parameters, padded with far dummies to a fixed count.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.models.foil import (
    FoilDynamicsParams,
    SinusoidalReference,
    cross_stream_step,
    feedback_linearising_alpha,
    phase_rate,
)
from workbench.optimize.path_constraints import PathGeometry, node_constraints
from workbench.params import (
    ParameterError,
    check_choice,
    check_int,
    check_nonnegative,
    check_positive,
)
from workbench.results import Result, data_field

__all__ = [
    "PlannerSettings",
    "ObservabilityPlanner",
    "Plan",
    "PlannedReference",
    "constraint_scales",
    "DEFAULT_IPOPT",
]

#: IPOPT options of a re-plan (named, documented): tolerance, iteration cap, quiet output,
#: L-BFGS on CasADi's exact gradients and constraint Jacobians.
DEFAULT_IPOPT = {
    "tol": 1e-4,
    "acceptable_tol": 1e-2,
    "acceptable_iter": 3,
    "max_iter": 40,
    "print_level": 0,
    "sb": "yes",
    "hessian_approximation": "gauss-newton",
}
#: Constraint families affine in the plan's coefficients: kept one per node in the NLP.
_AFFINE_FAMILIES = frozenset({"wall_upper", "wall_lower", "alpha_upper", "alpha_lower"})
#: Street-frame distance (in spacings beyond the relevance window) of the padding vortices.
_DUMMY_SPACINGS = 2.0


@dataclass(frozen=True)
class PlannerSettings:
    """Numerical settings of the observability-seeking planner.

    Parameters
    ----------
    horizon : float
        ``T``, planning horizon [s] (a multiple of ``1 / control_rate``).
    control_rate : float
        Sample-and-hold and pressure-sampling rate [Hz] (20 Hz, §5.3.3).
    n_harmonics : int
        ``K``, free sine terms of the deviation ``delta`` (plus the two Hermite terms).
    substeps : int
        Constraint points per hold (1: at the holds only).
    tracking_scale : float
        ``sigma_y`` [m]: a deviation of ``sigma_y`` from the task path costs 1.
    effort_weight : float
        ``w_e``, weight of the mean squared ``alpha / alpha_max``.
    gramian : {"explicit", "horizon"}
        ``"explicit"``: the sum of ``D H_x^T H_x D / R_p`` over the samples ``t_1 .. t_N``
        with the angle of attack in effect there (the loop's ``alpha_{k-1}``) and the
        flow's exact AD Jacobian (the transition of the estimated state is the
        identity, so this is the exact sampled gramian).  ``"horizon"``: issue 15's
        :func:`workbench.observability.foil_horizon_gramian` (RK4 variational
        equations of the plant; samples ``t_0 .. t_{N-1}`` with the hold's own
        alpha, its sampled rule's convention) -- kept to measure it against.
    ks_sharpness : float
        ``rho`` of the Kreisselmeier--Steinhauser envelope that merges each
        vortex-distance family over the horizon into one smooth constraint
        (in scaled units, where every constraint is O(1)); conservative by at
        most ``log(n) / rho`` (20: a sensor may not come closer than about
        1.15 ``d_min`` when hundreds of terms are active at once, ``d_min``
        when one is).  The wall and alpha constraints are affine in the
        coefficients and stay one per node.
    information_floor : float
        ``eps`` added to every eigenvalue of the scaled gramian [s / scale^2]
        (far below the 1e5-1e8 of a path past the vortices, ``observability-path``).
    ipopt : dict
        Overrides of :data:`DEFAULT_IPOPT`.
    """

    horizon: float = 2.0
    control_rate: float = 20.0
    n_harmonics: int = 3
    substeps: int = 1
    tracking_scale: float = 0.01
    effort_weight: float = 0.1
    gramian: str = "explicit"
    ks_sharpness: float = 20.0
    information_floor: float = 1e-6
    ipopt: tuple = ()

    def __post_init__(self) -> None:
        check_positive("horizon", self.horizon, what="the planning horizon in s")
        check_positive("control_rate", self.control_rate, what="the sample-and-hold rate in Hz")
        n = self.horizon * self.control_rate
        if abs(n - round(n)) > 1e-9 or round(n) < 2:
            raise ParameterError(
                "horizon",
                f"horizon x control_rate must be an integer >= 2 "
                f"(got {self.horizon!r} s x {self.control_rate!r} Hz)",
                self.horizon,
            )
        check_int(
            "n_harmonics",
            self.n_harmonics,
            minimum=0,
            maximum=16,
            what="free sine terms of the planned deviation",
        )
        check_int(
            "substeps", self.substeps, minimum=1, maximum=8, what="constraint points per hold"
        )
        check_positive(
            "tracking_scale", self.tracking_scale, what="the tracking deviation scale in m"
        )
        check_nonnegative("effort_weight", self.effort_weight, what="the weight of the effort term")
        check_choice(
            "gramian",
            self.gramian,
            ("explicit", "horizon"),
            what="how the planner evaluates the horizon gramian",
        )
        check_positive(
            "ks_sharpness",
            self.ks_sharpness,
            what="the sharpness of the constraint envelope (scaled units)",
        )
        check_positive(
            "information_floor",
            self.information_floor,
            what="the eigenvalue floor of the scaled gramian",
        )
        unknown = set(dict(self.ipopt)) - _IPOPT_KEYS
        if unknown:
            raise ParameterError(
                "ipopt",
                f"unknown IPOPT options {sorted(unknown)}; valid: {sorted(_IPOPT_KEYS)}",
                self.ipopt,
            )

    @property
    def n_holds(self) -> int:
        return int(round(self.horizon * self.control_rate))

    @property
    def hold(self) -> float:
        return 1.0 / self.control_rate


_IPOPT_KEYS = frozenset(
    {
        "tol",
        "acceptable_tol",
        "max_iter",
        "print_level",
        "sb",
        "hessian_approximation",
        "mu_init",
        "warm_start_init_point",
        "max_cpu_time",
        "acceptable_iter",
        "print_timing_statistics",
        "linear_solver",
        "mu_strategy",
    }
)


def constraint_scales(geo: PathGeometry) -> dict[str, float]:
    """Scale of each constraint family, so every scaled constraint is O(1)."""
    return {
        "wall_upper": geo.wall_half_width,
        "wall_lower": geo.wall_half_width,
        "alpha_upper": geo.alpha_max,
        "alpha_lower": geo.alpha_max,
        "sensor_vortex": max(geo.min_sensor_vortex_distance, 1e-3) ** 2,
        "vortex_body": (geo.r0 + geo.min_vortex_body_clearance) ** 2,
        "vortex_trailing_edge": max(geo.min_vortex_trailing_edge_distance, 1e-3) ** 2,
    }


class PlannedReference:
    """The planned reference at time ``tau`` after its re-plan, in Eq. 5.27's interface.

    ``value(phi)``, ``rate(phi, phi_dot)`` and ``acceleration(phi, phi_dot)``
    are the task path's at the phase ``phi`` plus the planned deviation
    ``delta(tau)`` and its time derivatives (zero after the horizon).  Works
    on numbers and on CasADi symbols (coefficients ``c``).
    """

    def __init__(self, task: SinusoidalReference, c, horizon: float, tau: float) -> None:
        self.task, self.c, self.T, self.tau = task, c, float(horizon), float(tau)

    def _delta(self, order: int):
        T, s = self.T, self.tau / self.T
        if s >= 1.0:
            return 0.0
        c, K = self.c, _n_free(self.c)
        # Hermite bases h00 = 1 - 3s^2 + 2s^3, h10 = s - 2s^2 + s^3 and their s-derivatives
        h00 = (1 - 3 * s * s + 2 * s**3, -6 * s + 6 * s * s, -6 + 12 * s)[order]
        h10 = (s - 2 * s * s + s**3, 1 - 4 * s + 3 * s * s, -4 + 6 * s)[order]
        val = c[0] * h00 + c[1] * T * h10
        for j in range(1, K + 1):
            w = j * math.pi
            sn, cs = math.sin(w * s), math.cos(w * s)
            q, dq = s * (1 - s), 1 - 2 * s
            # b = q sin(w s), q = s (1 - s): zero value and slope at both ends of the horizon
            b = (q * sn, dq * sn + q * w * cs, -2 * sn + 2 * dq * w * cs - q * w * w * sn)[order]
            val = val + c[1 + j] * b
        return val / T**order

    def value(self, phi):
        return _task_value(self.task, phi, 0) + self._delta(0)

    def rate(self, phi, phi_dot):
        return _task_value(self.task, phi, 1) * phi_dot + self._delta(1)

    def acceleration(self, phi, phi_dot):
        return _task_value(self.task, phi, 2) * phi_dot**2 + self._delta(2)


def _n_free(c) -> int:
    n = c.numel() if isinstance(c, (ca.SX, ca.MX, ca.DM)) else len(c)
    return n - 2


def _task_value(task: SinusoidalReference, phi, order: int):
    """``d^order y_task / d phi^order`` of ``A cos(phi + phi0) + offset`` (numbers or symbols)."""
    cos = ca.cos if isinstance(phi, (ca.SX, ca.MX)) else math.cos
    sin = ca.sin if isinstance(phi, (ca.SX, ca.MX)) else math.sin
    a = phi + task.phase
    return (
        task.amplitude * cos(a) + task.offset,
        -task.amplitude * sin(a),
        -task.amplitude * cos(a),
    )[order]


@dataclass(frozen=True)
class Plan(Result):
    """One re-plan: the coefficients, the predicted horizon and IPOPT's certificate.

    ``success`` is IPOPT's (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``)
    and the constraint violation at the NLP's nodes being below the tolerance;
    a failed plan must not be executed.
    """

    coefficients: np.ndarray
    log_det: float  #: log det of the scaled gramian of the horizon
    nu: float  #: 1 / lambda_min of it [s]
    tracking_rms: float  #: planned RMS deviation from the task path [m]
    constraint_violation: float  #: largest scaled violation at the NLP's nodes
    iterations: int
    solve_time: float  #: s
    phi0: float
    y0: float
    ydot0: float
    gamma: float
    weight: float
    alpha: np.ndarray = data_field(default=None)  #: planned commands, one per hold
    y: np.ndarray = data_field(default=None)  #: predicted y_v at the holds (n_holds + 1)


class ObservabilityPlanner:
    """The re-plan NLP, built once (phase, state, strength and weight are parameters).

    Parameters
    ----------
    setup : workbench.observability.foil_setup.FoilObservabilitySetup
        Flow model, noise R_p and state scales of the gramian.
    dynamics : FoilDynamicsParams
        Plant and tracking law (Eqs. 5.24-5.27).
    geometry : PathGeometry
        Walls and distance limits (those of ``observability-path``).
    task : SinusoidalReference
        The path the foil is asked to follow (Eq. 5.30 by default in ``active-sensing``).
    settings : PlannerSettings
    """

    def __init__(
        self,
        setup,
        dynamics: FoilDynamicsParams,
        geometry: PathGeometry,
        task: SinusoidalReference,
        settings: PlannerSettings = PlannerSettings(),
    ) -> None:
        if not isinstance(settings, PlannerSettings):
            raise ParameterError(
                "settings", f"settings must be PlannerSettings (got {type(settings).__name__})"
            )
        self.setup, self.dynamics, self.geometry, self.task = setup, dynamics, geometry, task
        self.settings = settings
        self.omega = phase_rate(dynamics)
        self.scales = constraint_scales(geometry)
        self.n_coefficients = settings.n_harmonics + 2
        # a window of width 2w holds at most floor(2w/a) + 1 vortices of a row
        self._slots = int((2 * geometry.relevance_window) // geometry.spacing) + 1  # per row
        self._node_taus = [
            k * settings.hold + j * settings.hold / settings.substeps
            for k in range(settings.n_holds)
            for j in range(settings.substeps)
        ]
        self._build()

    # ------------------------------------------------------------------ build
    def _rollout(self, c, phi0, y0, v0):
        """The sample-and-hold loop over the horizon (numbers or symbols)."""
        st, dyn = self.settings, self.dynamics
        y, v = y0, v0
        ys, vs, alphas, nodes = [y0], [v0], [], []
        for k in range(st.n_holds):
            tau = k * st.hold
            phi = phi0 + self.omega * tau
            a = feedback_linearising_alpha(
                phi, y, v, PlannedReference(self.task, c, st.horizon, tau), dyn
            )
            alphas.append(a)
            for j in range(st.substeps):
                if j == 0:
                    nodes.append((tau, y, a))
                else:
                    yj, _ = cross_stream_step(y, v, a, j * st.hold / st.substeps, dyn)
                    nodes.append((tau + j * st.hold / st.substeps, yj, a))
            y, v = cross_stream_step(y, v, a, st.hold, dyn)
            ys.append(y)
            vs.append(v)
        return ys, vs, alphas, nodes

    def _build(self) -> None:
        st = self.settings
        nc = self.n_coefficients
        # decision in units of the tracking scale (c_b in tracking_scale / horizon): O(1)
        # variables for IPOPT (the coefficients themselves are centimetres)
        self._c_scale = np.full(nc, st.tracking_scale)
        self._c_scale[1] = st.tracking_scale / st.horizon
        xi = ca.SX.sym("xi", nc)
        c = ca.DM(self._c_scale) * xi
        # every coefficient within the test section's width: the deviation cannot leave the
        # tank, and IPOPT's iterates cannot wander to the (infeasible) vortex cores, where
        # the information is unbounded
        self._xi_bound = 2.0 * self.geometry.wall_half_width / self._c_scale
        phi0, y0, v0, gamma, weight = (
            ca.SX.sym(s) for s in ("phi0", "y0", "v0", "gamma", "weight")
        )
        n_nodes = len(self._node_taus)
        n_slots = 2 * self._slots
        vx = ca.SX.sym("vortex_x", n_slots, n_nodes)
        ys, _, alphas, nodes = self._rollout(c, phi0, y0, v0)
        # information from the samples at t_1 .. t_N (alpha in effect: the previous hold's)
        N = st.n_holds
        phis = [phi0 + self.omega * k * st.hold for k in range(1, N + 1)]
        X = ca.vertcat(ca.horzcat(*phis), ca.horzcat(*ys[1:]), ca.repmat(gamma, 1, N))
        A = ca.horzcat(*alphas)
        if st.gramian == "explicit":
            J = self._node_jacobian().map(N)(X, A)  # n_p x 3N
            D = ca.DM(np.diag(self.setup.state_scale))
            G = ca.vertcat(*ca.horzsplit(J, 3)) @ D
            Wg = (G.T @ G) / (st.control_rate * self.setup.R_p)
        else:  # issue 15's HorizonGramian: RK4 variational equations of the plant, samples at
            # the holds' starts with the hold's own alpha (its sampled rule's convention)
            from workbench.observability import foil_horizon_gramian

            hg = foil_horizon_gramian(
                self.setup,
                self.dynamics,
                st.horizon,
                control_rate=st.control_rate,
                sample_rate=st.control_rate,
            )
            Wg = hg.gramian_function(ca.vertcat(phi0, y0, v0, gamma), A.T)
        Wg = 0.5 * (Wg + Wg.T)
        log_det = ca.log(ca.det(Wg + st.information_floor * ca.DM.eye(3)))
        dev = ca.horzcat(
            *[
                ys[k] - _task_value(self.task, phi0 + self.omega * k * st.hold, 0)
                for k in range(1, N + 1)
            ]
        )
        track = ca.sumsqr(dev) / (N * st.tracking_scale**2)
        effort = ca.sumsqr(A) / (N * self.dynamics.alpha_max**2)
        f = -weight * log_det + track + st.effort_weight * effort
        g, fams = [], []
        h = self.geometry.h
        for i, (tau, y, a) in enumerate(nodes):
            vort = [(vx[s, i], 0.0 if s < self._slots else h) for s in range(n_slots)]
            for fam, expr in node_constraints(self.geometry, 0.0, y, a, vortices=vort):
                if tau == 0.0 and fam not in ("alpha_upper", "alpha_lower"):
                    continue  # the current state: no decision can change it
                g.append(expr / self.scales[fam])
                fams.append(fam)
        self.constraint_families = tuple(fams)
        g_all = ca.vertcat(*g)
        # one smooth constraint per distance family: the Kreisselmeier-Steinhauser lower envelope
        # KS(g) = m - log(sum exp(-rho (g_i - m))) / rho <= min_i g_i (m = min g, exact shift),
        # so KS >= 0 implies every node's constraint; it is at most log(n)/rho below the min
        # The wall and alpha constraints are affine in the coefficients (the loop is linear)
        # and stay one per node; the distance families are merged.
        self.families = tuple(sorted(set(fams) - _AFFINE_FAMILIES))
        rho = st.ks_sharpness
        ks = [e for e, fm in zip(g, fams) if fm in _AFFINE_FAMILIES]
        for fam in self.families:
            gi = ca.vertcat(*[e for e, fm in zip(g, fams) if fm == fam])
            m = ca.mmin(gi)
            ks.append(m - ca.log(ca.sum1(ca.exp(-rho * (gi - m)))) / rho)
        self.n_nlp_constraints = len(ks)
        p = ca.vertcat(phi0, y0, v0, gamma, weight, ca.vec(vx))
        opts = {
            "ipopt": {**DEFAULT_IPOPT, **dict(st.ipopt)},
            "print_time": False,
            "error_on_fail": False,
        }
        if opts["ipopt"]["hessian_approximation"] == "gauss-newton" and st.gramian == "horizon":
            opts["ipopt"]["hessian_approximation"] = "exact"
            opts["hess_lag"] = self._gauss_newton_hessian_ad(
                xi, p, Wg, track + st.effort_weight * effort, weight, ca.vertcat(*ks)
            )
        elif opts["ipopt"]["hessian_approximation"] == "gauss-newton":
            opts["ipopt"]["hessian_approximation"] = "exact"
            opts["hess_lag"] = self._gauss_newton_hessian(
                xi, p, X, A, ys, alphas, track + st.effort_weight * effort, weight, ca.vertcat(*ks)
            )
        self.solver = ca.nlpsol(
            "observability_plan", "ipopt", {"x": xi, "p": p, "f": f, "g": ca.vertcat(*ks)}, opts
        )
        self.n_constraints = len(g)
        self._report = ca.Function(
            "plan_report",
            [xi, p],
            [log_det, Wg, g_all, A, ca.horzcat(*ys), dev],
            ["c", "p"],
            ["log_det", "W", "g", "alpha", "y", "dev"],
        )

    def _gauss_newton_hessian_ad(self, xi, p, Wg, quadratic, weight, constraints) -> ca.Function:
        """The same Gauss--Newton model as :meth:`_gauss_newton_hessian`, with ``d vec(W) / d xi``
        by CasADi's AD through the gramian expression (for ``gramian="horizon"``)."""
        M = Wg + self.settings.information_floor * ca.DM.eye(3)
        return self._hessian_function(
            xi, p, M, ca.jacobian(ca.vec(M), xi), quadratic, weight, constraints
        )

    def _hessian_function(self, xi, p, M, J9, quadratic, weight, constraints) -> ca.Function:
        """IPOPT's ``hess_lag``: ``triu(lam_f (w J^T (M^-1 kron M^-1) J + H_q) + H_g)``."""
        Minv = ca.inv(0.5 * (M + M.T))
        H = weight * (J9.T @ ca.kron(Minv, Minv) @ J9) + ca.hessian(quadratic, xi)[0]
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", self.n_nlp_constraints)
        Hg = ca.hessian(ca.dot(lam_g, constraints), xi)[0]
        return ca.Function(
            "nlp_hess_l",
            [xi, p, lam_f, lam_g],
            [ca.triu(lam_f * H + Hg)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )

    def _node_jacobian(self) -> ca.Function:
        """``(x, alpha) -> H_x`` of the flow model, common subexpressions eliminated (the AD
        Jacobian repeats much of the model: about half the operations go)."""
        x = ca.SX.sym("x", 3)
        a = ca.SX.sym("alpha")
        Hx = self.setup.model().measurement_jacobian_function()(x=x, alpha=a)["dp_dx"]
        return ca.Function("H_x", [x, a], [ca.cse(Hx)], ["x", "alpha"], ["dp_dx"])

    def _gauss_newton_hessian(
        self, xi, p, X, A, ys, alphas, quadratic, weight, constraints
    ) -> ca.Function:
        """``triu(lam_f (w H_GN + H_q))``: the exact Hessian of the tracking and effort terms
        (constant: the plan's ``y`` and ``alpha`` are affine in the coefficients) plus the
        positive semi-definite part of the Hessian of ``-log det M``,
        ``J^T (M^-1 kron M^-1) J`` with ``J = d vec(M) / d xi`` (the Gauss--Newton model of
        the information term; its dropped part is the curvature of the sensitivities), plus
        the exact Hessian of the multiplier-weighted constraint envelopes."""
        st = self.settings
        N = st.n_holds
        x = ca.SX.sym("x", 3)
        a = ca.SX.sym("a")
        Hx = self._node_jacobian()(x, a)
        dHx = ca.cse(ca.jacobian(ca.vec(Hx), ca.vertcat(x[1], a)))
        node = ca.Function("node_information", [x, a], [Hx, dHx]).map(N)
        Hx_all, dH_all = node(X, A)
        n_p = Hx.shape[0]
        D = ca.DM(np.diag(self.setup.state_scale))
        scale = 1.0 / (st.control_rate * self.setup.R_p)
        M = st.information_floor * ca.DM.eye(3)
        J9 = ca.SX.zeros(9, xi.numel())
        for k in range(N):
            Gk = Hx_all[:, 3 * k : 3 * (k + 1)] @ D
            M = M + scale * (Gk.T @ Gk)
            for col, expr in ((0, ys[k + 1]), (1, alphas[k])):
                dG = ca.reshape(dH_all[:, 2 * k + col], n_p, 3) @ D
                dM = scale * (dG.T @ Gk + Gk.T @ dG)
                J9 = J9 + ca.vec(dM) @ ca.jacobian(expr, xi)
        return self._hessian_function(xi, p, M, J9, quadratic, weight, constraints)

    # ------------------------------------------------------------------ parameters
    def vortex_positions(self, phi0: float) -> np.ndarray:
        """Street-frame x of the vortices near the foil at every node, (2 slots x rows, nodes)."""
        geo = self.geometry
        far = geo.relevance_window + _DUMMY_SPACINGS * geo.spacing
        out = np.full((2 * self._slots, len(self._node_taus)), far)
        for i, tau in enumerate(self._node_taus):
            rows = {0.0: [], geo.h: []}
            for x, dy in geo.relevant_vortices(phi0 + self.omega * tau):
                rows[dy].append(x)
            for r, dy in enumerate((0.0, geo.h)):
                xs = rows[dy][: self._slots]
                out[r * self._slots : r * self._slots + len(xs), i] = xs
        return out

    def parameters(self, phi0: float, y0: float, ydot0: float, gamma: float, weight: float):
        return np.concatenate(
            [[phi0, y0, ydot0, gamma, weight], self.vortex_positions(phi0).ravel(order="F")]
        )

    def start_on_foil(self, phi0: float, y0: float, ydot0: float) -> np.ndarray:
        """Coefficients of the reference that starts at the foil and returns to the task."""
        c = np.zeros(self.n_coefficients)
        c[0] = y0 - _task_value(self.task, phi0, 0)
        c[1] = ydot0 - _task_value(self.task, phi0, 1) * self.omega
        return c

    # ------------------------------------------------------------------ solve
    def plan(
        self,
        phi0: float,
        y0: float,
        ydot0: float,
        gamma: float,
        weight: float,
        *,
        start=None,
        violation_tol: float = 1e-6,
    ) -> Plan:
        """Solve one re-plan from the estimate ``(phi0, y0, gamma)`` and the rate ``ydot0``.

        ``start`` (coefficients) defaults to :meth:`start_on_foil`.
        """
        phi0 = float((phi0 + math.pi) % (2 * math.pi) - math.pi)
        check_nonnegative("weight", weight, what="the weight of the observability term")
        p = self.parameters(phi0, y0, ydot0, gamma, weight)
        c0 = self.start_on_foil(phi0, y0, ydot0) if start is None else np.asarray(start, float)
        tic = time.perf_counter()
        xi0 = np.clip(c0 / self._c_scale, -self._xi_bound, self._xi_bound)
        sol = self.solver(x0=xi0, p=p, lbx=-self._xi_bound, ubx=self._xi_bound, lbg=0.0, ubg=np.inf)
        elapsed = time.perf_counter() - tic
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        xi = np.asarray(sol["x"], float).ravel()
        c = xi * self._c_scale
        ld, W, g, A, Y, dev = (np.asarray(v, float) for v in self._report(xi, p))
        viol = float(max(0.0, -np.min(g))) if g.size else 0.0
        lam = np.linalg.eigvalsh(0.5 * (W + W.T))
        ok = (
            status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
            and np.all(np.isfinite(c))
            and viol <= violation_tol
        )
        msg = (
            f"{status}; scaled violation {viol:.2g}"
            if not ok
            else f"{status} in {int(stats.get('iter_count', -1))} iterations"
        )
        return Plan(
            c,
            float(ld.squeeze()),
            float(1.0 / lam[0]) if lam[0] > 0 else math.inf,
            float(np.sqrt(np.mean(dev**2))),
            viol,
            int(stats.get("iter_count", -1)),
            elapsed,
            phi0,
            float(y0),
            float(ydot0),
            float(gamma),
            float(weight),
            alpha=A.ravel(),
            y=Y.ravel(),
            success=bool(ok),
            status=status,
            message=msg,
        )

    def gramian(self, plan: Plan) -> np.ndarray:
        """The scaled (phi, y_v, gamma) gramian of ``plan``'s horizon (3 x 3)."""
        p = self.parameters(plan.phi0, plan.y0, plan.ydot0, plan.gamma, plan.weight)
        xi = np.asarray(plan.coefficients, float) / self._c_scale
        return np.asarray(self._report(xi, p)[1], float)

    def reference(self, plan: Plan, tau: float) -> PlannedReference:
        """The plan's reference ``tau`` seconds after its re-plan (numbers)."""
        return PlannedReference(
            self.task, np.asarray(plan.coefficients, float), self.settings.horizon, tau
        )

    def violation_dense(self, plan: Plan, substeps: int = 4) -> float:
        """Largest scaled violation of ``plan`` on a ``substeps``-times denser grid, in floats.

        Independent of the NLP's graph: the rollout is re-run numerically and the
        vortices are chosen by ``PathGeometry.relevant_vortices`` at each point.
        """
        st, dyn, geo = self.settings, self.dynamics, self.geometry
        c = np.asarray(plan.coefficients, float)
        y, v = plan.y0, plan.ydot0
        worst = 0.0
        for k in range(st.n_holds):
            tau = k * st.hold
            phi = plan.phi0 + self.omega * tau
            a = float(
                feedback_linearising_alpha(
                    phi, y, v, PlannedReference(self.task, c, st.horizon, tau), dyn
                )
            )
            for j in range(substeps):
                if k == 0 and j == 0:
                    fams = node_constraints(geo, phi, y, a)
                    worst = max(
                        [worst] + [-g / self.scales[f] for f, g in fams if f.startswith("alpha")]
                    )
                    continue
                dt = j * st.hold / substeps
                yj, _ = cross_stream_step(y, v, a, dt, dyn)
                for fam, g in node_constraints(geo, phi + self.omega * dt, yj, a):
                    worst = max(worst, -g / self.scales[fam])
            y, v = cross_stream_step(y, v, a, st.hold, dyn)
        return float(worst)
