#!/usr/bin/env python3
"""Does sim_node take every measured input a rig sends? Executors side by side, one run each.

Starts the real sim_node process (``inputs.speed_source: joint_state``, ``inputs.torque_source:
wrench``, recording on, two rig topics recorded with ``record.topics``) with each executor of
``--executors`` in turn (``GEAR_DYNAMICS_EXECUTOR``: single, multi, events) and a publisher
process beside it that sends a stamped JointState and a WrenchStamped at --rate Hz each, and
the two rig topics (a JointState of two encoders, a Float64 TE) at --rig-rate Hz each, for
--duration seconds, best effort, stamped now. Reports per executor: the fraction of the
published measurements the node took (counted at the publisher and by the node:
``*_input_received`` on its last /diagnostics), the node's own count of what it did not take
(``*_input_missing``, from the gaps in the stamps), the rig topics recorded (the bag's counts),
tick deadlines missed, and the node's CPU (utime + stime over the feed, % of one core).
``--load N`` runs N busy processes beside it (a loaded machine).

Usage: bench/bench_inputs.py [--duration 60] [--rate 1000] [--rig-rate 1000]
       [--executors single,multi,events] [--load 0]
"""

from __future__ import annotations

import argparse
import glob
import json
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

#: The publisher process: rig inputs and topics at fixed rates, counted; prints its counts.
PUBLISHER = r"""
import json, sys, time
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
rate, rig_rate, duration = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node('rig_feed')
speed = node.create_publisher(JointState, 'speed_measured', qos_profile_sensor_data)
torque = node.create_publisher(WrenchStamped, 'torque_measured', qos_profile_sensor_data)
enc = node.create_publisher(JointState, '/rig/encoders', qos_profile_sensor_data)
te = node.create_publisher(Float64, '/rig/te', qos_profile_sensor_data)
end = time.monotonic() + 20
while time.monotonic() < end and not (speed.get_subscription_count()
                                      and torque.get_subscription_count()
                                      and enc.get_subscription_count()
                                      and te.get_subscription_count()):
    time.sleep(0.05)
print('ready', flush=True)
sys.stdin.readline()
# Stamped on the DAQ's sample clock (regular), not at the send: a publisher that stalls a
# moment sends late, with the stamps it would have had.
start_ns = node.get_clock().now().nanoseconds
sent = rig_sent = 0
every = max(1, round(rate / rig_rate))
period = 1.0 / rate
t0 = time.perf_counter()
nxt = t0
while True:
    now = time.perf_counter()
    if now - t0 >= duration:
        break
    if now < nxt:
        time.sleep(min(nxt - now, 0.0005))
        continue
    nxt += period
    ns = start_ns + int(round(sent * period * 1e9))
    stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    k = sent % 1000
    js = JointState(name=['pinion'], velocity=[392.7 + 10.0 * k / 1000.0])
    js.header.stamp = stamp
    w = WrenchStamped()
    w.header.stamp = stamp
    w.wrench.torque.x = 96.25 + 5.0 * k / 1000.0
    speed.publish(js)
    torque.publish(w)
    if sent % every == 0:
        e = JointState(name=['pinion', 'gear'], position=[1e-3 * k, 1e-3 * k])
        e.header.stamp = stamp
        enc.publish(e)
        te.publish(Float64(data=1e-6 * k))
        rig_sent += 1
    sent += 1
print(json.dumps({'sent': sent, 'rig_sent': rig_sent}), flush=True)
node.destroy_node()
rclpy.shutdown()
"""

#: The diagnostics listener: the node's last status, as key values.
LISTENER = r"""
import json, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node('diag_listen')
last = {}
def on(msg):
    for s in msg.status:
        if s.name.endswith('gear model'):
            last.clear(); last.update({kv.key: kv.value for kv in s.values})
            last['level_msg'] = s.message
node.create_subscription(DiagnosticArray, '/diagnostics', on, 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps(last), flush=True)
"""


