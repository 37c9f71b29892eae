"""sim_node driven by a rig's measured signals: a synthetic drive and torque flange on topics.

The drive publishes ``sensor_msgs/JointState`` with stamp jitter, a transport latency and
encoder noise; the flange ``geometry_msgs/WrenchStamped``. The node must apply each at its stamp
plus the delay (so its run equals the core fed the same measurements, bit for bit), refuse a
second source with the reason, report a stale input, and publish the live order amplitudes.
"""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from ros_harness import Harness  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from gear_dynamics.realtime import VirtualGearPair  # noqa: E402
from gear_dynamics.ros import messages as M  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def harness():
    """Start a Harness with measured-input publishers; every one started is closed after."""
    started = []

    def start(overrides):
        h = Harness(overrides)
        started.append(h)
        h.speed_meas = h.probe.create_publisher(JointState, 'speed_measured', 10)
        h.torque_meas = h.probe.create_publisher(WrenchStamped, 'torque_measured', 10)
        assert h.wait_for(lambda: h.speed_meas.get_subscription_count()
                          and h.torque_meas.get_subscription_count())
        return h

    try:
        yield start
    finally:
        for h in started:
            h.close()


def joint_state(stamp_s, speed, names=('drive_motor', 'pinion')):
    msg = JointState()
    msg.header.stamp = M.stamp(int(round(stamp_s * 1e9)))
    msg.name = list(names)
    msg.velocity = [0.0, float(speed)]
    return msg


def wrench(stamp_s, torque):
    msg = WrenchStamped()
    msg.header.stamp = M.stamp(int(round(stamp_s * 1e9)))
    msg.wrench.torque.x = float(torque)
    return msg


def value(diag, key):
    return next(kv.value for kv in diag.values if kv.key == key)


def test_a_jittery_noisy_delayed_drive_is_followed_at_its_stamps(harness):
    h = harness({'inputs.speed_source': 'joint_state', 'inputs.speed_joint': 'pinion',
                 'inputs.delay': 0.02, 'inputs.speed_time_constant': 0.01})
    rng = np.random.default_rng(7)
    h0 = h.now
    sent, t_next = [], h0 + 0.002
    speed_of = lambda s: 300.0 + 150.0 * max(0.0, s - h0)     # noqa: E731
    for _ in range(60):
        # Every 2 ms +- 0.1 ms of stamp jitter, arriving 5 ms after the stamp, noisy.
        while t_next + 0.005 <= h.now + 0.01:
            st = t_next + rng.uniform(-1e-4, 1e-4)
            v = speed_of(st) + 0.5 * rng.standard_normal()
            h.speed_meas.publish(joint_state(st, v))
            sent.append((int(round(st * 1e9)), v))
            t_next += 0.002
        h.drain(0.01)
        h.step(0.01)
    node = h.node.sim
    assert node.speed_input.received == len(sent) and node.speed_input.late == 0
    # The core fed the same measurements: the same run, bit for bit.
    core = VirtualGearPair(node.phys, 392.7, torque=node.torque, config=node.config,
                           inputs=node.inputs)
    core.anchor(node.t0_ns)
    for st, v in sent:
        core.measure_speed(st, v)
    core.advance_to_index(node.sample_index, catch_up=False)
    np.testing.assert_array_equal(core.state.clock, node.state.clock)
    np.testing.assert_array_equal(core.state.y, node.state.y)
    # The applied speed follows the drive: lag d + tau, noise filtered.
    js = [m for m in h.got['joints'] if M.seconds(m.header.stamp) > h0 + 0.3]
    speeds = np.array([m.velocity[0] for m in js])
    expected = np.array([speed_of(M.seconds(m.header.stamp) - 0.03) for m in js])
    assert np.abs(speeds - expected).max() < 1.0


