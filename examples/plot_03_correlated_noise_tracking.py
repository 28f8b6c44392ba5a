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
the reference.  The correlated noise goes into the model as it is:
:class:`~workbench.estimation.LinearGaussianSystem` takes the continuous
intensity :math:`Q_c` and discretises it exactly (Van Loan), and every
estimator is built by :func:`~workbench.estimation.make_estimator` from one
Gaussian prior.
"""

import sys

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg

from workbench.estimation import (
    GaussianPrior,
    LinearGaussianSystem,
    kalman_reference,
    make_estimator,
)

omega, zeta, dt, K = 1.2, 0.15, 0.1, 120
A = np.array([[0.0, 1.0], [-(omega**2), -2 * zeta * omega]])
H = np.array([[1.0, 0.0]])
Qc = np.array([[0.02, 0.03], [0.03, 0.08]])  # correlation 0.75
R = np.array([[0.05]])
m0, P0 = np.array([1.0, 0.0]), np.diag([0.1, 0.1])

system = LinearGaussianSystem(A=A, B=np.zeros((2, 1)), H=H, R=R, Qc=Qc)
model = system.model()

# %%
# Exact discretisation of the correlated noise (Van Loan 1978, numpy only)
# ------------------------------------------------------------------------
F = scipy.linalg.expm(A * dt)
E = scipy.linalg.expm(np.block([[-A, Qc], [np.zeros((2, 2)), A.T]]) * dt)
Qd = F @ E[:2, 2:]  # = int_0^dt expm(A s) Qc expm(A s)^T ds

# %%
# Truth and measurements
# ----------------------
rng = np.random.default_rng(3)
Lq = np.linalg.cholesky(Qd)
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
    m, P = F @ m, F @ P @ F.T + Qd
    S = H @ P @ H.T + R
    gain = P @ H.T @ np.linalg.inv(S)
    m, P = m + gain @ (z[k] - H @ m), (np.eye(2) - gain @ H) @ P
    kf_mean[k], kf_cov[k] = m, P

# %%
# The workbench's estimators: one factory, one model, one prior
# -------------------------------------------------------------
prior = GaussianPrior(m0, P0)
box = 5.0 * np.sqrt(np.diag(scipy.linalg.solve_continuous_lyapunov(A, -Qc)))  # stationary sd
bounds = (np.minimum(m0, 0) - box, np.maximum(m0, 0) + box)
common = dict(rng=rng, grid_size=(150, 150), grid_bounds=bounds, n_particles=4000)
filters = {
    name: make_estimator(name, model, prior, **common) for name in ("ukf", "grid", "particle")
}
est = {name: np.empty((K, 2)) for name in filters}
est_cov = {name: np.empty((K, 2, 2)) for name in filters}
for k in range(K):
    for name, f in filters.items():
        f.predict(np.zeros(1), dt)
        f.update(z[k])
        e = f.estimate()
        est[name][k], est_cov[name][k] = e.mean, e.cov
wb_mean, _ = kalman_reference(system, m0, P0, np.zeros((K, 1)), z, dt)

# %%
# Checks: every estimator against the exact Kalman posterior
# ----------------------------------------------------------
# Errors are in posterior standard deviations of the reference, worst over
# the run (the particle filter's over its mean, Monte Carlo error ~ 1/sqrt(N)).
sd = np.sqrt(np.einsum("kii->ki", kf_cov))


def worst(mean):
    return float(np.max(np.abs(mean - kf_mean) / sd))


checks = [
    ("workbench kalman_reference (Qc) == numpy Kalman (Van Loan Q)", worst(wb_mean), 1e-8),
    ("UKF (exact on a linear model)", worst(est["ukf"]), 1e-6),
    (
        "UKF covariance, relative",
        float(np.max(np.abs(est_cov["ukf"] - kf_cov) / np.abs(kf_cov).max())),
        1e-6,
    ),
    (
        "grid filter (150 x 150 nodes), mean over the run",
        float(np.mean(np.abs(est["grid"] - kf_mean) / sd)),
        0.005,
    ),
    ("grid filter, worst step", worst(est["grid"]), 0.02),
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
    for name, style in (("ukf", "C0--"), ("grid", "C1:"), ("particle", "C2-.")):
        ax.plot(t, est[name][:, i], style, label=name)
    ax.set(xlabel="t [s]", ylabel=label)
axes[0].legend(fontsize=8, ncol=2)

if any(value > tol for _, value, tol in checks):
    sys.exit("a check failed")
print("all checks passed")
plt.show()
