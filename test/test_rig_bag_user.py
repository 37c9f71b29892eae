"""A new user's rig bag: every common type of rig signal, and no topic of this node.

What a rig records with its own tools (written by rosbags' Writer): speeds as JointState and as
std_msgs/Float64, torques as WrenchStamped and Float64, accelerometers as Imu and AccelStamped,
a tachometer as one TimeReference a pulse. Every command answers with a result or one line
naming what is wrong; none traces back. And the remapping and signal grammar over every message
type of common_interfaces: no type gives a traceback.
"""

import glob
import importlib
import os
import pathlib

from conftest import examples
from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rig_bags import write_mixed_rig_bag

from gear_dynamics.bag.reader import read, RecordingError
from gear_dynamics.cli import main
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.measurement import measurement
from gear_dynamics.offline.rig_inputs import rig_inputs

T0 = 1_700_000_000_000_000_000
MEASURED = {'inputs.speed_source': 'joint_state', 'inputs.torque_source': 'wrench'}


def _params(path, **extra):
    lines = ['/sim_node:', '  ros__parameters:'] + [
        f'    {k}: {v}' for k, v in {**MEASURED, **extra}.items()]
    path.write_text('\n'.join(lines) + '\n')
    return str(path)


def _write(path, speed=350.0, storage='mcap', seconds=0.5):
    t = T0 + np.arange(0, int(seconds * 1e9), 1_000_000)
    w = speed + 0.5 * np.sin(np.arange(t.size) / 50)
    ta = T0 + np.arange(0, int(seconds * 1e9), 100_000)
    rev = 2 * np.pi / abs(speed)
    pulses = T0 + (np.arange(0, seconds / rev * 10) * rev / 10 * 1e9).astype(np.int64)
    write_mixed_rig_bag(path, t, w, np.full(t.size, 96.25), storage=storage, accel_ns=ta,
                        accel=np.sin(ta * 1e-9 * 2 * np.pi * 1000.0), pulses_ns=pulses)
    return str(path)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('mixed')
    return {'mcap': _write(d / 'mcap'), 'sqlite3': _write(d / 'db3', storage='sqlite3'),
            'reverse': _write(d / 'reverse', speed=-350.0), 'dir': d}


def _twin(bag, params, speed, torque, out, capsys):
    code = main(['twin', bag, '--params-file', params, '-r', f'speed_measured:={speed}',
                 '-r', f'torque_measured:={torque}', '--out', str(out)])
    return code, capsys.readouterr()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_float64_speeds_and_torques_drive_the_twin_at_their_receive_time(bags, tmp_path, capsys,
                                                                        storage):
    params = _params(tmp_path / 'rig.yaml')
    code, cap = _twin(bags[storage], params, '/rig/speed', '/rig/torque', tmp_path, capsys)
    assert code == 0, cap.err
    assert '1000 measurements' in cap.out
    assert "/rig/speed (std_msgs/Float64) has no header: each speed is taken at the bag's " \
        'receive time' in cap.err
    inputs = rig_inputs(read(bags[storage]), MEASURED, {'speed_measured': '/rig/speed',
                                                        'torque_measured': '/rig/torque'})
    # A Float64 is stamped at its log time: the arrival and the stamp are the same.
    assert all(arrival == stamp for arrival, _, stamp, _ in inputs.measured)
    assert inputs.counts == {'speed': {'messages': 500, 'taken': 500, 'refused': 0},
                             'torque': {'messages': 500, 'taken': 500, 'refused': 0}}


@pytest.mark.parametrize('speed, torque, says', [
    ('/rig/imu', '/flange/wrench', '/rig/imu is a sensor_msgs/msg/Imu, not a measured speed; '
     'accepted: sensor_msgs/msg/JointState (velocity of inputs.speed_joint), '
     'std_msgs/msg/Float64 (data)'),
    ('/drive/joint_states', '/rig/accel', '/rig/accel is a geometry_msgs/msg/AccelStamped, not '
     'a measured torque; accepted: geometry_msgs/msg/WrenchStamped (wrench.torque.x)'),
    ('/drive/joint_states', '/rig/none', "no topic '/rig/none' for the measured torque"),
])
def test_a_remapped_topic_of_the_wrong_type_is_named_with_the_accepted_ones(
        bags, tmp_path, capsys, speed, torque, says):
    code, cap = _twin(bags['mcap'], _params(tmp_path / 'rig.yaml'), speed, torque, tmp_path,
                      capsys)
    assert code == 1 and says in cap.err and 'Traceback' not in cap.err
    assert len(cap.err.strip().splitlines()) == 1


