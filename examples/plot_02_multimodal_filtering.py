"""
Grid vs UKF vs particle filter on a multimodal benchmark
========================================================

The univariate non-stationary growth model (Gordon, Salmond & Smith 1993;
Kitagawa 1996), the classic test of nonlinear filters,

.. math::

    x_{k+1} = \\frac{x_k}{2} + \\frac{25 x_k}{1 + x_k^2} + 8\\cos(1.2 k) + w_k,
    \\qquad z_k = \\frac{x_k^2}{20} + v_k,

with :math:`w_k \\sim N(0, 10)` and :math:`v_k \\sim N(0, 1)`.  Measuring
:math:`x^2` cannot tell :math:`x` from :math:`-x`, so the posterior is often
bimodal.  The workbench's grid Bayesian filter, particle filter and UKF
run on one :class:`~workbench.estimation.StateSpaceModel` from one prior,
each built by :func:`~workbench.estimation.make_estimator`; the reference is
a point-mass filter on a 2001-node grid written out below with numpy only
(the Chapman–Kolmogorov integral as a dense matrix).  The grid and particle
filters must track the reference posterior; the Gaussian UKF cannot
represent two modes, and the check says so.
"""

import sys

import matplotlib.pyplot as plt
import numpy as np

from workbench.estimation import GaussianPrior, StateSpaceModel, make_estimator

Q, R, K = 10.0, 1.0, 60  # process and measurement noise variances, steps
P0 = 5.0  # prior x_0 ~ N(0, 5)


def drift(x, k):
    return 0.5 * x + 25.0 * x / (1.0 + x * x) + 8.0 * np.cos(1.2 * k)


# %%
# The model, vectorised over rows; the input ``u`` is the step index k
# ---------------------------------------------------------------------
model = StateSpaceModel(
    state_names=("x",),
    periods=(None,),
    transition=lambda x, u, dt: drift(x, u),
    measurement=lambda x, u: x * x / 20.0,
    R=np.array([[R]]),
    diffusion=np.array([Q]),
)  # Q = diffusion * dt with dt = 1

rng = np.random.default_rng(7)
x_true = np.empty(K)
x = rng.normal(0.0, np.sqrt(P0))
for k in range(K):
    x = drift(x, k) + rng.normal(0.0, np.sqrt(Q))
    x_true[k] = x
z = x_true**2 / 20.0 + rng.normal(0.0, np.sqrt(R), K)

# %%
# Independent reference: a fine point-mass filter
# -----------------------------------------------
nodes = np.linspace(-40.0, 40.0, 2001)
dx = nodes[1] - nodes[0]
p_ref = np.exp(-0.5 * nodes**2 / P0)
p_ref /= p_ref.sum()
ref_mean, ref_sd, ref_density = np.empty(K), np.empty(K), []
for k in range(K):
    kernel = np.exp(-0.5 * (nodes[:, None] - drift(nodes, k)[None, :]) ** 2 / Q)
    p_ref = kernel @ p_ref
    p_ref *= np.exp(-0.5 * (z[k] - nodes**2 / 20.0) ** 2 / R)
    p_ref /= p_ref.sum()
    ref_mean[k] = nodes @ p_ref
    ref_sd[k] = np.sqrt((nodes - ref_mean[k]) ** 2 @ p_ref)
    ref_density.append(p_ref / dx)

# %%
# The three workbench filters: one factory, one model, one prior
# --------------------------------------------------------------
prior = GaussianPrior([0.0], [[P0]])
common = dict(rng=rng, grid_size=(400,), grid_bounds=([-40.0], [40.0]), n_particles=5000)
grid = make_estimator("grid", model, prior, **common)
pf = make_estimator("particle", model, prior, **common)
ukf = make_estimator("ukf", model, prior, **common)
filters = {"grid": grid, "particle": pf, "UKF": ukf}
means = {name: np.empty(K) for name in filters}
for k in range(K):
    for name, f in filters.items():
        f.predict(k, 1.0)
        f.update(np.array([z[k]]))
        means[name][k] = f.estimate().mean[0]
grid_density = grid.posterior() / grid.axes[0].spacing

# %%
# Checks against the reference
# ----------------------------
# The error of each filter's posterior mean, in reference posterior standard
# deviations, averaged over the run; and the grid's final density against
# the reference density (total-variation distance).
score = {name: float(np.mean(np.abs(m - ref_mean) / ref_sd)) for name, m in means.items()}
tv = 0.5 * np.sum(np.abs(np.interp(nodes, grid.nodes(0), grid_density) - ref_density[-1])) * dx
checks = [
    ("grid mean error < 0.05 sd", score["grid"], score["grid"] < 0.05),
    ("particle mean error < 0.15 sd (Monte Carlo)", score["particle"], score["particle"] < 0.15),
    ("grid final density TV distance < 0.05", tv, tv < 0.05),
    (
        "UKF misses the second mode: error > 5x the grid's",
        score["UKF"],
        score["UKF"] > 5 * score["grid"],
    ),
]
for label, value, ok in checks:
    print(f"{'ok  ' if ok else 'FAIL'} {label}: {value:.4f}")

# %%
# Posterior means and the final density
# -------------------------------------
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
ax1.plot(x_true, "k.", label="truth")
ax1.plot(ref_mean, "k-", lw=2, label="point-mass reference")
for name, style in (("grid", "C0--"), ("particle", "C1:"), ("UKF", "C3-")):
    ax1.plot(means[name], style, label=name)
ax1.set(xlabel="step k", ylabel="posterior mean of x")
ax1.legend(fontsize=8)
ax2.plot(nodes, ref_density[-1], "k-", lw=2, label="reference")
ax2.plot(grid.nodes(0), grid_density, "C0--", label="grid filter")
ax2.hist(
    pf.x[:, 0], bins=80, density=True, weights=pf.weights, alpha=0.4, color="C1", label="particles"
)
ax2.axvline(x_true[-1], color="k", ls=":", label="truth")
ax2.set(xlabel="x", ylabel=f"posterior density at k = {K - 1}", xlim=(-30, 30))
ax2.legend(fontsize=8)

if not all(ok for *_, ok in checks):
    sys.exit("a check failed")
print("all checks passed")
plt.show()
