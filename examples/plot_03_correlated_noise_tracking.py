"""
Linear-Gaussian tracking with correlated process noise, against Kalman
======================================================================

A damped oscillator (position :math:`p`, velocity :math:`v`) is tracked from
noisy position measurements while its process noise is *correlated*
between the two states,

.. math::

    \\dot x = A x + w, \\quad A = \\begin{pmatrix} 0 & 1 \\\\ -\\omega^2 & -2\\zeta\\omega
    \\end{pmatrix}, \\quad \\operatorname{cov}(w\\,dt) = Q_c\\,dt, \\quad
    Q_c = \\begin{pmatrix} 0.02 & 0.03 \\\\ 0.03 & 0.08 \\end{pmatrix}, \\qquad
    z = p + v_k .

On a linear-Gaussian problem the Kalman filter is exact, so every
estimator must reproduce it: here a Kalman filter written out with numpy is
the reference.  The workbench's state-space models take the process noise
as a diagonal diffusion rate, so the correlated noise enters through the
whitening :math:`x = L\\xi` with :math:`Q_c = L D L^T` (:math:`L` unit lower
triangular, :math:`D` diagonal): the filters run on :math:`\\xi`, whose
noise is :math:`N(0, D\\,dt)`, and their estimates map back exactly.
"""

import sys

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg

from workbench.estimation import (
    GridAxis,
    GridBayesFilter,
    LinearGaussianSystem,
    ParticleFilter,
    ParticleOptions,
    UnscentedFilter,
    kalman_reference,
)

omega, zeta, dt, K = 1.2, 0.15, 0.1, 120
A = np.array([[0.0, 1.0], [-(omega**2), -2 * zeta * omega]])
H = np.array([[1.0, 0.0]])
Qc = np.array([[0.02, 0.03], [0.03, 0.08]])  # correlation 0.75
R = np.array([[0.05]])
m0, P0 = np.array([1.0, 0.0]), np.diag([0.1, 0.1])

# %%
# Whitening the process noise: Q_c = L D L^T
# ------------------------------------------
lu, d, perm = scipy.linalg.ldl(Qc, lower=True)
L, D = lu[perm], np.diag(d)[perm]  # unit lower triangular L, diagonal D
Linv = np.linalg.inv(L)
assert np.allclose(L @ np.diag(D) @ L.T, Qc)
system = LinearGaussianSystem(A=Linv @ A @ L, B=np.zeros((2, 1)), H=H @ L, R=R, q=D)
model = system.model()

# %%
# Truth and measurements, simulated in the original coordinates
# -------------------------------------------------------------
rng = np.random.default_rng(3)
F = scipy.linalg.expm(A * dt)
Lq = np.linalg.cholesky(Qc * dt)
x = m0 + np.linalg.cholesky(P0) @ rng.standard_normal(2)
truth, z = np.empty((K, 2)), np.empty((K, 1))
for k in range(K):
    x = F @ x + Lq @ rng.standard_normal(2)
    truth[k] = x
    z[k] = H @ x + np.sqrt(R[0, 0]) * rng.standard_normal(1)

# %%
# Reference: the Kalman filter with the full correlated Q (numpy only)
# --------------------------------------------------------------------
kf_mean, kf_cov = np.empty((K, 2)), np.empty((K, 2, 2))
m, P = m0.copy(), P0.copy()
for k in range(K):
    m, P = F @ m, F @ P @ F.T + Qc * dt
    S = H @ P @ H.T + R
    gain = P @ H.T @ np.linalg.inv(S)
    m, P = m + gain @ (z[k] - H @ m), (np.eye(2) - gain @ H) @ P
    kf_mean[k], kf_cov[k] = m, P

