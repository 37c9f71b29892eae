"""Input fuzzing of sim_node: thousands of command sequences and parameter updates.

Inputs enter through the node's own entry points (the subscription callback the executor calls,
and set_parameters_atomically, which the SetParameters service calls), with simulated-time ticks
in between, so thousands of inputs run in seconds. The node must never raise, every published
value must stay finite, every rejection must be counted, and valid commands must still work.
"""

import math

from conftest import examples
from hypothesis import example, given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import Harness  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

# The storm and the check after it share one node and its counts: one test process, in order
# (pytest-xdist's loadgroup, which the Makefile selects, keeps a group on one worker).
pytestmark = [pytest.mark.ros, pytest.mark.xdist_group('node_storm')]

values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-300, -1e-300, 1e308, -1e308,
                     5e3, -5e3, 1999.9, -1999.9, 2000.0, 2000.0001, 1.0, 0.999, 2000.1]),
    st.floats(min_value=-3000, max_value=3000))
commands = st.tuples(st.sampled_from(['torque', 'speed']), values)
burst = st.lists(commands, min_size=1, max_size=60)      # far above the timer rate
param_updates = st.lists(st.tuples(
    st.sampled_from(['gear.khm1', 'gear.khm2', 'gear.K_1x', 'gear.m1', 'gear.ch',
                     'gear.backlash_half', 'limits.torque_max', 'limits.speed_min',
                     'limits.speed_max', 'operating_point.torque', 'rates.sample_rate',
                     'gear.khr1', 'record.compression', 'gear.nonexistent']),
    st.one_of(values, st.text(max_size=5), st.booleans(), st.integers(-10, 10),
              st.lists(st.floats(allow_nan=True), max_size=3))), max_size=4)


class Counter:
    tried = 0
    rejected = 0
    params_tried = 0
    params_rejected = 0


@pytest.fixture(scope='module')
def harness():
    h = Harness()
    yield h
    print(f'\nfuzzed sim_node with {Counter.tried} commands ({Counter.rejected} rejected) and '
          f'{Counter.params_tried} parameter updates ({Counter.params_rejected} refused)')
    h.close()


def _valid(node, kind, v):
    cfg = node.sim.config
    if not isinstance(v, float) or not math.isfinite(v):
        return False
    if kind == 'torque':
        return -cfg.torque_limit <= v <= cfg.torque_limit
    return cfg.speed_min <= v <= cfg.speed_max


# What random search once found stays here: a real where a list of reals is declared; a
# vanishing speed_min (its impact window overflowed an int); a tiny gear.khm1 (a huge scaled load);
# a half backlash of 3.5e-206 m (the static TE was 1e200 b: every sample counted as runaway);
# one of 1e-308 m (every length overflowed: b is now at least 1 nm); a vanishing drive-flank
# stiffness at no torque (the runaway limit's infinite deflection per load times 0 was NaN:
# every sample a runaway, nothing published); a soft drive flank under load (a state running
# away finite, under a runaway limit its huge deflection per load made infinite: a shaft angle
# of 7e110 rad asked the tachometer for a buffer beyond numpy's largest).
@example(bursts=[([('torque', 96.25)], [('gear.khr1', 0.0), ('gear.khm1', 1e-12)], False),
                 ([('speed', 1694.96)], [], False)])
@example(bursts=[([('torque', 0.0)], [('gear.khr1', 0.0), ('gear.khm1', 1e-300)], False)])
@example(bursts=[([('torque', 0.0)], [('gear.khr1', 0.0)], False)])
@example(bursts=[([('torque', 0.0)], [('gear.backlash_half', 3.533535881229472e-206)], False)])
@example(bursts=[([('torque', 2000.0)], [('gear.backlash_half', 1.1125369292536007e-308),
                                        ('gear.khm1', 0.08), ('gear.ch', 5.94e-166)], False)])
