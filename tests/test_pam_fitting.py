"""Densities, ML fits, the C(s) logistic fit, the trial CSV format and the δ* fit."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, optimize, stats

from workbench.io import InputFileError
from workbench.pam.densities import (
    BivariateLognormal,
    Lognormal,
    VonMises,
    fit_bivariate_lognormal,
    fit_lognormal,
    fit_von_mises,
)
from workbench.pam.dpp_fit import DPPFitSettings, fit_dpp_trial
from workbench.pam.strike import fit_strike_success
from workbench.pam.trials import (
    kinematics,
    read_trials_csv,
    simulate_dpp_trial,
    synthetic_trials,
    write_trials_csv,
)
from workbench.params import ParameterError


@settings(max_examples=20, derandomize=True, deadline=None)
@given(mu=st.floats(-3.0, 3.0), kappa=st.floats(0.0, 500.0))
def test_von_mises_density_normalised(mu, kappa):
    d = VonMises(mu, kappa)
    val, _ = integrate.quad(
        d.pdf, -math.pi, math.pi, points=[mu % (2 * math.pi) - math.pi], limit=200
    )
    assert val == pytest.approx(1.0, abs=1e-8)
    assert float(d.pdf(0.3)) == pytest.approx(
        stats.vonmises(kappa, loc=mu).pdf(0.3) if kappa > 0 else 1 / (2 * math.pi), rel=1e-9
    )


def test_bivariate_lognormal_density_integrates_to_one_and_has_lognormal_means():
    d = BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147)))
    # the box probability from the density (with the 1/(v_p v_t) Jacobian) matches sampling
    val, _ = integrate.dblquad(lambda vt, vp: d.pdf(vp, vt), 0.5, 2.0, 0.3, 1.5, epsabs=1e-10)
    vp, vt = d.sample(np.random.default_rng(9), 400_000)
    frac = np.mean((vp > 0.5) & (vp < 2.0) & (vt > 0.3) & (vt < 1.5))
    assert abs(val - frac) < 4 * math.sqrt(frac * (1 - frac) / vp.size)
    assert d.mean() == pytest.approx([1.34844, 0.93123], abs=1e-5)


def test_ml_fits_recover_parameters():
    rng = np.random.default_rng(11)
    vm = VonMises(0.0720, 73.8049)
    f = fit_von_mises(vm.sample(rng, 20000))
    ref_k, ref_mu, _ = stats.vonmises.fit(vm.sample(np.random.default_rng(11), 20000), fscale=1)
    assert f.mu == pytest.approx(ref_mu, abs=1e-8) and f.kappa == pytest.approx(ref_k, rel=1e-6)
    assert abs(f.mu - 0.072) < 4 / math.sqrt(73.8 * 20000)
    ln = Lognormal(-4.98, 0.448, "s")
    g = fit_lognormal(ln.sample(rng, 20000), name="s")
    assert abs(g.mu + 4.98) < 4 * 0.448 / math.sqrt(20000)
    assert abs(g.sigma - 0.448) < 4 * 0.448 / math.sqrt(2 * 20000)
    bv = BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147)))
    h = fit_bivariate_lognormal(*bv.sample(rng, 50000))
    assert np.allclose(h.mu, bv.mu, atol=0.02) and np.allclose(h.Sigma, bv.Sigma, atol=0.02)


def test_fit_errors_name_the_field():
    with pytest.raises(ParameterError, match="v_p must contain only values > 0"):
        fit_bivariate_lognormal([1.0, -1.0, 2.0], [1.0, 1.0, 2.0])
    with pytest.raises(ParameterError, match="delta must be finite"):
        fit_von_mises([0.1, np.nan, 0.2])
    with pytest.raises(ParameterError, match="Sigma_v"):
        BivariateLognormal((0, 0), ((1.0, 2.0), (2.0, 1.0)))
    with pytest.raises(ParameterError, match="kappa_delta must be >= 0"):
        VonMises(0.0, -1.0)


def test_strike_fit_recovers_sigmoid_and_matches_scipy():
    rng = np.random.default_rng(12)
    s = rng.lognormal(math.log(6.0), 0.4, 5000)
    y = rng.random(s.size) < 1 / (1 + np.exp(0.573 * (s - 5.2)))
    fit = fit_strike_success(s, y)
    assert fit.success and fit.status == "optimal"

    def nll(b):
        z = b[0] + b[1] * s
        return np.sum(np.logaddexp(0, z) - y * z)

    b = optimize.minimize(nll, [0.0, 0.0], method="BFGS", options={"gtol": 1e-8}).x
    assert fit.rho == pytest.approx(b[1], rel=1e-4)
    assert fit.rho0 == pytest.approx(-b[0] / b[1], rel=1e-4)
    assert abs(fit.rho + 0.573) < 4 * fit.rho_se and abs(fit.rho0 - 5.2) < 4 * fit.rho0_se
    assert 0.005 < fit.rho_se < 0.1 and 0.01 < fit.rho0_se < 0.5


def test_strike_fit_reports_separable_data_as_failed():
    r = fit_strike_success([1, 2, 3, 4], [1, 1, 0, 0])
    assert not r.success and r.status == "separable" and math.isnan(r.rho)
    assert fit_strike_success([1, 2, 3, 4], [1, 1, 0, 0], l2_penalty=0.1).success
    with pytest.raises(ParameterError, match="success must contain only 0/1"):
        fit_strike_success([1, 2], [0, 2])


def test_csv_round_trip_and_kinematics(tmp_path):
    tr = simulate_dpp_trial("A", delta_star=0.3, k=5.0, v_p=1.3, v_t=0.9, gamma_p0=0.3)
    path = write_trials_csv(
        tmp_path / "t.csv", [tr, simulate_dpp_trial("B", delta_star=0.0, k=5.0, v_p=1.2, v_t=0.5)]
    )
    back = read_trials_csv(path)
    assert [b.trial_id for b in back] == ["A", "B"]
    assert np.array_equal(back[0].x_p, tr.x_p)
    kin = kinematics(back[0])
    assert np.allclose(kin.v_t, 0.9, atol=1e-9)  # straight prey: exact differences
    assert np.allclose(kin.v_p[1:-1], 1.3, atol=1e-3)
    assert np.allclose(kin.theta[0], math.pi / 2, atol=1e-9)
    # Eq. 3.1 in the data: γ̇_p = k (δ* − δ), so δ + γ̇_p / k = δ* (interior samples)
    gdot = np.gradient(np.unwrap(kin.gamma_p), kin.t)
    assert np.allclose((kin.delta + gdot / 5.0)[5:-5], 0.3, atol=2e-3)


def _write(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text,match",
    [
        ("trial_id,t,x_p,y_p,x_t\nA,0,0,0,1\n", r"line 1.*missing column\(s\) y_t"),
        ("trial_id,t,x_p,y_p,x_t,y_t,z\n", r"unknown column 'z'"),
        (
            "trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,abc,0,1,0\nA,0.2,0,0,1,0\n",
            r"line 3, column 'x_p'.*number.*'abc'",
        ),
        (
            "trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,0,inf,1,0\nA,0.2,0,0,1,0\n",
            r"line 3, column 'y_p'.*finite",
        ),
        (
            "trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.2,0,0,1,0\nA,0.1,0,0,1,0\n",
            r"line 4, column 't'.*strictly increasing",
        ),
        ("trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,0,0,1\n", r"line 3.*expected 6 fields"),
        ("trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,0,,1,0\n", r"line 3, column 'y_p'.*empty"),
        ("trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,0,0,1,0\n", r"trial 'A' has 2 sample"),
        ("", r"empty"),
    ],
)
def test_csv_errors_name_line_and_column(tmp_path, text, match):
    with pytest.raises(InputFileError, match=match):
        read_trials_csv(_write(tmp_path, text))


def test_dpp_fit_recovers_delta_star_and_gain():
    tr = simulate_dpp_trial("A", delta_star=0.3, k=5.0, v_p=1.3, v_t=0.9, gamma_p0=0.1)
    r = fit_dpp_trial(tr, DPPFitSettings(fit_gain=True, k=2.0))
    assert r.success and r.status == "Solve_Succeeded"
    assert r.delta_star == pytest.approx(0.3, abs=1e-3) and r.k == pytest.approx(5.0, rel=1e-2)
    assert r.rms < 1e-4


def test_fit_pipeline_recovers_table_3_1_density_from_synthetic_trials():
    rng = np.random.default_rng(13)
    vm = VonMises(0.0720, 73.8049)
    bv = BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147)))
    trials, truth = synthetic_trials(12, delta=vm, speeds=bv, k=5.0, rng=rng, noise=5e-4)
    fits = [fit_dpp_trial(t) for t in trials]
    assert all(f.success for f in fits)
    est = np.array([f.delta_star for f in fits])
    assert np.max(np.abs(est - truth["delta_star"])) < 0.02
    f = fit_von_mises(est)
    assert abs(f.mu - vm.mu) < 4 / math.sqrt(vm.kappa * 12) + 0.02


@settings(max_examples=20, derandomize=True, deadline=None)
@given(
    mu=st.floats(-6.0, 2.0),
    sigma=st.floats(0.05, 2.0),
    x=st.lists(st.floats(-1.0, 50.0), min_size=1, max_size=5),
)
def test_lognormal_pdf_cdf_match_scipy(mu, sigma, x):
    d = Lognormal(mu, sigma, "x")
    ref = stats.lognorm(s=sigma, scale=math.exp(mu))
    assert np.allclose(d.pdf(x), ref.pdf(x), rtol=1e-12, atol=1e-300)
    assert np.allclose(d.cdf(x), ref.cdf(x), rtol=1e-12, atol=1e-15)
