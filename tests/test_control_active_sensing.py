"""The active-sensing problem: its JSON contract, its certificates, its quick-mode time.

The quick run goes through the console script as a user would run it
(``workbench solve active-sensing --quick --json``); the issue asks for it
to finish in under a minute on the 2-core CI machine.  The keys are the
issue's contract; the values are checked for what they must be whatever the
physics says (medians of converge times are times, rates are rates, every
re-plan is accounted for).
"""

import json
import math
import resource
import subprocess
import sys
import time

import pytest

from workbench.params import ParameterError, from_mapping

STRATEGY_KEYS = ("eq_5_29", "eq_5_30", "best_sinusoid", "active")
METRICS = ("converge_time_median_", "rmse_phi_", "wrong_mode_rate_", "rms_tracking_")


def test_quick_run_through_the_cli(tmp_path):
    out = tmp_path / "active.json"
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench.cli",
            "solve",
            "active-sensing",
            "--quick",
            "--no-progress",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # The budget: under 60 s on the 2-core CI machine.  The machine is shared, so
    # the wall time depends on the other jobs; the CPU time of the run and its workers
    # does not: spread over two cores it must fit in 60 s.
    cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    assert cpu / 2.0 < 60.0, f"active-sensing --quick used {cpu:.1f} CPU s ({wall:.1f} s wall)"
    d = json.loads(out.read_text())
    assert d["status"] == "pass"
    for m in METRICS:
        for s in STRATEGY_KEYS:
            for sfx in ("", "_mhe"):
                v = d[f"{m}{s}{sfx}"]
                if m == "converge_time_median_" and v == "inf":
                    continue  # never converged: reported as infinite (JSON "inf")
                assert isinstance(v, (int, float)), (m, s, v)
                assert 0.0 <= v <= (1.0 if m == "wrong_mode_rate_" else math.inf), (m, s, v)
    assert d["weights"] == [1.0, 3.0, 10.0]
    assert d["best_weight"] in d["weights"] and d["best_weight_mhe"] in d["weights"]
    assert isinstance(d["ipopt_failures"], int) and d["ipopt_failures"] >= 0
    assert d["ipopt_failures"] == sum(d["ipopt_failure_statuses"].values())
    # every re-plan is timed: one per replan_period of every controlled active run
    assert d["replans"] == 2 * 3 * math.ceil((7.0 - 2.0) / 1.0)
    assert 0.0 < d["replan_ms_median"] <= d["replan_ms_max"]
    assert sum(d["mhe_solver_status"].values()) > 0
    assert d["finding"] and "mhe" in d["finding"]


@pytest.mark.parametrize(
    "mapping,match",
    [
        ({"replan_period": 3.0, "horizon": 2.0}, "replan_period"),
        ({"weights": [1.0, -2.0]}, "weights"),
        ({"weights": []}, "weights"),
        ({"estimators": ["grid", "mhe"]}, "estimators"),
        ({"n_seeds": 0}, "n_seeds"),
        ({"horizon": 0.025}, "horizon"),
        ({"best_sinusoid_A0": 0.05}, "best_sinusoid_A0"),
        ({"task_path": "eq_5_31"}, "task_path"),
    ],
)
def test_bad_parameters_are_refused(mapping, match):
    from problems.active_sensing import ActiveSensingParams

    with pytest.raises(ParameterError, match=match):
        from_mapping(ActiveSensingParams, mapping)
