"""sim_node's live condition of a rig's own accelerometer on the rig's own tachometer.

The rig's messages (a housing accelerometer in PointCloud2 batches, a TimeReference a pulse,
from a twin run written to a bag by rosbags) published to a running sim_node in the order they
arrived: its ``/diagnostics`` carry the records ``condition --record-s`` computes offline from
the same bag, to the digits a key value carries, beside the twin's own; the alarm fires on a
30 % crack and never on a healthy pair, also through the period-6 stretch at 3000 rpm (where
the twin's period stands in for the one the housing's noise hides).
"""

from diagnostic_msgs.msg import DiagnosticStatus
import pytest
from rig_bags import write_condition_bag
from rig_runs import jittered, PER_REV, rig_run

from gear_dynamics.bag import read
from gear_dynamics.bag.streaming import raw_messages
from gear_dynamics.offline.rig_condition import rig_condition_records

pytestmark = pytest.mark.ros

SIGNAL, ANGLE = 'accel:/rig/daq.housing', f'tach:/rig/tach:{PER_REV}'
RIG = {'condition.rig.signal': SIGNAL, 'condition.rig.angle': ANGLE,
       'condition.record_s': 1.0}


def _bag(tmp_path, loss, speed, drift):
    run = rig_run(loss, seconds=4.0, sample_rate=20000.0, speed=speed, drift=drift,
                  ramp_s=0.5)
    bag = tmp_path / f'rig_{int(loss * 100)}'
    write_condition_bag(bag, run.t_ns, run.accel, jittered(run.pulses_ns))
    return run, str(bag)


def _statuses(h):
    out = {}
    for arr in h.got['diag']:
        for s in arr.status:
            if s.name.endswith('rig condition'):
                values = {kv.key: kv.value for kv in s.values}
                if 'measured.record_start_ns' in values:
                    out[int(values['measured.record_start_ns'])] = (s, values)
    return out


def _play(h, bag):
    """Publish the bag's rig messages from the probe in log order; a second of sim time after
    every second of the rig's."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2, TimeReference
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {'/rig/daq': h.probe.create_publisher(PointCloud2, '/rig/daq', qos),
            '/rig/tach': h.probe.create_publisher(TimeReference, '/rig/tach', qos)}
    types = {'/rig/daq': PointCloud2, '/rig/tach': TimeReference}
    rig = h.node.rig_condition
    assert h.wait_for(lambda: (rig.discover(), all(not p for p in rig.problems.values()))[1])
    assert h.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()))
    files = read(bag, set()).files
    messages = sorted((log, topic, data) for f in files
                      for topic, log, _, data in raw_messages(f, set(pubs)))
    second = None
    for i, (log, topic, data) in enumerate(messages):
        pubs[topic].publish(deserialize_message(data, types[topic]))
        if i % 40 == 0:
            h.drain(0.01)
        if second is not None and log // 10**9 != second:
            h.step(1.0)                          # ticks step the monitor; a diagnostics array
        second = log // 10**9
    h.drain(0.5)
    h.step(1.0)


def test_the_live_records_are_the_bags_and_a_crack_raises_the_alarm(tmp_path, started, capfd):
    run, bag = _bag(tmp_path, 0.30, 350.0, 0.03)
    offline, _ = rig_condition_records(read(bag, set()), SIGNAL, ANGLE, run.phys)
    assert len(offline) >= 2
    h = started({**RIG, 'operating_point.speed': 350.0})
    _play(h, bag)
    live = _statuses(h)
    taken = 0
    for record in offline:
        if record.start_ns not in live:
            continue                  # a record completed between two diagnostics arrays
        taken += 1
        status, values = live[record.start_ns]
        for key, value in record.key_values('measured.').items():
            want = f'{value:.6g}' if isinstance(value, float) else str(value)
            assert values[key] == want, key
        assert 'twin.pinion.fm4' in values            # the twin's own beside it
        assert status.level == DiagnosticStatus.ERROR  # FM4 above 7
        assert 'pinion FM4' in status.message and 'ERROR above 7' in status.message
        assert f"(tooth {record.shafts['pinion'].tsa_peak_tooth})" in status.message
    assert taken >= 2
    # Logged once, when the level rose; /diagnostics carries it every second after.
    assert capfd.readouterr().err.count('ERROR above 7') == 1
    counts = {k: int(v) for k, v in values.items() if k in ('rig.records', 'rig.samples')}
    assert counts['rig.samples'] == run.t_ns.size and counts['rig.records'] >= taken


def test_a_healthy_pair_never_alarms_through_its_period_6_stretch(tmp_path, started):
    run, bag = _bag(tmp_path, 0.0, 314.16, 0.0)      # 3000 rpm: the period-6 attractor
    h = started({**RIG, 'operating_point.speed': 314.16})
    for _ in range(6):               # the twin's own records first: its period at this speed
        h.step(1.0)
        if h.node.condition.latest and h.node.condition.latest.response_period == 6:
            break
    assert h.node.condition.latest.response_period == 6
    _play(h, bag)
    live = _statuses(h)
    assert len(live) >= 2
    for status, values in live.values():
        assert status.level == DiagnosticStatus.OK, status.message
        assert values['measured.response_period'] == '6'   # the twin's period stands in
