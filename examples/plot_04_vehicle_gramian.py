"""
Observability gramian of a vehicle and its unobservable direction
=================================================================

A unicycle vehicle at :math:`(x, y)` with heading :math:`\\theta`, known
speed :math:`v` and turn rate :math:`\\omega`, measures only its range to a
beacon at the origin:

.. math::

    \\dot x = v\\cos\\theta, \\quad \\dot y = v\\sin\\theta, \\quad
    \\dot\\theta = \\omega, \\qquad r = \\sqrt{x^2 + y^2}.

Rotating the whole configuration about the beacon changes nothing the
range sensor sees, so the direction :math:`(-y_0, x_0, 1)` of the initial
state is unobservable however long we watch.  We compute the local gramian
exactly (CVODES sensitivities) and empirically (Eq. 5.28, central
differences), check both against an independent scipy ``solve_ivp``
finite-difference gramian, and read the unobservable direction from
:func:`~workbench.observability.observability_indices`.
"""

import sys

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
from scipy.integrate import solve_ivp

from workbench.observability import empirical_gramian, exact_gramian, observability_indices

x0 = np.array([2.0, 1.0, 0.3])
u = np.array([1.0, 0.4])  # v [m/s], omega [rad/s]
tau = 3.0

s = ca.SX.sym("s", 3)
a = ca.SX.sym("u", 2)
f = ca.Function(
    "unicycle",
    [s, a],
    [ca.vertcat(a[0] * ca.cos(s[2]), a[0] * ca.sin(s[2]), a[1])],
    ["x", "u"],
    ["xdot"],
)
h = ca.Function("range", [s, a], [ca.sqrt(s[0] ** 2 + s[1] ** 2)], ["x", "u"], ["y"])

# %%
# Exact and empirical gramians
# ----------------------------
W_exact = exact_gramian(f, h, x0, tau, u=u)
W_emp = empirical_gramian(f, h, x0, tau, u=u, eps=1e-3)


# %%
# Independent reference: scipy's integrator and central differences
# ------------------------------------------------------------------
def range_history(start, t):
    sol = solve_ivp(
        lambda _, z: [u[0] * np.cos(z[2]), u[0] * np.sin(z[2]), u[1]],
        (0.0, tau),
        start,
        t_eval=t,
        rtol=1e-12,
        atol=1e-12,
    )
    return np.hypot(sol.y[0], sol.y[1])


t = np.linspace(0.0, tau, 3001)
eps = 1e-5
dy = np.stack(
    [
        (range_history(x0 + eps * e, t) - range_history(x0 - eps * e, t)) / (2 * eps)
        for e in np.eye(3)
    ]
)
W_ref = np.trapezoid(dy[:, None, :] * dy[None, :, :], t, axis=2)

# %%
# The unobservable direction
# --------------------------
ind = observability_indices(W_exact)
null = (
    ind.unobservable_directions[:, 0] if ind.unobservable_directions.size else ind.weakest_direction
)
rotation = np.array([-x0[1], x0[0], 1.0]) / np.linalg.norm([-x0[1], x0[0], 1.0])
alignment = abs(float(null @ rotation))
print("singular values:", np.array2string(ind.singular_values, precision=4))
print(
    "status:",
    ind.status,
    "| rank",
    ind.rank,
    "| weakest direction",
    np.array2string(ind.weakest_direction, precision=4),
)

scale = np.abs(W_ref).max()
checks = [
    ("exact vs scipy reference (relative)", np.abs(W_exact - W_ref).max() / scale, 1e-5),
    ("empirical vs exact (relative, O(eps^2))", np.abs(W_emp - W_exact).max() / scale, 1e-5),
    ("rank 2 of 3", abs(ind.rank - 2), 0),
    ("null vector = rotation about the beacon, 1 - |cos|", 1.0 - alignment, 1e-8),
    ("W @ rotation ~ 0 (relative)", np.linalg.norm(W_exact @ rotation) / scale, 1e-8),
]
for label, value, tol in checks:
    print(f"{'ok  ' if value <= tol else 'FAIL'} {label}: {value:.3g} (tolerance {tol:g})")

# %%
# What the sensor cannot see
# --------------------------
# The true path and the path started from the initial state rotated by 0.3
# rad about the beacon: different trajectories, identical range histories.
c, s_ = np.cos(0.3), np.sin(0.3)
rotated = np.array([c * x0[0] - s_ * x0[1], s_ * x0[0] + c * x0[1], x0[2] + 0.3])
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
for start, label in ((x0, "initial state"), (rotated, "rotated about the beacon")):
    sol = solve_ivp(
        lambda _, z: [u[0] * np.cos(z[2]), u[0] * np.sin(z[2]), u[1]],
        (0.0, tau),
        start,
        t_eval=t,
        rtol=1e-10,
        atol=1e-10,
    )
    ax1.plot(sol.y[0], sol.y[1], label=label)
    ax2.plot(t, np.hypot(sol.y[0], sol.y[1]), label=label, lw=3 if start is x0 else 1)
ax1.plot(0, 0, "k*", ms=12, label="beacon")
ax1.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
ax1.legend(fontsize=8)
ax2.set(xlabel="t [s]", ylabel="measured range [m]")

if any(value > tol for _, value, tol in checks):
    sys.exit("a check failed")
print("all checks passed")
plt.show()
