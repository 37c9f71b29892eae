#!/usr/bin/env python3
"""From starting sim_node to its first /dte message: with numba's cache warm, and cold.

Warm is what `make venv` and `colcon build` leave (the kernels compiled into the cache at
install); cold is a first start without that cache (NUMBA_CACHE_DIR pointed at an empty
folder, so every kernel compiles). Runs --runs of each, alternating, and prints each time, the
medians and their ratio. The target: a warm start publishes within 2 s.

Usage: bench/bench_first_start.py [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from benchlib import end_process  # noqa: E402


def first_dte(domain: int, cache_dir: str | None) -> float:
    """Seconds from Popen to the first /dte message received (a probe in this process)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('first_start_probe', context=ctx)
    got = []
    node.create_subscription(Float64, '/dte', lambda m: got.append(time.monotonic()), 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=ROOT)
    if cache_dir:
        env['NUMBA_CACHE_DIR'] = cache_dir
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while not got and time.monotonic() - start < 180:
            ex.spin_once(timeout_sec=0.01)
        return got[0] - start if got else float('nan')
    finally:
        end_process(proc)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=3)
    args = ap.parse_args()
    warm, cold = [], []
    domain = 60 + os.getpid() % 10
    first_dte(domain, None)               # the warm cache exists (as after make venv)
    for _ in range(args.runs):
        warm.append(first_dte(domain, None))
        with tempfile.TemporaryDirectory() as empty:
            cold.append(first_dte(domain, empty))
    mw, mc = statistics.median(warm), statistics.median(cold)
    print('start to first /dte, s: warm cache ' + ', '.join(f'{t:.2f}' for t in warm)
          + '; cold (compiling) ' + ', '.join(f'{t:.2f}' for t in cold))
    print(f'median warm {mw:.2f} s, cold {mc:.2f} s: cold / warm = {mc / mw:.1f}x; '
          f"warm within 2 s: {'yes' if mw <= 2.0 else 'NO'}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
