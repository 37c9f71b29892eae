#!/usr/bin/env python3
"""Replay rate error at --rate 1 and --rate 5, one run on this machine.

A 10 s run-up recording (``gear-dynamics runup``: the node's topics, 100 Hz scalars and 20 kHz
samples in 100 Hz batches) is replayed through rclpy with the default topics, with a subscriber
taking every message in another thread of the same process, at rate 1 and rate 5; printed: the
achieved rate, its error against the request (target within 1 %), messages per second, and
whether every message arrived.

Run: .venv/bin/python bench/bench_replay.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from gear_dynamics import bag  # noqa: E402
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402
from gear_dynamics.ros.messages import message_class  # noqa: E402
from gear_dynamics.ros.replay import replay  # noqa: E402

DOMAIN = 97


def replay_once(path: str, rate: float) -> tuple:
    """Replay ``path`` with a counting subscriber; returns (stats, messages received)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    pub_node = rclpy.create_node('bench_replay', context=ctx)
    sub_node = rclpy.create_node('bench_listener', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(sub_node)
    received = [0]
    rec = bag.read(path)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, msgs in rec.messages.items():
        if msgs:
            sub_node.create_subscription(message_class(rec.topics[topic]), topic,
                                         lambda _m: received.__setitem__(0, received[0] + 1),
                                         qos)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.01)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        stats = replay(pub_node, path, rate=rate, delay=1.0)
        end = threading.Event()
        end.wait(1.0)                      # the last messages in flight
    finally:
        stop.set()
        thread.join(timeout=5)
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return stats, received[0]


def report(label: str, stats, received: int) -> None:
    err = stats.achieved_rate / stats.rate - 1.0
    print(f'{label:<34} rate {stats.rate:g}: achieved {stats.achieved_rate:.4f} '
          f'(error {100 * err:+.2f} %, target within 1 %), {stats.sent / stats.wall_s:,.0f} '
          f'msg/s, {received}/{stats.sent} received')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='recorded seconds')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        profile = RunupProfile(200.0, 600.0, 400.0 / args.seconds, dwell=0.0)
        path = run_up(PhysicalParams(), profile, d)
        print(f'# replay of a {profile.duration:g} s run-up recording, default topics')
        for rate in (1.0, 5.0):
            report('run-up, default topics', *replay_once(path, rate))


if __name__ == '__main__':
    main()
