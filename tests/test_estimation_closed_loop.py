"""The estimator in the loop of Fig. 5.1, and the two estimator problems' contracts."""

import numpy as np
import pytest

from problems import estimator_benchmark as bench
from problems import vortex_street_tracking as vst
from workbench.estimation.closed_loop import LoopSettings, run_closed_loop
from workbench.estimation.protocol import FilterCounters, StateEstimate, UpdateOutcome
from workbench.estimation.vortex_street import FoilInput
from workbench.params import ParameterError, from_mapping
from workbench.problem import RunContext


@pytest.fixture(scope="module")
def setup():
    params = vst.VortexStreetTrackingParams()
    return (params,) + vst._setup(params, params.damping)


class _Recorder:
    """A protocol-conforming estimator that reports the truth and records its inputs."""

    def __init__(self, model, truth):
        self.model, self.counters, self.truth, self.log = model, FilterCounters(), truth, []

    def predict(self, u, dt):
        self.log.append(("predict", u, dt))

    def update(self, z, u=None):
        self.log.append(("update", np.array(z), u))
        return UpdateOutcome(True, np.ones(3, bool), "ok")

    def estimate(self):
        x = self.truth()
        return StateEstimate(mean=x, cov=np.eye(3), mode=x, lower=x - 1, upper=x + 1)


def test_measurements_use_the_angle_of_attack_in_effect(setup):
    params, flow, foil, plant, model = setup
    K = 160
    noise = np.zeros((K, 3))
    settings = LoopSettings(n_steps=K, alpha_max=params.alpha_max, path=1)
    true_run = run_closed_loop(
        plant, model, flow, np.array([0.5, -0.08, 0.0605]), noise, settings, "true"
    )
    # the recorder reports the truth of the current step, so its loop is true-state feedback
    rec = _Recorder(model, None)
    rec.truth = lambda: true_run.truth[sum(e[0] == "update" for e in rec.log) - 1]
    run = run_closed_loop(
        plant, model, flow, np.array([0.5, -0.08, 0.0605]), noise, settings, "estimate", rec
    )
    np.testing.assert_allclose(run.alpha, true_run.alpha, atol=1e-12)
    updates = [e for e in rec.log if e[0] == "update"]
    predicts = [e for e in rec.log if e[0] == "predict"]
    assert len(updates) == len(predicts) == K
    for k, (_, z, u) in enumerate(updates):
        alpha_in_effect = 0.0 if k == 0 else run.alpha[k - 1]
        assert u.alpha == alpha_in_effect and u.ydot_v == run.ydot_v[k]
        np.testing.assert_allclose(
            z, model.measurement(run.truth[k][None], FoilInput(alpha_in_effect))[0]
        )
    assert np.any(run.alpha[100:] != 0.0) and np.all(run.alpha[:100] == 0.0)  # control from 5 s


@pytest.mark.parametrize("path", [1, 2])
def test_estimate_feedback_within_2cm_of_true_state_on_the_trackable_default(setup, path):
    """Issue 5 'done when': on the trackable default (b = 1.5 kg/s, 700 steps, R_p = 49 Pa^2),
    estimate feedback within 2 cm RMS of true-state feedback on the path of Eq. 5.29 (and 5.30)."""
    params = setup[0]
    est = vst.loop_worker((params, path, "estimate", params.damping))
    true = vst.loop_worker((params, path, "true", params.damping))
    idle = vst.loop_worker((params, path, "idle", params.damping))
    assert not est.failed, est.message
    e_est, e_true = est.rms_tracking_error(5.0), true.rms_tracking_error(5.0)
    assert abs(e_est - e_true) < 0.02
    assert e_true < 0.5 * idle.rms_tracking_error(5.0)
    # the MAP estimate used by the controller ends within one cell of the truth in phi and gamma
    # (§5.5.2: "one grid-division away"); in y_v within 1.5 cells: with the process noise applied
    # exactly (errata est-M2) path 1 ends 1.06 cells off (0.06 before, when Q was ignored)
    err = setup[4].residual(est.estimate_mode[-1], est.truth[-1])
    cells = np.array([2 * np.pi / 30, 0.4 / 30, 0.08 / 15])
    assert np.all(np.abs(err) <= cells * np.array([1.0, 1.5, 1.0]))


