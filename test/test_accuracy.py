"""Accuracy of the fixed-step engine against the tight adaptive reference, and its order."""

import math

import numpy as np
import pytest

from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import (
    DEFAULT_STEPS_PER_PERIOD,
    Engine,
    simulate,
)
from gear_dynamics.model.presets import preset
from gear_dynamics.model.steady_state import Regime

CASES = {
    'none': ({}, 0.9, Regime.NONE),
    'single': ({}, 1.2, Regime.SINGLE),
    'double': ({'k_hm1': 2.0}, 0.5, Regime.DOUBLE),
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_default_step_within_half_a_percent_of_reference(name):
    overrides, omega_h, regime = CASES[name]
    p = preset('paper-light').replace(**overrides)
    fixed = simulate(p, omega_h).summary
    ref = simulate(p, omega_h, method='reference').summary
    assert ref.regime == regime and fixed.regime == regime
    assert ref.period == 1 and fixed.period == 1            # periodic steady states
    assert fixed.A == pytest.approx(ref.A, rel=5e-3)
    # What the default actually achieves (0.2 % in the worst regime): a 2.5x margin.
    assert abs(fixed.A - ref.A) / ref.A < 2.5e-3


def _state_error(p, omega_h, start, n, periods=10):
    st = start.copy()
    Engine(p).advance(st, 2 * math.pi / (omega_h * n), periods * n)
    return st


def test_observed_convergence_order_with_switch_location(impacting_run):
    """Fourth order through impacts; plain RK4 (no switch location) is far less accurate."""
    p, omega_h, start, ref = impacting_run
    errs, plain = [], []
    for n in (64, 128, 256):
        errs.append(np.abs(_state_error(p, omega_h, start, n).y - ref.final.y).max())
        st = start.copy()
        m = Engine(p).model
        K.advance_plain_rk4(st.y, st.clock, 2 * math.pi / (omega_h * n), 10 * n, m.arrays)
        plain.append(np.abs(st.y - ref.final.y).max())
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    plain_orders = [math.log2(plain[i] / plain[i + 1]) for i in range(2)]
    print(f'\nswitch-located RK4: errors {errs}, observed order {orders}')
    print(f'plain RK4:          errors {plain}, observed order {plain_orders}')
    assert min(orders) > 3.5
    assert errs[-1] < plain[-1] / 20


def test_default_step_is_what_the_docs_say_and_what_simulate_uses(light):
    import pathlib

    from gear_dynamics.model.engine import simulate
    readme = (pathlib.Path(__file__).resolve().parents[1] / 'README.md').read_text()
    assert f'Default step: {DEFAULT_STEPS_PER_PERIOD} steps per mesh period' in readme
    a = simulate(light, 1.1, transient_periods=20, periods=10).summary
    b = simulate(light, 1.1, transient_periods=20, periods=10,
                 steps_per_period=DEFAULT_STEPS_PER_PERIOD).summary
    c = simulate(light, 1.1, transient_periods=20, periods=10,
                 steps_per_period=DEFAULT_STEPS_PER_PERIOD + 8).summary
    assert a.A == b.A and a.A != c.A