def test_a_second_source_is_refused_with_the_reason(harness):
    h = harness({'inputs.speed_source': 'joint_state'})
    h.send(h.speed_pub, 100.0)
    assert h.wait_for(lambda: h.node.rejected['speed_command'] == 1)
    result = h.set_parameters({'operating_point.speed': 100.0})[0]
    assert not result.successful and "inputs.speed_source = 'joint_state'" in result.reason
    # The torque is still commanded: a measured torque is refused the same way.
    h.torque_meas.publish(wrench(h.now, 50.0))
    assert h.wait_for(lambda: h.node.rejected['torque_measured'] == 1)
    h.send(h.torque_pub, 120.0)
    h.step(0.02)
    assert h.node.sim.torque == 120.0
    # Unstamped and nameless measurements are refused too.
    h.speed_meas.publish(joint_state(0.0, 300.0))
    h.speed_meas.publish(joint_state(h.now, 300.0, names=('motor', 'wheel')))
    assert h.wait_for(lambda: h.node.rejected['speed_measured'] == 2)
    assert h.node.sim.speed_input.received == 0


def test_a_stale_input_holds_and_is_reported_on_diagnostics(harness):
    h = harness({'inputs.speed_source': 'joint_state', 'inputs.stale_after': 0.2,
                 'inputs.delay': 0.0})
    h.speed_meas.publish(joint_state(h.now, 350.0))
    h.drain(0.05)
    h.step(0.1)
    assert h.node.diagnostics().level == M.DiagnosticStatus.OK
    h.step(0.3)
    d = h.node.diagnostics()
    assert d.level == M.DiagnosticStatus.WARN and 'speed input stale' in d.message
    assert value(d, 'speed_input_stale_episodes') == '1'
    assert h.node.sim.pinion_speed == pytest.approx(350.0, abs=1e-6)


def test_an_input_that_never_came_is_said_so(harness):
    h = harness({'inputs.torque_source': 'wrench', 'inputs.stale_after': 0.2})
    h.step(0.4)
    d = h.node.diagnostics()
    assert d.level == M.DiagnosticStatus.WARN
    assert d.message == 'no measurement yet on /torque_measured', d.message


def test_a_measured_torque_acts_at_its_stamp_plus_delay(harness):
    h = harness({'inputs.torque_source': 'wrench', 'inputs.delay': 0.03})
    h.step(0.02)
    st = h.now - 0.004
    h.torque_meas.publish(wrench(st, 140.0))
    assert h.wait_for(lambda: h.node.sim.torque_input.received == 1)
    h.step(0.05)
    ev = [e for e in h.node.event_log if e.kind == 'torque']
    assert len(ev) == 1 and ev[0].value == 140.0
    at = h.node.sim.sample_ns(ev[0].sample_index)
    assert 0 <= at - int(round((st + 0.03) * 1e9)) < 1e9 / h.node.sim.config.sample_rate


def test_order_amplitudes_are_published_with_named_fields_and_standstill_is_said(harness):
    h = harness({'operating_point.speed': 392.7})
    got = []
    h.probe.create_subscription(JointState, 'order_amplitudes', got.append, 10)
    h.step(0.5)
    assert h.wait_for(lambda: len(got) > 2)
    msg = got[-1]
    assert list(msg.name) == list(M.ORDER_NAMES)
    a1, a_pp = msg.position[0], msg.position[5]
    assert 0 < a1 < a_pp and math.isnan(msg.position[4])
    f_mesh = h.node.sim.scaling.mesh_hz(392.7)
    assert msg.velocity == pytest.approx([f_mesh * k for k in (1, 2, 3, 4, 5)] + [f_mesh])
    assert a_pp == pytest.approx(h.node.sim.window_summary()[1], rel=0.05)
    h.send(h.speed_pub, 0.0)
    h.step(0.2)
    assert h.node.sim.pinion_speed == 0.0
    assert h.node.diagnostics().message.startswith('standstill')
    h.send(h.speed_pub, -3.0)
    assert h.wait_for(lambda: h.node.rejected['speed_command'] == 1)


