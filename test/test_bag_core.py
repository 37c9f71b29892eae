"""The recording format and the offline tools without rclpy: the core writes a bag, reads it back.

Payloads are encoded with mcap-ros2-support's serializer from the schemas the writer stores, so
nothing here imports rclpy (the ROS glue is tested in test_recording.py).
"""

import os
import struct
import sys

import numpy as np
import pytest
import yaml

from gear_dynamics import bag, offline
from gear_dynamics.bag.writer import ChannelSpec, McapRecorder, message_definition
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair


@pytest.fixture
def no_rclpy(monkeypatch):
    monkeypatch.setitem(sys.modules, 'rclpy', None)       # any import of rclpy now fails


def encoder(type_name):
    from mcap_ros2._dynamic import serialize_dynamic
    return serialize_dynamic(type_name, message_definition(type_name))[type_name]


def test_core_writes_a_split_bag_that_the_offline_tools_read(tmp_path, no_rclpy):
    v = VirtualGearPair(PhysicalParams(), 392.7)
    rec = McapRecorder(str(tmp_path), {'package': 'gear_dynamics'}, split_size=40000,
                       chunk_size=8192)
    cloud = rec.channel(ChannelSpec('/dte_samples', 'sensor_msgs/msg/PointCloud2'))
    enc = encoder('sensor_msgs/msg/PointCloud2')
    fields = [{'name': n, 'offset': 8 * i, 'datatype': 8, 'count': 1}
              for i, n in enumerate(('t', 'dte', 'dte_rate', 'mesh_force'))]
    total = 0
    for k in range(1, 31):
        b = v.advance_to_index(200 * k)
        data = np.column_stack([(b.t_ns - b.t_ns[0]) * 1e-9, b.dte, b.dte_rate, b.mesh_force])
        msg = {'header': {'stamp': {'sec': int(b.t_ns[0]) // 10**9,
                                    'nanosec': int(b.t_ns[0]) % 10**9}, 'frame_id': 'gear_mesh'},
               'height': 1, 'width': b.t.size, 'fields': fields, 'is_bigendian': False,
               'point_step': 32, 'row_step': 32 * b.t.size,
               'data': data.astype('<f8').tobytes(), 'is_dense': True}
        rec.write(cloud, int(b.t_ns[0]), enc(msg))
        total += b.t.size
    rec.close()
    assert not rec.error, rec.error
    files = bag.bag_files(rec.bag)
    assert len(files) >= 2 and [os.path.basename(f) for f in files] == [
        f'{rec.name}_{i}.mcap' for i in range(len(files))]
    with open(os.path.join(rec.bag, 'metadata.yaml')) as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['message_count'] == 30 and info['relative_file_paths'] == [
        os.path.basename(f) for f in files]
    got = bag.read(rec.bag)
    assert got.summary and not got.damage, got.damage
    s = got.samples()
    assert s['dte'].size == total and np.all(np.diff(s['t_ns']) == 50000)
    result = offline.analyze(got, 0.05)
    assert result['samples'] == total and len(result['windows']) == total // 1000
    # The bag without its metadata.yaml (a crash): still read, and reindex is named.
    os.remove(os.path.join(rec.bag, 'metadata.yaml'))
    again = bag.read(rec.bag)
    assert again.samples()['dte'].size == total
    assert 'ros2 bag reindex' in again.damage


