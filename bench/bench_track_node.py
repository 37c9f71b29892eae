#!/usr/bin/env python3
"""What sim_node's online tracking costs live, and how far behind its estimates are.

sim_node (its own process, the shipped parameter file, measured speed and torque) beside a
rig (``bench/rig_drive.py``, its own process: the drive's 1 kHz speed and torque and two
shaft encoders at 10 kHz in batches, on the wall clock, with khm1 10 % down at --step-at s),
with ``track.enabled`` (gear.khm1 and gear.ch, 0.5 s windows every 0.5 s) and without, for
--duration s after 10 s of warm-up each, interleaved over --rounds rounds: the node's CPU
(median of the rounds), its missed tick deadlines, and with tracking on, every ``track``
message's lag (its arrival on the wall clock minus its window's end) against 2 x track.every,
the windows held and why, and the alarm. Both twins apply the measurements at their stamp plus
:data:`DELAY` (a measurement the node takes later acts late there alone: the node's count of
them is printed, and must be 0 for the estimates to mean anything).

Usage: bench/bench_track_node.py [--duration 40] [--rounds 2] [--step-at 25]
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

EVERY = 0.5
#: inputs.delay of the node and of the rig's twin, s: it must cover the rig's publishing and the
#: node's taking of a measurement on this loaded 2-core machine (at 0.02 s, 1.7 % of the
#: measurements acted late in the node and only there: its twin's mesh phase drifted from the
#: rig's and every window was held, "the model does not follow"; at 0.05 s 0.6 %; at 0.2 s none).
DELAY = 0.2


def run(track: bool, duration: float, step_at: float, domain: int) -> dict:
    from sensor_msgs.msg import JointState
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=ROOT)
    node_cmd = [sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args', '--params-file',
                os.path.join(ROOT, 'config', 'sim_node.yaml'),
                '-p', 'operating_point.speed:=350.0', '-p', 'operating_point.torque:=96.25',
                '-p', 'inputs.speed_source:=joint_state', '-p', 'inputs.speed_joint:=pinion',
                '-p', 'inputs.torque_source:=wrench', '-p', f'inputs.delay:={DELAY}']
    if track:
        node_cmd += ['-p', 'track.enabled:=true', '-p', 'track.signal:=encoders:/rig/encoders',
                     '-p', "track.parameters:=['gear.khm1','gear.ch']",
                     '-p', f'track.every:={EVERY}']
    node = subprocess.Popen(node_cmd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    rig = subprocess.Popen([sys.executable, os.path.join(HERE, 'rig_drive.py'), '--step-at',
                            str(step_at), '--delay', str(DELAY)], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    probe = Probe(domain)
    diag = probe.diagnostics
    lags: list[float] = []
    tracks: list = []

    def on_track(msg):
        lags.append(time.time_ns() * 1e-9 - (msg.header.stamp.sec + msg.header.stamp.nanosec
                                               * 1e-9))
        tracks.append(msg)
    probe.node.create_subscription(JointState, 'track', on_track, 100)
    try:
        probe.spin_for(10.0)
        d0, c0, w0, n0 = len(diag), cpu_seconds(node.pid), time.monotonic(), len(lags)
        probe.spin_for(duration)
        c1, w1 = cpu_seconds(node.pid), time.monotonic()
        out = {'cpu': (c1 - c0) / (w1 - w0), 'missed': None, 'lags': lags[n0:]}
        if len(diag) > d0:
            out['missed'] = missed_between(diag[d0], diag[-1])
            model = status_values(diag[-1], 'gear model')[0]
            out['late'] = sum(int(model.get(f'{k}_input_late', 0)) for k in ('speed', 'torque'))
            v, status = status_values(diag[-1], ': tracking')
            if status is not None:
                out['message'] = status.message
                out['windows'] = v.get('track.windows')
        held = sum(1 for m in tracks[n0:]
                   if m.position[list(m.name).index('gear.khm1.window')] != m.position[
                       list(m.name).index('gear.khm1.window')])           # NaN: held
        out['held'] = held
        out['taken'] = len(tracks[n0:]) - held
        return out
    finally:
        probe.close([node, rig])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=40.0)
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--step-at', type=float, default=25.0)
    args = ap.parse_args()
    cpu: dict[str, list[float]] = {'off': [], 'on': []}
    lags: list[float] = []
    missed = {'off': 0, 'on': 0}
    for r in range(args.rounds):
        for i, on in enumerate((False, True)):
            res = run(on, args.duration, args.step_at, 226 + i)   # beyond the suite's domains
            key = 'on' if on else 'off'
            cpu[key].append(res['cpu'])
            missed[key] += res['missed'] or 0
            if on:
                lags += res['lags']
            print(f"  round {r + 1}, tracking {key:3}: CPU {100 * res['cpu']:.1f} %, missed "
                  f"deadlines {res['missed']}, late inputs {res.get('late')}"
                  + (f", {len(res['lags'])} estimates ({res['taken']} taken, {res['held']} "
                     f"held), lag median {statistics.median(res['lags']):.3f} s, max "
                     f"{max(res['lags']):.3f} s; {res.get('message', '')}"
                     if on and res['lags'] else ''), flush=True)
    off, on = statistics.median(cpu['off']), statistics.median(cpu['on'])
    print(f'{os.uname().nodename}, {os.cpu_count()} cores: sim_node CPU tracking on '
          f'{100 * on:.1f} %, off {100 * off:.1f} % of a core (median of {args.rounds} '
          f'interleaved rounds of {args.duration:g} s; the tracker is a thread of the node: '
          f'+{100 * (on - off):.1f} %); missed deadlines on {missed["on"]}, off {missed["off"]}')
    if lags:
        print(f'  estimate lag: median {statistics.median(lags):.3f} s, max {max(lags):.3f} s '
              f'({len(lags)} estimates; 2 x track.every = {2 * EVERY:g} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
