#!/usr/bin/env python3
"""analyze and export of node recordings with the per-sample messages, against real time.

Two run-ups recorded as the node records with ``record.per_sample`` (every one of the 20 000
samples a second also as its own ``dte_full`` message): ``--duration`` s and ``--long`` times
that. Each command runs in a process of its own, side by side in one run:

1. ``gear-dynamics analyze --json`` of each (the samples streamed a block at a time);
2. ``gear-dynamics export`` of each (CSV and, with pyarrow, Parquet; the per-sample channel
   left out: dte_samples has it all);
3. on the short one, the analysis of a reading that decodes every message into memory.

Printed: wall time, x real time (targets: analyze >= 60x, export >= 30x) and peak memory of
each; the long/short ratios of time (linear: ~``--long``) and of peak memory (flat: ~1, what
says an hour fits in < 1 GB); the ratio of 3 to 1.

Run: .venv/bin/python bench/bench_analyze.py [--duration 60] [--long 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402

DECODE_ALL = ('import sys; from gear_dynamics import bag, offline; '
              'offline.analyze(bag.read(sys.argv[1]))')


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak resident memory (MB, GNU time's %M) of a command's own process."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    t = time.perf_counter()
    r = subprocess.run(['/usr/bin/time', '-f', '%M', *cmd], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    return wall, int(r.stderr.strip().splitlines()[-1]) / 1024.0


def recording(directory: str, seconds: float) -> tuple[str, float]:
    """A run-up from 300 rad/s to 450 rad/s over ``seconds`` s: (bag, its duration in s)."""
    speed = 300.0
    profile = RunupProfile(speed, speed * 1.5, speed * 0.5 / seconds, dwell=0.0)
    path = run_up(PhysicalParams(), profile, directory, per_sample=True)
    mb = sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path)) / 1e6
    print(f'# {profile.duration:.0f} s recorded with the per-sample messages '
          f'({profile.duration * 20000:.0f} of them), {mb:.0f} MB')
    return path, profile.duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0,
                    help='seconds of physical time of the short recording (60)')
    ap.add_argument('--long', type=float, default=5.0,
                    help='the long recording is this many times longer (5)')
    a = ap.parse_args()
    cli = [sys.executable, '-m', 'gear_dynamics']
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        for name, seconds in (('short', a.duration), ('long', a.duration * a.long)):
            os.makedirs(os.path.join(d, name))
            path, duration = recording(os.path.join(d, name), seconds)
            out = os.path.join(d, name, 'csv')
            rows[name] = (duration, timed(cli + ['analyze', path, '--json']),
                          timed(cli + ['export', path, '--out', out]))
            if name == 'short':
                full = timed([sys.executable, '-c', DECODE_ALL, path])
            subprocess.run(['rm', '-rf', path, out], check=True)
    for name, (duration, (an, an_mb), (ex, ex_mb)) in rows.items():
        print(f'{name} ({duration:.0f} s): analyze {an:.2f} s = {duration / an:.0f}x real time '
              f'(target >= 60x), peak {an_mb:.0f} MB; export {ex:.2f} s = {duration / ex:.0f}x '
              f'(target >= 30x), peak {ex_mb:.0f} MB')
    (ds, (an_s, mb_s), (ex_s, xmb_s)), (dl, (an_l, mb_l), (ex_l, xmb_l)) = rows.values()
    print(f'long/short: {dl / ds:.1f}x the recording; analyze {an_l / an_s:.2f}x the time, '
          f'{mb_l / mb_s:.2f}x the peak memory; export {ex_l / ex_s:.2f}x the time, '
          f'{xmb_l / xmb_s:.2f}x the peak memory')
    print(f'analysis decoding every message (short): {full[0]:.2f} s, peak {full[1]:.0f} MB -> '
          f'analyze is {full[0] / an_s:.1f}x faster and needs {full[1] / mb_s:.1f}x less memory')


if __name__ == '__main__':
    main()
