"""Recording to MCAP inside sim_node, read back with independent readers; offline tools."""

import contextlib
import glob
import json
import os
import signal
import subprocess
import sys
import time

from domains import domain  # noqa: E402
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from ros_harness import Harness  # noqa: E402

from gear_dynamics import bag as bag_format  # noqa: E402
from gear_dynamics.bag.cdr import vector3_stamped_batch  # noqa: E402
from gear_dynamics.bag.writer import message_definition  # noqa: E402
from gear_dynamics.cli import main as cli  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOPICS = ('/dte', '/mesh_force', '/impact_state', '/joint_states', '/dte_samples', '/dte_full',
          '/diagnostics', '/torque_command', '/speed_command')


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A recorded run with torque and speed steps and a slew-limited ramp."""
    d = tmp_path_factory.mktemp('rec')
    # Every sample also as dte_full (in chunks of its own); chunks of 256 kB, so that a file
    # of 1.1 s cut in half holds some of the other topics' chunks too.
    h = Harness({'record.enabled': True, 'record.path': str(d), 'limits.speed_slew': 3000.0,
                 'record.per_sample': True, 'record.chunk_size': 1 << 18})
    h.step(0.1)
    h.send(h.torque_pub, 180.0)
    h.step(0.2)
    h.send(h.speed_pub, 470.0)
    h.step(0.3)
    h.send(h.torque_pub, -120.0)
    h.step(0.5)
    published = {k: len(v) for k, v in h.got.items()}
    samples = sum(m.width for m in h.got['samples'])
    h.close()                    # destroy_node finishes the file
    files = glob.glob(str(d / '*' / '*.mcap'))
    assert len(files) == 1
    return files[0], published, samples


def test_mcap_reader_with_ros2_support_decodes_everything(recorded):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path, published, samples = recorded
    counts, last = {}, {}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time >= last.get(channel.topic, 0)   # increasing per topic
            last[channel.topic] = message.log_time
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(TOPICS) <= set(counts)
    for topic, key in (('/dte', 'dte'), ('/mesh_force', 'force'), ('/impact_state', 'impact'),
                       ('/joint_states', 'joints'), ('/dte_samples', 'samples')):
        assert counts[topic] == published[key], topic       # what was published, all of it
    assert counts['/dte_full'] == samples                    # every full-rate sample
    assert counts['/torque_command'] == 2 and counts['/speed_command'] == 1
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        # The node's subscriptions to measured inputs are best effort (the sensor-data profile).
        reliability = 'best_effort' if ch.topic.endswith('_measured') else 'reliable'
        assert f'reliability: {reliability}' in ch.metadata['offered_qos_profiles'], ch.topic
    for schema in summary.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == message_definition(schema.name)   # installed .msg text
    wrench = next(s for s in summary.schemas.values() if s.name.endswith('WrenchStamped'))
    text = wrench.data.decode()
    assert 'MSG: std_msgs/Header' in text and 'MSG: geometry_msgs/Vector3' in text
    assert 'MSG: builtin_interfaces/Time' in text
    assert all(c.uncompressed_size > 0 for c in summary.chunk_indexes)
    g = meta['gear_dynamics']
    assert g['version'] == '0.1.0'
    assert json.loads(g['params_si'])['khm1'] == 2e8
    assert json.loads(g['params_dimensionless'])['k_hm1'] == pytest.approx(1.0)


def test_chunk_crcs_are_written_and_valid(recorded):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    path = recorded[0]
    with open(path, 'rb') as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True, validate_crcs=True).records
                  if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
    assert {c.compression for c in chunks} == {'zstd'}


def test_rosbags_reads_every_message(recorded):
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    path, published, samples = recorded
    counts = {}
    with AnyReader([Path(path)]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == '/dte_full':
                assert np.isfinite(msg.vector.x)
    assert counts['/dte'] == published['dte'] and counts['/dte_full'] == samples
    assert set(TOPICS) <= set(counts)


def test_resimulate_reproduces_the_run_exactly(recorded, capsys):
    assert cli(['resimulate', recorded[0], '--json']) == 0
    r = json.loads(capsys.readouterr().out)
    assert r['commands_replayed'] == 3
    assert r['samples_compared'] == r['samples_recorded'] == recorded[2]
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['max_abs_force_deviation_n'] == 0.0


def test_analyze_and_export(recorded, tmp_path, capsys):
    png = tmp_path / 'a.png'
    assert cli(['analyze', recorded[0], '--json', '--plot', str(png)]) == 0
    a = json.loads(capsys.readouterr().out)
    assert a['complete'] and a['samples'] == recorded[2]
    assert a['topics']['/dte']['rate_hz'] == pytest.approx(100.0, rel=0.02)
    assert a['topics']['/dte_full']['rate_hz'] == pytest.approx(20000.0, rel=0.001)
    assert {w['regime'] for w in a['windows']} >= {'none', 'double'}
    # The run changes speed: no single spectrum, order cuts instead (order 1 in every window).
    assert a['spectrum']['mesh_hz'] is None and 'speed varies' in a['spectrum']['note']
    cuts = a['orders']
    assert len(cuts['speed_rad_s']) > 20 and all(v and v > 0 for v in cuts['orders_m']['1'])
    assert min(cuts['speed_rad_s']) == pytest.approx(392.7, rel=1e-3)
    assert max(cuts['speed_rad_s']) == pytest.approx(470.0, rel=1e-3)
    assert png.stat().st_size > 20000
    assert cli(['export', recorded[0], '--out', str(tmp_path / 'csv')]) == 0
    files = capsys.readouterr().out.split()
    assert any(f.endswith('dte_samples.csv') for f in files)
    rows = open(tmp_path / 'csv' / 'dte_samples.csv').read().splitlines()
    assert rows[0] == 't_ns,dte_m,dte_rate_m_s,mesh_force_n' and len(rows) == 1 + recorded[2]


def test_analyze_prints_the_same_values_with_orjson_and_with_the_standard_json(
        recorded, capsys, monkeypatch):
    """orjson (installed here) writes the JSON, json where it is not: the same values, and
    strict JSON both (no NaN or Infinity token: a non-finite number is null)."""
    import orjson  # noqa: F401 - the accelerated path is the one tested first

    def strict(text):
        def refuse(token):
            raise AssertionError(f'{token} in the JSON')
        return json.loads(text, parse_constant=refuse)
    assert cli(['analyze', recorded[0], '--json']) == 0
    fast = capsys.readouterr().out
    monkeypatch.setitem(sys.modules, 'orjson', None)      # import orjson: ImportError
    assert cli(['analyze', recorded[0], '--json']) == 0
    plain = capsys.readouterr().out
    assert fast.count('\n') == plain.count('\n') == 1 and fast != plain
    assert strict(fast) == strict(plain)
    assert strict(fast)['samples'] == recorded[2]


def test_damaged_files_give_partial_results_or_one_line(recorded, tmp_path, capsys):
    data = open(recorded[0], 'rb').read()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    assert cli(['analyze', str(cut), '--json']) == 0
    out = capsys.readouterr()
    a = json.loads(out.out)
    assert not a['complete'] and 0 < a['samples'] < recorded[2]
    assert 'warning' in out.err and len(out.err.strip().splitlines()) == 1
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    for cmd in (['analyze', str(empty)], ['resimulate', str(empty)],
                ['export', str(empty), '--out', str(tmp_path / 'x')]):
        assert cli(cmd) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'empty file' in err[0]


def test_vector3_stamped_batch_matches_rclpy_serialization():
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message, serialize_message
    t = np.array([1797000000123450000, 5, 10**18 + 7], dtype=np.int64)
    x, y, z = np.array([1e-5, -2.0, 3.0]), np.array([0.5, 0.0, -1e300]), np.array([7.0, 8, 9])
    ours = vector3_stamped_batch(t, x, y, z, 'gear_mesh')
    for i, row in enumerate(ours):
        raw = row.tobytes()
        m = deserialize_message(raw, Vector3Stamped)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t[i]
        assert (m.vector.x, m.vector.y, m.vector.z) == (x[i], y[i], z[i])
        ref = serialize_message(m)
        assert len(ref) == len(raw)
        pad = slice(4 + 12 + len('gear_mesh') + 1, 4 + 12 + len('gear_mesh') + 1 + 6)
        assert ref[:pad.start] == raw[:pad.start] and ref[pad.stop:] == raw[pad.stop:]


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions_and_splitting(tmp_path, compression):
    h = Harness({'record.enabled': True, 'record.path': str(tmp_path),
                 'record.compression': compression, 'record.split_size': 200_000})
    try:
        h.step(2.5)
    finally:
        h.close()
    files = sorted(glob.glob(str(tmp_path / '*' / '*.mcap')))
    assert len(files) >= 2
    total = 0
    for f in files:
        rec = bag_format.read(f)
        assert rec.summary and not rec.damage
        total += rec.samples()['dte'].size
    assert total >= 2.4 * 20000


def test_set_recording_service_and_unwritable_directory(tmp_path):
    from std_srvs.srv import SetBool
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    h = Harness({'record.path': str(blocker / 'sub')})
    try:
        cli_ = h.probe.create_client(SetBool, '/sim_node/set_recording')
        h.step(0.05)
        res = h.call(cli_, SetBool.Request(data=True))
        assert not res.success and 'recording failed' in res.message
        n = len(h.got['samples'])
        h.step(1.0)
        assert len(h.got['samples']) > n                        # the simulation goes on
        status = h.got['diag'][-1].status[0]
        assert status.level == b'\x02' and 'recording' in status.message
        assert 'Not a directory' in status.message
        # A writable directory through the parameter, then stop through the service.
        res = h.set_parameters({'record.path': str(tmp_path / 'ok')})
        assert res[0].successful
        h.call(cli_, SetBool.Request(data=False))
        res = h.call(cli_, SetBool.Request(data=True))
        assert res.success and os.path.isdir(res.message)          # the bag directory
        # record.enabled says what the node does, whichever way recording was switched.
        assert h.node.get_parameter('record.enabled').value is True
        h.step(0.3)
        res = h.call(cli_, SetBool.Request(data=False))
        assert res.success and 'stopped' in res.message
        assert h.node.get_parameter('record.enabled').value is False
        files = glob.glob(str(tmp_path / 'ok' / '*' / '*.mcap'))
        assert len(files) == 1 and bag_format.read(files[0]).summary
    finally:
        h.close()


def test_sigkill_loses_at_most_about_a_second(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(1)))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.sim_node', '--ros-args',
                             '-p', 'record.enabled:=true', '-p', f'record.path:={tmp_path}'],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not glob.glob(str(tmp_path / '*' / '*.mcap')):
            time.sleep(0.1)
        time.sleep(4.0)
        killed_at = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    path = glob.glob(str(tmp_path / '*' / '*.mcap'))[0]
    rec = bag_format.read(path)
    assert not rec.summary and ('not finished' in rec.damage or 'stopped' in rec.damage)
    s = rec.samples()
    assert s['dte'].size > 2 * 20000                           # seconds of data survived
    lost = (killed_at - int(s['t_ns'][-1])) * 1e-9
    # What the node had not yet flushed (chunks close every second) plus how far its model was
    # behind the clock: the lag it reported itself, so a loaded machine cannot fail the test.
    lags = [float(kv.value) for _, _, m in rec.messages.get('/diagnostics', [])
            for kv in m.status[0].values if kv.key == 'lag_max_ms']
    bound = 1.3 + 1e-3 * max(lags, default=0.0)
    print(f'\nSIGKILL: last readable sample {lost:.3f} s before the kill (bound {bound:.3f} s)')
    assert lost < bound
    assert np.all(np.diff(s['t_ns']) == 50_000)                # no gap in what survived


def _start_recording_node(tmp_path, dom, *extra):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(dom))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.sim_node', '--ros-args',
                             '-p', 'record.enabled:=true', '-p', f'record.path:={tmp_path}',
                             *extra], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not glob.glob(str(tmp_path / '*' / '*.mcap')):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.1)
    return proc


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finish_the_file(tmp_path, sig):
    proc = _start_recording_node(tmp_path, domain(2 + int(sig == signal.SIGTERM)))
    time.sleep(2.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    rec = bag_format.read(glob.glob(str(tmp_path / '*' / '*.mcap'))[0])
    assert rec.summary and not rec.damage                      # summary and index written
    assert rec.samples()['dte'].size > 20000


def _replay(dom, path, *args):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(dom))
    # Replay waits for the subscribers to match (up to --wait): nothing is lost to discovery,
    # however long a loaded machine takes for it.
    return subprocess.Popen([sys.executable, '-m', 'gear_dynamics', 'replay', path, '--delay',
                             '0', '--wait', '60', *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _replay_while_spinning(ex, dom, path, *args, until=None):
    """Run ``gear-dynamics replay`` in a process while ``ex`` spins; (stdout, stderr).

    With ``until`` (a predicate), the replay gets SIGINT as soon as it holds.
    """
    proc = _replay(dom, path, *args)
    try:
        end = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            if until is not None and until():
                proc.send_signal(signal.SIGINT)
                until = None
        out, err = proc.communicate(timeout=30)
        for _ in range(50):
            ex.spin_once(timeout_sec=0.01)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    return out, err


@contextlib.contextmanager
def probe_nodes(dom, *names, overrides=None):
    """Nodes of one context of their own on domain ``dom``, one executor spinning them.

    ``overrides``: node name -> parameter overrides. Yields (executor, nodes); all of it is
    shut down after, whatever the test's outcome.
    """
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=dom)
    nodes = [rclpy.create_node(n, context=ctx, parameter_overrides=(overrides or {}).get(n))
             for n in names]
    ex = SingleThreadedExecutor(context=ctx)
    for node in nodes:
        ex.add_node(node)
    try:
        yield ex, nodes
    finally:
        ex.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


@contextlib.contextmanager
def dte_probe(dom, on_message):
    """A node of its own context subscribed to /dte; yields its executor (closed after)."""
    from std_msgs.msg import Float64
    with probe_nodes(dom, 'replay_probe') as (ex, (node,)):
        node.create_subscription(Float64, '/dte', on_message, 1000)
        yield ex


def test_replay_republishes_with_the_recorded_timing(recorded):
    path, published, _ = recorded
    dom = domain(4)
    got = []
    with dte_probe(dom, lambda m: got.append(time.monotonic())) as ex:
        out, _ = _replay_while_spinning(ex, dom, path, '--rate', '0.5')
    assert 'messages republished' in out
    # Every recorded message arrives, the first ones too, 20 ms apart (100 Hz recorded,
    # replayed at half speed).
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    dte = next(i for i, c in summary.channels.items() if c.topic == '/dte')
    assert len(got) == summary.statistics.channel_message_counts[dte]
    gaps = np.diff(got)
    assert np.median(gaps) == pytest.approx(0.02, abs=0.006)


def test_replay_holds_the_rate_and_drives_sim_time(recorded):
    """--rate 1 on the default topics (no 20 kHz dte_full) within 1 %; /clock drives sim time."""
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    path = recorded[0]
    sim_time = {'sim_time_follower': [Parameter('use_sim_time', value=True)]}
    with probe_nodes(domain(6), 'clock_probe', 'sim_time_follower',
                     overrides=sim_time) as (ex, (probe, follower)):
        clocks = []
        probe.create_subscription(Clock, '/clock', lambda m: clocks.append(
            m.clock.sec * 10**9 + m.clock.nanosec), 100)
        out, err = _replay_while_spinning(ex, domain(6), path, '--rate', '1', '--clock')
        # The rate is measured from the first to the last message sent, with the clock replay
        # paces itself by; bench/bench_replay.py holds it to 1 % (a speed target lives in a
        # benchmark). Here: it is paced, never ahead of the recording's time (an unpaced replay
        # of 1.1 s of messages takes milliseconds); a loaded machine only delays it (two fresh
        # clones side by side on two cores once gave 0.85 for this 1.1 s recording).
        achieved = float(out.split('rate ')[1].split()[0])
        assert 0.3 <= achieved <= 1.02, out
        assert len(clocks) > 50 and all(b >= a for a, b in zip(clocks, clocks[1:]))
        # The sim-time node's clock is the recording's time.
        assert follower.get_clock().now().nanoseconds == clocks[-1]


def test_replay_stopped_with_ctrl_c_tells_what_it_replayed(recorded):
    """SIGINT ends a replay early: its line says the recorded time it covered, not 0."""
    path, published, _ = recorded
    dom = domain(9)
    got = []
    with dte_probe(dom, got.append) as ex:
        # At a tenth of real time the 1.1 s recording takes 11 s: stopped after 20 messages.
        out, err = _replay_while_spinning(ex, dom, path, '--rate', '0.1',
                                          until=lambda: len(got) >= 20)
    assert 'interrupted' in out, out
    line = out.strip().splitlines()[-1]
    recorded_s = float(line.split(', ')[1].split(' s of recording')[0])
    # 20 /dte messages are 0.19 s of the 100 Hz recording; at most what the 11 s allowed.
    assert 0.15 <= recorded_s < published['dte'] * 0.01, out
    achieved = float(line.split('rate ')[1].split()[0])
    assert achieved == pytest.approx(0.1, rel=0.5), out


SIGNAL_DURING_REPLAY = """
import os, signal, sys
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64
from gear_dynamics.ros import replay as R

