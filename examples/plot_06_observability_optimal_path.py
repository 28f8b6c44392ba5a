"""
An observability-optimal path for your own model, by IPOPT
==========================================================

Bearing-only localisation: a vehicle moving at known speed :math:`v` with a
heading :math:`\\psi(t)` it chooses measures only the bearing to a beacon at
the origin,

.. math::

    \\dot x = v\\cos\\psi, \\quad \\dot y = v\\sin\\psi, \\qquad
    \\beta = \\operatorname{atan2}(-y, -x) + \\eta, \\quad \\eta \\sim N(0, \\sigma^2).

Heading straight at the beacon, the range never shows in the bearings (the
gramian is singular); the vehicle has to manoeuvre.  As for the foil of
§5.4, the state transition is the identity (the dynamics does not depend on
the state), so the gramian of the bearings sampled at :math:`f_s` is an
CasADi function of the heading profile,
:math:`W = f_s^{-1} \\sum_k H_x(x_k)^T H_x(x_k) / \\sigma^2`
(:class:`~workbench.observability.HorizonGramian`), and IPOPT
maximises its smallest eigenvalue (the epigraph form of §5.4) under a turn
rate limit and a stand-off distance.  The optimum is checked with the
workbench's CVODES gramian of the same model and against every path of a
brute-force family (straight lines and arcs).
"""

import sys

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from workbench.observability import (
    HorizonGramian,
    exact_gramian,
    observability_indices,
    sampled_rule,
)

v, sigma, fs, tau = 1.0, 0.01, 4.0, 10.0  # m/s, rad, Hz, s
N = int(fs * tau)  # samples = heading hold intervals
dt = 1.0 / fs
start = np.array([8.0, 0.0])  # m, beacon at the origin
max_turn = np.radians(20.0)  # per sample interval
r_min = 3.0  # stand-off, m

# %%
# The model as CasADi Functions (used by the optimiser and the checker)
# ---------------------------------------------------------------------
x = ca.SX.sym("x", 2)
psi = ca.SX.sym("psi", 1)
dynamics = ca.Function(
    "vehicle", [x, psi], [v * ca.vertcat(ca.cos(psi), ca.sin(psi))], ["x", "u"], ["xdot"]
)
bearing = ca.Function("bearing", [x, psi], [ca.atan2(-x[1], -x[0])], ["x", "u"], ["y"])

# %%
# The sampled gramian as a symbolic function of the headings
# -----------------------------------------------------------
# :class:`~workbench.observability.HorizonGramian` builds ``W(x0, p)`` once for
# any ``f(x, u)``, ``h(x, u)``; with no ``path`` the parameters ``p`` are the
# held inputs themselves (one heading per sample interval), and
# ``gramian_function`` is differentiable, so it goes straight into the NLP.
horizon = HorizonGramian(dynamics, bearing, sampled_rule(tau, fs), output_scale=[sigma])
headings = ca.MX.sym("psi", N)
t_lam = ca.MX.sym("t")
W = horizon.gramian_function(start, headings)
gramian = ca.Function("gramian", [headings], [W])
pos, g_dist = ca.MX(start), []
for k in range(N):  # positions at the samples, for the stand-off constraint
    g_dist.append(ca.sumsqr(pos))
    pos = pos + dt * v * ca.vertcat(ca.cos(headings[k]), ca.sin(headings[k]))