def test_every_topic_is_counted_and_only_the_asked_ones_decoded(tmp_path, no_rclpy, capsys):
    """A recording with the per-sample messages: analyze decodes only what it uses and still
    reports every topic's count and rate; export leaves the per-sample channel undecoded and
    says so; a reader asked for it gets it."""
    from gear_dynamics.cli import main
    from gear_dynamics.offline.analysis import ANALYZED_TOPICS
    from gear_dynamics.offline.export import reading_for_export
    from gear_dynamics.offline.runup import run_up, RunupProfile
    path = run_up(PhysicalParams(), RunupProfile(300.0, 320.0, 100.0, dwell=0.05),
                  str(tmp_path), per_sample=True, t0=1.7e9)
    whole = bag.read(path)
    samples = whole.samples()['dte'].size
    assert samples > 5000 and len(whole.messages['/dte_full']) == samples
    lean = bag.read(path, ANALYZED_TOPICS)
    assert '/dte_full' not in lean.messages and '/dte' not in lean.messages
    assert lean.counts['/dte_full'].count == samples                  # counted all the same
    assert lean.counts['/dte'].count == whole.counts['/dte'].count == len(whole.messages['/dte'])
    a = offline.analyze(lean)
    assert a['topics']['/dte_full']['count'] == samples
    assert a['topics']['/dte_full']['rate_hz'] == pytest.approx(20000.0, rel=1e-3)
    assert a['topics'] == offline.analyze(whole)['topics']
    assert a['duration_s'] == offline.analyze(whole)['duration_s']
    for_export = reading_for_export(bag.read, path)
    assert '/dte_full' not in for_export.messages and for_export.samples()['dte'].size == samples
    assert main(['export', path, '--out', str(tmp_path / 'csv')]) == 0
    out = capsys.readouterr()
    assert '/dte_full left out' in out.err and 'dte_samples.csv' in out.out
    assert not (tmp_path / 'csv' / 'dte_full.csv').exists()


def test_the_fast_point_cloud_decoder_gives_the_generic_decoders_fields():
    """dte_samples decoded at struct speed: every field as mcap-ros2's generic decoder has it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag import cdr
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    with open(path, 'rb') as f:
        seen = 0
        for schema, channel, message in make_reader(f).iter_messages(topics=['/dte_samples']):
            generic = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
            fast = cdr.decode_point_cloud(message.data)
            for name in ('height', 'width', 'is_bigendian', 'point_step', 'row_step', 'data',
                         'is_dense'):
                assert getattr(fast, name) == getattr(generic, name), name
            assert (fast.header.stamp.sec, fast.header.stamp.nanosec, fast.header.frame_id) == (
                generic.header.stamp.sec, generic.header.stamp.nanosec, generic.header.frame_id)
            assert [(f.name, f.offset, f.datatype, f.count) for f in fast.fields] == [
                (g.name, g.offset, g.datatype, g.count) for g in generic.fields]
            seen += 1
    assert seen > 10
    with pytest.raises(struct.error):
        cdr.decode_point_cloud(message.data[:40])                # cut short: damaged input
    assert type(bag.read(path).messages['/dte_samples'][0][2]) is type(fast)   # the one used


def test_batches_of_two_layouts_in_turn_decode_as_the_generic_decoder_does():
    """The fast decoder's remembered layout never leaks into a batch of another layout."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag import cdr
    from gear_dynamics.bag.layout import accel_layout, PointLayout, SAMPLES, TACHOMETER
    accel = accel_layout(('pinion_radial', 'gear_axial'))
    name = 'sensor_msgs/msg/PointCloud2'
    decoder = DecoderFactory().decoder_for('cdr', Schema(
        id=1, name=name, encoding='ros2msg', data=message_definition(name).encode()))
    batches = []
    for i, layout in enumerate([SAMPLES, SAMPLES, accel, SAMPLES, TACHOMETER,
                                TACHOMETER, SAMPLES] * 2):
        width = 3 + i % 2                             # the width differs from one to the next
        data = np.arange(width * len(layout.fields), dtype='<f8').tobytes()
        batches.append(cdr.point_cloud(10**9 + i, 'frame' * (i % 3), width, data, layout))
    layouts = set()
    for payload in batches:
        generic = decoder(payload)
        fast = cdr.decode_point_cloud(payload)
        assert ([(f.name, f.offset, f.datatype, f.count) for f in fast.fields]
                == [(g.name, g.offset, g.datatype, g.count) for g in generic.fields])
        assert (fast.width, fast.data, fast.header.stamp.nanosec, fast.header.frame_id) == (
            generic.width, generic.data, generic.header.stamp.nanosec, generic.header.frame_id)
        layouts.add(PointLayout.of_message(fast))
    assert layouts == {SAMPLES, accel, TACHOMETER}
    # A point cloud of a scene (float32 x, y, z) is no batch: export writes its messages as
    # rows, and point_samples refuses it by name.
    scene = cdr.decode_point_cloud(batches[0])
    scene.fields = [type(f)(n, 4 * i, 7, 1) for i, (n, f) in enumerate(zip('xyz', scene.fields))]
    assert PointLayout.of_message(scene) is None