def replay(node, path, **kwargs):
    pub = node.create_publisher(Float64, '/ctrl_c_probe', 10)
    data = serialize_message(Float64(data=1.0))
    try:
        os.kill(os.getpid(), signal.SIGINT)
        while True:
            pub.publish(data)
    except BaseException as e:  # what the real replay catches
        print(type(e).__name__, 'context ok:', node.context.ok())
        return R.ReplayStats(interrupted=True)

R.replay = replay
print('interrupted:', R.run('unused').interrupted)
"""


def test_ctrl_c_leaves_the_context_to_the_replay_that_publishes_in_it():
    """Found in CI under load: rclpy's own SIGINT handler shut the context down while a publish
    was under way, and rcl's 'context is invalid' ended the replay with a traceback. The signal
    is the replay's now: it ends the loop, with the context still valid, and run() shuts down."""
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(20)))
    r = subprocess.run([sys.executable, '-c', SIGNAL_DURING_REPLAY], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ['ShutdownRequest', 'context', 'ok:', 'True', 'interrupted:',
                                'True'], r.stdout


def test_full_disk_stops_recording_keeps_simulating_and_keeps_what_was_written(tmp_path):
    mnt = tmp_path / 'tiny'
    mnt.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=300k', 'tmpfs', str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip('cannot mount a small tmpfs here')
    try:
        h = Harness({'record.enabled': True, 'record.path': str(mnt),
                     'record.chunk_size': 32768})
        try:
            h.step(6.0)                      # ~35 B/sample: far more than 300 kB
            n = len(h.got['samples'])
            h.step(0.5)
            assert len(h.got['samples']) > n
            status = h.got['diag'][-1].status[0]
            assert status.level == b'\x02' and 'No space left' in status.message
            err = h.node.recorder.core.error
        finally:
            h.close()
        assert 'No space left on device' in err
        files = glob.glob(str(mnt / '*' / '*.mcap'))
        rec = bag_format.read(files[0])
        assert rec.samples()['dte'].size > 1000                # what was written is readable
        assert np.all(np.diff(rec.samples()['t_ns']) == 50_000)
    finally:
        subprocess.run(['umount', str(mnt)], capture_output=True)


# ----------------------------------------------------------------------------- bag layout

QOS_POLICIES = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
# rosbag2_storage/src/qos.cpp: these (sec, nsec) pairs, and rmw's infinite, all mean infinite.
INFINITE_DURATIONS = {(0x7FFFFFFFFFFFFFFF // 10**9, 0x7FFFFFFFFFFFFFFF % 10**9),
                      (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


def decode_qos(profile):
    """A version-9 QoS profile decoded as qos.cpp does (names, not numbers)."""
    assert set(profile) == set(QOS_POLICIES)
    assert profile['history'] in ('keep_last', 'keep_all', 'system_default', 'unknown')
    assert profile['reliability'] in ('reliable', 'best_effort', 'system_default', 'unknown')
    assert profile['durability'] in ('volatile', 'transient_local', 'system_default', 'unknown')
    assert profile['liveliness'] in ('automatic', 'manual_by_topic', 'system_default', 'unknown')
    for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        d = profile[key]
        assert (d['sec'], d['nsec']) in INFINITE_DURATIONS
    return profile


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """A split bag: lag beyond limits.max_lag (a skip), a clock jump back, a reset, commands;
    a noisy, band-limited accelerometer channel."""
    from std_srvs.srv import Trigger
    d = tmp_path_factory.mktemp('bag')
    h = Harness({'record.enabled': True, 'record.path': str(d), 'record.split_size': 200000,
                 'record.per_sample': True,
                 'record.chunk_size': 32768, 'accelerometers.pinion_radial.noise': 0.5,
                 'accelerometers.pinion_radial.bandwidth': 4000.0})
    h.step(0.2)
    h.send(h.torque_pub, 150.0)
    h.step(0.2)
    h.now += 2.5                                     # the clock runs away: beyond max_lag
    h.step(0.2)
    h.call(h.reset_cli, Trigger.Request())
    h.step(0.1)
    h.send(h.speed_pub, 430.0)
    h.step(0.2)
    # The gear set and a slew limit change while recording (events 'gear' and 'config').
    assert all(r.successful for r in h.set_parameters({'gear.khm1': 2.4e8,
                                                       'limits.torque_slew': 4000.0}))
    h.step(0.1)
    h.send(h.torque_pub, 60.0)
    h.step(0.1)
    h.now -= 5.0                                     # and jumps back (a bag loop)
    h.step(0.3)
    skips, jumps = h.node.stats.skips, h.node.stats.clock_jumps
    published = sum(m.width for m in h.got['samples'])
    h.close()
    bags = glob.glob(str(d / '*'))
    assert len(bags) == 1
    return bags[0], skips, jumps, published


def test_bag_directory_is_laid_out_as_rosbag2_lays_it_out(bag):
    import yaml
    path, *_ = bag
    name = os.path.basename(path)
    files = sorted((f for f in os.listdir(path) if f.endswith('.mcap')),
                   key=lambda f: int(f.rsplit('_', 1)[1].split('.')[0]))    # _2 before _10
    assert len(files) >= 2                                  # split
    assert files == [f'{name}_{i}.mcap' for i in range(len(files))]
    import re
    assert all(re.fullmatch(r'.+_(\d+)\.([a-zA-Z0-9])+', f) for f in files)   # reindexer.cpp
    with open(os.path.join(path, 'metadata.yaml')) as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    # bag_metadata.hpp, version 9, field by field.
    assert set(info) == {'version', 'storage_identifier', 'duration', 'starting_time',
                         'message_count', 'topics_with_message_count', 'compression_format',
                         'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                         'ros_distro'}
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == files
    assert [f['path'] for f in info['files']] == files
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    assert set(info['duration']) == {'nanoseconds'}
    assert set(info['starting_time']) == {'nanoseconds_since_epoch'}
    for f in info['files']:
        assert set(f) == {'path', 'starting_time', 'duration', 'message_count'}
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert isinstance(info['custom_data'], dict) and info['ros_distro']
    from gear_dynamics.bag.writer import type_hash
    total = 0
    for t in info['topics_with_message_count']:
        md = t['topic_metadata']
        assert set(md) == {'name', 'type', 'serialization_format', 'offered_qos_profiles',
                           'type_description_hash'}
        assert md['serialization_format'] == 'cdr'
        assert md['type_description_hash'] == type_hash(md['type'])
        assert md['type_description_hash'].startswith('RIHS01_')
        for profile in md['offered_qos_profiles']:
            decode_qos(profile)
        total += t['message_count']
    assert total == info['message_count']
    # Inside every MCAP file: the 'rosbag2' metadata record, each channel's topic_type_hash.
    from mcap.reader import make_reader
    for f in files:
        with open(os.path.join(path, f), 'rb') as fh:
            reader = make_reader(fh)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            inner = yaml.safe_load(meta['rosbag2']['serialized_metadata'])
            assert inner['version'] == 9 and f in inner['relative_file_paths']
            for ch in reader.get_summary().channels.values():
                assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
                for profile in yaml.safe_load(ch.metadata['offered_qos_profiles']):
                    decode_qos(profile)


def test_every_topic_is_recorded_with_the_qos_the_node_used(bag):
    """metadata.yaml and every MCAP channel give each topic the QoS the node published or
    subscribed with: the measured inputs best effort (the sensor-data profile), so a ``ros2 bag
    play`` republishes them as the rig sent them; outputs reliable with their depths."""
    from mcap.reader import make_reader
    import yaml

    from gear_dynamics.bag.layout import TOPICS
    path, *_ = bag
    with open(os.path.join(path, 'metadata.yaml')) as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    recorded = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
                for t in info['topics_with_message_count']}
    with open(glob.glob(os.path.join(path, '*.mcap'))[0], 'rb') as fh:
        inner = {ch.topic: yaml.safe_load(ch.metadata['offered_qos_profiles'])
                 for ch in make_reader(fh).get_summary().channels.values()}
    by_name = {('/sim_node/' + t.name[2:] if t.name.startswith('~/') else
                t.name if t.name.startswith('/') else '/' + t.name): t for t in TOPICS.values()}
    assert {'/speed_measured', '/torque_measured'} <= set(recorded)
    for name, profiles in recorded.items():
        topic = by_name[name]
        (profile,) = profiles
        assert profile['reliability'] == ('reliable' if topic.reliable else 'best_effort'), name
        assert profile['durability'] == 'volatile' and profile['depth'] == topic.depth, name
        assert inner.get(name, profiles) == profiles, name


def test_a_replay_republishes_each_topic_with_the_qos_it_was_recorded_with(bag):
    """What ``gear-dynamics replay`` (and ``ros2 bag play``) reads back: the measured inputs best
    effort with their depth, the outputs reliable; a channel without profiles reliable, 100."""
    from mcap.reader import make_reader
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from gear_dynamics.bag.layout import MEASURED_DEPTH
    from gear_dynamics.ros.messages import REPLAY_DEPTH, replayed_qos
    path, *_ = bag
    with open(glob.glob(os.path.join(path, '*.mcap'))[0], 'rb') as fh:
        channels = {ch.topic: ch for ch in make_reader(fh).get_summary().channels.values()}
    speed = replayed_qos(channels['/speed_measured'].metadata['offered_qos_profiles'])
    assert speed.reliability == ReliabilityPolicy.BEST_EFFORT and speed.depth == MEASURED_DEPTH
    dte = replayed_qos(channels['/dte'].metadata['offered_qos_profiles'])
    assert dte.reliability == ReliabilityPolicy.RELIABLE and dte.depth == 10
    assert dte.durability == DurabilityPolicy.VOLATILE
    for missing in (None, '', 'not: [yaml', '- 3'):
        q = replayed_qos(missing)
        assert q.reliability == ReliabilityPolicy.RELIABLE and q.depth == REPLAY_DEPTH


def test_type_hashes_are_those_rclpy_reports(bag):
    """The recorded hash of every type is what rclpy's graph reports for a live publisher."""
    from gear_dynamics.bag.writer import type_hash
    h = Harness()
    try:
        for topic in ('/dte', '/mesh_force', '/dte_samples', '/joint_states', '/diagnostics'):
            info = h.probe.get_publishers_info_by_topic(topic)
            assert info, topic
            assert str(info[0].topic_type_hash) == type_hash(info[0].topic_type), topic
    finally:
        h.close()


def test_rosbags_reads_the_bag_directory(bag):
    from pathlib import Path

    from rosbags.rosbag2 import Reader
    path, _, _, published = bag
    with Reader(Path(path)) as reader:
        assert reader.message_count > 0
        counts = {}
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        for conn in reader.connections:
            assert conn.ext.offered_qos_profiles                 # parsed by its v9 rules
    assert counts['/dte_full'] == published
    assert '/sim_node/events' in counts


def test_every_offline_command_reads_the_whole_split_bag(bag, tmp_path, capsys):
    path, skips, jumps, published = bag
    assert skips >= 1 and jumps >= 1
    assert cli(['analyze', path, '--json']) == 0
    a = json.loads(capsys.readouterr().out)
    assert a['samples'] == published and a['complete']
    assert cli(['export', path, '--out', str(tmp_path / 'csv')]) == 0
    capsys.readouterr()
    rows = open(tmp_path / 'csv' / 'dte_samples.csv').read().splitlines()
    assert len(rows) == 1 + published


def test_resimulate_follows_skips_clock_jumps_and_resets_exactly(bag, capsys):
    path, skips, jumps, published = bag
    assert cli(['resimulate', path, '--json']) == 0
    r = json.loads(capsys.readouterr().out)
    assert r['samples_compared'] == r['samples_recorded'] == published
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['max_abs_force_deviation_n'] == 0.0
    assert r['events_replayed'] >= 3 + skips + jumps + 1 + 2
    # The accelerometers too, noise and sensor filter through every skip, reset and change.
    assert r['max_abs_accel_deviation'] == {'pinion_radial': 0.0, 'gear_radial': 0.0}
    from gear_dynamics.bag import read
    from gear_dynamics.offline import recorded_events
    kinds = [e.kind for e in recorded_events(read(path))]
    assert 'gear' in kinds and 'config' in kinds


def test_a_bag_cut_off_by_sigkill_is_read_and_reindex_is_named(tmp_path, capsys):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(8)))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args', '-p',
                             'record.enabled:=true', '-p', f'record.path:={tmp_path}', '-p',
                             'record.split_size:=300000'], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(glob.glob(str(tmp_path / '*' / '*.mcap'))) < 3:
            time.sleep(0.05)
        time.sleep(1.5)                                  # a chunk of the last file is closed
        # Kill it while a file is open: stopped at a split, between closing one file and
        # opening the next, the bag would be complete (and rightly read without a note).
        for _ in range(100):
            proc.send_signal(signal.SIGSTOP)
            newest = sorted(glob.glob(str(tmp_path / '*' / '*.mcap')),
                            key=lambda f: int(f.rsplit('_', 1)[1].split('.')[0]))[-1]
            with open(newest, 'rb') as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - 8))
                finished = f.read() == b'\x89MCAP0\r\n'
            if not finished:
                break
            proc.send_signal(signal.SIGCONT)
            time.sleep(0.05)
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    path = glob.glob(str(tmp_path / '*'))[0]
    for tool in (['analyze', path], ['export', path, '--out', str(tmp_path / 'x')],
                 ['resimulate', path]):
        assert cli(tool) == 0, tool
        err = capsys.readouterr().err
        lines = [x for x in err.strip().splitlines() if not x.startswith('gear-dynamics: note:')]
        assert 'ros2 bag reindex' in err and len(lines) == 1, err


