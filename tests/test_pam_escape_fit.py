"""The zebrafish escape fitted to a recorded approach (§3.4.1, Fig. 3.6).

References: the recorded range against the independent piecewise kinematics
of ``workbench.pam.zebrafish.range_after_detection``; exact recovery of the
drawn parameters from clean records at any sampling phase; rigid-motion
invariance; the escape angle of a rotated escape; unbiasedness and the
residual level under position noise; failures reported, never used.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.pam import (
    Lognormal,
    StrikeSuccess,
    Trial,
    ZebrafishModel,
    fit_escape_trial,
    range_after_detection,
    read_trials_csv,
    simulate_escape_trial,
    synthetic_escape_trials,
    write_trials_csv,
)
from workbench.params import ParameterError


def zebrafish(v_p, v_t, chi):
    ln = Lognormal(-4.5, 0.5)
    return ZebrafishModel(ln, ln, ln, v_p, v_t, chi, StrikeSuccess(-0.5, 5.0))


@pytest.mark.parametrize("chi", [0.0, 0.2, 0.7, 1.0])
def test_recorded_range_is_the_piecewise_kinematics_of_fig_3_7(chi):
    l, eta, v_p, v_t, t0 = 0.012, 0.3, 0.13, 0.4, 0.0531
    tr = simulate_escape_trial("A", l=l, eta=eta, v_p=v_p, v_t=v_t, chi=chi, t_before=t0)
    r = tr.x_t - tr.x_p
    after = tr.t >= t0
    ref = range_after_detection(zebrafish(v_p, v_t, chi), l, eta, tr.t[after] - t0)
    np.testing.assert_allclose(r[after], ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r[~after], l + v_p * (t0 - tr.t[~after]), rtol=0, atol=1e-15)
    assert tr.t[-1] >= t0 + eta + 0.05 - 2e-3 and np.all(tr.y_p == 0) and np.all(tr.y_t == 0)


@settings(max_examples=40, deadline=None)
@given(
    l=st.floats(2e-3, 0.05),
    eta=st.floats(0.05, 1.0),
    chi=st.floats(0.05, 0.95),
    v_t=st.floats(0.1, 1.0),
    v_p=st.floats(0.05, 0.5),
    phase=st.floats(0.0, 0.999),
)
def test_fit_recovers_the_drawn_escape_exactly(l, eta, chi, v_t, v_p, phase):
    dt = 2e-3
    t0 = 0.05 + phase * dt
    fit = fit_escape_trial(
        simulate_escape_trial("A", l=l, eta=eta, v_p=v_p, v_t=v_t, chi=chi, dt=dt, t_before=t0)
    )
    assert fit.success and fit.status == "converged", fit.message
    assert fit.l == pytest.approx(l, rel=1e-7)
    assert fit.eta == pytest.approx(eta, rel=1e-7)
    assert fit.chi == pytest.approx(chi, abs=1e-7)
    assert fit.v_t == pytest.approx(v_t, rel=1e-7)
    assert fit.v_p == pytest.approx(v_p, rel=1e-12)
    assert fit.t0 == pytest.approx(t0, abs=1e-9)
    assert fit.escape_angle == pytest.approx(0.0, abs=1e-12)
    assert fit.rms < 1e-12


def rigid(tr: Trial, angle, shift, t_shift) -> Trial:
    c, s = np.cos(angle), np.sin(angle)
    rot = lambda x, y: (c * x - s * y + shift[0], s * x + c * y + shift[1])  # noqa: E731
    return Trial(tr.trial_id, tr.t + t_shift, *rot(tr.x_p, tr.y_p), *rot(tr.x_t, tr.y_t))


def test_fit_is_invariant_under_rotation_translation_and_clock_shift():
    tr = simulate_escape_trial("A", l=0.01, eta=0.25, v_p=0.13, v_t=0.4, chi=0.2, t_before=0.0517)
    a = fit_escape_trial(tr)
    b = fit_escape_trial(rigid(tr, 2.1, (0.3, -1.2), 7.0))
    for name in ("l", "eta", "chi", "v_t", "v_p"):
        assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-8), name
    assert b.t0 == pytest.approx(a.t0 + 7.0, abs=1e-9)
    assert b.escape_angle == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("theta", [0.4, -1.1, 2.5])
def test_escape_angle_is_measured_from_the_line_of_sight_away_from_the_predator(theta):
    tr = simulate_escape_trial("A", l=0.015, eta=0.3, v_p=0.13, v_t=0.4, chi=0.3, t_before=0.0503)
    # the prey flees at angle theta from +x (away from the predator closing along +x)
    turned = Trial("A", tr.t, tr.x_p, tr.y_p, tr.x_t * np.cos(theta), tr.x_t * np.sin(theta))
    fit = fit_escape_trial(turned)
    assert fit.success
    assert fit.escape_angle == pytest.approx(theta, abs=1e-9)
    assert fit.l == pytest.approx(0.015, rel=1e-8)
    assert fit.v_t == pytest.approx(0.4, rel=1e-8)


def test_csv_round_trip_gives_the_same_fit(tmp_path):
    rng = np.random.default_rng(3)
    trials, truth = synthetic_escape_trials(
        5, l=Lognormal(-4.5, 0.5), eta=Lognormal(-1.4, 0.5), v_p=0.13, v_t=0.4, chi=0.2, rng=rng
    )
    back = read_trials_csv(write_trials_csv(tmp_path / "approaches.csv", trials))
    fits = [fit_escape_trial(t) for t in back]
    assert [f.trial_id for f in fits] == ["A001", "A002", "A003", "A004", "A005"]
    np.testing.assert_allclose([f.l for f in fits], truth["l"], rtol=1e-8)
    np.testing.assert_allclose([f.eta for f in fits], truth["eta"], rtol=1e-8)
    np.testing.assert_allclose([f.t0 for f in fits], truth["t0"], atol=1e-9)


def test_noisy_records_unbiased_and_residual_at_the_noise_level():
    noise, n = 2e-5, 40  # 20 um tracking noise, 500 frames/s
    rng = np.random.default_rng(7)
    trials, truth = synthetic_escape_trials(
        n,
        l=Lognormal(-4.546, 0.587),
        eta=Lognormal(-1.369, 0.552),
        v_p=0.13,
        v_t=0.4,
        chi=0.2,
        rng=rng,
        noise=noise,
    )
    fits = [fit_escape_trial(t) for t in trials]
    assert all(f.success for f in fits)
    # a correct fit leaves the noise: projected 2-D noise has std `noise` (5 of ~200 dof fitted)
    rms = np.sqrt(np.mean([f.rms**2 for f in fits]))
    assert rms == pytest.approx(noise, rel=0.05)
    for name, true in (
        ("l", truth["l"]),
        ("eta", truth["eta"]),
        ("v_t", 0.4),
        ("chi", 0.2),
        ("v_p", 0.13),
    ):
        rel = np.array([getattr(f, name) for f in fits]) / true - 1
        assert abs(rel.mean()) <= 4 * rel.std(ddof=1) / np.sqrt(n), name  # unbiased
        assert rel.std(ddof=1) < 0.01, name  # and precise


def test_failures_are_reported_with_their_reason():
    tr = simulate_escape_trial("A", l=0.01, eta=0.25, v_p=0.13, v_t=0.4, chi=0.2, t_before=0.05)
    resting = Trial("A", tr.t, tr.x_p, tr.y_p, np.zeros_like(tr.t), tr.y_t)
    cut = tr.t < 0.05 + 0.5 * 0.25
    late = tr.t > 0.05 + 0.2 * 0.25

    def part(mask):
        return Trial("A", *(getattr(tr, c)[mask] for c in ("t", "x_p", "y_p", "x_t", "y_t")))

    for trial, status in (
        (resting, "no-escape"),
        (part(cut), "escape-not-completed"),
        (part(late), "onset-not-recorded"),
    ):
        fit = fit_escape_trial(trial)
        assert not fit.success and fit.status == status, (status, fit.message)
        assert np.isnan(fit.l) and np.isnan(fit.eta)
        assert fit.to_dict()["l"] == "nan"


def test_bad_arguments_name_the_parameter():
    tr = simulate_escape_trial("A", l=0.01, eta=0.25, v_p=0.13, v_t=0.4, chi=0.2)
    with pytest.raises(ParameterError, match="rest_fraction"):
        fit_escape_trial(tr, rest_fraction=0.6)
    with pytest.raises(ParameterError, match="chi"):
        simulate_escape_trial("A", l=0.01, eta=0.25, v_p=0.13, v_t=0.4, chi=1.5)
    with pytest.raises(ParameterError, match="eta"):
        simulate_escape_trial("A", l=0.01, eta=-0.25, v_p=0.13, v_t=0.4, chi=0.2)
    with pytest.raises(ParameterError, match="rng"):
        simulate_escape_trial("A", l=0.01, eta=0.25, v_p=0.13, v_t=0.4, chi=0.2, noise=1e-5)
