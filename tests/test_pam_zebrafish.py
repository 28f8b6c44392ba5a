"""Zebrafish P_CoA (§3.4): published value, three independent routes, invariants, bad input."""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from problems.zebrafish_escape import ZebrafishParams
from workbench.catalogue import published
from workbench.pam.densities import Lognormal
from workbench.pam.zebrafish import (
    StrikeSuccess,
    ZebrafishQuadrature,
    min_range_kinematic,
    monte_carlo_p_capture,
    p_capture_analytic,
    p_capture_eq311,
    range_after_detection,
    simulate_repeated_approaches,
    survival_analytic,
)
from workbench.params import ParameterError, from_mapping


def table_3_2(**kw):
    return replace(ZebrafishParams(), **kw).model()


def test_published_p_capture_from_catalogue():
    # §3.4.3: P_CoA = 0.07 (two decimals); s, l in m against C(s) in mm
    pv = published("zebrafish-escape", "p_capture")
    p = p_capture_analytic(table_3_2())
    assert pv.within(p)
    assert p == pytest.approx(0.0650929087, abs=1e-9)  # our converged value
    # with C(s) taking metres the result would be far from the text
    assert not pv.within(p_capture_analytic(table_3_2(C_length_unit=1.0)))


def test_eq_3_11_route_agrees_with_reduced_quadrature():
    m = table_3_2()
    r = p_capture_eq311(m)
    assert r.applicable and r.det < 0  # ad - bc < 0: Eq. 3.9 needs |ad - bc|
    assert r.value == pytest.approx(p_capture_analytic(m), abs=1e-9)
    assert p_capture_analytic(m) == pytest.approx(
        p_capture_analytic(m, ZebrafishQuadrature().refined(4)), abs=1e-9
    )


def test_eq_3_11_route_not_applicable_when_predator_faster():
    r = p_capture_eq311(table_3_2(v_p=0.5))
    assert not r.applicable and "v_p < v_eff" in r.message


def test_min_range_matches_dense_kinematics():
    rng = np.random.default_rng(0)
    for v_p, v_t, chi, th in [
        (0.13, 0.4, 0.2, 0.0),
        (0.5, 0.4, 0.7, 0.0),
        (0.13, 0.4, 0.0, 0.0),
        (0.13, 0.4, 1.0, 0.0),
        (0.13, 0.4, 0.2, 2.0),
    ]:
        m = table_3_2(v_p=v_p, v_t=v_t, chi=chi, theta_escape=th)
        l, eta = m.l.sample(rng, 50), m.eta.sample(rng, 50)
        tau = np.linspace(0, 1, 20001)[None, :] * eta[:, None]
        dense = range_after_detection(m, l[:, None], eta[:, None], tau).min(axis=1)
        kin = min_range_kinematic(m, l, eta)
        assert np.allclose(kin, dense, atol=1e-9)
        assert np.allclose(kin, l - m.kappa * eta, atol=1e-15)


def test_range_is_continuous_and_prey_travels_half_v_eta():
    m = table_3_2()
    eta = 0.3
    r_end = range_after_detection(m, 0.01, eta, eta)
    assert r_end == pytest.approx(0.01 - m.v_p * eta + m.v_t * eta / 2, abs=1e-15)
    eps = 1e-9
    j = m.chi * eta
    assert (
        abs(
            range_after_detection(m, 0.01, eta, j + eps)
            - range_after_detection(m, 0.01, eta, j - eps)
        )
        < 1e-9
    )


def test_monte_carlo_agrees_with_analytic_at_published_parameters():
    m = table_3_2()
    mc = monte_carlo_p_capture(m, 1_000_000, np.random.default_rng(1))
    assert abs(mc.p - p_capture_analytic(m)) < 4 * mc.stderr
    assert mc.curve_n[-1] == 1_000_000 and mc.curve_p[-1] == mc.p


def test_survival_simulation_matches_eq_3_12():
    m = table_3_2()
    p = p_capture_analytic(m)
    sim = simulate_repeated_approaches(m, 50_000, 20, np.random.default_rng(2))
    assert np.all(np.abs(sim.survival - survival_analytic(p, 20)) < 4 * sim.stderr + 1e-12)


def test_escape_angle_without_forward_motion_is_handled():
    for th in (np.pi / 2, np.pi):  # cos θ = 0 and < 0: no escape away from predator
        m = table_3_2(theta_escape=th)
        assert m.kappa == pytest.approx(m.v_p - m.v_eff / 2)
        p = p_capture_analytic(m)
        mc = monte_carlo_p_capture(m, 200_000, np.random.default_rng(3))
        assert np.isfinite(p) and abs(mc.p - p) < 4 * mc.stderr
    assert p_capture_analytic(table_3_2(theta_escape=np.pi)) > p_capture_analytic(table_3_2())


