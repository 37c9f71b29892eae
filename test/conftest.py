import os
import sys

import pytest

# Tests import the package from the source tree (an editable install puts it there too).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope='session')
def light():
    from gear_dynamics.model.presets import preset
    return preset('paper-light')


@pytest.fixture(scope='session')
def heavy():
    from gear_dynamics.model.presets import preset
    return preset('paper-heavy')


@pytest.fixture(scope='session')
def impacting_run():
    """(params, omega_h, start, reference): 10 double-sided periods (40 flank switches) from a
    settled state, and the tight DOP853 reference of them (the convergence-order tests)."""
    from gear_dynamics.model.engine import simulate, simulate_reference
    from gear_dynamics.model.presets import preset
    p = preset('paper-light').replace(k_hm1=2.0)
    omega_h = 0.5
    start = simulate(p, omega_h, transient_periods=300, periods=1).final
    ref = simulate_reference(p, omega_h, transient_periods=0, periods=10, state=start,
                             rtol=1e-12, atol=1e-13)
    assert ref.summary.switches >= 20                         # impacts in play
    return p, omega_h, start, ref


# Random search is deterministic in CI (CI is set there): the same examples every run, so a red
# build is never a dice roll. `HYPOTHESIS_PROFILE=long make test` searches far longer, at random;
# whatever it finds is kept as an explicit @example; `HYPOTHESIS_PROFILE=explicit` runs those
# kept examples only (to check that one fails without its fix).
from hypothesis import HealthCheck, Phase, settings  # noqa: E402

settings.register_profile('ci', derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=list(HealthCheck))
settings.register_profile('long', max_examples=2000, deadline=None, print_blob=True,
                          suppress_health_check=list(HealthCheck))
settings.register_profile('dev', deadline=None, print_blob=True)
settings.register_profile('explicit', deadline=None, phases=[Phase.explicit],
                          suppress_health_check=list(HealthCheck))
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE')
                      or ('ci' if os.environ.get('CI') else 'dev'))


def examples(n: int) -> int:
    """A test's number of random examples: n, or 10 n under the 'long' profile."""
    return n * (10 if settings().max_examples >= 2000 else 1)


@pytest.fixture
def started():
    """Start in-process sim_node harnesses with ``started(overrides)``
    (:class:`ros_harness.Harness`): every one closed after, whatever the test's outcome."""
    from ros_harness import Harness
    out = []

    def start(overrides):
        h = Harness(overrides)
        out.append(h)
        return h
    try:
        yield start
    finally:
        for h in out:
            h.close()