@example(bursts=[([], [('limits.speed_min', 5e-324)], False)])
@example(bursts=[([('torque', 0.0)], [('gear.khm1', 1264.4738882452793)], False)])
@settings(max_examples=examples(300), deadline=None, suppress_health_check=list(HealthCheck))
@given(bursts=st.lists(st.tuples(burst, param_updates, st.booleans()), min_size=1,
                       max_size=4))
def test_the_node_survives_any_input_storm(harness, bursts):
    h = harness
    node = h.node
    for cmds, updates, atomic in bursts:
        for kind, v in cmds:
            before = node.rejected[f'{kind}_command']
            expect_ok = _valid(node, kind, v)
            node._on_command(kind, Float64(data=float(v)))        # never raises
            Counter.tried += 1
            rejected = node.rejected[f'{kind}_command'] - before
            assert rejected == (0 if expect_ok else 1)
            Counter.rejected += rejected
        params = []
        for name, v in updates:
            try:
                params.append(Parameter(name, value=v))
            except (TypeError, ValueError):
                continue                                          # not even a ROS value
        # One at a time, or as one (possibly inconsistent) set applied atomically.
        for group in ([params] if atomic and params else [[p] for p in params]):
            before = node.rejected['parameters']
            Counter.params_tried += 1
            try:
                result = node.set_parameters_atomically(group)
            except rclpy.exceptions.ParameterNotDeclaredException:
                result = None
            refused = result is None or not result.successful
            assert node.rejected['parameters'] - before == int(refused)
            Counter.params_rejected += int(refused)
        n = len(h.got['samples'])
        index = node.sim.sample_index
        h.step(0.01)
        assert node.sim.sample_index >= index + 200               # still simulating
        if not h.wait_for(lambda n=n: len(h.got['samples']) > n):   # and still publishing
            print('not publishing (samples before/after, index now/before, subscribers, ticks, '
                  'clock, harness time, model time, config, dte count):',
                  n, len(h.got['samples']), node.sim.sample_index, index,
                  node.pubs['dte_samples'].get_subscription_count(), node.stats.ticks,
                  node.get_clock().now().nanoseconds, h.now, node.sim.time,
                  node.sim.config, len(h.got['dte']), node.sim.health, node.sim.pinion_speed,
                  node.sim.torque, node.sim.phys.khm1, node.sim.phys.backlash_half,
                  node.sim.phys.K_1x, node.sim.phys.ch, node.sim.phys.m1)
            raise AssertionError('not publishing')
        last = h.got['samples'][-1]
        data = np.frombuffer(bytes(last.data), '<f8')
        assert np.all(np.isfinite(data))
        assert math.isfinite(h.got['dte'][-1].data)
        f = h.got['force'][-1].wrench
        assert all(map(math.isfinite, (f.force.x, f.force.y, f.force.z, f.torque.x)))
        assert all(map(math.isfinite, h.got['joints'][-1].position))


def test_after_the_storm_valid_commands_work_and_counts_match(harness):
    h = harness
    node = h.node
    # Put sane limits back (the storm may have moved them), then command a known state.
    result = node.set_parameters_atomically([
        Parameter('limits.torque_max', value=2000.0), Parameter('limits.speed_min', value=1.0),
        Parameter('limits.speed_max', value=2000.0),
        Parameter('operating_point.torque', value=100.0),
        Parameter('operating_point.speed', value=400.0)])
    assert result.successful, result.reason
    h.send(h.torque_pub, 150.0)
    h.send(h.speed_pub, 420.0)
    h.step(0.2)
    assert node.sim.torque == 150.0 and node.sim.pinion_speed == pytest.approx(420.0)
    h.step(1.0)
    vals = {kv.key: kv.value for kv in h.got['diag'][-1].status[0].values}
    assert int(vals['rejected_torque_commands']) + int(vals['rejected_speed_commands']) == \
        Counter.rejected
    assert int(vals['rejected_parameters']) == Counter.params_rejected
    assert Counter.tried >= 1000