def test_the_fast_joint_state_decoder_gives_the_generic_decoders_fields(tmp_path):
    """joint_states at struct speed: the node's and another writer's (rosbags, names of any
    length, empty sequences) decode as mcap-ros2's generic decoder decodes them."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag import cdr
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    with open(path, 'rb') as f:
        found = list(make_reader(f).iter_messages(topics=['/joint_states']))
    payloads = [message.data for _, _, message in found]
    generic = DecoderFactory().decoder_for(found[0][1].message_encoding, found[0][0])
    payloads += [cdr.joint_state(123_456_789_012, names, p, v, e) for names, p, v, e in [
        (['a'], [1.5], [], []), (['pinion_x', 'gear'], [], [2.0, -3.0], [0.25, 4.0]),
        ([], [], [], []), (['ü' * 5, 'b' * 7, 'c'], [1.0, 2.0, 3.0], [4.0] * 3, [])]]
    # Layouts seen before (one unpack): other stamps and values; then as long, but another
    # joint's name, another frame_id, another split of the values between the sequences.
    rng = np.random.default_rng(3)
    payloads += [cdr.joint_state(int(t), ['pinion_x', 'gear'], [], list(rng.normal(size=2)),
                                 list(rng.normal(size=2))) for t in rng.integers(0, 2**60, 5)]
    payloads += [cdr.joint_state(7, ['pinion_y', 'gear'], [], [2.0, -3.0], [0.25, 4.0]),
                 cdr.joint_state(7, ['pinion_x', 'gear'], [], [1.0, 2.0, 3.0], [4.0]),
                 cdr.joint_state(7, ['pinion_x', 'gear'], [1.0, 2.0, 3.0, 4.0], [], [])]
    w = cdr.CdrWriter().header(7, 'x')
    w.u32(2).string('pinion_').string('gear')
    payloads.append(w.f64_seq([]).f64_seq([2.0, -3.0]).f64_seq([0.25, 4.0]).bytes())
    assert len({len(d) for d in payloads[-9:]}) == 1        # all of one length
    fields = ('name', 'position', 'velocity', 'effort')
    for data in payloads:
        fast, slow = cdr.decode_joint_state(data), generic(data)
        assert [list(getattr(fast, n)) for n in fields] == [list(getattr(slow, n)) for n in fields]
        assert (fast.header.stamp.sec, fast.header.stamp.nanosec, fast.header.frame_id) == (
            slow.header.stamp.sec, slow.header.stamp.nanosec, slow.header.frame_id)
    assert len(payloads) > 10
    for cut in (10, 30, len(payloads[0]) - 3):
        with pytest.raises(struct.error):
            cdr.decode_joint_state(payloads[0][:cut])            # cut short: damaged input
    assert type(bag.read(path).messages['/joint_states'][0][2]) is type(fast)  # the one used



def test_the_fast_wrench_decoder_gives_the_generic_decoders_fields():
    """A measured torque at struct speed (a rig's 1 kHz WrenchStamped, the node's mesh force):
    the node's payloads and any values decode as mcap-ros2's generic decoder decodes them."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag import cdr
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    with open(path, 'rb') as f:
        found = list(make_reader(f).iter_messages(topics=['/mesh_force']))
    payloads = [message.data for _, _, message in found]
    generic = DecoderFactory().decoder_for(found[0][1].message_encoding, found[0][0])
    payloads += [cdr.wrench_stamped(123_456_789_012, frame, force, torque)
                 for frame, force, torque in [('', (0.0, -1.5, 2e300), (1e-300, 3.0, -0.0)),
                                              ('rig/torque_flange_ü', (1, 2, 3), (4, 5, 6))]]
    # A layout seen before (one unpack): other stamps and values; then another frame_id as long.
    rng = np.random.default_rng(5)
    payloads += [cdr.wrench_stamped(int(t), 'rig/flange', rng.normal(size=3), rng.normal(size=3))
                 for t in rng.integers(0, 2**60, 4)]
    payloads.append(cdr.wrench_stamped(9, 'rig/flangf', (1, 2, 3), (4, 5, 6)))
    for data in payloads:
        fast, slow = cdr.decode_wrench_stamped(data), generic(data)
        assert [(getattr(fast.wrench, v).x, getattr(fast.wrench, v).y, getattr(fast.wrench, v).z)
                for v in ('force', 'torque')] == [
            (getattr(slow.wrench, v).x, getattr(slow.wrench, v).y, getattr(slow.wrench, v).z)
            for v in ('force', 'torque')]
        assert (fast.header.stamp.sec, fast.header.stamp.nanosec, fast.header.frame_id) == (
            slow.header.stamp.sec, slow.header.stamp.nanosec, slow.header.frame_id)
    assert len(payloads) > 10
    for cut in (10, 30, len(payloads[-1]) - 3):
        with pytest.raises(struct.error):
            cdr.decode_wrench_stamped(payloads[-1][:cut])        # cut short: damaged input
    assert type(bag.read(path).messages['/mesh_force'][0][2]) is type(fast)   # the one used

