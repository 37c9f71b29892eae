"""sim_node in-process: commands in, outputs out, against the engine; rejections; services."""

import math

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from ros_harness import Harness  # noqa: E402

from gear_dynamics.model.params import DEFAULT_TORQUE, PhysicalParams  # noqa: E402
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
    assert len([e for e in node.event_log if e.kind in ('torque', 'speed')]) == 2

    # The same history offline, on the core.
    v = VirtualGearPair(node.sim.phys, 392.7, config=RealtimeConfig(), t0=0.0)
    out = v.replay([e for e in node.event_log if e.kind != 'origin'],
                   node.sim.sample_index)
    first = int(np.flatnonzero(out.t_ns - out.t_ns[0] == 0)[0])   # both grids start at 0
    index = np.round((got['t'] - got['t'][0]) * 20000).astype(int)
    offset = node.sim.sample_index - index[-1]
    np.testing.assert_array_equal(got['dte'], out.dte[index + offset - out.index[0] + first])
    np.testing.assert_array_equal(got['mesh_force'],
                                  out.mesh_force[index + offset - out.index[0] + first])
    # The scalar topic is the mean of the last batch (an honest reduction, no aliasing).
    last = h.got['samples'][-1]
    from gear_dynamics.ros.messages import cloud_samples
    assert h.got['dte'][-1].data == pytest.approx(float(np.mean(cloud_samples(last)['dte'])),
                                                  rel=1e-12)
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
    res = h.set_parameters({'gear.khm_1': 3e8})
    assert "did you mean 'gear.khm1'" in res[0].reason
    # What `ros2 param set /sim_node gear.khm1 3e8` sends (YAML 1.1 reads 3e8 as a string) is
    # refused with the way out; an integer for a real is taken as that real.
    res = h.set_parameters({'gear.khm1': '3e8'})
    assert not res[0].successful and 'write 3.0e+8' in res[0].reason
    res = h.set_parameters({'gear.khm1': 250000000})
    assert res[0].successful and h.node.sim.phys.khm1 == 2.5e8
    # A refusal names the ROS parameter in SI, not the core's dimensionless key.
    res = h.set_parameters({'gear.khr1': [5e9]})
    assert not res[0].successful
    assert res[0].reason.startswith('gear.khr1 = [5000000000.0] N/m is not allowed'), \
        res[0].reason
    res = h.set_parameters({'gear.khm1': 1e12})
    assert res[0].reason.startswith('gear.khm1: refused, the fixed real-time step'), \
        res[0].reason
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
    assert status.name == '/sim_node: gear model'
    # The regime reported is the one the published samples of the window show.
    from gear_dynamics.model.steady_state import classify_regime
    window = int(math.ceil(20 * 20000 / (36 * 480.0 / (2 * math.pi))))
    dte = h.samples()['dte'][-window:]
    assert vals['regime'] == classify_regime(dte.min(), dte.max(), B, DEFAULT_TORQUE).label
    # Every simulated tick counted up to the diagnostics' stamp (the first tick only anchors the
    # grid; the diagnostics timer may run just before or after the tick of the same instant).
    stamp = arr.header.stamp.sec + 1e-9 * arr.header.stamp.nanosec
    expected = round((stamp - 1000.0) / 0.01) - 1
    assert int(vals['ticks']) in (expected - 1, expected)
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


@pytest.mark.parametrize('speed', [250.0, 392.7, 700.0])
def test_100hz_topics_are_honest_means_of_the_full_rate_signal(speed):
    """The mesh frequency (2 250 Hz at 392.7 rad/s) is far above the 100 Hz publish rate: the
    last sample of each tick would alias, the tick mean does not."""
    h = Harness({'operating_point.speed': speed})
    try:
        h.step(0.3)                                   # past the start transient
        n_dte, n_force, n_samples = len(h.got['dte']), len(h.got['force']), len(
            h.got['samples'])
        h.step(2.0)
        assert h.wait_for(lambda: len(h.got['dte']) >= n_dte + 200)
        from gear_dynamics.ros.messages import cloud_samples
        full = [cloud_samples(m) for m in h.got['samples'][n_samples:n_samples + 200]]
        full_dte = np.concatenate([f['dte'] for f in full])
        full_force = np.concatenate([f['mesh_force'] for f in full])
        dte = np.array([m.data for m in h.got['dte'][n_dte:n_dte + 200]])
        a3 = PhysicalParams().geometry.directions[2]
        fz = np.array([m.wrench.force.z for m in h.got['force'][n_force:n_force + 200]])
        assert dte.mean() == pytest.approx(full_dte.mean(), rel=2e-3)
        assert (fz / -a3).mean() == pytest.approx(full_force.mean(), rel=2e-3)
        p2p = [m.data for m in h.got['p2p']][-1]
        last = full[-1]['dte']
        assert p2p == pytest.approx(last.max() - last.min(), rel=1e-12)
    finally:
        h.close()