params_strategy = st.fixed_dictionaries(
    {
        "mu_s": st.floats(-5.5, -4.0),
        "sigma_s": st.floats(0.1, 0.8),
        "mu_l": st.floats(-5.5, -4.0),
        "sigma_l": st.floats(0.1, 0.8),
        "mu_eta": st.floats(-2.5, -0.5),
        "sigma_eta": st.floats(0.1, 0.8),
        "v_p": st.floats(0.02, 0.6),
        "v_t": st.floats(0.05, 0.8),
        "chi": st.floats(0.0, 1.0),
        "rho": st.floats(-2.0, -0.05),
        "rho0": st.floats(1.0, 10.0),
        "theta_escape": st.floats(0.0, 2 * np.pi),
    }
)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(params_strategy)
def test_analytic_matches_monte_carlo_for_random_parameters(d):
    # "Done when": analytic and Monte Carlo agree within 4 standard errors
    m = from_mapping(ZebrafishParams, d).model()
    p = p_capture_analytic(m)
    mc = monte_carlo_p_capture(m, 400_000, np.random.default_rng(4))
    assert 0.0 <= p <= 1.0
    assert abs(mc.p - p) <= 4 * mc.stderr + 1e-4 * (mc.stderr == 0)


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("sigma_s", -1.0, r"sigma_s must be > 0.*-1\.0"),
        ("sigma_eta", 0.0, r"sigma_eta must be > 0"),
        ("v_p", 0.0, r"v_p must be > 0"),
        ("v_t", -0.4, r"v_t must be > 0"),
        ("chi", 1.5, r"chi .*\[0, 1\].*1\.5"),
        ("n_monte_carlo", 10, r"n_monte_carlo"),
        ("mu_l", float("nan"), r"mu_l must be"),
    ],
)
def test_bad_parameters_are_rejected(key, value, match):
    with pytest.raises(ParameterError, match=match):
        from_mapping(ZebrafishParams, {key: value})


def test_unknown_key_rejected():
    with pytest.raises(ParameterError, match="sigma_x"):
        from_mapping(ZebrafishParams, {"sigma_x": 1.0})


def test_library_validation():
    with pytest.raises(ParameterError, match="sigma_l must be > 0"):
        Lognormal(-4.5, 0.0, "l")
    with pytest.raises(ParameterError, match="C_length_unit"):
        StrikeSuccess(-0.5, 5.2, 0.0)
    with pytest.raises(ParameterError, match="p_capture"):
        survival_analytic(1.5)


def test_cli_solve_with_params_file(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(
        json.dumps(
            {
                "v_t": 0.3,
                "mu_l": -4.3,
                "n_monte_carlo": 200_000,
                "n_prey": 5000,
                "mc_batch": 100_000,
            }
        )
    )
    out = tmp_path / "out.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench.cli",
            "solve",
            "zebrafish-escape",
            "--params",
            str(p),
            "--json",
            str(out),
            "--quick",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert (
        abs(res["p_capture_analytic"] - res["p_capture_monte_carlo"])
        <= 4 * res["p_capture_mc_stderr"]
    )
    assert len(res["survival"]) == 20
    assert res["survival"][0] == pytest.approx(1 - res["p_capture_analytic"], rel=1e-12)
    assert np.all(
        np.abs(np.array(res["survival_simulated"]["survival"]) - res["survival"])
        <= 4 * np.array(res["survival_simulated"]["stderr"]) + 1e-3
    )
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sigma_s": -1}))
    r = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "solve", "zebrafish-escape", "--params", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "sigma_s" in r.stderr and "Traceback" not in r.stderr


def test_hybrid_trajectory_is_continuous_and_strikes_at_first_crossing():
    from workbench.pam.zebrafish import first_crossing, simulate_hybrid_trajectory

    m = table_3_2()
    for seed in range(5):
        tr = simulate_hybrid_trajectory(m, np.random.default_rng(seed), dt=1e-4)
        assert np.all(np.diff(tr.t) > 0)
        jumps = np.abs(np.diff(tr.r)) / np.diff(tr.t)
        assert jumps.max() <= m.v_p + m.v_t + 1e-9  # closing speed bound: no jumps
        assert len(tr.escape_times) <= 20 and (
            tr.captured == bool(tr.strikes and tr.strikes[-1][2])
        )
    # the bracketed Brent crossing equals a dense-grid first crossing
    tau = first_crossing(m, 0.012, 0.3, 0.0108, 2000)  # r_min = 0.0107325 < s
    grid = np.linspace(0, 0.3, 3_000_001)
    dense = grid[np.argmax(range_after_detection(m, 0.012, 0.3, grid) <= 0.0108)]
    assert tau == pytest.approx(dense, abs=2e-7)