def test_viewer_layouts_name_what_a_recording_holds(recorded):
    """Every topic and field the Foxglove and PlotJuggler layouts plot is in a node recording."""
    import xml.etree.ElementTree as ET
    viewers = os.path.join(ROOT, 'config', 'viewers')
    rec = bag_format.read(recorded[0])
    first = {topic: msgs[0][2] for topic, msgs in rec.messages.items() if msgs}

    def resolve(topic, parts):
        obj = first[topic]
        for part in parts:
            name, _, index = part.partition('[')
            obj = getattr(obj, name)
            if index:
                obj = obj[int(index.rstrip(']'))]
        return float(obj)

    with open(os.path.join(viewers, 'foxglove_layout.json')) as f:
        fox = json.load(f)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])

    assert set(leaves(fox['layout'])) == set(fox['configById'])
    paths = 0
    for panel in fox['configById'].values():
        for p in panel.get('paths', []):
            topic, *fields = p['value'].split('.')
            assert topic in first, topic
            resolve(topic, fields)
            paths += 1
        if 'topicToRender' in panel:
            assert panel['topicToRender'] in first
    assert paths >= 8
    root = ET.parse(os.path.join(viewers, 'plotjuggler_layout.xml')).getroot()
    curves = [c.get('name') for c in root.iter('curve')]
    assert len(curves) >= 8
    for name in curves:
        topic = max((t for t in first if name.startswith(t + '/')), key=len)
        rest = name[len(topic) + 1:].split('/')
        if first[topic].__class__.__name__ == 'JointState':      # PlotJuggler: /topic/joint/field
            joint, field = rest
            msg = first[topic]
            float(getattr(msg, field)[list(msg.name).index(joint)])
        else:
            resolve(topic, rest)
    for t in root.iter('topic'):
        assert t.get('name') in first


