#!/usr/bin/env python3
"""analyze and export of a recording with the per-sample messages, against real time.

A run-up of ``--duration`` s of physical time recorded as the node records with
``record.per_sample`` (every one of the 20 000 samples a second also as its own ``dte_full``
message), then, each in a process of its own, side by side in one run:

1. ``gear-dynamics analyze`` (reads only what the analysis uses; every topic counted);
2. the same analysis on a reading that decodes every message (what it did before);
3. ``gear-dynamics export`` (the per-sample channel left undecoded: dte_samples has it all).

Printed: wall time, x real time (targets: analyze >= 60x, export >= 30x) and peak memory of
each, and the ratio of 2 to 1.

Run: .venv/bin/python bench/bench_analyze.py [--duration 30]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=30.0,
                    help='seconds of physical time recorded (30)')
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        speed = 300.0
        profile = RunupProfile(speed, speed * 1.5, speed * 0.5 / a.duration, dwell=0.0)
        path = run_up(PhysicalParams(), profile, d, per_sample=True)
        mb = sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path)) / 1e6
        seconds = profile.duration
        print(f'# {seconds:.0f} s recorded with the per-sample messages '
              f'({seconds * 20000:.0f} of them), {mb:.0f} MB')
        cli = [sys.executable, '-m', 'gear_dynamics']
        lean, lean_mb = timed(cli + ['analyze', path, '--json'])
        full, full_mb = timed([sys.executable, '-c', DECODE_ALL, path])
        export, export_mb = timed(cli + ['export', path, '--out', os.path.join(d, 'csv')])
        print(f'analyze: {lean:.2f} s = {seconds / lean:.0f}x real time (target >= 60x), '
              f'peak {lean_mb:.0f} MB')
        print(f'analysis decoding every message: {full:.2f} s = {seconds / full:.0f}x real '
              f'time, peak {full_mb:.0f} MB -> analyze is {full / lean:.1f}x faster')
        print(f'export: {export:.2f} s = {seconds / export:.0f}x real time (target >= 30x), '
              f'peak {export_mb:.0f} MB')


if __name__ == '__main__':
    main()
