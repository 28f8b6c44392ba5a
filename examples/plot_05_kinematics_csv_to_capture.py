"""
Your kinematics CSV → fitted densities → probability of capture and the optimal pursuit angle
==============================================================================================

The probabilistic analytical model of ch. 3 from a researcher's own
pursuit recordings.  A CSV with one row per video frame
(``trial_id,t,x_p,y_p,x_t,y_t``, the format of ``docs/pam_csv_format.md``)
is read and checked; each trial's pursuit angle :math:`\\delta^*` of the
deviated pure pursuit Eq. (3.1) is fitted by IPOPT; the von Mises and
bivariate lognormal densities of Table 3.1 are fitted to the results; and
the fitted model gives the probability of capture within a horizon
(quadrature, checked against Monte Carlo) and the pursuit angle that
minimises the expected time to capture (IPOPT on exact derivatives,
checked against a brute-force scan).

Here the CSV is written first from trials drawn with known pursuit angles,
so the fits can be checked against the truth; replace ``csv_path`` by your
own file.
"""

import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from workbench.pam import (
    BivariateLognormal,
    BluefishModel,
    DPPFitSettings,
    VonMises,
    capture_statistics,
    fit_bivariate_lognormal,
    fit_dpp_trial,
    fit_von_mises,
    kinematics,
    monte_carlo_capture,
    optimal_mean_pursuit_angle,
    read_trials_csv,
    synthetic_trials,
    write_trials_csv,
)

rng = np.random.default_rng(11)
failures = []


def check(label, ok, detail):
    print(f"{'ok  ' if ok else 'FAIL'} {label}: {detail}")
    if not ok:
        failures.append(label)


# %%
# A kinematics CSV (stand-in for your recordings)
# -----------------------------------------------
true_delta = VonMises(0.0720, 73.8049)  # Table 3.1
true_speeds = BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147)))
trials, truth = synthetic_trials(12, delta=true_delta, speeds=true_speeds, k=5.0, rng=rng)
csv_path = Path(tempfile.mkdtemp()) / "my_trials.csv"
write_trials_csv(csv_path, trials)

# %%
# Read, fit delta* per trial (Eq. 3.1), fit the densities (Table 3.1)
# -------------------------------------------------------------------
recorded = read_trials_csv(csv_path)
check(
    "CSV round trip",
    all(
        np.array_equal(a.x_p, b.x_p) and np.array_equal(a.t, b.t) for a, b in zip(trials, recorded)
    ),
    f"{len(recorded)} trials",
)
fits = [fit_dpp_trial(tr, DPPFitSettings(k=5.0)) for tr in recorded]
converged = [f for f in fits if f.success]
err = np.abs(np.array([f.delta_star for f in fits]) - truth["delta_star"])
check(
    "every delta* fit converged (IPOPT)",
    len(converged) == len(fits),
    f"{len(converged)}/{len(fits)}",
)
check(
    "fitted delta* = drawn delta* (noise-free trials)",
    err.max() < 1e-3,
    f"max error {err.max():.2e} rad",
)
kin = [kinematics(tr) for tr in recorded]
delta = fit_von_mises([f.delta_star for f in converged])
speeds = fit_bivariate_lognormal(
    np.concatenate([k.v_p for k in kin]), np.concatenate([k.v_t for k in kin])
)
model = BluefishModel(delta, speeds, r0=1.0, theta0=np.pi / 2)
print(
    f"fitted: mu_delta = {delta.mu:.4f} rad, kappa = {delta.kappa:.1f}; "
    f"E[v_p, v_t] = {np.array2string(speeds.mean(), precision=3)} m/s"
)

# %%
# Probability of capture within t_max: quadrature vs Monte Carlo
# --------------------------------------------------------------
t_max = 3.0
stats = capture_statistics(model, t_max)
mc = monte_carlo_capture(model, t_max, 200_000, rng)
check(
    "P(capture, T_c <= t_max): quadrature vs Monte Carlo (4 SE)",
    abs(stats.p_within - mc.p_within) <= 4 * mc.p_within_se,
    f"{stats.p_within:.4f} vs {mc.p_within:.4f} ± {mc.p_within_se:.4f}",
)
check(
    "E[T_c | capture within t_max]: quadrature vs Monte Carlo (4 SE)",
    abs(stats.expected - mc.expected) <= 4 * mc.expected_se,
    f"{stats.expected:.4f} s vs {mc.expected:.4f} ± {mc.expected_se:.4f} s",
)

# %%
# The pursuit angle minimising E[T_c]: IPOPT vs a brute-force scan
# ----------------------------------------------------------------
opt = optimal_mean_pursuit_angle(model, t_max)
scan = np.linspace(opt.x - 0.3, opt.x + 0.3, 61)
expected = np.array([capture_statistics(model.with_mu_delta(m), t_max).expected for m in scan])
i = int(np.argmin(expected))
c2, c1, _ = np.polyfit(
    scan[i - 2 : i + 3], expected[i - 2 : i + 3], 2
)  # parabola through the minimum
check("IPOPT converged", opt.success, f"{opt.status}, |dE/dmu| = {abs(opt.grad):.1e}")
check(
    "IPOPT optimum = scan minimum (parabola through 5 points)",
    abs(opt.x - (-c1 / (2 * c2))) < 1e-3,
    f"{opt.x:.5f} vs {-c1 / (2 * c2):.5f} rad",
)
check(
    "no scanned angle beats the optimum",
    expected.min() >= opt.fun - 1e-9,
    f"min scanned {expected.min():.6f} s >= {opt.fun:.6f} s",
)

# %%
# Fitted densities and the expected time to capture against the angle
# --------------------------------------------------------------------
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5), layout="constrained")
grid = np.linspace(-0.4, 0.5, 300)
ax1.hist([f.delta_star for f in converged], bins=8, density=True, alpha=0.5, label="fitted δ*")
ax1.plot(grid, delta.pdf(grid), "C0-", label="von Mises fit")
ax1.plot(grid, true_delta.pdf(grid), "k--", label="Table 3.1 (drawn from)")
ax1.set(xlabel="pursuit angle δ* [rad]", ylabel="density")
ax1.legend(fontsize=8)
ax2.plot(scan, expected, "k-", label="scan")
ax2.plot(opt.x, opt.fun, "C3o", label="IPOPT optimum")
ax2.set(xlabel=r"mean pursuit angle $\mu_\delta$ [rad]", ylabel=f"E[T_c | T_c ≤ {t_max:g} s] [s]")
ax2.legend(fontsize=8)

if failures:
    sys.exit(f"{len(failures)} check(s) failed: {failures}")
print("all checks passed")
plt.show()