def test_diagnostics_name_the_node_by_its_namespace():
    """Two rigs (or a twin beside a replay) on one /diagnostics are told apart by the name."""
    h = Harness(namespace='rig1')
    try:
        _, arr = diag_values(h)
        assert arr.status[0].name == '/rig1/sim_node: gear model'
    finally:
        h.close()


def test_the_node_creates_every_topic_as_the_layout_table_says(harness):
    """Names, types and QoS come from bag.layout.TOPICS: the table the run-up and the recorder
    also read, so a recording and the live node cannot disagree."""
    from rclpy.qos import ReliabilityPolicy

    from gear_dynamics.bag.layout import TOPICS
    from gear_dynamics.ros.messages import message_class
    node = harness.node
    endpoints = node.recorded_endpoints()
    # dte_full: full_rate.per_sample_topic only; the bearing forces: full_rate.bearings only;
    # the encoders: full_rate.encoders only.
    assert set(endpoints) == set(TOPICS) - {'dte_full', 'pinion_bearing', 'gear_bearing',
                                            'bearing_samples', 'encoder_samples', 'track'}
    for key, endpoint in endpoints.items():
        topic = TOPICS[key]
        assert endpoint.topic_name == node.resolve_topic_name(topic.name), key
        assert endpoint.msg_type is message_class(topic.type), key
        assert endpoint.qos_profile.depth == topic.depth, key
        assert (endpoint.qos_profile.reliability == ReliabilityPolicy.RELIABLE) is \
            topic.reliable, key


def _collect(h, keys):
    """Subscribe to ``keys`` (layout keys), command a torque step, and return what came."""
    from gear_dynamics.bag.layout import TOPICS
    from gear_dynamics.ros.messages import message_class
    got = {k: [] for k in keys}
    for key in got:
        h.probe.create_subscription(message_class(TOPICS[key].type), TOPICS[key].name,
                                    got[key].append, 100)
    h.step(0.05)
    h.send(h.torque_pub, 150.0)
    h.step(0.2)
    assert h.wait_for(lambda: all(len(v) >= 5 for v in got.values()))
    return got


def _unpacked(layout, clouds):
    """Batches of ``layout`` received, as one array per field."""
    assert [f.name for f in clouds[-1].fields] == list(layout.fields)
    return layout.unpack([c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for c in clouds],
                         [c.width for c in clouds], [bytes(c.data) for c in clouds])


def _replayed(node):
    """The node's run replayed on a fresh core from its event log."""
    v = VirtualGearPair(node.sim.phys, 392.7, config=RealtimeConfig(), t0=0.0)
    return v.replay([e for e in node.event_log if e.kind != 'origin'], node.sim.sample_index)


def test_the_bearing_forces_are_published_with_full_rate_bearings():
    """full_rate.bearings: each tick's bearing forces per body (frames pinion and gear) and
    every sample's in bearing_samples, as the core computes them for the same history."""
    from gear_dynamics.bag.layout import BEARINGS
    h = Harness({'full_rate.bearings': True})
    try:
        assert {'pinion_bearing', 'gear_bearing', 'bearing_samples'} <= set(
            h.node.recorded_endpoints())
        got = _collect(h, ('pinion_bearing', 'gear_bearing', 'bearing_samples'))
        assert {m.header.frame_id for m in got['pinion_bearing']} == {'pinion'}
        assert {m.header.frame_id for m in got['gear_bearing']} == {'gear'}
        clouds = got['bearing_samples']
        full = _unpacked(BEARINGS, clouds)
        out = _replayed(h.node)
        names = BEARINGS.fields[1:]
        last = np.column_stack([full[n] for n in names])[-200:]
        np.testing.assert_array_equal(last, out.bearing_force[-200:])
        # The tick message: the mean of that tick's samples.
        w = got['pinion_bearing'][-1].wrench.force
        tick = [c for c in clouds if c.header.stamp == clouds[-1].header.stamp][0]
        mean = BEARINGS.unpack([0], [tick.width], [bytes(tick.data)])
        assert (w.x, w.y, w.z) == pytest.approx(
            [float(np.mean(mean[n])) for n in names[:3]], rel=1e-12)
    finally:
        h.close()


