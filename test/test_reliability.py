"""Reliability with the node: replay of damaged files, faults during recording, a 60-second soak.

The damaged-file search itself needs no rclpy: test_damaged_files.py.
"""

import glob
import os
import signal
import subprocess
import sys
import time

from domains import domain  # noqa: E402
import pytest

rclpy = pytest.importorskip('rclpy')

from ros_harness import Harness  # noqa: E402
from test_damaged_files import GOOD  # noqa: E402

from gear_dynamics import bag  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOOLS = ('analyze', 'export', 'resimulate')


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
    rec = bag.read(glob.glob(str(tmp_path / '*' / '*.mcap'))[0])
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
        rec = bag.read(f)
        assert rec.summary and not rec.damage, (f, rec.damage)
    whole = bag.read(os.path.dirname(files[0]))        # the whole bag, metadata.yaml too
    assert whole.summary and not whole.damage, whole.damage
    assert whole.samples()['dte'].size > 0


@pytest.mark.slow
def test_soak_60_seconds():
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'bench', 'soak'), '--duration', '60',
                        '--domain', str(domain(11))], capture_output=True, text=True, timeout=300)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'PASS' in r.stdout


