"""The offline tools read a recording a block at a time: the same results as all at once.

analyze and export stream the full-rate samples and every other topic from the files (an hour
in bounded memory, ``bench/bench_analyze.py`` measures it); here: the order tracker fed in any
blocks equals the whole-signal order cuts, the streaming spectrum equals the one-shot spectrum
or (beyond one segment) keeps a sinusoid's amplitude, the streamed samples equal the decoded
ones in every storage, the lean analysis equals the fully decoded one, and export's CSV and
Parquet hold the same values with or without pyarrow.
"""

import csv
import importlib
import os

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gear_dynamics import bag, offline
from gear_dynamics.dsp.orders import order_cuts, OrderTracker
from gear_dynamics.dsp.spectrum import spectrum, StreamingSpectrum
from gear_dynamics.offline.analysis import ANALYZED_TOPICS

# The module (the package's ``export`` name is the function).
export_module = importlib.import_module('gear_dynamics.offline.export')
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODE_RECORDING = os.path.join(ROOT, 'test', 'data', 'node_recording.mcap')
Z1 = 19


def _run_up(n: int = 40_000, fs: float = 20_000.0):
    """A run-up's DTE with orders 1 and 2 and its mesh phase (t in s)."""
    t = np.arange(n) / fs
    omega = 300.0 + 40.0 * t                  # rad/s
    phi = Z1 * (300.0 * t + 20.0 * t * t)
    x = 1e-6 * np.cos(phi) + 3e-7 * np.sin(2 * phi + 0.3)
    x_rate = Z1 * omega * (-1e-6 * np.sin(phi) + 6e-7 * np.cos(2 * phi + 0.3))
    return t, x, x_rate, phi


def _same(a, b):
    for key in ('t_s', 'speed_rad_s', 'mesh_hz', 'A'):
        assert np.array_equal(a[key], b[key], equal_nan=True), key
    for k in a['orders']:
        assert np.array_equal(a['orders'][k], b['orders'][k], equal_nan=True), k
        assert np.array_equal(a['phases'][k], b['phases'][k], equal_nan=True), k


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(1, 39_999), max_size=12),
       damaged=st.lists(st.integers(0, 39_999), max_size=3))
@example(cuts=[], damaged=[])
@example(cuts=[1, 2, 3, 20_000], damaged=[])
@example(cuts=[17_000], damaged=[16_999, 17_000])              # damage at a block's edge
@example(cuts=[2], damaged=[0])        # a first block of one bad and one good sample (a CI run)
def test_the_order_tracker_fed_in_blocks_equals_the_whole_signal(cuts, damaged):
    t, x, x_rate, phi = _run_up()
    x = x.copy()
    x[damaged] = np.nan
    whole = order_cuts(t, x, x_rate, phi, Z1)
    tracker = OrderTracker(Z1)
    edges = [0, *sorted(set(cuts)), t.size]
    for a, b in zip(edges[:-1], edges[1:]):
        tracker.feed(t[a:b], x[a:b], x_rate[a:b], phi[a:b])
    _same(tracker.result, whole)
    assert len(whole['t_s']) >= 40 - 4 * len(set(damaged))     # every run is windowed
    ok = np.isfinite(whole['orders'][1])
    assert np.allclose(np.array(whole['orders'][1])[ok], 1e-6, rtol=1e-3)
    assert np.allclose(np.array(whole['orders'][2])[ok], 3e-7, rtol=1e-2)


def test_damage_splits_the_signal_into_runs_each_windowed():
    """A NaN in the middle: the windows on both sides are there, none spans it."""
    t, x, x_rate, phi = _run_up()
    x = x.copy()
    x[20_000] = np.nan
    cuts = order_cuts(t, x, x_rate, phi, Z1)
    centres = np.array(cuts['t_s'])
    assert (centres < t[20_000]).sum() >= 15 and (centres > t[20_000]).sum() >= 15
    half = 0.5 * 16 / np.array(cuts['mesh_hz'])                # half a window, s
    assert np.all(np.abs(centres - t[20_000]) > half)


