"""The bluefish problem fits a user's trial CSV end to end; bad CSVs exit with status 2."""

import json
import subprocess
import sys

import numpy as np

from workbench.pam.densities import BivariateLognormal, VonMises
from workbench.pam.trials import synthetic_trials, write_trials_csv


def _solve(tmp_path, params):
    p = tmp_path / "p.json"
    p.write_text(json.dumps(params))
    out = tmp_path / "out.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench.cli",
            "solve",
            "bluefish-pursuit",
            "--params",
            str(p),
            "--json",
            str(out),
            "--quick",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    return r, out


def test_trials_csv_is_fitted_end_to_end(tmp_path):
    rng = np.random.default_rng(21)
    trials, truth = synthetic_trials(
        5,
        delta=VonMises(0.2, 50.0),
        speeds=BivariateLognormal((0.1565, -0.5286), ((0.2849, 0.1070), (0.1070, 0.9147))),
        k=5.0,
        rng=rng,
        noise=5e-4,
    )
    csv = write_trials_csv(tmp_path / "trials.csv", trials)
    r, out = _solve(tmp_path, {"trials_csv": str(csv), "n_monte_carlo": 20000, "mc_batch": 10000})
    assert r.returncode == 0, r.stderr
    dens = json.loads(out.read_text())["fitted_densities"]
    assert dens["n_trials"] == 5 and dens["n_converged"] == 5
    fitted = np.array([f["delta_star"] for f in dens["fits"]])
    assert np.max(np.abs(fitted - truth["delta_star"])) < 0.02


def test_bad_trials_csv_exits_2_with_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("trial_id,t,x_p,y_p,x_t,y_t\nA,0,0,0,1,0\nA,0.1,0,0,1,0\nA,0.05,0,0,1,0\n")
    r, _ = _solve(tmp_path, {"trials_csv": str(bad)})
    assert r.returncode == 2
    assert "line 4" in r.stderr and "strictly increasing" in r.stderr
    assert "Traceback" not in r.stderr
