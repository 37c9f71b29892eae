#!/usr/bin/env python3
"""analyze and export of what the node records and of run-ups, against real time.

Recordings, each a short and a long one (``--short`` and ``--long`` s):

- **node**: the real ``sim_node`` at its defaults with ``record.enabled`` (its own process,
  stopped with SIGINT as a user stops it), with and without ``record.per_sample`` (every one of
  the 20 000 samples a second also as its own ``dte_full`` message);
- **runup**: ``offline.run_up`` with the per-sample messages, 300 -> 450 rad/s.

Each command runs in a process of its own, the recordings interleaved over ``--rounds`` rounds
(the machine is shared: the fastest of a command's rounds is reported, the one its neighbours
slowed least; their median moved by a third between two runs of the same tree):
``gear-dynamics analyze --json`` and ``gear-dynamics export`` (CSV and, with pyarrow, Parquet).

Printed per recording kind: each one's wall time and peak memory, and the **slope** between the
short and the long one: seconds of work per recorded second, as x real time (targets: analyze
>= 60x, export >= 30x; the start-up, imports and compiled-kernel loading, is the intercept);
the long/short ratio of peak memory (flat: ~1, what says an hour fits in < 1 GB).

``--against TREE``: the same commands of another source tree on the same recordings,
interleaved, and the ratio of the slopes (what a change bought, side by side in one run).

Run: .venv/bin/python bench/bench_analyze.py [--short 3] [--long 33] [--rounds 3]
[--against TREE]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402

#: A ROS domain beyond the test suite's (1-200) and the other benches'.
DOMAIN = 232


def timed(cmd: list[str], tree: str = ROOT) -> tuple[float, float]:
    """Wall seconds and peak resident memory (MB, GNU time's %M) of a command's own process.

    ``tree``: the source tree whose ``gear_dynamics`` the command runs.
    """
    env = dict(os.environ, PYTHONPATH=tree)
    t = time.perf_counter()
    r = subprocess.run(['/usr/bin/time', '-f', '%M', *cmd], env=env, check=True, cwd=tree,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    return wall, int(r.stderr.strip().splitlines()[-1]) / 1024.0


def bag_of(directory: str) -> tuple[str, float]:
    """The one bag directory in ``directory`` and its size, MB."""
    (name,) = [n for n in os.listdir(directory) if not n.startswith('.')]
    path = os.path.join(directory, name)
    files = [os.path.join(path, f) for f in os.listdir(path)] if os.path.isdir(path) else [path]
    return path, sum(os.path.getsize(f) for f in files) / 1e6


def node_recording(directory: str, seconds: float, per_sample: bool) -> tuple[str, float]:
    """sim_node at its defaults recording for ``seconds`` s: (bag, its recorded span in s)."""
    cmd = [sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args', '--params-file',
           os.path.join(ROOT, 'config', 'sim_node.yaml'), '-p', 'record.enabled:=true',
           '-p', f'record.path:={directory}',
           '-p', f'record.per_sample:={str(per_sample).lower()}']
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), PYTHONPATH=ROOT)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 60.0
        while not os.listdir(directory) and time.monotonic() < deadline:
            time.sleep(0.05)            # the bag directory appears when the recording starts
        time.sleep(seconds)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    from gear_dynamics import bag
    path, mb = bag_of(directory)
    counts = [c for c in bag.read(path, topics=set()).counts.values() if c.count]
    span = (max(c.last_ns for c in counts) - min(c.first_ns for c in counts)) * 1e-9
    print(f'# node, per_sample {per_sample}: {span:.1f} s recorded, {mb:.1f} MB')
    return path, span


def runup_recording(directory: str, seconds: float) -> tuple[str, float]:
    """A run-up from 300 rad/s to 450 rad/s over ``seconds`` s: (bag, its duration in s)."""
    profile = RunupProfile(300.0, 450.0, 150.0 / seconds, dwell=0.0)
    path = run_up(PhysicalParams(), profile, directory, per_sample=True)
    print(f'# runup: {profile.duration:.1f} s recorded, {bag_of(directory)[1]:.1f} MB')
    return path, profile.duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--short', type=float, default=3.0, help='the short recordings, s (3)')
    ap.add_argument('--long', type=float, default=33.0, help='the long recordings, s (33)')
    ap.add_argument('--rounds', type=int, default=3, help='rounds over every command (3)')
    ap.add_argument('--against', metavar='TREE',
                    help='another source tree (e.g. a clone at an older commit): its commands '
                         'timed on the same recordings, interleaved, and the ratio printed')
    a = ap.parse_args()
    trees = {'': ROOT, **({'against': os.path.abspath(a.against)} if a.against else {})}
    cli = [sys.executable, '-m', 'gear_dynamics']
    kinds = {'node': lambda d, s: node_recording(d, s, False),
             'node, per_sample': lambda d, s: node_recording(d, s, True),
             'runup, per_sample': runup_recording}
    with tempfile.TemporaryDirectory() as d:
        bags = {}
        for kind, make in kinds.items():
            for size, seconds in (('short', a.short), ('long', a.long)):
                where = os.path.join(d, f'{len(bags)}')
                os.makedirs(where)
                bags[kind, size] = make(where, seconds)
        times: dict[tuple, list[tuple[float, float]]] = {}
        for _ in range(a.rounds):
            for key, (path, _) in bags.items():
                out = path.rstrip('/') + '_export'
                for label, tree in trees.items():
                    times.setdefault((*key, 'analyze', label), []).append(
                        timed(cli + ['analyze', path, '--json'], tree))
                    times.setdefault((*key, 'export', label), []).append(
                        timed(cli + ['export', path, '--out', out], tree))
                    subprocess.run(['rm', '-rf', out], check=True)
    print(f'fastest of {a.rounds} rounds, {os.cpu_count()} cores of {machine()}')
    for kind in kinds:
        for command, target in (('analyze', 60), ('export', 30)):
            slopes = {}
            for label in trees:
                (ts, ms), (tl, ml) = (
                    (min(t for t, _ in times[kind, size, command, label]),
                     max(m for _, m in times[kind, size, command, label]))
                    for size in ('short', 'long'))
                ds, dl = bags[kind, 'short'][1], bags[kind, 'long'][1]
                slope = slopes[label] = (tl - ts) / (dl - ds)
                print(f'{kind:18s} {command:7s}{" " + label if label else ""}: {ts:5.2f} s '
                      f'({ds:.0f} s), {tl:5.2f} s ({dl:.0f} s) -> {slope * 1e3:5.1f} ms per '
                      f'recorded s = {1 / slope:5.0f}x real time (target >= {target}x); peak '
                      f'{ms:.0f} -> {ml:.0f} MB ({ml / ms:.2f}x)')
            if 'against' in slopes:
                print(f'{"":18s} {command:7s}: {slopes["against"] / slopes[""]:.2f}x the '
                      'speed per recorded second of the tree against')


def machine() -> str:
    """The CPU's model name (a time names its machine)."""
    with open('/proc/cpuinfo') as f:
        return next((line.split(':', 1)[1].strip() for line in f if 'model name' in line), '?')


if __name__ == '__main__':
    main()
