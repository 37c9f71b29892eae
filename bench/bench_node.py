#!/usr/bin/env python3
"""sim_node real-time benchmark: CPU share, missed deadlines, and the model's free-running speed.

Runs, one after the other in one invocation:
1. sim_node with the default config for --duration seconds (default 60) as its own process,
   with a subscriber on every output; CPU share from /proc (user + system time of the process)
   and missed deadlines / ticks from its /diagnostics.
2. The same sim_node recording every topic and the full-rate samples (into a temporary folder).
3. A bare rclpy node with one 100 Hz timer doing nothing, the same way (the floor rclpy sets).
4. The model alone (VirtualGearPair, default gear set and rates), free running: simulated
   seconds per wall second.

Targets: < 1 % missed deadlines over 60 s, <= 30 % of one core (<= 40 % recording), model >= 20x
real time.
Extra sim_node arguments after -- are passed on to both sim_node runs (e.g. -- -p rate:=200.0).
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

BARE = """
import rclpy
from rclpy.node import Node
rclpy.init()
n = Node('bare_timer')
n.create_timer(0.01, lambda: None)
try:
    rclpy.spin(n)
except BaseException:
    pass
"""


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_process(cmd: list[str], duration: float, domain: int, watch: bool) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=ROOT)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    diag = []
    counts = {'samples': 0}
    if watch:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState, PointCloud2
        from std_msgs.msg import Float64, UInt8
        node.create_subscription(DiagnosticArray, '/diagnostics', diag.append, 10)
        for typ, topic in ((Float64, 'dte'), (WrenchStamped, 'mesh_force'),
                           (UInt8, 'impact_state'), (JointState, 'joint_states')):
            node.create_subscription(typ, topic, lambda m: None, 10)

        def on_samples(m):
            counts['samples'] += m.width
        node.create_subscription(PointCloud2, 'dte_samples', on_samples, 100)
    # Warm up (start-up, imports, discovery), then measure.
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    c0, w0 = cpu_seconds(proc.pid), time.monotonic()
    d0 = len(diag)
    s0 = counts['samples']
    end = w0 + duration
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    c1, w1 = cpu_seconds(proc.pid), time.monotonic()
    result = {'cpu': (c1 - c0) / (w1 - w0), 'samples_per_s': (counts['samples'] - s0) / (w1 - w0)}
    if watch and len(diag) > d0:
        def values(a):
            return {kv.key: kv.value for kv in a.status[0].values}
        first, last = values(diag[d0]), values(diag[-1])
        result['ticks'] = int(last['ticks']) - int(first['ticks'])
        result['missed'] = int(last['missed_deadlines']) - int(first['missed_deadlines'])
        result['rtf'] = float(last['real_time_factor'])
        result['compute_mean_ms'] = float(last['tick_compute_mean_ms'])
    proc.send_signal(2)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
    result['exit'] = proc.returncode
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return result


def model_free_running(seconds: float = 5.0) -> float:
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime import VirtualGearPair
    v = VirtualGearPair(PhysicalParams(), pinion_speed=392.7)
    v.advance_to(0.01)
    t = time.perf_counter()
    sim = 0.0
    while time.perf_counter() - t < seconds:
        sim += 0.01
        v.advance_to(sim)
    return sim / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='seconds measured (60)')
    ap.add_argument('node_args', nargs='*', help='extra sim_node --ros-args arguments')
    a = ap.parse_args()
    node_cmd = [sys.executable, '-m', 'gear_dynamics.ros.sim_node', '--ros-args',
                '--params-file', os.path.join(ROOT, 'config', 'sim_node.yaml'), *a.node_args]
    print(f'# sim_node benchmark, {a.duration:g} s measured after 5 s warm-up')
    with tempfile.TemporaryDirectory() as bags:
        node = run_process(node_cmd, a.duration, 77, watch=True)
        # The worst case: the per-sample messages too (record.per_sample, off by default).
        recording = run_process(node_cmd + ['-p', 'record.enabled:=true', '-p',
                                            f'record.path:={bags}', '-p',
                                            'record.per_sample:=true'], a.duration, 79,
                                watch=True)
    bare = run_process([sys.executable, '-c', BARE], a.duration, 78, watch=False)
    rtf = model_free_running()
    for label, res, target in (('sim_node', node, 30), ('sim_node recording', recording, 40)):
        missed = res.get('missed', -1)
        ticks = max(res.get('ticks', 0), 1)
        print(f"{label}: {100 * res['cpu']:.1f} % of one core (target <= {target} %), "
              f"{missed} missed deadlines in {ticks} ticks = {100 * missed / ticks:.2f} % "
              f"(target < 1 %), {res['samples_per_s']:.0f} samples/s received, "
              f"mean tick compute {res.get('compute_mean_ms', float('nan')):.2f} ms, "
              f"exit code {res['exit']}")
    print(f"bare rclpy node with one 100 Hz timer: {100 * bare['cpu']:.1f} % of one core "
          f"-> sim_node costs {node['cpu'] / max(bare['cpu'], 1e-9):.1f}x the bare timer, "
          f"recording {recording['cpu'] / max(bare['cpu'], 1e-9):.1f}x")
    print(f'model alone, free running: {rtf:.1f}x real time (target >= 20x)')


if __name__ == '__main__':
    main()
