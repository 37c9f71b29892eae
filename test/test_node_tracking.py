"""sim_node's online tracking fed a rig bag: the same records the offline ``track`` gives.

A rig bag written by rosbags (a 10 % khm1 step, encoders in batches, jittered measured
inputs) is published to a running sim_node (simulated time, the bag's messages delivered by
log time before each tick, as the offline twin takes them): its ``track`` topic carries every
window ``track_bag`` computes from the same bag, to the bits of the float64s it carries; the
alarm goes to ``/diagnostics`` and the log; the windows are recorded; a bad setting is one
line and the twin runs on without tracking.
"""

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import track_runs as TR

from gear_dynamics import bag
from gear_dynamics.bag.streaming import raw_messages
from gear_dynamics.offline.track import track_bag
from gear_dynamics.settings import params_file
from gear_dynamics.tracking import TrackSettings

pytestmark = [pytest.mark.ros, pytest.mark.xdist_group('tracking')]

#: The harness's first tick, where the node's twin anchors its grid (sim time, ns).
ANCHOR_NS = 1_000_010_000_000
KEYS = ['gear.khm1', 'gear.ch']
STEP_AT = 3.3


def _overrides(run, **extra):
    values = params_file.load(run.params)
    keep = {k: v for k, v in values.items()
            if k.startswith(('gear.', 'inputs.', 'operating_point.', 'rates.'))}
    return {**keep, 'track.enabled': True, 'track.signal': TR.SIGNAL,
            'track.parameters': KEYS, **extra}


def _play(h, run, seconds):
    """The bag's messages to the node, each before the first tick at or after its log time."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState, PointCloud2
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    topics = {TR.SPEED_TOPIC: ('speed_measured', JointState),
              TR.TORQUE_TOPIC: ('torque_measured', WrenchStamped),
              TR.ENCODER_TOPIC: (TR.ENCODER_TOPIC, PointCloud2)}
    pubs = {t: h.probe.create_publisher(typ, name, qos) for t, (name, typ) in topics.items()}
    tracker = h.node.tracking
    assert h.wait_for(lambda: (tracker.discover(), not tracker.problem)[1])
    assert h.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()))
    files = bag.read(run.bag, set()).files
    messages = sorted((log, topic, data) for f in files
                      for topic, log, _, data in raw_messages(f, set(pubs)))
    i = 0
    for k in range(1, int(seconds * TR.TICK_RATE) + 1):
        now = ANCHOR_NS + k * 10_000_000
        inputs = (h.node.sim.speed_input, h.node.sim.torque_input)
        want = sum(m.received for m in inputs)
        while i < len(messages) and messages[i][0] <= now:
            _, topic, data = messages[i]
            pubs[topic].publish(deserialize_message(data, topics[topic][1]))
            want += topic != TR.ENCODER_TOPIC
            i += 1
        # Every measured input in before the tick, as the offline twin takes them (by log time).
        assert h.wait_for(lambda inputs=inputs, want=want: sum(m.received for m in inputs)
                          >= want, timeout=5.0)
        h.drain(0.002)
        h.step(0.01)


def test_the_live_tracking_is_the_offline_tracking_of_the_same_bag(tmp_path, started, capfd):
    run = TR.rig_track_run(tmp_path, 6.0, seed=9, t0_ns=ANCHOR_NS,
                           schedule=TR.step_schedule('khm1', STEP_AT, 0.9))
    offline = track_bag(bag.read(run.bag), params_file.load(run.params),
                        TrackSettings(tuple(KEYS)), TR.SIGNAL, TR.REMAPS)
    assert offline.alarm_changes()                     # the step is found offline
    h = started(_overrides(run, **{'record.enabled': True, 'record.path': str(tmp_path)}))
    assert h.node.started and h.node.sim.t0_ns == ANCHOR_NS
    got = []
    from sensor_msgs.msg import JointState
    h.probe.create_subscription(JointState, 'track', got.append, 100)
    _play(h, run, 6.0)
    h.wait_for(lambda: len(got) >= len(offline.records), timeout=20.0)
    h.step(0.05)
    live = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for m in got}
    assert len(live) == len(offline.records)
    for r in offline.records:
        m = live[r.end_ns]
        expect = {}
        for j, name in enumerate(r.names):
            expect[name] = (r.value[j], r.se[j], r.change[j])
            expect[f'{name}.window'] = (r.window_value[j], r.window_se[j], r.z[j])
        expect['window'] = (r.residual, float(r.points), float(r.level))
        assert list(m.name) == list(expect)
        for name, p, v, e in zip(m.name, m.position, m.velocity, m.effort):
            np.testing.assert_array_equal([p, v, e], expect[name], err_msg=name)
    # The alarm: on /diagnostics with the parameter, the change and when it started; logged
    # once, when it rose.
    statuses = [s for arr in h.got['diag'] for s in arr.status if s.name.endswith(': tracking')]
    last = statuses[-1]
    assert last.level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
    assert 'gear.khm1 -' in last.message and ' since ' in last.message
    err = capfd.readouterr().err
    assert err.count(': gear.khm1 -') >= 1 and err.count('ERROR: gear.khm1') <= 1
    path = h.node.recorder.core.bag
    h.node.stop_recording()
    rec = bag.read(path)
    assert rec.counts[rec.topic_of('track')].count == len(offline.records)


@pytest.mark.parametrize('extra, expected', [
    ({'track.parameters': ['gear.nope']}, "track.parameters = 'gear.nope' is not allowed"),
    ({'track.window': 0.0003}, 'track.window = 0.0003 s is not allowed: at least one mesh'),
    ({'track.signal': '/rig/encoders'}, "track.signal = '/rig/encoders' is not allowed"),
])
def test_a_bad_tracking_setting_is_one_line_and_the_twin_runs_on(started, capfd, extra,
                                                                   expected):
    h = started({'track.enabled': True, 'track.signal': TR.SIGNAL, **extra})
    assert h.node.tracking is None
    h.step(1.1)
    assert len(h.got['dte']) > 50                                 # the twin runs
    lines = [ln for ln in capfd.readouterr().err.splitlines() if 'tracking off' in ln]
    assert len(lines) == 1 and expected in lines[0]
    statuses = [s for arr in h.got['diag'] for s in arr.status if s.name.endswith(': tracking')]
    assert statuses and statuses[-1].level == DiagnosticStatus.ERROR
    assert expected in statuses[-1].message


def test_an_encoder_topic_that_never_comes_is_said_and_monitor_shows_it(started):
    from gear_dynamics.ros.live import Monitor
    h = started({'track.enabled': True, 'track.signal': 'encoders:/rig/nothing'})
    monitor = Monitor(h.probe, '/sim_node')
    h.step(3.0)
    statuses = [s for arr in h.got['diag'] for s in arr.status if s.name.endswith(': tracking')]
    assert statuses[-1].level == DiagnosticStatus.WARN
    assert 'not published (yet)' in statuses[-1].message
    assert h.wait_for(lambda: monitor.tracking is not None)
    assert any(line.startswith('  tracking [WARN] not published (yet)')
               for line in monitor.lines())