ACCEL_PARAMS = {
    'accelerometers.names': ['hub', 'case'],
    'accelerometers.hub.bearing': 'gear', 'accelerometers.hub.housing': 'rigid',
    'accelerometers.hub.direction': [1.0, 0.0, 0.0],
    'accelerometers.case.modes.frequency': [3000.0, 7000.0],
    'accelerometers.case.modes.damping': [0.05, 0.1],
    'accelerometers.case.modes.gain': [0.2, 0.1], 'accelerometers.case.sensitivity': 10.0,
}


def test_the_accelerometer_channels_are_published_as_the_core_computes_them():
    """accelerometers.*: every sample of every channel in accel_samples (fields named after the
    channels) and each tick's RMS and peak in accel_rms, as the sensors compute them from the
    core's samples for the same history."""
    from gear_dynamics.bag.layout import accel_layout
    from gear_dynamics.sensors import Accelerometer, AccelerometerBank, HousingMode
    h = Harness(ACCEL_PARAMS)
    try:
        got = _collect(h, ('accel_samples', 'accel_rms'))
        clouds = got['accel_samples']
        layout = accel_layout(('hub', 'case'))
        full = _unpacked(layout, clouds)
        node = h.node
        out = _replayed(node)
        channels = (Accelerometer('hub', 'gear', (1.0, 0.0, 0.0)),
                    Accelerometer('case', 'pinion', (0.0, 0.0, 1.0),
                                  (HousingMode(3000.0, 0.05, 0.2), HousingMode(7000.0, 0.1, 0.1)),
                                  sensitivity=10.0))
        assert node.accelerometers.channels == channels
        want = AccelerometerBank(channels, node.sim.phys, 20_000.0).respond(out)
        n = full['t_ns'].size
        np.testing.assert_allclose(full['hub'], want[-n:, 0], rtol=1e-9,
                                   atol=1e-9 * np.abs(want[:, 0]).max())
        np.testing.assert_allclose(full['case'], want[-n:, 1], rtol=1e-9,
                                   atol=1e-9 * np.abs(want[:, 1]).max())
        assert np.abs(full['case']).max() > 1e-3        # V: a real signal at 10 mV/g
        level = got['accel_rms'][-1]
        assert list(level.name) == ['hub', 'case']
        # The level is stamped with its tick's last sample, the batch with its first.
        stamp_ns = level.header.stamp.sec * 10**9 + level.header.stamp.nanosec
        batches = [layout.unpack([c.header.stamp.sec * 10**9 + c.header.stamp.nanosec],
                                 [c.width], [bytes(c.data)]) for c in clouds]
        tick = [b for b in batches if b['t_ns'][-1] == stamp_ns]
        assert tick, 'a level without its samples'
        s = tick[0]
        for i, name in enumerate(('hub', 'case')):
            assert level.position[i] == pytest.approx(float(np.sqrt(np.mean(s[name] ** 2))),
                                                      rel=1e-12)
            assert level.velocity[i] == pytest.approx(float(np.abs(s[name]).max()), rel=1e-12)
            assert level.effort[i] == pytest.approx(float(np.mean(s[name])), rel=1e-9)
    finally:
        h.close()


@pytest.mark.parametrize('params, named', [
    ({'accelerometers.names': ['x'], 'accelerometers.x.bearing': 'shaft'},
     'accelerometers.x.bearing'),
    ({'accelerometers.names': ['x'], 'accelerometers.x.modes.gain': [0.1, 0.2]},
     'accelerometers.x.modes'),
    ({'accelerometers.names': ['x'], 'accelerometers.x.bandwidth': 15000.0},
     'accelerometers.x.bandwidth'),
])
def test_a_bad_accelerometer_channel_refuses_to_start_naming_the_parameter(params, named):
    from gear_dynamics.ros.sim_node import StartupError
    with pytest.raises(StartupError, match=named.replace('.', r'\.')):
        Harness(params)


def test_the_encoders_and_the_tachometer_are_published_as_the_sensors_compute_them():
    """full_rate.encoders: both shaft angles with their vibration at every sample; the
    tachometer's pulses (frame: its shaft), as the sensors compute them for the same history."""
    from gear_dynamics.bag.layout import ENCODERS, TACHOMETER
    from gear_dynamics.sensors import shaft_angles, Tachometer, TachometerSpec
    h = Harness({'full_rate.encoders': True, 'tachometer.shaft': 'gear',
                 'tachometer.pulses_per_rev': 20})
    try:
        got = _collect(h, ('encoder_samples', 'tachometer'))
        full = _unpacked(ENCODERS, got['encoder_samples'])
        out = _replayed(h.node)
        n = full['t_ns'].size
        pinion, gear = shaft_angles(h.node.sim.phys, out.mesh_phase, out.rotation_te)
        np.testing.assert_array_equal(full['pinion'], pinion[-n:])
        np.testing.assert_array_equal(full['gear'], gear[-n:])
        pulses = _unpacked(TACHOMETER, got['tachometer'])
        assert {m.header.frame_id for m in got['tachometer']} == {'gear'}
        t_ns, k = Tachometer(TachometerSpec('gear', 20), h.node.sim.phys).pulses(out)
        t_ns = t_ns + (int(full['t_ns'][-1]) - int(out.t_ns[-1]))     # the replay's clock
        keep = t_ns >= pulses['t_ns'][0]
        np.testing.assert_array_equal(pulses['t_ns'], t_ns[keep][:pulses['t_ns'].size])
        np.testing.assert_array_equal(pulses['pulse'], k[keep][:pulses['t_ns'].size])
    finally:
        h.close()


