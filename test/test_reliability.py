"""Reliability: damaged and foreign files, faults during recording, and a 60-second soak."""

import contextlib
import glob
import os
import signal
import subprocess
import sys
import time

from conftest import examples
from domains import domain  # noqa: E402
from hypothesis import example, given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

rclpy = pytest.importorskip('rclpy')

from ros_harness import Harness  # noqa: E402

from gear_dynamics import bag as offline  # noqa: E402
from gear_dynamics.cli import main as cli  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOOLS = ('analyze', 'export', 'resimulate')


#: A node recording (0.25 s, a torque step at 0.05 s, 64 KiB chunks), made once and kept: the
#: damaged files derive from fixed bytes, so the derandomized search is the same every run (a
#: recording made live differs run to run in its timing), and it stays readable as the layout
#: evolves (an old recording is the input the tools must keep reading).
NODE_RECORDING = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data',
                              'node_recording.mcap')


with open(NODE_RECORDING, 'rb') as _f:
    GOOD = _f.read()


def test_the_kept_recording_reads_cleanly(tmp_path, capsys):
    for tool in TOOLS:
        args = [tool, NODE_RECORDING] + (['--out', str(tmp_path)] if tool == 'export' else [])
        assert cli(args) == 0, tool
        assert problems(capsys.readouterr().err) == [], tool


def problems(err):
    """The lines of stderr that report a problem (notes say what a tool chose to leave out)."""
    return [line for line in err.strip().splitlines()
            if not line.startswith('gear-dynamics: note:')]


@contextlib.contextmanager
def no_hang(seconds=30):
    def boom(*_):
        raise TimeoutError(f'hung for {seconds} s')
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


class Tried:
    files = 0
    partial = 0
    errors = 0


def run_tools(path, tmp, capsys):
    capsys.readouterr()     # what an earlier, failed example left (while hypothesis shrinks)
    for tool in TOOLS:
        args = [tool, str(path)] + (['--out', str(tmp / 'exp')] if tool == 'export' else [])
        with no_hang():
            rc = cli(args)
        out = capsys.readouterr()
        assert 'Traceback' not in out.err
        assert rc in (0, 1)
        lines = problems(out.err)
        assert len(lines) <= 2                      # a warning and/or one error line
        if rc == 0:
            Tried.partial += 1
        else:
            Tried.errors += 1
            assert lines and lines[-1].startswith('gear-dynamics: error:')


@settings(max_examples=examples(60), deadline=None, suppress_health_check=list(HealthCheck))
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)),
                                               max_size=6))
# Found by the derandomized search: a flipped stamp made the order tracking divide by a zero
# mesh period; a flipped record length made the mcap reader ask for gigabytes (MemoryError).
@example(cut=0.625, flips=[(0.761833380973238, 0)])
@example(cut=0.6400440269154143, flips=[(0.761833380973238, 1)])
# Found on the kept recording by random search: a metadata value flipped to another JSON type
# (AttributeError on 'str'); a flipped field name in the JointState schema (messages without
# 'velocity'); a flipped bit inside a chunk, read without its CRC checked (stamps that did not
# advance: a zero sample spacing in the spectrum).
@example(cut=0.03125, flips=[(0.03125, 0)])
@example(cut=0.33508359004438165, flips=[(0.9031982692722791, 4)])
@example(cut=0.26641526561333256, flips=[(0.890625, 0), (0.26641526561333256, 0)])
def test_truncated_and_bit_flipped_recordings(tmp_path_factory, capsys, cut, flips):
    tmp = tmp_path_factory.mktemp('fz')
    data = bytearray(GOOD[:int(len(GOOD) * cut)])
    for pos, bit in flips:
        if data:
            data[min(int(pos * len(data)), len(data) - 1)] ^= 1 << bit
    path = tmp / 'x.mcap'
    path.write_bytes(bytes(data))
    Tried.files += 1
    run_tools(path, tmp, capsys)


def test_empty_and_foreign_files(tmp_path, capsys):
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'text.mcap').write_text('not an mcap file at all\n' * 10)
    # An MCAP from another producer: mcap-ros2-support's own writer, a String topic.
    from mcap_ros2.writer import Writer
    with open(tmp_path / 'other.mcap', 'wb') as f:
        w = Writer(f)
        schema = w.register_msgdef('std_msgs/msg/String', 'string data\n')
        for i in range(50):
            w.write_message(topic='/chatter', schema=schema, message={'data': f'hello {i}'},
                            log_time=i * 10**7, publish_time=i * 10**7)
        w.finish()
    for name in ('empty', 'text', 'other'):
        run_tools(tmp_path / f'{name}.mcap', tmp_path, capsys)
    # The foreign file is analysed (its topic counted) but cannot be resimulated.
    assert cli(['analyze', str(tmp_path / 'other.mcap'), '--json']) == 0
    assert '"/chatter"' in capsys.readouterr().out
    assert cli(['resimulate', str(tmp_path / 'other.mcap')]) == 1
    assert 'not recorded by sim_node' in capsys.readouterr().err
    print(f'\nfile fuzzing: {Tried.files + 3} damaged or foreign files, '
          f'{Tried.partial} partial results, {Tried.errors} one-line errors')


