#!/usr/bin/env python3
"""What each default of sim_node costs: CPU per accelerometer channel, live condition, tachometer.

sim_node as its own process with a subscriber on every 100 Hz output and the sample batches
(``bench_node.run_process``), each configuration for --duration seconds after 5 s of warm-up,
the configurations interleaved over --rounds rounds (the machine drifts; the median of a
configuration's rounds is reported, and the differences between configurations measured in the
same rounds). Configurations: the defaults; recording (``record.enabled``, no per-sample
messages: the default); no accelerometer channel; one; no live condition monitor; no
tachometer; the encoders' batches on; the EventsExecutor; and the executor's floor,
a bare rclpy node with one 100 Hz timer under each executor.

Usage: bench/bench_node_costs.py [--duration 20] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from bench_node import BARE, run_process  # noqa: E402

#: The bare timer under the EventsExecutor, spun as sim_node spins it (spin_once with a timeout:
#: its spin() polls without sleeping, a whole core for one 100 Hz timer, measured).
BARE_EVENTS = BARE.replace('rclpy.spin(n)', 'from rclpy.experimental import EventsExecutor\n'
                           '    ex = EventsExecutor()\n    ex.add_node(n)\n'
                           '    while True:\n        ex.spin_once(timeout_sec=0.05)')


def configurations(bags: str) -> dict[str, tuple[list[str], dict[str, str], bool]]:
    """name -> (sim_node --ros-args, environment, whether it is sim_node)."""
    node = [sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args', '--params-file',
            os.path.join(ROOT, 'config', 'sim_node.yaml')]
    return {
        'defaults': (node, {}, True),
        'recording': (node + ['-p', 'record.enabled:=true', '-p', f'record.path:={bags}'], {},
                      True),
        'no accelerometer': (node + ['-p', "accelerometers.names:=['']"], {}, True),
        'one accelerometer': (node + ['-p', "accelerometers.names:=['pinion_radial']"], {},
                              True),
        'no live condition': (node + ['-p', 'condition.enabled:=false'], {}, True),
        'no tachometer': (node + ['-p', 'tachometer.shaft:=none'], {}, True),
        'encoder batches on': (node + ['-p', 'full_rate.encoders:=true'], {}, True),
        'events executor': (node, {'GEAR_DYNAMICS_EXECUTOR': 'events'}, True),
        'bare timer, events': ([sys.executable, '-c', BARE_EVENTS], {}, False),
        'bare timer, single': ([sys.executable, '-c', BARE], {}, False),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=20.0, help='seconds measured per run')
    ap.add_argument('--rounds', type=int, default=2, help='rounds over every configuration')
    args = ap.parse_args()
    cpu: dict[str, list[float]] = {}
    missed: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as bags:
        configs = configurations(bags)
        for _ in range(args.rounds):
            for i, (name, (cmd, env, watch)) in enumerate(configs.items()):
                old = {k: os.environ.get(k) for k in env}
                os.environ.update(env)
                try:
                    # ROS domains beyond the test suite's (1-200)
                    res = run_process(cmd, args.duration, 215 + i, watch=watch)
                finally:
                    for k, v in old.items():
                        if v is None:
                            os.environ.pop(k, None)
                        else:
                            os.environ[k] = v
                cpu.setdefault(name, []).append(res['cpu'])
                missed[name] = missed.get(name, 0) + res.get('missed', 0)
    med = {k: statistics.median(v) for k, v in cpu.items()}
    print(f'{os.uname().nodename}, {os.cpu_count()} cores: sim_node CPU, % of one core, median of '
          f'{args.rounds} interleaved rounds of {args.duration:g} s')
    for name, v in med.items():
        print(f'  {name:<20} {100 * v:5.1f} %   (rounds: '
              + ', '.join(f'{100 * c:.1f}' for c in cpu[name]) + f'; missed deadlines '
              f'{missed[name]})')
    base = med['defaults']
    print('costs, the difference to the defaults in the same rounds:')
    one = med['one accelerometer'] - med['no accelerometer']
    print(f"  per accelerometer channel  {100 * (base - med['no accelerometer']) / 2:5.1f} % "
          f'(two by default; the first alone: {100 * one:.1f} %)')
    print(f"  live condition monitor     {100 * (base - med['no live condition']):5.1f} %")
    print(f"  tachometer                 {100 * (base - med['no tachometer']):5.1f} %")
    print(f"  encoder batches (opt-in)   {100 * (med['encoder batches on'] - base):5.1f} %")
    print(f"  recording                  {100 * (med['recording'] - base):5.1f} %")
    print(f"  executor floor: single (the default) {100 * med['bare timer, single']:.1f} %, "
          f"events {100 * med['bare timer, events']:.1f} %; sim_node under the EventsExecutor "
          f"{100 * med['events executor']:.1f} %")
    return 0


if __name__ == '__main__':
    sys.exit(main())