scale = 1e-3  # W / scale is O(1) at the start
# maximise t subject to W/scale - t I positive semidefinite (2 x 2: trace and determinant)
M = W / scale - t_lam * ca.DM.eye(2)
g = ca.vertcat(M[0, 0] + M[1, 1], M[0, 0] * M[1, 1] - M[0, 1] ** 2, ca.diff(headings), *g_dist)
nlp = {"x": ca.vertcat(headings, t_lam), "f": -t_lam, "g": g}
solver = ca.nlpsol(
    "path",
    "ipopt",
    nlp,
    {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-9},
)
lbg = np.concatenate([[0.0, 0.0], -max_turn * np.ones(N - 1), r_min**2 * np.ones(N)])
ubg = np.concatenate([[np.inf, np.inf], max_turn * np.ones(N - 1), np.inf * np.ones(N)])
guess = np.pi + 0.5 * np.sin(np.linspace(0, np.pi, N))  # a gentle weave towards the beacon
sol = solver(x0=np.concatenate([guess, [0.0]]), lbg=lbg, ubg=ubg)
status = solver.stats()["return_status"]
psi_opt = np.array(sol["x"][:N]).ravel()

# %%
# Checks
# ------
W_opt = np.array(gramian(psi_opt))
W_cvodes = exact_gramian(
    dynamics, bearing, start, tau, u=psi_opt[:, None], sample_rate=fs, output_scale=[sigma]
)
lam_opt = observability_indices(W_opt).singular_values.min()


def lam_min(headings_):
    return float(np.linalg.eigvalsh(np.array(gramian(headings_))).min())


def feasible(headings_):
    p = (
        start
        + np.vstack([[0, 0], np.cumsum(dt * v * np.c_[np.cos(headings_), np.sin(headings_)], 0)])[
            :-1
        ]
    )
    return np.all(np.abs(np.diff(headings_)) <= max_turn + 1e-6) and np.all(
        np.hypot(*p.T) >= r_min - 1e-6
    )


family = [np.full(N, np.pi + a) for a in np.linspace(-1.2, 1.2, 25)]  # straight lines
family += [
    np.pi + a + w * np.arange(N)
    for a in np.linspace(-1.0, 1.0, 11)
    for w in np.linspace(-max_turn, max_turn, 11)
]  # arcs
best_family = max(lam_min(h) for h in family if feasible(h))
straight = lam_min(np.zeros(N))  # straight away from the beacon

checks = [
    ("IPOPT converged", status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"), status),
    ("optimal path feasible (turn rate, stand-off)", feasible(psi_opt), ""),
    (
        "HorizonGramian (RK4, symbolic) = CVODES exact_gramian (relative)",
        np.abs(W_opt - W_cvodes).max() / np.abs(W_cvodes).max() < 1e-8,
        f"{np.abs(W_opt - W_cvodes).max() / np.abs(W_cvodes).max():.2e}",
    ),
    (
        "epigraph t = lambda_min(W)",
        abs(float(sol["x"][N]) * scale - lam_opt) < 1e-6 * lam_opt,
        f"{float(sol['x'][N]) * scale:.6g} vs {lam_opt:.6g}",
    ),
    (
        "optimum beats every line and arc",
        lam_opt > best_family,
        f"{lam_opt:.4g} vs best of family {best_family:.4g}",
    ),
    (
        "straight along the line of sight: range unobservable",
        straight < 1e-9 * lam_opt,
        f"{straight:.2e}",
    ),
]
for label, ok, detail in checks:
    print(f"{'ok  ' if ok else 'FAIL'} {label}: {detail}")

# %%
# The path and its information
# ----------------------------
p_opt = start + np.vstack([[0, 0], np.cumsum(dt * v * np.c_[np.cos(psi_opt), np.sin(psi_opt)], 0)])
fig, ax = plt.subplots(figsize=(6, 4.5), layout="constrained")
ax.add_patch(plt.Circle((0, 0), r_min, color="0.9", label="stand-off"))
ax.plot(*p_opt.T, "C0.-", label=rf"optimal: $\lambda_{{min}}$ = {lam_opt:.3g}")
ax.plot([start[0], start[0] + v * tau], [0, 0], "k--", label="along the line of sight: singular")
ax.plot(0, 0, "k*", ms=12, label="beacon")
ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
ax.legend(fontsize=8, loc="upper left")

if not all(ok for _, ok, _ in checks):
    sys.exit("a check failed")
print("all checks passed")
plt.show()
