"""The sixth-order fixed-step scheme (``Engine(..., 'rk6')``, ``simulate(method='rk6')``)."""

import math

import numpy as np
import pytest

from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import Engine, new_stats, simulate
from gear_dynamics.model.presets import preset
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.model.validation import ParameterError

CASES = {
    'none': ({}, 0.9, Regime.NONE),
    'single': ({}, 1.2, Regime.SINGLE),
    'double': ({'k_hm1': 2.0}, 0.5, Regime.DOUBLE),
}


def test_the_quintic_extreme_is_exact_for_a_quintic():
    # lambda(t) = quintic with one interior maximum in [0, h]; the refinement must find it.
    h = 0.3
    c = np.array([0.2, 1.5, -4.0, -9.0, 20.0, -11.0])          # lambda = sum c_k t^k
    poly = np.polynomial.Polynomial(c)
    d1, d2 = poly.deriv(), poly.deriv(2)
    roots = [r.real for r in d1.roots() if abs(r.imag) < 1e-12 and 0 <= r.real <= h]
    assert len(roots) == 1
    got = K.quintic_extremum(poly(0), d1(0), d2(0), poly(h), d1(h), d2(h), h)
    assert got == pytest.approx(poly(roots[0]), abs=1e-14)
    # The cubic Hermite (the RK4 refinement) misses it: the quintic one is the point.
    assert abs(K.hermite_extremum(poly(0), d1(0), poly(h), d1(h), h) - got) > 1e-5


def test_an_unknown_scheme_is_refused_by_name():
    with pytest.raises(ParameterError, match='scheme'):
        Engine(preset('paper-light'), 'rk5')


@pytest.mark.parametrize('name', sorted(CASES))
def test_rk6_meets_the_default_accuracy_with_fewer_steps(name):
    overrides, omega_h, regime = CASES[name]
    p = preset('paper-light').replace(**overrides)
    ref = simulate(p, omega_h, method='reference').summary
    # 16 steps (112 stages a period) as accurate as RK4's default 24 (96 stages): 2.5e-3.
    errors = []
    for n in (16, 24):
        fixed = simulate(p, omega_h, method='rk6', steps_per_period=n).summary
        assert fixed.regime == regime and fixed.period == 1
        errors.append(abs(fixed.A - ref.A) / ref.A)
    assert errors[0] < 2.5e-3 and errors[1] < 5e-4


def test_rk6_order_through_impacts(impacting_run):
    """Sixth order through impacts (switch location as RK4's), far better than RK4."""
    p, omega_h, start, ref = impacting_run
    errs = {'rk4': [], 'rk6': []}
    for scheme in errs:
        for n in (32, 64):
            st = start.copy()
            Engine(p, scheme).advance(st, 2 * math.pi / (omega_h * n), 10 * n)
            errs[scheme].append(np.abs(st.y - ref.final.y).max())
    order = math.log2(errs['rk6'][0] / errs['rk6'][1])
    print(f'\nrk6 errors {errs["rk6"]}, observed order {order:.2f}; rk4 {errs["rk4"]}')
    assert order > 5.5
    assert errs['rk6'][0] < errs['rk4'][0] / 10


@pytest.mark.parametrize('alpha', [0.0, 1e-4])
def test_rk6_results_do_not_depend_on_how_the_run_is_cut(alpha):
    p = preset('paper-light')
    start = simulate(p, 1.2, transient_periods=50, periods=1).final
    h = 2 * math.pi / (1.2 * 16)
    runs = []
    for cuts in ([400], [7, 93, 1, 150, 149]):
        st, stats, rows = start.copy(), new_stats(), []
        for c in cuts:
            rows.append(Engine(p, 'rk6').advance(st, h, c, stride=1, alpha=alpha, stats=stats))
        runs.append((st.y, st.clock, stats, np.concatenate(rows)))
    assert runs[0][2][K.S_SWITCHES] > 10                      # impacts in play
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