def test_the_overrides_rclpy_keeps_are_what_parameter_overrides_reads():
    """Pins the one read of rclpy's private override store (no public API in Jazzy): a change in
    rclpy that renames it, empties it before the declarations or stops taking the command line
    into it fails here, not in a user's sim_node start."""
    from domains import domain
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from gear_dynamics.ros.parameters import parameter_overrides
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(0),
               args=['x', '--ros-args', '-p', 'gear.khm1:=3.0e+8', '-p', 'a.b:=[1, 2]'])
    node = None
    try:
        node = Node('pin', context=context,
                    parameter_overrides=[Parameter('rates.publish_rate', value=50.0)])
        seen = parameter_overrides(node)
        assert {n: p.value for n, p in seen.items()} == {
            'gear.khm1': 3.0e8, 'a.b': [1, 2], 'rates.publish_rate': 50.0}
        # A live view: what is replaced there is what the declaration takes.
        seen['gear.khm1'] = Parameter('gear.khm1', value=2.5e8)
        assert node.declare_parameter('gear.khm1', 1.0).value == 2.5e8
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_only_the_inputs_carry_qos_event_handlers(harness):
    """The outputs' publishers have none (each would be a waitable in every wake's wait set:
    measured 5-7 % of a core); the subscriptions keep rclpy's incompatible-QoS warning, as does
    rclpy's own /parameter_events publisher."""
    from rclpy.event_handler import EventHandler
    from std_msgs.msg import Empty
    node = harness.node

    def handlers():
        return sum(isinstance(w, EventHandler) for w in node.waitables)
    before = handlers()
    probe = node.create_publisher(Empty, 'probe_default_events', 1)   # rclpy's default
    per_entity = handlers() - before
    node.destroy_publisher(probe)
    assert per_entity >= 1 and handlers() == before
    assert len(node.pubs) > 10 and node.subs
    assert before == per_entity * (len(list(node.subscriptions)) + 1)


def test_the_executors_are_those_measured_and_a_wrong_name_is_one_line():
    from rclpy.executors import SingleThreadedExecutor

    from gear_dynamics.ros.executors import DEFAULT_EXECUTOR, EXECUTORS, make_executor
    from gear_dynamics.ros.sim_node import StartupError
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=__import__('domains').domain(0))
    try:
        assert DEFAULT_EXECUTOR == 'single' and set(EXECUTORS) == {'single', 'multi', 'events'}
        assert isinstance(make_executor('single', context), SingleThreadedExecutor)
        assert type(make_executor('events', context)).__name__ == 'EventsExecutor'
        with pytest.raises(StartupError, match="GEAR_DYNAMICS_EXECUTOR = 'fast': one of single, "
                           'multi, events'):
            make_executor('fast', context)
    finally:
        rclpy.try_shutdown(context=context)


def test_the_spin_loop_freezes_the_start_up_out_of_the_collector():
    """spin_until_signal (the node's process) first freezes what exists (gc.freeze): a full
    pass of the cyclic collector over a node's start-up took 70-140 ms and missed ticks; the
    passes then scan only what the run made."""
    import gc
    from types import SimpleNamespace

    from gear_dynamics.ros.executors import spin_until_signal
    spins: list[float] = []

    class Gate:
        requested = property(lambda self: bool(spins))

        def open(self) -> None:
            pass
    executor = SimpleNamespace(context=SimpleNamespace(ok=lambda: True),
                               spin_once=lambda timeout_sec: spins.append(timeout_sec))
    gc.unfreeze()
    start_up = [[k] for k in range(1000)]       # tracked objects alive when spinning starts
    try:
        assert gc.get_freeze_count() == 0
        spin_until_signal(executor, Gate())
        assert spins == [0.05] and gc.get_freeze_count() >= len(start_up)
    finally:
        gc.unfreeze()