def _same_reading(a, b):
    assert a.topics == b.topics and a.metadata == b.metadata
    assert {t: vars(c) for t, c in a.counts.items()} == {t: vars(c) for t, c in b.counts.items()}
    assert a.messages.keys() == b.messages.keys()
    for topic in a.messages:
        assert [m[:2] for m in a.messages[topic]] == [m[:2] for m in b.messages[topic]], topic
    sa, sb = a.samples(), b.samples()
    assert all(np.array_equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize('topics', [None, {'dte_samples', 'events'}])
def test_reading_through_the_index_is_reading_record_by_record(tmp_path, topics):
    """The index path (a finished file) and the streaming path give the same recording: ours
    (a run-up), the kept node recording, and a file another writer wrote (mcap-ros2 Writer)."""
    from mcap_ros2.writer import Writer

    from gear_dynamics.offline.runup import run_up, RunupProfile
    ours = run_up(PhysicalParams(), RunupProfile(300.0, 330.0, 60.0, dwell=0.05),
                   str(tmp_path), per_sample=True, t0=1.7e9)
    kept = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    other = tmp_path / 'other.mcap'
    with open(other, 'wb') as f:
        w = Writer(f, chunk_size=2048)
        schema = w.register_msgdef('std_msgs/msg/String', 'string data\n')
        for i in range(300):
            w.write_message(topic='/chatter', schema=schema, message={'data': f'hello {i}'},
                            log_time=i * 10**7, publish_time=i * 10**7)
        w.finish()
    for path in (ours, kept, str(other)):
        _same_reading(bag.read(path, topics), bag.read(path, topics, indexed=False))
    assert bag.read(str(other)).counts['/chatter'].count == 300


def test_a_damaged_chunk_of_a_finished_file_is_read_as_damaged(tmp_path):
    """A flipped bit inside a chunk of a finished file: the index path checks the chunk's CRC
    and hands the file to the streaming reader, which reads up to it and says so."""
    kept = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    data = bytearray(open(kept, 'rb').read())
    data[len(data) // 2] ^= 0x10                      # inside a chunk of the data section
    path = tmp_path / 'flipped.mcap'
    path.write_bytes(bytes(data))
    rec = bag.read(str(path))
    assert rec.damage and rec.damage == bag.read(str(path), indexed=False).damage


def test_messages_are_decoded_with_the_collector_paused_and_it_runs_again_after(monkeypatch):
    """The cyclic collector is paused while a recording's messages are decoded (its passes
    over the growing heap cost twice the decoding), on again after a read, also one that
    fails; a caller that had it off keeps it off."""
    import gc

    from gear_dynamics.bag import reader
    kept = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'node_recording.mcap')
    seen = []
    real = reader.decode_payload

    def watched(*args):
        seen.append(gc.isenabled())
        return real(*args)
    monkeypatch.setattr(reader, 'decode_payload', watched)
    assert gc.isenabled()
    rec = bag.read(kept)
    assert rec.messages and seen and not any(seen) and gc.isenabled()

    def failing(*args):
        raise RuntimeError('a decoder that fails')
    monkeypatch.setattr(reader, 'decode_payload', failing)
    with pytest.raises(RuntimeError, match='fails'):
        bag.read(kept)
    assert gc.isenabled()
    gc.disable()
    try:
        with reader.gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def _rosbags_copy(src, dst, storage):
    """Our recording rewritten by rosbags' Writer (another rosbag2 writer), message for message."""
    import pathlib

    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with AnyReader([pathlib.Path(src)], default_typestore=store) as reader, \
            Writer(pathlib.Path(dst), version=9, storage_plugin=plugin) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in reader.connections}
        for c, t, raw in reader.messages():
            writer.write(conns[c.id], t, raw)


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_a_bag_another_rosbag2_writer_wrote_is_analysed_and_exported(tmp_path, no_rclpy, capsys,
                                                                     storage):
    """rosbags' Writer (not ours), both storages, its own file names (``<bag>.db3``): analyze
    and export read it; the analysis is the one of the original (no gear_dynamics metadata in
    it: the default gear set, the one the run-up used); resimulate says what is missing."""
    import json

    from gear_dynamics.cli import main
    from gear_dynamics.offline.runup import run_up, RunupProfile
    src = run_up(PhysicalParams(), RunupProfile(300.0, 340.0, 80.0, dwell=0.05),
                 str(tmp_path / 'ours'), t0=1.7e9)
    dst = tmp_path / f'rig_{storage}'
    _rosbags_copy(src, dst, storage)
    assert any(p.suffix == ('.db3' if storage == 'sqlite3' else '.mcap') for p in dst.iterdir())
    ours, theirs = bag.read(src), bag.read(str(dst))
    assert theirs.topics == ours.topics
    assert {t: c.count for t, c in theirs.counts.items()} == \
        {t: c.count for t, c in ours.counts.items()}
    assert all(np.array_equal(ours.samples()[k], theirs.samples()[k]) for k in ours.samples())
    a, b = offline.analyze(ours), offline.analyze(theirs)
    assert b['orders'] == a['orders'] and b['windows'] == a['windows']
    assert main(['analyze', str(dst), '--json']) == 0
    assert json.loads(capsys.readouterr().out)['topics']['/joint_states']['count'] == \
        ours.counts['/joint_states'].count
    assert main(['export', str(dst), '--out', str(tmp_path / 'csv')]) == 0
    capsys.readouterr()
    with open(tmp_path / 'csv' / 'dte.csv') as f:
        assert sum(1 for _ in f) == ours.counts['/dte'].count + 1
    assert main(['resimulate', str(dst)]) == 1
    assert 'no gear_dynamics metadata' in capsys.readouterr().err