def test_a_reverse_speed_is_refused_by_name_not_run_at_the_default(bags, tmp_path, capsys):
    code, cap = _twin(bags['reverse'], _params(tmp_path / 'rig.yaml'), '/drive/joint_states',
                      '/flange/wrench', tmp_path, capsys)
    assert code == 1
    assert 'every measured speed on /drive/joint_states (500) is refused' in cap.err
    assert 'a speed >= 0 rad/s' in cap.err
    assert not list(tmp_path.glob('twin_*'))


def test_some_refused_measurements_are_counted_and_said(tmp_path, capsys):
    t = T0 + np.arange(0, 400_000_000, 1_000_000)
    w = np.full(t.size, 350.0)
    w[::4] = -100.0                                   # one in four below zero
    write_mixed_rig_bag(tmp_path / 'bag', t, w, np.full(t.size, 96.25))
    inputs = rig_inputs(read(str(tmp_path / 'bag')), MEASURED, {
        'speed_measured': '/drive/joint_states', 'torque_measured': '/flange/wrench'})
    assert inputs.counts['speed'] == {'messages': 400, 'taken': 300, 'refused': 100}
    assert [m[3] for m in inputs.measured if m[1] == 'speed'] == [350.0] * 300
    assert inputs.notes == ['100 of 400 measured speeds on /drive/joint_states refused, as '
                            'sim_node refuses them (first -100: a speed >= 0 rad/s: reverse '
                            'rotation is not modelled (the mesh phase and the flank profiles '
                            'run forward; a negative torque loads the coast flank)); the twin '
                            'holds the last value taken']


def test_a_joint_no_message_names_is_named_with_the_joints_there_are(bags, tmp_path, capsys):
    params = _params(tmp_path / 'rig.yaml', **{'inputs.speed_joint': 'motor'})
    code, cap = _twin(bags['mcap'], params, '/drive/joint_states', '/flange/wrench', tmp_path,
                      capsys)
    assert code == 1
    assert ("no JointState on /drive/joint_states gives a velocity of 'motor' "
            '(inputs.speed_joint); its joints: pinion') in cap.err


@pytest.mark.parametrize('first', [0, 1])
def test_compare_of_a_rig_bag_and_a_runup_says_what_is_missing(bags, tmp_path, capsys, first):
    assert main(['runup', '--from', '3000', '--to', '3100', '--rate', '500', '--dwell', '0.1',
                 '--out', str(tmp_path), '--no-progress']) == 0
    runup = str(next(tmp_path.glob('runup_*')))
    capsys.readouterr()
    pair = [bags['mcap'], runup][::1 if first == 0 else -1]
    assert main(['compare', *pair]) == 2
    err = capsys.readouterr().err
    assert 'no order cuts of the DTE' in err and '--signal encoders:TOPIC' in err
    assert 'KeyError' not in err


@pytest.mark.parametrize('signal, says', [
    ('accel:pinion_radial:/rig/imu', 'name the axis of the sensor_msgs/msg/Imu: '
     'accel:pinion_radial:/rig/imu.linear_acceleration.x|y|z'),
    ('accel:pinion_radial:/rig/imu.angular_velocity.x', '/rig/imu angular_velocity.x is in '
     'rad/s, not an acceleration in m/s^2'),
    ('accel:pinion_radial:/rig/tach', '/rig/tach is a sensor_msgs/msg/TimeReference, not an '
     'accelerometer; --signal accel:TOPIC[.FIELD]'),
    ('/rig/imu.linear_acceleration.x', 'linear_acceleration.x is in m/s^2 '
     '(sensor_msgs/msg/Imu), not a transmission error in m'),
    ('/drive/joint_states.velocity[0]', 'velocity[0] is in rad/s (sensor_msgs/msg/JointState)'),
    ('/flange/wrench.wrench.torque.x', 'wrench.torque.x is in N*m'),
])
def test_a_signal_of_the_wrong_kind_or_unit_is_refused_by_name(bags, signal, says):
    with pytest.raises(RecordingError) as e:
        measurement(read(bags['mcap']), signal)
    assert says in str(e.value)


@pytest.mark.parametrize('signal, field', [
    ('accel:pinion_radial:/rig/imu.linear_acceleration.x', 'linear_acceleration.x'),
    ('accel:pinion_radial:/rig/accel.accel.linear.x', 'accel.linear.x')])
def test_an_accelerometer_a_sample_a_message_is_read_at_its_stamps(bags, signal, field):
    m = measurement(read(bags['sqlite3']), signal)
    assert m.quantity == 'accel:pinion_radial' and m.values.size == 5000
    assert np.array_equal(m.t_ns, T0 + np.arange(0, 500_000_000, 100_000))
    np.testing.assert_allclose(m.values, np.sin(m.t_ns * 1e-9 * 2 * np.pi * 1000.0), atol=1e-9)