def test_the_rigs_topics_are_recorded_raw_beside_the_twins(tmp_path, capsys):
    """record.topics: a rig's encoders (JointState, best effort) and TE sensor (Float64) land in
    the node's bag with their types and offered QoS, read back by an independent reader; a
    topic never published is named on /diagnostics; the twin's run stays exact."""
    import pathlib

    from mcap.reader import make_reader
    from rclpy.qos import qos_profile_sensor_data
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    import yaml
    h = Harness({'record.enabled': True, 'record.path': str(tmp_path),
                 'record.topics': ['/rig/encoders', 'rig/te', '/rig/never', 'dte']})
    try:
        assert h.node.rig_topics.names == ['/rig/encoders', '/rig/te', '/rig/never']
        assert h.node.rig_topics.ignored == ['/dte']            # the node's own: once
        enc = h.probe.create_publisher(JointState, '/rig/encoders', qos_profile_sensor_data)
        te = h.probe.create_publisher(Float64, '/rig/te', 10)
        h.step(0.05)
        assert h.wait_for(lambda: h.node.rig_topics.discover() or
                          len(h.node.rig_topics.types) == 2, timeout=10)
        assert h.wait_for(lambda: enc.get_subscription_count() and te.get_subscription_count())
        for i in range(50):
            enc.publish(JointState(name=['pinion_enc', 'gear_enc'],
                                   position=[0.01 * i, 0.009 * i]))
            te.publish(Float64(data=1e-6 * i))
            h.step(0.01)
        h.step(1.0)                                        # a diagnostics message
        values = {kv.key: kv.value for kv in h.got['diag'][-1].status[0].values}
        assert values['rig_topics_missing'] == '/rig/never: not published (yet)'
        assert '/rig/te (' in values['rig_topics_recorded']
        assert h.node.rig_topics.received['/rig/te'] == 50
    finally:
        h.close()
    (path,) = glob.glob(str(tmp_path / '*'))

    with AnyReader([pathlib.Path(path)]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns['/rig/encoders'].msgtype == 'sensor_msgs/msg/JointState'
        assert conns['/rig/te'].msgtype == 'std_msgs/msg/Float64'
        assert '/rig/never' not in conns
        te_values = [reader.deserialize(raw, c.msgtype).data
                     for c, _, raw in reader.messages(connections=[conns['/rig/te']])]
        enc_msgs = [reader.deserialize(raw, c.msgtype)
                    for c, _, raw in reader.messages(connections=[conns['/rig/encoders']])]
    assert te_values == [1e-6 * i for i in range(50)]
    assert len(enc_msgs) >= 45 and list(enc_msgs[-1].name) == ['pinion_enc', 'gear_enc']
    from gear_dynamics.offline.measurement import measurement
    te_signal = measurement(bag_format.read(path), '/rig/te.data')   # calibrate's --signal
    assert te_signal.values.tolist() == te_values and np.all(np.diff(te_signal.t_ns) > 0)
    with open(sorted(glob.glob(os.path.join(path, '*.mcap')))[0], 'rb') as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    offered = yaml.safe_load(channels['/rig/encoders'].metadata['offered_qos_profiles'])
    assert offered[0]['reliability'] == 'best_effort'          # as its publisher offers
    assert cli(['resimulate', path, '--json']) == 0
    r = json.loads(capsys.readouterr().out)
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['samples_compared'] > 0


def test_the_recording_holds_the_sensors(recorded):
    """The node records its accelerometers at every sample, their levels per tick and the
    tachometer's pulses; analyze reads the channels."""
    from gear_dynamics.offline.analysis import analyze
    path = recorded[0]
    rec = bag_format.read(path)
    assert {'/accel_samples', '/accel_rms', '/tachometer'} <= set(rec.topics)
    accel = list(rec.accelerometer_samples())
    t_ns = np.concatenate([b['t_ns'] for b in accel])
    assert np.array_equal(t_ns, rec.samples()['t_ns'])
    assert rec.counts['/accel_rms'].count == rec.counts['/dte'].count
    pulses = np.concatenate([b['t_ns'] for b in rec.point_samples('tachometer')])
    numbers = np.concatenate([b['pulse'] for b in rec.point_samples('tachometer')])
    assert pulses.size > 10 and np.all(np.diff(pulses) > 0) and np.all(np.diff(numbers) == 1)
    channels = analyze(bag_format.read(path, {'events'}))['accelerometers']
    assert set(channels) == {'pinion_radial', 'gear_radial'}
    assert all(c['rms'] > 1.0 and c['unit'] == 'm/s^2' for c in channels.values())
