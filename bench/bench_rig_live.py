#!/usr/bin/env python3
"""What sim_node's live condition of a rig's channel costs: one accelerometer at 50 kHz.

A rig publisher (``bench/rig_daq.py``, its own process) sends what a DAQ bridge sends: one
accelerometer at 50 kHz in batches of 10 ms (``sensor_msgs/PointCloud2``, the node's layout,
100 a second) and a 10-per-rev tachometer of the pinion as one ``sensor_msgs/TimeReference`` a
pulse (557 a second at 350 rad/s, 2 us of jitter), stamped on the wall clock. sim_node (its own
process, the shipped parameter file) runs beside it with ``condition.rig.signal`` and
``condition.rig.angle`` set, and with them unset (the channel off: the same messages on the
wire, not taken). Each for --duration s after 8 s of warm-up, interleaved over --rounds rounds:
the node's CPU (median of the rounds), its missed tick deadlines, and with the channel on, the
rig status it publishes (samples taken of those received, records).

Usage: bench/bench_rig_live.py [--duration 20] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from bench_inputs import cpu_seconds  # noqa: E402
from benchlib import missed_between, Probe, status_values  # noqa: E402


def run(rig_on: bool, duration: float, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=ROOT)
    node_cmd = [sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args', '--params-file',
                os.path.join(ROOT, 'config', 'sim_node.yaml'), '-p',
                'operating_point.speed:=350.0']
    if rig_on:
        node_cmd += ['-p', 'condition.rig.signal:=accel:/rig/daq.housing', '-p',
                     'condition.rig.angle:=tach:/rig/tach:10']
    rig = subprocess.Popen([sys.executable, os.path.join(HERE, 'rig_daq.py')], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    node = subprocess.Popen(node_cmd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    probe = Probe(domain)
    diag = probe.diagnostics
    try:
        probe.spin_for(8.0)
        d0, c0, w0 = len(diag), cpu_seconds(node.pid), time.monotonic()
        probe.spin_for(duration)
        c1, w1 = cpu_seconds(node.pid), time.monotonic()
        out = {'cpu': (c1 - c0) / (w1 - w0), 'missed': 0}
        if len(diag) > d0:
            out['missed'] = missed_between(diag[d0], diag[-1])
            v, status = status_values(diag[-1], 'rig condition')
            if status is not None:
                out['rig'] = {k: v.get(f'rig.{k}') for k in ('samples', 'taken', 'records',
                                                              'without_angle')}
                out['rig_message'] = status.message
        return out
    finally:
        probe.close([node, rig])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--rounds', type=int, default=2)
    args = ap.parse_args()
    cpu: dict[str, list[float]] = {'off': [], 'on': []}
    last = {}
    for r in range(args.rounds):
        for i, on in enumerate((False, True)):
            res = run(on, args.duration, 228 + i)      # beyond the test suite's domains
            cpu['on' if on else 'off'].append(res['cpu'])
            last['on' if on else 'off'] = res
            print(f"  round {r + 1}, channel {'on ' if on else 'off'}: CPU "
                  f"{100 * res['cpu']:.1f} %, missed deadlines {res['missed']}"
                  + (f", rig {res.get('rig')}" if on else ''))
    off, on = statistics.median(cpu['off']), statistics.median(cpu['on'])
    print(f'{os.uname().nodename}, {os.cpu_count()} cores: sim_node CPU with one rig channel '
          f'at 50 kHz and its tachometer: on {100 * on:.1f} %, off {100 * off:.1f} % of a core '
          f'(median of {args.rounds} interleaved rounds of {args.duration:g} s): the channel '
          f'costs {100 * (on - off):.1f} % ({on / off:.2f}x)')
    if 'rig' in last.get('on', {}):
        print(f"  last status: {last['on']['rig_message']}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