def test_a_cut_short_mcap_is_said_to_be_incomplete(tmp_path, capsys):
    assert main(['runup', '--from', '3000', '--to', '3100', '--rate', '500', '--dwell', '0.1',
                 '--out', str(tmp_path), '--no-progress']) == 0
    full = next(tmp_path.glob('runup_*/*.mcap'))
    short = tmp_path / 'short.mcap'
    short.write_bytes(full.read_bytes()[:100])
    capsys.readouterr()
    assert main(['analyze', str(short)]) == 1
    err = capsys.readouterr().err
    assert 'not a complete recording: the MCAP file ends after 100 bytes' in err


def test_the_twin_records_under_its_own_name(bags, tmp_path, capsys):
    code, cap = _twin(bags['mcap'], _params(tmp_path / 'rig.yaml'), '/drive/joint_states',
                      '/flange/wrench', tmp_path, capsys)
    assert code == 0, cap.err
    rec = read(str(next(tmp_path.glob('twin_*'))))
    assert '/twin/events' in rec.topics and not any(t.startswith('/runup') for t in rec.topics)


# ---------------------------------------------------------------- every common type

PACKAGES = ('std_msgs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'diagnostic_msgs',
            'trajectory_msgs', 'shape_msgs', 'visualization_msgs', 'stereo_msgs')


def _common_types():
    """(package/msg/Name, class) of every message type of common_interfaces installed."""
    import rclpy
    share = pathlib.Path(rclpy.__file__).parents[4] / 'share'
    out = []
    for pkg in PACKAGES:
        for path in sorted(glob.glob(str(share / pkg / 'msg' / '*.msg'))):
            name = os.path.basename(path)[:-4]
            module = importlib.import_module(f'{pkg}.msg')
            if hasattr(module, name):
                out.append((f'{pkg}/msg/{name}', getattr(module, name)))
    return out


@pytest.fixture(scope='module')
def every_type(tmp_path_factory):
    """A bag (written by rosbags) with one topic per common type, two default messages each."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = [(n, c) for n, c in _common_types() if n in store.types]
    path = tmp_path_factory.mktemp('types') / 'bag'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for i, (name, cls) in enumerate(types):
            conn = w.add_connection('/t/' + name.replace('/msg/', '_'), name, typestore=store)
            for k in range(2):
                w.write(conn, T0 + 1000 * (2 * i + k), serialize_message(cls()))
    assert len(types) > 100
    return str(path), [('/t/' + n.replace('/msg/', '_'), n) for n, _ in types]


ONE_LINE = (RecordingError, ParameterError)


def test_every_common_type_remapped_as_speed_or_torque_is_a_result_or_one_line(every_type):
    path, topics = every_type
    rec = read(path)
    taken = set()
    for topic, type_name in topics:
        for kind, source in (('speed', 'joint_state'), ('torque', 'wrench')):
            try:
                rig_inputs(rec, {f'inputs.{kind}_source': source}, {f'{kind}_measured': topic})
            except ONE_LINE as e:
                assert '\n' not in str(e)
            else:
                taken.add((kind, type_name))
    # A default JointState names no joint: refused by name like every other type.
    assert taken == {('speed', 'std_msgs/msg/Float64'), ('torque', 'std_msgs/msg/Float64'),
                     ('torque', 'geometry_msgs/msg/WrenchStamped')}


SIGNAL_FORMS = ('{t}', '{t}.data', '{t}.header.stamp.sec', '{t}.x', 'encoders:{t}',
                'encoders:{t}:a,b', 'accel:c:{t}', 'accel:c:{t}.data', 'accel:c:{t}.linear.x',
                'accel:c:{t}.linear_acceleration.z', '{t}:data', 'accel:c', 'dte', '{t}[0]')


@settings(max_examples=examples(60))
@given(form=st.sampled_from(SIGNAL_FORMS), index=st.integers(0, 10_000),
       junk=st.text(alphabet='/.:[]0,a', max_size=4))
@example(form='accel:c:{t}', index=0, junk='')
@example(form='{t}.header.stamp.sec', index=3, junk='')
def test_the_signal_grammar_over_every_common_type_never_traces_back(every_type, form, index,
                                                                     junk):
    path, topics = every_type
    topic, _ = topics[index % len(topics)]
    from gear_dynamics.settings import params_file
    gear = params_file.gear_set({})           # a rig bag has none: the parameter file's
    try:
        measurement(_cached_read(path), form.format(t=topic) + junk, gear)
    except ONE_LINE as e:
        assert '\n' not in str(e)


_READ = {}


def _cached_read(path):
    if path not in _READ:
        _READ[path] = read(path)
    return _READ[path]