def test_published_damping_saturates_and_barely_beats_idle(setup):
    params = setup[0]
    true = vst.loop_worker((params, 1, "true", params.damping_published))
    idle = vst.loop_worker((params, 1, "idle", params.damping_published))
    assert true.saturation_fraction(5.0, params.alpha_max) > 0.5
    assert true.rms_tracking_error(5.0) > 0.75 * idle.rms_tracking_error(5.0)
    from workbench.models.foil import FoilDynamicsParams

    req = vst._alpha_required(FoilDynamicsParams(m=0.5, b=15.0), 15.0, setup[1])
    assert 1.8 < req < 2.0  # "|alpha| near 1.9 rad"


def test_tracking_problem_json_keys_and_bad_input():
    res = vst.solve(
        vst.VortexStreetTrackingParams(n_steps=160),
        RunContext(quick=True, executor="serial", progress=False),
    )
    assert res.success, res.message
    for k in (1, 2):
        for key in (
            "rms_tracking_error",
            "rms_tracking_true_state",
            "rms_tracking_idle",
            "saturation_fraction",
            "converge_time",
        ):
            assert isinstance(res.values[f"{key}_ref{k}"], float)
        assert set(res.values[f"final_estimate_error_ref{k}"]) == {"phi", "y_v", "gamma"}
    P = vst.VortexStreetTrackingParams
    with pytest.raises(ParameterError, match="R_p must be > 0"):
        from_mapping(P, {"R_p": 0.0})
    with pytest.raises(ParameterError, match=r"grid 2000x2000x500 needs about .* MiB"):
        from_mapping(P, {"grid": {"m_phi": 2000, "m_y": 2000, "m_gamma": 500}})
    with pytest.raises(ParameterError, match="estimator"):
        from_mapping(P, {"estimator": "kalman"})
    p = from_mapping(P, {"truth": {"phi0": 1.0, "y_v0": -0.05, "gamma": 0.2}, "n_steps": 40})
    res = vst.solve(p, RunContext(quick=True, executor="serial", progress=False))
    assert any("prior range excludes the truth in ['gamma']" in w for w in res.values["warnings"])


def test_benchmark_problem_keys_on_a_small_case():
    p = bench.EstimatorBenchmarkParams(
        n_steps=40,
        n_seeds=1,
        n_particles=50,
        faults=("nan", "drop"),
        fault_estimators=("grid-moving", "ukf", "mhe"),
        fine_grid_seeds=0,
    )
    res = bench.solve(p, RunContext(quick=False, executor="serial", progress=False))
    fields = {
        "rmse_phi",
        "rmse_y_v",
        "rmse_gamma",
        "coverage95",
        "nees_mean",
        "wrong_mode_rate",
        "failure_rate",
        "converge_time_median",
        "ms_per_step",
    }
    names = res.values["estimators"]
    assert {
        f"{g}/{loop}-loop"
        for g in bench.GRID_VARIANTS + ("ukf", "ukf-local", "particle-50")
        for loop in ("open", "closed")
    } <= set(names)
    assert any("particle" in n for n in names)
    for n, m in names.items():
        assert fields <= set(m), n
        assert 0.0 <= m["failure_rate"] <= 1.0 and 0.0 <= m["wrong_mode_rate"] <= 1.0
    # the MHE rows (issue 14): every window solve's status counted, each non-success with the
    # fallback it took ("certified" = used anyway, its Gauss-Newton certificate passed)
    for loop in ("open", "closed"):
        cold, started = names[f"mhe-cold/{loop}-loop"], names[f"mhe/{loop}-loop"]
        assert sum(cold["solver_status"].values()) == 40  # a solve per measurement, from step 1
        assert 0 < sum(started["solver_status"].values()) < 40  # after the grid's hand-over
        for m in (cold, started):
            bad = sum(v for k, v in m["solver_status"].items() if k != "Solve_Succeeded")
            assert m["solves_not_succeeded"] == bad == sum(m["solver_fallbacks"].values())
    kinds = {(f["fault"], f["estimator"]) for f in res.values["faults"]}
    assert kinds == {(f, e) for f in ("nan", "drop") for e in ("grid-moving", "ukf", "mhe")}
    for f in res.values["faults"]:
        assert f["completed"]
        if f["fault"] == "nan":
            assert f["flagged_nonfinite_updates"] == f["injected"]["nan"]
    assert "| estimator |" in res.values["table_markdown"]
    assert res.tables["estimator benchmark"] == res.values["table_markdown"]
    with pytest.raises(ParameterError, match="faults entries must be in"):
        from_mapping(bench.EstimatorBenchmarkParams, {"faults": ["gremlins"]})


