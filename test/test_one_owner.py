"""The facts that have one owner, tested where they live: the time grid, the parameter file's
sections, whole mesh periods and their order amplitudes, the command limits, the status."""

import math

from hypothesis import example, given
from hypothesis import strategies as st
import numpy as np
import pytest

from gear_dynamics.dsp.orders import (
    order_basis,
    order_cuts,
    period_windows,
    phase_orders,
    whole_periods,
)
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.time_grid import grid_after, TimeGrid
from gear_dynamics.settings import params_file

# ---------------------------------------------------------------- the time grid

@given(t0=st.integers(0, 2 ** 62), rate=st.sampled_from([20000.0, 44100.0, 1000.0, 12345.6]),
       k=st.integers(0, 10 ** 9))
@example(t0=1_700_000_000_123_456_789, rate=12345.6, k=999_999_999)
# Found by this test: sample 1 of 44.1 kHz lies at 22676 ns (22675.7 rounded up), and the old
# rule (ceil of the exact time) put a stamp of 22676 ns on sample 2.
@example(t0=0, rate=44100.0, k=1)
def test_a_sample_is_found_again_from_its_own_time(t0, rate, k):
    grid = TimeGrid(t0, rate)
    t_ns = grid.sample_ns(k)
    assert grid.first_at_or_after(t_ns) == k
    assert grid.nearest(t_ns) == k
    assert grid.first_at_or_after(t_ns + 1) == k + 1          # one ns later: the next one
    assert grid.last_at_or_before_ns(t_ns) == k               # in ns, exact at an epoch stamp
    assert grid.last_at_or_before_ns(t_ns - 1) == k - 1
    assert grid.last_at_or_before_ns(grid.sample_ns(k + 1) - 1) == k
    assert grid.sample_ns(np.array([k, k + 1])).tolist() == [t_ns, grid.sample_ns(k + 1)]


@given(t0=st.integers(-2 ** 62, 2 ** 62), offset=st.integers(-2 ** 52, 2 ** 52),
       rate=st.sampled_from([20000.0, 10000.0, 1000.0, 40000.0, 50000.0, 1e9]))
@example(t0=1_700_000_000_000_000_123, offset=50_000, rate=20000.0)
# Found by this test with offsets up to 2^62 ns: at 1 GHz, sample 2^53 lies beyond float64's
# integers (sample_ns rounds k * 1e9 / rate in float64); the grid is defined within 2^52 ns
# (52 days) of its origin, which a skip or a clock jump re-anchors.
@example(t0=0, offset=-2 ** 52, rate=1e9)
def test_any_stamp_finds_the_first_sample_at_or_after_it(t0, offset, rate):
    """Also where the rate divides 1e9 (the integer path every measured input takes)."""
    grid = TimeGrid(t0, rate)
    t = t0 + offset
    k = grid.first_at_or_after(t)
    assert grid.sample_ns(k) >= t > grid.sample_ns(k - 1)


def test_the_grid_after_a_run_follows_its_last_skip_or_clock_jump():
    start = 1_000_000_000
    events = [RunEvent(10, 'torque', start, value=1.0), RunEvent(50, 'skip', start + 7, samples=5),
              RunEvent(60, 'speed', start + 7, value=2.0),
              RunEvent(80, 'origin', start - 3_000)]
    assert grid_after(events, start, 20000.0) == TimeGrid(start - 3_000, 20000.0)
    assert grid_after(events[:3], start, 20000.0).t0_ns == start + 7
    assert grid_after(events[:1], start, 20000.0).t0_ns == start


def test_the_real_time_core_uses_the_grid():
    v = VirtualGearPair(PhysicalParams(), 400.0, t0=12.5)
    v.advance_to(12.51)
    assert v.grid == TimeGrid(12_500_000_000, v.config.sample_rate)
    k = v.sample_index
    assert v.sample_ns(k) == v.grid.sample_ns(k) and v.sample_index_at(v.sample_ns(k) * 1e-9) == k


# ---------------------------------------------------------------- the parameter file