def test_a_database_that_is_no_bag_is_one_line(tmp_path, capsys):
    from gear_dynamics.cli import main
    bad = tmp_path / 'x.db3'
    bad.write_bytes(b'SQLite format 3\x00' + b'\x00' * 200)
    assert main(['analyze', str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'not a readable rosbag2 sqlite3 file' in err[0]


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_a_rig_bag_without_the_nodes_topics_is_read(tmp_path, no_rclpy, capsys, storage):
    """What ``ros2 bag record`` makes at a rig: its own sensors only (a TE sensor, encoders, an
    accelerometer), written by rosbags: analyze counts them, export tables them, calibrate's
    measurement reads the sensor, resimulate says the inputs are unknown."""
    import csv
    import json
    import pathlib

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    from gear_dynamics.cli import main
    from gear_dynamics.offline.measurement import measurement
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    path = tmp_path / 'rig'
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as w:
        te = w.add_connection('/rig/te', 'std_msgs/msg/Float64', typestore=store)
        imu = w.add_connection('/rig/imu', 'sensor_msgs/msg/Imu', typestore=store)
        for i in range(200):
            t = 10**18 + i * 10**6                                     # 1 kHz
            w.write(te, t, store.serialize_cdr(T['std_msgs/msg/Float64'](data=1e-6 * i),
                                               'std_msgs/msg/Float64'))
            if i % 10 == 0:
                stamp = T['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9)
                header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='housing')
                v3 = T['geometry_msgs/msg/Vector3']
                q = T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
                msg = T['sensor_msgs/msg/Imu'](
                    header=header, orientation=q, orientation_covariance=np.zeros(9),
                    angular_velocity=v3(x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=v3(x=0.1 * i, y=0.0, z=9.81),
                    linear_acceleration_covariance=np.zeros(9))
                w.write(imu, t, store.serialize_cdr(msg, 'sensor_msgs/msg/Imu'))
    assert main(['analyze', str(path), '--json']) == 0
    topics = json.loads(capsys.readouterr().out)['topics']
    assert topics['/rig/te']['count'] == 200 and topics['/rig/imu']['count'] == 20
    assert topics['/rig/te']['rate_hz'] == pytest.approx(1000.0)
    assert main(['export', str(path), '--out', str(tmp_path / 'csv')]) == 0
    capsys.readouterr()
    with open(tmp_path / 'csv' / 'rig__imu.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20 and float(rows[3]['linear_acceleration.x']) == pytest.approx(3.0)
    sensor = measurement(bag.read(str(path)), '/rig/te.data')
    assert sensor.values.size == 200 and sensor.values[-1] == pytest.approx(1.99e-4)
    assert main(['resimulate', str(path)]) == 1
    assert 'no gear_dynamics metadata' in capsys.readouterr().err
    assert pathlib.Path(path).is_dir()


def _rig_bag(path, seconds=1.0, rate=1000, speeds=(300.0, 360.0), torque=120.0):
    """A rig's own bag (rosbags' Writer, sqlite3): a drive's JointState at ``rate`` Hz ramping
    ``speeds`` (rad/s) and a flange's WrenchStamped torque (N*m), stamped, on the rig's names."""
    from rig_bags import write_rig_bag
    n = int(seconds * rate)
    t_ns = 1_700_000_000 * 10**9 + np.arange(n) * (10**9 // rate)
    speed = speeds[0] + (speeds[1] - speeds[0]) * np.arange(n) / n
    write_rig_bag(path, t_ns, speed, np.full(n, torque))


def test_the_twin_follows_a_rig_bag_and_its_recording_resimulates_exactly(tmp_path, capsys):
    """gear-dynamics twin: the rig's measured speed and torque (its own topic names, mapped the
    ROS way) drive the twin as sim_node with the same parameter file would; the twin's bag
    resimulates exactly and its speed follows the rig's."""
    import json

    from gear_dynamics.cli import main
    _rig_bag(tmp_path / 'rig')
    rig = tmp_path / 'rig.yaml'
    rig.write_text('/**:\n  ros__parameters:\n    inputs: {speed_source: joint_state, '
                   'torque_source: wrench, delay: 0.005}\n    gear: {khm1: 2.2e+8}\n')
    args = ['twin', str(tmp_path / 'rig'), '--params-file', str(rig), '--out',
            str(tmp_path / 'twins'), '-r', 'speed_measured:=/drive/joint_states']
    wrong = tmp_path / 'wrong.yaml'                # a source sim_node refuses, by its key
    wrong.write_text(rig.read_text().replace('joint_state', 'measured'))
    assert main([a.replace(str(rig), str(wrong)) for a in args]) == 2
    assert ("inputs.speed_source = 'measured' is not allowed: one of command, joint_state"
            in capsys.readouterr().err)
    assert main(args) == 1                        # the torque's topic is not mapped: named
    assert 'map it with -r torque_measured:=TOPIC' in capsys.readouterr().err
    assert main(args[:-2] + ['-r', 'torque_measured:=/flange/wrench']) == 1
    assert 'map it with -r speed_measured:=TOPIC' in capsys.readouterr().err
    assert main(args + ['-r', 'torque_measured:/flange/wrench']) == 2      # not FROM:=TO
    capsys.readouterr()
    assert main(args + ['-r', 'torque_measured:=/flange/wrench']) == 0
    assert 'measurements' in capsys.readouterr().out
    (made,) = [p for p in (tmp_path / 'twins').iterdir() if p.name.startswith('twin')]
    twin = bag.read(str(made))
    assert twin.gear_set().khm1 == 2.2e8
    speeds = [m[2].velocity[0] for m in twin.messages['/joint_states']]
    torques = [m[2].effort[0] for m in twin.messages['/joint_states']]
    assert speeds[-1] == pytest.approx(360.0, rel=0.01) and speeds[0] < 310.0
    assert torques[-1] == pytest.approx(120.0)
    assert main(['resimulate', str(made), '--json']) == 0
    r = json.loads(capsys.readouterr().out)
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['samples_compared'] > 15000


def test_the_fast_decoders_of_a_rigs_pulses_and_samples_give_the_generic_fields(tmp_path):
    """TimeReference (a tachometer's pulse) and Imu (an accelerometer's sample) written by
    rosbags decode at struct speed as mcap-ros2's generic decoder decodes them."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rig_bags import write_mixed_rig_bag

    from gear_dynamics.bag import cdr
    t = 1_700_000_000_123_456_789 + np.arange(5) * 1_000_000
    write_mixed_rig_bag(tmp_path / 'rig', t, np.full(5, 350.0), np.full(5, 96.25), accel_ns=t,
                        accel=np.linspace(-3.0, 4.0, 5), pulses_ns=t + 17)
    path = next((tmp_path / 'rig').glob('*.mcap'))
    decoders = {'/rig/tach': cdr.decode_time_reference, '/rig/imu': cdr.decode_imu}
    seen = dict.fromkeys(decoders, 0)

    def fields(m, prefix=''):
        out = {}
        for name in getattr(m, '__slots__', ()) or vars(m):
            v = getattr(m, name)
            if hasattr(v, '__slots__') or hasattr(v, '__dict__') and not isinstance(v, type):
                out.update(fields(v, f'{prefix}{name}.'))
            else:
                out[prefix + name] = list(v) if isinstance(v, (list, tuple, np.ndarray)) else v
        return out

    with open(path, 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=list(decoders)):
            generic = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
            fast = decoders[channel.topic](message.data)
            assert fields(fast) == fields(generic)
            seen[channel.topic] += 1
            with pytest.raises(struct.error):
                decoders[channel.topic](message.data[:30])          # cut short: damaged input
    assert seen == {'/rig/tach': 5, '/rig/imu': 5}
    rec = bag.read(str(tmp_path / 'rig'))
    assert type(rec.messages['/rig/tach'][0][2]) is cdr.TimeReference      # the one used
    assert type(rec.messages['/rig/imu'][0][2]) is cdr.Imu
    # The pulses' stamps straight from the bytes of a streamed topic: the decoded ones.
    streamed = bag.read(str(tmp_path / 'rig'), set())
    assert streamed.header_stamps('/rig/tach').tolist() == (t + 17).tolist() == [
        bag.fields.header_ns(m) for _, _, m in rec.messages['/rig/tach']]
    assert streamed.header_stamps('/rig/none').size == 0