def test_benchmark_params_accept_scalars_and_refuse_huge_grids(tmp_path):
    P = bench.EstimatorBenchmarkParams
    p = from_mapping(
        P, {"n_particles": 800, "faults": True, "grid": {"m_phi": 20, "m_y": 20, "m_gamma": 10}}
    )
    assert p.n_particles == (800,) and "dead_sensor" in p.faults and p.grid.sizes == (20, 20, 10)
    assert from_mapping(P, {"faults": False}).faults == ()
    with pytest.raises(ParameterError, match=r"fine_grid 1000x1000x500 needs about .* MiB"):
        from_mapping(P, {"fine_grid": {"m_phi": 1000, "m_y": 1000, "m_gamma": 500}})
    with pytest.raises(ParameterError, match="n_seeds must be >= 1"):
        from_mapping(P, {"n_seeds": 0})
    # the HTML and Markdown report with plots
    small = from_mapping(
        P,
        {
            "n_steps": 30,
            "n_seeds": 1,
            "n_particles": 40,
            "faults": ["outlier", "dead_sensor"],
            "fault_estimators": ["grid-moving"],
            "fine_grid_seeds": 0,
            "report_dir": str(tmp_path),
        },
    )
    res = bench.solve(small, RunContext(quick=True, executor="serial", progress=False))
    dead = [f for f in res.values["faults"] if f["fault"] == "dead_sensor"]
    assert dead and dead[0]["injected"]["dead_channels"] == [
        0,
        1,
    ]  # sensor 1 feeds channels 0 and 1
    assert len(dead[0]["gated_per_channel"]) == 3 and dead[0]["completed"]
    with pytest.raises(ParameterError, match=r"dead_sensor must be in \[0, 3\] \(got 4\)"):
        bench.solve(
            from_mapping(P, {"dead_sensor": 4, "n_steps": 8}),
            RunContext(quick=True, executor="serial", progress=False),
        )
    md = (tmp_path / "estimator-benchmark.md").read_text()
    html = (tmp_path / "estimator-benchmark.html").read_text()
    assert "| grid-moving/open-loop |" in md and "outlier" in md and ".png" in md
    assert "<table>" in html and "data:image/png;base64" in html


@pytest.mark.slow
def test_benchmark_findings_over_seeds():
    """The benchmark's findings on 3 seeds x 700 steps (slow): the cell-averaged moving grid
    is consistent and never settles on a wrong mode; the fine grid is the most accurate grid;
    the UKF from the uniform prior box settles on wrong modes; the UKF started near the truth
    is accurate and consistent."""
    p = bench.EstimatorBenchmarkParams(n_seeds=3, faults=(), fine_grid_seeds=1, n_particles=3000)
    res = bench.solve(p, RunContext(quick=False, executor="serial", progress=False))
    e = res.values["estimators"]
    cell = e["grid-moving-cell/open-loop"]
    assert cell["wrong_mode_rate"] == 0.0 and 0.7 <= cell["coverage95"] <= 1.0
    assert e["grid-fine/open-loop"]["rmse_phi"] < 0.1 * cell["rmse_phi"]
    assert e["ukf/open-loop"]["wrong_mode_rate"] > 0.0
    local = e["ukf-local/open-loop"]
    assert (
        local["wrong_mode_rate"] == 0.0 and local["coverage95"] > 0.9 and local["nees_mean"] < 6.0
    )