@pytest.mark.parametrize('key, fqn, applies', [
    ('/**', '/sim_node', True), ('/**', '/rig1/sim_node', True),
    ('sim_node', '/sim_node', True), ('/sim_node', '/sim_node', True),
    ('sim_node', '/rig1/sim_node', True),          # a bare node name: any namespace
    ('/*/sim_node', '/rig1/sim_node', True), ('/*/sim_node', '/sim_node', False),
    ('/**/sim_node', '/a/b/sim_node', True), ('/rig1/sim_node', '/rig2/sim_node', False),
    ('other_node', '/sim_node', False), ('/rig1/*', '/rig1/sim_node', True),
])
def test_which_sections_of_a_parameter_file_apply_to_a_node(key, fqn, applies):
    assert params_file.section_applies(key, fqn) is applies


def test_the_command_line_reads_a_file_the_node_reads_with_the_later_section_winning(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text('/**:\n  ros__parameters:\n    gear: {khm1: 3.0e+8, ch: 100.0}\n'
                    '/*/sim_node:\n  ros__parameters:\n    gear: {khm1: 4.0e+8}\n'
                    'other:\n  ros__parameters:\n    gear: {khm1: 9.0e+8}\n')
    values = params_file.load(str(path), '/rig1/sim_node')
    assert values == {'gear.khm1': 4.0e8, 'gear.ch': 100.0}
    assert params_file.load(str(path))['gear.khm1'] == 3.0e8      # /sim_node: only /**
    only_wild = tmp_path / 'wild.yaml'
    only_wild.write_text('/*/sim_node:\n  ros__parameters:\n    gear: {khm1: 4.0e+8}\n')
    with pytest.raises(ValueError, match='no ros__parameters for /sim_node'):
        params_file.load(str(only_wild))


def test_gear_values_give_the_gear_set_back():
    phys = PhysicalParams(khm1=2.5e8, e_r=(1e-6, 2e-7), T1v=())
    values = params_file.gear_values(phys)
    assert all(k.startswith(params_file.GEAR_PREFIX) for k in values)
    assert params_file.gear_set(values) == phys
    with pytest.raises(ParameterError, match='gear.khm'):
        params_file.gear_set({'gear.khm': 1.0})


# ---------------------------------------------------------------- whole mesh periods, orders

def test_the_order_amplitudes_of_both_estimators_agree_through_a_run_up():
    fs, z1 = 20000.0, 25
    t = np.arange(0, 2.0, 1 / fs)
    speed = 100.0 + 40.0 * t                                   # rad/s, a run-up
    phi = z1 * (100.0 * t + 20.0 * t ** 2)                     # mesh phase, rad
    a = {1: 2e-6, 2: 5e-7, 3: 1e-7}
    x = sum(amp * np.cos(k * phi + 0.3 * k) for k, amp in a.items())
    x_rate = sum(-amp * k * z1 * speed * np.sin(k * phi + 0.3 * k) for k, amp in a.items())
    w = period_windows(phi, 16)
    assert w.size > 10 and np.all(np.diff(w) > 0)
    fast = phase_orders(x, phi, w, 3)
    # With the basis computed once (a fit's many candidates on one phase): the same bits.
    np.testing.assert_array_equal(phase_orders(x, phi, w, 3, order_basis(phi[:w[-1]], 3)), fast)
    cuts = order_cuts(t, x, x_rate, phi - phi[0], z1, orders=3, window_periods=16)
    for k, amp in a.items():
        assert np.allclose(fast[:, k - 1], amp, rtol=0.01), k
        assert np.allclose(cuts['orders'][k], amp, rtol=0.01), k


def test_whole_periods_count_from_the_first_period_boundary():
    phi = np.linspace(0.5, 2 * math.pi * 7.2, 1000)
    first, n = whole_periods(phi)
    assert first == pytest.approx(2 * math.pi) and n == 6
    assert period_windows(phi[:10], 16).size < 2                 # not one whole window


# ---------------------------------------------------------------- the command limits

def test_the_command_limits_are_the_configs():
    cfg = RealtimeConfig(torque_limit=500.0, speed_min=0.0, speed_max=2000.0,
                         standstill_speed=0.5)
    assert cfg.check_torque(-500.0) == -500.0
    with pytest.raises(ParameterError, match=r'\|torque\| <= torque_limit = 500 N\*m'):
        cfg.check_torque(500.5)
    assert cfg.check_speed(0.3) == 0.0                          # below standstill: 0
    assert cfg.check_speed(-0.3, measured=True) == 0.0          # encoder noise about 0
    with pytest.raises(ParameterError, match='reverse rotation'):
        cfg.check_speed(-0.3)
    with pytest.raises(ParameterError, match=r'\[0, 2000\] rad/s'):
        cfg.check_speed(2500.0)
    v = VirtualGearPair(PhysicalParams(), 400.0, config=cfg)
    with pytest.raises(ParameterError, match='torque_limit = 500'):
        v.command_torque(900.0)


def test_a_refused_command_names_the_ros_parameter_of_the_limit():
    parameters = pytest.importorskip('gear_dynamics.ros.parameters')
    try:
        RealtimeConfig(torque_limit=500.0).check_torque(900.0, 'torque')
    except ParameterError as e:
        line = parameters.refusal(e)
    assert line == ('operating_point.torque = 900.0 N*m is not allowed: '
                    '|torque| <= limits.torque_max = 500 N*m')


# ---------------------------------------------------------------- the node's status, without ROS

def test_the_status_level_follows_the_worst_thing_in_the_interval():
    from gear_dynamics.ros.diagnostics import gear_status, InputState, TickStats
    v = VirtualGearPair(PhysicalParams(), 400.0)
    v.advance_to(0.05)
    rejected = dict.fromkeys(('torque_command', 'speed_command', 'speed_measured',
                              'torque_measured', 'parameters'), 0)
    quiet = [InputState('speed', 'speed_command', False, False, v.speed_input, 0),
             InputState('torque', 'torque_command', False, False, v.torque_input, 0)]
    st = TickStats()
    st.count_tick(0.01, 0.001, 0.002, 0.01, False)
    level, msg, values = gear_status(v, st, 0.01, rejected, quiet, {}, '')
    assert (level, msg) == ('OK', 'running')
    assert values['recording'] == 'off' and values['ticks'] == 1
    assert values['real_time_factor'] == pytest.approx(1.0)
    st.count_tick(0.01, 0.05, 0.002, 0.01, False)             # ended 50 ms behind: missed
    assert gear_status(v, st, 0.02, rejected, quiet, {}, '')[:2] == ('WARN', '1 missed deadlines')
    assert gear_status(v, st, 0.02, rejected, quiet, {}, 'disk full')[:2] == (
        'ERROR', 'recording: disk full')
    st.new_interval(0.0)
    waiting = [InputState('speed', '/rig/speed', True, True, v.speed_input, 3), quiet[1]]
    level, msg, values = gear_status(v, st, 1.0, rejected, waiting, {}, '')
    assert (level, msg) == ('WARN', 'no measurement yet on /rig/speed')
    assert values['speed_input_pending'] == 3 and 'torque_input_pending' not in values


def test_the_command_line_takes_the_sections_of_a_namespaced_node(tmp_path):
    from gear_dynamics import bag
    from gear_dynamics.cli import main
    rig = tmp_path / 'rig.yaml'
    rig.write_text('/*/sim_node:\n  ros__parameters:\n    gear: {khm1: 3.0e+8}\n'
                   '    operating_point: {torque: 150.0}\n')
    args = ['runup', '--params-file', str(rig), '--from', '2000', '--to', '2050', '--rate',
            '1000', '--dwell', '0.05', '--out', str(tmp_path / 'runs'), '--no-progress']
    assert main(args) == 2                                 # /sim_node: no section applies
    assert main(args + ['--node', '/rig1/sim_node']) == 0
    (made,) = (tmp_path / 'runs').iterdir()
    rec = bag.read(str(made))
    assert rec.gear_set().khm1 == 3.0e8 and rec.metadata['snapshot']['torque'] == 150.0
