#!/usr/bin/env python3
"""sim_node's memory over a long run with measured inputs streaming in (a rig beside it).

Starts the real sim_node process (``inputs.speed_source: joint_state``, ``inputs.torque_source:
wrench``, recording on into a temporary folder, split files of 64 MiB) and feeds it a stamped
JointState and a WrenchStamped at --rate Hz each (default 1000) for --duration seconds (default
600). Reads the node's resident memory (VmRSS) every 10 s and reports it at the start (after
--warmup s) and at the end, with the slope of a straight-line fit: flat means within 1 MB per
minute. Also counts what the node received (from its /diagnostics), so a feed that did not
arrive cannot pass for flat memory.

``--bearings`` also publishes and records the bearing forces (``full_rate.bearings``);
``--crack`` runs with a 30 % crack on pinion tooth 7 (``faults.pinion.*``); ``--rig-topics`` also
records a rig's own topics (``record.topics``): two encoders as a JointState and a Float64 TE
sensor at --rig-rate Hz each (default 200), and one topic nobody publishes. The live condition
indicators (``condition.enabled``, on by default) run in every case.

Usage: bench/bench_node_memory.py [--duration 600] [--rate 1000] [--warmup 60] [--no-record]
       [--bearings] [--crack] [--rig-topics [--rig-rate 200]]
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
sys.path.insert(0, HERE)

from benchlib import end_process  # noqa: E402


def rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError('no VmRSS')


def slope_mb_per_min(points: list[tuple[float, float]]) -> float:
    import numpy as np
    t = np.array([p[0] for p in points]) / 60.0
    m = np.array([p[1] for p in points])
    return float(np.polyfit(t, m, 1)[0]) if t.size >= 2 else float('nan')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--warmup', type=float, default=60.0)
    ap.add_argument('--no-record', action='store_true')
    ap.add_argument('--bearings', action='store_true',
                    help='full_rate.bearings:=true (the bearing-force topics too)')
    ap.add_argument('--crack', action='store_true',
                    help='faults.pinion.tooth:=7, faults.pinion.stiffness_loss:=0.3')
    ap.add_argument('--rig-topics', action='store_true',
                    help='record.topics: /rig/encoders, /rig/te (published) and /rig/never')
    ap.add_argument('--rig-rate', type=float, default=200.0,
                    help='rate of each rig topic with --rig-topics, Hz')
    args = ap.parse_args()

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from gear_dynamics.ros import messages as M

    domain = 90 + os.getpid() % 10
    rec_dir = tempfile.mkdtemp(prefix='bench_memory_')
    params = ['-p', 'inputs.speed_source:=joint_state', '-p', 'inputs.torque_source:=wrench',
              '-p', f"record.enabled:={'false' if args.no_record else 'true'}",
              '-p', f'record.path:={rec_dir}', '-p', f'record.split_size:={64 << 20}',
              '-p', 'record.per_sample:=false',
              '-p', f"full_rate.bearings:={'true' if args.bearings else 'false'}"]
    if args.rig_topics:
        params += ['-p', 'record.topics:=[/rig/encoders, /rig/te, /rig/never]']
    if args.crack:
        params += ['-p', 'faults.pinion.tooth:=7', '-p', 'faults.pinion.stiffness_loss:=0.3']
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args',
                             *params], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_feeder', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    speed_pub = node.create_publisher(JointState, 'speed_measured', 100)
    torque_pub = node.create_publisher(WrenchStamped, 'torque_measured', 100)
    encoders_pub = node.create_publisher(JointState, '/rig/encoders', 100)
    te_pub = node.create_publisher(Float64, '/rig/te', 100)
    rig_every = max(1, round(args.rate / args.rig_rate)) if args.rig_topics else 0
    diag = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.startswith('/sim_node:'):
                diag.update({kv.key: kv.value for kv in s.values})

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    points: list[tuple[float, float]] = []
    try:
        end = time.monotonic() + 60
        while not (speed_pub.get_subscription_count() and torque_pub.get_subscription_count()):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > end or proc.poll() is not None:
                print('sim_node did not come up', file=sys.stderr)
                return 1
        period = 1.0 / args.rate
        start = time.monotonic()
        t_next = start
        next_sample = start
        sent = 0
        rig_sent = 0
        while True:
            now = time.monotonic()
            elapsed = now - start
            if elapsed >= args.duration:
                break
            while t_next <= now:            # catch up: every measurement is sent
                stamp = M.stamp(node.get_clock().now().nanoseconds)
                k = sent % 1000
                js = JointState(name=['pinion'], velocity=[392.7 + 10.0 * (k / 1000.0)])
                js.header.stamp = stamp
                w = WrenchStamped()
                w.header.stamp = stamp
                w.wrench.torque.x = 96.25 + 5.0 * (k / 1000.0)
                speed_pub.publish(js)
                torque_pub.publish(w)
                if rig_every and sent % rig_every == 0:
                    angle = 1e-3 * sent
                    enc = JointState(name=['pinion', 'gear'], position=[angle, angle * 0.6])
                    enc.header.stamp = stamp
                    encoders_pub.publish(enc)
                    te_pub.publish(Float64(data=1e-6 * (k / 1000.0)))
                    rig_sent += 1
                sent += 1
                t_next += period
            if now >= next_sample:
                if elapsed >= args.warmup:
                    points.append((elapsed, rss_mb(proc.pid)))
                next_sample += 10.0
            ex.spin_once(timeout_sec=max(0.0, min(t_next, next_sample) - time.monotonic()))
        ex.spin_once(timeout_sec=1.5)
        received = int(diag.get('speed_input_received', 0)), int(diag.get('torque_input_received',
                                                                           0))
    finally:
        end_process(proc)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    if len(points) < 2:
        print('too short a run to measure (give --duration above --warmup + 20)')
        return 1
    slope = slope_mb_per_min(points)
    print(f'sim_node with measured inputs at {args.rate:g} Hz each, recording '
          f"{'off' if args.no_record else 'on'}, {args.duration:g} s:")
    print(f'  sent {sent} measurement pairs; the node received {received[0]} speeds and '
          f'{received[1]} torques')
    if args.rig_topics:
        print(f'  rig topics: sent {rig_sent} of each at {args.rate / rig_every:g} Hz; the node '
              f"recorded {diag.get('rig_topics_recorded', '?')}; missing "
              f"{diag.get('rig_topics_missing', '?')}")
    print('  at the end: pending measurements ' + ', '.join(
        f"{k} {diag.get(k + '_input_pending', '?')}" for k in ('speed', 'torque'))
        + f"; late {diag.get('speed_input_late', '?')} / {diag.get('torque_input_late', '?')}"
        + f"; skips {diag.get('skips', '?')}; missed deadlines "
        f"{diag.get('missed_deadlines', '?')}; lag {diag.get('lag_ms', '?')} ms")
    print(f'  RSS at {points[0][0]:.0f} s: {points[0][1]:.1f} MB; at {points[-1][0]:.0f} s: '
          f'{points[-1][1]:.1f} MB; fitted slope {slope:+.3f} MB/min '
          f"({'flat' if abs(slope) <= 1.0 else 'GROWING'}: target within 1 MB/min)")
    return 0 if abs(slope) <= 1.0 else 1


if __name__ == '__main__':
    sys.exit(main())
