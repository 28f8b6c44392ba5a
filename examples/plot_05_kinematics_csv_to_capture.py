"""
Your kinematics CSV → fitted densities → P_CoA and the optimal pursuit angle
============================================================================

The probabilistic analytical model of ch. 3 from a researcher's own
recordings.  Both case studies start from kinematics in the CSV format of
:doc:`docs/pam_csv_format.rst </pam_csv_format>` (one row per video frame,
``trial_id,t,x_p,y_p,x_t,y_t``), read and checked by
:func:`workbench.pam.read_trials_csv`:

* **Zebrafish approaches (§3.4).**  The escape of each recorded approach
  (prey at rest, sawtooth speed profile of Fig. 3.6, rest again) is fitted by
  least squares, giving the sensing distance :math:`l`, the escape duration
  :math:`\\eta`, :math:`\\chi`, the peak prey speed and the predator speed.
  With the scored strikes (distance, success) these give the densities and
  the strike success :math:`C(s)` of Table 3.2, and the probability of
  capture on approach :math:`P_\\mathrm{CoA} = E[C(s)\\,1\\{\\underline{r} \\le
  s\\}]` (Eqs. 3.9–3.11, reduced exactly to a 2-D quadrature), checked
  against a Monte Carlo simulation of the approach kinematics.
* **Bluefish pursuits (§3.3).**  The pursuit angle :math:`\\delta^*` of the
  deviated pure pursuit Eq. (3.1) is fitted per trial by IPOPT; the von Mises
  and bivariate lognormal densities of Table 3.1 follow; the optimal pursuit
  angle is found deterministically (Eq. 3.4 at the mean speeds) and
  probabilistically (the mean angle :math:`\\mu_\\delta` minimising
  :math:`E[T_c \\mid T_c \\le t_{max}]`), each by IPOPT and each checked
  against a brute-force scan.

Here the files are first written from seeded generators with known
parameters (Tables 3.1 and 3.2), so every fit is checked against the truth;
replace the three paths by your own files.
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
    Lognormal,
    StrikeSuccess,
    VonMises,
    ZebrafishModel,
    capture_statistics,
    fit_bivariate_lognormal,
    fit_dpp_trial,
    fit_escape_trial,
    fit_lognormal,
    fit_strike_success,
    fit_von_mises,
    intercept_angle,
    kinematics,
    monte_carlo_p_capture,
    optimal_mean_pursuit_angle,
    optimal_pursuit_angle_deterministic,
    p_capture_analytic,
    p_capture_eq311,
    read_trials_csv,
    synthetic_escape_trials,
    synthetic_trials,
    time_to_capture,
    write_trials_csv,
)

rng = np.random.default_rng(11)
failures = []
#: Agreement of an estimate with its Monte Carlo / sampling reference, in standard errors.
N_SE = 4.0


def check(label, ok, detail):
    print(f"{'ok  ' if ok else 'FAIL'} {label}: {detail}")
    if not ok:
        failures.append(label)


def within_se(label, estimate, reference, se, unit=""):
    diff = abs(estimate - reference)
    check(
        f"{label} ({N_SE:g} SE)",
        diff <= N_SE * se,
        f"{estimate:.5g} vs {reference:.5g} ± {se:.2g}{unit} ({diff / se:.2f} SE)",
    )


# %%
# Recordings (stand-ins for yours): zebrafish approaches, strikes, bluefish pursuits
# ----------------------------------------------------------------------------------
# Table 3.2 (s, l in metres; C(s) takes s in millimetres, docs/errata.md).
zf_true = ZebrafishModel(
    s=Lognormal(-4.980, 0.448, "s"),
    l=Lognormal(-4.546, 0.587, "l"),
    eta=Lognormal(-1.369, 0.552, "eta"),
    v_p=0.13,
    v_t=0.4,
    chi=0.2,
    strike=StrikeSuccess(rho=-0.573, rho0=5.20, length_unit=1e-3),
)
approaches, zf_truth = synthetic_escape_trials(
    120,
    l=zf_true.l,
    eta=zf_true.eta,
    v_p=zf_true.v_p,
    v_t=zf_true.v_t,
    chi=zf_true.chi,
    rng=rng,
    dt=2e-3,  # filmed at 500 frames/s
)
n_strikes = 2000
s_strike = zf_true.s.sample(rng, n_strikes)
caught = rng.random(n_strikes) < zf_true.strike(s_strike)

bf_delta = VonMises(0.0720, 73.8049)  # Table 3.1
bf_speeds = BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147)))
pursuits, bf_truth = synthetic_trials(12, delta=bf_delta, speeds=bf_speeds, k=5.0, rng=rng)

folder = Path(tempfile.mkdtemp())
approaches_csv = write_trials_csv(folder / "my_approaches.csv", approaches)
strikes_csv = folder / "my_strikes.csv"
np.savetxt(
    strikes_csv,
    np.column_stack([s_strike, caught]),
    fmt=["%.17g", "%d"],
    delimiter=",",
    header="s,success",
    comments="",
)
pursuits_csv = write_trials_csv(folder / "my_pursuits.csv", pursuits)

# %%
# Zebrafish: fit every approach's escape, then the densities of Table 3.2
# -----------------------------------------------------------------------
recorded = read_trials_csv(approaches_csv)
escapes = [fit_escape_trial(tr) for tr in recorded]
good = [f for f in escapes if f.success]
check("every escape fit converged", len(good) == len(escapes), f"{len(good)}/{len(escapes)}")
l_fit, eta_fit = np.array([f.l for f in good]), np.array([f.eta for f in good])
err_l = np.max(np.abs(l_fit / zf_truth["l"] - 1))
err_eta = np.max(np.abs(eta_fit / zf_truth["eta"] - 1))
check(
    "fitted l, eta = drawn l, eta (noise-free recordings)",
    max(err_l, err_eta) < 1e-8,
    f"max relative errors {err_l:.1e}, {err_eta:.1e}",
)

strikes = np.loadtxt(strikes_csv, delimiter=",", skiprows=1, ndmin=2)
s_rec, success = strikes[:, 0], strikes[:, 1].astype(int)
c_fit = fit_strike_success(s_rec / 1e-3, success)  # C(s) with s in mm, as in Table 3.2
check("C(s) logistic regression (cvxpy)", c_fit.success, c_fit.status)

zf = ZebrafishModel(
    s=fit_lognormal(s_rec, name="s"),
    l=fit_lognormal(l_fit, name="l"),
    eta=fit_lognormal(eta_fit, name="eta"),
    v_p=float(np.mean([f.v_p for f in good])),
    v_t=float(np.mean([f.v_t for f in good])),
    chi=float(np.mean([f.chi for f in good])),
    strike=StrikeSuccess(c_fit.rho, c_fit.rho0, length_unit=1e-3),
    escape_angle=float(np.mean([f.escape_angle for f in good])),
)
for name, n in (("l", len(good)), ("eta", len(good)), ("s", n_strikes)):
    fit, true = getattr(zf, name), getattr(zf_true, name)
    within_se(f"mu_{name} fitted vs Table 3.2", fit.mu, true.mu, true.sigma / np.sqrt(n))
within_se("rho fitted vs Table 3.2", c_fit.rho, zf_true.strike.rho, c_fit.rho_se, " /mm")
within_se("rho0 fitted vs Table 3.2", c_fit.rho0, zf_true.strike.rho0, c_fit.rho0_se, " mm")
print(
    f"fitted: v_p = {zf.v_p:.4f} m/s, v_t = {zf.v_t:.4f} m/s, chi = {zf.chi:.4f}, "
    f"escape angle = {zf.escape_angle:.1e} rad"
)

# %%
# P_CoA of the fitted model: quadrature vs the text's route vs Monte Carlo
# ------------------------------------------------------------------------
p_coa = p_capture_analytic(zf)
eq311 = p_capture_eq311(zf)
mc = monte_carlo_p_capture(zf, 1_000_000, rng)
within_se("P_CoA: reduced quadrature vs Monte Carlo", p_coa, mc.p, mc.stderr)
check(
    "P_CoA: reduced quadrature = Eqs. 3.9-3.11 route",
    eq311.success and abs(eq311.value - p_coa) < 1e-8,
    f"{p_coa:.10f} vs {eq311.value:.10f} ({eq311.status})",
)
print(
    f"P_CoA = {p_coa:.4f} from your data (Table 3.2 itself: {p_capture_analytic(zf_true):.4f}; "
    f"the text prints 0.07); survival after 5 approaches (Eq. 3.12): {(1 - p_coa) ** 5:.3f}"
)

# %%
# Bluefish: fit delta* per trial (Eq. 3.1), then the densities of Table 3.1
# -------------------------------------------------------------------------
recorded = read_trials_csv(pursuits_csv)
fits = [fit_dpp_trial(tr, DPPFitSettings(k=5.0)) for tr in recorded]
converged = [f for f in fits if f.success]
err = np.abs(np.array([f.delta_star for f in fits]) - bf_truth["delta_star"])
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
bluefish = BluefishModel(delta, speeds, r0=1.0, theta0=np.pi / 2)
v_p, v_t = speeds.mean()
print(
    f"fitted: mu_delta = {delta.mu:.4f} rad, kappa = {delta.kappa:.1f}; "
    f"E[v_p, v_t] = ({v_p:.3f}, {v_t:.3f}) m/s"
)


def scan_minimum(x, y):
    """Vertex of the parabola through the 5 scanned points around the smallest."""
    i = int(np.clip(np.argmin(y), 2, len(y) - 3))
    c2, c1, _ = np.polyfit(x[i - 2 : i + 3], y[i - 2 : i + 3], 2)
    return -c1 / (2 * c2)


# %%
# Optimal pursuit angle, deterministic: Eq. (3.4) at the mean speeds
# ------------------------------------------------------------------
det = optimal_pursuit_angle_deterministic(bluefish.r0, bluefish.theta0, v_p, v_t)
d_grid = np.linspace(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, 4001)
t_det = time_to_capture(bluefish.r0, bluefish.theta0, v_p, v_t, d_grid)
check("IPOPT converged (deterministic)", det.success, det.status)
check(
    "IPOPT optimum = scan minimum of Eq. 3.4",
    abs(det.x - scan_minimum(d_grid, t_det)) < 1e-5,
    f"{det.x:.7f} vs {scan_minimum(d_grid, t_det):.7f} rad",
)
check(
    "IPOPT optimum = intercept angle sin(delta) = (v_t/v_p) sin(theta0)",
    abs(det.x - intercept_angle(v_p, v_t, bluefish.theta0)) < 1e-8,
    f"{det.x:.9f} vs {intercept_angle(v_p, v_t, bluefish.theta0):.9f} rad",
)
check(
    "no scanned angle beats it",
    t_det.min() >= det.fun - 1e-12,
    f"min scanned {t_det.min():.9f} s >= {det.fun:.9f} s",
)

# %%
# Optimal pursuit angle, probabilistic: the mean angle minimising E[T_c | T_c <= t_max]
# -------------------------------------------------------------------------------------
t_max = 3.0
opt = optimal_mean_pursuit_angle(bluefish, t_max)
scan = np.linspace(opt.x - 0.4, opt.x + 0.4, 61)
expected = np.array([capture_statistics(bluefish.with_mu_delta(m), t_max).expected for m in scan])
check(
    "IPOPT converged (probabilistic)", opt.success, f"{opt.status}, |dE/dmu| = {abs(opt.grad):.1e}"
)
check(
    "IPOPT optimum = scan minimum (parabola through 5 points)",
    abs(opt.x - scan_minimum(scan, expected)) < 1e-3,
    f"{opt.x:.5f} vs {scan_minimum(scan, expected):.5f} rad",
)
check(
    "no scanned angle beats it",
    expected.min() >= opt.fun - 1e-9,
    f"min scanned {expected.min():.6f} s >= {opt.fun:.6f} s",
)
print(
    f"observed mean angle {delta.mu:.3f} rad; time-optimal: {opt.x:.3f} rad (probabilistic), "
    f"{det.x:.3f} rad (deterministic intercept)"
)

# %%
# The fitted densities, P_CoA converging, and the two pursuit-angle optima
# ------------------------------------------------------------------------
fig, axes = plt.subplots(2, 2, figsize=(10, 7), layout="constrained")
ax = axes[0, 0]
grid = np.linspace(1e-4, 0.05, 400)
ax.hist(l_fit, bins=20, density=True, alpha=0.5, label="fitted l per approach")
ax.plot(grid, zf.l.pdf(grid), "C0-", label="lognormal fit")
ax.plot(grid, zf_true.l.pdf(grid), "k--", label="Table 3.2 (drawn from)")
ax.set(xlabel="sensing distance l [m]", ylabel="density", title="zebrafish: sensing distance")
ax.legend(fontsize=8)
ax = axes[0, 1]
ax.fill_between(
    mc.curve_n,
    mc.curve_p - 2 * mc.curve_se,
    mc.curve_p + 2 * mc.curve_se,
    color="C0",
    alpha=0.25,
    label="Monte Carlo ± 2 SE",
)
ax.plot(mc.curve_n, mc.curve_p, "C0-")
ax.axhline(p_coa, color="k", ls="--", label="quadrature (Eq. 3.11)")
ax.set(
    xscale="log",
    xlabel="simulated approaches",
    ylabel="P_CoA",
    title="zebrafish: probability of capture on approach",
    ylim=(0, 3 * p_coa),
)
ax.legend(fontsize=8)
ax = axes[1, 0]
dgrid = np.linspace(-0.4, 0.5, 300)
ax.hist([f.delta_star for f in converged], bins=8, density=True, alpha=0.5, label="fitted δ*")
ax.plot(dgrid, delta.pdf(dgrid), "C0-", label="von Mises fit")
ax.plot(dgrid, bf_delta.pdf(dgrid), "k--", label="Table 3.1 (drawn from)")
ax.set(xlabel="pursuit angle δ* [rad]", ylabel="density", title="bluefish: pursuit angle")
ax.legend(fontsize=8)
ax = axes[1, 1]
ax.plot(d_grid, t_det, "C1-", label="Eq. 3.4 at the mean speeds")
ax.plot(det.x, det.fun, "C1o", label="deterministic optimum")
ax.plot(scan, expected, "k-", label=f"E[T_c | T_c ≤ {t_max:g} s] vs μ_δ")
ax.plot(opt.x, opt.fun, "C3o", label="probabilistic optimum")
ax.axvline(delta.mu, color="0.5", ls=":", label="observed μ_δ")
ax.set(
    xlabel="pursuit angle [rad]",
    ylabel="time to capture [s]",
    xlim=(-0.5, 1.3),
    ylim=(0.9 * min(det.fun, opt.fun), 1.1 * expected.max()),
    title="bluefish: time-optimal pursuit angle",
)
ax.legend(fontsize=8, loc="lower left")

if failures:
    sys.exit(f"{len(failures)} check(s) failed: {failures}")
print("all checks passed")
plt.show()
