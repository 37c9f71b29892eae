"""sim_node in-process: commands in, outputs out, against the engine; rejections; services."""

import math

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from ros_harness import Harness  # noqa: E402

from gear_dynamics.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair  # noqa: E402

pytestmark = pytest.mark.ros
B = PhysicalParams().backlash_half


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


def diag_values(h):
    h.step(1.0)                   # diagnostics come at 1 Hz
    assert h.got['diag'], 'no diagnostics'
    return {kv.key: kv.value for kv in h.got['diag'][-1].status[0].values}, h.got['diag'][-1]


def test_outputs_equal_the_engine_for_the_same_command_history(harness):
    h = harness
    h.step(0.05)
    h.send(h.torque_pub, 150.0)
    h.step(0.05)
    h.send(h.speed_pub, 450.0)
    h.step(0.1)
    got = h.samples()
    node = h.node
    assert got['t'].size > 0 and np.all(np.diff(got['t']) > 0)
    # Exact sample times on the grid: consecutive samples 1/sample_rate apart.
    np.testing.assert_allclose(np.diff(got['t']), 1 / 20000.0, rtol=1e-6)
    assert len(node.command_log) == 2

    # The same history offline, on the core.
    fs = node.sim.config.sample_rate
    first_index = int(round((got['t'][0] - node.sim._t0) * fs))
    v = VirtualGearPair(node.sim.phys, 392.7, RealtimeConfig(), t0=node.sim._t0)
    v.command_torque(PhysicalParams().T1m)
    v.reset()
    parts = []
    for index, kind, value in node.command_log:
        parts.append(v.advance_to_index(index))
        (v.command_torque if kind == 'torque' else v.command_speed)(value)
    parts.append(v.advance_to_index(node.sim.sample_index))
    dte = np.concatenate([p.dte for p in parts])
    force = np.concatenate([p.mesh_force for p in parts])
    idx = np.concatenate([p.index for p in parts])
    sel = idx >= first_index
    assert idx[sel][0] == first_index and sel.sum() == got['dte'].size
    np.testing.assert_array_equal(got['dte'], dte[sel])
    np.testing.assert_array_equal(got['mesh_force'], force[sel])
    # The scalar topic is the last sample of each batch.
    assert h.got['dte'][-1].data == got['dte'][-1]
    assert node.sim.pinion_speed == pytest.approx(450.0)


def test_mean_mesh_moment_balances_the_input_torque(harness):
    h = harness
    h.send(h.torque_pub, 200.0)
    h.step(0.3)
    n0 = len(h.got['samples'])
    h.step(0.3)
    s = [m for m in h.got['samples'][n0:]]
    from gear_dynamics.ros.messages import cloud_samples
    force = np.concatenate([cloud_samples(m)['mesh_force'] for m in s])
    a3 = PhysicalParams().geometry.directions[2]
    moment = -a3 * force * PhysicalParams().rm1
    assert np.mean(moment) == pytest.approx(-200.0, rel=0.01)
    w = h.got['force'][-1].wrench
    assert w.torque.x == pytest.approx(w.force.z * PhysicalParams().rm1)
    assert h.got['force'][-1].header.frame_id == 'gear_mesh'


def test_negative_torque_loads_the_coast_flank(harness):
    h = harness
    h.send(h.torque_pub, -250.0)
    h.step(0.4)
    n0 = len(h.got['samples'])
    h.step(0.2)
    from gear_dynamics.ros.messages import cloud_samples
    d = [cloud_samples(m) for m in h.got['samples'][n0:]]
    dte = np.concatenate([x['dte'] for x in d])
    force = np.concatenate([x['mesh_force'] for x in d])
    assert np.mean(dte) < -B and np.mean(force) < 0
    j = h.got['joints'][-1]
    assert j.name == ['pinion', 'gear'] and j.effort[0] == pytest.approx(-250.0)


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, 1e9])
def test_rejected_torque_keeps_the_last_valid_command(harness, value):
    h = harness
    h.send(h.torque_pub, 120.0)
    h.send(h.torque_pub, value)
    h.send(h.speed_pub, value)
    h.step(0.1)
    assert h.node.sim.torque_target == 120.0
    vals, _ = diag_values(h)
    assert vals['rejected_torque_commands'] == '1' and vals['rejected_speed_commands'] == '1'
    assert int(vals['rejected_inputs']) >= 2
    n = len(h.got['samples'])
    h.step(0.05)
    assert len(h.got['samples']) > n          # still publishing
    assert all(np.isfinite(h.samples()['dte']))


def test_parameters_through_the_service(harness):
    h = harness
    res = h.set_parameters({'gear.khm1': -5.0})
    assert not res[0].successful
    res = h.set_parameters({'gear.m1': 0.0})
    assert not res[0].successful and 'm1' in res[0].reason
    res = h.set_parameters({'limits.torque_max': 50.0})   # below the operating torque
    assert not res[0].successful and 'operating_point.torque' in res[0].reason
    # A stiffness so high the real-time step would be unstable is refused with the reason.
    res = h.set_parameters({'gear.K_1x': 1e14})
    assert not res[0].successful and 'h*w_max' in res[0].reason
    res = h.set_parameters({'rates.sample_rate': 1000.0})  # read-only
    assert not res[0].successful
    vals, _ = diag_values(h)
    assert int(vals['rejected_parameters']) == 5
    # An undeclared name is refused and counted too.
    assert not h.set_parameters({'gear.nonexistent': 1.0})[0].successful
    vals, _ = diag_values(h)
    assert int(vals['rejected_parameters']) == 6
    # A valid live change takes effect without a restart.
    res = h.set_parameters({'gear.khm1': 3e8})
    assert res[0].successful
    assert h.node.sim.phys.khm1 == 3e8
    res = h.set_parameters({'operating_point.torque': 50.0})
    assert res[0].successful and h.node.sim.torque_target == 50.0
    n = len(h.got['samples'])
    h.step(0.05)
    assert len(h.got['samples']) > n


def test_reset_service_and_diagnostics(harness):
    from std_srvs.srv import Trigger
    h = harness
    h.send(h.speed_pub, 480.0)
    h.step(0.2)
    res = h.call(h.reset_cli, Trigger.Request())
    assert res.success and '480' in res.message
    assert h.node.sim.state.y[7:].tolist() == [0.0] * 7       # at rest again
    vals, arr = diag_values(h)
    status = arr.status[0]
    assert status.level == b'\x00' and status.hardware_id == 'virtual_gear_pair'
    assert vals['regime'] in ('none', 'single', 'double')
    assert float(vals['real_time_factor']) > 0 and int(vals['ticks']) > 10
    assert int(vals['missed_deadlines']) == 0


def test_impact_state_follows_the_regime():
    # At omega_h = 1.2 on the light preset the pair rattles (single-sided impacts).
    h = Harness({'preset.name': 'paper-light', 'preset.omega_h': 1.2})
    try:
        h.step(1.0)
        assert h.got['impact'][-1].data == 1
        h.send(h.torque_pub, 400.0)     # heavy load: the teeth stay in contact
        h.step(1.0)
        assert h.got['impact'][-1].data == 0
    finally:
        h.close()


def test_runaway_state_resets_and_reports_error(harness):
    h = harness
    h.step(0.05)
    h.node.sim.state.y[6] = np.nan          # a numerical fault inside the model
    h.step(0.05)
    assert h.node.sim.health.resets == 1
    assert np.all(np.isfinite(h.samples()['dte']))
    h.step(1.0)
    errors = [a.status[0] for a in h.got['diag'] if a.status[0].level == b'\x02']
    assert errors and 'non-finite' in errors[0].message