def test_the_streaming_spectrum_is_the_spectrum_up_to_a_segment_and_welch_beyond():
    fs, n = 20_000.0, 50_000
    t_ns = np.arange(n, dtype=np.int64) * 50_000
    x = 2e-6 * np.sin(2 * np.pi * 1_250.0 * t_ns * 1e-9) + 1e-7
    short = StreamingSpectrum(segment=1 << 16)
    for i in range(0, n, 7_777):
        short.feed(t_ns[i:i + 7_777], x[i:i + 7_777])
    f, amp = short.result()
    f0, amp0 = spectrum(t_ns, x)
    assert np.array_equal(f, f0) and np.array_equal(amp, amp0)
    long = StreamingSpectrum(segment=1 << 13)            # 8192 samples: Welch over ~11
    for i in range(0, n, 7_777):
        long.feed(t_ns[i:i + 7_777], x[i:i + 7_777])
    f, amp = long.result()
    assert f.size == (1 << 12) + 1 and np.isclose(f[1] - f[0], fs / (1 << 13))
    peak = int(np.argmax(amp))
    assert abs(f[peak] - 1_250.0) <= fs / (1 << 13)
    assert amp[peak] == pytest.approx(2e-6, rel=0.2)     # Hann scalloping between bins: < 16 %


@pytest.fixture(scope='module')
def storages(tmp_path_factory):
    """The node recording as it is (MCAP, indexed), unfinished (no summary) and as sqlite3."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    d = tmp_path_factory.mktemp('storages')
    with open(NODE_RECORDING, 'rb') as f:
        data = f.read()
    cut = d / 'unfinished.mcap'
    cut.write_bytes(data[:int(len(data) * 0.8)])
    rec = bag.read(NODE_RECORDING)
    store = get_typestore(Stores.ROS2_JAZZY)
    out = d / 'db3'
    with Writer(out, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        channel = w.add_connection('/dte_samples', 'sensor_msgs/msg/PointCloud2',
                                   typestore=store)
        for log, _, raw in _raw(NODE_RECORDING, '/dte_samples'):
            w.write(channel, log, raw)
        joints = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=store)
        for log, _, raw in _raw(NODE_RECORDING, '/joint_states'):
            w.write(joints, log, raw)
    return {'mcap': NODE_RECORDING, 'unfinished': str(cut), 'db3': str(out), 'rec': rec}


def _raw(path, topic):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        for _, _, message in make_reader(f).iter_messages(topics=[topic]):
            yield message.log_time, message.publish_time, message.data


@pytest.mark.parametrize('storage', ['mcap', 'unfinished', 'db3'])
def test_streamed_samples_equal_the_decoded_ones_in_every_storage(storages, storage):
    path = storages[storage]
    whole = bag.read(path)
    lean = bag.read(path, topics=set())
    assert not lean.messages.get(lean.topic_of('dte_samples'))      # nothing decoded
    blocks = list(lean.iter_samples(block=1000))
    assert len(blocks) > 3 and all(b['t_ns'].size >= 1000 for b in blocks[:-1])
    streamed = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    decoded = whole.samples()
    assert decoded['dte'].size > 1000
    assert all(np.array_equal(streamed[k], decoded[k]) for k in decoded)
    js = [(log, m.position, m.velocity) for log, _, m in lean.stream('joint_states')]
    assert js == [(log, list(m.position), list(m.velocity))
                  for log, _, m in whole.messages[whole.topic_of('joint_states')]]


def test_the_lean_analysis_equals_the_fully_decoded_one(storages):
    full = offline.analyze(storages['rec'])
    lean_rec = bag.read(NODE_RECORDING, ANALYZED_TOPICS)
    assert not lean_rec.messages.get('/dte_samples') and not lean_rec.messages.get(
        '/joint_states')
    lean = offline.analyze(lean_rec)
    assert lean == full
    assert full['orders']['speed_rad_s'] and full['windows']


def _csv_columns(path):
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_export_writes_the_same_values_to_csv_and_parquet_with_or_without_pyarrow(
        tmp_path, monkeypatch):
    pq = pytest.importorskip('pyarrow.parquet')
    rec = bag.read(NODE_RECORDING, topics=set())
    monkeypatch.setattr(export_module, 'ROWS_PER_WRITE', 500)     # several writes per topic
    monkeypatch.setattr(export_module, 'SAMPLES_PER_WRITE', 3000)
    fast = offline.export(rec, str(tmp_path / 'arrow'))
    monkeypatch.setattr(export_module, '_arrow', lambda: None)
    notes = []
    plain = offline.export(bag.read(NODE_RECORDING, topics=set()), str(tmp_path / 'plain'),
                           note=notes.append)
    assert any('pyarrow is not installed' in n for n in notes)
    assert [p for p in fast if p.endswith('.csv')] == [
        p.replace(os.sep + 'plain' + os.sep, os.sep + 'arrow' + os.sep) for p in plain]
    samples = bag.read(NODE_RECORDING).samples()
    for path in plain:
        twin = path.replace(os.sep + 'plain' + os.sep, os.sep + 'arrow' + os.sep)
        h1, r1 = _csv_columns(path)
        h2, r2 = _csv_columns(twin)
        assert h1 == h2 and len(r1) == len(r2) > 0, path
        if path.endswith('dte_samples.csv'):
            a, b = np.array(r1, float), np.array(r2, float)
            assert np.array_equal(a, b)                  # full precision either way
            assert np.array_equal(a[:, 1], samples['dte'])
            assert np.array_equal(np.array(r1)[:, 0].astype(np.int64), samples['t_ns'])
        else:
            assert r1 == r2, path
        table = pq.read_table(twin[:-4] + '.parquet')
        assert table.column_names == h1 and table.num_rows == len(r1)
        if path.endswith('dte_samples.csv'):
            assert np.array_equal(table.column('dte_m').to_numpy(), samples['dte'])


def test_a_write_that_fails_in_the_writer_thread_ends_the_export_with_its_error(
        tmp_path, monkeypatch):
    """pyarrow's writes of the full-rate tables run in a thread beside the reading: a write
    that fails there (a full disk) is raised by export, its files closed, no thread left."""
    import threading
    pytest.importorskip('pyarrow.parquet')
    monkeypatch.setattr(export_module, 'SAMPLES_PER_WRITE', 3000)     # several writes
    calls = []
    real = export_module._SampleTable._put

    def failing(self, table):
        calls.append(threading.current_thread().name)
        if len(calls) == 2:
            raise OSError(28, 'No space left on device')
        real(self, table)
    monkeypatch.setattr(export_module._SampleTable, '_put', failing)
    with pytest.raises(OSError, match='No space left'):
        offline.export(bag.read(NODE_RECORDING, topics=set()), str(tmp_path))
    assert len(calls) >= 2 and all(name.startswith('export') for name in calls)
    assert not [t for t in threading.enumerate() if t.name.startswith('export')]


def test_a_field_that_appears_later_gets_its_column_in_both_tables(tmp_path, monkeypatch):
    """A JointState that gains a joint after the first writes: its columns are added, the
    earlier rows left empty (CSV) or null (Parquet)."""
    from gear_dynamics.bag.cdr import decode_joint_state, joint_state
    monkeypatch.setattr(export_module, 'ROWS_PER_WRITE', 2)
    rec = bag.Recording('memory')
    rec.topics['/rig/encoders'] = 'sensor_msgs/msg/JointState'
    names = [['a']] * 3 + [['a', 'b']] * 3
    rec.messages['/rig/encoders'] = [
        (i, i, decode_joint_state(joint_state(i, n, [float(i)] * len(n), [], [])))
        for i, n in enumerate(names)]
    files = offline.export(rec, str(tmp_path))
    header, rows = _csv_columns(tmp_path / 'rig__encoders.csv')
    assert header.index('b.position') > header.index('a.position') and len(rows) == 6
    assert [r[header.index('b.position')] if len(r) > header.index('b.position') else ''
            for r in rows] == ['', '', '', '3.0', '4.0', '5.0']
    pq = pytest.importorskip('pyarrow.parquet')
    assert str(tmp_path / 'rig__encoders.parquet') in files
    table = pq.read_table(tmp_path / 'rig__encoders.parquet')
    assert table.column('b.position').to_pylist() == [None, None, None, 3.0, 4.0, 5.0]


@pytest.fixture(scope='module')
def steady_run(tmp_path_factory):
    """A steady run with the default accelerometers and tachometer (what the node records)."""
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.offline.runup import run_up, RunupProfile
    return run_up(PhysicalParams(), RunupProfile(392.7, 392.7, 1.0, dwell=0.6),
                  str(tmp_path_factory.mktemp('steady')))


def chunk_reads(monkeypatch):
    """Chunk offset -> how often it is decompressed from now on (the reader's one place)."""
    from gear_dynamics.bag import indexed
    reads: dict = {}
    real = indexed._chunk_records

    def counted(f, offset, length):
        reads[offset] = reads.get(offset, 0) + 1
        return real(f, offset, length)
    monkeypatch.setattr(indexed, '_chunk_records', counted)
    return reads


def test_one_pass_gives_every_topic_the_blocks_it_gives_alone(steady_run):
    rec = bag.read(steady_run, topics=set())
    batches = {'dte_samples': 3000, 'accel_samples': 1700, 'tachometer': 1 << 62}
    got: dict = {}
    order = []
    for suffix, log, item in rec.stream_blocks(batches, ['joint_states']):
        got.setdefault(suffix, []).append(item if suffix != 'joint_states' else (log, item))
        order.append(suffix)
    assert set(got) == {*batches, 'joint_states'}
    # Interleaved in file order, not topic after topic.
    assert order.index('joint_states') < order.index('dte_samples') < len(order) - 3
    alone = {'dte_samples': list(rec.iter_samples(3000)),
             'accel_samples': list(rec.accelerometer_samples(1700)),
             'tachometer': list(rec.point_samples('tachometer'))}
    for suffix, blocks in alone.items():
        assert len(blocks) == len(got[suffix]) and len(blocks) > (suffix != 'tachometer')
        for a, b in zip(blocks, got[suffix]):
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    joints = [(log, list(m.position)) for log, _, m in rec.stream('joint_states')]
    assert [(log, list(m.position)) for log, m in got['joint_states']] == joints
    assert not list(rec.stream_blocks({'no_such_topic': 10}, ['nor_this']))


def test_analyze_reads_each_chunk_once_past_its_block_budget_too(steady_run, monkeypatch):
    """The samples, joint states, accelerometers and tachometer in one pass over the files,
    the condition's steady stretch built in it (SteadyCondition), whatever KEPT_BLOCK_BYTES
    holds; only where that stretch cannot be built in the pass (the joint states behind the
    samples beyond PENDING_BYTES) and the blocks passed their budget, a second pass: the same
    result each way. (Five passes, one per topic and stage, cost 30 % more on a node
    recording, README; the second pass of the condition cost another 25 % past two minutes.)"""
    from gear_dynamics.offline import analysis, condition
    rec = bag.read(steady_run, ANALYZED_TOPICS)       # the events, decoded in the reading
    reads = chunk_reads(monkeypatch)
    result = offline.analyze(rec)
    assert result['condition'] and result['accelerometers'] and result['tachometer']['pulses']
    assert result['orders']['speed_rad_s']
    assert reads and max(reads.values()) == 1
    # A budget the blocks pass half-way: they are let go, the condition was built anyway.
    half = sum(b['t_ns'].size for b in rec.iter_samples()) * 8 * 4 // 2
    monkeypatch.setattr(analysis, 'KEPT_BLOCK_BYTES', half)
    reads.clear()
    assert offline.analyze(rec) == result
    assert max(reads.values()) == 1
    # Nothing may wait for its windows: the stretch is read again from the files.
    monkeypatch.setattr(condition, 'PENDING_BYTES', 0)
    reads.clear()
    assert offline.analyze(rec) == result
    assert max(reads.values()) == 2


@pytest.mark.parametrize('cuts_s', [(0.35, 0.95), (0.45, 0.95), (0.25, 0.5, 0.85, 1.05)])
def test_the_condition_built_in_the_pass_is_the_longest_stretch_read_afterwards(
        steady_run, monkeypatch, cuts_s):
    """Events that break the steady run into stretches (the longest in the middle, two of
    equal length, several): the section built while reading (only the longest so far and the
    growing stretch fed, blocks of 2 500 samples waiting for their windows) equals the one read
    afterwards from the kept blocks, bit for bit, and is the longest stretch's (the first of
    equal ones)."""
    from gear_dynamics.offline import analysis, condition, steadiness
    monkeypatch.setattr(analysis, 'BLOCK', 2500)
    rec = bag.read(steady_run, ANALYZED_TOPICS)
    first = next(rec.iter_samples())['t_ns'][0]
    monkeypatch.setattr(steadiness, 'breaks', lambda rec: first + (
        np.array(cuts_s) * 1e9).astype(np.int64))
    built = offline.analyze(rec, tsa=True)
    monkeypatch.setattr(condition, 'PENDING_BYTES', 0)
    read = offline.analyze(rec, tsa=True)
    a, b = built.pop('condition'), read.pop('condition')
    assert built == read
    assert a is not None and without_tsa_equal(a, b)
    runs: list[tuple[float, float]] = []      # each run of steady windows: (start, end), s
    steady_before = False
    for w in built['windows']:
        end = w['t_s'] + w['window_s']
        if w['steady']:
            runs[-1:] = [(runs[-1][0], end)] if steady_before else [*runs[-1:], (w['t_s'], end)]
        steady_before = w['steady']
    assert len(runs) == len(cuts_s) + 1
    longest = max(r[1] - r[0] for r in runs)
    assert a['t_s'] == list(next(r for r in runs if r[1] - r[0] == longest))


def without_tsa_equal(a, b) -> bool:
    """Two condition sections the same, their TSA arrays bit for bit."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(without_tsa_equal(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_per_sample_messages_in_chunks_of_their_own_are_never_read_by_analyze(
        steady_run, tmp_path, monkeypatch):
    """The same run recorded with every sample also as dte_full: those messages fill chunks
    that hold nothing else, analyze decompresses none of them and gives what it gives for the
    run without them."""
    from mcap.reader import make_reader

    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.offline.runup import run_up, RunupProfile
    path = run_up(PhysicalParams(), RunupProfile(392.7, 392.7, 1.0, dwell=0.6), str(tmp_path),
                  per_sample=True)
    (file,) = [os.path.join(path, f) for f in os.listdir(path) if f.endswith('.mcap')]
    with open(file, 'rb') as f:
        summary = make_reader(f).get_summary()
    topics = {c.id: c.topic for c in summary.channels.values()}
    per_sample = {ci.chunk_start_offset for ci in summary.chunk_indexes
                  if any(topics[c].endswith('/dte_full') for c in ci.message_index_offsets)}
    assert len(per_sample) >= 2
    assert all({topics[c] for c in ci.message_index_offsets} == {'/dte_full'}
               for ci in summary.chunk_indexes if ci.chunk_start_offset in per_sample)
    reads = chunk_reads(monkeypatch)
    with_them = offline.analyze(bag.read(path, ANALYZED_TOPICS))
    assert reads and not per_sample & set(reads)
    without = offline.analyze(bag.read(steady_run, ANALYZED_TOPICS))
    assert with_them['topics'].pop('/dte_full')['count'] == with_them['samples']
    for result in (with_them, without):
        result.pop('file')
    assert with_them == without


def test_spectra_dropped_at_a_speed_change_are_read_again_in_one_pass(steady_run, monkeypatch):
    """Where the speed seemed to change while streaming but is steady over the whole run, the
    DTE's and the channels' spectra come from a second reading (of the kept blocks, or past
    their budget one pass over the files for both): the same result as when they were never
    dropped."""
    from gear_dynamics.offline import analysis
    rec = bag.read(steady_run, ANALYZED_TOPICS)
    want = offline.analyze(rec)
    assert want['spectrum']['orders'] and want['accelerometers']['pinion_radial']['spectrum'][
        'orders']
    reads = chunk_reads(monkeypatch)
    monkeypatch.setattr(analysis._JointColumns, 'speed_varies', lambda self: True)
    assert offline.analyze(rec) == want
    assert max(reads.values()) == 1
    monkeypatch.setattr(analysis, 'KEPT_BLOCK_BYTES', 0)
    reads.clear()
    assert offline.analyze(rec) == want
    assert max(reads.values()) == 2     # the pass and the spectra again