def test_every_measured_input_is_accounted_for_taken_or_missing(harness, tmp_path):
    """1 kHz of speed and torque with stamps a DAQ would give, every 50th speed lost on the way:
    what the node took is what it recorded and reports, and what it did not take is counted
    from the gaps in the stamps, on /diagnostics and in the recording (not a timing test:
    whatever the executor drops, taken + missing covers every slot of the stream)."""
    import glob

    from gear_dynamics import bag
    h = harness({'inputs.speed_source': 'joint_state', 'inputs.speed_joint': 'pinion',
                 'inputs.torque_source': 'wrench', 'record.enabled': True,
                 'record.path': str(tmp_path)})
    h0 = h.now
    lost_on_the_way = 0
    k = 0
    for _ in range(200):                              # 2 s of 10 ms ticks
        for _ in range(10):
            k += 1
            st = h0 + 0.001 * k
            if k % 50:
                h.speed_meas.publish(joint_state(st, 350.0))
            else:
                lost_on_the_way += 1
            h.torque_meas.publish(wrench(st, 96.25))
            if k % 5 == 0:
                h.drain(0.002)
        h.step(0.01)
    h.step(1.0)                                       # a diagnostics interval after the last
    sim = h.node.sim
    diag = h.got['diag'][-1].status[0]
    for kind, m in (('speed', sim.speed_input), ('torque', sim.torque_input)):
        assert int(value(diag, f'{kind}_input_received')) == m.received
        assert int(value(diag, f'{kind}_input_missing')) == m.missing
        assert float(value(diag, f'{kind}_input_period_ms')) == pytest.approx(1.0)
        assert m.out_of_order == 0 and m.received > 0
    # Every slot of the 1 kHz streams between the first and the last taken: taken or missing.
    for m in (sim.speed_input, sim.torque_input):
        slots = (m.last_stamp_ns - m.first_stamp_ns) // 1_000_000 + 1
        assert m.received + m.missing == slots
    assert sim.speed_input.missing >= lost_on_the_way - 2      # but at the stream's two ends
    h.node.stop_recording()
    rec = bag.read(glob.glob(str(tmp_path / '*'))[0])
    assert rec.counts['/speed_measured'].count == sim.speed_input.received
    assert rec.counts['/torque_measured'].count == sim.torque_input.received
    recorded = [m for _, _, m in rec.messages['/diagnostics']][-1].status[0]
    assert int(value(recorded, 'speed_input_missing')) == sim.speed_input.missing
    # Said as a WARN in the interval the gaps came in.
    warned = [d.status[0].message for d in h.got['diag'] if 'missing from' in d.status[0].message]
    assert warned and 'speed input:' in warned[0]


def test_one_wake_takes_every_message_queued_behind_the_first():
    """ros.executors.drain, on rclpy's own take: the single-threaded executor's one callback
    takes the messages that queued meanwhile (the node that fell behind catches up at once).
    Fails if rclpy's subscription handle stops taking raw messages this way."""
    import time

    from domains import domain
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    from gear_dynamics.bag import cdr
    from gear_dynamics.ros.executors import drain
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain(40))
    node = rclpy.create_node('drain_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        got, callbacks = [], []
        qos = QoSProfile(depth=50)

        def on_first(data):
            callbacks.append(data)
            got.append(data)
            drain(sub, got.append, 30)              # the rest, 30 at the most
        sub = node.create_subscription(WrenchStamped, 'drained', on_first, qos, raw=True)
        pub = node.create_publisher(WrenchStamped, 'drained', qos)
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        sent = [wrench(1.0 + i * 1e-3, float(i)) for i in range(40)]
        for msg in sent:
            pub.publish(msg)
        time.sleep(0.5)                              # all 40 queued, none taken yet
        ex.spin_once(timeout_sec=1.0)
        assert len(callbacks) == 1 and len(got) == 31      # one wake: the first and 30 more
        while len(got) < 40 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        assert len(callbacks) == 2                   # the next wake took the other nine
        assert [cdr.wrench_torque_x(d)[1] for d in got] == [float(i) for i in range(40)]
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