def test_replay_of_damaged_files_ends_cleanly(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(5)))
    for name, data in (('cut', GOOD[:len(GOOD) // 3]), ('empty', b''),
                       ('flipped', GOOD[:200] + bytes(b ^ 0xFF for b in GOOD[200:400]) +
                        GOOD[400:])):
        path = tmp_path / f'{name}.mcap'
        path.write_bytes(data)
        r = subprocess.run([sys.executable, '-m', 'gear_dynamics', 'replay', str(path),
                            '--rate', '20', '--delay', '0'], env=env, capture_output=True,
                           text=True, timeout=60)
        assert 'Traceback' not in r.stderr, r.stderr
        assert r.returncode in (0, 1) and len(r.stderr.strip().splitlines()) <= 2


def test_recording_directory_removed_mid_run(tmp_path):
    d = tmp_path / 'rec'
    h = Harness({'record.enabled': True, 'record.path': str(d)})
    try:
        h.step(0.3)
        path = h.node.recorder.core.path
        size_before = os.path.getsize(path)
        import shutil
        shutil.rmtree(d)
        time.sleep(1.1)                                  # the next flush notices
        h.step(0.3)
        n = len(h.got['samples'])
        h.step(1.0)
        assert len(h.got['samples']) > n                 # simulation goes on
        status = h.got['diag'][-1].status[0]
        assert status.level == b'\x02' and 'removed' in status.message
        assert size_before > 0
    finally:
        h.close()


class ReadOnlyAfter:
    """A real file whose writes start failing with EROFS once armed (the file system went
    read-only: root cannot be denied writes on an open file any other way)."""

    armed = False

    def __init__(self, f):
        self._f = f

    def write(self, data):
        if ReadOnlyAfter.armed:
            import errno
            raise OSError(errno.EROFS, 'Read-only file system', self._f.name)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


def test_recording_file_system_turns_read_only_mid_run(tmp_path, monkeypatch):
    import builtins

    from gear_dynamics.bag import writer as recording
    real_open = builtins.open
    monkeypatch.setattr(recording, 'open', lambda *a, **k: ReadOnlyAfter(real_open(*a, **k)),
                        raising=False)
    ReadOnlyAfter.armed = False
    h = Harness({'record.enabled': True, 'record.path': str(tmp_path)})
    try:
        h.step(0.5)
        time.sleep(1.1)
        h.step(0.05)                                     # a flush: the data is on disk
        ReadOnlyAfter.armed = True
        time.sleep(1.1)
        h.step(1.0)
        status = h.got['diag'][-1].status[0]
        assert status.level == b'\x02' and 'Read-only file system' in status.message
        n = len(h.got['samples'])
        h.step(0.2)
        assert len(h.got['samples']) > n                 # the simulation goes on
    finally:
        ReadOnlyAfter.armed = False
        h.close()
    rec = offline.read(glob.glob(str(tmp_path / '*' / '*.mcap'))[0])
    assert rec.samples()['dte'].size >= 0.5 * 20000      # what was written is readable


def test_sigterm_during_splits_leaves_every_file_readable(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(domain(7)))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.sim_node', '--ros-args',
                             '-p', 'record.enabled:=true', '-p', f'record.path:={tmp_path}',
                             '-p', 'record.split_size:=150000'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(glob.glob(str(tmp_path / '*' / '*.mcap'))) < 4:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    files = sorted(glob.glob(str(tmp_path / '*' / '*.mcap')))
    assert len(files) >= 4
    for f in files:
        rec = offline.read(f)
        assert rec.summary and not rec.damage, (f, rec.damage)
    bag = offline.read(os.path.dirname(files[0]))          # the whole bag, metadata.yaml too
    assert bag.summary and not bag.damage, bag.damage
    assert bag.samples()['dte'].size > 0


@pytest.mark.slow
def test_soak_60_seconds():
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'bench', 'soak'), '--duration', '60',
                        '--domain', str(domain(11))], capture_output=True, text=True, timeout=300)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'PASS' in r.stdout


@pytest.mark.parametrize('old,new', [(b'uint8[] data', b'uiot8[] data'),
                                     (b'uint8 INT8', b'uint8 I!T8'),
                                     (b'float64[] velocity', b'float64[] velocitx')])
def test_a_damaged_schema_text_is_damaged_input(tmp_path, capsys, old, new):
    """Random search (no CI seed) flipped bits in a schema's text: the message-definition
    parser raised TypeError / NameError through every tool, or parsed messages without the
    type's fields (AttributeError). Now: that channel is undecodable, the tools give a partial
    result with one warning line or one error line."""
    assert old in GOOD
    path = tmp_path / 'schema.mcap'
    path.write_bytes(GOOD.replace(old, new))
    run_tools(path, tmp_path, capsys)


@pytest.mark.parametrize('old,new', [(b'"khm1": 2', b'"khm!": 2'),        # an unknown key
                                     (b'"z1": 36', b'"z1": "6'),           # JSON no more
                                     (b'"n": 0', b'"n": "')])              # in the snapshot
def test_damaged_metadata_is_damaged_input(tmp_path, capsys, old, new):
    """A damaged gear set or start state is the file's fault (exit 1, one line), not a usage
    error (exit 2); analyze still gives its result with the default gear set and a warning."""
    assert old in GOOD
    path = tmp_path / 'meta.mcap'
    path.write_bytes(GOOD.replace(old, new, 1))
    run_tools(path, tmp_path, capsys)
    assert cli(['resimulate', str(path)]) == 1
    assert 'damaged gear_dynamics metadata' in capsys.readouterr().err
    assert cli(['analyze', str(path), '--json']) == 0
    assert 'damaged' in capsys.readouterr().err
