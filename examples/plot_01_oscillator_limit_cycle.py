"""
Limit cycle, Floquet multipliers and continuation of a textbook oscillator
==========================================================================

The Stuart–Landau oscillator (the normal form of a supercritical Hopf
bifurcation) written in Cartesian coordinates,

.. math::

    \\dot x = \\mu x - \\omega y - (x^2 + y^2)(x - b y), \\qquad
    \\dot y = \\omega x + \\mu y - (x^2 + y^2)(y + b x),

has, for :math:`\\mu > 0`, the circular limit cycle :math:`r = \\sqrt{\\mu}`
with period :math:`T = 2\\pi / (\\omega - b\\mu)` and non-trivial Floquet
multiplier :math:`e^{-2\\mu T}` (polar form: :math:`\\dot r = \\mu r - r^3`,
:math:`\\dot\\theta = \\omega - b r^2`).  We find the cycle by Newton
shooting, read its multipliers, continue it in :math:`\\mu` towards the Hopf
point, and check every point against those closed forms.
"""

import sys

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from workbench.periodic import (
    ContinuationOptions,
    FlowMap,
    IntegratorOptions,
    ShootingOptions,
    continue_periodic_orbit,
    limit_cycle_by_shooting,
)

# %%
# The model: a CasADi Function ``f(x, p) -> xdot`` with named inputs
# ---------------------------------------------------------------------
x = ca.SX.sym("x", 2)
p = ca.SX.sym("p", 3)  # (mu, omega, b)
mu, omega, b = p[0], p[1], p[2]
r2 = x[0] ** 2 + x[1] ** 2
xdot = ca.vertcat(
    mu * x[0] - omega * x[1] - r2 * (x[0] - b * x[1]),
    omega * x[0] + mu * x[1] - r2 * (x[1] + b * x[0]),
)
rhs = ca.Function("stuart_landau", [x, p], [xdot], ["x", "p"], ["xdot"])
flow = FlowMap(rhs, IntegratorOptions(reltol=1e-11, abstol=1e-13))

params = np.array([1.0, 2.0, 0.5])  # mu = 1, omega = 2, b = 0.5


def closed_form(mu_, omega_=2.0, b_=0.5):
    """Radius, period and non-trivial multiplier of the cycle (polar form)."""
    period = 2 * np.pi / (omega_ - b_ * mu_)
    return np.sqrt(mu_), period, np.exp(-2 * mu_ * period)


failures = []


def check(label, value, reference, rtol):
    ok = abs(value - reference) <= rtol * abs(reference)
    print(f"{'ok  ' if ok else 'FAIL'} {label}: {value:.10g} vs {reference:.10g} (rtol {rtol:g})")
    if not ok:
        failures.append(label)


# %%
# Newton shooting from a rough guess
# ----------------------------------
# The guess is off the cycle (radius 1.3) and the period guess is 10 % off.
orbit = limit_cycle_by_shooting(
    flow, params, x0_guess=[1.3, 0.0], period_guess=3.6, options=ShootingOptions(tol=1e-10)
)
print(orbit.status, "-", orbit.message)
if not orbit.success:
    sys.exit(f"shooting failed: {orbit.message}")
radius, period, multiplier = closed_form(1.0)
check("radius |x0|", float(np.linalg.norm(orbit.x0)), radius, 1e-8)
check("period T", orbit.period, period, 1e-8)
fl = orbit.floquet
check("trivial multiplier", abs(fl.trivial), 1.0, 1e-7)
check("non-trivial multiplier", float(abs(fl.nontrivial[0])), multiplier, 1e-6)

# %%
# Continuation in mu towards the Hopf point
# -----------------------------------------
# Natural-parameter continuation with multiple shooting, stepping mu down
# from 1 to 0.1; every accepted point is a converged orbit.
branch = continue_periodic_orbit(
    flow,
    params,
    0,
    orbit,
    ContinuationOptions(
        method="natural", h0=-0.1, h_max=0.1, lam_min=0.1, max_points=12, n_segments=2
    ),
)
print(f"branch: {len(branch.points)} points, status {branch.status!r}")
for point in branch.points:
    r_ref, t_ref, m_ref = closed_form(point.lam)
    check(f"mu={point.lam:.2f} radius", float(np.linalg.norm(point.x0)), r_ref, 1e-7)
    check(f"mu={point.lam:.2f} period", point.period, t_ref, 1e-7)
    check(f"mu={point.lam:.2f} multiplier", float(abs(point.multipliers[1])), m_ref, 1e-5)
if len(branch.points) < 8:
    failures.append("branch too short")

# %%
# The branch against the closed forms
# -----------------------------------
lam = branch.lam
grid = np.linspace(lam.min(), lam.max(), 100)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5), layout="constrained")
ax1.plot(grid, np.sqrt(grid), "k-", label=r"$\sqrt{\mu}$")
ax1.plot(lam, [np.linalg.norm(pt.x0) for pt in branch.points], "o", label="shooting")
ax1.set(xlabel=r"$\mu$", ylabel="cycle radius")
ax1.legend()
ax2.semilogy(grid, [closed_form(m)[2] for m in grid], "k-", label=r"$e^{-2\mu T}$")
ax2.semilogy(lam, [abs(pt.multipliers[1]) for pt in branch.points], "o", label="monodromy")
ax2.set(xlabel=r"$\mu$", ylabel="non-trivial Floquet multiplier")
ax2.legend()

if failures:
    sys.exit(f"{len(failures)} check(s) failed: {failures}")
print("all checks passed")
plt.show()