# %%
# The workbench's estimators on the whitened model
# ------------------------------------------------
xi0, Pxi0 = Linv @ m0, Linv @ P0 @ Linv.T
box = 5.0 * np.sqrt(np.diag(Linv @ scipy.linalg.solve_continuous_lyapunov(A, -Qc) @ Linv.T))
lo, hi = np.minimum(xi0, 0) - box, np.maximum(xi0, 0) + box
grid = GridBayesFilter(
    model, [GridAxis("x0", lo[0], hi[0], 150), GridAxis("x1", lo[1], hi[1], 150)], gate_sigma=None
)
pts = grid.points() - xi0
grid.set_log_prior((-0.5 * np.sum(pts @ np.linalg.inv(Pxi0) * pts, axis=1)).reshape(grid.shape))
ukf = UnscentedFilter(model, xi0, Pxi0, gate_sigma=None)
pf = ParticleFilter(
    model,
    xi0 + rng.standard_normal((4000, 2)) @ np.linalg.cholesky(Pxi0).T,
    rng,
    ParticleOptions(n_particles=4000),
    gate_sigma=None,
)
filters = {"UKF": ukf, "grid": grid, "particle": pf}
est = {name: np.empty((K, 2)) for name in filters}
est_cov = {name: np.empty((K, 2, 2)) for name in filters}
for k in range(K):
    for name, f in filters.items():
        f.predict(np.zeros(1), dt)
        f.update(z[k])
        e = f.estimate()
        est[name][k], est_cov[name][k] = L @ e.mean, L @ e.cov @ L.T
wb_mean, _ = kalman_reference(system, xi0, Pxi0, np.zeros((K, 1)), z, dt)

# %%
# Checks: every estimator against the exact Kalman posterior
# ----------------------------------------------------------
# Errors are in posterior standard deviations of the reference, worst over
# the run (the particle filter's over its mean, Monte Carlo error ~ 1/sqrt(N)).
sd = np.sqrt(np.einsum("kii->ki", kf_cov))


def worst(mean):
    return float(np.max(np.abs(mean - kf_mean) / sd))


checks = [
    ("whitened workbench Kalman == correlated-Q Kalman", worst(wb_mean @ L.T), 1e-8),
    ("UKF (exact on a linear model)", worst(est["UKF"]), 1e-6),
    (
        "UKF covariance, relative",
        float(np.max(np.abs(est_cov["UKF"] - kf_cov) / np.abs(kf_cov).max())),
        1e-6,
    ),
    (
        "grid filter (150 x 150 nodes), mean over the run",
        float(np.mean(np.abs(est["grid"] - kf_mean) / sd)),
        0.05,
    ),
    ("grid filter, worst step", worst(est["grid"]), 0.15),
    (
        "particle filter, mean over the run",
        float(np.mean(np.abs(est["particle"] - kf_mean) / sd)),
        0.1,
    ),
]
for label, value, tol in checks:
    print(f"{'ok  ' if value <= tol else 'FAIL'} {label}: {value:.3g} (tolerance {tol:g})")

# %%
# Position and velocity estimates with the Kalman 2-sigma band
# ------------------------------------------------------------
t = dt * np.arange(1, K + 1)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), layout="constrained")
for i, (ax, label) in enumerate(zip(axes, ("position p", "velocity v"))):
    ax.fill_between(
        t,
        kf_mean[:, i] - 2 * sd[:, i],
        kf_mean[:, i] + 2 * sd[:, i],
        color="0.85",
        label="Kalman ±2σ",
    )
    ax.plot(t, truth[:, i], "k.", ms=3, label="truth")
    ax.plot(t, kf_mean[:, i], "k-", label="Kalman")
    for name, style in (("UKF", "C0--"), ("grid", "C1:"), ("particle", "C2-.")):
        ax.plot(t, est[name][:, i], style, label=name)
    ax.set(xlabel="t [s]", ylabel=label)
axes[0].legend(fontsize=8, ncol=2)

if any(value > tol for _, value, tol in checks):
    sys.exit("a check failed")
print("all checks passed")
plt.show()