#: ROS domains of the runs: beyond the test suite's (1-200), so a `make test` beside the
#: benchmark (a loaded machine) does not hear it.
BENCH_DOMAIN = 210
#: Seconds the node runs on after the feed before its counts are read (a backlog it takes late).
DRAIN = 20.0


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run(executor: str, args: argparse.Namespace, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), GEAR_DYNAMICS_EXECUTOR=executor,
               PYTHONPATH=ROOT)
    d = tempfile.mkdtemp(prefix='bench_inputs_')
    node = subprocess.Popen(
        [sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args',
         '-p', 'inputs.speed_source:=joint_state', '-p', 'inputs.torque_source:=wrench',
         '-p', 'record.enabled:=true', '-p', f'record.path:={d}',
         '-p', 'record.topics:=[/rig/encoders, /rig/te]'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pub = listener = None
    try:
        pub = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(args.rate),
                                str(args.rig_rate), str(args.duration)], env=env,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert pub.stdout.readline().strip() == 'ready', 'the feed found no node'
        time.sleep(2.0)                                  # the rig topics subscribed (1 Hz)
        # The node's last status DRAIN s after the feed: what it took late counts as taken.
        listener = subprocess.Popen([sys.executable, '-c', LISTENER,
                                     str(args.duration + 1.0 + DRAIN)], env=env,
                                    stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)
        cpu0, wall0 = cpu_seconds(node.pid), time.monotonic()
        pub.stdin.write('go\n')
        pub.stdin.flush()
        counts = json.loads(pub.stdout.readline())
        cpu = (cpu_seconds(node.pid) - cpu0) / (time.monotonic() - wall0)
        diag = json.loads(listener.stdout.readline())
    finally:
        for p in (pub, listener):
            if p is not None:
                end_process(p)
        end_process(node)
    from gear_dynamics.bag import read
    bags = glob.glob(os.path.join(d, '*'))
    rec = read(bags[0], set()) if bags else None
    rig = {t: rec.counts[t].count for t in ('/rig/encoders', '/rig/te')} if rec else {}
    return {'executor': executor, 'cpu': cpu, **counts, 'diag': diag, 'rig': rig}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='seconds of feed per executor')
    ap.add_argument('--rate', type=float, default=1000.0, help='speed and torque rate, Hz each')
    ap.add_argument('--rig-rate', type=float, default=1000.0, help='rig topics rate, Hz each')
    ap.add_argument('--executors', default='single,multi,events',
                    help='GEAR_DYNAMICS_EXECUTOR values to run, in turn')
    ap.add_argument('--load', type=int, default=0, help='busy processes beside the node')
    args = ap.parse_args()
    load = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.load)]
    try:
        results = [run(ex, args, BENCH_DOMAIN + i)
                   for i, ex in enumerate(args.executors.split(','))]
    finally:
        for p in load:
            p.kill()
            p.wait()
    print(f'{os.uname().nodename}, {os.cpu_count()} cores, {args.load} busy processes beside; '
          f'{args.rate:g} Hz speed + torque, rig topics {args.rig_rate:g} Hz each, '
          f'{args.duration:g} s')
    for r in results:
        d = r['diag']
        sent = r['sent']
        taken = {k: int(d.get(f'{k}_input_received', 0)) for k in ('speed', 'torque')}
        missing = {k: d.get(f'{k}_input_missing', '?') for k in ('speed', 'torque')}
        rig = ', '.join(f'{t} {n / max(r["rig_sent"], 1):.2%}' for t, n in r['rig'].items())
        print(f"  {r['executor']:<7} taken: speed {taken['speed'] / sent:.3%}, torque "
              f"{taken['torque'] / sent:.3%} of {sent}; missing (node's count) speed "
              f"{missing['speed']}, torque {missing['torque']}; recorded rig topics: {rig}; "
              f"missed deadlines {d.get('missed_deadlines', '?')}; CPU {100 * r['cpu']:.1f} %")
        print(f"          refused {d.get('rejected_measured_inputs', '?')}, late "
              f"{d.get('speed_input_late', '?')}/{d.get('torque_input_late', '?')}, skips "
              f"{d.get('skips', '?')}, pending {d.get('speed_input_pending', '?')}/"
              f"{d.get('torque_input_pending', '?')}, lag {d.get('lag_ms', '?')} ms, status "
              f"{d.get('level_msg', '?')!r}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
