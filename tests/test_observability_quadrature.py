"""Time rules: Gauss–Legendre exactness, sampled sums, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.observability import gauss_legendre_rule, sampled_rule
from workbench.params import ParameterError


@settings(max_examples=40, deadline=None)
@given(
    tau=st.floats(0.01, 100.0),
    n_int=st.integers(1, 6),
    order=st.integers(1, 10),
    panels=st.integers(1, 4),
    seed=st.integers(0, 2**31 - 1),
)
def test_gauss_legendre_exact_for_piecewise_polynomials(tau, n_int, order, panels, seed):
    """Exact (to round-off) for any polynomial of degree 2·order − 1 on [0, τ]."""
    rule = gauss_legendre_rule(tau, n_int, order=order, panels=panels)
    coef = np.random.default_rng(seed).normal(size=2 * order)
    poly = np.polynomial.Polynomial(coef)
    exact = poly.integ()(tau) - poly.integ()(0.0)
    approx = np.dot(rule.all_weights, poly(rule.times))
    scale = np.polynomial.Polynomial(np.abs(coef)).integ()(tau)
    assert abs(approx - exact) <= 1e-11 * scale
    assert np.all(np.diff(rule.times) > 0) and rule.times[0] > 0 and rule.times[-1] < tau
    assert rule.all_weights.sum() == pytest.approx(tau, rel=1e-13)


def test_composite_rule_converges_on_smooth_integrand():
    """∫₀² exp(sin 3t) dt: error falls like h^(2·order) with panels (reference: scipy quad)."""
    from scipy.integrate import quad

    f = lambda t: np.exp(np.sin(3 * t))
    ref, _ = quad(f, 0.0, 2.0, epsabs=0, epsrel=1e-13)
    errs = [
        abs(np.dot(r.all_weights, f(r.times)) - ref)
        for r in (gauss_legendre_rule(2.0, 1, order=3, panels=p) for p in (8, 16, 32))
    ]
    assert errs[2] < errs[1] < errs[0]
    assert 40 < errs[0] / errs[1] < 100 and 40 < errs[1] / errs[2] < 100  # order 3: h^6 → 64x


def test_sampled_rule_times_and_weights():
    r = sampled_rule(2.0, 20.0, 10)
    assert r.times.size == 40 and r.times[0] == 0.0
    assert np.allclose(np.diff(r.times), 0.05) and np.allclose(r.all_weights, 0.05)
    assert r.nodes_per_interval == 4 and r.interval == pytest.approx(0.2)


def test_bad_rules():
    with pytest.raises(ParameterError, match=r"order must be in \[1, 64\] \(got 65\)"):
        gauss_legendre_rule(1.0, 1, order=65)
    with pytest.raises(ParameterError, match=r"panels must be >= 1 \(got 0\)"):
        gauss_legendre_rule(1.0, 1, panels=0)
    with pytest.raises(ParameterError, match=r"n_intervals must be >= 1 \(got 0\)"):
        gauss_legendre_rule(1.0, 0)
    with pytest.raises(
        ParameterError, match=r"tau must be a horizon in \(0, 10000\] s \(got 0.0\)"
    ):
        gauss_legendre_rule(0.0)
    with pytest.raises(ParameterError, match=r"sample_rate must be in \[1e-09, 1e\+06\]"):
        sampled_rule(1.0, -20.0)
